//! The dense form of a solution ([`DenseSolution`]: estimate, the whole
//! cofactor matrix `Q` and v'Pv) and Uotila's sequential observation
//! equations on it (DESIGN.md section 5).
//!
//! Of `Q` only the lower triangle is kept current (the rank-k update below
//! writes nothing else). The dense form is a network's solution below
//! [`crate::core::solution::AUTO_BLOCKED_FROM`] parameters, and the junction
//! solution inside the blocked form ([`crate::core::blocked`]), which absorbs
//! each traverse with the update below in the junction space. It imports
//! [`crate::core::factors`] and nothing of the other engines.
//!
//! A new block of observation rows touches old parameters `x_o` and new ones
//! `x_n` (stations seen for the first time). After whitening, a Householder QR
//! of the new columns splits the block into a top part `R_n d_n + B d_o + l_t`,
//! which only fixes `d_n`, and a bottom part `C d_o + l_b` with unit weight,
//! which carries all the block says about the old parameters. The old ones
//! are updated in gain form,
//!
//! ```text
//! M = I + C Q C',  K = Q C' M^-1,  d_o = -K l_b,  Q_oo <- Q - K C Q,
//! v'Pv += l_b' M^-1 l_b,
//! ```
//!
//! computed as `W = L^-1 C Q` with `M = L L'`, so that `Q -= W'W` is one
//! in-place lower-triangle rank-k update. The new parameters are appended from
//! the top part: `d_n = -R_n^-1 (B d_o + l_t)`, `Q_no = -R_n^-1 B Q_oo`,
//! `Q_nn = R_n^-1 (I + B Q_oo B') R_n^-T`. No parameter ever gets an invented
//! large prior, so the result equals the batch solution up to linearization.
//!
//! With the diagonal model the rows are sparse, and the arithmetic follows:
//! each new station's rows touch it alone of the new parameters, so the QR
//! is taken station by station (`eliminate_in_parts`, `R_n` block diagonal)
//! and leaves top and bottom rows that touch only their traverse's system
//! parameters and origin; the products with `C` and `B` skip the zeros
//! (`SparseRows`, and `B`'s zero columns in `append_new`). Only the
//! rank-k update `Q -= W'W` and `W = L^-1 C Q` stay dense, as they must.
//! Correlated, the whitened rows are dense, and so is the arithmetic.
//!
//! The model is bilinear, so a traverse linearized once at its arrival carries
//! a second-order error: its own system parameters start at zero and its new
//! stations at their raw observations, tens of metres off. Before the update,
//! the traverse is therefore re-linearized at its own local solution (a few
//! Gauss-Newton steps that use only the marginal cofactors of the old
//! parameters it touches, cheap next to the update). The misclosures stay
//! referred to the current estimate, so the update itself is the one above.
//! On the first Manitoba-like fixture (constraints on a third of the end
//! points) this took the difference from the converged batch solution from
//! 9.4 mm (0.87 % of sigma) down to 1.0 mm (0.07 %).
//!
//! Every fallible step (rank of `R_n`, Cholesky of `M`, finiteness) runs before
//! anything is written, and a failed update rolls back what it appended.

mod codec;

use crate::core::error::{AdjustmentError, Result};
use crate::core::factors::{Estimate, NormalEquations, normal_entries, root_weight};
use crate::core::observation::{
    ObservationRow, constraint_rows, system_prior_sigma, traverse_rows,
};
use crate::core::params::{ParameterSet, SystemParameter};
use crate::core::{
    model::ModelConfig,
    survey::{ControlPoint, Traverse},
};
use faer::linalg::matmul::matmul;
use faer::linalg::matmul::triangular::{BlockStructure, matmul as tri_matmul};
use faer::linalg::solvers::{DenseSolveCore, Llt, Solve};
use faer::linalg::triangular_solve::{
    solve_lower_triangular_in_place, solve_upper_triangular_in_place,
};
use faer::{Accum, Mat, MatRef, Par, Side};
use std::collections::HashMap;

/// What one absorbed block of observations did to the solution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Absorbed {
    /// Increment of v'Pv: the innovation quadratic form l_b' M^-1 l_b.
    pub vtpv: f64,
    /// Its degrees of freedom: rows minus new parameters.
    pub dof: usize,
}

/// Result of adding a traverse sequentially.
#[derive(Debug, Clone, PartialEq)]
pub struct TraverseUpdate {
    /// Stations that entered the solution with this traverse, in order.
    pub new_stations: Vec<String>,
    /// Number of observation rows (2 per point).
    pub observations: usize,
    /// The innovation of the traverse on arrival.
    pub innovation: Absorbed,
    /// How the traverse's own re-linearization before the update went.
    pub local: LocalLinearization,
}

/// The re-linearization of an arriving traverse at its local solution.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub struct LocalLinearization {
    /// Linearization points tried after the first.
    pub iterations: usize,
    /// Whether the predicted next change fell below
    /// [`RELINEARIZATION_TOLERANCE`] (false: stopped at
    /// [`MAX_RELINEARIZATIONS`], and the network's relinearization after
    /// the update finishes the work).
    pub converged: bool,
}

/// Ranges of columns [`DenseSolution::cofactor_product_in_parts`] splits
/// its work into: a few per thread of this machine's two, a constant so
/// that the sums do not depend on the thread count.
const PRODUCT_PARTS: usize = 4;

/// One lower-triangle column's part of `Q g`: adds `col[k] g[0]` to `y[k]`
/// for `k >= 1` (the entries below the diagonal, as the rows above them)
/// and returns `col . g` (the column's own entry of the product), the dot
/// product in four sums.
fn column_product(col: &[f64], g: &[f64], y: &mut [f64]) -> f64 {
    let g0 = g[0];
    let mut acc = [col[0] * g0, 0.0, 0.0, 0.0];
    let (col, g, y) = (&col[1..], &g[1..col.len()], &mut y[1..col.len()]);
    let mut cc = col.chunks_exact(4);
    let mut gc = g.chunks_exact(4);
    let mut yc = y.chunks_exact_mut(4);
    for ((c, gg), yy) in (&mut cc).zip(&mut gc).zip(&mut yc) {
        for t in 0..4 {
            acc[t] += c[t] * gg[t];
            yy[t] += c[t] * g0;
        }
    }
    let mut tail = 0.0;
    for ((c, gg), yy) in cc
        .remainder()
        .iter()
        .zip(gc.remainder())
        .zip(yc.into_remainder())
    {
        tail += c * gg;
        *yy += c * g0;
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

/// Most re-linearizations of an arriving traverse.
pub const MAX_RELINEARIZATIONS: usize = 5;
/// Change of the linearization point (arcseconds or ppm) below which it is final.
pub const RELINEARIZATION_TOLERANCE: f64 = 1e-7;

/// What the caller of [`DenseSolution::add_traverse_dropping`] drops right
/// after the update, reading only the estimates there.
#[derive(Debug, Clone, Default)]
pub(crate) struct Dropped {
    /// Old parameters: their rows and columns of `Q` are left stale.
    pub(crate) old: std::ops::Range<usize>,
    /// Every new station too: only their estimates are appended, and `Q`
    /// has fewer rows than the parameters until the caller drops them.
    pub(crate) new_stations: bool,
}

/// The rows of an arriving traverse as [`DenseSolution::linearize`]
/// iterates them: the dense form builds them over its own parameters
/// ([`AtEstimate`]); the blocked form's reverse-run update builds them over
/// the junctions with the visited stations eliminated through their
/// conditionals, and moves those stations itself.
pub(crate) trait Linearization {
    /// The rows with the old parameters at the current estimate moved by
    /// `offset` (absent: not moved) and the new ones (from `first_new` on)
    /// at their X0, the misclosures referred back to the current estimate
    /// of the old ones.
    fn rows(
        &mut self,
        solution: &DenseSolution,
        first_new: usize,
        offset: &HashMap<usize, f64>,
    ) -> Result<Vec<ObservationRow>>;

    /// Moves what else the rows depend on to the local solution whose
    /// corrections of the old parameters `touched` are `d_t`, and returns
    /// the largest move (nothing else, by default).
    fn follow(&mut self, _touched: &[usize], _d_t: &[f64]) -> f64 {
        0.0
    }
}

/// A traverse's rows over the dense solution's own parameters
/// ([`DenseSolution::rows_at`]).
struct AtEstimate<'a> {
    model: &'a ModelConfig,
    traverse: &'a Traverse,
}

impl Linearization for AtEstimate<'_> {
    fn rows(
        &mut self,
        solution: &DenseSolution,
        first_new: usize,
        offset: &HashMap<usize, f64>,
    ) -> Result<Vec<ObservationRow>> {
        solution.rows_at(self.model, self.traverse, first_new, offset)
    }
}

/// Parallelism for a kernel of about `flops` floating point operations:
/// one thread below 2e7 (about half a millisecond here), where splitting
/// costs more than it saves. The blocked form's kernels use it too.
pub(crate) fn par_for(flops: f64) -> Par {
    if flops > 2e7 {
        faer::get_global_parallelism()
    } else {
        Par::Seq
    }
}

