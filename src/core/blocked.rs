//! Helmert blocking: the sequential and batch engines for large networks.
//!
//! Every observation row of an area survey ties one station to its
//! traverse's origin and five system parameters ([`crate::core::observation`]).
//! Call the system parameters and the origins the *junction* parameters and
//! every other station *inner*: no row ever ties two inner stations
//! together. Ordered inner stations first, the normal matrix is block
//! diagonal over them, and eliminating them leaves a dense system over the
//! junctions alone. That is the ordering of Helmert's blocking method for
//! continental networks, and the one a fill-reducing ordering finds for this
//! structure.
//!
//! With correlated observations (DESIGN.md section 8) a traverse's whitened
//! rows tie all of its stations together, so the inner parameters come in
//! *groups*: sets of inner stations that rows tie together, no row touching
//! inner stations of two groups. With the diagonal model every group is one
//! station. A blocked solution keeps
//!
//! - the dense cofactor matrix `Q_JJ` of the junctions, and
//! - for each group g its conditional given them: information `N_gg` (dense,
//!   2 x 2 for one station), coupling `N_gJ` and gain `G_g = N_gg^-1 N_gJ`,
//!   so that `x_g = x_g* - G_g (x_J - x_J*)`.
//!
//! Every cofactor follows exactly, by the Takahashi recurrence on this
//! ordering:
//!
//! ```text
//! Q_gJ = -G_g Q_JJ,    Q_gh = delta_gh N_gg^-1 + G_g Q_JJ G_h'.
//! ```
//!
//! A traverse arrives: each group it visits is *promoted* into the junction
//! set with its exact marginal and cross cofactors; the dense engine
//! ([`crate::core::dense`]) absorbs the traverse in the junction space
//! exactly as it would in the full one; then every station of the traverse
//! but its origin, and the rest of the promoted groups, are *demoted* again,
//! grouped as the rows and the old groups tie them, each group's
//! information the old one plus the rows'. The update costs what the dense
//! one costs at the size of the junction set (u_J^2 k instead of u^2 k),
//! and the memory is u_J^2 instead of u^2; with the diagonal model u_J is
//! the five parameters of each traverse plus two per origin, a few per cent
//! of u in an area survey.
//!
//! When that costs more than the alternative, nothing is promoted: the
//! rows touch a few junctions c and the visited groups, whose conditionals
//! depend on the junctions through c alone, so every other junction is
//! independent of the rows given `x_c`. The dense engine then absorbs the
//! traverse in a small solution over c, the groups and the new parameters,
//! and the junction set follows through its regression on `x_c`
//! (`Blocks::absorb_local`): a rank-|c| update of `Q_JJ` at its size,
//! where the promoted update has the rank of the traverse's redundant rows
//! on `Q_JJ` grown by the groups (a reverse run of a route: 107 against
//! about 230 at u_J = 5,260). On the promoted path every promoted station
//! but the traverse's origin is demoted right after the update, which
//! reads only their estimates: when the traverse brings no new station (a
//! reverse run), the update leaves their rows and columns of `Q_JJ` stale
//! and forms its rank-r product on the rest alone
//! (`DenseSolution::add_traverse_dropping`).
//!
//! A reverse run (no new station; with the diagonal model every station
//! it visits is a junction or a group of one) takes a third path, with
//! no promotion at all (child module `marginal`): each visited station
//! is eliminated from its two rows through its conditional, the rows that
//! are left touch the junctions alone, and those that touch the same
//! junctions are compressed together, so that `Q_JJ` takes a rank-118
//! update at u = 21,620 where the promoted path took one of rank 308 on
//! the junction set grown by 306 parameters. The stations are then
//! settled as the promoted path settles them.
//!
//! With correlated rows a traverse that visits only a few stations of an
//! old group (a crossing route visits one station of each route it
//! crosses) would merge the groups into one ever larger group. Instead the
//! stations it shares with such a group are *split* off it for good: they
//! become junctions (their exact cofactors appended to `Q_JJ`), and the
//! group keeps the rest, now conditioned on them too (its coupling gains
//! the information entries between the two parts). A traverse that visits
//! at least half of a group's stations (the reverse run of a route) joins
//! it. In an area survey the crossings become junctions and each route's
//! other stations one group.
//!
//! [`BlockedSolution`] is this form of a [`crate::core::solution::Solution`]: the
//! global estimate and counts beside [`Blocks`], whose junction solution is
//! a [`DenseSolution`] ([`crate::core::dense`], which knows nothing of blocks).
//! The groups are kept by key with a flat copy in key order for the passes
//! over all of them (child module `groups`). The blocked normal equations
//! of the batch adjustment are in the child module `normal`; the
//! Gauss-Newton driver that iterates them is [`crate::core::batch`]'s. This module imports [`crate::core::factors`] and
//! [`crate::core::dense`], and no module above it.

mod codec;
mod groups;
mod marginal;
mod normal;
mod ties;

use groups::{FlatGroups, Groups};
use ties::Ties;

pub(crate) use normal::BlockedNormal;

use crate::core::dense::{Absorbed, DenseSolution, Dropped, TraverseUpdate, par_for};
use crate::core::error::{AdjustmentError, Result};
use crate::core::factors::{root_weight, weight};
use crate::core::observation::{ObservationRow, constraint_rows};
use crate::core::params::{Component, ParamKey, ParameterSet, SystemParameter};
use crate::core::{
    model::ModelConfig,
    survey::{ControlPoint, Traverse},
};
use faer::linalg::matmul::matmul;
use faer::linalg::matmul::triangular::{BlockStructure, matmul as tri_matmul};
use faer::linalg::solvers::{DenseSolveCore, Solve};
use faer::{Accum, Mat, MatRef, Par, Side};
use rayon::prelude::*;
use std::collections::{HashMap, HashSet};
use std::sync::Arc;

/// Where a parameter of a blocked solution lives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Place {
    /// In the junction set, at this index of its dense solution.
    Junction(usize),
    /// Local parameter `local` of the group keyed `group` (the global
    /// latitude index of its first station): coordinate c (0 latitude, 1
    /// longitude) of the group's p-th station is local 2p + c.
    Inner { group: usize, local: usize },
}

/// The blocked form of a solution's cofactors (see the module docs).
#[derive(Debug, Clone, Default)]
pub struct Blocks {
    /// Dense solution over the junction parameters only: their estimate and
    /// `Q_JJ`. Its parameter set names them as the global one does.
    pub(crate) junctions: DenseSolution,
    /// Place of each global parameter.
    place: Vec<Place>,
    /// Global index of each junction parameter.
    global_of: Vec<usize>,
    /// Conditional of each group, by the global latitude index of its
    /// smallest station; shared, so that cloning a solution (the service
    /// does, per write) copies no group's coupling and gain. With a flat
    /// copy in key order for the passes over every group ([`groups`]).
    groups: Groups,
}

/// A group of inner stations and its conditional given the junctions.
/// Matrices are column-major: entry (a, b) of a k-row matrix at `b * k + a`.
#[derive(Debug, Clone)]
struct Group {
    /// Global latitude index of each station, ascending; the group's key is
    /// the first.
    stations: Vec<usize>,
    /// Information `N_gg` (k x k, k = 2 per station): what the rows of these
    /// stations say about them alone.
    info: Vec<f64>,
    /// `N_gg^-1`, their cofactor were the junctions known (k x k).
    cof: Vec<f64>,
    /// Junction index of each column of the coupling and the gain.
    cols: Vec<usize>,
    /// Coupling `N_gJ` (k x cols): kept so that the conditional can take
    /// more rows when a later traverse visits the group.
    coupling: Vec<f64>,
    /// Gain `G_g = N_gg^-1 N_gJ` (k x cols).
    gain: Vec<f64>,
}

/// `a b`, in parallel as `par` says, as a new matrix.
fn product(a: MatRef<'_, f64>, b: MatRef<'_, f64>, par: Par) -> Mat<f64> {
    let mut c = Mat::<f64>::zeros(a.nrows(), b.ncols());
    matmul(c.as_mut(), Accum::Replace, a, b, 1.0, par);
    c
}

/// The not-positive-definite error of a group's information.
fn not_positive_definite(name: &str) -> AdjustmentError {
    AdjustmentError::NotPositiveDefinite {
        context: format!("conditional information of `{name}`"),
    }
}

impl Group {
    /// The conditional of information `info` and coupling `coupling` (over
    /// the junctions `cols`) of `stations` (ascending); `name` names the
    /// first station's latitude, and is called only for the error.
    fn new(
        stations: Vec<usize>,
        info: Vec<f64>,
        cols: Vec<usize>,
        coupling: Vec<f64>,
        name: impl FnOnce() -> String,
    ) -> Result<Self> {
        let k = 2 * stations.len();
        let nc = cols.len();
        debug_assert!(info.len() == k * k && coupling.len() == k * nc);
        debug_assert!(stations.windows(2).all(|w| w[0] < w[1]));
        let (cof, gain) = if k == 2 {
            // One station: the explicit 2 x 2 inverse.
            let (i00, i10, i01, i11) = (info[0], info[1], info[2], info[3]);
            let det = i00 * i11 - i01 * i10;
            if !(det.is_finite() && det > 0.0 && i00 > 0.0) {
                return Err(not_positive_definite(&name()));
            }
            let c = [[i11 / det, -i01 / det], [-i10 / det, i00 / det]];
            let gain = coupling
                .chunks_exact(2)
                .flat_map(|v| {
                    [
                        c[0][0] * v[0] + c[0][1] * v[1],
                        c[1][0] * v[0] + c[1][1] * v[1],
                    ]
                })
                .collect();
            (vec![c[0][0], c[1][0], c[0][1], c[1][1]], gain)
        } else {
            let n = MatRef::from_column_major_slice(&info, k, k);
            let llt = n
                .llt(Side::Lower)
                .map_err(|_| not_positive_definite(&name()))?;
            let inv = llt.inverse();
            let mut cof = vec![0.0; k * k];
            for b in 0..k {
                for a in b..k {
                    let v = inv[(a, b)];
                    cof[b * k + a] = v;
                    cof[a * k + b] = v;
                }
            }
            let g = llt.solve(MatRef::from_column_major_slice(&coupling, k, nc));
            let mut gain = Vec::with_capacity(k * nc);
            for c in 0..nc {
                gain.extend(g.col(c).iter().copied());
            }
            if !(cof.iter().chain(&gain).all(|v| v.is_finite())) {
                return Err(AdjustmentError::NotFinite(
                    "conditional of an inner group".into(),
                ));
            }
            (cof, gain)
        };
        Ok(Self {
            stations,
            info,
            cof,
            cols,
            coupling,
            gain,
        })
    }

    /// Number of parameters k (two per station).
    fn k(&self) -> usize {
        2 * self.stations.len()
    }

    /// The group's key: the latitude index of its first station.
    fn key(&self) -> usize {
        self.stations[0]
    }

    /// Global index of local parameter `local`.
    fn global(&self, local: usize) -> usize {
        self.stations[local / 2] + local % 2
    }
}

