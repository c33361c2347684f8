//! Batch Gauss-Newton adjustment of every observation (DESIGN.md section 4).
//!
//! `x = -(A1' P1 A1 + P2)^-1 (A1' P1 L1 + P2 L2)`, iterated to convergence,
//! with `Q = (A1' P1 A1 + P2)^-1` and v'Pv summed over every residual at the
//! converged estimate. It is the reference the sequential engine must equal
//! and the re-solve that re-linearizes a network.
//!
//! One driver runs the iteration for both forms of a solution (the loop,
//! the convergence rules [`converged`] and [`stalled`], [`MAX_ITERATIONS`] and the
//! [`BatchReport`]); each form gives its solve of the normal equations
//! (`factors::NormalEquations`): the dense one a Cholesky of the
//! whole normal matrix ([`crate::core::dense`]), the blocked one the groups
//! eliminated onto the junctions ([`crate::core::blocked`]). [`adjust`] and
//! [`adjust_blocked`] choose the form. The batch sits above the forms and
//! [`crate::core::solution`]; none of them imports it.

use crate::core::blocked::BlockedNormal;
use crate::core::dense::DenseNormal;
use crate::core::error::{AdjustmentError, Result};
use crate::core::factors::{
    Estimate, NormalEquations, Observed, all_rows, initial_parameters, normal_entries, vtpv_at,
};
use crate::core::model::ModelConfig;
use crate::core::params::ParameterSet;
use crate::core::solution::{Form, Solution};
use faer::linalg::solvers::Solve;
use faer::{Mat, Side};

/// Largest correction (internal units: arcseconds or ppm) at which the
/// iteration has converged. 1e-9" is 3e-5 mm, far below any tolerance of use.
pub const CONVERGENCE: f64 = 1e-9;
/// Largest correction (internal units) that may be rounding rather than
/// convergence: 1e-7" is 3 micrometres.
pub const ROUNDING_FLOOR: f64 = 1e-7;

/// Whether a Gauss-Newton iteration whose largest correction was `step`,
/// after one of `previous`, has converged: below [`CONVERGENCE`], or below
/// [`ROUNDING_FLOOR`] without having shrunk to a quarter of the previous
/// one. The iteration contracts by 1e-2 to 1e-5 per step on this bilinear
/// model, so a correction that stops shrinking at that size is rounding:
/// with the correlated model's whitened rows the corrections of converged
/// surveys were seen wandering between 6e-10 and 2e-9 for ten steps.
///
/// ```
/// use isnet::core::batch::converged;
/// assert!(converged(5e-10, 1e-5));
/// assert!(!converged(2e-9, 1.6e-8)); // still contracting
/// assert!(converged(1.6e-9, 1.9e-9)); // no longer contracting: rounding
/// assert!(!converged(1e-6, 1e-6)); // too large to be rounding
/// ```
pub fn converged(step: f64, previous: f64) -> bool {
    step < CONVERGENCE || (step < ROUNDING_FLOOR && step > 0.25 * previous)
}

/// Iterations over which [`stalled`] judges a stall.
pub const STALL_WINDOW: usize = 8;

/// Whether the corrections `steps` (in order of the iterations) have
/// stopped shrinking at a rounding floor above [`ROUNDING_FLOOR`]: the
/// smallest of the last [`STALL_WINDOW`] is below ten times that floor and
/// no smaller than a quarter of the smallest of the [`STALL_WINDOW`]
/// before. Gauss-Newton contracts by 1e-2 to 1e-5 per step on this model,
/// so eight steps that do not gain a factor of four are rounding. The
/// floor is that high in a network dragged far by a blunder (a constraint
/// 20 degrees from its station, found by the blunder property test): the
/// corrections wandered between 4e-8 and 2e-6 arcseconds for 50
/// iterations, where [`converged`] can only stop by chance (a step below
/// 1e-7 right after one less than four times larger). A stall leaves the
/// estimate within the floor of the solution (1e-6" is 0.03 mm).
///
/// ```
/// use isnet::core::batch::stalled;
/// let wandering = [1.6e-6, 1.3e-6, 1.3e-6, 1.8e-6, 1.4e-7, 1e-6, 7.6e-7, 1.1e-6,
///                  7.7e-7, 9.6e-7, 4.7e-7, 9.6e-7, 4.1e-7, 1.4e-6, 6.8e-7, 6e-7];
/// assert!(stalled(&wandering));
/// assert!(!stalled(&wandering[..15])); // two windows are needed
/// let contracting: Vec<f64> = (0..16).map(|k| 1e-6 * 0.5f64.powi(k)).collect();
/// assert!(!stalled(&contracting));
/// ```
pub fn stalled(steps: &[f64]) -> bool {
    let n = steps.len();
    if n < 2 * STALL_WINDOW {
        return false;
    }
    let smallest = |s: &[f64]| s.iter().copied().fold(f64::INFINITY, f64::min);
    let last = smallest(&steps[n - STALL_WINDOW..]);
    let before = smallest(&steps[n - 2 * STALL_WINDOW..n - STALL_WINDOW]);
    last < 10.0 * ROUNDING_FLOOR && last >= 0.25 * before
}