/// The lower triangle of the innovation cofactor `I + G C'`, where
/// `G = C Q_TT` (so the product is symmetric and its upper half is not
/// formed), for a dense `C`: the r x r matrix whose Cholesky factor whitens
/// the innovation.
fn innovation_cofactor(g: faer::MatRef<'_, f64>, c: faer::MatRef<'_, f64>) -> Mat<f64> {
    let r = g.nrows();
    let mut m = Mat::<f64>::identity(r, r);
    tri_matmul(
        m.as_mut(),
        BlockStructure::TriangularLower,
        Accum::Add,
        g,
        BlockStructure::Rectangular,
        c.transpose(),
        BlockStructure::Rectangular,
        1.0,
        par_for((r * r * g.ncols()) as f64),
    );
    m
}

/// The Cholesky factor `L` of an innovation cofactor (its lower triangle,
/// zeros above), in place: the r x r factor that whitens the innovation.
/// `None` when the matrix is not numerically positive definite.
///
/// The factorization is on one thread below `PARALLEL_CHOLESKY` rows:
/// faer's `Mat::llt` factors on the global parallelism whatever the size,
/// and on this machine (median of 15, two threads against one) that took
/// 0.29 against 0.12 ms at r = 200 and 0.77 against 0.32 at 300, the size
/// of a reverse run at u = 21,620, and drew level only at 630.
fn innovation_factor(mut m: Mat<f64>) -> Option<Mat<f64>> {
    use faer::linalg::cholesky::llt::factor;
    const PARALLEL_CHOLESKY: usize = 768;
    let r = m.nrows();
    let par = if r >= PARALLEL_CHOLESKY {
        faer::get_global_parallelism()
    } else {
        Par::Seq
    };
    let scratch = factor::cholesky_in_place_scratch::<f64>(r, par, faer::Spec::default());
    let mut buffer = faer::dyn_stack::MemBuffer::new(scratch);
    factor::cholesky_in_place(
        m.as_mut(),
        factor::LltRegularization::default(),
        par,
        faer::dyn_stack::MemStack::new(&mut buffer),
        faer::Spec::default(),
    )
    .ok()?;
    // The strict upper triangle is still the zeros it came with: the
    // factorization reads and writes the lower one.
    Some(m)
}

/// The rows of a block's `C` (r x t) by their nonzero entries, when few of
/// its entries are nonzero.
///
/// With the diagonal model a row ties one station to its traverse's origin
/// and system parameters, so each row of `C` has at most nine nonzeros,
/// whatever t: a reverse run at u = 100,364 has r = 668 rows on t = 680
/// touched parameters, 1.3 % of them nonzero. The products with `C` then
/// cost r (nonzeros) n instead of r t n: `G = C Q` over every junction was
/// 3.1e9 floating point operations of a dense product there. (Correlated,
/// the whitened rows tie every station of the traverse together and `C` is
/// dense; the dense products stay.)
struct SparseRows {
    /// Where each row's entries start in `entries`, and the end.
    start: Vec<usize>,
    /// (column, value) of each nonzero, row by row, columns ascending.
    entries: Vec<(usize, f64)>,
}

impl SparseRows {
    /// Largest share of nonzero entries for which the sparse products are
    /// used (an eighth: a dense product runs many times faster per entry).
    const DENSITY: f64 = 0.125;

    /// The nonzeros of `c`, read column by column, or `None` when more than
    /// [`Self::DENSITY`] of its entries are nonzero.
    fn of(c: faer::MatRef<'_, f64>) -> Option<Self> {
        let (r, t) = c.shape();
        let mut count = vec![0usize; r + 1];
        for k in 0..t {
            for (i, v) in c.col(k).iter().enumerate() {
                if *v != 0.0 {
                    count[i + 1] += 1;
                }
            }
        }
        let nonzeros: usize = count.iter().sum();
        if nonzeros as f64 > Self::DENSITY * (r * t) as f64 {
            return None;
        }
        for i in 0..r {
            count[i + 1] += count[i];
        }
        let start = count.clone();
        let mut next = count;
        let mut entries = vec![(0, 0.0); nonzeros];
        for k in 0..t {
            for (i, v) in c.col(k).iter().enumerate() {
                if *v != 0.0 {
                    entries[next[i]] = (k, *v);
                    next[i] += 1;
                }
            }
        }
        Some(Self { start, entries })
    }

    /// Row i's nonzeros.
    fn row(&self, i: usize) -> &[(usize, f64)] {
        &self.entries[self.start[i]..self.start[i + 1]]
    }

    /// Number of rows.
    fn rows(&self) -> usize {
        self.start.len() - 1
    }

    /// `M C'` (n x r) for the n x t matrix `M` whose column k is `col(k)`:
    /// column i is the sum of row i's nonzeros times their columns of `M`.
    fn times_transpose<'a>(&self, n: usize, col: impl Fn(usize) -> &'a [f64] + Sync) -> Mat<f64> {
        let r = self.rows();
        let mut out = Mat::<f64>::zeros(n, r);
        let fill = |i: usize, o: faer::ColMut<'_, f64>| {
            let o = o
                .try_as_col_major_mut()
                .expect("a column of an owned matrix is contiguous")
                .as_slice_mut();
            for &(k, v) in self.row(i) {
                for (a, b) in o.iter_mut().zip(col(k)) {
                    *a += v * b;
                }
            }
        };
        if n * self.entries.len() > 1 << 20 {
            use rayon::prelude::*;
            out.par_col_iter_mut()
                .enumerate()
                .for_each(|(i, o)| fill(i, o));
        } else {
            out.col_iter_mut().enumerate().for_each(|(i, o)| fill(i, o));
        }
        out
    }

    /// The lower triangle of `I + C X` from `X' = M C'` (columns of `xt`,
    /// `xt` of [`Self::times_transpose`]), where `at(k)` is the row of `xt`
    /// that column k of `C` multiplies: with `M = Q_TT` the innovation
    /// cofactor `I + C Q_TT C'`.
    fn innovation(&self, xt: &Mat<f64>, at: impl Fn(usize) -> usize) -> Mat<f64> {
        let r = self.rows();
        let mut m = Mat::<f64>::identity(r, r);
        for j in 0..r {
            let col = xt.col_as_slice(j);
            let out = &mut m.col_as_slice_mut(j)[j..];
            for (o, i) in out.iter_mut().zip(j..r) {
                *o += self
                    .row(i)
                    .iter()
                    .map(|&(k, v)| v * col[at(k)])
                    .sum::<f64>();
            }
        }
        m
    }
}

/// Estimate, the whole cofactor matrix and the v'Pv bookkeeping: the dense
/// form of a [`crate::core::solution::Solution`].
#[derive(Debug)]
pub struct DenseSolution {
    /// The unknowns, their names and fixed approximate values X0.
    pub(crate) params: ParameterSet,
    /// Corrections x to X0 (internal units), so the estimate is X0 + x.
    pub(crate) x: Vec<f64>,
    /// Cofactor matrix (A'PA + P2)^-1 of the estimate; lower triangle valid.
    pub(crate) q: Mat<f64>,
    /// Rows reserved in `q`, so that growth is amortized instead of a copy of
    /// the whole matrix per traverse.
    pub(crate) capacity: usize,
    /// Running weighted sum of squared residuals v'Pv.
    pub(crate) vtpv: f64,
    /// Number of traverse observations (2 per point).
    pub(crate) n1: usize,
    /// Number of prior observations (5 per traverse, 2 per constraint).
    pub(crate) n2: usize,
}

impl Default for DenseSolution {
    fn default() -> Self {
        Self {
            params: ParameterSet::default(),
            x: Vec::new(),
            q: Mat::zeros(0, 0),
            capacity: 0,
            vtpv: 0.0,
            n1: 0,
            n2: 0,
        }
    }
}

impl Clone for DenseSolution {
    /// Copies the lower triangle of `Q` column by column into a matrix with
    /// the same reserved capacity. (faer's own clone copies element by
    /// element into an exact fit, so the next growth would reallocate and
    /// copy the whole matrix again: that cost a service, which clones the
    /// solution on every write, a full copy of `Q` per promoted station.)
    /// A large matrix goes into the buffer a dropped solution left
    /// (`SpareBuffer`) when there is one, at the shape it had: each column
    /// is then written once, zeros above the diagonal and the copy below,
    /// where zero-filling the whole matrix first wrote every entry twice
    /// (a 221 MB fill per write at u = 100,364).
    fn clone(&self) -> Self {
        let n = self.q.nrows();
        let cap = self.capacity.max(n);
        let mut q = SpareBuffer::take(cap).unwrap_or_else(|| Mat::<f64>::zeros(0, 0));
        q.reserve(cap, cap);
        q.truncate(n.min(q.nrows()), n.min(q.ncols()));
        q.resize_with(n, n, |_, _| 0.0);
        for j in 0..n {
            let (above, below) = q.col_as_slice_mut(j).split_at_mut(j);
            above.fill(0.0);
            below.copy_from_slice(&self.q.col_as_slice(j)[j..n]);
        }
        Self {
            params: self.params.clone(),
            x: self.x.clone(),
            q,
            capacity: cap,
            vtpv: self.vtpv,
            n1: self.n1,
            n2: self.n2,
        }
    }
}

impl Drop for DenseSolution {
    /// Leaves a large cofactor matrix's buffer for the next clone.
    fn drop(&mut self) {
        if self.capacity >= SpareBuffer::MIN_CAPACITY {
            SpareBuffer::give(
                std::mem::replace(&mut self.q, Mat::zeros(0, 0)),
                self.capacity,
            );
        }
    }
}

