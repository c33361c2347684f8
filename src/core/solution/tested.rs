//! The cofactors the tests of a traverse's rows use (DESIGN.md section 6):
//! `a Q a'` of each row with `Q` corrected for that row's own change of
//! linearization since the traverse entered the cofactors
//! ([`crate::core::linearization`] says why only that part matters).
//!
//! `Q` is the inverse of a normal matrix `N` that holds the row `a0 / sigma`
//! as it was linearized; the row at the current estimate is `a`. With the
//! row replaced, `Q' = (N + a'a / sigma^2 - a0'a0 / sigma^2)^-1`, and by
//! Woodbury with `V = [a; a0]`, `W = diag(1, -1) / sigma^2`:
//!
//! ```text
//! a Q' a' = a Q a' - g' M^-1 g,   M = W^-1 + V Q V',   g = V Q a',
//! ```
//!
//! a 2 x 2 system in `a Q a'`, `a0 Q a0'` and `a Q a0'`. `M` is indefinite
//! and well conditioned (its determinant is about `-sigma^4`).
//!
//! Under the correlated model (DESIGN.md section 8) a row's weight is tied
//! to every row of its component block (the traverse's latitudes, or its
//! longitudes), so the replacement is the block's: `Q' = (N_o + A'PA)^-1`
//! with `N_o = N - A0'PA0`, exactly, by Woodbury twice:
//!
//! ```text
//! A Q_o A' = X1 + X10 C^-1 X10',   C = Sigma - X0,
//! A Q' A'  = Sigma - Sigma M^-1 Sigma,   M = Sigma + A Q_o A',
//! ```
//!
//! with `X1 = A Q A'`, `X10 = A Q A0'` and `X0 = A0 Q A0'` over the block's
//! rows (then `P Q_vv P = M^-1`). That is what it is; it is computed the
//! other way round, `A` added first and `A0` removed after
//! ([`replaced_block`]), because `C` is singular where the block alone
//! determines some combination of parameters, while the matrices that way
//! are positive definite whenever `Q'` exists. It costs two Cholesky
//! factorizations, three triangular solves and four products of n x n
//! matrices a block (a third factorization and a fourth solve where the
//! quality summary's bound is wanted, [`Solution::tested_cofactor_blocks`]),
//! against the two products of the first-order replacement
//! `A Q A' - Y'(A'PA - A0'PA0)Y` it replaced, whose remainder, second order
//! in the block's change relative to `Q`, left w up to 5.3e-3 of
//! max(1, |w|) from the batch over 640 random correlated surveys (9.3e-4
//! now, over 1,600 revisions of them). The other component's rows observe
//! the other coordinate, so their change is not magnified, as other
//! traverses' is not: with them in the first-order correction the worst w
//! difference was 4.5e-3, without them 2.8e-3 (without any correction,
//! 0.24). The diagonal
//! model's own-row replacement, applied to each correlated row with its
//! weight `P_ii`, costs O(n) a row but left w up to 0.25 from the batch:
//! with tau = 30 min and points 5 min apart, `P_i,i+1` is about half of
//! `P_ii`, so a row's neighbours carry as much of its information as it
//! does.

use super::Solution;
use crate::core::correlation::{component_factors, covariance};
use crate::core::error::Result;
use crate::core::model::ModelConfig;
use crate::core::observation::{ObservationRow, touched_parameters};
use crate::core::params::Component;
use crate::core::survey::Traverse;
use faer::linalg::triangular_solve::solve_lower_triangular_in_place;
use faer::{Mat, Par, Side};

impl Solution {
    /// `a Q a'` of each of `rows` (the rows of `traverse` at the current
    /// estimate, as [`crate::core::observation::traverse_rows`] gives
    /// them), with `Q` corrected for the row's own relinearization
    /// ([`relinearized_form`]). Without a
    /// recorded linearization point (none is missing for a traverse the
    /// solution holds) the forms are `Q`'s own.
    pub fn tested_quadratic_forms(
        &self,
        model: &ModelConfig,
        traverse: &Traverse,
        rows: &[ObservationRow],
    ) -> Vec<f64> {
        self.tested_forms(model, traverse, rows)
            .into_iter()
            .map(|f| f.tested)
            .collect()
    }

    /// [`Solution::tested_quadratic_forms`] with, for each row, `a0 Q a0'`
    /// of the row as it entered the cofactors beside it: what a bound on
    /// the row's later tests needs ([`crate::analysis::bounds`]).
    pub fn tested_forms(
        &self,
        model: &ModelConfig,
        traverse: &Traverse,
        rows: &[ObservationRow],
    ) -> Vec<TestedForm> {
        let all: Vec<usize> = (0..rows.len()).collect();
        self.tested_forms_of(model, traverse, rows, &all)
    }

