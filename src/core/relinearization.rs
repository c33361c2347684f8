//! Relinearization while ingesting (DESIGN.md section 5a): after every
//! sequential update, the estimate is moved onto the converged batch
//! solution of the same observations.
//!
//! The model is bilinear, so rows linearized at one estimate and used at
//! another carry a second-order error, (S - S_lin)((phi_j - phi_s) -
//! (phi_j - phi_s)_lin) and the like. Summed over a stream of traverses
//! this left the sequential solution up to 1.1 cm from the batch one on
//! random area surveys. DESIGN.md 5a proposes replacing the rows of every
//! traverse whose product bound exceeds a threshold (a downdate and an
//! update per traverse). We do something cheaper that reaches the same
//! fixed point exactly:
//!
//! ```text
//! g = A(X)' P e(X)            every row at the current estimate X
//! dx = Q g,  X <- X - dx,     v'Pv <- e'Pe - g' Q g
//! ```
//!
//! repeated until the error the last step leaves is predicted below
//! [`ASSUMED_CONTRACTION`] times a tolerance (metres): the first step when it
//! moves no station and no adjusted observation by more than the tolerance,
//! a later one when it times its ratio to the step before is below that
//! (a stopping rule on the predicted next change, which saves the confirming
//! step of a reverse run at 100,000 parameters). The gradient `g` is that of
//! the batch objective itself, so the only fixed point is the batch solution; `Q` is
//! the solution's cofactor matrix, the inverse of a normal matrix whose rows
//! were linearized where each traverse arrived, and serves as the
//! (quasi-Newton) metric. It differs from the batch `N^-1` only in that
//! linearization point: design coefficients such as `phi_j - phi_s` move by
//! metres in hundreds of kilometres, `1 + S` by up to the scale factor's
//! change since arrival (1e-4), so each step shrinks the remaining error by
//! a large factor: the second step was 0.015 to 0.03 of the first on area
//! surveys of 20,000 to 100,000 parameters, and a third smaller again by
//! 1e-4. After a direct run one step is usually enough, after a reverse run
//! (which moves the network by millimetres) two. What the first step
//! leaves is not that staleness: like any Gauss-Newton metric, `Q` leaves
//! out the Hessian term `sum w_i e_i d2e_i`, which is not small here. The
//! misclosures are arcseconds, and the scales and misalignments that only
//! their priors determine have little curvature of their own. One Newton
//! step from the update's estimate reaches the rounding floor, where one
//! fresh Gauss-Newton step leaves 1 to 14 % (`tests/suite/gauss_newton.rs`).
//!
//! `Q` itself is kept as it is: the sigmas it gives differ from the batch
//! ones by that staleness of the design, up to 3.7e-4 relative on 300
//! random surveys at every revision, inside the 0.1 % DESIGN.md section 5
//! allows (the property tests hold it). `POST .../solve` replaces it by the
//! batch inverse.
//!
//! The cost per step is one evaluation of every observation equation (O(n))
//! and one product `Q g`: O(u^2) in the dense form, O(u_J^2 + u) in the
//! blocked one (see [`crate::core::blocked`]), against O(u^2 k) and
//! O(u_J^2 k) for the update. What does not depend on the estimate (each
//! point's parameter indices, sigmas and Schuler sine;
//! [`crate::core::observation::TraverseEquations`]) is looked up once per
//! relinearization, and a step evaluates the equations without building
//! rows, in the same arithmetic as the rows (the same bits); the blocked
//! `Q`'s groups are read from a flat copy in key order, which the solution
//! keeps and makes again from the groups a write changed
//! ([`Solution::prepare_products`]). At 100,000 parameters a step took
//! about 110 ms (the rows 40, their sum 5, the product 47, the step's size
//! 15 to 23) and now takes 20 to 30 (the equations and their sum 7 to 14,
//! the product 9 to 12, the step's size 3 to 8). Copying every group for
//! each relinearization took 15 to 26 ms more, until the flat copy was
//! kept (session 13). The blocked product is formed in parts since session
//! 16 ([`crate::core::blocked`]'s `GroupProducts`): 6.5 ms at 100,364
//! parameters, 0.39 against 0.56 ms at 5,810.

