//! Ingest benchmark of the dense sequential engine (issue: performance and
//! scale). Prints, per simulated survey size: parameters u, the per-traverse
//! ingest time of the engine alone (p50, p99, and the median of the last 10
//! traverses), the bare lower-triangle rank-k kernel for the same u and k,
//! and the dense batch re-solve with all covariances.
//!
//! Run: `cargo bench --bench ingest` (sizes: `ISNET_BENCH_SIZES=small,medium,large`).

use faer::linalg::matmul::triangular::{BlockStructure, matmul};
use faer::{Accum, Mat};
use isnet::model::Traverse;
use isnet::simulate::{SurveyPlan, simulate};
use isnet::solution::Solution;
use std::time::Instant;

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

fn main() {
    let sizes = std::env::var("ISNET_BENCH_SIZES").unwrap_or_else(|_| "small,medium,large".into());
    println!(
        "| survey | u | traverses | ingest p50 (ms) | ingest p99 (ms) | last-10 median (ms) | rank-k kernel (ms) | ingest / kernel | dense batch re-solve (s) |"
    );
    println!("|---|---:|---:|---:|---:|---:|---:|---:|---:|");
    for size in sizes.split(',') {
        let (ns, ew, between) = match size {
            "small" => (6, 5, 1),
            "medium" => (12, 10, 2),
            "large" => (25, 20, 2),
            other => panic!("unknown size {other}"),
        };
        let plan = SurveyPlan {
            ns_routes: ns,
            ew_routes: ew,
            between,
            lat_range: (49.0, 50.0),
            lon_range: (-100.0, -97.0),
            ..SurveyPlan::default()
        };
        let (ds, _) = simulate(&plan);
        let mut net = isnet::network::Network::new("bench", ds.config.model).unwrap();
        for c in &ds.control {
            net.put_control(&c.station, &c.body()).unwrap();
        }
        let traverses: Vec<Traverse> = ds
            .traverses
            .iter()
            .map(|t| Traverse::from_input(t, |s| net.controls().contains_key(s)).unwrap())
            .collect();
        let mut solution: Solution = net.solution().clone();
        let mut times = Vec::new();
        let mut last_rows = 0;
        for t in &traverses {
            let start = Instant::now();
            solution.add_traverse(net.model(), t).unwrap();
            times.push(start.elapsed().as_secs_f64() * 1e3);
            last_rows = 2 * t.points.len();
        }
        let u = solution.parameter_count();
        let tail: Vec<f64> = {
            let mut v = times[times.len().saturating_sub(10)..].to_vec();
            v.sort_by(f64::total_cmp);
            v
        };
        let mut sorted = times.clone();
        sorted.sort_by(f64::total_cmp);
        // The bare kernel: Q -= W'W on the lower triangle, W of k x u.
        let k = last_rows;
        let mut q = Mat::<f64>::identity(u, u);
        let w = Mat::<f64>::from_fn(k, u, |i, j| ((i * 31 + j * 17) % 97) as f64 * 1e-3);
        let start = Instant::now();
        matmul(
            q.as_mut(),
            BlockStructure::TriangularLower,
            Accum::Add,
            w.transpose(),
            BlockStructure::Rectangular,
            w.as_ref(),
            BlockStructure::Rectangular,
            -1.0,
            faer::get_global_parallelism(),
        );
        let kernel = start.elapsed().as_secs_f64() * 1e3;
        // Dense batch re-solve (normal equations, Cholesky, full inverse).
        let items: Vec<isnet::batch::Observed> = net
            .controls()
            .values()
            .filter(|c| c.role == isnet::model::ControlRole::Constraint)
            .map(isnet::batch::Observed::Constraint)
            .chain(traverses.iter().map(isnet::batch::Observed::Traverse))
            .collect();
        let start = Instant::now();
        let batch = isnet::batch::adjust(net.model(), &items, Some(&solution));
        let resolve = start.elapsed().as_secs_f64();
        assert!(batch.is_ok());
        let median_tail = percentile(&tail, 0.5);
        println!(
            "| {size} ({ns} x {ew} routes, {between} between) | {u} | {} | {:.2} | {:.2} | {:.2} | {kernel:.2} (k = {k}) | {:.2} | {resolve:.2} |",
            traverses.len(),
            percentile(&sorted, 0.5),
            percentile(&sorted, 0.99),
            median_tail,
            median_tail / kernel
        );
    }
}