/// The buffer of the last large cofactor matrix dropped, kept for the next
/// clone to copy into.
///
/// The service clones a network's solution for every write and drops the
/// revision two back once no reader holds it: at 21,620 parameters with
/// correlated rows that is a 221 MB `Q_JJ` allocated and freed per write.
/// glibc maps such a block afresh each time ([`crate::heap`] keeps it from
/// recycling them on its heap, where they fragment), so every page of the
/// copy faulted in anew: the clone and drop took 118 ms of a 738 ms write.
/// Copying into the pages of the dropped matrix instead costs the copy
/// alone. One buffer is kept, so an idle server holds one matrix more than
/// its networks' (the peak, during a write, is what it was: the clone's
/// buffer comes out of here).
struct SpareBuffer;

/// The kept buffer and the capacity (rows and columns) it was reserved
/// with.
static SPARE: std::sync::Mutex<Option<(Mat<f64>, usize)>> = std::sync::Mutex::new(None);

impl SpareBuffer {
    /// Capacity (rows) below which a matrix is not worth keeping: 128
    /// squared is 128 KiB. It was 1,024 (8 MiB), but at 5,810 parameters
    /// the junction set's 630 (reserved for about 800) took 2.5 to 4.4 ms
    /// per write to clone into fresh pages (the heap maps blocks above
    /// 1 MiB afresh, [`crate::heap`]) and takes 0.6 to 1 ms into the kept
    /// buffer, a tenth of the write.
    const MIN_CAPACITY: usize = 128;

    /// The kept buffer, at the shape it was dropped with, if it was
    /// reserved for at least `cap` and at most twice that: a small
    /// network's solution must not take (and then hold) a large one's.
    fn take(cap: usize) -> Option<Mat<f64>> {
        if cap < Self::MIN_CAPACITY {
            return None;
        }
        let mut spare = SPARE
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        if spare
            .as_ref()
            .is_some_and(|(_, c)| *c >= cap && *c <= 2 * cap)
        {
            spare.take().map(|(q, _)| q)
        } else {
            None
        }
    }

    /// Keeps `q` (reserved for `cap`), unless the kept one is larger.
    fn give(q: Mat<f64>, cap: usize) {
        let mut spare = SPARE
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        if spare.as_ref().is_none_or(|(_, c)| *c <= cap) {
            *spare = Some((q, cap));
        }
    }
}

impl DenseSolution {
    /// Current estimate X0 + x of parameter `i`, internal units.
    pub(crate) fn value(&self, i: usize) -> f64 {
        self.params.x0(i) + self.x[i]
    }

    /// Element (i, j) of the cofactor matrix, from its lower triangle.
    pub(crate) fn cofactor(&self, i: usize, j: usize) -> f64 {
        if i >= j {
            self.q[(i, j)]
        } else {
            self.q[(j, i)]
        }
    }

    /// The block of the cofactor matrix over `indices` (ascending), read
    /// column by column from the lower triangle, so that each column of `Q`
    /// is walked once downwards.
    pub(crate) fn cofactor_block(&self, indices: &[usize]) -> Mat<f64> {
        let k = indices.len();
        let mut q = Mat::<f64>::zeros(k, k);
        for b in 0..k {
            for a in b..k {
                let v = self.cofactor(indices[a], indices[b]);
                q[(a, b)] = v;
                q[(b, a)] = v;
            }
        }
        q
    }

    /// The 2 x 2 cofactor block of the station whose latitude is index `i`.
    pub(crate) fn station_cofactor(&self, i: usize) -> [[f64; 2]; 2] {
        let off = self.cofactor(i, i + 1);
        [
            [self.cofactor(i, i), off],
            [off, self.cofactor(i + 1, i + 1)],
        ]
    }

    /// Quadratic form a Q a' of a sparse row.
    pub(crate) fn quadratic_form(&self, row: &[(usize, f64)]) -> f64 {
        let mut s = 0.0;
        for &(i, ai) in row {
            for &(j, aj) in row {
                s += ai * aj * self.cofactor(i, j);
            }
        }
        s
    }

    /// The product `Q g` of the full cofactor matrix with a vector, O(u^2)
    /// from the lower triangle.
    pub(crate) fn cofactor_product(&self, g: &[f64]) -> Vec<f64> {
        let n = self.q.nrows();
        let mut y = vec![0.0; n];
        for j in 0..n {
            let col = &self.q.col_as_slice(j)[j..];
            let gj = g[j];
            let mut s = col[0] * gj;
            for (k, &q) in col.iter().enumerate().skip(1) {
                y[j + k] += q * gj;
                s += q * g[j + k];
            }
            y[j] += s;
        }
        y
    }

    /// `Q g` like [`DenseSolution::cofactor_product`], in other sums: the
    /// columns in [`PRODUCT_PARTS`] ranges of about equal work (the lower
    /// triangle's column `j` holds `n - j` entries), each range on a thread
    /// of its own into a vector of its own, the vectors summed in range
    /// order; and each column's dot product in four sums, which the
    /// compiler can vectorize. The one loop's dot product is a chain of
    /// dependent additions: at 5,810 parameters (630 junctions) the
    /// blocked product with it took 0.56 ms (median of 300) of a
    /// relinearization step of about 1.5, 0.39 in parts. A fixed number of
    /// ranges, so that
    /// the bits do not depend on the machine. For the blocked form only:
    /// the dense form's products stay in the one loop's order, which its
    /// stored answers were recorded with.
    pub(crate) fn cofactor_product_in_parts(&self, g: &[f64]) -> Vec<f64> {
        use rayon::prelude::*;
        let n = self.q.nrows();
        // Column j starts the range holding the work from j on: the entries
        // of columns j.. are (n - j)(n - j + 1) / 2, a share (1 - j/n)^2.
        let starts: Vec<usize> = (0..=PRODUCT_PARTS)
            .map(|p| {
                let left = 1.0 - p as f64 / PRODUCT_PARTS as f64;
                (n as f64 * (1.0 - left.sqrt())).round() as usize
            })
            .collect();
        let parts: Vec<Vec<f64>> = starts
            .par_windows(2)
            .map(|w| {
                let mut y = vec![0.0; n];
                for j in w[0]..w[1] {
                    let col = &self.q.col_as_slice(j)[j..];
                    y[j] += column_product(col, &g[j..], &mut y[j..]);
                }
                y
            })
            .collect();
        let mut parts = parts.into_iter();
        let mut y = parts.next().unwrap_or_else(|| vec![0.0; n]);
        for part in parts {
            for (a, b) in y.iter_mut().zip(&part) {
                *a += b;
            }
        }
        y
    }

    /// Grows `q` and `x` to `n` parameters, new entries zero. Reserves ahead so
    /// that a sequence of small growths costs amortized O(u^2) in all.
    pub(crate) fn grow(&mut self, n: usize) {
        if n > self.capacity {
            let cap = (n + n / 4).max(64);
            self.q.reserve(cap, cap);
            self.capacity = cap;
        }
        self.q.resize_with(n, n, |_, _| 0.0);
        self.x.resize(n, 0.0);
    }

    /// Keeps, of the parameters from index `start` on, those with `keep` set,
    /// in order: `Q`, `x` and the parameter set shrink together. Only the
    /// rows from `start` on move, so the cost is O(start) per kept index.
    pub(crate) fn retain_tail(&mut self, start: usize, keep: &[bool]) {
        let kept: Vec<usize> = (0..keep.len())
            .filter(|&k| keep[k])
            .map(|k| start + k)
            .collect();
        for (r, &old) in kept.iter().enumerate() {
            let new = start + r;
            if new != old {
                for c in 0..start {
                    self.q[(new, c)] = self.q[(old, c)];
                }
            }
            for (rc, &oldc) in kept[..=r].iter().enumerate() {
                self.q[(new, start + rc)] = self.q[(old, oldc)];
            }
            self.x[new] = self.x[old];
        }
        let n = start + kept.len();
        self.q.truncate(n, n);
        self.x.truncate(n);
        self.params.retain_tail(start, keep);
    }

    /// Drops every parameter from index `n` on (rollback of a failed update).
    pub(crate) fn truncate(&mut self, n: usize) {
        self.q.truncate(n, n);
        self.x.truncate(n);
        self.params.truncate(n);
    }
}

impl DenseSolution {
    /// Adds a traverse (DESIGN.md section 5, steps 1 to 6) and returns the
    /// observation rows it absorbed (at their final linearization point). On
    /// error the solution is unchanged.
    pub(crate) fn add_traverse_dense(
        &mut self,
        model: &ModelConfig,
        traverse: &Traverse,
    ) -> Result<(TraverseUpdate, Vec<ObservationRow>)> {
        self.add_traverse_dropping(model, traverse, &Dropped::default())
    }

    /// [`DenseSolution::add_traverse_dense`] for a caller that drops the
    /// parameters `dropped` right after it, reading only their estimates:
    /// `Q`'s rows and columns at the old ones are left as they were, stale,
    /// and the rank-r update is formed on the rest alone. The blocked
    /// engine promotes a traverse's stations into its junction set and
    /// demotes them again at once, with its new stations: at u = 100,364 a
    /// reverse run's are 668 of the 3,436 parameters, and skipping them
    /// leaves 65 % of the update's largest product. When the new stations
    /// are dropped too, only their estimates are appended (the new ones'
    /// cofactors would need the dropped ones' updated rows, where the top
    /// rows touch them); otherwise the old ones are updated whole.
    pub(crate) fn add_traverse_dropping(
        &mut self,
        model: &ModelConfig,
        traverse: &Traverse,
        dropped: &Dropped,
    ) -> Result<(TraverseUpdate, Vec<ObservationRow>)> {
        if self.params.traverse(&traverse.id).is_some() {
            return Err(AdjustmentError::DuplicateTraverse(traverse.id.clone()));
        }
        let u_old = self.params.len();
        let (first_new, new_stations) = self.push_parameters(model, traverse);
        let mut at_estimate = AtEstimate { model, traverse };
        let (rows, local) = match self.linearize(&mut at_estimate, first_new, &traverse.id) {
            Ok(r) => r,
            Err(e) => {
                self.truncate(u_old);
                return Err(e);
            }
        };
        match self.absorb(&rows, first_new, &traverse.id, dropped) {
            Ok(innovation) => {
                self.n1 += rows.len();
                self.n2 += 5;
                Ok((
                    TraverseUpdate {
                        new_stations,
                        observations: rows.len(),
                        innovation,
                        local,
                    },
                    rows,
                ))
            }
            Err(e) => {
                self.truncate(u_old);
                Err(e)
            }
        }
    }