/// Iterations after which the adjustment gives up.
pub const MAX_ITERATIONS: usize = 50;

/// How the iteration went.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BatchReport {
    /// Gauss-Newton iterations run.
    pub iterations: usize,
    /// Largest correction of the last iteration, internal units.
    pub last_step: f64,
}

/// Adjusts `items` in the dense form from `start` (its parameters and
/// estimate; the initial parameters of `items` when `None`), iterating to
/// convergence.
///
/// ```
/// use isnet::core::batch::adjust;
/// use isnet::core::factors::Observed;
/// use isnet::core::{model::ModelConfig, survey::{Traverse, TraverseInput}};
/// let input: TraverseInput = serde_json::from_str(r#"{"id": "T1", "points": [
///   {"station": "A", "time": "1980-06-10T14:00:00Z", "lat": 49.0, "lon": -98.0},
///   {"station": "B", "time": "1980-06-10T14:30:00Z", "lat": 49.2, "lon": -98.0}]}"#).unwrap();
/// let t = Traverse::from_input(&input, |_| false).unwrap();
/// let (s, report) = adjust(&ModelConfig::default(), &[Observed::Traverse(&t)], None).unwrap();
/// assert_eq!(s.dof(), 0);
/// assert!(s.vtpv() < 1e-20);
/// assert!(report.iterations <= 3);
/// ```
pub fn adjust(
    model: &ModelConfig,
    items: &[Observed<'_>],
    start: Option<&Solution>,
) -> Result<(Solution, BatchReport)> {
    let (params, x) = start_point(items, start);
    let (solution, report) = gauss_newton(model, items, params, x, DenseNormal)?;
    Ok((at_estimate(Form::Dense(solution), items), report))
}

/// [`adjust`] in blocked form (Helmert blocking, [`crate::core::blocked`]): the
/// normal equations by group and junction, the groups eliminated (the
/// Schur complement `N_JJ - N_Jg N_gg^-1 N_gJ`), a dense Cholesky of the
/// junction system and back substitution in each step; `Q_JJ` is the
/// inverse of the last Schur complement. The junctions are the system
/// parameters and the traverses' origins, and with correlated rows the
/// stations the partition splits off (in an area survey, the crossings).
pub fn adjust_blocked(
    model: &ModelConfig,
    items: &[Observed<'_>],
    start: Option<&Solution>,
) -> Result<(Solution, BatchReport)> {
    let (params, x) = start_point(items, start);
    let normal = BlockedNormal::new(model, items, &params);
    let (solution, report) = gauss_newton(model, items, params, x, normal)?;
    Ok((at_estimate(Form::Blocked(solution), items), report))
}

/// The batch solution of `form` with every traverse of `items` linearized
/// at its estimate: the cofactors are those of the last solve, whose
/// linearization point differs from it by the last correction (below 1e-7",
/// 3 micrometres).
fn at_estimate(form: Form, items: &[Observed<'_>]) -> Solution {
    let mut solution = Solution::from_form(form);
    for item in items {
        if let Observed::Traverse(t) = item {
            solution.record_linearization(t);
        }
    }
    solution
}

/// The parameters and estimate of `start`, or the initial parameters of
/// `items` at their X0.
fn start_point(items: &[Observed<'_>], start: Option<&Solution>) -> (ParameterSet, Vec<f64>) {
    match start {
        Some(s) => (s.params().clone(), s.x().to_vec()),
        None => {
            let p = initial_parameters(items);
            let n = p.len();
            (p, vec![0.0; n])
        }
    }
}

/// The Gauss-Newton iteration over either form: every row at the estimate,
/// the form's solve of their normal equations, the correction applied,
/// until [`converged`]; then v'Pv of every observation at the converged
/// estimate and the form's solution from the last solve.
fn gauss_newton<N: NormalEquations>(
    model: &ModelConfig,
    items: &[Observed<'_>],
    params: ParameterSet,
    mut x: Vec<f64>,
    normal: N,
) -> Result<(N::Solution, BatchReport)> {
    let mut last_step = f64::INFINITY;
    let mut steps = Vec::with_capacity(MAX_ITERATIONS);
    for iteration in 1..=MAX_ITERATIONS {
        let previous_step = last_step;
        let value = |i: usize| params.x0(i) + x[i];
        let (rows, n1, n2) = all_rows(model, items, &params, value)?;
        let (correction, factor) = normal.solve(&rows, &params)?;
        last_step = 0.0;
        for (xi, &d) in x.iter_mut().zip(&correction) {
            if !d.is_finite() {
                return Err(AdjustmentError::NotFinite("batch correction".into()));
            }
            *xi -= d;
            last_step = last_step.max(d.abs());
        }
        steps.push(last_step);
        if converged(last_step, previous_step) || stalled(&steps) {
            let vtpv = vtpv_at(model, items, &params, &x)?;
            let estimate = Estimate {
                params,
                x,
                vtpv,
                n1,
                n2,
            };
            return Ok((
                normal.solution(factor, estimate),
                BatchReport {
                    iterations: iteration,
                    last_step,
                },
            ));
        }
    }
    Err(AdjustmentError::NotConverged {
        iterations: MAX_ITERATIONS,
        last_step,
    })
}

/// One Gauss-Newton step of the batch adjustment at `start`, solved with a
/// sparse Cholesky (faer, AMD fill-reducing ordering), solution only: what a
/// re-solve of the network costs without any covariance. It is the baseline
/// the sequential engines are measured against. Returns the corrections x
/// (to the same X0 as `start`) after the step.
///
/// ```
/// use isnet::core::batch::{adjust, sparse_step};
/// use isnet::core::factors::Observed;
/// use isnet::core::{model::ModelConfig, survey::{Traverse, TraverseInput}};
/// let input: TraverseInput = serde_json::from_str(r#"{"id": "T1", "points": [
///   {"station": "A", "time": "1980-06-10T14:00:00Z", "lat": 49.0, "lon": -98.0},
///   {"station": "B", "time": "1980-06-10T14:30:00Z", "lat": 49.2, "lon": -98.0}]}"#).unwrap();
/// let t = Traverse::from_input(&input, |_| false).unwrap();
/// let items = [Observed::Traverse(&t)];
/// let (s, _) = adjust(&ModelConfig::default(), &items, None).unwrap();
/// // At the converged solution the step stays put.
/// let x = sparse_step(&ModelConfig::default(), &items, &s).unwrap();
/// assert!((0..x.len()).all(|i| (x[i] - (s.value(i) - s.params().x0(i))).abs() < 1e-9));
/// ```
pub fn sparse_step(
    model: &ModelConfig,
    items: &[Observed<'_>],
    start: &Solution,
) -> Result<Vec<f64>> {
    use faer::sparse::{SparseColMat, Triplet};
    let u = start.parameter_count();
    let (rows, _, _) = all_rows(model, items, start.params(), |i| start.value(i))?;
    let mut triplets = Vec::with_capacity(rows.len() * 28);
    let mut rhs = Mat::<f64>::zeros(u, 1);
    normal_entries(&rows, &mut rhs, |i, j, v| {
        if i >= j {
            triplets.push(Triplet::new(i, j, v));
        }
    })?;
    let n = SparseColMat::<usize, f64>::try_new_from_triplets(u, u, &triplets)
        .map_err(|_| AdjustmentError::NotFinite("sparse normal matrix".into()))?;
    let llt = n
        .sp_cholesky(Side::Lower)
        .map_err(|_| AdjustmentError::NotPositiveDefinite {
            context: "sparse batch normal matrix".into(),
        })?;
    let dx = llt.solve(&rhs);
    let x = start.x();
    Ok((0..u).map(|i| x[i] - dx[(i, 0)]).collect())
}
