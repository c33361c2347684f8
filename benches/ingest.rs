//! Scale benchmark (issue: performance and scale). For simulated area surveys
//! of about 500 to 100,000 parameters it prints one Markdown table row per
//! survey:
//!
//! - per-traverse ingest p50 and p99 of each engine alone (dense up to 6,000
//!   parameters, where its Q still fits comfortably; blocked always), and the
//!   median of the last 10 traverses;
//! - the bare lower-triangle rank-k kernel at the dense engine's u and k;
//! - batch re-solves of the final network: dense with all covariances (up to
//!   6,000 parameters), blocked with all covariances, and sparse (faer
//!   Cholesky, AMD ordering) solution only;
//! - over HTTP against the real `isnet serve` binary: per-traverse POST p50,
//!   p99 and last-10 median, read p99 of `GET .../quality` and
//!   `GET .../stations/{id}` from a reader polling during the ingestion, and
//!   the server's peak RSS; when the peers run, once more with the server on
//!   one thread (`RAYON_NUM_THREADS=1`), as the peers run;
//! - the peers on the same survey, in the same run (`peers.rs`, run by
//!   `benches/peers.py`): SciPy SuperLU factorization + solve of the final
//!   normal matrix (assembly not counted) and GTSAM iSAM2's `update` per
//!   traverse (median of the last 10), with the ratios of the last-10 POST to
//!   each.
//!
//! A second table says where the time of a write goes: the service's write
//! path run in-process on the same survey (clone of the served state,
//! `ServedNetwork::add_traverse` and within it the engine, split into the
//! sequential update and the re-linearization after it, and the largest
//! station sigma and quality summary as the write finds them (with the
//! bounds of the revision before; beside it, in parentheses, the same
//! testing everything), journal append), each the median of the last 10
//! traverses and its share of the write.
//!
//! Run: `cargo bench --bench ingest`. `ISNET_BENCH_SIZES` picks the sizes
//! (default `500,2k,5k,20k,50k`; `100k` also exists); `ISNET_BENCH_HTTP=0`
//! skips the HTTP part, `ISNET_BENCH_PEERS=0` the peers,
//! `ISNET_BENCH_BREAKDOWN=0` the in-process write path. The peers run in
//! `ISNET_BENCH_PYTHON` (a Python with scipy and gtsam) or in the venv
//! `target/bench-venv`, made on first use with pip; when they cannot run, the
//! bench says why and prints its own numbers; `benches/peers.py` says what
//! its settings are and which variables change them
//! (`ISNET_BENCH_ISAM2_VARIANTS`, `ISNET_BENCH_SUPERLU_ORDERINGS`, ...), and
//! `ISNET_BENCH_PEER_DIR=DIR` keeps the problems it was given.
//! `ISNET_BENCH_TAU_MINUTES=T` simulates and adjusts the surveys with the
//! correlated model (`model.correlation.tau_minutes = T`; the peers get the
//! same whitened normal matrix); unset, the diagonal model.
//! `ISNET_BENCH_PLOT=FILE` writes an SVG plot. `ISNET_BENCH_SERVE_ARGS`
//! adds `serve` settings to the server of the HTTP part (for example
//! `--snapshot-every 0`, to see what the snapshots cost the writes).
//! `ISNET_SERVER_LOG=FILE` keeps the server's log (stderr); with
//! `RUST_LOG=isnet=debug` it times every write's parts, which
//! `benches/plot_writes.py` draws.
//! Machine facts go to the first lines of the output. The bench sets the
//! server's allocator settings (`isnet::heap`) first, so that in-process
//! times are the server's.

#[path = "../tests/common/mod.rs"]
mod common;
#[path = "ingest/peers.rs"]
mod peers;

use faer::linalg::matmul::triangular::{BlockStructure, matmul};
use faer::{Accum, Mat};
use isnet::core::factors::Observed;
use isnet::core::solution::{Engine, Solution};
use isnet::core::survey::{ControlRole, Traverse};
use isnet::network::Network;
use isnet::offline::dataset::Dataset;
use isnet::service::served::ServedNetwork;
use isnet::service::store::{JournalEntry, Store};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

/// Largest u at which the dense engine and the dense batch are run.
const DENSE_UP_TO: usize = 6000;

fn percentile(values: &[f64], p: f64) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * p).round() as usize]
}

fn last10_median(values: &[f64]) -> f64 {
    percentile(&values[values.len().saturating_sub(10)..], 0.5)
}

fn ms(start: Instant) -> f64 {
    start.elapsed().as_secs_f64() * 1e3
}

