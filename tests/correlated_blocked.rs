//! The blocked engine with correlated observations (DESIGN.md section 8,
//! issue 12 part 1): whitened rows tie every station of a traverse, so the
//! blocked form conditions groups of stations and splits the stations that
//! traverses of different groups share off into the junctions. It must
//! still hold the least-squares solution exactly: against the dense batch
//! after every change (DESIGN.md 5a bounds), the blocked batch and the
//! re-solve against the dense batch to 0.01 mm, and every read path
//! (cofactors, station blocks, `Q g`, quadratic forms, the snapshot form)
//! against its definition.

mod common;

use common::{assert_resolved_matches_batch, assert_sequential_matches_batch};
use isnet::codec::{Reader, Writer};
use isnet::correlation::weighted_traverse_rows;
use isnet::dataset::Dataset;
use isnet::model::Correlation;
use isnet::network::Network;
use isnet::simulate::{SurveyPlan, simulate};
use isnet::solution::{Engine, Solution};
use proptest::prelude::*;

/// A simulated area survey adjusted with the correlated model of time
/// constant `tau` minutes.
fn survey(plan: SurveyPlan, tau: f64) -> Dataset {
    let (mut ds, _) = simulate(&plan);
    ds.config.model.correlation = Correlation {
        tau_minutes: Some(tau),
    };
    ds
}

/// Largest differences of two solutions of one network: estimates over
/// their sigma, cofactors relative to the geometric mean of the two
/// diagonal entries (all pairs of a stride, and all of the first 60), v'Pv
/// relative.
fn difference(a: &Solution, b: &Solution) -> (f64, f64, f64) {
    assert_eq!(a.parameter_count(), b.parameter_count());
    assert_eq!(a.dof(), b.dof());
    let u = b.parameter_count();
    let index = |k: usize| a.params().index(b.params().key(k)).unwrap();
    let mut value: f64 = 0.0;
    for k in 0..u {
        value = value.max((a.value(index(k)) - b.value(k)).abs() / b.sigma(k));
    }
    let picks: Vec<usize> = (0..u.min(60)).chain((0..u).step_by(7)).collect();
    let mut cofactor: f64 = 0.0;
    for &k in &picks {
        for &l in &picks {
            let scale = (b.cofactor(k, k) * b.cofactor(l, l)).sqrt();
            let d = (a.cofactor(index(k), index(l)) - b.cofactor(k, l)).abs();
            cofactor = cofactor.max(d / scale);
        }
    }
    let vtpv = (a.vtpv() - b.vtpv()).abs() / b.vtpv().max(1e-300);
    (value, cofactor, vtpv)
}