    /// [`Solution::tested_forms`] of the rows `which` (ascending indices
    /// into `rows`, all the traverse's rows) alone, in that order: the
    /// same bits as those rows' entries of the whole, since each row's
    /// forms are its own (the blocked form's gathered blocks hold the same
    /// entries of `Q` whichever rows share them).
    pub fn tested_forms_of(
        &self,
        model: &ModelConfig,
        traverse: &Traverse,
        rows: &[ObservationRow],
        which: &[usize],
    ) -> Vec<TestedForm> {
        let current: Vec<&[(usize, f64)]> = which
            .iter()
            .map(|&n| rows[n].coefficients.as_slice())
            .collect();
        let Some(old) = self.rows_as_linearized(model, traverse, rows) else {
            return self
                .quadratic_forms(&current)
                .into_iter()
                .map(|q| TestedForm {
                    tested: q,
                    as_entered: None,
                })
                .collect();
        };
        let rows: Vec<&ObservationRow> = which.iter().map(|&n| &rows[n]).collect();
        let old: Vec<&ObservationRow> = which.iter().map(|&n| &old[n]).collect();
        let change: Vec<Vec<(usize, f64)>> = rows
            .iter()
            .zip(&old)
            .map(|(a, a0)| {
                a.coefficients
                    .iter()
                    .zip(&a0.coefficients)
                    .map(|(&(i, x), &(_, y))| (i, x - y))
                    .collect()
            })
            .collect();
        // One call for the three forms of every row, each row's three in a
        // row: they touch the same parameters, so the blocked form gathers
        // their block of `Q_JJ` once.
        let all: Vec<&[(usize, f64)]> = current
            .iter()
            .zip(&old)
            .zip(&change)
            .flat_map(|((&a, a0), d)| [a, a0.coefficients.as_slice(), d.as_slice()])
            .collect();
        let q = self.quadratic_forms(&all);
        rows.iter()
            .zip(q.chunks_exact(3))
            .map(
                |(row, q)| match replaced_form(row.sigma * row.sigma, q[0], q[1], q[2]) {
                    Some(tested) => TestedForm {
                        tested,
                        as_entered: Some(q[1]),
                    },
                    None => TestedForm {
                        tested: q[0],
                        as_entered: None,
                    },
                },
            )
            .collect()
    }

    /// `A Q' A'` of the latitude and of the longitude rows of `traverse`
    /// (rows 0, 2, 4, ... and 1, 3, 5, ... of `rows`, its rows at the
    /// current estimate: n x n each, in point order) under the correlated
    /// `model`, with each block's own rows in `Q` replaced by the rows at
    /// the current estimate (module docs). The products are formed from the
    /// block of `Q` over the parameters the rows touch: `y_i = Q a_i'` from
    /// the seven columns each row touches, then `(A Q A')_ij = a_j y_i`.
    ///
    /// # Errors
    ///
    /// A covariance of the traverse that is not positive definite (it was
    /// factored when the traverse was absorbed: it cannot be).
    ///
    /// With `widening` the blocks carry `trace(Sigma C^-1)` where it is
    /// finite (what [`crate::analysis::bounds`] needs; one factorization
    /// and one solve more a block).
    pub fn tested_cofactor_blocks(
        &self,
        model: &ModelConfig,
        traverse: &Traverse,
        rows: &[ObservationRow],
        widening: bool,
    ) -> Result<TestedBlocks> {
        let touched = touched_parameters(rows);
        let q = self.cofactor_block(&touched);
        let local = |rows: &[ObservationRow]| -> Vec<Vec<(usize, f64)>> {
            rows.iter()
                .map(|r| {
                    r.coefficients
                        .iter()
                        .map(|&(i, a)| (touched.binary_search(&i).expect("touched"), a))
                        .collect()
                })
                .collect()
        };
        let k = touched.len();
        // Y = Q A' over the touched parameters, one column per row.
        let product = |rows: &[Vec<(usize, f64)>]| {
            let mut y = Mat::<f64>::zeros(k, rows.len());
            for (i, row) in rows.iter().enumerate() {
                let col = y
                    .col_mut(i)
                    .try_as_col_major_mut()
                    .expect("contiguous")
                    .as_slice_mut();
                for &(p, a) in row {
                    for (yc, qc) in col.iter_mut().zip(q.col_as_slice(p)) {
                        *yc += a * qc;
                    }
                }
            }
            y
        };
        // (A Q B')_ij = a_i y_j over one component's rows `c`, with y the
        // columns of Q B': only the component's own block is formed.
        let form = |a: &[Vec<(usize, f64)>], y: &Mat<f64>, c: &[usize]| {
            Mat::from_fn(c.len(), c.len(), |i, j| {
                a[c[i]].iter().map(|&(p, v)| v * y[(p, c[j])]).sum()
            })
        };
        let current = local(rows);
        let m = rows.len();
        let y = product(&current);
        let components: [Vec<usize>; 2] =
            [(0..m).step_by(2).collect(), (1..m).step_by(2).collect()];
        let diag = (0..k).map(|p| q[(p, p)]).collect();
        let uncorrected = components.each_ref().map(|c| form(&current, &y, c));
        let Some(old) = self.rows_as_linearized(model, traverse, rows) else {
            return Ok(TestedBlocks {
                blocks: uncorrected,
                replaced: [false, false],
                removal: [None, None],
                touched,
                diag,
            });
        };
        let old = local(&old);
        let y0 = product(&old);
        let tau = model
            .correlation
            .tau_hours()
            .expect("correlated tests are of the correlated model");
        let factors = component_factors(model, traverse)?;
        let mut removal = [None, None];
        let mut replaced = [false, false];
        let mut blocks = uncorrected;
        for (c, component) in [Component::Lat, Component::Lon].into_iter().enumerate() {
            let sigma = covariance(model, traverse, component, tau);
            let x10 = form(&current, &y0, &components[c]);
            let x0 = form(&old, &y0, &components[c]);
            if let Some(block) = replaced_block(&sigma, &blocks[c], &x10, &x0) {
                blocks[c] = block;
                replaced[c] = true;
                if widening {
                    removal[c] = removal_widening(&sigma, &factors.lower[c], &x0);
                }
            }
        }
        Ok(TestedBlocks {
            blocks,
            replaced,
            removal,
            touched,
            diag,
        })
    }