/// Per-traverse times (ms) of one engine, and its final solution.
fn ingest(ds: &Dataset, engine: Engine) -> (Vec<f64>, Solution, Vec<Traverse>, Network) {
    let mut net = Network::with_engine("bench", ds.config.model, engine).unwrap();
    for c in &ds.control {
        net.put_control(&c.station, &c.body()).unwrap();
    }
    let traverses: Vec<Traverse> = ds
        .traverses
        .iter()
        .map(|t| Traverse::from_input(t, |s| net.controls().contains_key(s)).unwrap())
        .collect();
    let mut solution = net.solution().clone();
    let mut times = Vec::with_capacity(traverses.len());
    for t in &traverses {
        let start = Instant::now();
        solution.add_traverse(net.model(), t).unwrap();
        times.push(ms(start));
    }
    (times, solution, traverses, net)
}

/// What the HTTP run measured.
struct Http {
    post_p50: f64,
    post_p99: f64,
    post_last10: f64,
    read_p99: f64,
    reads: usize,
    peak_rss_mib: f64,
}

fn peak_rss_mib(pid: u32) -> f64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

/// Posts `ds` to a fresh server, on all threads or (`one_thread`, as the
/// peers run) on one: rayon's pool, which faer's kernels use too, of one
/// thread.
fn http(ds: &Dataset, one_thread: bool) -> Http {
    let dir = tempfile::tempdir().unwrap();
    let mut command = std::process::Command::new(env!("CARGO_BIN_EXE_isnet"));
    if one_thread {
        command.env("RAYON_NUM_THREADS", "1");
    }
    // More `serve` settings, to measure what they cost (`--snapshot-every 0`).
    let settings = std::env::var("ISNET_BENCH_SERVE_ARGS").unwrap_or_default();
    let settings: Vec<&str> = settings.split_whitespace().collect();
    let (mut child, url) = common::start_serve_with(command, dir.path(), &settings);
    let agent = common::agent();
    let net = format!("{url}/v1/networks/{}", ds.network);
    let status = agent
        .put(&net)
        .send_json(serde_json::json!({"model": ds.config.model}))
        .unwrap()
        .status();
    assert_eq!(status, 201);
    for c in &ds.control {
        let r = agent
            .put(&format!("{net}/control/{}", c.station))
            .send_json(c.body())
            .unwrap();
        assert_eq!(r.status(), 201);
    }
    // A reader polls quality and one station at a time during the ingestion.
    let done = Arc::new(AtomicBool::new(false));
    let stations: Vec<String> = ds.traverses[0]
        .points
        .iter()
        .map(|p| p.station.clone())
        .collect();
    let reader = {
        let (done, agent, net) = (done.clone(), agent.clone(), net.clone());
        std::thread::spawn(move || {
            let mut times = Vec::new();
            let mut k = 0;
            while !done.load(Ordering::Relaxed) {
                let path = if k % 2 == 0 {
                    format!("{net}/quality")
                } else {
                    format!("{net}/stations/{}", stations[(k / 2) % stations.len()])
                };
                let start = Instant::now();
                let mut r = agent.get(&path).call().unwrap();
                let _ = r.body_mut().read_to_string();
                times.push(ms(start));
                // A dashboard's pace: at most 100 reads a second.
                std::thread::sleep(std::time::Duration::from_millis(10));
                // 404 until the first traverse brings the station.
                assert!(matches!(r.status().as_u16(), 200 | 404), "{path}");
                k += 1;
            }
            times
        })
    };
    let mut posts = Vec::with_capacity(ds.traverses.len());
    for t in &ds.traverses {
        let body = serde_json::to_vec(t).unwrap();
        let start = Instant::now();
        let r = agent
            .post(&format!("{net}/traverses"))
            .header("content-type", "application/json")
            .send(&body[..])
            .unwrap();
        posts.push(ms(start));
        assert_eq!(r.status(), 201);
    }
    done.store(true, Ordering::Relaxed);
    let reads = reader.join().unwrap();
    let peak = peak_rss_mib(child.id());
    let _ = child.kill();
    let _ = child.wait();
    Http {
        post_p50: percentile(&posts, 0.5),
        post_p99: percentile(&posts, 0.99),
        post_last10: last10_median(&posts),
        read_p99: if reads.is_empty() {
            f64::NAN
        } else {
            percentile(&reads, 0.99)
        },
        reads: reads.len(),
        peak_rss_mib: peak,
    }
}