    /// Step 2 of DESIGN.md section 5 for the rows `lin` builds: linearized
    /// at the current estimate (new parameters at X0), then at the
    /// traverse's own local solution (Gauss-Newton on this traverse with
    /// the old parameters' marginal cofactors as their prior), again and
    /// again until the predicted next change of the linearization point is
    /// below [`RELINEARIZATION_TOLERANCE`] or [`MAX_RELINEARIZATIONS`] were
    /// taken. The misclosures stay referred to the current estimate of the
    /// old parameters, so the update after it is the same gain-form update;
    /// only the second-order error of a single linearization goes away.
    /// Returns the rows at the final point. The new parameters' X0 move to
    /// their local solution; on error the caller drops them.
    pub(crate) fn linearize(
        &mut self,
        lin: &mut impl Linearization,
        first_new: usize,
        context: &str,
    ) -> Result<(Vec<ObservationRow>, LocalLinearization)> {
        let mut offset: HashMap<usize, f64> = HashMap::new();
        let mut rows = lin.rows(self, first_new, &offset)?;
        let mut local = LocalLinearization::default();
        let mut previous_change = f64::INFINITY;
        let mut cofactors = None;
        for _ in 0..MAX_RELINEARIZATIONS {
            let block = self.eliminate(&rows, first_new, context)?;
            let (d_t, d_n) = self.local_corrections(&block, &mut cofactors, context)?;
            let mut change = lin.follow(&block.touched, &d_t);
            for (&i, &d) in block.touched.iter().zip(&d_t) {
                let previous = offset.insert(i, d).unwrap_or(0.0);
                change = change.max((d - previous).abs());
            }
            for (k, &d) in d_n.iter().enumerate() {
                let i = first_new + k;
                self.params.set_x0(i, self.params.x0(i) + d);
                change = change.max(d.abs());
            }
            rows = lin.rows(self, first_new, &offset)?;
            local.iterations += 1;
            // Convergence is linear once the point is close (the changes seen
            // go 165, 0.82, 1.9e-4, 1e-6, 4.7e-10), so the next change is
            // predicted as this one times the last ratio: stop when that is
            // below the tolerance, instead of taking one more step to see it.
            let predicted = if previous_change.is_finite() {
                change * (change / previous_change).min(1.0)
            } else {
                f64::INFINITY
            };
            previous_change = change;
            if change < RELINEARIZATION_TOLERANCE || predicted < RELINEARIZATION_TOLERANCE {
                local.converged = true;
                break;
            }
        }
        if !local.converged {
            tracing::warn!(
                traverse = %context,
                iterations = local.iterations,
                last_change = previous_change,
                "the traverse's local re-linearization stopped at its iteration limit"
            );
        }
        Ok((rows, local))
    }

    /// Adds a constraint (a priori observation of a control point). A station
    /// already in the solution gets the identity-row update; one that no
    /// traverse has reached yet enters as a parameter carrying the constraint
    /// as its prior. On error the solution is unchanged.
    pub(crate) fn add_constraint(&mut self, control: &ControlPoint) -> Result<Absorbed> {
        match self.params.station(&control.station) {
            Some(i) => {
                let rows = constraint_rows(control, i, |k| self.value(k));
                let absorbed = self.absorb(
                    &rows,
                    self.params.len(),
                    &control.station,
                    &Dropped::default(),
                )?;
                self.n2 += 2;
                Ok(absorbed)
            }
            None => {
                let i = self
                    .params
                    .push_station(&control.station, control.lat, control.lon);
                self.grow(i + 2);
                self.q[(i, i)] = control.sigma_lat_arcsec.powi(2);
                self.q[(i + 1, i + 1)] = control.sigma_lon_arcsec.powi(2);
                self.n2 += 2;
                Ok(Absorbed { vtpv: 0.0, dof: 0 })
            }
        }
    }

    /// Absorbs observation rows into the solution. Parameters with index
    /// `>= first_new` are new: they are in `params` but not yet in `x` or `q`.
    /// Updates x, Q (but where the caller drops parameters, [`Dropped`])
    /// and v'Pv; the caller keeps n1 and n2.
    pub(crate) fn absorb(
        &mut self,
        rows: &[ObservationRow],
        first_new: usize,
        context: &str,
        dropped: &Dropped,
    ) -> Result<Absorbed> {
        let block = self.eliminate(rows, first_new, context)?;
        self.commit(block, context, dropped)
    }

    /// Rows of `traverse` linearized at the current estimate moved by `offset`
    /// (old parameters) and at X0 (new ones), with the misclosures referred
    /// back to the current estimate of the old parameters; whitened when the
    /// model is correlated (the referral is linear, so it commutes with the
    /// whitening).
    fn rows_at(
        &self,
        model: &ModelConfig,
        traverse: &Traverse,
        first_new: usize,
        offset: &HashMap<usize, f64>,
    ) -> Result<Vec<ObservationRow>> {
        let mut rows = traverse_rows(model, traverse, &self.params, |i| {
            if i < first_new {
                self.value(i) + offset.get(&i).copied().unwrap_or(0.0)
            } else {
                self.params.x0(i)
            }
        });
        for row in &mut rows {
            for &(i, a) in &row.coefficients {
                if let Some(d) = offset.get(&i) {
                    row.misclosure -= a * d;
                }
            }
        }
        crate::core::correlation::whiten(model, traverse, rows)
    }

    /// Steps 3 of DESIGN.md section 5: whitening and the exact elimination of
    /// the new parameters. Reads the solution only.
    fn eliminate(&self, rows: &[ObservationRow], first_new: usize, context: &str) -> Result<Block> {
        let u_old = first_new;
        let p = self.params.len() - u_old;
        let m = rows.len();
        debug_assert!(self.x.len() == u_old && self.q.nrows() == u_old);

        // Old parameters the rows touch, in index order.
        let mut touched: Vec<usize> = rows
            .iter()
            .flat_map(|r| r.coefficients.iter().map(|&(i, _)| i))
            .filter(|&i| i < u_old)
            .collect();
        touched.sort_unstable();
        touched.dedup();
        let t = touched.len();
        let column = |i: usize| touched.binary_search(&i).expect("touched index");

        // Whitened design: new columns in `an`, touched old columns and the
        // misclosure (last column) in `ao`.
        let mut an = Mat::<f64>::zeros(m, p);
        let mut ao = Mat::<f64>::zeros(m, t + 1);
        for (k, row) in rows.iter().enumerate() {
            let w = root_weight(row)?;
            for &(i, a) in &row.coefficients {
                if i >= u_old {
                    an[(k, i - u_old)] += a * w;
                } else {
                    ao[(k, column(i))] += a * w;
                }
            }
            ao[(k, t)] = row.misclosure * w;
        }
        if !all_finite(ao.as_ref()) || !all_finite(an.as_ref()) {
            return Err(AdjustmentError::NotFinite(format!(
                "observations of `{context}`"
            )));
        }
        if p == 0 {
            return Ok(Block {
                touched,
                new: None,
                bottom: ao,
            });
        }
        if m < p {
            return Err(AdjustmentError::Undetermined {
                traverse: context.into(),
                parameter: self.params.key(u_old + m).name(),
            });
        }
        let scale = (0..p).map(|k| an.col(k).norm_l2()).fold(0.0, f64::max);
        if let Some((new, bottom)) = eliminate_in_parts(&an, &ao, scale) {
            return Ok(Block {
                touched,
                new: Some(new),
                bottom,
            });
        }
        let (basis, coeff) = householder_qr(an);
        let r_n = Mat::from_fn(p, p, |i, j| if i <= j { basis[(i, j)] } else { 0.0 });
        for k in 0..p {
            let pivot = r_n[(k, k)].abs();
            if weak_pivot(pivot, scale) {
                return Err(AdjustmentError::Undetermined {
                    traverse: context.into(),
                    parameter: self.params.key(u_old + k).name(),
                });
            }
        }
        // Q' [A_o | e] by applying the Householder reflectors to it in place:
        // O(m p t) work and no m x m matrix.
        let mut rotated = ao;
        rotate(&basis, &coeff, &mut rotated);
        let top = rotated.subrows(0, p).to_owned();
        let bottom = rotated.subrows(p, m - p).to_owned();
        Ok(Block {
            touched,
            new: Some(NewBlock {
                r_n,
                top,
                parts: vec![(0, p)],
            }),
            bottom,
        })
    }