/// Every read path of a blocked solution against the cofactors one by one:
/// station blocks, `Q g`, and the quadratic forms of the network's own
/// whitened rows (which touch a whole group and the junctions) and of rows
/// across groups. The same sums in another order: relative 1e-10 of the
/// scale of the terms (u up to a few hundred terms of double rounding).
fn assert_reads_consistent(net: &Network) {
    let s = net.solution();
    assert!(s.is_blocked());
    let u = s.parameter_count();
    for id in s.params().stations() {
        let i = s.params().station(id).unwrap();
        let q = s.station_cofactor(i);
        for (a, row) in q.iter().enumerate() {
            for (b, &v) in row.iter().enumerate() {
                let direct = s.cofactor(i + a, i + b);
                let scale = (s.cofactor(i + a, i + a) * s.cofactor(i + b, i + b)).sqrt();
                assert!(
                    (v - direct).abs() <= 1e-10 * scale,
                    "{id}: {v} against {direct}"
                );
            }
        }
    }
    let g: Vec<f64> = (0..u).map(|i| (0.7 * i as f64).sin()).collect();
    let qg = s.cofactor_product(&g);
    for (i, &y) in qg.iter().enumerate() {
        let terms: Vec<f64> = (0..u).map(|j| s.cofactor(i, j) * g[j]).collect();
        let direct: f64 = terms.iter().sum();
        let scale: f64 = terms.iter().map(|t| t.abs()).sum();
        assert!(
            (y - direct).abs() <= 1e-10 * scale,
            "(Q g)_{i}: {y} against {direct}"
        );
    }
    let mut rows: Vec<Vec<(usize, f64)>> = Vec::new();
    for t in net.traverses() {
        let whitened = weighted_traverse_rows(net.model(), t, s.params(), |i| s.value(i)).unwrap();
        rows.extend(whitened.into_iter().map(|r| r.coefficients));
    }
    // Rows across groups and junctions: every fifth station with the next.
    let stations: Vec<usize> = s
        .params()
        .stations()
        .iter()
        .map(|id| s.params().station(id).unwrap())
        .collect();
    for w in stations.windows(7).step_by(5) {
        rows.push(vec![(w[0], 1.0), (w[6] + 1, -0.5), (w[3], 0.25)]);
    }
    let refs: Vec<&[(usize, f64)]> = rows.iter().map(|r| r.as_slice()).collect();
    let forms = s.quadratic_forms(&refs);
    for (row, &f) in rows.iter().zip(&forms) {
        let mut direct = 0.0;
        let mut scale = 0.0;
        for &(i, a) in row {
            for &(j, b) in row {
                let t = a * b * s.cofactor(i, j);
                direct += t;
                scale += t.abs();
            }
        }
        assert!(
            (f - direct).abs() <= 1e-10 * scale,
            "a Q a': {f} against {direct}"
        );
    }
}

/// Encodes and decodes a solution: every float comes back with its bits.
fn assert_snapshot_round_trip(s: &Solution) {
    let mut w = Writer::default();
    w.put(s);
    let bytes = w.into_bytes();
    let back: Solution = Reader::new(&bytes).get().unwrap();
    let u = s.parameter_count();
    assert_eq!(back.parameter_count(), u);
    for i in 0..u {
        assert_eq!(back.value(i).to_bits(), s.value(i).to_bits());
        for j in (0..u).step_by(3) {
            assert_eq!(back.cofactor(i, j).to_bits(), s.cofactor(i, j).to_bits());
        }
    }
}

/// A random survey of `shape` entered in the order it gives, held to the
/// converged dense batch after every change (DESIGN.md 5a), then the
/// traverses `deletes` picks removed, held after each; then the blocked
/// batch and the re-solve against the dense batch (0.01 mm), and the
/// blocked sequential solution against the dense sequential one.
#[allow(clippy::too_many_arguments)]
fn check(
    seed: u64,
    (ns, ew, between): (usize, usize, usize),
    reverse: bool,
    tau: f64,
    constraint_every: usize,
    shuffle: &[u32],
    late: &[bool],
    deletes: &[usize],
) {
    let plan = SurveyPlan {
        ns_routes: ns,
        ew_routes: ew,
        between,
        reverse,
        constraint_every,
        seed,
        ..SurveyPlan::default()
    };
    let ds = survey(plan, tau);
    let mut order: Vec<usize> = (0..ds.traverses.len()).collect();
    order.sort_by_key(|&k| shuffle[k % shuffle.len()]);
    let what = format!("seed {seed}, {ns} x {ew} / {between}, reverse {reverse}, tau {tau}");
    let at_every_change = |net: &Network, change: &str| {
        let batch = net.batch_reference().unwrap();
        assert_sequential_matches_batch(net.solution(), &batch, &format!("{what}, after {change}"));
    };
    let mut blocked = common::build_checked(&ds, Engine::Blocked, &order, late, at_every_change);
    let mut dense = common::build(&ds, Engine::Dense, &order, late);
    for &k in deletes {
        if blocked.traverse_count() < 2 {
            break;
        }
        let id = blocked
            .traverses()
            .nth(k % blocked.traverse_count())
            .unwrap()
            .id
            .clone();
        blocked.delete_traverse(&id).unwrap();
        dense.delete_traverse(&id).unwrap();
        at_every_change(&blocked, &format!("deleting {id}"));
    }
    assert!(blocked.solution().is_blocked() && !dense.solution().is_blocked());
    // The two forms of the same sequential solution: roundoff apart, but
    // both stop re-linearizing an arriving traverse at a change of 1e-7"
    // (sequential.rs), and roundoff can put them on either side of it, so
    // the estimates agree to 1e-7 sigma (as tests/engines.rs), the
    // cofactors and v'Pv to 1e-9 relative.
    let (value, cofactor, vtpv) = difference(blocked.solution(), dense.solution());
    assert!(
        value < 1e-7,
        "{what}: sequential estimates {value:e} sigma apart"
    );
    assert!(
        cofactor < 1e-9,
        "{what}: sequential cofactors {cofactor:e} apart"
    );
    assert!(vtpv < 1e-9, "{what}: sequential v'Pv {vtpv:e} apart");
    assert_reads_consistent(&blocked);
    assert_snapshot_round_trip(blocked.solution());

    let batch = blocked.batch_reference().unwrap();
    let blocked_batch = blocked.blocked_reference().unwrap();
    assert!(blocked_batch.is_blocked());
    assert_resolved_matches_batch(&blocked_batch, &batch, &format!("{what}, blocked batch"));
    let (_, cofactor, _) = difference(&blocked_batch, &batch);
    assert!(
        cofactor < 1e-9,
        "{what}: batch cofactors {cofactor:e} apart"
    );
    blocked.solve().unwrap();
    assert!(blocked.solution().is_blocked());
    assert_resolved_matches_batch(blocked.solution(), &batch, &format!("{what}, re-solved"));
    assert_reads_consistent(&blocked);
}