/// Where the time of a write goes: the service's write path run in-process,
/// phase by phase, per traverse (ms).
struct Breakdown {
    /// Copy-on-write clone of the served state, and the drop of the revision
    /// it replaces.
    clone: Vec<f64>,
    /// `Network::add_validated_traverse` alone (the sequential update with
    /// its re-linearization), measured on a copy.
    engine: Vec<f64>,
    /// Within the engine, the sequential update alone
    /// (`Solution::add_traverse`), on a copy of the served solution.
    update: Vec<f64>,
    /// Within the engine, the re-linearization after the update
    /// (`Solution::relinearize` over every item, at the network's
    /// tolerance), on the copy the update was made on.
    relinearization: Vec<f64>,
    /// Correction steps of that re-linearization.
    steps: Vec<usize>,
    /// The largest station sigma and the quality summary of the new
    /// revision as the write computes them for its answer, its history and
    /// its readers: with the bounds of the revision before
    /// (`analysis::bounds`), on a copy of them.
    quality: Vec<f64>,
    /// The same with every traverse and station tested
    /// (`views::max_station_sigma_m` and `views::quality`), for comparison.
    quality_full: Vec<f64>,
    /// `ServedNetwork::add_traverse` as the server calls it: engine, history
    /// (the largest station sigma), quality and the answer.
    write: Vec<f64>,
    /// `Store::append` of the journal entry (SQLite, `synchronous=FULL`).
    journal: Vec<f64>,
}

fn breakdown(ds: &Dataset) -> Breakdown {
    let dir = tempfile::tempdir().unwrap();
    let store = Store::open(dir.path()).unwrap();
    let at = "2026-01-01T00:00:00Z";
    store
        .create_network(&ds.network, &ds.config.model, at)
        .unwrap();
    let mut current = Arc::new(ServedNetwork::new(&ds.network, ds.config.model).unwrap());
    for c in &ds.control {
        let entry = JournalEntry::PutControl {
            station: c.station.clone(),
            control: c.body(),
        };
        let mut next = (*current).clone();
        next.apply(&entry).unwrap();
        store.append(&ds.network, at, &entry).unwrap();
        current = Arc::new(next);
    }
    let n = ds.traverses.len();
    let mut b = Breakdown {
        clone: Vec::with_capacity(n),
        engine: Vec::with_capacity(n),
        update: Vec::with_capacity(n),
        relinearization: Vec::with_capacity(n),
        steps: Vec::with_capacity(n),
        quality: Vec::with_capacity(n),
        quality_full: Vec::with_capacity(n),
        write: Vec::with_capacity(n),
        journal: Vec::with_capacity(n),
    };
    // The traverses absorbed so far, for the re-linearization's items.
    let mut absorbed: Vec<Traverse> = Vec::with_capacity(n);
    for input in &ds.traverses {
        let traverse =
            Traverse::from_input(input, |s| current.network.controls().contains_key(s)).unwrap();
        // The engine's two parts, as `Network::add_validated_traverse` runs
        // them, on a copy of the served solution: the update, then the
        // re-linearization over every item in order of entry (constraints
        // first, as the simulated surveys put them, then the traverses).
        {
            let network = &current.network;
            let mut solution = network.solution().clone();
            let start = Instant::now();
            solution.add_traverse(network.model(), &traverse).unwrap();
            b.update.push(ms(start));
            absorbed.push(traverse.clone());
            let controls = network.controls();
            let items: Vec<Observed> = ds
                .control
                .iter()
                .filter_map(|c| controls.get(&c.station))
                .filter(|c| c.role == ControlRole::Constraint)
                .map(Observed::Constraint)
                .chain(absorbed.iter().map(Observed::Traverse))
                .collect();
            let start = Instant::now();
            let r =
                solution.relinearize(network.model(), &items, network.relinearization_tolerance());
            b.relinearization.push(ms(start));
            b.steps.push(r.steps);
        }
        // The engine alone, on a copy made first, so that the write below
        // follows its own clone as in the server (with the clone in cache).
        let mut probe = current.network.clone();
        let start = Instant::now();
        probe.add_validated_traverse(traverse.clone()).unwrap();
        b.engine.push(ms(start));
        drop(probe);
        let start = Instant::now();
        let mut next = (*current).clone();
        let mut clone = ms(start);
        let start = Instant::now();
        let result = next
            .add_traverse(input.clone(), traverse.clone(), None)
            .unwrap();
        b.write.push(ms(start));
        let mut bounds = current.bounds.clone();
        let start = Instant::now();
        std::hint::black_box(bounds.max_station_sigma_m(&next.network));
        std::hint::black_box(bounds.quality(&next.network));
        b.quality.push(ms(start));
        let start = Instant::now();
        std::hint::black_box(isnet::analysis::views::max_station_sigma_m(&next.network));
        std::hint::black_box(isnet::analysis::views::quality(&next.network));
        b.quality_full.push(ms(start));
        let entry = JournalEntry::AddTraverse {
            input: input.clone(),
            traverse,
            result,
        };
        let start = Instant::now();
        store.append(&ds.network, at, &entry).unwrap();
        b.journal.push(ms(start));
        let start = Instant::now();
        current = Arc::new(next);
        clone += ms(start);
        b.clone.push(clone);
    }
    b
}