    /// The corrections of the touched old parameters and of the new ones that
    /// a block implies, from the marginal cofactors of the touched parameters
    /// alone (no update of Q). Used to iterate the linearization point.
    fn local_corrections(
        &self,
        block: &Block,
        cache: &mut Option<(Vec<usize>, Mat<f64>)>,
        context: &str,
    ) -> Result<(Vec<f64>, Vec<f64>)> {
        let t = block.touched.len();
        let r = block.bottom.nrows();
        let mut d_t = Mat::<f64>::zeros(t, 1);
        if r > 0 && t > 0 {
            let c = block.bottom.subcols(0, t);
            let l_b = block.bottom.subcols(t, 1);
            // Q does not change between the linearization points of one
            // traverse, nor (but for a coefficient that falls to zero)
            // the parameters the rows touch: the block is read once.
            if cache
                .as_ref()
                .is_none_or(|(touched, _)| *touched != block.touched)
            {
                *cache = Some((block.touched.clone(), self.cofactor_block(&block.touched)));
            }
            let q_tt = &cache.as_ref().expect("just read").1;
            // G' = Q_TT C' (t x r) and the innovation cofactor I + C G'.
            let (gt, m) = match SparseRows::of(c) {
                Some(sc) => {
                    let gt = sc.times_transpose(t, |k| q_tt.col_as_slice(k));
                    let m = sc.innovation(&gt, |k| k);
                    (gt, m)
                }
                None => {
                    let g = c * q_tt; // r x t
                    let m = innovation_cofactor(g.as_ref(), c);
                    (g.transpose().to_owned(), m)
                }
            };
            let l = innovation_factor(m).ok_or_else(|| AdjustmentError::NotPositiveDefinite {
                context: format!("innovation matrix of `{context}`"),
            })?;
            let mut y = l_b.to_owned();
            solve_lower_triangular_in_place(l.as_ref(), y.as_mut(), Par::Seq);
            solve_upper_triangular_in_place(l.transpose(), y.as_mut(), Par::Seq);
            matmul(
                d_t.as_mut(),
                Accum::Replace,
                gt.as_ref(),
                y.as_ref(),
                -1.0,
                Par::Seq,
            );
        }
        let d_n = match &block.new {
            Some(new) => new_corrections(
                &new.r_n,
                &new.top,
                d_t.col(0).iter().copied().collect::<Vec<_>>().as_slice(),
            ),
            None => Vec::new(),
        };
        Ok((d_t.col(0).iter().copied().collect(), d_n))
    }

    /// Steps 4 to 6 of DESIGN.md section 5 on an eliminated block, but
    /// where the caller drops parameters ([`Dropped`]): `Q` stays stale at
    /// the old ones when the block has no new parameters or those are
    /// dropped too, and of dropped new ones only the estimates are
    /// appended.
    fn commit(&mut self, block: Block, context: &str, dropped: &Dropped) -> Result<Absorbed> {
        let Block {
            touched,
            new,
            bottom,
        } = block;
        let r = bottom.nrows();
        let stale = if new.is_none() || dropped.new_stations {
            dropped.old.clone()
        } else {
            0..0
        };
        // Step 4: gain-form update of the old parameters with the bottom block.
        let (increment, d_o) = self.update_old(&touched, &bottom, context, stale)?;
        // Step 5: append the new parameters from the top block.
        if let Some(new) = new {
            if dropped.new_stations {
                let d_t: Vec<f64> = touched.iter().map(|&i| d_o[i]).collect();
                let d_n = new_corrections(&new.r_n, &new.top, &d_t);
                self.x.extend_from_slice(&d_n);
            } else {
                self.append_new(&touched, &d_o, &new);
            }
        }
        self.vtpv += increment;
        Ok(Absorbed {
            vtpv: increment,
            dof: r,
        })
    }

    /// Step 4 of DESIGN.md section 5: the gain-form update of x and Q with
    /// the bottom block `[C | l_b]` on the `touched` old parameters, `Q`
    /// left stale at the rows and columns `dropped`. Returns the v'Pv
    /// increment and the corrections of the old parameters (all of them).
    fn update_old(
        &mut self,
        touched: &[usize],
        bottom: &Mat<f64>,
        context: &str,
        dropped: std::ops::Range<usize>,
    ) -> Result<(f64, Vec<f64>)> {
        let u_old = self.x.len();
        let t = touched.len();
        let r = bottom.nrows();
        let mut increment = 0.0;
        let mut d_o = vec![0.0; u_old];
        if r > 0 {
            let c = bottom.subcols(0, t);
            let l_b = bottom.col(t);
            if t == 0 {
                increment = l_b.squared_norm_l2();
            } else {
                let flops = 2.0 * (r * t * u_old) as f64;
                // G' = Q C' (u_old x r): the columns of Q at the touched
                // parameters times C', sparse where C is; then the
                // innovation cofactor I + C Q_TT C' from its rows `touched`.
                let (mut gt, m) = self.with_gathered_columns(touched, |q_t| {
                    match SparseRows::of(c) {
                        Some(sc) => {
                            let gt = sc.times_transpose(u_old, |k| column(q_t, k));
                            let m = sc.innovation(&gt, |k| touched[k]);
                            (gt, m)
                        }
                        None => {
                            let mut gt = Mat::<f64>::zeros(u_old, r);
                            matmul(
                                gt.as_mut(),
                                Accum::Replace,
                                q_t,
                                c.transpose(),
                                1.0,
                                par_for(flops),
                            );
                            let g_t = Mat::from_fn(r, t, |i, k| gt[(touched[k], i)]); // C Q_TT
                            let m = innovation_cofactor(g_t.as_ref(), c);
                            (gt, m)
                        }
                    }
                });
                let l =
                    innovation_factor(m).ok_or_else(|| AdjustmentError::NotPositiveDefinite {
                        context: format!("innovation matrix of `{context}`"),
                    })?;
                let l = l.as_ref();
                let mut z = l_b.to_owned().as_mat().to_owned();
                solve_lower_triangular_in_place(l, z.as_mut(), Par::Seq);
                solve_lower_triangular_in_place(l, gt.as_mut().transpose_mut(), par_for(flops));
                // gt now holds W' = (L^-1 C Q)'.
                if !all_finite(gt.as_ref()) || !all_finite(z.as_ref()) {
                    return Err(AdjustmentError::NotFinite(format!(
                        "update with `{context}`"
                    )));
                }
                increment = z.col(0).squared_norm_l2();
                let mut d = Mat::<f64>::zeros(u_old, 1);
                matmul(
                    d.as_mut(),
                    Accum::Replace,
                    gt.as_ref(),
                    z.as_ref(),
                    -1.0,
                    Par::Seq,
                );
                let kept = u_old - dropped.len();
                self.downdate(
                    gt.as_ref(),
                    dropped,
                    par_for(flops * kept as f64 / t as f64 / 2.0),
                );
                for ((xi, di), &dk) in self.x.iter_mut().zip(d_o.iter_mut()).zip(d.col(0).iter()) {
                    *xi += dk;
                    *di = dk;
                }
            }
        }

        Ok((increment, d_o))
    }

    /// The system parameters of traverse `id` join the old parameters with
    /// their prior (the first half of [`DenseSolution::push_parameters`]).
    pub(crate) fn push_system_parameters(&mut self, model: &ModelConfig, id: &str) {
        let u_old = self.params.len();
        let sys = self.params.push_traverse(id);
        self.grow(u_old + 5);
        for p in SystemParameter::ALL {
            let i = sys + p.offset();
            self.q[(i, i)] = system_prior_sigma(model, p).powi(2);
        }
    }

    /// Step 1 of DESIGN.md section 5: the traverse's system parameters join
    /// the old parameters with their prior, and its new stations are named
    /// with provisional values from their first observation. Returns the
    /// index of the first new parameter and the new stations.
    fn push_parameters(
        &mut self,
        model: &ModelConfig,
        traverse: &Traverse,
    ) -> (usize, Vec<String>) {
        self.push_system_parameters(model, &traverse.id);
        let first_new = self.params.len();
        let mut new_stations = Vec::new();
        for p in &traverse.points {
            if self.params.station(&p.station).is_none() {
                self.params.push_station(&p.station, p.lat, p.lon);
                new_stations.push(p.station.clone());
            }
        }
        (first_new, new_stations)
    }

    /// `Q -= W' W` (`w_t` is `W'`, u x r) on the lower triangle, except at
    /// the rows and columns `dropped`: the block before them, the block
    /// after them, and the rectangle between.
    fn downdate(&mut self, w_t: faer::MatRef<'_, f64>, dropped: std::ops::Range<usize>, par: Par) {
        let u = self.q.nrows();
        let (a, b) = if dropped.is_empty() {
            (u, u)
        } else {
            (dropped.start, dropped.end)
        };
        let (head, tail) = (w_t.subrows(0, a), w_t.subrows(b, u - b));
        tri_matmul(
            self.q.as_mut().submatrix_mut(0, 0, a, a),
            BlockStructure::TriangularLower,
            Accum::Add,
            head,
            BlockStructure::Rectangular,
            head.transpose(),
            BlockStructure::Rectangular,
            -1.0,
            par,
        );
        if b < u {
            matmul(
                self.q.as_mut().submatrix_mut(b, 0, u - b, a),
                Accum::Add,
                tail,
                head.transpose(),
                -1.0,
                par,
            );
            tri_matmul(
                self.q.as_mut().submatrix_mut(b, b, u - b, u - b),
                BlockStructure::TriangularLower,
                Accum::Add,
                tail,
                BlockStructure::Rectangular,
                tail.transpose(),
                BlockStructure::Rectangular,
                -1.0,
                par_for(((u - b) * (u - b) * w_t.ncols()) as f64),
            );
        }
    }