use crate::core::correlation::{correlated_weights, uncorrelated_weight, uncorrelated_weights};
use crate::core::error::Result;
use crate::core::factors::{Observed, item_rows_as};
use crate::core::geodesy::metres_per_arcsec;
use crate::core::model::ModelConfig;
use crate::core::observation::{ObservationRow, PointEquations, TraverseEquations};
use crate::core::params::{Component, ParamKey, ParameterSet};
use crate::core::solution::Solution;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Default tolerance, metres. A first step that moves no station and no
/// adjusted observation by more than this is the last one; the error it
/// leaves is that step times the contraction (measured 0.015 to 0.03 at
/// 20,000 to 100,000 parameters), a few micrometres, far inside DESIGN.md's
/// 1 mm and 0.1 % of sigma.
pub const DEFAULT_TOLERANCE_M: f64 = 1e-4;

/// Smallest tolerance, metres, a network takes. The stopping rule aims at
/// [`ASSUMED_CONTRACTION`] times the tolerance, and a step cannot measure
/// less than the rounding floor of the estimate (1.8 to 3.8e-9 m at 20,000
/// to 100,000 parameters): below about 1e-7 m no relinearization could meet
/// the rule, every one would run until a step stops shrinking, and then a
/// batch re-solve would replace it. One micrometre keeps the target (5e-8
/// m) ten times above that floor.
pub const MIN_TOLERANCE_M: f64 = 1e-6;

/// The contraction assumed before two steps have measured one: the error a
/// step leaves is taken as this times the step. It sets what the stopping
/// rule aims at, `ASSUMED_CONTRACTION * tolerance` (5 micrometres at the
/// default), so that a later step is the last when the step it predicts
/// next is below that.
pub const ASSUMED_CONTRACTION: f64 = 0.05;

/// Most correction steps after one update. Each divides the remaining error
/// by 1e4 or more, so hitting this limit means something is badly wrong (a
/// network whose linearization point moved by kilometres); it is reported,
/// never silent, and the caller replaces the estimate by a batch re-solve.
pub const MAX_STEPS: usize = 8;

/// North or east metres per arcsecond never exceed this (GRS80, at the
/// poles), so it bounds the metres of an adjusted observation's change.
const METRES_PER_ARCSEC_MAX: f64 = 31.0;

/// What relinearizing the network after a change did.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Relinearization {
    /// Correction steps taken.
    pub steps: usize,
    /// Whether the stopping rule was met (false: stopped at [`MAX_STEPS`],
    /// or before a step larger than the one before it).
    pub converged: bool,
    /// Size of the first step, metres: how far the sequential update alone
    /// was from the batch solution.
    pub first_step_m: f64,
    /// Size of the last step, metres.
    pub last_step_m: f64,
}

/// One item's raw observation equations at a step's estimate, with their
/// weights and weighted misclosures ([`correlated_weights`]).
struct ItemStep {
    /// A traverse's point equations (none for a constraint).
    points: Vec<PointEquations>,
    /// The item's other rows: a traverse's system priors, a constraint's
    /// two rows.
    rows: Vec<ObservationRow>,
    /// `(w, e)` of each point's latitude and longitude rows, then of `rows`.
    weighted: Vec<(f64, f64)>,
}

impl ItemStep {
    /// Every row's terms, misclosure and `(w, e)`, in the order of the
    /// rows [`item_rows_as`] builds, with the same terms (a point's
    /// repeated index merged as a row merges it).
    fn rows(&self) -> impl Iterator<Item = (&[(usize, f64)], f64, (f64, f64))> {
        let points = self.points.iter().flat_map(|p| {
            [
                (p.lat.as_slice(), p.misclosure[0]),
                (p.lon.as_slice(), p.misclosure[1]),
            ]
        });
        let rows = self
            .rows
            .iter()
            .map(|r| (r.coefficients.as_slice(), r.misclosure));
        points
            .chain(rows)
            .zip(&self.weighted)
            .map(|((terms, e), &we)| (terms, e, we))
    }
}