fn kernel_ms(u: usize, k: usize) -> f64 {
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
    ms(start)
}

/// The last-10 median POST over a peer's time.
fn ratio(h: Option<&Http>, peer: Option<f64>) -> String {
    match (h, peer) {
        (Some(h), Some(p)) => format!("{:.2}", h.post_last10 / p),
        _ => "-".into(),
    }
}

/// What the peers did besides their times, and whether they solved isnet's
/// problem.
fn peer_note(u: usize, p: &peers::PeerRun) -> String {
    let mut note = format!(
        "peers at u = {u} (python {}, scipy {}, gtsam {}; N has {} entries):",
        p.python,
        p.scipy,
        p.gtsam.as_deref().unwrap_or("-"),
        p.normal_nnz
    );
    for s in p.superlu.values() {
        note += &format!(
            " SuperLU {} factor {} + solve {} ms, L+U {} entries, max |x - x_isnet| {:.1e};",
            s.ordering,
            fmt(Some(s.factor_ms)),
            fmt(Some(s.solve_ms)),
            s.fill_nnz,
            s.max_diff
        );
    }
    for i in &p.isam2 {
        note += &format!(
            " iSAM2 {} (re-linearization {}, threshold {}, skip {}): update p50 {} / p99 {} / last-10 {} ms, in the last 10 a median {} of {} keys re-linearized, fluid set {}, {} re-eliminated; calculateEstimate {} ms; max |x - x_isnet| {:.1e};",
            i.variant,
            if i.relinearization { "on" } else { "off" },
            i.threshold,
            i.skip,
            fmt(Some(i.p50_ms)),
            fmt(Some(percentile(&i.update_ms, 0.99))),
            fmt(Some(i.last10_ms)),
            i.last10_relinearized,
            i.keys,
            i.last10_marked,
            i.last10_reeliminated,
            fmt(Some(i.estimate_ms)),
            i.max_diff
        );
    }
    if let Some(e) = &p.isam2_error {
        note += &format!(" iSAM2 not run ({e})");
    }
    let worst = p
        .superlu
        .values()
        .map(|s| s.max_diff)
        .chain(p.isam2.iter().map(|i| i.max_diff))
        .fold(0.0, f64::max);
    if worst > peers::SAME_SOLUTION {
        note += &format!(
            " WARNING: a peer's solution differs from isnet's by {worst:.1e} (> {:.0e}): it did not solve the same problem",
            peers::SAME_SOLUTION
        );
    }
    note
}

fn fmt(v: Option<f64>) -> String {
    v.map_or("-".into(), |v| {
        if v >= 100.0 {
            format!("{v:.0}")
        } else if v >= 10.0 {
            format!("{v:.1}")
        } else {
            format!("{v:.2}")
        }
    })
}

/// One curve of the plot: a label and (u, milliseconds) points.
type Series = (&'static str, &'static str, Vec<(f64, f64)>);

/// Least-squares slope of log t against log u: the growth exponent.
fn exponent(points: &[(f64, f64)]) -> f64 {
    let n = points.len() as f64;
    let (sx, sy) = points
        .iter()
        .fold((0.0, 0.0), |(a, b), (u, t)| (a + u.ln(), b + t.ln()));
    let (mx, my) = (sx / n, sy / n);
    let (mut num, mut den) = (0.0, 0.0);
    for (u, t) in points {
        num += (u.ln() - mx) * (t.ln() - my);
        den += (u.ln() - mx).powi(2);
    }
    num / den
}