    /// Step 5 of DESIGN.md section 5: appends the new parameters from the
    /// top block `[B | l_t]` and `R_n`, given the old parameters' corrections
    /// `d_o` (Q already updated).
    fn append_new(&mut self, touched: &[usize], d_o: &[f64], new: &NewBlock) {
        let NewBlock { r_n, top, parts } = new;
        let u_old = self.x.len();
        let t = touched.len();
        let p = r_n.nrows();
        let d_t: Vec<f64> = touched.iter().map(|&i| d_o[i]).collect();
        let d_n = new_corrections(r_n, top, &d_t);
        // B's columns that are not zero: after an elimination in parts, the
        // top rows of a part carry only the old parameters its rows touch
        // (a new station's rows: its traverse's system parameters and
        // origin), not the stations the traverse crosses.
        let nonzero: Vec<usize> = (0..t)
            .filter(|&k| top.col(k).iter().any(|v| *v != 0.0))
            .collect();
        let b = Mat::from_fn(p, nonzero.len(), |a, c| top[(a, nonzero[c])]);
        let rows: Vec<usize> = nonzero.iter().map(|&k| touched[k]).collect();
        // The updated Q_oo's columns at B's (u_old x |B's columns|):
        // Q_no = -R^-1 B Q_oo(T, :), and Q_TT.
        let (mut q_no, q_tt) = self.with_gathered_columns(&rows, |q_t| {
            let mut q_no = Mat::<f64>::zeros(p, u_old);
            matmul(
                q_no.as_mut(),
                Accum::Replace,
                b.as_ref(),
                q_t.transpose(),
                -1.0,
                par_for((2 * p * rows.len() * u_old) as f64),
            );
            let q_tt = Mat::from_fn(rows.len(), rows.len(), |a, k| q_t[(rows[a], k)]);
            (q_no, q_tt)
        });
        solve_r(r_n, parts, q_no.as_mut());
        // Q_nn = R^-1 (I + B Q_TT B') R^-T
        let bq = &b * &q_tt;
        let mut s = Mat::<f64>::identity(p, p);
        matmul(
            s.as_mut(),
            Accum::Add,
            bq.as_ref(),
            b.transpose(),
            1.0,
            Par::Seq,
        );
        solve_r(r_n, parts, s.as_mut());
        let mut q_nn = s.transpose().to_owned();
        solve_r(r_n, parts, q_nn.as_mut());
        self.grow(u_old + p);
        for col in 0..u_old {
            self.q.col_as_slice_mut(col)[u_old..u_old + p].copy_from_slice(q_no.col_as_slice(col));
        }
        for col in 0..p {
            for row in col..p {
                self.q[(u_old + row, u_old + col)] = 0.5 * (q_nn[(row, col)] + q_nn[(col, row)]);
            }
        }
        self.x[u_old..u_old + p].copy_from_slice(&d_n);
    }

    /// Columns `idx` of the full symmetric Q (u x idx.len()), gathered from
    /// its lower triangle: each from its own column below the diagonal and
    /// its row above it.
    #[cfg(test)]
    fn gather_columns(&self, idx: &[usize]) -> Mat<f64> {
        self.with_gathered_columns(idx, |q| q.to_owned())
    }

