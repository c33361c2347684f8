//! The factor graph of an adjustment: what is observed, its observation
//! rows at an estimate and their weights.
//!
//! Everything an engine absorbs is an [`Observed`] item (a constraint or a
//! traverse) in order of entry. This module turns items into the rows of
//! [`crate::core::observation`] (whitened when the model is correlated, DESIGN.md
//! section 8), names the parameters they bring, sums v'Pv over them and
//! holds the one check of a row's sigma (`weight`, `root_weight`).
//! `NormalEquations` is what each form of a solution gives the one batch
//! Gauss-Newton driver ([`crate::core::batch`]): the solve of the normal
//! equations of rows at an estimate, and the solution the last solve
//! leaves.
//!
//! It sits at the bottom of the engines: [`crate::core::dense`],
//! [`crate::core::blocked`], [`crate::core::batch`], [`crate::core::relinearization`] and
//! [`crate::network`] import it, and it imports none of them.

use crate::core::correlation::weighted_traverse_rows;
use crate::core::error::{AdjustmentError, Result};
use crate::core::observation::{ObservationRow, constraint_rows, system_prior_rows, traverse_rows};
use crate::core::params::ParameterSet;
use crate::core::{
    model::ModelConfig,
    survey::{ControlPoint, Traverse},
};
use faer::Mat;