/// `Q g` of a blocked solution's full cofactor matrix, for the few
/// products one relinearization takes (one per step). With
/// `h = g_J - sum_g G_g' g_g`, `(Q g)_J = Q_JJ h` and
/// `(Q g)_g = N_gg^-1 g_g - G_g (Q g)_J` (the recurrence of the module
/// docs applied to a vector), O(u_J^2 + sum of k (k + cols)).
///
/// The groups are read from their flat copy in key order
/// ([`groups::FlatGroups`]): each group's own arrays are scattered over the
/// heap, and a pass over them waits on memory. The sums are formed in the
/// order one loop over the groups in key order forms them, so the bits do
/// not depend on the process's map order. `Q_JJ h` is formed in parts
/// ([`DenseSolution::cofactor_product_in_parts`]) and the groups' second
/// pass, where each group's entries are its own, runs on the pool in
/// ranges of [`GROUPS_AT_ONCE`]: the median of 300 products at 21,620
/// parameters went from 3.06 to 1.39 ms, at 5,810 from 0.56 to 0.39.
pub(crate) struct GroupProducts<'a> {
    /// The junction solution and the junctions' global indices.
    blocks: &'a Blocks,
    /// Every group, flat, in key order.
    flat: Arc<FlatGroups>,
}

impl GroupProducts<'_> {
    /// `Q g`, global indices.
    pub(crate) fn apply(&self, g: &[f64]) -> Vec<f64> {
        let blocks = self.blocks;
        let mut h: Vec<f64> = blocks.global_of.iter().map(|&i| g[i]).collect();
        let mut gi: Vec<f64> = Vec::new();
        for group in self.flat.iter() {
            let k = group.globals.len();
            gi.clear();
            gi.extend(group.globals.iter().map(|&i| g[i]));
            for (col, &kc) in group.gain.chunks_exact(k).zip(group.cols) {
                let mut s = col[0] * gi[0];
                for a in 1..k {
                    s += col[a] * gi[a];
                }
                h[kc] -= s;
            }
        }
        let qh = blocks.junctions.cofactor_product_in_parts(&h);
        let mut y = vec![0.0; g.len()];
        for (&i, &v) in blocks.global_of.iter().zip(&qh) {
            y[i] = v;
        }
        // Each group's entries depend on its own `g_g` and on `Q_JJ h`
        // alone: the groups in ranges on the pool, the same bits as one
        // loop.
        let flat = &*self.flat;
        let ranges: Vec<(usize, usize)> = (0..flat.len())
            .step_by(GROUPS_AT_ONCE)
            .map(|a| (a, (a + GROUPS_AT_ONCE).min(flat.len())))
            .collect();
        let parts: Vec<Vec<(usize, f64)>> = ranges
            .par_iter()
            .map(|&(from, to)| {
                let mut out = Vec::with_capacity(2 * (to - from));
                let mut gi: Vec<f64> = Vec::new();
                for group in (from..to).map(|i| flat.group(i)) {
                    let k = group.globals.len();
                    gi.clear();
                    gi.extend(group.globals.iter().map(|&i| g[i]));
                    for (a, &i) in group.globals.iter().enumerate() {
                        let mut own = group.cof[a] * gi[0];
                        for (b, gb) in gi.iter().enumerate().skip(1) {
                            own += group.cof[b * k + a] * gb;
                        }
                        let carried: f64 = group
                            .cols
                            .iter()
                            .enumerate()
                            .map(|(ci, &kc)| group.gain[ci * k + a] * qh[kc])
                            .sum();
                        out.push((i, own - carried));
                    }
                }
                out
            })
            .collect();
        for (i, v) in parts.into_iter().flatten() {
            y[i] = v;
        }
        y
    }
}

/// Groups one task of [`GroupProducts::apply`]'s second pass takes: a
/// few hundred groups' arithmetic outweighs a hand-over to another thread.
const GROUPS_AT_ONCE: usize = 512;

/// Dot product in four independent sums, which the compiler can vectorize.
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let tail: f64 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| x * y)
        .sum();
    for (x, y) in ca.zip(cb) {
        for k in 0..4 {
            acc[k] += x[k] * y[k];
        }
    }
    acc[0] + acc[1] + acc[2] + acc[3] + tail
}

/// Adds `value` to the entry `k` of a short sparse vector.
fn add_entry<T: Copy + std::ops::AddAssign>(v: &mut Vec<(usize, T)>, k: usize, value: T) {
    match v.iter_mut().find(|(i, _)| *i == k) {
        Some((_, e)) => *e += value,
        None => v.push((k, value)),
    }
}

/// Whether the rows of one traverse tie its stations together: with the
/// correlated model of DESIGN.md section 8 (whitened rows).
fn ties_stations(model: &ModelConfig) -> bool {
    !model.correlation.is_off()
}

/// A group's information and coupling being accumulated: k x k, and k x 1
/// per coupling column, by junction index (columns in order of first
/// appearance).
#[derive(Debug)]
struct Accumulator {
    k: usize,
    info: Vec<f64>,
    cols: Vec<usize>,
    col_at: HashMap<usize, usize>,
    coupling: Vec<f64>,
}

impl Accumulator {
    fn new(k: usize) -> Self {
        Self {
            k,
            info: vec![0.0; k * k],
            cols: Vec::new(),
            col_at: HashMap::new(),
            coupling: Vec::new(),
        }
    }

    /// Adds `values` (k of them) to the coupling column of junction `j`; a
    /// new column takes them as they are.
    fn add_column(&mut self, j: usize, values: &[f64]) {
        debug_assert_eq!(values.len(), self.k);
        match self.col_at.get(&j) {
            Some(&c) => {
                for (e, v) in self.coupling[c * self.k..(c + 1) * self.k]
                    .iter_mut()
                    .zip(values)
                {
                    *e += v;
                }
            }
            None => {
                self.col_at.insert(j, self.cols.len());
                self.cols.push(j);
                self.coupling.extend_from_slice(values);
            }
        }
    }
}

impl Accumulator {
    /// Adds the information and coupling of `rows` as dense products:
    /// `local(j)` is the local index of parameter `j` in this group, `None`
    /// for a junction.
    fn add_rows(
        &mut self,
        rows: &[&ObservationRow],
        local: impl Fn(usize) -> Option<usize>,
    ) -> Result<()> {
        let k = self.k;
        let mut cols: Vec<usize> = Vec::new();
        let mut col_at: HashMap<usize, usize> = HashMap::new();
        for row in rows {
            for &(j, _) in &row.coefficients {
                if local(j).is_none() && !col_at.contains_key(&j) {
                    col_at.insert(j, cols.len());
                    cols.push(j);
                }
            }
        }
        let (m, nc) = (rows.len(), cols.len());
        // The rows whitened by their sigmas.
        let mut a = Mat::<f64>::zeros(m, k);
        let mut aj = Mat::<f64>::zeros(m, nc);
        for (r, row) in rows.iter().enumerate() {
            let s = root_weight(row)?;
            for &(j, v) in &row.coefficients {
                match local(j) {
                    Some(l) => a[(r, l)] += v * s,
                    None => aj[(r, col_at[&j])] += v * s,
                }
            }
        }
        let par = par_for(2.0 * (m * k * (k + nc)) as f64);
        let info = product(a.transpose(), a.as_ref(), par);
        for b in 0..k {
            for (e, v) in self.info[b * k..(b + 1) * k]
                .iter_mut()
                .zip(info.col(b).iter())
            {
                *e += v;
            }
        }
        let coupling = product(a.transpose(), aj.as_ref(), par);
        let mut column = vec![0.0; k];
        for (c, &j) in cols.iter().enumerate() {
            for (e, v) in column.iter_mut().zip(coupling.col(c).iter()) {
                *e = *v;
            }
            self.add_column(j, &column);
        }
        Ok(())
    }
}

/// What a sequential update changed for good before the dense update
/// (stations split off their groups), to restore if that update fails.
#[derive(Debug)]
struct Undo {
    junctions: usize,
    global_of: usize,
    removed: Vec<(usize, Arc<Group>)>,
    added: Vec<usize>,
    places: Vec<(usize, Place)>,
}

impl Blocks {
    /// Element (a, b) of `Q_JJ`, from its lower triangle.
    #[inline]
    fn q(&self, a: usize, b: usize) -> f64 {
        let q = &self.junctions.q;
        if a >= b { q[(a, b)] } else { q[(b, a)] }
    }

    fn group(&self, key: usize) -> &Group {
        self.groups
            .get(&key)
            .expect("every inner group has a conditional")
    }

    /// Element (i, j) of the full cofactor matrix, global indices.
    pub(crate) fn cofactor(&self, i: usize, j: usize) -> f64 {
        match (self.place[i], self.place[j]) {
            (Place::Junction(a), Place::Junction(b)) => self.q(a, b),
            (Place::Inner { group, local }, Place::Junction(b))
            | (Place::Junction(b), Place::Inner { group, local }) => {
                let g = self.group(group);
                let k = g.k();
                -g.cols
                    .iter()
                    .enumerate()
                    .map(|(c, &kc)| g.gain[c * k + local] * self.q(kc, b))
                    .sum::<f64>()
            }
            (Place::Inner { group: s, local: a }, Place::Inner { group: t, local: b }) => {
                let (cs, ct) = (self.group(s), self.group(t));
                let (ks, kt) = (cs.k(), ct.k());
                let mut v = if s == t { cs.cof[b * ks + a] } else { 0.0 };
                for (c, &kc) in cs.cols.iter().enumerate() {
                    let row: f64 = ct
                        .cols
                        .iter()
                        .enumerate()
                        .map(|(d, &l)| self.q(kc, l) * ct.gain[d * kt + b])
                        .sum();
                    v += cs.gain[c * ks + a] * row;
                }
                v
            }
        }
    }

    /// The 2 x 2 cofactor block of the station whose latitude is `i`.
    pub(crate) fn station_cofactor(&self, i: usize) -> [[f64; 2]; 2] {
        match self.place[i] {
            Place::Junction(a) => {
                let off = self.q(a + 1, a);
                [[self.q(a, a), off], [off, self.q(a + 1, a + 1)]]
            }
            Place::Inner { group, local } => {
                let c = self.group(group);
                let k = c.k();
                let l = local;
                let mut m = [
                    [c.cof[l * k + l], c.cof[(l + 1) * k + l]],
                    [c.cof[l * k + l + 1], c.cof[(l + 1) * k + l + 1]],
                ];
                // G Q_CC G' over the pairs of columns, each unordered pair
                // once (Q_CC is symmetric): s = sum of q g_c g_d' over d < c.
                let mut s = [[0.0f64; 2]; 2];
                for (ci, &kc) in c.cols.iter().enumerate() {
                    let gk = [c.gain[ci * k + l], c.gain[ci * k + l + 1]];
                    let q = self.q(kc, kc);
                    for (a, row) in m.iter_mut().enumerate() {
                        for (b, e) in row.iter_mut().enumerate() {
                            *e += gk[a] * q * gk[b];
                        }
                    }
                    for (di, &lc) in c.cols[..ci].iter().enumerate() {
                        let gl = [c.gain[di * k + l], c.gain[di * k + l + 1]];
                        let q = self.q(kc, lc);
                        for (a, row) in s.iter_mut().enumerate() {
                            for (b, e) in row.iter_mut().enumerate() {
                                *e += gk[a] * q * gl[b];
                            }
                        }
                    }
                }
                for a in 0..2 {
                    for b in 0..2 {
                        m[a][b] += s[a][b] + s[b][a];
                    }
                }
                m
            }
        }
    }