    /// `f` of [`DenseSolution::gather_columns`]'s matrix, gathered into a
    /// buffer the thread keeps for its next call when it is at most
    /// [`GATHERED_KEPT_BYTES`]: a fresh block above glibc's mmap threshold
    /// (1 MiB, [`crate::heap`]) is mapped and faulted in page by page: a
    /// reverse run at u = 5,810 (314 of 630 junction columns, 1.6 MB)
    /// gathered in 1.0 to 1.3 ms in the server that way, in 0.3 to 0.6 ms
    /// from the kept buffer (the same copies). The buffer is taken out while
    /// `f` runs, so a call that `f` makes on the same thread (rayon may
    /// run another task there) gets a fresh one.
    fn with_gathered_columns<R>(&self, idx: &[usize], f: impl FnOnce(MatRef<'_, f64>) -> R) -> R {
        let (u, t) = (self.q.nrows(), idx.len());
        let mut buf = GATHERED.with(|b| std::mem::take(&mut *b.borrow_mut()));
        buf.clear();
        buf.reserve(u * t);
        for &j in idx {
            buf.extend((0..j).map(|c| self.q[(j, c)]));
            buf.extend_from_slice(&self.q.col_as_slice(j)[j..u]);
        }
        let out = f(MatRef::from_column_major_slice(&buf, u, t));
        if 8 * buf.capacity() <= GATHERED_KEPT_BYTES {
            GATHERED.with(|b| *b.borrow_mut() = buf);
        }
        out
    }
}

/// Largest gathered block ([`DenseSolution::with_gathered_columns`]) a
/// thread keeps for its next call: 16 MiB, two rayon threads' worth well
/// inside the 1 GiB a 100,000-parameter server may take. Larger ones are
/// allocated each time; their products cost far more than the mapping.
const GATHERED_KEPT_BYTES: usize = 16 << 20;

thread_local! {
    /// The buffer of [`DenseSolution::with_gathered_columns`].
    static GATHERED: std::cell::RefCell<Vec<f64>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// Column k of a column-major matrix view as a slice.
fn column(m: MatRef<'_, f64>, k: usize) -> &[f64] {
    m.col(k)
        .try_as_col_major()
        .expect("a gathered column is contiguous")
        .as_slice()
}

/// The dense form's side of the batch adjustment ([`crate::core::batch`]): the
/// whole normal matrix and its Cholesky factor; `Q` is the inverse of the
/// last one.
#[derive(Debug, Clone, Copy)]
pub(crate) struct DenseNormal;

impl NormalEquations for DenseNormal {
    type Factor = Llt<f64>;
    type Solution = DenseSolution;

    fn solve(
        &self,
        rows: &[ObservationRow],
        params: &ParameterSet,
    ) -> Result<(Vec<f64>, Llt<f64>)> {
        let (n, rhs) = normal_equations(rows, params.len())?;
        let llt = n
            .llt(Side::Lower)
            .map_err(|_| AdjustmentError::NotPositiveDefinite {
                context: "batch normal matrix".into(),
            })?;
        let dx = llt.solve(&rhs);
        Ok((dx.col(0).iter().copied().collect(), llt))
    }

    fn solution(self, llt: Llt<f64>, estimate: Estimate) -> DenseSolution {
        let Estimate {
            params,
            x,
            vtpv,
            n1,
            n2,
        } = estimate;
        let q = llt.inverse();
        DenseSolution {
            params,
            x,
            capacity: q.nrows(),
            q,
            vtpv,
            n1,
            n2,
        }
    }
}

/// Normal matrix A'PA + P2 and right-hand side A'P L of whitened rows.
fn normal_equations(rows: &[ObservationRow], u: usize) -> Result<(Mat<f64>, Mat<f64>)> {
    let mut n = Mat::<f64>::zeros(u, u);
    let mut rhs = Mat::<f64>::zeros(u, 1);
    normal_entries(rows, &mut rhs, |i, j, v| n[(i, j)] += v)?;
    Ok((n, rhs))
}

/// A block of whitened rows after the elimination of its new parameters.
struct Block {
    /// Old parameters the rows touch, ascending.
    touched: Vec<usize>,
    /// `R_n` and the top rows `[B | l_t]`, when there are new parameters.
    new: Option<NewBlock>,
    /// The bottom rows `[C | l_b]`, unit weight.
    bottom: Mat<f64>,
}

/// What the elimination of a block's new parameters leaves about them.
struct NewBlock {
    /// `R_n` (p x p, upper triangular, block diagonal over `parts`).
    r_n: Mat<f64>,
    /// The top rows `[B | l_t]` (p x (t + 1)).
    top: Mat<f64>,
    /// The column ranges `[start, end)` that no row ties together, in
    /// order: `R_n` is zero outside their diagonal blocks.
    parts: Vec<(usize, usize)>,
}

/// Whether a pivot of `R_n` (absolute) leaves its new parameter
/// undetermined: not a number, or at most 1e-10 of the largest column norm
/// `scale` of the new columns. The one QR and the elimination in parts
/// test their pivots alike.
fn weak_pivot(pivot: f64, scale: f64) -> bool {
    pivot.is_nan() || pivot <= 1e-10 * scale
}

/// `R_n^-1 Y` in place, part by part (`R_n` is block diagonal over them).
fn solve_r(r_n: &Mat<f64>, parts: &[(usize, usize)], mut y: faer::MatMut<'_, f64>) {
    let n = y.ncols();
    for &(c0, c1) in parts {
        let w = c1 - c0;
        solve_upper_triangular_in_place(
            r_n.as_ref().submatrix(c0, c0, w, w),
            y.as_mut().subrows_mut(c0, w),
            par_for((w * w * n) as f64),
        );
    }
}

/// Householder reflectors `(basis, coeff)` of [`householder_qr`] applied
/// to `b` from the left, transposed: `Q' b` in place, with no m x m matrix.
fn rotate(basis: &Mat<f64>, coeff: &Mat<f64>, b: &mut Mat<f64>) {
    let scratch = faer::linalg::householder::apply_block_householder_sequence_transpose_on_the_left_in_place_scratch::<f64>(
        b.nrows(),
        coeff.nrows(),
        b.ncols(),
    );
    let mut buffer = faer::dyn_stack::MemBuffer::new(scratch);
    faer::linalg::householder::apply_block_householder_sequence_transpose_on_the_left_in_place_with_conj(
        basis.as_ref(),
        coeff.as_ref(),
        faer::Conj::No,
        b.as_mut(),
        Par::Seq,
        faer::dyn_stack::MemStack::new(&mut buffer),
    );
}

/// The elimination of a block's new parameters part by part, when no row
/// ties the new parameters of two parts together: `(R_n, top, parts)` and
/// the bottom rows, or `None` for the one QR of the whole block (a single
/// part, or a part with too few rows or a pivot too small, which that QR
/// then reports as it always has).
///
/// With the diagonal model each new station's rows touch it alone of the
/// new parameters, so its two columns are a part: the QR of a direct run
/// at u = 100,364 (668 x 446, dense) cost 12 to 15 ms, three times per
/// traverse, and left every top and bottom row a combination of all 668
/// rows, touching every old parameter any of them touches. Part by part,
/// the top rows of a station touch only its traverse's system parameters
/// and origin, and so does each bottom row of it (the crossings' rows,
/// which touch no new parameter, go to the bottom as they are): the
/// products with them ([`SparseRows`], [`DenseSolution::append_new`]) skip
/// the rest. `scale` is the pivot test's, the largest column norm of `an`.
fn eliminate_in_parts(an: &Mat<f64>, ao: &Mat<f64>, scale: f64) -> Option<(NewBlock, Mat<f64>)> {
    let (m, p) = an.shape();
    let w = ao.ncols();
    // Each row's first and last new column.
    let mut span: Vec<Option<(usize, usize)>> = vec![None; m];
    for j in 0..p {
        for (i, v) in an.col(j).iter().enumerate() {
            if *v != 0.0 {
                span[i] = Some(span[i].map_or((j, j), |(lo, _)| (lo, j)));
            }
        }
    }
    // Parts: the column ranges the rows' spans chain together.
    let mut reach: Vec<Option<usize>> = vec![None; p];
    for &(lo, hi) in span.iter().flatten() {
        reach[lo] = Some(reach[lo].map_or(hi, |h: usize| h.max(hi)));
    }
    let mut parts = Vec::new();
    let mut c0 = 0;
    while c0 < p {
        let mut end = reach[c0]?;
        let mut j = c0 + 1;
        while j <= end {
            if let Some(h) = reach[j] {
                end = end.max(h);
            }
            j += 1;
        }
        parts.push((c0, end + 1));
        c0 = end + 1;
    }
    if parts.len() < 2 {
        return None;
    }
    let mut members: Vec<Vec<usize>> = vec![Vec::new(); parts.len()];
    let mut free = Vec::new();
    for (i, s) in span.iter().enumerate() {
        match s {
            Some((lo, _)) => {
                let part = parts.partition_point(|&(_, c1)| c1 <= *lo);
                members[part].push(i);
            }
            None => free.push(i),
        }
    }
    let mut r_n = Mat::<f64>::zeros(p, p);
    let mut top = Mat::<f64>::zeros(p, w);
    let mut bottom = Mat::<f64>::zeros(m - p, w);
    let mut next = 0;
    for (&(c0, c1), rows) in parts.iter().zip(&members) {
        let width = c1 - c0;
        if rows.len() < width {
            return None;
        }
        let a = Mat::from_fn(rows.len(), width, |i, j| an[(rows[i], c0 + j)]);
        let (basis, coeff) = householder_qr(a);
        for k in 0..width {
            let pivot = basis[(k, k)].abs();
            if weak_pivot(pivot, scale) {
                return None;
            }
            for i in 0..=k {
                r_n[(c0 + i, c0 + k)] = basis[(i, k)];
            }
        }
        let mut b = Mat::from_fn(rows.len(), w, |i, j| ao[(rows[i], j)]);
        rotate(&basis, &coeff, &mut b);
        top.subrows_mut(c0, width).copy_from(b.subrows(0, width));
        let below = rows.len() - width;
        bottom
            .subrows_mut(next, below)
            .copy_from(b.subrows(width, below));
        next += below;
    }
    for &i in &free {
        bottom.row_mut(next).copy_from(ao.row(i));
        next += 1;
    }
    debug_assert_eq!(next, m - p);
    Some((NewBlock { r_n, top, parts }, bottom))
}

/// `d_n = -R_n^-1 (B d_T + l_t)` from the top rows `[B | l_t]`.
fn new_corrections(r_n: &Mat<f64>, top: &Mat<f64>, d_t: &[f64]) -> Vec<f64> {
    let p = r_n.nrows();
    let t = d_t.len();
    let mut rhs = Mat::from_fn(p, 1, |row, _| {
        top[(row, t)] + (0..t).map(|k| top[(row, k)] * d_t[k]).sum::<f64>()
    });
    solve_upper_triangular_in_place(r_n.as_ref(), rhs.as_mut(), Par::Seq);
    rhs.col(0).iter().map(|v| -v).collect()
}

/// The Householder QR of `a` (m x p, m >= p) in place: `a`'s upper
/// triangle becomes `R`, its strictly lower part the reflectors' essential
/// parts (the unit diagonal is implied, as faer's Householder sequences
/// read it), beside the block coefficients.
///
/// On one thread: faer's `Mat::qr` factors on the global parallelism, and
/// on this machine that was slower at every size a traverse makes (median
/// of 21, two threads against one: 4.1 against 0.36 ms at 170 x 165, 14.3
/// against 3.5 at 660 x 325, 26.1 against 24.4 at 1300 x 645). At
/// u = 5,810 the parallel factorization had been about half of the update.
pub(crate) fn householder_qr(mut a: Mat<f64>) -> (Mat<f64>, Mat<f64>) {
    use faer::linalg::qr::no_pivoting::factor;
    let (m, p) = a.shape();
    let block_size = factor::recommended_block_size::<f64>(m, p);
    let mut coeff = Mat::<f64>::zeros(block_size, m.min(p));
    let scratch =
        factor::qr_in_place_scratch::<f64>(m, p, block_size, Par::Seq, faer::Spec::default());
    let mut buffer = faer::dyn_stack::MemBuffer::new(scratch);
    factor::qr_in_place(
        a.as_mut(),
        coeff.as_mut(),
        Par::Seq,
        faer::dyn_stack::MemStack::new(&mut buffer),
        faer::Spec::default(),
    );
    (a, coeff)
}

fn all_finite(m: faer::MatRef<'_, f64>) -> bool {
    (0..m.ncols()).all(|j| m.col(j).iter().all(|v| v.is_finite()))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A solution whose `Q` is `n x n` with entries from `f` in both
    /// triangles, reserved for `cap`.
    fn solution(n: usize, cap: usize, f: impl Fn(usize, usize) -> f64) -> DenseSolution {
        let mut d = DenseSolution::default();
        d.grow(cap);
        d.q.truncate(n, n);
        d.x.truncate(n);
        for j in 0..n {
            for i in 0..n {
                d.q[(i, j)] = f(i, j);
            }
        }
        d
    }

    /// A clone into the buffer a dropped solution left copies the lower
    /// triangle exactly and leaves zeros above it, whatever the buffer held.
    #[test]
    fn a_clone_into_a_recycled_buffer_is_exact() {
        let n = SpareBuffer::MIN_CAPACITY + 3;
        drop(solution(n + 40, n + 40, |_, _| f64::NAN));
        let original = solution(n, n, |i, j| (i * 7 + j) as f64 * 0.5);
        for _ in 0..2 {
            let copy = original.clone();
            assert_eq!(copy.q.nrows(), n);
            for j in 0..n {
                for i in 0..n {
                    let want = if i >= j { original.q[(i, j)] } else { 0.0 };
                    assert_eq!(copy.q[(i, j)].to_bits(), want.to_bits(), "({i}, {j})");
                }
            }
        }
    }

    /// The largest |entry| of `a - b`, over the largest |entry| of `b`.
    fn relative_gap(a: faer::MatRef<'_, f64>, b: faer::MatRef<'_, f64>) -> f64 {
        let mut gap: f64 = 0.0;
        let mut size: f64 = 0.0;
        for j in 0..b.ncols() {
            for i in 0..b.nrows() {
                gap = gap.max((a[(i, j)] - b[(i, j)]).abs());
                size = size.max(b[(i, j)].abs());
            }
        }
        gap / size
    }

    /// A pseudo-random value in [-1, 1) from two indices (no generator
    /// needed for a fixed test matrix).
    fn value(i: usize, j: usize) -> f64 {
        let h = (i as u64 * 2_654_435_761 + j as u64 * 40_503 + 12_345) % 1_000_003;
        h as f64 / 500_001.5 - 1.0
    }

    /// The product in parts is the one loop's product in other sums: equal
    /// to rounding. Each entry sums n products of order one, so 1e-13 of
    /// the largest |entry| of `Q` times `n` bounds a few hundred roundings;
    /// an upper triangle of NaN shows that only the lower one is read. The
    /// sizes cover every remainder of the four sums, ranges that are empty
    /// (n below the number of parts) and none at all.
    #[test]
    fn the_product_in_parts_is_the_one_loops_product() {
        for n in [0, 1, 2, 3, 5, 8, 13, 64, 131] {
            let d = solution(n, n, |i, j| if i >= j { value(i, j) } else { f64::NAN });
            let g: Vec<f64> = (0..n).map(|i| value(i, n)).collect();
            let want = d.cofactor_product(&g);
            let got = d.cofactor_product_in_parts(&g);
            assert_eq!(got.len(), n);
            for (a, b) in got.iter().zip(&want) {
                assert!(
                    (a - b).abs() <= 1e-13 * n as f64,
                    "n = {n}: {a} against {b}"
                );
            }
        }
    }

    /// The gathered columns are exact copies of the symmetric Q's columns,
    /// whatever the order of the indices, also from a buffer an earlier
    /// gather of another shape left (the upper triangle holds NaN: only the
    /// lower one is read).
    #[test]
    fn gathered_columns_are_the_full_matrix_columns() {
        for u in [1, 7, 70, 300] {
            let d = solution(u, u, |i, j| if i >= j { value(i, j) } else { f64::NAN });
            let full = |i: usize, j: usize| value(i.max(j), i.min(j));
            let sets: [Vec<usize>; 4] = [
                (0..u).collect(),
                (0..u).rev().step_by(3).collect(),
                vec![u - 1, 0, u / 2],
                Vec::new(),
            ];
            for idx in sets {
                let got = d.gather_columns(&idx);
                assert_eq!(got.shape(), (u, idx.len()));
                for (k, &j) in idx.iter().enumerate() {
                    for i in 0..u {
                        assert_eq!(
                            got[(i, k)].to_bits(),
                            full(i, j).to_bits(),
                            "u {u} ({i}, {j})"
                        );
                    }
                }
            }
        }
    }

    /// The sparse products equal the dense ones they replace, to rounding
    /// (each entry is a sum of at most nine terms of order one, so 1e-13 of
    /// the largest entry is a hundred roundings).
    #[test]
    fn sparse_rows_products_equal_the_dense_ones() {
        let (r, t, n) = (40, 30, 50);
        let c = Mat::from_fn(r, t, |i, k| {
            if (i * 7 + k * 3) % 11 == 0 || k == i % t {
                value(i, k)
            } else {
                0.0
            }
        });
        let sc = SparseRows::of(c.as_ref()).expect("sparse enough");
        let m = Mat::from_fn(n, t, value);
        let got = sc.times_transpose(n, |k| m.col_as_slice(k));
        let want = &m * c.transpose();
        assert!(relative_gap(got.as_ref(), want.as_ref()) < 1e-13);
        // With a symmetric M = Q_TT (t x t) the innovation cofactor.
        let q = Mat::from_fn(t, t, |a, b| value(a.min(b), a.max(b)));
        let gt = sc.times_transpose(t, |k| q.col_as_slice(k));
        let got = sc.innovation(&gt, |k| k);
        let g = &c * &q;
        let want = innovation_cofactor(g.as_ref(), c.as_ref());
        for j in 0..r {
            for i in j..r {
                assert!((got[(i, j)] - want[(i, j)]).abs() < 1e-12, "({i}, {j})");
            }
        }
        // A dense C is left to the dense products.
        assert!(SparseRows::of(m.as_ref()).is_none());
    }

    /// The elimination in parts is an orthogonal transformation of the
    /// block as the one QR of it is: `R' R = A_n' A_n`, `R' top = A_n' A_o`
    /// and `top' top + bottom' bottom = A_o' A_o` (Q orthogonal), to
    /// rounding of sums of a few terms of order one.
    #[test]
    fn an_elimination_in_parts_is_an_orthogonal_transformation() {
        // Five parts of two columns, three rows each, and four rows that
        // touch no new column.
        let (parts, per, free, w) = (5, 3, 4, 6);
        let m = parts * per + free;
        let p = 2 * parts;
        let an = Mat::from_fn(m, p, |i, j| {
            if i < parts * per && i / per == j / 2 {
                value(i, j) + if (i % per) == (j % 2) { 2.0 } else { 0.0 }
            } else {
                0.0
            }
        });
        let ao = Mat::from_fn(m, w, |i, j| value(i + 100, j));
        let (new, bottom) = eliminate_in_parts(&an, &ao, 1.0).expect("five parts");
        assert_eq!(new.parts.len(), parts);
        assert_eq!(bottom.nrows(), m - p);
        let rtr = new.r_n.transpose() * &new.r_n;
        assert!(relative_gap(rtr.as_ref(), (an.transpose() * &an).as_ref()) < 1e-13);
        let rt_top = new.r_n.transpose() * &new.top;
        assert!(relative_gap(rt_top.as_ref(), (an.transpose() * &ao).as_ref()) < 1e-13);
        let gram = new.top.transpose() * &new.top + bottom.transpose() * &bottom;
        assert!(relative_gap(gram.as_ref(), (ao.transpose() * &ao).as_ref()) < 1e-13);
        // R is upper triangular.
        for j in 0..p {
            for i in j + 1..p {
                assert_eq!(new.r_n[(i, j)], 0.0);
            }
        }
        // One part (every row ties all new columns) is the one QR's.
        let dense = Mat::from_fn(m, p, |i, j| value(i, j + 7));
        assert!(eliminate_in_parts(&dense, &ao, 1.0).is_none());
    }

    /// A crossing route whose new stations are dropped right after
    /// ([`Dropped::new_stations`]): the same estimates, bit for bit, and
    /// the same `Q` over the old parameters and the new system parameters,
    /// which is all it has.
    #[test]
    fn an_update_that_drops_its_new_stations_appends_their_estimates_only() {
        use crate::core::survey::test_traverses::{crossing_route_stations, traverse};
        let model = ModelConfig::default();
        let [north, east] = crossing_route_stations();
        let mut before = DenseSolution::default();
        before
            .add_traverse_dense(&model, &traverse("R1", 14, &north))
            .expect("an accepted traverse");
        let east = traverse("R2", 16, &east);
        let mut whole = before.clone();
        whole
            .add_traverse_dense(&model, &east)
            .expect("the whole update");
        let mut part = before.clone();
        let drop = Dropped {
            old: 0..0,
            new_stations: true,
        };
        part.add_traverse_dropping(&model, &east, &drop)
            .expect("the update without the new stations' cofactors");
        let u = whole.x.len();
        let kept = before.x.len() + 5;
        assert_eq!((part.x.len(), part.params.len()), (u, u));
        assert_eq!(part.q.nrows(), kept, "six new stations without rows of Q");
        assert_eq!(u, kept + 12);
        for i in 0..u {
            assert_eq!(part.x[i].to_bits(), whole.x[i].to_bits(), "x[{i}]");
        }
        for j in 0..kept {
            for i in j..kept {
                assert_eq!(
                    part.q[(i, j)].to_bits(),
                    whole.q[(i, j)].to_bits(),
                    "({i}, {j})"
                );
            }
        }
        assert_eq!(part.vtpv.to_bits(), whole.vtpv.to_bits());
    }

    /// A reverse run whose visited stations the caller drops leaves their
    /// rows and columns of `Q` as they were, and everything else as the
    /// whole update makes it: the same estimate (the corrections are formed
    /// from every row either way), the same cofactors to rounding.
    #[test]
    fn an_update_that_drops_stations_leaves_the_rest_as_the_whole_one() {
        use crate::core::survey::test_traverses::{crossing_route_stations, traverse};
        let model = ModelConfig::default();
        let [north, east] = crossing_route_stations();
        let mut before = DenseSolution::default();
        for t in [traverse("R1", 14, &north), traverse("R2", 16, &east)] {
            before
                .add_traverse_dense(&model, &t)
                .expect("an accepted traverse");
        }
        let reverse: Vec<(String, f64, f64)> = north.iter().rev().cloned().collect();
        let reverse = traverse("R1-R", 18, &reverse);
        // N0 to N6 follow R1's system parameters; the reverse run starts at
        // N7, which stays.
        let n0 = before.params.station("N0").expect("N0");
        let n7 = before.params.station("N7").expect("N7");
        assert_eq!(n7, n0 + 14);
        let dropped = n0..n7;
        let mut whole = before.clone();
        whole
            .add_traverse_dense(&model, &reverse)
            .expect("the whole update");
        let mut part = before.clone();
        let drop = Dropped {
            old: dropped.clone(),
            new_stations: false,
        };
        part.add_traverse_dropping(&model, &reverse, &drop)
            .expect("the update without N0 to N6");
        let u = whole.x.len();
        assert_eq!(part.x.len(), u);
        for i in 0..u {
            assert_eq!(part.x[i].to_bits(), whole.x[i].to_bits(), "x[{i}]");
        }
        let u_before = before.x.len();
        let (mut gap, mut moved): (f64, f64) = (0.0, 0.0);
        for j in 0..u {
            for i in j..u {
                let scale = (whole.q[(i, i)] * whole.q[(j, j)]).sqrt();
                if dropped.contains(&i) || dropped.contains(&j) {
                    // Stale: as before the update (the new system
                    // parameters' prior has no cross terms).
                    let was = if i < u_before { before.q[(i, j)] } else { 0.0 };
                    assert_eq!(part.q[(i, j)].to_bits(), was.to_bits(), "({i}, {j})");
                    if i < u_before {
                        moved = moved.max((whole.q[(i, j)] - before.q[(i, j)]).abs() / scale);
                    }
                } else {
                    gap = gap.max((part.q[(i, j)] - whole.q[(i, j)]).abs() / scale);
                }
            }
        }
        // The same sums, blocked differently: rounding, far below 1e-12 of
        // the entries' scale.
        assert!(gap < 1e-12, "{gap}");
        // The second run of the route halves its stations' variances and
        // more: the stale entries are not what the update makes of them.
        assert!(moved > 0.1, "{moved}");
    }
}