/// A log-log SVG plot of time against u, one polyline per series.
fn plot(series: &[Series], machine: &str) -> String {
    let (w, h, left, right, top, bottom) = (760.0, 460.0, 70.0, 250.0, 30.0, 50.0);
    let all: Vec<(f64, f64)> = series.iter().flat_map(|s| s.2.iter().copied()).collect();
    let lx = |u: f64| u.log10();
    // Whole decades around the data on each axis.
    let decades = |coord: fn(&(f64, f64)) -> f64| {
        let logs = all.iter().map(|p| lx(coord(p)));
        (
            logs.clone().fold(f64::INFINITY, f64::min).floor(),
            logs.fold(f64::NEG_INFINITY, f64::max).ceil(),
        )
    };
    let (x0, x1) = decades(|p| p.0);
    let (y0, y1) = decades(|p| p.1);
    let px = |u: f64| left + (lx(u) - x0) / (x1 - x0) * (w - left - right);
    let py = |t: f64| h - bottom - (lx(t) - y0) / (y1 - y0) * (h - top - bottom);
    let mut svg = format!(
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="12">
<rect width="100%" height="100%" fill="white"/>
<text x="{left}" y="18" font-size="14">Time per traverse or solve against parameters u (log-log); {machine}</text>
"#
    );
    for d in (x0 as i32)..=(x1 as i32) {
        let x = px(10f64.powi(d));
        svg += &format!(
            "<line x1=\"{x}\" y1=\"{top}\" x2=\"{x}\" y2=\"{}\" stroke=\"#ddd\"/><text x=\"{x}\" y=\"{}\" text-anchor=\"middle\">1e{d}</text>\n",
            h - bottom,
            h - bottom + 16.0
        );
    }
    for d in (y0 as i32)..=(y1 as i32) {
        let y = py(10f64.powi(d));
        svg += &format!(
            "<line x1=\"{left}\" y1=\"{y}\" x2=\"{}\" y2=\"{y}\" stroke=\"#ddd\"/><text x=\"{}\" y=\"{}\" text-anchor=\"end\">1e{d} ms</text>\n",
            w - right,
            left - 6.0,
            y + 4.0
        );
    }
    svg += &format!(
        "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">parameters u</text>\n",
        (left + w - right) / 2.0,
        h - 12.0
    );
    for (k, (label, colour, points)) in series.iter().enumerate() {
        if points.is_empty() {
            continue;
        }
        let line: Vec<String> = points
            .iter()
            .map(|&(u, t)| format!("{:.1},{:.1}", px(u), py(t)))
            .collect();
        svg += &format!(
            "<polyline points=\"{}\" fill=\"none\" stroke=\"{colour}\" stroke-width=\"2\"/>\n",
            line.join(" ")
        );
        for &(u, t) in points {
            svg += &format!(
                "<circle cx=\"{:.1}\" cy=\"{:.1}\" r=\"3\" fill=\"{colour}\"/>\n",
                px(u),
                py(t)
            );
        }
        let y = top + 20.0 + 34.0 * k as f64;
        let slope = if points.len() > 1 {
            format!("growth u^{:.2}", exponent(points))
        } else {
            String::new()
        };
        svg += &format!(
            "<line x1=\"{}\" y1=\"{y}\" x2=\"{}\" y2=\"{y}\" stroke=\"{colour}\" stroke-width=\"2\"/><text x=\"{}\" y=\"{}\">{label}</text><text x=\"{}\" y=\"{}\" fill=\"#555\">{slope}</text>\n",
            w - right + 10.0,
            w - right + 30.0,
            w - right + 36.0,
            y + 4.0,
            w - right + 36.0,
            y + 18.0
        );
    }
    svg + "</svg>\n"
}

/// What the environment asks of a run (the variables of the module doc).
struct Options {
    sizes: String,
    with_http: bool,
    with_breakdown: bool,
    /// The model's correlation time for the simulated surveys (their noise
    /// and the adjustment both); unset, the diagonal model.
    tau_minutes: Option<f64>,
}

impl Options {
    fn from_env() -> Self {
        let tau_minutes = std::env::var("ISNET_BENCH_TAU_MINUTES").ok().map(|v| {
            let tau: f64 = v
                .parse()
                .unwrap_or_else(|_| panic!("ISNET_BENCH_TAU_MINUTES={v}: not a number"));
            assert!(
                tau.is_finite() && tau > 0.0,
                "ISNET_BENCH_TAU_MINUTES={v}: must be a positive number of minutes"
            );
            tau
        });
        Self {
            sizes: std::env::var("ISNET_BENCH_SIZES")
                .unwrap_or_else(|_| "500,2k,5k,20k,50k".into()),
            with_http: std::env::var("ISNET_BENCH_HTTP").map_or(true, |v| v != "0"),
            with_breakdown: std::env::var("ISNET_BENCH_BREAKDOWN").map_or(true, |v| v != "0"),
            tau_minutes,
        }
    }
}

/// The Python that runs the peers, or why there is none.
fn peer_python() -> Result<std::path::PathBuf, String> {
    if std::env::var("ISNET_BENCH_PEERS").is_ok_and(|v| v == "0") {
        Err("ISNET_BENCH_PEERS=0".to_string())
    } else {
        peers::python()
    }
}