    /// The cofactor block `Q_SS` of the parameters `idx` (global indices):
    /// `Q_SS = D + Z Q_CC Z'`, with `Z` each parameter carried over to the
    /// junctions `C` its place involves (a junction's unit row, an inner
    /// parameter's `-G` row) and `D` the groups' own `N_gg^-1` between
    /// parameters of one group. O(s c^2 + s^2 c) for s parameters over c
    /// junctions, instead of c^2 for each of the s^2 entries one by one.
    pub(crate) fn cofactor_block(&self, idx: &[usize]) -> Mat<f64> {
        let mut cols: Vec<usize> = Vec::new();
        let mut col_at: HashMap<usize, usize> = HashMap::new();
        let mut add = |j: usize| {
            col_at.entry(j).or_insert_with(|| {
                cols.push(j);
                cols.len() - 1
            });
        };
        for &i in idx {
            match self.place[i] {
                Place::Junction(a) => add(a),
                Place::Inner { group, .. } => self.group(group).cols.iter().for_each(|&c| add(c)),
            }
        }
        let (s, nc) = (idx.len(), cols.len());
        let mut z = Mat::<f64>::zeros(s, nc);
        for (r, &i) in idx.iter().enumerate() {
            match self.place[i] {
                Place::Junction(a) => z[(r, col_at[&a])] = 1.0,
                Place::Inner { group, local } => {
                    let g = self.group(group);
                    let k = g.k();
                    for (c, kc) in g.cols.iter().enumerate() {
                        z[(r, col_at[kc])] = -g.gain[c * k + local];
                    }
                }
            }
        }
        let qc = Mat::from_fn(nc, nc, |a, b| self.q(cols[a], cols[b]));
        let par = par_for(2.0 * (s * nc * (s + nc)) as f64);
        let zq = product(z.as_ref(), qc.as_ref(), par);
        let mut out = product(zq.as_ref(), z.transpose(), par);
        for (r, &i) in idx.iter().enumerate() {
            let Place::Inner {
                group: gi,
                local: li,
            } = self.place[i]
            else {
                continue;
            };
            let g = self.group(gi);
            let k = g.k();
            for (c, &j) in idx.iter().enumerate() {
                if let Place::Inner {
                    group: gj,
                    local: lj,
                } = self.place[j]
                    && gj == gi
                {
                    out[(r, c)] += g.cof[lj * k + li];
                }
            }
        }
        out
    }