/// An item's equations at `value`: a traverse's from its equations looked
/// up once per relinearization (`equations`), a constraint's (no
/// equations) as its rows are built.
fn item_step(
    model: &ModelConfig,
    item: &Observed<'_>,
    equations: Option<&TraverseEquations<'_>>,
    params: &ParameterSet,
    value: impl Fn(usize) -> f64 + Copy,
) -> Result<ItemStep> {
    let Some(eq) = equations else {
        let rows = item_rows_as(model, item, params, value, false)?.0;
        let weighted = uncorrelated_weights(&rows);
        return Ok(ItemStep {
            points: Vec::new(),
            rows,
            weighted,
        });
    };
    let t = eq.traverse();
    let mut points = Vec::with_capacity(t.points.len());
    let mut weighted = Vec::with_capacity(2 * t.points.len() + 5);
    eq.each_point(value, |j, p| {
        for c in 0..2 {
            weighted.push(uncorrelated_weight(eq.terms.sigmas[j][c], p.misclosure[c]));
        }
        points.push(p);
    });
    let rows = eq.prior_rows(model, value);
    weighted.extend(uncorrelated_weights(&rows));
    Ok(ItemStep {
        points,
        rows,
        weighted: correlated_weights(model, t, weighted)?,
    })
}

impl Solution {
    /// Moves the estimate onto the batch solution of `items` (everything the
    /// solution holds, in order of entry) by Gauss-Newton steps with the
    /// solution's own cofactors as the metric (module docs), and sets v'Pv to
    /// that of every observation there. A step that is not finite (it cannot
    /// be, for rows the solution has absorbed) or larger than the step
    /// before it (the iteration diverges) ends the iteration where it was,
    /// reported as not converged.
    ///
    /// ```
    /// use isnet::core::batch::adjust;
    /// use isnet::core::factors::Observed;
    /// use isnet::core::{model::ModelConfig, survey::{Traverse, TraverseInput}};
    /// use isnet::core::solution::Solution;
    /// let input: TraverseInput = serde_json::from_str(r#"{"id": "T1", "points": [
    ///   {"station": "A", "time": "1980-06-10T14:00:00Z", "lat": 49.0, "lon": -98.0},
    ///   {"station": "B", "time": "1980-06-10T14:30:00Z", "lat": 49.2, "lon": -98.0},
    ///   {"station": "A", "time": "1980-06-10T15:00:00Z", "lat": 49.00001, "lon": -98.0}]}"#).unwrap();
    /// let t = Traverse::from_input(&input, |_| false).unwrap();
    /// let model = ModelConfig::default();
    /// let mut s = Solution::default();
    /// s.add_traverse(&model, &t).unwrap();
    /// let items = [Observed::Traverse(&t)];
    /// let r = s.relinearize(&model, &items, 1e-4);
    /// assert!(r.converged);
    /// let (batch, _) = adjust(&model, &items, None).unwrap();
    /// // Same estimate as the converged batch, to far below a micrometre
    /// // (1e-7" is 3 micrometres).
    /// assert!((0..s.parameter_count()).all(|i| (s.value(i) - batch.value(i)).abs() < 1e-7));
    /// assert!((s.vtpv() - batch.vtpv()).abs() < 1e-9 * batch.vtpv().max(1.0));
    /// ```
    pub fn relinearize(
        &mut self,
        model: &ModelConfig,
        items: &[Observed<'_>],
        tolerance_m: f64,
    ) -> Relinearization {
        let u = self.parameter_count();
        let mut x = self.x().to_vec();
        let mut report = Relinearization::default();
        let mut vtpv = self.vtpv();
        self.prepare_products();
        let products = self.cofactor_products();
        // What does not depend on the estimate (indices, sigmas, sines),
        // looked up once for all steps.
        let params = self.params();
        let equations: Vec<Option<TraverseEquations<'_>>> = items
            .par_iter()
            .map(|item| match item {
                Observed::Traverse(t) => Some(self.traverse_equations(model, t)),
                Observed::Constraint(_) => None,
            })
            .collect();
        for _ in 0..MAX_STEPS {
            // Equations item by item in parallel, summed in item order so
            // the result does not depend on the thread count.
            let x_now = &x;
            let parts: Result<Vec<ItemStep>> = items
                .par_iter()
                .zip(&equations)
                .map(|(item, eq)| {
                    item_step(model, item, eq.as_ref(), params, |i| {
                        params.x0(i) + x_now[i]
                    })
                })
                .collect();
            // The rows' covariances depend on the times alone, and every
            // item's were factored when it was absorbed: they cannot fail
            // now, and if they did the estimate would stay where it is.
            let Ok(parts) = parts else { break };
            let mut g = vec![0.0; u];
            let mut epe = 0.0;
            for (terms, misclosure, (w, e)) in parts.iter().flat_map(ItemStep::rows) {
                // g = A' P e and e' P e from the raw rows: with the
                // diagonal model w = 1/sigma^2 and e the misclosure;
                // correlated, w = 1 and e the row's (Sigma^-1 e).
                epe += w * e * misclosure;
                for &(i, a) in terms {
                    g[i] += a * w * e;
                }
            }
            let dx = products.apply(&g);
            if dx.iter().any(|d| !d.is_finite()) {
                break;
            }
            let gqg: f64 = g.iter().zip(&dx).map(|(a, b)| a * b).sum();
            let mut next = x.clone();
            for (xi, di) in next.iter_mut().zip(&dx) {
                *xi -= di;
            }
            let step = self.step_metres(&parts, &dx, &next);
            if report.steps > 0 && step > report.last_step_m {
                // A step larger than the one before: the iteration diverges
                // (a change the linearization cannot follow, such as a
                // constraint thousands of kilometres from the traverses).
                // The estimate stays at the smaller step and the
                // relinearization is reported unconverged.
                break;
            }
            x = next;
            // The objective is quadratic to the order the step neglects, so
            // v'Pv after the step is e'Pe minus the decrease g'Qg.
            vtpv = (epe - gqg).max(0.0);
            // The error this step leaves is about the next step: this one
            // times the contraction, measured from the last two steps once
            // there are two (the stopping rule on the predicted next change).
            let contraction = if report.steps == 0 {
                report.first_step_m = step;
                ASSUMED_CONTRACTION
            } else {
                (step / report.last_step_m).min(1.0)
            };
            report.steps += 1;
            report.last_step_m = step;
            if contraction * step < ASSUMED_CONTRACTION * tolerance_m {
                report.converged = true;
                break;
            }
        }
        self.set_estimate(x, vtpv);
        report
    }

    /// The largest change, metres, that the step `dx` makes to a station
    /// (at the estimate `x`) or to an adjusted observation (rows in
    /// arcseconds; the system parameters' prior rows are not positions).
    fn step_metres(&self, parts: &[ItemStep], dx: &[f64], x: &[f64]) -> f64 {
        let params = self.params();
        let stations = (0..params.len())
            .into_par_iter()
            .filter(|&i| matches!(params.key(i), ParamKey::Station(_, Component::Lat)))
            .map(|i| {
                let (north, east) = metres_per_arcsec((params.x0(i) + x[i]) / 3600.0);
                (dx[i] * north).hypot(dx[i + 1] * east)
            })
            .reduce(|| 0.0, f64::max);
        let observations = parts
            .par_iter()
            .map(|part| {
                part.rows()
                    .filter(|(terms, ..)| {
                        !matches!(terms, [(i, _)] if matches!(params.key(*i), ParamKey::System(..)))
                    })
                    .map(|(terms, ..)| {
                        let change: f64 = terms.iter().map(|&(i, a)| a * dx[i]).sum();
                        change.abs() * METRES_PER_ARCSEC_MAX
                    })
                    .fold(0.0, f64::max)
            })
            .reduce(|| 0.0, f64::max);
        stations.max(observations)
    }
}