/// Something an adjustment observes, in order of entry.
#[derive(Debug, Clone, Copy)]
pub enum Observed<'a> {
    /// A constrained control point.
    Constraint(&'a ControlPoint),
    /// A traverse.
    Traverse(&'a Traverse),
}

/// Parameters in order of entry, exactly as the sequential engine enters them:
/// a constraint brings its station at the published value, a traverse its
/// system parameters and then its new stations at their first observation.
pub fn initial_parameters(items: &[Observed<'_>]) -> ParameterSet {
    let mut params = ParameterSet::default();
    for item in items {
        match item {
            Observed::Constraint(c) => {
                if params.station(&c.station).is_none() {
                    params.push_station(&c.station, c.lat, c.lon);
                }
            }
            Observed::Traverse(t) => {
                params.push_traverse(&t.id);
                for p in &t.points {
                    if params.station(&p.station).is_none() {
                        params.push_station(&p.station, p.lat, p.lon);
                    }
                }
            }
        }
    }
    params
}

/// Every observation row (traverses, system priors, constraints) at `value`,
/// with the number of traverse rows n1 and of prior rows n2. Traverse rows
/// are whitened when the model is correlated.
pub fn all_rows(
    model: &ModelConfig,
    items: &[Observed<'_>],
    params: &ParameterSet,
    value: impl Fn(usize) -> f64 + Copy,
) -> Result<(Vec<ObservationRow>, usize, usize)> {
    let mut rows = Vec::new();
    let (mut n1, mut n2) = (0, 0);
    for item in items {
        let (r, k1, k2) = item_rows(model, item, params, value)?;
        rows.extend(r);
        n1 += k1;
        n2 += k2;
    }
    Ok((rows, n1, n2))
}

/// The observation rows of one item at `value`: a constraint's two, or a
/// traverse's own followed by its five system priors; with the item's
/// traverse and prior row counts.
pub fn item_rows(
    model: &ModelConfig,
    item: &Observed<'_>,
    params: &ParameterSet,
    value: impl Fn(usize) -> f64 + Copy,
) -> Result<(Vec<ObservationRow>, usize, usize)> {
    item_rows_as(model, item, params, value, true)
}

/// [`item_rows`], with the traverse rows whitened (as the engines take
/// them) or as the observation equations give them (`whiten` false: each
/// row one observation, for [`crate::core::correlation::weighted_misclosures`]).
pub fn item_rows_as(
    model: &ModelConfig,
    item: &Observed<'_>,
    params: &ParameterSet,
    value: impl Fn(usize) -> f64 + Copy,
    whiten: bool,
) -> Result<(Vec<ObservationRow>, usize, usize)> {
    Ok(match item {
        Observed::Constraint(c) => {
            let i = params.station(&c.station).expect("constrained station");
            (constraint_rows(c, i, value).to_vec(), 0, 2)
        }
        Observed::Traverse(t) => {
            let mut rows = if whiten {
                weighted_traverse_rows(model, t, params, value)?
            } else {
                traverse_rows(model, t, params, value)
            };
            let n1 = rows.len();
            rows.extend(system_prior_rows(
                model,
                params.traverse(&t.id).expect("traverse"),
                value,
            ));
            (rows, n1, 5)
        }
    })
}

/// v'Pv of every observation at the corrections `x` to the X0 of `params`.
pub(crate) fn vtpv_at(
    model: &ModelConfig,
    items: &[Observed<'_>],
    params: &ParameterSet,
    x: &[f64],
) -> Result<f64> {
    let (rows, _, _) = all_rows(model, items, params, |i| params.x0(i) + x[i])?;
    Ok(rows.iter().map(|r| (r.misclosure / r.sigma).powi(2)).sum())
}

/// The sigma of a row, checked: a sigma that is not a positive number is
/// refused. Every weight of a row comes from here.
fn checked_sigma(row: &ObservationRow) -> Result<f64> {
    if row.sigma.is_finite() && row.sigma > 0.0 {
        Ok(row.sigma)
    } else {
        Err(AdjustmentError::NotFinite(format!(
            "observation sigma {}",
            row.sigma
        )))
    }
}

/// The weight 1/sigma^2 of a row; a sigma that is not a positive number is
/// refused.
pub(crate) fn weight(row: &ObservationRow) -> Result<f64> {
    let sigma = checked_sigma(row)?;
    Ok(1.0 / (sigma * sigma))
}

/// The square root 1/sigma of a row's weight, which whitens it; a sigma
/// that is not a positive number is refused.
pub(crate) fn root_weight(row: &ObservationRow) -> Result<f64> {
    Ok(1.0 / checked_sigma(row)?)
}

/// The normal equations of `rows`, entry by entry: every product of A'PA as
/// `entry(i, j, value)` (both triangles, duplicates not summed), A'P L summed
/// into the u x 1 `rhs`.
pub(crate) fn normal_entries(
    rows: &[ObservationRow],
    rhs: &mut Mat<f64>,
    mut entry: impl FnMut(usize, usize, f64),
) -> Result<()> {
    for row in rows {
        let w = weight(row)?;
        for &(i, a) in &row.coefficients {
            rhs[(i, 0)] += a * w * row.misclosure;
            for &(j, b) in &row.coefficients {
                entry(i, j, a * b * w);
            }
        }
    }
    Ok(())
}

/// What a converged batch iteration ends with, whatever the form: the
/// parameters, the estimate and the v'Pv bookkeeping.
#[derive(Debug)]
pub(crate) struct Estimate {
    /// The parameters and their X0.
    pub(crate) params: ParameterSet,
    /// Corrections x to X0 at the converged estimate.
    pub(crate) x: Vec<f64>,
    /// v'Pv of every observation there.
    pub(crate) vtpv: f64,
    /// Number of traverse observations n1.
    pub(crate) n1: usize,
    /// Number of prior observations n2.
    pub(crate) n2: usize,
}

/// One form's side of the batch Gauss-Newton iteration
/// ([`crate::core::batch`]): the normal equations of the rows at an estimate,
/// solved for the correction, and the solution the last solve leaves. The
/// driver owns the loop, the convergence rule and the report.
pub(crate) trait NormalEquations {
    /// What a solve leaves for the cofactors (the factored normal matrix).
    type Factor;
    /// The solution of this form.
    type Solution;

    /// Assembles and solves the normal equations of `rows` (whitened, at
    /// the current estimate of `params`): the correction of every
    /// parameter, by global index, to subtract from x, and the factor.
    fn solve(
        &self,
        rows: &[ObservationRow],
        params: &ParameterSet,
    ) -> Result<(Vec<f64>, Self::Factor)>;

    /// The solution at the converged `estimate`, with the cofactors of the
    /// last solve's `factor` (whose linearization point differs from the
    /// estimate by less than the last correction).
    fn solution(self, factor: Self::Factor, estimate: Estimate) -> Self::Solution;
}