    /// The full cofactor matrix as an operator for repeated products `Q g`
    /// ([`GroupProducts`]), from the groups' flat copy as
    /// [`Blocks::refresh_groups`] last made it (made for the products alone
    /// when a group changed since).
    pub(crate) fn products(&self) -> GroupProducts<'_> {
        GroupProducts {
            blocks: self,
            flat: self.groups.flat_now(),
        }
    }

    /// Brings the groups' flat copy up to date, so that the passes over
    /// every group read it ([`groups`]).
    pub(crate) fn refresh_groups(&mut self) {
        self.groups.flat();
    }

    /// Sets the junction solution's estimate from the global corrections.
    pub(crate) fn set_estimate(&mut self, x: &[f64]) {
        for (p, &g) in self.global_of.iter().enumerate() {
            self.junctions.x[p] = x[g];
        }
    }

    /// a Q a' of sparse rows: each row's groups' own part plus a quadratic
    /// form in `Q_JJ` of the row carried over to the junctions
    /// (`z = a_J - sum_g G_g' a_g`). Consecutive rows over the same
    /// junctions (the two rows of a point, the points between two crossings,
    /// the whitened rows of a traverse) share one gathered block of `Q_JJ`,
    /// which is where the time goes.
    pub(crate) fn quadratic_forms(&self, rows: &[&[(usize, f64)]]) -> Vec<f64> {
        let mut index: Vec<usize> = Vec::new();
        let mut block: Vec<f64> = Vec::new();
        let mut z: Vec<(usize, f64)> = Vec::with_capacity(48);
        let mut zv: Vec<f64> = Vec::with_capacity(48);
        let mut scratch = Carry::default();
        rows.iter()
            .map(|row| {
                let mut s = self.carry(row, &mut z, &mut scratch);
                z.sort_unstable_by_key(|e| e.0);
                let n = z.len();
                if index.len() != n || index.iter().zip(&z).any(|(i, e)| *i != e.0) {
                    index.clear();
                    index.extend(z.iter().map(|e| e.0));
                    block.clear();
                    block.resize(n * n, 0.0);
                    for a in 0..n {
                        for b in 0..=a {
                            let v = self.q(index[a], index[b]);
                            block[a * n + b] = v;
                            block[b * n + a] = v;
                        }
                    }
                }
                zv.clear();
                zv.extend(z.iter().map(|e| e.1));
                for (za, brow) in zv.iter().zip(block.chunks_exact(n.max(1))) {
                    s += za * dot(brow, &zv);
                }
                s
            })
            .collect()
    }

    /// A row carried over to the junctions: the groups' own part of a Q a'
    /// and the junction row `z`.
    fn carry(&self, row: &[(usize, f64)], z: &mut Vec<(usize, f64)>, sc: &mut Carry) -> f64 {
        z.clear();
        sc.touched.clear();
        sc.dense.clear();
        for &(i, a) in row {
            match self.place[i] {
                Place::Junction(k) => add_entry(z, k, a),
                Place::Inner { group, local } => {
                    let off = match sc.touched.iter().find(|(g, _)| *g == group) {
                        Some(&(_, off)) => off,
                        None => {
                            let off = sc.dense.len();
                            sc.dense.resize(off + self.group(group).k(), 0.0);
                            sc.touched.push((group, off));
                            off
                        }
                    };
                    sc.dense[off + local] += a;
                }
            }
        }
        let mut s = 0.0;
        for &(key, off) in &sc.touched {
            let c = self.group(key);
            let k = c.k();
            let a = &sc.dense[off..off + k];
            sc.nonzero.clear();
            if k == 2 {
                sc.nonzero.extend([0, 1]);
            } else {
                sc.nonzero.extend((0..k).filter(|&l| a[l] != 0.0));
            }
            for &i in &sc.nonzero {
                for &j in &sc.nonzero {
                    s += a[i] * c.cof[j * k + i] * a[j];
                }
            }
            // A gain's entries are distinct, so each needs merging only
            // with the entries there before it.
            let before = z.len();
            for (ci, &kc) in c.cols.iter().enumerate() {
                let col = &c.gain[ci * k..(ci + 1) * k];
                let mut t = col[sc.nonzero[0]] * a[sc.nonzero[0]];
                for &l in &sc.nonzero[1..] {
                    t += col[l] * a[l];
                }
                let v = -t;
                match z[..before].iter_mut().find(|(i, _)| *i == kc) {
                    Some((_, e)) => *e += v,
                    None => z.push((kc, v)),
                }
            }
        }
        s
    }

    /// Rows of `Q_JJ` combined: for each request `(cols, rows)` the product
    /// `rows Q_{cols,J}` (`rows` m x cols, the result m x u_J). `Q_JJ` keeps
    /// its lower triangle only, so row c of it lies half down column c and
    /// half along row c across the columns; read that way (a TLB miss per
    /// entry) the rows of a group's ~100 junctions cost 26 ms at u_J =
    /// 5,260. Here every column is read once, top to bottom: the entries
    /// below the diagonal of a requested column add to whole output rows,
    /// and the requested rows of every column add to one output entry each.
    fn combined_rows(&self, requests: &[(&[usize], MatRef<'_, f64>)]) -> Vec<Mat<f64>> {
        let q = &self.junctions.q;
        let n = q.nrows();
        // Output row offset of each request in one flat row of all outputs.
        let mut offsets = Vec::with_capacity(requests.len());
        let mut width = 0;
        for (_, rows) in requests {
            offsets.push(width);
            width += rows.nrows();
        }
        // Every requested junction row: (row, output offset, m, coefficient
        // offset), its coefficients (a column of `rows`) in `coef`.
        let mut members: Vec<(usize, usize, usize, usize)> = Vec::new();
        let mut coef: Vec<f64> = Vec::new();
        for ((cols, rows), &off) in requests.iter().zip(&offsets) {
            for (c, &r) in cols.iter().enumerate() {
                members.push((r, off, rows.nrows(), coef.len()));
                coef.extend(rows.col(c).iter().copied());
            }
        }
        members.sort_unstable();
        // out[(off + a) * n + j]: entry (a, j) of the request at `off`.
        let mut out = vec![0.0; n * width];
        let mut below = vec![0.0; width];
        let mut first = 0;
        for j in 0..n {
            let col = &q.col_as_slice(j)[..n];
            while first < members.len() && members[first].0 < j {
                first += 1;
            }
            let mut m = first;
            // Column j is requested: Q(j, r) for r >= j, into whole rows.
            while m < members.len() && members[m].0 == j {
                let (_, off, rows, at) = members[m];
                for a in 0..rows {
                    let g = coef[at + a];
                    if g != 0.0 {
                        let dst = &mut out[(off + a) * n + j..(off + a + 1) * n];
                        for (d, v) in dst.iter_mut().zip(&col[j..]) {
                            *d += g * v;
                        }
                    }
                }
                m += 1;
            }
            // Requested rows r > j: Q(r, j), into entry j.
            below.fill(0.0);
            for &(r, off, rows, at) in &members[m..] {
                let v = col[r];
                for (e, g) in below[off..off + rows].iter_mut().zip(&coef[at..at + rows]) {
                    *e += g * v;
                }
            }
            for (t, b) in below.iter().enumerate() {
                out[t * n + j] += b;
            }
        }
        requests
            .iter()
            .zip(&offsets)
            .map(|((_, rows), &off)| Mat::from_fn(rows.nrows(), n, |a, j| out[(off + a) * n + j]))
            .collect()
    }

    /// The marginal cofactors of local parameters `locals` of the group
    /// `key` (whole stations): `P = G_I Q_JC` (rows `locals` of the gain
    /// times the rows of `Q_JJ` its columns name, so `Q_IJ = -P`) and
    /// `Q_II = N^-1_II + G_I Q_CC G_I'`.
    fn marginal(&self, key: usize, locals: &[usize]) -> (Mat<f64>, Mat<f64>) {
        let g = self.group(key);
        let (k, nc, m) = (g.k(), g.cols.len(), locals.len());
        let jn = &self.junctions;
        let n = jn.params.len();
        let gi = Mat::from_fn(m, nc, |r, c| g.gain[c * k + locals[r]]);
        let p = self
            .combined_rows(&[(&g.cols, gi.as_ref())])
            .pop()
            .expect("one request");
        debug_assert_eq!(p.ncols(), n);
        let mut qii = Mat::from_fn(m, m, |a, b| g.cof[locals[b] * k + locals[a]]);
        let pc = Mat::from_fn(m, nc, |a, c| p[(a, g.cols[c])]);
        matmul(
            qii.as_mut(),
            Accum::Add,
            pc.as_ref(),
            gi.transpose(),
            1.0,
            Par::Seq,
        );
        (p, qii)
    }

    /// Appends to the junction set the stations at `positions` of group
    /// `key`, with their exact cofactors (`Q_IJ = -G_I Q_JJ`, `Q_II =
    /// N^-1_II + G_I Q_JJ G_I'`) and estimates. The group itself stays until
    /// [`Blocks::settle`] or [`Blocks::split`] replaces it. Returns the
    /// junction index of the first appended parameter.
    ///
    /// `shared` keeps the columns of `Q_JJ` that more than one of the
    /// groups promoted together name, over the junctions `shared.rows`
    /// there were before the first (promotion only appends): the stations
    /// of one route all name its traverses' system parameters and origins,
    /// and reading such a column (across the rows of `Q_JJ`, strided) once
    /// for all of them instead of once per station took a third of a
    /// reverse run's promotion at u = 21,620. The values and their order of
    /// summation are the same.
    fn promote(
        &mut self,
        key: usize,
        positions: &[usize],
        params: &ParameterSet,
        x: &[f64],
        shared: &mut SharedColumns,
    ) -> usize {
        let g = Arc::clone(self.groups.get(&key).expect("a promoted group"));
        let n = self.junctions.params.len();
        if g.k() == 2 {
            // One station: the scalar recurrence.
            let jn = &mut self.junctions;
            let mut p = vec![[0.0f64; 2]; n]; // Q_JJ G_i'
            let head = shared.rows.min(n);
            for (ci, &k) in g.cols.iter().enumerate() {
                let gk = [g.gain[2 * ci], g.gain[2 * ci + 1]];
                let add = |pr: &mut [f64; 2], q: f64| {
                    pr[0] += q * gk[0];
                    pr[1] += q * gk[1];
                };
                // The rows a shared column holds, then the rest as they are.
                let read = match shared.columns.get_mut(&k) {
                    Some(column) => {
                        let column = column
                            .get_or_insert_with(|| (0..head).map(|r| jn.cofactor(r, k)).collect());
                        for (pr, &q) in p.iter_mut().zip(column.iter()) {
                            add(pr, q);
                        }
                        head
                    }
                    None => 0,
                };
                for (r, pr) in p.iter_mut().enumerate().skip(read) {
                    add(pr, jn.cofactor(r, k));
                }
            }
            let mut qii = [[g.cof[0], g.cof[2]], [g.cof[1], g.cof[3]]];
            for (ci, &k) in g.cols.iter().enumerate() {
                let gk = [g.gain[2 * ci], g.gain[2 * ci + 1]];
                for (a, row) in qii.iter_mut().enumerate() {
                    for (b, e) in row.iter_mut().enumerate() {
                        *e += gk[a] * p[k][b];
                    }
                }
            }
            jn.grow(n + 2);
            for (r, pr) in p.iter().enumerate() {
                jn.q[(n, r)] = -pr[0];
                jn.q[(n + 1, r)] = -pr[1];
            }
            jn.q[(n, n)] = qii[0][0];
            jn.q[(n + 1, n)] = 0.5 * (qii[0][1] + qii[1][0]);
            jn.q[(n + 1, n + 1)] = qii[1][1];
        } else {
            let locals: Vec<usize> = positions.iter().flat_map(|&p| [2 * p, 2 * p + 1]).collect();
            let (p, qii) = self.marginal(key, &locals);
            let m = locals.len();
            let jn = &mut self.junctions;
            jn.grow(n + m);
            for r in 0..n {
                for a in 0..m {
                    jn.q[(n + a, r)] = -p[(a, r)];
                }
            }
            for b in 0..m {
                for a in b..m {
                    jn.q[(n + a, n + b)] = 0.5 * (qii[(a, b)] + qii[(b, a)]);
                }
            }
        }
        let jn = &mut self.junctions;
        for (t, &p) in positions.iter().enumerate() {
            let lat = g.stations[p];
            let ParamKey::Station(id, _) = params.key(lat) else {
                unreachable!("a group holds stations")
            };
            jn.params
                .push_station_at(id, params.x0(lat), params.x0(lat + 1));
            jn.x[n + 2 * t] = x[lat];
            jn.x[n + 2 * t + 1] = x[lat + 1];
        }
        n
    }

    /// Makes the stations at `positions` (ascending) of each group `key` of
    /// `splits` junctions for good (see [`Blocks::split_off`]), with their
    /// exact cofactors: `Q_IJ = -G_I Q_JJ` from one pass over `Q_JJ` for
    /// all of them ([`Blocks::combined_rows`]; a crossing route splits one
    /// station off each route it crosses), and between the stations split
    /// off groups g and h `Q_IK = G_I Q_JJ G_K' + delta_gh N^-1_IK`.
    fn split_all(
        &mut self,
        splits: &[(usize, Vec<usize>)],
        params: &ParameterSet,
        x: &[f64],
        undo: &mut Undo,
    ) -> Result<()> {
        if splits.is_empty() {
            return Ok(());
        }
        let n = self.junctions.params.len();
        let groups: Vec<Arc<Group>> = splits
            .iter()
            .map(|(key, _)| Arc::clone(self.groups.get(key).expect("a split group")))
            .collect();
        let locals: Vec<Vec<usize>> = splits
            .iter()
            .map(|(_, positions)| positions.iter().flat_map(|&p| [2 * p, 2 * p + 1]).collect())
            .collect();
        let gains: Vec<Mat<f64>> = groups
            .iter()
            .zip(&locals)
            .map(|(g, l)| Mat::from_fn(l.len(), g.cols.len(), |r, c| g.gain[c * g.k() + l[r]]))
            .collect();
        let requests: Vec<(&[usize], MatRef<'_, f64>)> = groups
            .iter()
            .zip(&gains)
            .map(|(g, gi)| (g.cols.as_slice(), gi.as_ref()))
            .collect();
        let p = self.combined_rows(&requests);
        let mut offsets = Vec::with_capacity(splits.len());
        let mut total = 0;
        for l in &locals {
            offsets.push(total);
            total += l.len();
        }
        let block = split_block(&groups, &gains, &locals, &p, &offsets, total);
        let jn = &mut self.junctions;
        jn.grow(n + total);
        for r in 0..n {
            let col = &mut jn.q.col_as_slice_mut(r)[n..n + total];
            for (i, pi) in p.iter().enumerate() {
                for a in 0..pi.nrows() {
                    col[offsets[i] + a] = -pi[(a, r)];
                }
            }
        }
        for b in 0..total {
            for a in b..total {
                jn.q[(n + a, n + b)] = block[(a, b)];
            }
        }
        for (g, (_, positions)) in groups.iter().zip(splits) {
            for &pos in positions {
                let lat = g.stations[pos];
                let ParamKey::Station(id, _) = params.key(lat) else {
                    unreachable!("a group holds stations")
                };
                let at = jn
                    .params
                    .push_station_at(id, params.x0(lat), params.x0(lat + 1));
                jn.x[at] = x[lat];
                jn.x[at + 1] = x[lat + 1];
            }
        }
        for ((g, (key, positions)), off) in groups.into_iter().zip(splits).zip(offsets) {
            self.split_off(&g, *key, positions, n + off, params, undo)?;
        }
        Ok(())
    }

    /// After the stations at `positions` (ascending) of group `key` were
    /// appended to the junctions at `base`: makes them junctions for good;
    /// the group keeps its other stations, conditioned on these too: its
    /// information restricted to them, its coupling extended by the
    /// information entries between the two parts.
    fn split_off(
        &mut self,
        g: &Arc<Group>,
        key: usize,
        positions: &[usize],
        base: usize,
        params: &ParameterSet,
        undo: &mut Undo,
    ) -> Result<()> {
        self.groups.remove(key);
        undo.removed.push((key, Arc::clone(g)));
        for (t, &p) in positions.iter().enumerate() {
            let lat = g.stations[p];
            for c in 0..2 {
                undo.places.push((lat + c, self.place[lat + c]));
                self.place[lat + c] = Place::Junction(base + 2 * t + c);
                self.global_of.push(lat + c);
            }
        }
        let (k, nc) = (g.k(), g.cols.len());
        let split_off: HashSet<usize> = positions.iter().copied().collect();
        let rest: Vec<usize> = (0..g.stations.len())
            .filter(|p| !split_off.contains(p))
            .collect();
        if rest.is_empty() {
            return Ok(());
        }
        let r: Vec<usize> = rest.iter().flat_map(|&p| [2 * p, 2 * p + 1]).collect();
        let s: Vec<usize> = positions.iter().flat_map(|&p| [2 * p, 2 * p + 1]).collect();
        let kr = r.len();
        let mut info = Vec::with_capacity(kr * kr);
        for &b in &r {
            info.extend(r.iter().map(|&a| g.info[b * k + a]));
        }
        let mut cols = g.cols.clone();
        let mut coupling = Vec::with_capacity(kr * (nc + s.len()));
        for c in 0..nc {
            coupling.extend(r.iter().map(|&a| g.coupling[c * k + a]));
        }
        for (t, &b) in s.iter().enumerate() {
            cols.push(base + t);
            coupling.extend(r.iter().map(|&a| g.info[b * k + a]));
        }
        let stations: Vec<usize> = rest.iter().map(|&p| g.stations[p]).collect();
        let first = stations[0];
        let h = Group::new(stations, info, cols, coupling, || params.key(first).name())?;
        for (p, &lat) in h.stations.iter().enumerate() {
            for c in 0..2 {
                undo.places.push((lat + c, self.place[lat + c]));
                self.place[lat + c] = Place::Inner {
                    group: first,
                    local: 2 * p + c,
                };
            }
        }
        undo.added.push(first);
        self.groups.insert(first, Arc::new(h));
        Ok(())
    }

    /// Restores what [`Blocks::split_all`] changed (the dense update failed).
    fn restore(&mut self, undo: Undo) {
        self.junctions.truncate(undo.junctions);
        self.global_of.truncate(undo.global_of);
        for key in undo.added {
            self.groups.remove(key);
        }
        for (key, g) in undo.removed {
            self.groups.insert(key, g);
        }
        for (i, p) in undo.places.into_iter().rev() {
            self.place[i] = p;
        }
    }

    /// After the junction solution absorbed an update's rows: demotes the
    /// junction parameters it appended whose `keep` is false (station
    /// coordinates), grouped as the rows and the promoted groups tie them,
    /// each new group's information the promoted groups' plus the rows';
    /// brings every estimate and place up to date ([`Demotion`] says what
    /// the update left).
    fn settle(&mut self, params: &ParameterSet, x: &mut [f64], d: &Demotion<'_>) -> Result<()> {
        let regrouping = Regrouping::new(params, d);
        let mut acc: Vec<Accumulator> = regrouping
            .members
            .iter()
            .map(|s| Accumulator::new(2 * s.len()))
            .collect();
        regrouping.add_promoted(&mut acc, d.promoted);
        regrouping.add_rows(&mut acc, d.rows)?;
        let conditionals = regrouping.conditionals(params, acc)?;
        let replaced: HashSet<usize> = d.promoted.iter().map(|(_, g)| g.key()).collect();
        let flat = self.groups.flat_but(&replaced);
        self.move_estimates(x, &flat, &replaced, &regrouping.demoted, d);
        self.replace(params, x, d, &regrouping.kept_at, conditionals);
        Ok(())
    }

    /// The estimates after an update: the demoted coordinates from the
    /// joint update, the untouched groups (every group of `flat` but the
    /// `replaced` ones) along their gains (the junctions follow in
    /// [`Blocks::replace`]).
    fn move_estimates(
        &self,
        x: &mut [f64],
        flat: &FlatGroups,
        replaced: &HashSet<usize>,
        demoted: &HashMap<usize, (usize, usize)>,
        d: &Demotion<'_>,
    ) {
        let jn = &self.junctions;
        for (&j, &(lat, c)) in demoted {
            x[lat + c] = jn.x[j];
        }
        let change: Vec<f64> = (0..d.h0).map(|k| jn.x[k] - d.before[k]).collect();
        // Every group of the network, from the flat copy (`groups`): both
        // threads take a share. Each entry's sum is formed as one loop
        // forms it, whatever the thread count.
        let moves: Vec<(usize, f64)> = (0..flat.len())
            .into_par_iter()
            .with_min_len(1024)
            .map(|i| flat.group(i))
            .filter(|g| !replaced.contains(&g.key))
            .flat_map_iter(|g| {
                let k = g.globals.len();
                let change = &change;
                g.globals.iter().enumerate().map(move |(a, &i)| {
                    let mut s = 0.0;
                    for (c, &kc) in g.cols.iter().enumerate() {
                        s += g.gain[c * k + a] * change[kc];
                    }
                    (i, s)
                })
            })
            .collect();
        for (i, s) in moves {
            x[i] -= s;
        }
    }

    /// Drops the demoted junctions, puts the kept ones (`kept_at`: their
    /// index after the demotion) and the new `conditionals` in place of the
    /// promoted groups, and copies the junction estimate into `x`.
    fn replace(
        &mut self,
        params: &ParameterSet,
        x: &mut [f64],
        d: &Demotion<'_>,
        kept_at: &HashMap<usize, usize>,
        conditionals: Vec<Group>,
    ) {
        self.junctions.retain_tail(d.h0, d.keep);
        self.global_of.truncate(d.h0);
        self.place.resize(params.len(), Place::Junction(usize::MAX));
        for (t, (&g, &k)) in d.global_tail.iter().zip(d.keep).enumerate() {
            if k {
                self.place[g] = Place::Junction(kept_at[&(d.h0 + t)]);
                self.global_of.push(g);
            }
        }
        for (p, &g) in self.global_of.iter().enumerate() {
            x[g] = self.junctions.x[p];
        }
        for (_, g) in d.promoted {
            self.groups.remove(g.key());
        }
        for c in conditionals {
            let key = c.key();
            for a in 0..c.k() {
                self.place[c.global(a)] = Place::Inner {
                    group: key,
                    local: a,
                };
            }
            self.groups.insert(key, Arc::new(c));
        }
    }
}

/// Columns of `Q_JJ` that several one-station groups promoted together
/// name in their gains ([`Blocks::promote`]), each read once, when first
/// needed, over the junctions there were before the first promotion.
#[derive(Debug, Default)]
struct SharedColumns {
    /// Junctions before the first promotion: the rows a column holds.
    rows: usize,
    /// By junction index: the column once read.
    columns: HashMap<usize, Option<Vec<f64>>, foldhash::fast::RandomState>,
}

impl SharedColumns {
    /// The columns that more than one of the one-station groups `keys`
    /// name.
    fn of(blocks: &Blocks, keys: &[usize]) -> Self {
        let mut count: HashMap<usize, usize, foldhash::fast::RandomState> = HashMap::default();
        for &key in keys {
            let g = blocks.group(key);
            if g.k() == 2 {
                for &k in &g.cols {
                    *count.entry(k).or_default() += 1;
                }
            }
        }
        Self {
            rows: blocks.junctions.params.len(),
            columns: count
                .into_iter()
                .filter(|&(_, c)| c > 1)
                .map(|(k, _)| (k, None))
                .collect(),
        }
    }
}

/// What one update leaves for [`Blocks::settle`] to bring into the blocked
/// form.
struct Demotion<'a> {
    /// Junction count before the update; it appended from here on.
    h0: usize,
    /// The junction estimate before the update.
    before: &'a [f64],
    /// The global index of each junction parameter from `h0` on.
    global_tail: &'a [usize],
    /// Whether each of them stays a junction (system parameters, origins).
    keep: &'a [bool],
    /// The rows the junction solution absorbed, over junction indices.
    rows: &'a [ObservationRow],
    /// The promoted groups, each with the junction index its parameters
    /// were appended at.
    promoted: &'a [(usize, Arc<Group>)],
}

/// The coordinates one update demotes and the groups they form.
struct Regrouping {
    /// Demoted junction index -> (global latitude, component).
    demoted: HashMap<usize, (usize, usize)>,
    /// Kept junction index from `h0` on -> its index after the demotion.
    kept_at: HashMap<usize, usize>,
    /// Each new group's stations, ascending.
    members: Vec<Vec<usize>>,
    /// Demoted junction index -> (new group, local index).
    at: HashMap<usize, (usize, usize)>,
}

impl Regrouping {
    /// The demoted coordinates of update `d` and their groups: the stations
    /// of one promoted group, and those of one row, are tied together.
    fn new(params: &ParameterSet, d: &Demotion<'_>) -> Self {
        let mut demoted: HashMap<usize, (usize, usize)> = HashMap::new();
        let mut kept_at: HashMap<usize, usize> = HashMap::new();
        // Demoted stations in junction order.
        let mut order: Vec<usize> = Vec::new();
        let mut next = d.h0;
        for (t, (&g, &k)) in d.global_tail.iter().zip(d.keep).enumerate() {
            if k {
                kept_at.insert(d.h0 + t, next);
                next += 1;
            } else {
                let component = usize::from(matches!(
                    params.key(g),
                    ParamKey::Station(_, Component::Lon)
                ));
                demoted.insert(d.h0 + t, (g - component, component));
                if component == 0 {
                    order.push(g);
                }
            }
        }
        let mut ties = Ties::default();
        for &s in &order {
            ties.insert(s);
        }
        for (base, g) in d.promoted {
            let mut first = None;
            for (p, &lat) in g.stations.iter().enumerate() {
                if demoted.contains_key(&(base + 2 * p)) {
                    match first {
                        None => first = Some(lat),
                        Some(f) => ties.tie(f, lat),
                    }
                }
            }
        }
        for row in d.rows {
            let mut first = None;
            for &(j, _) in &row.coefficients {
                if let Some(&(lat, _)) = demoted.get(&j) {
                    match first {
                        None => first = Some(lat),
                        Some(f) if f != lat => ties.tie(f, lat),
                        Some(_) => {}
                    }
                }
            }
        }
        // The new groups, their stations ascending.
        let mut members: Vec<Vec<usize>> = Vec::new();
        let mut member_of: HashMap<usize, usize> = HashMap::new();
        for &s in &order {
            let r = ties.root(s);
            let m = *member_of.entry(r).or_insert_with(|| {
                members.push(Vec::new());
                members.len() - 1
            });
            members[m].push(s);
        }
        let mut position: HashMap<usize, (usize, usize)> = HashMap::new();
        for (m, stations) in members.iter_mut().enumerate() {
            stations.sort_unstable();
            for (p, &lat) in stations.iter().enumerate() {
                position.insert(lat, (m, p));
            }
        }
        let at = demoted
            .iter()
            .map(|(&j, &(lat, c))| {
                let (m, p) = position[&lat];
                (j, (m, 2 * p + c))
            })
            .collect();
        Self {
            demoted,
            kept_at,
            members,
            at,
        }
    }

    /// Adds the promoted groups' information and coupling to the new
    /// groups' accumulators; a kept station's (the origin's) entries
    /// become coupling.
    fn add_promoted(&self, acc: &mut [Accumulator], promoted: &[(usize, Arc<Group>)]) {
        let at = &self.at;
        for (base, g) in promoted {
            let k = g.k();
            let locs: Vec<Option<(usize, usize)>> =
                (0..k).map(|a| at.get(&(base + a)).copied()).collect();
            let Some(m) = locs.iter().flatten().map(|l| l.0).next() else {
                continue;
            };
            let a_m = &mut acc[m];
            let km = a_m.k;
            let mut values = vec![0.0; km];
            for (b, lb) in locs.iter().enumerate() {
                let column = &g.info[b * k..(b + 1) * k];
                match lb {
                    Some((_, lb)) => {
                        for (la, v) in locs.iter().zip(column) {
                            if let Some((_, la)) = la {
                                a_m.info[lb * km + la] += v;
                            }
                        }
                    }
                    None => {
                        values.fill(0.0);
                        for (la, v) in locs.iter().zip(column) {
                            if let Some((_, la)) = la {
                                values[*la] = *v;
                            }
                        }
                        a_m.add_column(base + b, &values);
                    }
                }
            }
            for (c, &kc) in g.cols.iter().enumerate() {
                values.fill(0.0);
                for (la, v) in locs.iter().zip(&g.coupling[c * k..(c + 1) * k]) {
                    if let Some((_, la)) = la {
                        values[*la] = *v;
                    }
                }
                a_m.add_column(kc, &values);
            }
        }
    }

    /// Adds the rows' information and coupling to the new groups'
    /// accumulators: a row on one station entry by entry, the rows of a
    /// group of several stations (whitened rows, dense over the group) as
    /// one dense product per group.
    fn add_rows(&self, acc: &mut [Accumulator], rows: &[ObservationRow]) -> Result<()> {
        let at = &self.at;
        let mut a: Vec<f64> = Vec::new();
        let mut nonzero: Vec<usize> = Vec::new();
        let mut values: Vec<f64> = Vec::new();
        let mut dense_rows: Vec<Vec<&ObservationRow>> = vec![Vec::new(); acc.len()];
        for row in rows {
            let Some(m) = row
                .coefficients
                .iter()
                .find_map(|(j, _)| at.get(j).map(|l| l.0))
            else {
                continue;
            };
            let a_m = &mut acc[m];
            let km = a_m.k;
            if km > 2 {
                dense_rows[m].push(row);
                continue;
            }
            a.clear();
            a.resize(km, 0.0);
            for &(j, v) in &row.coefficients {
                if let Some(&(g, l)) = at.get(&j) {
                    debug_assert_eq!(g, m, "a row ties one group");
                    a[l] += v;
                }
            }
            let w = weight(row)?;
            nonzero.clear();
            if km == 2 {
                nonzero.extend([0, 1]);
            } else {
                nonzero.extend((0..km).filter(|&l| a[l] != 0.0));
            }
            for &i in &nonzero {
                for &j in &nonzero {
                    a_m.info[j * km + i] += w * a[i] * a[j];
                }
            }
            for &(j, v) in &row.coefficients {
                if !at.contains_key(&j) {
                    values.clear();
                    values.extend(a.iter().map(|&al| w * v * al));
                    a_m.add_column(j, &values);
                }
            }
        }
        for (a_m, block) in acc.iter_mut().zip(&dense_rows) {
            if !block.is_empty() {
                a_m.add_rows(block, |j| at.get(&j).map(|l| l.1))?;
            }
        }
        Ok(())
    }

    /// The new groups' conditionals from their accumulators, the coupling
    /// columns renumbered past the demoted junctions.
    fn conditionals(&self, params: &ParameterSet, acc: Vec<Accumulator>) -> Result<Vec<Group>> {
        let mut conditionals = Vec::with_capacity(acc.len());
        for (stations, a_m) in self.members.iter().zip(acc) {
            let cols = a_m
                .cols
                .iter()
                .map(|j| self.kept_at.get(j).copied().unwrap_or(*j))
                .collect();
            let first = stations[0];
            let c = Group::new(stations.clone(), a_m.info, cols, a_m.coupling, || {
                params.key(first).name()
            })?;
            conditionals.push(c);
        }
        Ok(conditionals)
    }
}

/// A traverse absorbed into the junction set, before [`Blocks::settle`]
/// demotes its stations: the update, its rows over junction indices, and
/// each group it visited whole with the junction index its stations were
/// appended at.
struct Joined {
    update: TraverseUpdate,
    rows: Vec<ObservationRow>,
    promoted: Vec<(usize, Arc<Group>)>,
}

/// A traverse's update through the part of the junction set it reaches
/// (see [`Blocks::absorb_local`]): the junctions `cols` (whole stations
/// and traverses, ascending) that its rows and the groups it visits whole
/// are conditioned on, and those groups.
struct Local {
    cols: Vec<usize>,
    groups: Vec<Arc<Group>>,
    /// Cholesky factor of the current `Q_cc`.
    llt: faer::linalg::solvers::Llt<f64>,
}

/// The sizes that decide between [`Blocks::absorb_local`] and
/// [`Blocks::absorb_promoted`] for a traverse, and the flops each path
/// costs in them (leading terms).
struct LocalCost {
    /// Junction parameters n.
    junctions: f64,
    /// Junctions c the rows and the visited groups' conditionals reach.
    reached: f64,
    /// Parameters of the visited groups, k_g.
    group_params: f64,
    /// The traverse's rows m.
    rows: f64,
    /// Its new parameters (system parameters and new stations).
    new_params: f64,
}

impl LocalCost {
    /// The local path: the regression `B = Q_cc^-1 Q_cJ` (c^2 n, and c^3 / 3
    /// for the factor), the small dense update over c, the groups and the
    /// new parameters ((c + k_g + new)^2 m), `Q_JJ`'s rank-c update (c n^2)
    /// and the appended rows `Q'_aJ = Q'_ac B` ((k_g + new) c n). Counting
    /// only the rank-c update (as this rule once did) chose the local path
    /// for the reverse runs of the 5k diagonal survey at c = 357, where it
    /// took 23 to 27 ms against the promoted path's 9 to 10.
    fn local(&self) -> f64 {
        let (n, c, kg, m) = (self.junctions, self.reached, self.group_params, self.rows);
        let small = c + kg + self.new_params;
        c * c * n + c * c * c / 3.0 + small * small * m + c * n * n + (kg + self.new_params) * c * n
    }

    /// The promoted path: the rank-r update (r the redundant rows) of `Q_JJ`
    /// grown by the groups, and as much again half for gathering the
    /// touched rows twice and appending every new parameter's row.
    fn promoted(&self) -> f64 {
        let redundant = (self.rows - self.new_params).max(0.0);
        1.5 * redundant * (self.junctions + self.group_params).powi(2)
    }
}

impl Blocks {
    /// The plan of [`Blocks::absorb_local`] for a traverse that visits the
    /// groups `whole` whole, or `None` when the update through the whole
    /// junction set with the groups promoted costs less (the rank of the
    /// local path's `Q_JJ` update is the number of junctions reached, that
    /// of the promoted path the traverse's redundant rows) or `Q_cc` is not
    /// numerically positive definite.
    fn local_plan(
        &self,
        traverse: &Traverse,
        whole: &[usize],
        params: &ParameterSet,
    ) -> Option<Local> {
        let jn = &self.junctions;
        let mut reached: Vec<usize> = Vec::new();
        let mut new_stations = HashSet::new();
        for p in &traverse.points {
            match params.station(&p.station) {
                Some(lat) => {
                    if let Place::Junction(a) = self.place[lat] {
                        reached.push(a);
                    }
                }
                None => {
                    new_stations.insert(p.station.as_str());
                }
            }
        }
        let groups: Vec<Arc<Group>> = whole
            .iter()
            .map(|key| Arc::clone(self.groups.get(key).expect("a visited group")))
            .collect();
        for g in &groups {
            reached.extend_from_slice(&g.cols);
        }
        // Whole stations and traverses, so that the small solution names
        // its parameters as the junction set does.
        let mut cols: Vec<usize> = Vec::with_capacity(reached.len() + 8);
        for &j in &reached {
            match jn.params.key(j) {
                ParamKey::Station(id, _) => {
                    let a = jn.params.station(id).expect("a junction station");
                    cols.extend([a, a + 1]);
                }
                ParamKey::System(id, _) => {
                    let a = jn.params.traverse(id).expect("a junction traverse");
                    cols.extend(a..a + 5);
                }
            }
        }
        cols.sort_unstable();
        cols.dedup();
        if cols.is_empty() {
            return None;
        }
        let cost = LocalCost {
            junctions: jn.params.len() as f64,
            reached: cols.len() as f64,
            group_params: groups.iter().map(|g| g.k()).sum::<usize>() as f64,
            rows: 2.0 * traverse.points.len() as f64,
            new_params: 5.0 + 2.0 * new_stations.len() as f64,
        };
        if cost.local() >= cost.promoted() {
            return None;
        }
        let qcc = Mat::from_fn(cols.len(), cols.len(), |a, b| self.q(cols[a], cols[b]));
        let llt = qcc.llt(Side::Lower).ok()?;
        Some(Local { cols, groups, llt })
    }

    /// Absorbs a traverse that visits groups whole without promoting them
    /// into the whole junction set. The rows touch the junctions `c` of the
    /// plan and the groups' stations g, and a group depends on the
    /// junctions through `c` alone, so every other junction is independent
    /// of the rows given `x_c`. The dense engine therefore absorbs the
    /// traverse in a small solution over `c`, g and the traverse's new
    /// parameters (prior: their exact joint cofactors), and the rest of the
    /// junction set follows exactly through its regression on `x_c`,
    /// `B = Q_cc^-1 Q_cJ` (unit columns at `c`):
    ///
    /// ```text
    /// Q_JJ += B' (Q'_cc - Q_cc) B,   x_J += B' (x'_c - x_c),   Q'_aJ = Q'_ac B
    /// ```
    ///
    /// for the appended parameters a (the groups' stations, then the
    /// traverse's system parameters and new stations), a rank-|c| update
    /// of `Q_JJ` at its current size. Returns the update, its rows over
    /// junction indices, and each group with the junction index its stations
    /// were appended at, for [`Blocks::settle`]. On error nothing changed.
    fn absorb_local(
        &mut self,
        model: &ModelConfig,
        traverse: &Traverse,
        plan: Local,
        params: &ParameterSet,
        x: &[f64],
    ) -> Result<Joined> {
        let Local { cols, groups, llt } = plan;
        let mut small = self.local_solution(&cols, &groups, params, x);
        let (update, mut rows) = small.add_traverse_dense(model, traverse)?;
        let n = self.junctions.params.len();
        let nc = cols.len();
        let regression = self.regression(&cols, &llt);
        self.follow(&cols, &regression, &small);
        let junction = |i: usize| if i < nc { cols[i] } else { n + i - nc };
        for row in &mut rows {
            for (j, _) in &mut row.coefficients {
                *j = junction(*j);
            }
        }
        let mut promoted = Vec::with_capacity(groups.len());
        let mut base = n;
        for g in groups {
            let k = g.k();
            promoted.push((base, g));
            base += k;
        }
        Ok(Joined {
            update,
            rows,
            promoted,
        })
    }

    /// Absorbs a traverse that visits the groups `whole` whole by the
    /// cheapest path that applies: through the visited stations'
    /// conditionals ([`marginal`], where `marginal` allows it), through the
    /// part of the junction set it reaches ([`Blocks::absorb_local`]), or
    /// with the groups promoted ([`Blocks::absorb_promoted`]).
    fn absorb(
        &mut self,
        model: &ModelConfig,
        traverse: &Traverse,
        whole: &[usize],
        params: &ParameterSet,
        x: &[f64],
        marginal: bool,
    ) -> Result<Joined> {
        let plan = marginal
            .then(|| self.marginal_plan(model, traverse, whole, params))
            .flatten();
        if let Some(plan) = plan {
            return self.absorb_marginal(model, traverse, &plan, params, x);
        }
        match self.local_plan(traverse, whole, params) {
            Some(plan) => self.absorb_local(model, traverse, plan, params, x),
            None => self.absorb_promoted(model, traverse, whole, params, x),
        }
    }

    /// The regression `B = Q_cc^-1 Q_cJ` of the junctions on `cols`
    /// (`llt`, the factor of `Q_cc`), its columns at `cols` exact unit
    /// vectors.
    fn regression(&self, cols: &[usize], llt: &faer::linalg::solvers::Llt<f64>) -> Mat<f64> {
        let nc = cols.len();
        let identity = Mat::<f64>::identity(nc, nc);
        let qcj = self
            .combined_rows(&[(cols, identity.as_ref())])
            .pop()
            .expect("one request");
        let mut b = llt.solve(qcj.as_ref());
        for (a, &c) in cols.iter().enumerate() {
            b.col_mut(c).fill(0.0);
            b[(a, c)] = 1.0;
        }
        b
    }

    /// Brings the junction set up to the small solution of
    /// [`Blocks::absorb_local`], which absorbed the traverse over `cols`
    /// and then the appended parameters: `Q_JJ` and `x_J` through the
    /// regression `b`, the appended parameters' rows `Q'_ac B`, their own
    /// block, estimates and names as the small solution has them.
    fn follow(&mut self, cols: &[usize], b: &Mat<f64>, small: &DenseSolution) {
        let n = self.junctions.params.len();
        let nc = cols.len();
        let appended = small.params.len() - nc;
        let delta = Mat::from_fn(nc, nc, |a, c| {
            small.q[(a.max(c), a.min(c))] - self.q(cols[a], cols[c])
        });
        let dx: Vec<f64> = cols
            .iter()
            .enumerate()
            .map(|(a, &c)| small.x[a] - self.junctions.x[c])
            .collect();
        let db = product(
            delta.as_ref(),
            b.as_ref(),
            par_for(2.0 * (nc * nc * n) as f64),
        );
        // The appended parameters' rows: Q'_ac B.
        let qac = Mat::from_fn(appended, nc, |i, a| small.q[(nc + i, a)]);
        let qaj = product(
            qac.as_ref(),
            b.as_ref(),
            par_for(2.0 * (appended * nc * n) as f64),
        );
        let jn = &mut self.junctions;
        for i in nc..small.params.len() {
            match small.params.key(i) {
                ParamKey::Station(id, Component::Lat) => {
                    jn.params
                        .push_station_at(id, small.params.x0(i), small.params.x0(i + 1));
                }
                ParamKey::System(id, SystemParameter::ScaleLat) => {
                    let s = jn.params.push_traverse(id);
                    for p in 0..5 {
                        jn.params.set_x0(s + p, small.params.x0(i + p));
                    }
                }
                _ => {}
            }
        }
        jn.grow(n + appended);
        tri_matmul(
            jn.q.as_mut().submatrix_mut(0, 0, n, n),
            BlockStructure::TriangularLower,
            Accum::Add,
            b.transpose(),
            BlockStructure::Rectangular,
            db.as_ref(),
            BlockStructure::Rectangular,
            1.0,
            par_for((nc * n * n) as f64),
        );
        for j in 0..n {
            for i in 0..appended {
                jn.q[(n + i, j)] = qaj[(i, j)];
            }
        }
        for j in 0..appended {
            for i in j..appended {
                jn.q[(n + i, n + j)] = small.q[(nc + i, nc + j)];
            }
        }
        for (j, xj) in jn.x[..n].iter_mut().enumerate() {
            *xj += b.col(j).iter().zip(&dx).map(|(bj, d)| bj * d).sum::<f64>();
        }
        jn.x[n..].copy_from_slice(&small.x[nc..]);
        jn.vtpv += small.vtpv;
        jn.n1 += small.n1;
        jn.n2 += small.n2;
    }

    /// Absorbs a traverse into the whole junction set with the groups
    /// `whole` promoted into it (their stations appended with their exact
    /// cofactors). Returns what [`Blocks::absorb_local`] does; on error the
    /// promoted stations are dropped again.
    fn absorb_promoted(
        &mut self,
        model: &ModelConfig,
        traverse: &Traverse,
        whole: &[usize],
        params: &ParameterSet,
        x: &[f64],
    ) -> Result<Joined> {
        let h0 = self.junctions.params.len();
        let mut promoted: Vec<(usize, Arc<Group>)> = Vec::with_capacity(whole.len());
        let mut shared = SharedColumns::of(self, whole);
        for &key in whole {
            let g = Arc::clone(self.groups.get(&key).expect("a visited group"));
            let positions: Vec<usize> = (0..g.stations.len()).collect();
            let base = self.promote(key, &positions, params, x, &mut shared);
            promoted.push((base, g));
        }
        // Every promoted station but the traverse's origin is demoted again
        // right after the update (`Blocks::settle`), which reads only their
        // estimates: the update may leave their cofactors stale when they
        // are contiguous, which they are after the origin when the origin
        // was promoted first (its group is the first visited) or was a
        // junction already.
        let h1 = self.junctions.params.len();
        let origin = self.junctions.params.station(&traverse.points[0].station);
        // The traverse's new stations are demoted with the promoted ones,
        // unless one of them is its origin (which stays a junction): then
        // their cofactors are formed.
        let dropped = Dropped {
            old: match origin {
                Some(j) if j == h0 => h0 + 2..h1,
                Some(j) if j >= h0 => 0..0,
                _ => h0..h1,
            },
            new_stations: origin.is_some(),
        };
        let r = self
            .junctions
            .add_traverse_dropping(model, traverse, &dropped);
        match r {
            Ok((update, rows)) => Ok(Joined {
                update,
                rows,
                promoted,
            }),
            Err(e) => {
                self.junctions.truncate(h0);
                Err(e)
            }
        }
    }

    /// The dense solution of [`Blocks::absorb_local`] before the traverse:
    /// the junctions `cols`, then the stations of `groups`, with their
    /// estimates and exact joint cofactors.
    fn local_solution(
        &self,
        cols: &[usize],
        groups: &[Arc<Group>],
        params: &ParameterSet,
        x: &[f64],
    ) -> DenseSolution {
        let jn = &self.junctions;
        let mut small = DenseSolution::default();
        let mut global: Vec<usize> = Vec::new();
        let mut t = 0;
        while t < cols.len() {
            let j = cols[t];
            let width = match jn.params.key(j) {
                ParamKey::Station(id, _) => {
                    small
                        .params
                        .push_station_at(id, jn.params.x0(j), jn.params.x0(j + 1));
                    2
                }
                ParamKey::System(id, _) => {
                    let s = small.params.push_traverse(id);
                    for p in 0..5 {
                        small.params.set_x0(s + p, jn.params.x0(j + p));
                    }
                    5
                }
            };
            global.extend(cols[t..t + width].iter().map(|&c| self.global_of[c]));
            small.x.extend(cols[t..t + width].iter().map(|&c| jn.x[c]));
            t += width;
        }
        for g in groups {
            for &lat in &g.stations {
                let ParamKey::Station(id, _) = params.key(lat) else {
                    unreachable!("a group holds stations")
                };
                small
                    .params
                    .push_station_at(id, params.x0(lat), params.x0(lat + 1));
                global.extend([lat, lat + 1]);
                small.x.extend([x[lat], x[lat + 1]]);
            }
        }
        small.q = self.cofactor_block(&global);
        small.capacity = global.len();
        small
    }
}

/// The cofactors among the stations split off at once by
/// [`Blocks::split_all`] (lower triangle, `total` of them, split i's at
/// `offsets[i]`): between splits i and j `G_i Q(cols_i, cols_j) G_j'`, that
/// is `G_i` times `P_j` (`G_j Q_{cols_j, J}`) at the columns `cols_i`, and
/// within one split also the group's own `N^-1` at its `locals`.
fn split_block(
    groups: &[Arc<Group>],
    gains: &[Mat<f64>],
    locals: &[Vec<usize>],
    p: &[Mat<f64>],
    offsets: &[usize],
    total: usize,
) -> Mat<f64> {
    let mut block = Mat::<f64>::zeros(total, total);
    for (i, (g, gi)) in groups.iter().zip(gains).enumerate() {
        let k = g.k();
        for j in 0..=i {
            // G_i Q(cols_i, cols_j) G_j' = G_i (P_j at the columns cols_i)'.
            let pj = Mat::from_fn(gi.ncols(), p[j].nrows(), |c, b| p[j][(b, g.cols[c])]);
            let qij = product(gi.as_ref(), pj.as_ref(), Par::Seq);
            for b in 0..qij.ncols() {
                for a in 0..qij.nrows() {
                    let v = if i == j {
                        let l = &locals[i];
                        if a < b {
                            continue;
                        }
                        0.5 * (qij[(a, b)] + qij[(b, a)])
                            + 0.5 * (g.cof[l[b] * k + l[a]] + g.cof[l[a] * k + l[b]])
                    } else {
                        qij[(a, b)]
                    };
                    block[(offsets[i] + a, offsets[j] + b)] = v;
                }
            }
        }
    }
    block
}

/// Scratch space of [`Blocks::carry`].
#[derive(Debug, Default)]
struct Carry {
    /// Groups a row touches, with the offset of their dense part in `dense`.
    touched: Vec<(usize, usize)>,
    dense: Vec<f64>,
    nonzero: Vec<usize>,
}

/// Global index of a junction solution's parameter.
fn global_index(params: &ParameterSet, key: &ParamKey) -> usize {
    params
        .index(key)
        .expect("every junction parameter is a global one")
}

/// A solution in blocked form: the global parameters, estimate and v'Pv
/// bookkeeping, and the cofactors as [`Blocks`].
#[derive(Debug, Clone, Default)]
pub struct BlockedSolution {
    /// The unknowns, their names and fixed approximate values X0.
    pub(crate) params: ParameterSet,
    /// Corrections x to X0 (internal units), so the estimate is X0 + x.
    pub(crate) x: Vec<f64>,
    /// Running weighted sum of squared residuals v'Pv.
    pub(crate) vtpv: f64,
    /// Number of traverse observations (2 per point).
    pub(crate) n1: usize,
    /// Number of prior observations (5 per traverse, 2 per constraint).
    pub(crate) n2: usize,
    /// The cofactors: the junctions' dense solution and the groups (boxed,
    /// so that the two forms of a solution are about the same size).
    pub(crate) blocks: Box<Blocks>,
}

impl BlockedSolution {
    /// Number of junction parameters.
    pub(crate) fn junction_count(&self) -> usize {
        self.blocks.junctions.params.len()
    }

    /// [`crate::core::solution::Solution::add_traverse`] of a blocked solution.
    pub(crate) fn add_traverse(
        &mut self,
        model: &ModelConfig,
        traverse: &Traverse,
    ) -> Result<TraverseUpdate> {
        self.add_traverse_by(model, traverse, true)
    }

    /// [`BlockedSolution::add_traverse`], through the visited stations'
    /// conditionals ([`marginal`]) only where `marginal` allows it: the
    /// tests hold that path against the promoted one.
    fn add_traverse_by(
        &mut self,
        model: &ModelConfig,
        traverse: &Traverse,
        marginal: bool,
    ) -> Result<TraverseUpdate> {
        if self.params.traverse(&traverse.id).is_some() {
            return Err(AdjustmentError::DuplicateTraverse(traverse.id.clone()));
        }
        let BlockedSolution {
            params,
            x,
            blocks: b,
            ..
        } = self;
        // The groups the traverse visits, with the positions of the stations
        // it visits in each, in order of the first visit.
        let mut visits: Vec<(usize, Vec<usize>)> = Vec::new();
        let mut seen: HashSet<usize> = HashSet::new();
        for p in &traverse.points {
            if let Some(lat) = params.station(&p.station)
                && let Place::Inner { group, local } = b.place[lat]
                && seen.insert(lat)
            {
                match visits.iter_mut().find(|(g, _)| *g == group) {
                    Some((_, positions)) => positions.push(local / 2),
                    None => visits.push((group, vec![local / 2])),
                }
            }
        }
        // Promoted whole (and merged with the traverse's stations) or, when
        // the rows tie the stations and the traverse visits less than half
        // of the group, split (module docs).
        let ties = ties_stations(model);
        let mut whole = Vec::new();
        let mut splits = Vec::new();
        for (key, mut positions) in visits {
            if !ties || 2 * positions.len() >= b.group(key).stations.len() {
                whole.push(key);
            } else {
                positions.sort_unstable();
                splits.push((key, positions));
            }
        }
        let mut undo = Undo {
            junctions: b.junctions.params.len(),
            global_of: b.global_of.len(),
            removed: Vec::new(),
            added: Vec::new(),
            places: Vec::new(),
        };
        if let Err(e) = b.split_all(&splits, params, x, &mut undo) {
            b.restore(undo);
            return Err(e);
        }
        let h0 = b.junctions.params.len();
        let before = b.junctions.x.clone();
        let absorbed = b.absorb(model, traverse, &whole, params, x, marginal);
        let Joined {
            update,
            rows,
            promoted,
        } = match absorbed {
            Ok(r) => r,
            Err(e) => {
                b.restore(undo);
                return Err(e);
            }
        };
        params.push_traverse(&traverse.id);
        let jn = &b.junctions;
        for id in &update.new_stations {
            let j = jn.params.station(id).expect("new station in the junctions");
            params.push_station_at(id, jn.params.x0(j), jn.params.x0(j + 1));
        }
        x.resize(params.len(), 0.0);
        let origin = params
            .station(&traverse.points[0].station)
            .expect("origin station");
        let global_tail: Vec<usize> = (h0..jn.params.len())
            .map(|j| global_index(params, jn.params.key(j)))
            .collect();
        let keep: Vec<bool> = global_tail
            .iter()
            .map(|&g| match params.key(g) {
                ParamKey::System(..) => true,
                ParamKey::Station(id, _) => params.station(id) == Some(origin),
            })
            .collect();
        b.settle(
            params,
            x,
            &Demotion {
                h0,
                before: &before,
                global_tail: &global_tail,
                keep: &keep,
                rows: &rows,
                promoted: &promoted,
            },
        )?;
        self.vtpv += update.innovation.vtpv;
        self.n1 += update.observations;
        self.n2 += 5;
        Ok(update)
    }

    /// [`crate::core::solution::Solution::add_constraint`] of a blocked solution.
    pub(crate) fn add_constraint(&mut self, control: &ControlPoint) -> Result<Absorbed> {
        let BlockedSolution {
            params,
            x,
            blocks: b,
            ..
        } = self;
        let Some(lat) = params.station(&control.station) else {
            // A station no traverse has reached: a group of its own, its
            // prior its conditional.
            let lat = params.push_station(&control.station, control.lat, control.lon);
            x.resize(params.len(), 0.0);
            let info = vec![
                control.sigma_lat_arcsec.powi(-2),
                0.0,
                0.0,
                control.sigma_lon_arcsec.powi(-2),
            ];
            let c = Group::new(vec![lat], info, Vec::new(), Vec::new(), || {
                params.key(lat).name()
            })?;
            b.groups.insert(lat, Arc::new(c));
            b.place.push(Place::Inner {
                group: lat,
                local: 0,
            });
            b.place.push(Place::Inner {
                group: lat,
                local: 1,
            });
            self.n2 += 2;
            return Ok(Absorbed { vtpv: 0.0, dof: 0 });
        };
        let h0 = b.junctions.params.len();
        let before = b.junctions.x.clone();
        let mut promoted = Vec::new();
        let mut station_at = None;
        if let Place::Inner { group, local } = b.place[lat] {
            // The whole group: the constraint's rows then touch junctions
            // only, and the group is demoted again with them.
            let g = Arc::clone(b.groups.get(&group).expect("the station's group"));
            let positions: Vec<usize> = (0..g.stations.len()).collect();
            let base = b.promote(group, &positions, params, x, &mut SharedColumns::default());
            station_at = Some(base + local);
            promoted.push((base, g));
        }
        let absorbed = match b.junctions.add_constraint(control) {
            Ok(a) => a,
            Err(e) => {
                b.junctions.truncate(h0);
                return Err(e);
            }
        };
        let (tail, keep, rows) = match (&promoted[..], station_at) {
            ([(_, g)], Some(at)) => {
                let jn = &b.junctions;
                let rows = constraint_rows(control, at, |k| jn.value(k)).to_vec();
                let tail: Vec<usize> = (0..g.k()).map(|a| g.global(a)).collect();
                let keep = vec![false; tail.len()];
                (tail, keep, rows)
            }
            _ => (Vec::new(), Vec::new(), Vec::new()),
        };
        b.settle(
            params,
            x,
            &Demotion {
                h0,
                before: &before,
                global_tail: &tail,
                keep: &keep,
                rows: &rows,
                promoted: &promoted,
            },
        )?;
        self.vtpv += absorbed.vtpv;
        self.n2 += 2;
        Ok(absorbed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::survey::test_traverses::{crossing_route_stations, traverse};

    /// The blocked solution of two crossing routes under the correlated
    /// model (tau 30 minutes): a route north through N0..N7, then one east
    /// through E0..E6 that crosses it at N3, which it splits off the first
    /// route's group.
    fn crossing_routes() -> BlockedSolution {
        let mut model = ModelConfig::default();
        model.correlation.tau_minutes = Some(30.0);
        let [north, east] = crossing_route_stations();
        let mut s = BlockedSolution::default();
        for t in [traverse("R1", 14, &north), traverse("R2", 16, &east)] {
            s.add_traverse(&model, &t).expect("an accepted traverse");
        }
        s
    }

    /// Every float and index of a blocked form: `Q_JJ` and the junction
    /// estimate, the places, the junctions' global indices, and each group.
    type Fingerprint = (Vec<u64>, Vec<Place>, Vec<usize>, Vec<(usize, Vec<u64>)>);

    /// The [`Fingerprint`] of `b`, for comparisons by bits.
    fn fingerprint(b: &Blocks) -> Fingerprint {
        let n = b.junctions.params.len();
        let q = (0..n)
            .flat_map(|a| (0..=a).map(move |c| (a, c)))
            .map(|(a, c)| b.q(a, c).to_bits())
            .chain(b.junctions.x.iter().map(|v| v.to_bits()))
            .collect();
        let mut groups: Vec<(usize, Vec<u64>)> = b
            .groups
            .iter()
            .map(|(&key, g)| {
                let floats = g
                    .info
                    .iter()
                    .chain(&g.cof)
                    .chain(&g.coupling)
                    .chain(&g.gain)
                    .map(|v| v.to_bits())
                    .chain(g.stations.iter().chain(&g.cols).map(|&i| i as u64))
                    .collect();
                (key, floats)
            })
            .collect();
        groups.sort_unstable_by_key(|g| g.0);
        (q, b.place.clone(), b.global_of.clone(), groups)
    }

    /// A split for good and its undo (what a failed dense update leaves)
    /// restore the blocked form to its bits; and the split itself keeps
    /// every cofactor.
    #[test]
    fn a_split_keeps_the_cofactors_and_its_undo_restores_the_bits() {
        let s = crossing_routes();
        let before = &s.blocks;
        assert!(matches!(
            before.place[s.params.station("N3").unwrap()],
            Place::Junction(_)
        ));
        // Two groups split at once, so that the cofactors between the
        // stations split off either are checked too.
        let mut keys: Vec<usize> = before
            .groups
            .iter()
            .filter(|(_, g)| g.stations.len() >= 3)
            .map(|(key, _)| *key)
            .collect();
        keys.sort_unstable();
        assert!(keys.len() >= 2, "two groups of several stations");
        let moved: Vec<usize> = keys[..2]
            .iter()
            .map(|k| before.groups[k].stations[1])
            .collect();
        let mut b = before.clone();
        let mut undo = Undo {
            junctions: b.junctions.params.len(),
            global_of: b.global_of.len(),
            removed: Vec::new(),
            added: Vec::new(),
            places: Vec::new(),
        };
        let splits = vec![(keys[0], vec![1]), (keys[1], vec![1, 2])];
        b.split_all(&splits, &s.params, &s.x, &mut undo).unwrap();
        for m in moved {
            assert!(matches!(b.place[m], Place::Junction(_)));
        }
        let u = s.params.len();
        for i in (0..u).step_by(3) {
            for j in (0..u).step_by(2) {
                let (was, is) = (before.cofactor(i, j), b.cofactor(i, j));
                let scale = (before.cofactor(i, i) * before.cofactor(j, j)).sqrt();
                // The same cofactor through another ordering: rounding of
                // sums over the junctions and the group (1e-10 relative).
                assert!(
                    (was - is).abs() <= 1e-10 * scale,
                    "Q[{i}, {j}]: {was} against {is}"
                );
            }
        }
        b.restore(undo);
        assert!(fingerprint(&b) == fingerprint(before));
    }

    /// A reverse run's update through its stations' conditionals
    /// ([`marginal`]) against the promoted one, on the diagonal model:
    /// two crossing routes, then each reversed (the first from an inner
    /// origin, N7, which is promoted; the second through the crossing N3,
    /// whose conditional names both routes), then a third pass of the
    /// first. The two are the same arithmetic in another order, so every
    /// cofactor, estimate and v'Pv agrees to rounding: 1e-10 of the scale
    /// (cofactors: of sqrt(Q_ii Q_jj), estimates: of the sigma, v'Pv: of
    /// itself), where the largest differences seen are 1.05e-13, 6e-16
    /// and 5e-15.
    #[test]
    fn a_reverse_run_through_the_conditionals_is_the_promoted_update() {
        let model = ModelConfig::default();
        let [north, east] = crossing_route_stations();
        let reversed = |s: &[(String, f64, f64)]| s.iter().rev().cloned().collect::<Vec<_>>();
        let forward = [traverse("R1", 10, &north), traverse("R2", 11, &east)];
        let mut base = BlockedSolution::default();
        for t in &forward {
            base.add_traverse(&model, t).expect("an accepted traverse");
        }
        let runs = [
            traverse("R3", 12, &reversed(&north)),
            traverse("R4", 13, &reversed(&east)),
            traverse("R5", 14, &north),
        ];
        let (mut marginal, mut promoted) = (base.clone(), base);
        for run in &runs {
            let plan = {
                let b = &marginal.blocks;
                let whole: Vec<usize> = run
                    .points
                    .iter()
                    .filter_map(|p| match b.place[marginal.params.station(&p.station)?] {
                        Place::Inner { group, .. } => Some(group),
                        Place::Junction(_) => None,
                    })
                    .collect();
                b.marginal_plan(&model, run, &whole, &marginal.params)
            };
            assert!(plan.is_some(), "{} goes through the conditionals", run.id);
            let by_marginal = marginal.add_traverse_by(&model, run, true).unwrap();
            let by_promotion = promoted.add_traverse_by(&model, run, false).unwrap();
            assert_eq!(by_marginal.observations, by_promotion.observations);
            assert_eq!(by_marginal.innovation.dof, by_promotion.innovation.dof);
            assert_eq!(by_marginal.local.converged, by_promotion.local.converged);
            let (a, b) = (by_marginal.innovation.vtpv, by_promotion.innovation.vtpv);
            assert!(
                (a - b).abs() <= 1e-10 * b,
                "{}: v'Pv {a} against {b}",
                run.id
            );
            assert!((marginal.vtpv - promoted.vtpv).abs() <= 1e-10 * promoted.vtpv);
            assert_eq!((marginal.n1, marginal.n2), (promoted.n1, promoted.n2));
            assert_eq!(marginal.blocks.place, promoted.blocks.place);
            let u = promoted.params.len();
            assert_eq!(marginal.params.len(), u);
            for i in 0..u {
                let sigma = promoted.blocks.cofactor(i, i).sqrt();
                let (xm, xp) = (marginal.x[i], promoted.x[i]);
                assert!(
                    (xm - xp).abs() <= 1e-10 * sigma,
                    "{}: x[{i}] {xm} against {xp}",
                    run.id
                );
                for j in 0..=i {
                    let (qm, qp) = (
                        marginal.blocks.cofactor(i, j),
                        promoted.blocks.cofactor(i, j),
                    );
                    let scale =
                        (promoted.blocks.cofactor(i, i) * promoted.blocks.cofactor(j, j)).sqrt();
                    assert!(
                        (qm - qp).abs() <= 1e-10 * scale,
                        "{}: Q[{i}, {j}] {qm} against {qp}",
                        run.id
                    );
                }
            }
        }
    }
}