#[test]
fn manitoba_like_with_correlation_blocked_equals_dense() {
    let ds = survey(SurveyPlan::manitoba_like(), 30.0);
    let order: Vec<usize> = (0..ds.traverses.len()).collect();
    let mut net = common::build(&ds, Engine::Blocked, &order, &[false]);
    let dense = common::build(&ds, Engine::Dense, &order, &[false]);
    let batch = net.batch_reference().unwrap();
    assert_sequential_matches_batch(net.solution(), &batch, "manitoba-like, tau 30 min");
    let (value, cofactor, vtpv) = difference(net.solution(), dense.solution());
    assert!(
        value < 1e-7 && cofactor < 1e-9 && vtpv < 1e-9,
        "{value:e} {cofactor:e} {vtpv:e}"
    );
    // The crossings are junctions now, on top of the diagonal model's five
    // per traverse and two per origin; the other stations stay inner.
    let diagonal = SurveyPlan::manitoba_like();
    let (ds_diagonal, _) = simulate(&diagonal);
    let net_diagonal = common::build(&ds_diagonal, Engine::Blocked, &order, &[false]);
    let u = net.solution().parameter_count();
    let (u_j, u_j_diagonal) = (
        net.solution().junction_count(),
        net_diagonal.solution().junction_count(),
    );
    assert!(
        u_j > u_j_diagonal && u_j < u,
        "u_J {u_j} ({u_j_diagonal} diagonal) of {u}"
    );
    assert_reads_consistent(&net);
    net.solve().unwrap();
    assert_resolved_matches_batch(net.solution(), &batch, "manitoba-like, tau 30 min, solved");
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, .. ProptestConfig::default() })]

    /// Random area surveys (direct and reverse or direct only), random
    /// correlation time, random order, constraints early or late, random
    /// deletions.
    #[test]
    fn random_correlated_surveys_blocked_equals_batch(
        seed in 0u64..1_000_000,
        grid in (1usize..4, 1usize..4, 0usize..3),
        reverse in any::<bool>(),
        tau in 5.0f64..600.0,
        constraint_every in 1usize..4,
        shuffle in prop::collection::vec(any::<u32>(), 24),
        late in prop::collection::vec(any::<bool>(), 1..5),
        deletes in prop::collection::vec(0usize..24, 0..3),
    ) {
        check(seed, grid, reverse, tau, constraint_every, &shuffle, &late, &deletes);
    }
}