    /// The rows of `traverse` at its recorded linearization point, each with
    /// its coefficients in the order of the same row of `rows` (the
    /// observation equations build them in one order at any point); `None`
    /// if no point is recorded.
    fn rows_as_linearized(
        &self,
        model: &ModelConfig,
        traverse: &Traverse,
        rows: &[ObservationRow],
    ) -> Option<Vec<ObservationRow>> {
        let values = self.linearized.values(traverse, self.params())?;
        let old = self.traverse_rows(model, traverse, |i| values[&i]);
        let aligned = old.len() == rows.len()
            && old.iter().zip(rows).all(|(a0, a)| {
                a0.coefficients.len() == a.coefficients.len()
                    && a0
                        .coefficients
                        .iter()
                        .zip(&a.coefficients)
                        .all(|(x, y)| x.0 == y.0)
            });
        aligned.then_some(old)
    }
}

/// `A1 Q' A1'` of one component block whose rows `A0` in `Q` are replaced
/// by `A1` (module docs), from `Sigma`, `X1 = A1 Q A1'`, `X10 = A1 Q A0'`
/// and `X0 = A0 Q A0'`; `None` where a factorization fails (it cannot:
/// both matrices factored are positive definite whenever
/// `N + A1'PA1 - A0'PA0` is).
fn replaced_block(
    sigma: &Mat<f64>,
    x1: &Mat<f64>,
    x10: &Mat<f64>,
    x0: &Mat<f64>,
) -> Option<Mat<f64>> {
    // First A1 in: Q1 = Q - Y (Sigma + X1)^-1 Y', always positive definite;
    // then A0 out of Q1, whose Sigma - A0 Q1 A0' is positive definite when
    // the result is. (The other order, A0 out of Q first, fails where the
    // block alone determines something: C = Sigma - X0 is singular there.)
    let l1 = (sigma + x1).llt(Side::Lower).ok()?;
    let l1 = l1.L();
    let solve = |b: &Mat<f64>| {
        let mut x = b.clone();
        solve_lower_triangular_in_place(l1, x.as_mut(), Par::Seq);
        x
    };
    let (w1, w10) = (solve(x1), solve(x10));
    // A1 Q1 A1', A0 Q1 A0' and A1 Q1 A0'.
    let aqa = x1 - w1.transpose() * &w1;
    let a0qa0 = x0 - w10.transpose() * &w10;
    let aqa0 = x10 - w1.transpose() * &w10;
    let l2 = (sigma - &a0qa0).llt(Side::Lower).ok()?;
    // A1 Q' A1' = A1 Q1 A1' + (A1 Q1 A0') (Sigma - A0 Q1 A0')^-1 (A0 Q1 A1').
    let mut r = aqa0.transpose().to_owned();
    solve_lower_triangular_in_place(l2.L(), r.as_mut(), Par::Seq);
    Some(aqa + r.transpose() * &r)
}

