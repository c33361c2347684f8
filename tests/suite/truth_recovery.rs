//! Simulator truth against the adjustment: over many simulated networks the
//! errors of the adjusted coordinates must be distributed as their covariance
//! says, and sigma0^2 must average 1 (the data are generated from exactly the
//! stochastic model the adjustment assumes).

use faer::{Mat, Side};
use isnet::core::solution::Solution;
use isnet::core::stats::chi_square_quantile;
use isnet::network::Network;
use isnet::offline::simulate::{SurveyPlan, Truth, simulate};

/// Whitened station errors z = L^-1 (x_hat - x_true), with Q_stations = L L':
/// independent standard normals if the adjustment is right, whatever the
/// correlations between stations.
fn whitened_station_errors(s: &Solution, truth: &Truth) -> Vec<f64> {
    let mut idx = Vec::new();
    let mut err = Vec::new();
    for id in s.params().stations() {
        let i = s.params().station(id).unwrap();
        let t = truth.stations[&**id];
        idx.extend([i, i + 1]);
        err.extend([s.value(i) - t.lat * 3600.0, s.value(i + 1) - t.lon * 3600.0]);
    }
    let n = idx.len();
    let q = Mat::from_fn(n, n, |a, b| s.cofactor(idx[a], idx[b]));
    let llt = q
        .llt(Side::Lower)
        .expect("station covariance is positive definite");
    let mut z = Mat::from_fn(n, 1, |a, _| err[a]);
    faer::linalg::triangular_solve::solve_lower_triangular_in_place(
        llt.L(),
        z.as_mut(),
        faer::Par::Seq,
    );
    (0..n).map(|a| z[(a, 0)]).collect()
}

#[test]
fn errors_and_sigma0_follow_the_stochastic_model_over_60_networks() {
    let networks = 60;
    let (mut sum_z2, mut n_z) = (0.0, 0usize);
    let (mut sum_z2_seq, mut n_z_seq) = (0.0, 0usize);
    let (mut sum_vtpv, mut sum_dof) = (0.0, 0i64);
    let mut sigma0_sq = Vec::new();
    let mut plain_sum = 0.0;
    for seed in 0..networks {
        let plan = SurveyPlan {
            seed: 1000 + seed,
            ns_routes: 3,
            ew_routes: 2,
            between: 1,
            ..SurveyPlan::default()
        };
        let (ds, truth) = simulate(&plan);
        let mut net: Network = ds.to_network(|_, _| {}).unwrap();
        let z_seq = whitened_station_errors(net.solution(), &truth);
        sum_z2_seq += z_seq.iter().map(|z| z * z).sum::<f64>();
        n_z_seq += z_seq.len();
        net.solve().unwrap();
        let s = net.solution();
        let z = whitened_station_errors(s, &truth);
        sum_z2 += z.iter().map(|z| z * z).sum::<f64>();
        n_z += z.len();
        for id in s.params().stations() {
            let i = s.params().station(id).unwrap();
            let t = truth.stations[&**id];
            plain_sum += ((s.value(i) - t.lat * 3600.0) / s.sigma(i)).powi(2);
        }
        sum_vtpv += s.vtpv();
        sum_dof += s.dof();
        sigma0_sq.push(s.sigma0_squared().unwrap());
    }
    // The sum of n_z squared independent standard normals is chi-square with
    // n_z dof: its mean must lie in the 99 % band of chi2(n_z) / n_z.
    let band = |n: usize| {
        (
            chi_square_quantile(0.005, n) / n as f64,
            chi_square_quantile(0.995, n) / n as f64,
        )
    };
    let (lo, hi) = band(n_z);
    let mean_z2 = sum_z2 / n_z as f64;
    assert!(
        lo < mean_z2 && mean_z2 < hi,
        "batch: mean squared normalized error {mean_z2} outside [{lo}, {hi}]"
    );
    let mean_z2_seq = sum_z2_seq / n_z_seq as f64;
    assert!(
        lo < mean_z2_seq && mean_z2_seq < hi,
        "sequential: mean squared normalized error {mean_z2_seq} outside [{lo}, {hi}]"
    );
    // Sum of v'Pv over independent networks is chi-square with the summed dof.
    let (lo, hi) = band(sum_dof as usize);
    let pooled = sum_vtpv / sum_dof as f64;
    assert!(
        lo < pooled && pooled < hi,
        "pooled sigma0^2 {pooled} outside [{lo}, {hi}]"
    );
    let mean_sigma0_sq = sigma0_sq.iter().sum::<f64>() / sigma0_sq.len() as f64;
    assert!(
        (mean_sigma0_sq - 1.0).abs() < 0.05,
        "mean sigma0^2 {mean_sigma0_sq}"
    );
    // The marginal (error / sigma)^2 of latitudes has mean 1 as well; its
    // terms are correlated, so only a loose bound is fair: the chi-square band
    // for 1/4 of the terms (an effective count well below the true one).
    let n_lat = n_z / 2;
    let plain = plain_sum / n_lat as f64;
    let (lo, hi) = band(n_lat / 4);
    assert!(
        lo < plain && plain < hi,
        "marginal mean squared normalized latitude error {plain} outside [{lo}, {hi}]"
    );
}
