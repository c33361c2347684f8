//! How far one fresh Gauss-Newton step from the sequential update's
//! estimate gets, and one Newton step: a measurement, run by hand.
//!
//! The relinearization's first step after a reverse run leaves 2 to 8 % of
//! the update's distance to the batch solution, later steps far less
//! (`docs/performance.md`, sessions 9 to 11). This puts beside it, for the
//! last writes of an area survey, the batch normal matrix formed fresh at
//! the update's estimate (Gauss-Newton) and the same with the Hessian term
//! Gauss-Newton leaves out, `sum w_i e_i d2e_i`: the model is bilinear, so
//! `d2e_i` is `1/PPM` between a traverse's scale or misalignment and the
//! coordinates of the point's station and of its origin. Run:
//! `ISNET_PROBE_SIZE=5k cargo test --release --test suite gauss_newton -- --ignored --nocapture`.

use crate::common;
use faer::Side;
use faer::linalg::solvers::Solve;
use faer::sparse::{SparseColMat, Triplet};
use isnet::core::factors::{Observed, all_rows};
use isnet::core::geodesy::metres_per_arcsec;
use isnet::core::params::{ParamKey, SystemParameter};
use isnet::core::solution::{Engine, Solution};
use isnet::network::{Network, max_station_change_m};

/// Largest station distance (metres) between `x` (corrections to the X0 of
/// `s`) and the solution `b`.
fn metres(s: &Solution, x: &[f64], b: &Solution) -> f64 {
    let mut max: f64 = 0.0;
    for id in b.params().stations() {
        let (Some(i), Some(j)) = (s.params().station(id), b.params().station(id)) else {
            continue;
        };
        let (n, e) = metres_per_arcsec(b.value(j) / 3600.0);
        let dn = (s.params().x0(i) + x[i] - b.value(j)) * n;
        let de = (s.params().x0(i + 1) + x[i + 1] - b.value(j + 1)) * e;
        max = max.max(dn.hypot(de));
    }
    max
}

/// One step from the estimate of `s` with the normal matrix formed there,
/// with the residual curvature term (`newton`) or without (Gauss-Newton).
/// Returns the corrections after the step.
fn step(
    model: &isnet::core::model::ModelConfig,
    items: &[Observed<'_>],
    s: &Solution,
    newton: bool,
) -> Vec<f64> {
    let params = s.params();
    let u = s.parameter_count();
    let (rows, _, _) = all_rows(model, items, params, |i| s.value(i)).unwrap();
    let mut triplets = Vec::new();
    let mut rhs = faer::Mat::<f64>::zeros(u, 1);
    let add = |i: usize, j: usize, v: f64, t: &mut Vec<Triplet<usize, usize, f64>>| {
        let (a, b) = if i >= j { (i, j) } else { (j, i) };
        t.push(Triplet::new(a, b, v));
    };
    for r in &rows {
        let w = 1.0 / (r.sigma * r.sigma);
        for &(i, a) in &r.coefficients {
            rhs[(i, 0)] += w * a * r.misclosure;
            for &(j, b) in &r.coefficients {
                if i >= j {
                    add(i, j, w * a * b, &mut triplets);
                }
            }
        }
    }
    if newton {
        // Rows in all_rows' order: per traverse two per point (lat, lon),
        // then five priors; per constraint two.
        let mut at = 0;
        for item in items {
            match item {
                Observed::Constraint(_) => at += 2,
                Observed::Traverse(t) => {
                    let sys = params.traverse(&t.id).unwrap();
                    let origin = params.station(&t.points[0].station).unwrap();
                    let idx = |p: SystemParameter| sys + p.offset();
                    for (j, p) in t.points.iter().enumerate() {
                        let i = params.station(&p.station).unwrap();
                        for c in 0..2 {
                            let r = &rows[at + 2 * j + c];
                            let we = r.misclosure / (r.sigma * r.sigma) / 1e6;
                            // lat: S_lat x (phi_i - phi_s), theta_n x (lam_i - lam_s);
                            // lon: S_lon x (lam_i - lam_s), theta_e x (phi_i - phi_s).
                            let pairs = if c == 0 {
                                [
                                    (idx(SystemParameter::ScaleLat), 0),
                                    (idx(SystemParameter::MisalignmentN), 1),
                                ]
                            } else {
                                [
                                    (idx(SystemParameter::ScaleLon), 1),
                                    (idx(SystemParameter::MisalignmentE), 0),
                                ]
                            };
                            if i != origin {
                                for (q, k) in pairs {
                                    add(q, i + k, we, &mut triplets);
                                    add(q, origin + k, -we, &mut triplets);
                                }
                            }
                        }
                    }
                    at += 2 * t.points.len() + 5;
                }
            }
        }
    }
    let n = SparseColMat::<usize, f64>::try_new_from_triplets(u, u, &triplets).unwrap();
    let llt = n.sp_cholesky(Side::Lower).unwrap();
    let dx = llt.solve(&rhs);
    (0..u)
        .map(|i| s.value(i) - params.x0(i) - dx[(i, 0)])
        .collect()
}

#[test]
#[ignore = "a measurement that prints, run by hand"]
fn gauss_newton_from_the_update() {
    let size = std::env::var("ISNET_PROBE_SIZE").unwrap_or_else(|_| "5k".into());
    let (_, ds) = common::area_survey(&size, None);
    let mut net = Network::with_engine(&ds.network, ds.config.model, Engine::Blocked).unwrap();
    for c in &ds.control {
        net.put_control(&c.station, &c.body()).unwrap();
    }
    let n = ds.traverses.len();
    println!(
        "| traverse | relinearization steps | update - batch (m) | after Gauss-Newton | after Newton | relinearized - batch | largest system error at the update |"
    );
    println!("|---|---:|---:|---:|---:|---:|---|");
    for (k, t) in ds.traverses.iter().enumerate() {
        if k + 8 < n {
            net.add_traverse(t).unwrap();
            continue;
        }
        let traverse = isnet::core::survey::Traverse::from_input(t, |_| false).unwrap();
        let mut s1 = net.solution().clone();
        s1.add_traverse(net.model(), &traverse).unwrap();
        let r = net.add_traverse(t).unwrap().relinearization;
        let items = net.observed_items();
        let model = *net.model();
        let (batch, _) = isnet::core::batch::adjust_blocked(&model, &items, None).unwrap();
        let x1: Vec<f64> = (0..s1.parameter_count())
            .map(|i| s1.value(i) - s1.params().x0(i))
            .collect();
        let gn = step(&model, &items, &s1, false);
        let newton = step(&model, &items, &s1, true);
        let mut worst = (0.0f64, String::new());
        for i in 0..s1.parameter_count() {
            let key = s1.params().key(i);
            if let ParamKey::System(..) = key {
                let j = batch.params().index(key).unwrap();
                let d = (s1.value(i) - batch.value(j)).abs();
                if d > worst.0 {
                    worst = (d, key.name());
                }
            }
        }
        println!(
            "| {} | {} | {:.2e} | {:.2e} | {:.2e} | {:.2e} | {} {:.2e} |",
            t.id,
            r.steps,
            metres(&s1, &x1, &batch),
            metres(&s1, &gn, &batch),
            metres(&s1, &newton, &batch),
            max_station_change_m(net.solution(), &batch),
            worst.1,
            worst.0,
        );
    }
}
