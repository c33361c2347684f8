//! Batch Gauss-Newton adjustment of every observation (DESIGN.md section 4).
//!
//! `x = -(A1' P1 A1 + P2)^-1 (A1' P1 L1 + P2 L2)`, iterated to convergence,
//! with `Q = (A1' P1 A1 + P2)^-1` and v'Pv summed over every residual at the
//! converged estimate. It is the reference the sequential engine must equal
//! and the re-solve that re-linearizes a network.

use crate::dense::DenseSolution;
use crate::error::{AdjustmentError, Result};
use crate::factors::{Observed, all_rows, initial_parameters, vtpv_at, weight};
use crate::model::ModelConfig;
use crate::observation::ObservationRow;
use crate::solution::Solution;
use faer::linalg::solvers::{DenseSolveCore, Solve};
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
/// use isnet::batch::converged;
/// assert!(converged(5e-10, 1e-5));
/// assert!(!converged(2e-9, 1.6e-8)); // still contracting
/// assert!(converged(1.6e-9, 1.9e-9)); // no longer contracting: rounding
/// assert!(!converged(1e-6, 1e-6)); // too large to be rounding
/// ```
pub fn converged(step: f64, previous: f64) -> bool {
    step < CONVERGENCE || (step < ROUNDING_FLOOR && step > 0.25 * previous)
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

/// Adjusts `items` from `start` (its parameters and estimate; the initial
/// parameters of `items` when `None`), iterating to convergence.
///
/// ```
/// use isnet::batch::adjust;
/// use isnet::factors::Observed;
/// use isnet::model::{ModelConfig, Traverse, TraverseInput};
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
    let (params, mut x) = match start {
        Some(s) => (s.params().clone(), s.x().to_vec()),
        None => {
            let p = initial_parameters(items);
            let n = p.len();
            (p, vec![0.0; n])
        }
    };
    let u = params.len();
    let mut last_step = f64::INFINITY;
    for iteration in 1..=MAX_ITERATIONS {
        let previous_step = last_step;
        let value = |i: usize| params.x0(i) + x[i];
        let (rows, n1, n2) = all_rows(model, items, &params, value)?;
        let (n, rhs) = normal_equations(&rows, u)?;
        let llt = n
            .llt(Side::Lower)
            .map_err(|_| AdjustmentError::NotPositiveDefinite {
                context: "batch normal matrix".into(),
            })?;
        let dx = llt.solve(&rhs);
        last_step = 0.0;
        for i in 0..u {
            let d = -dx[(i, 0)];
            if !d.is_finite() {
                return Err(AdjustmentError::NotFinite("batch correction".into()));
            }
            x[i] += d;
            last_step = last_step.max(d.abs());
        }
        if converged(last_step, previous_step) {
            // Residuals and v'Pv at the converged estimate; Q from the last
            // normal matrix, whose linearization point differs by less than
            // the last correction.
            let vtpv = vtpv_at(model, items, &params, &x)?;
            let q = llt.inverse();
            let solution = Solution::Dense(DenseSolution {
                params,
                x,
                capacity: q.nrows(),
                q,
                vtpv,
                n1,
                n2,
            });
            return Ok((
                solution,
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

/// The normal equations of `rows`, entry by entry: every product of A'PA as
/// `entry(i, j, value)` (both triangles, duplicates not summed), A'P L summed
/// into the u x 1 `rhs`.
fn normal_entries(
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

/// Normal matrix A'PA + P2 and right-hand side A'P L of whitened rows.
fn normal_equations(rows: &[ObservationRow], u: usize) -> Result<(Mat<f64>, Mat<f64>)> {
    let mut n = Mat::<f64>::zeros(u, u);
    let mut rhs = Mat::<f64>::zeros(u, 1);
    normal_entries(rows, &mut rhs, |i, j, v| n[(i, j)] += v)?;
    Ok((n, rhs))
}

/// One Gauss-Newton step of the batch adjustment at `start`, solved with a
/// sparse Cholesky (faer, AMD fill-reducing ordering), solution only: what a
/// re-solve of the network costs without any covariance. It is the baseline
/// the sequential engines are measured against. Returns the corrections x
/// (to the same X0 as `start`) after the step.
///
/// ```
/// use isnet::batch::{adjust, sparse_step};
/// use isnet::factors::Observed;
/// use isnet::model::{ModelConfig, Traverse, TraverseInput};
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
