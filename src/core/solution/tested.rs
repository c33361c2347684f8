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
//! longitudes), so the correction is the block's: its `A Q A'` uses
//! `Q' = (N + A'PA - A0'PA0)^-1` over the block's rows, to first order,
//! `A Q' A' = A Q A' - Y' (A'PA - A0'PA0) Y` with `Y = Q A'`. What that
//! leaves is second order in the block's change relative to `Q`, against
//! first order without it. The other component's rows observe the other
//! coordinate, so their change is not magnified either, as other
//! traverses' is not: with them the worst w difference from the batch over
//! 384 random correlated surveys was 4.5e-3 of max(1, |w|), without them
//! 2.8e-3 (without any correction, 0.24), and they cost as much again (at
//! 21,620 parameters, tau 30 min, the quality summary took 295 ms
//! uncorrected, 389 ms with the blocks' own correction and 521 ms with
//! both components'). The diagonal model's own-row replacement, applied to
//! each correlated row with its weight `P_ii`, costs O(n) a row but left w
//! up to 0.25 from the batch: with tau = 30 min and points 5 min apart,
//! `P_i,i+1` is about half of `P_ii`, so a row's neighbours carry as much
//! of its information as it does.

use super::Solution;
use crate::core::correlation::component_factors;
use crate::core::error::Result;
use crate::core::model::ModelConfig;
use crate::core::observation::{ObservationRow, touched_parameters, traverse_rows};
use crate::core::survey::Traverse;
use faer::Mat;

impl Solution {
    /// `a Q a'` of each of `rows` (the rows of `traverse` at the current
    /// estimate, as [`traverse_rows`] gives them), with `Q` corrected for
    /// the row's own relinearization ([`relinearized_form`]). Without a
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
        let current: Vec<&[(usize, f64)]> =
            rows.iter().map(|r| r.coefficients.as_slice()).collect();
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

    /// `A Q A'` of the latitude and of the longitude rows of `traverse`
    /// (rows 0, 2, 4, ... and 1, 3, 5, ... of `rows`, its rows at the
    /// current estimate: n x n each, in point order) under the correlated
    /// `model`, with `Q` corrected to first order for the traverse's own
    /// relinearization (module docs). The product is formed from the block
    /// of `Q` over the parameters the rows touch: `y_i = Q a_i'` from the
    /// seven columns each row touches, then `(A Q A')_ij = a_j y_i`.
    ///
    /// # Errors
    ///
    /// A covariance of the traverse that is not positive definite (it was
    /// factored when the traverse was absorbed: it cannot be).
    pub fn tested_cofactor_blocks(
        &self,
        model: &ModelConfig,
        traverse: &Traverse,
        rows: &[ObservationRow],
    ) -> Result<[Mat<f64>; 2]> {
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
        let current = local(rows);
        let (k, m) = (touched.len(), rows.len());
        let mut y = Mat::<f64>::zeros(k, m);
        for (i, row) in current.iter().enumerate() {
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
        // (A Q A1')_ij = a_i y_j over one component's rows `c`, for the rows
        // `a` (A1 itself, or A0): only the component's own block is used.
        let form = |a: &[Vec<(usize, f64)>], c: &[usize]| {
            Mat::from_fn(c.len(), c.len(), |i, j| {
                a[c[i]].iter().map(|&(p, v)| v * y[(p, c[j])]).sum()
            })
        };
        let components: [Vec<usize>; 2] =
            [(0..m).step_by(2).collect(), (1..m).step_by(2).collect()];
        let mut blocks = components.each_ref().map(|c| form(&current, c));
        let Some(old) = self.rows_as_linearized(model, traverse, rows) else {
            return Ok(blocks);
        };
        let old = local(&old);
        let factors = component_factors(model, traverse)?;
        for ((block, c), p) in blocks.iter_mut().zip(&components).zip(&factors.weight) {
            // Y' (A1' P A1 - A0' P A0) Y over the component's own rows: with
            // X1 = A1 Y (the block itself) and X0 = A0 Y there, X1' P X1 -
            // X0' P X0 is the symmetric part of (X1 - X0)' P (X1 + X0), one
            // product fewer.
            let x0 = form(&old, c);
            let t = p * (&*block + &x0);
            let d = (&*block - &x0).transpose() * t;
            *block -= (&d + d.transpose()) * faer::Scale(0.5);
        }
        Ok(blocks)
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
        let old = traverse_rows(model, traverse, self.params(), |i| values[&i]);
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