/// `trace(Sigma C^-1)` with `C = Sigma - X0`, `X0 = A0 Q A0'` of a block
/// (`Sigma = L L'`, `lower` being `L`), which bounds how much larger
/// `Q_o = (N - A0' P A0)^-1` is than `Q` (`Q_o <= trace(Sigma C^-1) Q`,
/// [`crate::analysis::bounds`]); `None` where `C` is not positive definite:
/// the block's rows are all that determines some combination of
/// parameters, and `Q_o` is unbounded.
fn removal_widening(sigma: &Mat<f64>, lower: &Mat<f64>, x0: &Mat<f64>) -> Option<f64> {
    let lc = (sigma - x0).llt(Side::Lower).ok()?;
    // trace(Sigma C^-1) = ||Lc^-1 L||_F^2.
    let mut v = lower.clone();
    solve_lower_triangular_in_place(lc.L(), v.as_mut(), Par::Seq);
    let t = v.squared_norm_l2();
    t.is_finite().then_some(t)
}

/// The correlated tests' cofactors of a traverse
/// ([`Solution::tested_cofactor_blocks`]).
#[derive(Debug, Clone)]
pub struct TestedBlocks {
    /// `A Q' A'` of the latitude and of the longitude rows.
    pub blocks: [Mat<f64>; 2],
    /// Per component, whether its block's own rows were replaced
    /// ([`replaced_block`]); where not, the block is `Q`'s own.
    pub replaced: [bool; 2],
    /// Per component, `trace(Sigma C^-1)` where it was asked for, the block
    /// replaced and `C` positive definite ([`removal_widening`]); `None`
    /// otherwise.
    pub removal: [Option<f64>; 2],
    /// The parameters the rows touch, ascending.
    pub touched: Vec<usize>,
    /// `Q_jj` of each of `touched`.
    pub diag: Vec<f64>,
}

/// The cofactor forms of one observation row ([`Solution::tested_forms`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TestedForm {
    /// `a Q' a'`: the row at the current estimate, `Q` with the row's own
    /// contribution replaced by it ([`relinearized_form`]).
    pub tested: f64,
    /// `a0 Q a0'`: the row as it entered `Q`, in `Q` as it stands; `None`
    /// where `tested` is `Q`'s own form, uncorrected (no linearization
    /// point recorded, or a singular replacement).
    pub as_entered: Option<f64>,
}

/// `a Q' a'` of a row whose own contribution to `Q` is replaced (module
/// docs): `var` is the row's sigma^2, `q11 = a Q a'` at the current
/// linearization, `q00 = a0 Q a0'` at the recorded one and `qdd = (a - a0)
/// Q (a - a0)'` (so that `a Q a0'` is `(q11 + q00 - qdd) / 2` without a
/// bilinear form). An unchanged row (`a0 = a`) keeps `q11`; a singular `M`
/// (it cannot be: its determinant is about `-var^2`) keeps it too.
///
/// ```
/// use isnet::core::solution::relinearized_form;
/// // One parameter with Q = 1 / (a0^2 + 4) (the row a0 and another of
/// // weight 4), sigma = 1: replacing a0 = 1 by a = 1.1 gives
/// // Q' = 1 / (1.21 + 4), so a Q' a' = 1.21 / 5.21.
/// let q = 1.0 / 5.0;
/// let (a, a0) = (1.1_f64, 1.0_f64);
/// let got = relinearized_form(1.0, a * a * q, a0 * a0 * q, (a - a0).powi(2) * q);
/// assert!((got - 1.21 / 5.21).abs() < 1e-15);
/// // An unchanged row keeps its form.
/// assert!((relinearized_form(1.0, q, q, 0.0) - q).abs() < 1e-17);
/// ```
pub fn relinearized_form(var: f64, q11: f64, q00: f64, qdd: f64) -> f64 {
    replaced_form(var, q11, q00, qdd).unwrap_or(q11)
}

/// [`relinearized_form`], `None` where `M` is singular.
fn replaced_form(var: f64, q11: f64, q00: f64, qdd: f64) -> Option<f64> {
    let q10 = 0.5 * (q11 + q00 - qdd);
    let (m11, m10, m00) = (var + q11, q10, q00 - var);
    let det = m11 * m00 - m10 * m10;
    if !det.is_finite() || det == 0.0 {
        return None;
    }
    Some(q11 - (q11 * q11 * m00 - 2.0 * q11 * q10 * m10 + q10 * q10 * m11) / det)
}
