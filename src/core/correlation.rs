//! Correlated observations within a traverse (DESIGN.md section 8).
//!
//! With `model.correlation.tau_minutes` set, the latitudes of one traverse
//! (and, independently, its longitudes) have the covariance
//!
//! ```text
//! Sigma_ij = delta_ij sigma_o^2 + omega^2 t_i t_j exp(-|t_i - t_j| / tau)
//! ```
//!
//! (t in hours from the first point), whose diagonal is the paper's
//! sigma^2(j) of section 3. It is positive definite for any times: the
//! second term is a covariance (a Gauss-Markov process scaled by omega t)
//! and the first adds sigma_o^2 > 0 to every eigenvalue.
//!
//! The engines see the traverse's rows *whitened*: with `Sigma = L L'`, the
//! rows `L^-1 [A | e]` have unit weight. Each whitened row `k` is written
//! back scaled by `sigma_k = sqrt(Sigma_kk)` and carries that sigma, so that
//! its weight `1/sigma_k^2` gives the same normal equations while its
//! misclosure keeps the scale of an observation in arcseconds; every engine
//! takes such rows as they are. Whitened row `k` combines the observations
//! of points `0..=k`, so it ties all stations up to point `k` together.
//!
//! For the reliability measures ([`BlockTest`]) the covariance of each
//! component block is kept as it is: `P = Sigma^-1`,
//! `w_i = (P v)_i / sqrt((P Q_vv P)_ii)`, `r_i = (Q_vv P)_ii`, with
//! `Q_vv = Sigma - A Q A'`.

use crate::core::error::{AdjustmentError, Result};
use crate::core::observation::{ObservationRow, touched_parameters, traverse_rows};
use crate::core::params::{Component, ParameterSet};
use crate::core::{
    model::ModelConfig,
    survey::{CovarianceFactors, Traverse},
};
use faer::linalg::triangular_solve::{
    solve_lower_triangular_in_place, solve_upper_triangular_in_place,
};
use faer::{Mat, Par, Side};
use std::sync::Arc;

/// The covariance of one component of a traverse, arcseconds squared: point
/// by point, in the traverse's order. `tau_hours` is the correlation time.
///
/// ```
/// use isnet::core::correlation::covariance;
/// use isnet::core::{model::ModelConfig, survey::{Traverse, TraverseInput}};
/// use isnet::core::params::Component;
/// let input: TraverseInput = serde_json::from_str(r#"{"id": "T", "points": [
///   {"station": "A", "time": "1980-06-10T14:00:00Z", "lat": 49.0, "lon": -98.0},
///   {"station": "B", "time": "1980-06-10T15:00:00Z", "lat": 49.1, "lon": -98.0},
///   {"station": "C", "time": "1980-06-10T16:00:00Z", "lat": 49.2, "lon": -98.0}]}"#).unwrap();
/// let t = Traverse::from_input(&input, |_| true).unwrap();
/// let m = ModelConfig::default();
/// let s = covariance(&m, &t, Component::Lat, 0.5);
/// // The diagonal is the paper's sigma^2 (0.01" origin, 0.15"/h along track).
/// let (lat, _) = m.observation_sigmas(t.direction, t.origin, 7200.0);
/// assert!((s[(2, 2)] - lat * lat).abs() < 1e-15);
/// // Points 1 h apart with tau = 30 min: 0.15^2 * 1 * 2 * e^-2.
/// assert!((s[(1, 2)] - 0.0225 * 2.0 * (-2.0f64).exp()).abs() < 1e-15);
/// // The origin carries no drift, so it is correlated with nothing.
/// assert_eq!(s[(0, 2)], 0.0);
/// ```
pub fn covariance(
    model: &ModelConfig,
    traverse: &Traverse,
    component: Component,
    tau_hours: f64,
) -> Mat<f64> {
    let (sigma_o, omega) = model.error_terms(traverse.direction, traverse.origin);
    let omega = match component {
        Component::Lat => omega[0],
        Component::Lon => omega[1],
    };
    let hours: Vec<f64> = traverse
        .points
        .iter()
        .map(|p| p.elapsed_s / 3600.0)
        .collect();
    let n = hours.len();
    Mat::from_fn(n, n, |i, j| {
        let (ti, tj) = (hours[i], hours[j]);
        let drift = omega * omega * ti * tj * (-(ti - tj).abs() / tau_hours).exp();
        if i == j {
            sigma_o * sigma_o + drift
        } else {
            drift
        }
    })
}

