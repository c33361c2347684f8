//! The blocked engine with correlated observations (DESIGN.md section 8,
//! issue 12 part 1): whitened rows tie every station of a traverse, so the
//! blocked form conditions groups of stations and splits the stations that
//! traverses of different groups share off into the junctions. It must
//! still hold the least-squares solution exactly: against the dense batch
//! after every change (DESIGN.md 5a bounds), the blocked batch and the
//! re-solve against the dense batch to 0.01 mm, and every read path
//! (cofactors, station blocks, `Q g`, quadratic forms, the snapshot form)
//! against its definition.

use crate::common;
use crate::common::{assert_resolved_matches_batch, assert_sequential_matches_batch};
use isnet::core::codec::{Reader, Writer};
use isnet::core::correlation::weighted_traverse_rows;
use isnet::core::model::Correlation;
use isnet::core::solution::{Engine, Solution};
use isnet::network::Network;
use isnet::offline::dataset::Dataset;
use isnet::offline::simulate::{SurveyPlan, simulate};
use proptest::prelude::*;

/// A simulated area survey with the correlated model of time constant
/// `tau` minutes (its noise drawn from that model, and adjusted with it).
fn survey(mut plan: SurveyPlan, tau: f64) -> Dataset {
    plan.model.correlation = Correlation {
        tau_minutes: Some(tau),
    };
    simulate(&plan).0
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
    // The cofactor block of every traverse's parameters (what the
    // correlated residual tests read), against the entries one by one.
    for t in net.traverses() {
        let rows =
            isnet::core::observation::traverse_rows(net.model(), t, s.params(), |i| s.value(i));
        let mut idx: Vec<usize> = rows
            .iter()
            .flat_map(|r| r.coefficients.iter().map(|c| c.0))
            .collect();
        idx.sort_unstable();
        idx.dedup();
        let block = s.cofactor_block(&idx);
        for (a, &i) in idx.iter().enumerate() {
            for (b, &j) in idx.iter().enumerate() {
                let direct = s.cofactor(i, j);
                let scale = (s.cofactor(i, i) * s.cofactor(j, j)).sqrt();
                assert!(
                    (block[(a, b)] - direct).abs() <= 1e-10 * scale,
                    "Q[{i}, {j}]: {} against {direct}",
                    block[(a, b)]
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
        rows.extend(whitened.into_iter().map(|r| r.coefficients.to_vec()));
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
    let refs: Vec<&[(usize, f64)]> = rows.iter().map(std::vec::Vec::as_slice).collect();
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
    assert_covariance_view_consistent(net);
}

/// `GET .../covariance`'s view (one block over the distinct parameters)
/// against the cofactors one by one: names out of order, one repeated,
/// stations of groups and junctions and a traverse's system parameters;
/// the same tolerance as the block above, and the matrix exactly
/// symmetric.
fn assert_covariance_view_consistent(net: &Network) {
    use isnet::core::params::ParamKey;
    let s = net.solution();
    let mut names: Vec<String> = (0..s.parameter_count())
        .rev()
        .step_by(5)
        .map(|i| s.params().key(i).name())
        .collect();
    names.push(names[1].clone());
    let view = isnet::analysis::views::covariance(net, &names).unwrap();
    for (a, na) in names.iter().enumerate() {
        let ka = ParamKey::parse(na).unwrap();
        let i = s.params().index(&ka).unwrap();
        for (b, nb) in names.iter().enumerate() {
            let kb = ParamKey::parse(nb).unwrap();
            let j = s.params().index(&kb).unwrap();
            let units = ka.internal_per_model_unit() * kb.internal_per_model_unit();
            let (v, direct) = (view.matrix[a][b] * units, s.cofactor(i, j));
            let scale = (s.cofactor(i, i) * s.cofactor(j, j)).sqrt();
            assert!(
                (v - direct).abs() <= 1e-10 * scale,
                "covariance {na}, {nb}: {v} against {direct}"
            );
            assert_eq!(
                view.matrix[a][b].to_bits(),
                view.matrix[b][a].to_bits(),
                "covariance {na}, {nb}: not symmetric"
            );
        }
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

/// One random case of the property test below.
#[derive(Clone, Copy)]
struct Case<'a> {
    /// The simulator's seed.
    seed: u64,
    /// North-south and east-west routes, and stations between crossings.
    grid: (usize, usize, usize),
    /// Whether each route is run back too.
    reverse: bool,
    /// The correlation time, minutes.
    tau: f64,
    /// Every how many stations a constraint is.
    constraint_every: usize,
    /// The order the traverses are entered in.
    shuffle: &'a [u32],
    /// Which constraints come after the traverses.
    late: &'a [bool],
    /// Which traverses are removed at the end.
    deletes: &'a [usize],
}

/// A random survey of `shape` entered in the order it gives, held to the
/// converged dense batch after every change (DESIGN.md 5a), then the
/// traverses `deletes` picks removed, held after each; then the blocked
/// batch and the re-solve against the dense batch (0.01 mm), and the
/// blocked sequential solution against the dense sequential one.
fn check(case: &Case<'_>) {
    let Case {
        seed,
        grid: (ns, ew, between),
        reverse,
        tau,
        constraint_every,
        shuffle,
        late,
        deletes,
    } = *case;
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
    let bounds = std::cell::RefCell::new(isnet::analysis::bounds::Bounds::default());
    let at_every_change = |net: &Network, change: &str| {
        let batch = net.batch_reference().unwrap();
        let what = format!("{what}, after {change}");
        assert_sequential_matches_batch(net.solution(), &batch, &what);
        common::assert_bounded_summary_is_full(net, &mut bounds.borrow_mut(), &what);
        let mut solved = net.clone();
        solved.solve().unwrap();
        common::assert_tests_match_batch(net, &solved, &what);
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
    // The residual tests: the blocked engine forms each component's
    // A Q A' from the rows carried over to the junctions, the dense one from
    // the block of the parameters. The solutions agree to 1e-7 sigma and
    // 1e-9 relative in Q (above), so w (a residual over its sigma, both of
    // order 1) to 1e-6, r (0 to 1) to 1e-7, MDB (metres, about 1) to 1e-6
    // relative.
    let close = |a: Option<f64>, b: Option<f64>, tol: f64, what: &str| match (a, b) {
        (Some(a), Some(b)) => assert!(
            (a - b).abs() <= tol * b.abs().max(1.0),
            "{what}: {a} blocked, {b} dense"
        ),
        (a, b) => assert_eq!(a.is_some(), b.is_some(), "{what}: {a:?} against {b:?}"),
    };
    for t in net.traverses() {
        let (rb, rd) = (
            isnet::analysis::views::residuals(&net, &t.id).unwrap(),
            isnet::analysis::views::residuals(&dense, &t.id).unwrap(),
        );
        assert_eq!(rb.len(), rd.len());
        for (b, d) in rb.iter().zip(&rd) {
            close(b.w_lat, d.w_lat, 1e-6, "w_lat");
            close(b.w_lon, d.w_lon, 1e-6, "w_lon");
            close(b.r_lat, d.r_lat, 1e-7, "r_lat");
            close(b.r_lon, d.r_lon, 1e-7, "r_lon");
            close(b.mdb_lat_m, d.mdb_lat_m, 1e-6, "mdb_lat_m");
            close(b.mdb_lon_m, d.mdb_lon_m, 1e-6, "mdb_lon_m");
        }
    }
    let (qb, qd) = (
        isnet::analysis::views::quality(&net),
        isnet::analysis::views::quality(&dense),
    );
    let (mb, md) = (qb.max_abs_w.unwrap(), qd.max_abs_w.unwrap());
    assert!((mb.value - md.value).abs() <= 1e-6 * md.value.max(1.0));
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

/// `Engine::Auto` turns blocked at its threshold with the correlated model
/// too (the blocked engine is the faster one there: see
/// `measure_per_post_cost`), and holds the dense solution.
#[test]
fn auto_turns_blocked_with_correlation_and_keeps_the_solution() {
    let plan = SurveyPlan {
        ns_routes: 10,
        ew_routes: 8,
        between: 2,
        seed: 11,
        ..SurveyPlan::default()
    };
    let ds = survey(plan, 45.0);
    let auto = ds.to_network_with(Engine::Auto, |_, _| {}).unwrap();
    let dense = ds.to_network_with(Engine::Dense, |_, _| {}).unwrap();
    assert!(dense.solution().parameter_count() >= isnet::core::solution::AUTO_BLOCKED_FROM);
    assert!(auto.solution().is_blocked() && !dense.solution().is_blocked());
    let (value, cofactor, vtpv) = difference(auto.solution(), dense.solution());
    assert!(
        value < 1e-7 && cofactor < 1e-9 && vtpv < 1e-9,
        "{value:e} {cofactor:e} {vtpv:e}"
    );
    let batch = auto.batch_reference().unwrap();
    assert_sequential_matches_batch(auto.solution(), &batch, "auto, tau 45 min");
}

proptest! {
    #![proptest_config(common::property_config(256))]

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
        check(&Case { seed, grid, reverse, tau, constraint_every, shuffle: &shuffle, late: &late, deletes: &deletes });
    }
}

/// The peers' runner of the ingest benchmark (SciPy SuperLU of the same
/// normal matrix), for [`measure_per_post_cost`]; without GTSAM it runs
/// SuperLU only.
#[allow(dead_code)]
#[path = "../../benches/ingest/peers.rs"]
mod peers;

/// Writes the normal matrix N = A'PA + P2 of `items` at the solution `at`
/// (in the corrections x to X0), its right-hand side and the solution, in
/// the files `benches/peers.py` reads for SuperLU (`benches/ingest/peers.rs`
/// describes them). Unlike the benchmark's export, each item's products are
/// summed in a dense block first: a whitened traverse's rows touch all of
/// its stations, and their products one by one would take tens of GB at
/// 20,000 parameters. No factors: iSAM2 is not run on it.
fn export_normal(
    dir: &std::path::Path,
    model: &isnet::core::model::ModelConfig,
    items: &[isnet::core::factors::Observed<'_>],
    at: &Solution,
) {
    use std::io::Write;
    let params = at.params();
    let u = params.len();
    let x: Vec<f64> = (0..u).map(|i| at.value(i) - params.x0(i)).collect();
    let mut rhs = vec![0.0; u];
    let (mut rows_out, mut cols_out, mut vals_out): (Vec<u32>, Vec<u32>, Vec<f64>) =
        Default::default();
    for item in items {
        let (rows, _, _) =
            isnet::core::factors::all_rows(model, std::slice::from_ref(item), params, |i| {
                at.value(i)
            })
            .unwrap();
        let mut index: Vec<usize> = rows
            .iter()
            .flat_map(|r| r.coefficients.iter().map(|c| c.0))
            .collect();
        index.sort_unstable();
        index.dedup();
        let p = index.len();
        let mut a = faer::Mat::<f64>::zeros(rows.len(), p);
        for (r, row) in rows.iter().enumerate() {
            let w = 1.0 / (row.sigma * row.sigma);
            let b = row.coefficients.iter().map(|&(i, c)| c * x[i]).sum::<f64>() - row.misclosure;
            for &(i, c) in &row.coefficients {
                a[(r, index.binary_search(&i).unwrap())] += c / row.sigma;
                rhs[i] += c * w * b;
            }
        }
        let n = a.transpose() * &a;
        for c in 0..p {
            for r in 0..p {
                rows_out.push(index[r] as u32);
                cols_out.push(index[c] as u32);
                vals_out.push(n[(r, c)]);
            }
        }
    }
    let write = |name: &str, bytes: Vec<u8>| {
        std::fs::File::create(dir.join(name))
            .unwrap()
            .write_all(&bytes)
            .unwrap();
    };
    let u32s = |v: &[u32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    let f64s = |v: &[f64]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    std::fs::write(
        dir.join("meta.json"),
        format!("{{\"u\": {u}, \"updates\": 1, \"keys\": []}}"),
    )
    .unwrap();
    write("normal_row.u32", u32s(&rows_out));
    write("normal_col.u32", u32s(&cols_out));
    write("normal_val.f64", f64s(&vals_out));
    write("rhs.f64", f64s(&rhs));
    write("x_isnet.f64", f64s(&x));
}

/// Median of the last 10 of `times`.
fn last10_median(times: &[f64]) -> f64 {
    let mut last: Vec<f64> = times[times.len().saturating_sub(10)..].to_vec();
    last.sort_by(f64::total_cmp);
    last[last.len() / 2]
}

/// Peak resident memory of this process so far, MiB.
fn peak_rss_mib() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .unwrap_or_default()
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

/// Per-traverse cost of the blocked engine with and without correlation
/// (and of the dense engine up to 6,000 parameters) on the benchmark's
/// area surveys, beside SciPy SuperLU of the same correlated normal matrix.
/// A measurement, not a test: it prints and asserts nothing but that the
/// runs succeed. `ISNET_MEASURE_SIZES` (default `5k`; also `2k`, `20k`) and
/// `ISNET_MEASURE_MODELS` (default `diagonal,correlated`)
/// picks the surveys, `ISNET_MEASURE_TAU` the correlation time (default 30
/// minutes), `ISNET_BENCH_PYTHON` a Python with SciPy for SuperLU (none:
/// not run). Run: `cargo test --release --test suite correlated_blocked -- \
/// --ignored --nocapture measure`.
#[test]
#[ignore = "a measurement that prints, run by hand"]
fn measure_per_post_cost() {
    let sizes = std::env::var("ISNET_MEASURE_SIZES").unwrap_or_else(|_| "5k".into());
    let tau: f64 = std::env::var("ISNET_MEASURE_TAU").map_or(30.0, |t| t.parse().unwrap());
    let models =
        std::env::var("ISNET_MEASURE_MODELS").unwrap_or_else(|_| "diagonal,correlated".into());
    println!(
        "| survey | model | engine | u | u_J | write p50 / last-10 (ms) | engine alone last-10 (ms) | every row / Q g (ms) | blocked batch (ms) | SuperLU factor + solve (ms) | peak RSS after ingest / after all (MiB) |"
    );
    println!("|---|---|---|---:|---:|---|---:|---|---:|---:|---|");
    let mut notes: Vec<String> = Vec::new();
    for size in sizes.split(',') {
        for correlated in models.split(',').map(|m| m == "correlated") {
            let (survey, ds) = common::area_survey(size, correlated.then_some(tau));
            let engines: &[Engine] = if ds.traverses.len() <= 100 && correlated {
                &[Engine::Blocked, Engine::Dense]
            } else {
                &[Engine::Blocked]
            };
            let label = if correlated { "correlated" } else { "diagonal" };
            for &engine in engines {
                // On rayon's pool, as the server runs a write.
                let (net, write, alone, summary) =
                    isnet::service::on_rayon_pool(|| ingest_timed(&ds, engine));
                let rss_ingest = peak_rss_mib();
                let s = net.solution();
                let parts = if engine == Engine::Blocked {
                    blocked_parts(&net, &format!("{size}, {label}"), &mut notes)
                } else {
                    Parts::default()
                };
                let mut sorted = write.clone();
                sorted.sort_by(f64::total_cmp);
                notes.push(format!(
                    "{size}, {label}, {engine:?}: largest station sigma and quality summary with the bounds, last-10 median {:.1} ms (p50 {:.1})",
                    last10_median(&summary),
                    {
                        let mut s = summary.clone();
                        s.sort_by(f64::total_cmp);
                        s[s.len() / 2]
                    }
                ));
                println!(
                    "| {survey} | {} | {engine:?} | {} | {} | {:.1} / {:.1} | {:.1} | {} | {} | {} | {rss_ingest:.0} / {:.0} |",
                    if correlated {
                        format!("tau {tau} min")
                    } else {
                        "diagonal".into()
                    },
                    s.parameter_count(),
                    s.junction_count(),
                    sorted[sorted.len() / 2],
                    last10_median(&write),
                    last10_median(&alone),
                    parts.steps,
                    parts.batch_ms,
                    parts.superlu_ms,
                    peak_rss_mib(),
                );
            }
        }
    }
    for note in notes {
        println!("{note}");
    }
}

/// The network of `ds` on `engine`, with the time of every write, for the
/// last ten of the engine's update alone (on a copy), and of every write's
/// largest station sigma and quality summary as the server finds them
/// (with the bounds of the revisions before), in ms. Prints how many
/// relinearization steps the writes took, and the steps of the last ten.
fn ingest_timed(ds: &Dataset, engine: Engine) -> (Network, Vec<f64>, Vec<f64>, Vec<f64>) {
    use std::time::Instant;
    let mut steps = [0usize; isnet::core::relinearization::MAX_STEPS + 1];
    let mut net = Network::with_engine(&ds.network, ds.config.model, engine).unwrap();
    let mut bounds = isnet::analysis::bounds::Bounds::default();
    let mut summary = Vec::new();
    for c in &ds.control {
        net.put_control(&c.station, &c.body()).unwrap();
    }
    let mut write = Vec::new();
    let mut alone = Vec::new();
    let n = ds.traverses.len();
    for (k, t) in ds.traverses.iter().enumerate() {
        if k + 10 >= n {
            let traverse = isnet::core::survey::Traverse::from_input(t, |_| false).unwrap();
            let mut copy = net.solution().clone();
            let start = Instant::now();
            copy.add_traverse(net.model(), &traverse).unwrap();
            alone.push(start.elapsed().as_secs_f64() * 1e3);
        }
        let start = Instant::now();
        let record = net.add_traverse(t).unwrap();
        let (r, local) = (record.relinearization, record.local);
        write.push(start.elapsed().as_secs_f64() * 1e3);
        steps[r.steps] += 1;
        if k + 10 >= n {
            println!(
                "  {}: {:.1} ms ({:.1} the update alone); {} steps, first {:.2e} m, last {:.2e} m; local iterations {} (converged: {})",
                t.id,
                write[k],
                alone.last().copied().unwrap_or(f64::NAN),
                r.steps,
                r.first_step_m,
                r.last_step_m,
                local.iterations,
                local.converged
            );
        }
        // What the server does after each write: the largest station sigma
        // and the quality summary, with the bounds of the revisions before.
        let start = Instant::now();
        bounds.max_station_sigma_m(&net);
        bounds.quality(&net);
        summary.push(start.elapsed().as_secs_f64() * 1e3);
    }
    println!("relinearization steps (count of writes by steps): {steps:?}");
    (net, write, alone, summary)
}

/// The measured parts of a blocked network's write, as printed ("-" when
/// not measured).
struct Parts {
    /// Every row / one product `Q g`, ms.
    steps: String,
    /// The blocked batch, ms.
    batch_ms: String,
    /// SciPy SuperLU's factor and solve of the same normal matrix, ms.
    superlu_ms: String,
}

impl Default for Parts {
    fn default() -> Self {
        Self {
            steps: "-".into(),
            batch_ms: "-".into(),
            superlu_ms: "-".into(),
        }
    }
}

/// The median of three runs of `f`, ms.
fn time3(f: &dyn Fn()) -> f64 {
    let mut t: Vec<f64> = (0..3)
        .map(|_| {
            let start = std::time::Instant::now();
            f();
            start.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[1]
}

/// What a blocked network's write is made of: a relinearization step's
/// parts (every row, whitened, and one product `Q g`), the cofactors a
/// traverse's correlated residual tests read (one by one or as a block),
/// the quality summary, every station's cofactor block, the copy of the
/// state (as `notes`), the blocked batch and SuperLU of its normal matrix.
fn blocked_parts(net: &Network, label: &str, notes: &mut Vec<String>) -> Parts {
    let s = net.solution();
    let u = s.parameter_count();
    let items = net.observed_items();
    let rows_ms = time3(&|| {
        isnet::core::factors::all_rows(net.model(), &items, s.params(), |i| s.value(i)).unwrap();
    });
    let g: Vec<f64> = (0..u).map(|i| (i as f64).cos()).collect();
    let qg_ms = time3(&|| {
        s.cofactor_product(&g);
    });
    let last = net.traverses().last().unwrap();
    let raw =
        isnet::core::observation::traverse_rows(net.model(), last, s.params(), |i| s.value(i));
    let mut idx: Vec<usize> = raw
        .iter()
        .flat_map(|r| r.coefficients.iter().map(|c| c.0))
        .collect();
    idx.sort_unstable();
    idx.dedup();
    let one_by_one = time3(&|| {
        faer::Mat::from_fn(idx.len(), idx.len(), |a, b| s.cofactor(idx[a], idx[b]));
    });
    let block = time3(&|| {
        s.cofactor_block(&idx);
    });
    notes.push(format!(
        "{label}: Q of the {} parameters of traverse {}: {one_by_one:.1} ms entry by entry, {block:.1} ms as a block",
        idx.len(),
        last.id
    ));
    let quality = time3(&|| {
        isnet::analysis::views::quality(net);
    });
    let stations = time3(&|| {
        for id in s.params().stations() {
            s.station_cofactor(s.params().station(id).unwrap());
        }
    });
    let clone = time3(&|| {
        drop(net.clone());
    });
    notes.push(format!(
        "{label}: quality summary {quality:.1} ms, every station's cofactor block {stations:.1} ms, clone + drop of the network {clone:.1} ms",
    ));
    let start = std::time::Instant::now();
    let (converged, _) = isnet::core::batch::adjust_blocked(net.model(), &items, Some(s)).unwrap();
    let batch_ms = format!("{:.0}", start.elapsed().as_secs_f64() * 1e3);
    let mut superlu_ms = "-".to_string();
    if let Ok(py) = std::env::var("ISNET_BENCH_PYTHON") {
        let dir = tempfile::tempdir().unwrap();
        export_normal(dir.path(), net.model(), &items, &converged);
        match peers::run(std::path::Path::new(&py), dir.path(), u) {
            Ok(p) => {
                if let Some(b) = p.best_superlu() {
                    superlu_ms = format!("{:.1}", b.total_ms);
                }
            }
            Err(e) => superlu_ms = format!("not run: {e}"),
        }
    }
    Parts {
        steps: format!("{rows_ms:.1} / {qg_ms:.1}"),
        batch_ms,
        superlu_ms,
    }
}