/// The CPU's model name and the number of threads.
fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .unwrap_or_default()
        .lines()
        .find_map(|l| {
            l.strip_prefix("model name")
                .map(|m| m.trim_start_matches([' ', '\t', ':']).to_string())
        })
        .unwrap_or_default();
    format!(
        "{cpu}, {} threads",
        std::thread::available_parallelism().map_or(1, std::num::NonZero::get)
    )
}

/// What the run prints after the main table: the notes, the write path's
/// rows, and the series of the plot and the growth exponents.
struct Report {
    series: Vec<Series>,
    notes: Vec<String>,
    phases: Vec<String>,
}

impl Report {
    fn new() -> Self {
        Self {
            series: vec![
                ("dense engine", "#d62728", Vec::new()),
                ("blocked engine", "#1f77b4", Vec::new()),
                ("POST over HTTP (auto)", "#2ca02c", Vec::new()),
                ("sparse batch, solution only", "#ff7f0e", Vec::new()),
                ("blocked batch, all cofactors", "#9467bd", Vec::new()),
                ("dense batch, all cofactors", "#8c564b", Vec::new()),
                ("SciPy SuperLU factor + solve", "#17becf", Vec::new()),
                ("GTSAM iSAM2 update", "#e377c2", Vec::new()),
            ],
            notes: Vec::new(),
            phases: Vec::new(),
        }
    }

    /// Adds one survey's points to the series.
    fn record(&mut self, run: &EngineRun, h: Option<&Http>, peer: &PeerTimes) {
        let series = &mut self.series;
        let uf = run.u as f64;
        if let Some(s) = peer.superlu {
            series[6].2.push((uf, s));
        }
        if let Some(i) = peer.isam2 {
            series[7].2.push((uf, i));
        }
        if let Some(t) = &run.dense_times {
            series[0].2.push((uf, last10_median(t)));
        }
        series[1].2.push((uf, last10_median(&run.blocked_times)));
        if let Some(h) = h {
            series[2].2.push((uf, h.post_last10));
        }
        series[3].2.push((uf, run.sparse));
        series[4].2.push((uf, run.blocked_batch));
        if let Some(d) = run.dense_batch {
            series[5].2.push((uf, d));
        }
    }