/// The rows of `traverse` at the values `value(i)` as the engines take them:
/// [`crate::core::observation::traverse_rows`], [`whiten`]ed when the model is
/// correlated.
pub fn weighted_traverse_rows(
    model: &ModelConfig,
    traverse: &Traverse,
    params: &ParameterSet,
    value: impl Fn(usize) -> f64,
) -> Result<Vec<ObservationRow>> {
    whiten(
        model,
        traverse,
        traverse_rows(model, traverse, params, value),
    )
}

/// `(1/sigma_i^2, e_i)` for each row: the weights and misclosures of
/// uncorrelated observations (constraints, priors, the diagonal model), as
/// [`weighted_misclosures`] gives them.
pub fn uncorrelated_weights(rows: &[ObservationRow]) -> Vec<(f64, f64)> {
    rows.iter()
        .map(|r| uncorrelated_weight(r.sigma, r.misclosure))
        .collect()
}

/// `(1/sigma^2, e)`: the weight and misclosure of one uncorrelated
/// observation ([`uncorrelated_weights`]).
pub(crate) fn uncorrelated_weight(sigma: f64, misclosure: f64) -> (f64, f64) {
    (1.0 / (sigma * sigma), misclosure)
}

/// For each raw row of `traverse` (as [`crate::core::observation::traverse_rows`]
/// builds them, followed by any rows of other observations, such as the
/// system priors, which are uncorrelated), a weight and a misclosure whose
/// product is `(P e)_i`: `(1/sigma_i^2, e_i)` for an uncorrelated row, as
/// the diagonal model has always summed it, and `(1, (Sigma^-1 e)_i)`
/// under the correlated model. Then `A' P e = sum_i a_i w_i e'_i` and
/// `e' P e = sum_i w_i e'_i e_i` come from the raw rows: two triangular
/// solves per component instead of whitening the whole design.
pub fn weighted_misclosures(
    model: &ModelConfig,
    traverse: &Traverse,
    rows: &[ObservationRow],
) -> Result<Vec<(f64, f64)>> {
    correlated_weights(model, traverse, uncorrelated_weights(rows))
}

/// [`weighted_misclosures`] from the rows' [`uncorrelated_weights`]
/// (`(1/sigma_i^2, e_i)`, the traverse's 2n rows first, latitude and
/// longitude of each point): unchanged with the diagonal model, the
/// traverse's replaced by `(1, (Sigma^-1 e)_i)` under the correlated one.
pub(crate) fn correlated_weights(
    model: &ModelConfig,
    traverse: &Traverse,
    mut out: Vec<(f64, f64)>,
) -> Result<Vec<(f64, f64)>> {
    let Some(tau) = model.correlation.tau_hours() else {
        return Ok(out);
    };
    let n = traverse.points.len();
    let factors = factors(model, traverse, tau)?;
    for (c, l) in factors.lower.iter().enumerate() {
        let mut e = Mat::from_fn(n, 1, |j, _| out[2 * j + c].1);
        solve_lower_triangular_in_place(l.as_ref(), e.as_mut(), Par::Seq);
        solve_upper_triangular_in_place(l.transpose(), e.as_mut(), Par::Seq);
        for j in 0..n {
            out[2 * j + c] = (1.0, e[(j, 0)]);
        }
    }
    Ok(out)
}

/// The factors of the traverse's latitude and longitude covariances at
/// correlation time `tau` hours (`L` and `P = Sigma^-1`), from its cache
/// when they were computed before for the same model terms.
/// The factors of `traverse`'s two covariances under the correlated
/// `model` (cached on the traverse): the weight matrices `P = Sigma^-1` of
/// its latitude and longitude blocks are `weight[0]` and `weight[1]`.
pub(crate) fn component_factors(
    model: &ModelConfig,
    traverse: &Traverse,
) -> Result<Arc<CovarianceFactors>> {
    let tau = model
        .correlation
        .tau_hours()
        .expect("component factors are for the correlated model");
    factors(model, traverse, tau)
}

fn factors(model: &ModelConfig, traverse: &Traverse, tau: f64) -> Result<Arc<CovarianceFactors>> {
    let (sigma_o, omega) = model.error_terms(traverse.direction, traverse.origin);
    let key = [
        tau.to_bits(),
        sigma_o.to_bits(),
        omega[0].to_bits(),
        omega[1].to_bits(),
    ];
    if let Some(f) = traverse.covariance_factors.get(&key) {
        return Ok(f);
    }
    let lower = |component| {
        cholesky(
            &covariance(model, traverse, component, tau),
            traverse,
            component,
        )
    };
    let lower = [lower(Component::Lat)?, lower(Component::Lon)?];
    // P = Sigma^-1 = W' W with W = L^-1 (a triangular solve of the identity).
    let weight = lower.each_ref().map(|l| {
        let mut w = Mat::<f64>::identity(l.nrows(), l.nrows());
        solve_lower_triangular_in_place(l.as_ref(), w.as_mut(), Par::Seq);
        w.transpose() * &w
    });
    let f = Arc::new(CovarianceFactors { lower, weight });
    traverse.covariance_factors.keep(key, Arc::clone(&f));
    Ok(f)
}

/// The lower Cholesky factor `L` of a component's covariance.
fn cholesky(sigma: &Mat<f64>, traverse: &Traverse, component: Component) -> Result<Mat<f64>> {
    let llt = sigma
        .llt(Side::Lower)
        .map_err(|_| AdjustmentError::NotPositiveDefinite {
            context: format!(
                "{} covariance of traverse `{}`",
                component.name(),
                traverse.id
            ),
        })?;
    Ok(llt.L().to_owned())
}

/// The rows of `traverse` as [`crate::core::observation::traverse_rows`] builds
/// them (latitude and longitude of point j at 2j and 2j+1), whitened with
/// the correlated model's covariance when `model` has one; the rows as they
/// are otherwise. Whitened row 2k+c stands in for row 2k+c: same point and
/// component, sigma sqrt(Sigma_kk).
pub fn whiten(
    model: &ModelConfig,
    traverse: &Traverse,
    mut rows: Vec<ObservationRow>,
) -> Result<Vec<ObservationRow>> {
    let Some(tau) = model.correlation.tau_hours() else {
        return Ok(rows);
    };
    let factors = factors(model, traverse, tau)?;
    for (c, l) in factors.lower.iter().enumerate() {
        let block: Vec<&ObservationRow> = rows.iter().skip(c).step_by(2).collect();
        let whitened = whiten_block(&block, l);
        for (k, row) in whitened.into_iter().enumerate() {
            rows[2 * k + c] = row;
        }
    }
    Ok(rows)
}

/// `L^-1 [A | e]` of one component's rows, each row scaled back by its
/// sigma `sqrt(Sigma_kk)` (the norm of row k of `L`).
fn whiten_block(block: &[&ObservationRow], l: &Mat<f64>) -> Vec<ObservationRow> {
    let n = block.len();
    let columns = touched_parameters(block.iter().copied());
    let k = columns.len();
    let column = |i: usize| columns.binary_search(&i).expect("collected column");
    let mut ae = Mat::<f64>::zeros(n, k + 1);
    for (j, row) in block.iter().enumerate() {
        for &(i, a) in &row.coefficients {
            ae[(j, column(i))] += a;
        }
        ae[(j, k)] = row.misclosure;
    }
    solve_lower_triangular_in_place(l.as_ref(), ae.as_mut(), Par::Seq);
    block
        .iter()
        .enumerate()
        .map(|(j, raw)| {
            let sigma = l.row(j).iter().map(|x| x * x).sum::<f64>().sqrt();
            ObservationRow {
                point: raw.point,
                component: raw.component,
                // The forward substitution leaves exact zeros in the columns
                // of later points' stations: they are left out.
                coefficients: (0..k)
                    .filter(|&c| ae[(j, c)] != 0.0)
                    .map(|c| (columns[c], sigma * ae[(j, c)]))
                    .collect(),
                misclosure: sigma * ae[(j, k)],
                sigma,
            }
        })
        .collect()
}

/// The w-test, redundancy and MDB of one component's raw rows in the
/// correlated forms of DESIGN.md section 8.
#[derive(Debug, Clone, PartialEq)]
pub struct BlockTest {
    /// `(P v)_i`, arcseconds^-1.
    pub pv: Vec<f64>,
    /// `(P Q_vv P)_ii`, arcseconds^-2: the variance of `(P v)_i`.
    pub pqvvp: Vec<f64>,
    /// Redundancy numbers `r_i = (Q_vv P)_ii`.
    pub r: Vec<f64>,
}