    /// The notes, the write path's table, the growth exponents and the plot.
    fn print(&self, machine: &str) {
        for note in &self.notes {
            println!("{note}");
        }
        if !self.phases.is_empty() {
            println!(
                "\nWhere a write's time goes (in-process write path, median of the last 10 traverses, ms):\n"
            );
            println!(
                "| u | clone + drop | add_traverse | of which engine | engine: update | engine: relinearization (mean steps) | of which largest station sigma and quality summary (testing all) | journal append | write path total |"
            );
            println!("|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
            for row in &self.phases {
                println!("{row}");
            }
        }
        for (label, _, points) in &self.series {
            if points.len() > 1 {
                println!("growth exponent of {label}: {:.2}", exponent(points));
            }
        }
        if let Ok(path) = std::env::var("ISNET_BENCH_PLOT") {
            std::fs::write(&path, plot(&self.series, machine)).unwrap();
            println!("plot written to {path}");
        }
    }
}

/// The main table's header.
fn print_table_header() {
    println!(
        "| survey | u | u_J | runs | dense ingest p50 / p99 / last-10 (ms) | rank-k kernel (ms) | dense / kernel | blocked ingest p50 / p99 / last-10 (ms) | dense batch (ms) | blocked batch (ms) | sparse batch, solution only (ms) | HTTP POST p50 / p99 / last-10 (ms) | read p99 (ms, n) | peak RSS (MiB) | SuperLU factor + solve (ms) | iSAM2 update last-10, GTSAM defaults (ms) | POST / SuperLU | POST / iSAM2 |"
    );
    println!(
        "|---|---:|---:|---:|---|---:|---:|---|---:|---:|---:|---|---|---:|---:|---:|---:|---:|"
    );
}

/// The items of a batch adjustment of `net`: its constraints, then the
/// traverses.
fn batch_items<'a>(net: &'a Network, traverses: &'a [Traverse]) -> Vec<Observed<'a>> {
    net.controls()
        .values()
        .filter(|c| c.role == ControlRole::Constraint)
        .map(Observed::Constraint)
        .chain(traverses.iter().map(Observed::Traverse))
        .collect()
}

/// The in-process measurements of one survey (ms): each engine's ingest,
/// the rank-k kernel, and the batch re-solves of the final network.
struct EngineRun {
    u: usize,
    u_j: usize,
    /// Rows of the last traverse, the kernel's k.
    k: usize,
    traverses: usize,
    blocked_times: Vec<f64>,
    /// Up to [`DENSE_UP_TO`] parameters.
    dense_times: Option<Vec<f64>>,
    kernel: Option<f64>,
    dense_batch: Option<f64>,
    blocked_batch: f64,
    sparse: f64,
}

/// Runs the engines on `ds`; returns what they took, with the network, its
/// traverses and the converged blocked batch solution (what the peers get).
fn engines(ds: &Dataset) -> (EngineRun, Network, Vec<Traverse>, Solution) {
    let (blocked_times, blocked, traverses, net) = ingest(ds, Engine::Blocked);
    let u = blocked.parameter_count();
    let u_j = blocked.junction_count();
    let k = 2 * traverses.last().map_or(0, |t| t.points.len());
    let dense = (u <= DENSE_UP_TO).then(|| ingest(ds, Engine::Dense));
    let kernel = dense.as_ref().map(|_| kernel_ms(u, k));
    let items = batch_items(&net, &traverses);
    let dense_batch = dense.as_ref().map(|(_, s, _, _)| {
        let start = Instant::now();
        isnet::core::batch::adjust(net.model(), &items, Some(s)).unwrap();
        ms(start)
    });
    let start = Instant::now();
    let (converged, _) =
        isnet::core::batch::adjust_blocked(net.model(), &items, Some(&blocked)).unwrap();
    let blocked_batch = ms(start);
    let sparse: Vec<f64> = (0..3)
        .map(|_| {
            let start = Instant::now();
            isnet::core::batch::sparse_step(net.model(), &items, &blocked).unwrap();
            ms(start)
        })
        .collect();
    let run = EngineRun {
        u,
        u_j,
        k,
        traverses: traverses.len(),
        blocked_times,
        dense_times: dense.map(|(t, ..)| t),
        kernel,
        dense_batch,
        blocked_batch,
        sparse: percentile(&sparse, 0.5),
    };
    drop(items);
    (run, net, traverses, converged)
}

/// One row of the write path's table, from its breakdown at `u`.
fn phase_row(u: usize, b: &Breakdown) -> String {
    // Every column is the median of the last 10 (the fsyncs of a
    // shared disk make means noisy) with its share of the median
    // total; the engine and the summary are parts of
    // `add_traverse`, each measured on its own (on a copy, and
    // again), not subtracted.
    let n = b.clone.len();
    let total: Vec<f64> = (0..n)
        .map(|k| b.clone[k] + b.write[k] + b.journal[k])
        .collect();
    let t = last10_median(&total);
    let cell = |v: &[f64]| {
        let m = last10_median(v);
        format!("{} ({:.0} %)", fmt(Some(m)), 100.0 * m / t)
    };
    let steps = &b.steps[n.saturating_sub(10)..];
    format!(
        "| {u} | {} | {} | {} | {} | {} ({:.1}) | {} ({}) | {} | {} |",
        cell(&b.clone),
        cell(&b.write),
        cell(&b.engine),
        cell(&b.update),
        cell(&b.relinearization),
        steps.iter().sum::<usize>() as f64 / steps.len().max(1) as f64,
        cell(&b.quality),
        fmt(Some(last10_median(&b.quality_full))),
        cell(&b.journal),
        fmt(Some(t)),
    )
}

/// Runs the peers in `py` on the final network; why not, as a note.
fn run_peers(
    py: &std::path::Path,
    u: usize,
    net: &Network,
    traverses: &[Traverse],
    converged: &Solution,
    notes: &mut Vec<String>,
) -> Option<peers::PeerRun> {
    // ISNET_BENCH_PEER_DIR keeps the exported problems, to rerun
    // `benches/peers.py` on them by hand.
    let temp = tempfile::tempdir().unwrap();
    let dir = std::env::var("ISNET_BENCH_PEER_DIR").map_or_else(
        |_| temp.path().to_path_buf(),
        |d| std::path::Path::new(&d).join(format!("u{u}")),
    );
    std::fs::create_dir_all(&dir).unwrap();
    peers::export(&dir, net.model(), &batch_items(net, traverses), converged).unwrap();
    match peers::run(py, &dir, u) {
        Ok(p) => Some(p),
        Err(e) => {
            notes.push(format!("peers at u = {u}: not run ({e})"));
            None
        }
    }
}

/// The peers' times that enter the table (ms): SuperLU's best factor +
/// solve and iSAM2's last-10 update with GTSAM's defaults.
struct PeerTimes {
    superlu: Option<f64>,
    isam2: Option<f64>,
}

/// A survey's row of the main table.
fn print_row(label: &str, run: &EngineRun, h: Option<&Http>, peer: &PeerTimes) {
    let triple = |t: &[f64]| {
        format!(
            "{} / {} / {}",
            fmt(Some(percentile(t, 0.5))),
            fmt(Some(percentile(t, 0.99))),
            fmt(Some(last10_median(t)))
        )
    };
    let k = run.k;
    println!(
        "| {label} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
        run.u,
        run.u_j,
        run.traverses,
        run.dense_times.as_deref().map_or("-".into(), triple),
        run.kernel
            .map_or("-".into(), |kern| format!("{} (k = {k})", fmt(Some(kern)))),
        match (&run.dense_times, run.kernel) {
            (Some(t), Some(kern)) => fmt(Some(last10_median(t) / kern)),
            _ => "-".into(),
        },
        triple(&run.blocked_times),
        fmt(run.dense_batch),
        fmt(Some(run.blocked_batch)),
        fmt(Some(run.sparse)),
        h.map_or("-".into(), |h| format!(
            "{} / {} / {}",
            fmt(Some(h.post_p50)),
            fmt(Some(h.post_p99)),
            fmt(Some(h.post_last10))
        )),
        h.map_or("-".into(), |h| format!(
            "{} ({})",
            fmt(Some(h.read_p99)),
            h.reads
        )),
        h.map_or("-".into(), |h| fmt(Some(h.peak_rss_mib))),
        fmt(peer.superlu),
        fmt(peer.isam2),
        ratio(h, peer.superlu),
        ratio(h, peer.isam2),
    );
}

/// Measures one survey size: engines, HTTP (on all threads, and on one
/// when the peers run in `python`), the write path, the peers; prints its
/// row.
fn measure(size: &str, options: &Options, python: Option<&std::path::Path>, report: &mut Report) {
    let (label, ds) = common::area_survey(size, options.tau_minutes);
    let (run, net, traverses, converged) = engines(&ds);
    let u = run.u;
    let h = options.with_http.then(|| http(&ds, false));
    // The peers use one core; isnet's POST on one as well, for fairness.
    let h1 = (options.with_http && python.is_some()).then(|| http(&ds, true));
    if let Some(h1) = &h1 {
        report.notes.push(format!(
            "server on one thread at u = {u}: POST p50 / p99 / last-10 {} / {} / {} ms, read p99 {} ms",
            fmt(Some(h1.post_p50)),
            fmt(Some(h1.post_p99)),
            fmt(Some(h1.post_last10)),
            fmt(Some(h1.read_p99)),
        ));
    }
    if options.with_breakdown {
        // On rayon's pool, as the server runs a write.
        let b = isnet::service::on_rayon_pool(|| breakdown(&ds));
        report.phases.push(phase_row(u, &b));
    }
    let peer =
        python.and_then(|py| run_peers(py, u, &net, &traverses, &converged, &mut report.notes));
    let times = PeerTimes {
        superlu: peer
            .as_ref()
            .and_then(|p| p.best_superlu())
            .map(|s| s.total_ms),
        isam2: peer
            .as_ref()
            .and_then(|p| p.isam2.first())
            .map(|i| i.last10_ms),
    };
    if let Some(p) = &peer {
        report.notes.push(peer_note(u, p));
        if let Some(h1) = &h1 {
            report.notes.push(format!(
                "one-thread POST at u = {u}: / SuperLU {}, / iSAM2 {}",
                ratio(Some(h1), times.superlu),
                ratio(Some(h1), times.isam2),
            ));
        }
    }
    report.record(&run, h.as_ref(), &times);
    print_row(&label, &run, h.as_ref(), &times);
}

fn main() {
    // As the server does first thing: the engine and the write path are
    // measured with the server's allocator settings.
    // SAFETY: the first thing main does, before any thread exists.
    unsafe { isnet::heap::release_large_blocks() };
    let options = Options::from_env();
    println!(
        "model: {}",
        options
            .tau_minutes
            .map_or("diagonal (no correlation time)".into(), |t| format!(
                "correlated, correlation.tau_minutes = {t}"
            ))
    );
    let python = peer_python();
    if let Err(e) = &python {
        println!("peers: not run ({e})");
    }
    let machine = machine();
    println!("machine: {machine}");
    // Said after the main table, so as not to break it.
    let mut report = Report::new();
    print_table_header();
    for size in options.sizes.split(',') {
        measure(size, &options, python.as_deref().ok(), &mut report);
    }
    report.print(&machine);
}