/// The correlated tests of the rows of `component` of `traverse`, given the
/// raw rows' misclosures `v` (point order) and `aqa`, the n x n matrix
/// `A Q A'` of those rows.
pub fn block_test(
    model: &ModelConfig,
    traverse: &Traverse,
    component: Component,
    v: &[f64],
    aqa: &Mat<f64>,
) -> Result<BlockTest> {
    let tau = model
        .correlation
        .tau_hours()
        .expect("block tests are for the correlated model");
    let factors = factors(model, traverse, tau)?;
    let p = match component {
        Component::Lat => &factors.weight[0],
        Component::Lon => &factors.weight[1],
    };
    let n = v.len();
    let v = Mat::from_fn(n, 1, |i, _| v[i]);
    let pv = p * &v;
    // H P, whose diagonal gives r and, with P, that of P H P.
    let hp = aqa * p;
    let phpd: Vec<f64> = (0..n)
        .map(|i| (0..n).map(|j| p[(i, j)] * hp[(j, i)]).sum())
        .collect();
    Ok(BlockTest {
        pv: (0..n).map(|i| pv[(i, 0)]).collect(),
        pqvvp: (0..n).map(|i| p[(i, i)] - phpd[i]).collect(),
        r: (0..n).map(|i| 1.0 - hp[(i, i)]).collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::survey::TraverseInput;
    use faer::linalg::solvers::Solve;

    fn traverse(points: usize) -> Traverse {
        let points: Vec<String> = (0..points)
            .map(|j| {
                format!(
                    r#"{{"station": "S{j}", "time": "1980-06-10T{:02}:{:02}:00Z", "lat": {}, "lon": -98.0}}"#,
                    10 + j / 4,
                    15 * (j % 4),
                    49.0 + 0.05 * j as f64
                )
            })
            .collect();
        let input: TraverseInput = serde_json::from_str(&format!(
            r#"{{"id": "T", "points": [{}]}}"#,
            points.join(",")
        ))
        .unwrap();
        Traverse::from_input(&input, |_| true).unwrap()
    }

    /// Whitened rows reproduce the correlated normal equations exactly:
    /// A' Sigma^-1 A and A' Sigma^-1 e of the raw block equal the sums over
    /// the whitened rows (to 1e-12 relative: n^2 roundings of O(1) terms).
    #[test]
    fn whitened_rows_give_the_correlated_normal_equations() {
        let t = traverse(9);
        let mut model = ModelConfig::default();
        model.correlation.tau_minutes = Some(40.0);
        let raw: Vec<ObservationRow> = (0..9)
            .map(|j| ObservationRow {
                point: j,
                component: Component::Lat,
                coefficients: smallvec::smallvec![
                    (j, 1.0 + 0.1 * j as f64),
                    (9, j as f64),
                    (10, 1.0)
                ],
                misclosure: 0.3 * (j as f64).sin(),
                sigma: 0.0,
            })
            .collect();
        let sigma = covariance(&model, &t, Component::Lat, 40.0 / 60.0);
        let l = cholesky(&sigma, &t, Component::Lat).unwrap();
        let block: Vec<&ObservationRow> = raw.iter().collect();
        let white = whiten_block(&block, &l);
        let dense = |rows: &[ObservationRow]| {
            Mat::from_fn(rows.len(), 12, |r, c| {
                if c == 11 {
                    rows[r].misclosure
                } else {
                    rows[r]
                        .coefficients
                        .iter()
                        .find(|e| e.0 == c)
                        .map_or(0.0, |e| e.1)
                }
            })
        };
        let a = dense(&raw);
        let expected = a.transpose() * sigma.llt(Side::Lower).unwrap().solve(&a);
        let aw = dense(&white);
        let weights = Mat::from_fn(9, 9, |i, j| {
            if i == j {
                1.0 / (white[i].sigma * white[i].sigma)
            } else {
                0.0
            }
        });
        let got = aw.transpose() * &weights * &aw;
        let scale = expected.norm_max();
        assert!((&got - &expected).norm_max() < 1e-12 * scale);
        // Each whitened row's sigma is the raw sigma sqrt(Sigma_kk).
        for (k, row) in white.iter().enumerate() {
            assert!((row.sigma - sigma[(k, k)].sqrt()).abs() < 1e-15 * row.sigma);
        }
        // Row k touches no station of a later point.
        assert!(white[3].coefficients.iter().all(|&(i, _)| i <= 3 || i >= 9));
    }

    /// With a tau far below the point spacing the covariance is diagonal to
    /// rounding, and the block test is the diagonal one: w = v / sqrt(q_vv),
    /// r = q_vv / sigma^2.
    #[test]
    fn a_vanishing_correlation_time_gives_the_diagonal_tests() {
        let t = traverse(5);
        let mut model = ModelConfig::default();
        model.correlation.tau_minutes = Some(1e-3);
        let sigma = covariance(&model, &t, Component::Lon, 1e-3 / 60.0);
        let aqa = Mat::from_fn(5, 5, |i, j| if i == j { 0.5 * sigma[(i, i)] } else { 0.0 });
        let v = [0.1, -0.2, 0.3, 0.0, 0.05];
        let test = block_test(&model, &t, Component::Lon, &v, &aqa).unwrap();
        for i in 0..5 {
            let var = sigma[(i, i)];
            let qvv = 0.5 * var;
            assert!((test.r[i] - 0.5).abs() < 1e-12);
            let w = test.pv[i] / test.pqvvp[i].sqrt();
            assert!((w - v[i] / qvv.sqrt()).abs() < 1e-9 * (1.0 + w.abs()));
        }
    }
}
