//! The one harness of the integration tests (`tests/suite`) and of the
//! benchmark, which includes this file: comparisons of two solutions of the
//! same network by name with the tolerances of DESIGN.md section 5, a
//! network built in a given order, and the server two ways: [`TestApp`], the
//! app in this process on a free port with a small typed client, and
//! [`Server`], the real `isnet serve` binary as a child process. Neither
//! outlives its test: both stop when dropped, also when the test panics.

#![allow(dead_code)]

use isnet::analysis::bounds::Bounds;
use isnet::analysis::views;
use isnet::core::geodesy::metres_per_arcsec;
use isnet::core::params::ParamKey;
use isnet::core::solution::{Engine, Solution};
use isnet::core::survey::ControlRole;
use isnet::http::Settings;
use isnet::network::Network;
use isnet::offline::dataset::Dataset;
use isnet::offline::simulate::{SurveyPlan, simulate};
use serde_json::Value;
use std::net::SocketAddr;
use std::path::Path;

/// Largest differences between two solutions of one network.
#[derive(Debug, Default)]
pub struct Agreement {
    /// Largest horizontal coordinate difference, metres.
    pub coord_m: f64,
    /// Largest coordinate difference over its sigma.
    pub coord_sigma: f64,
    /// Largest relative difference of a station sigma.
    pub sigma_rel: f64,
    /// Largest difference of a system parameter over its sigma.
    pub system_sigma: f64,
}

/// Compares `a` against the reference `b`, matching parameters by name.
pub fn agreement(a: &Solution, b: &Solution) -> Agreement {
    assert_eq!(a.parameter_count(), b.parameter_count(), "same parameters");
    let mut out = Agreement::default();
    for id in b.params().stations() {
        let i = a.params().station(id).expect("station in both");
        let j = b.params().station(id).unwrap();
        let (north, east) = metres_per_arcsec(b.value(j) / 3600.0);
        for (k, scale) in [(0, north), (1, east)] {
            let d = (a.value(i + k) - b.value(j + k)).abs();
            out.coord_m = out.coord_m.max(d * scale);
            out.coord_sigma = out.coord_sigma.max(d / b.sigma(j + k));
            let rel = (a.sigma(i + k) - b.sigma(j + k)).abs() / b.sigma(j + k);
            out.sigma_rel = out.sigma_rel.max(rel);
        }
    }
    for k in 0..b.parameter_count() {
        if let ParamKey::System(..) = b.params().key(k) {
            let i = a.params().index(b.params().key(k)).unwrap();
            let d = (a.value(i) - b.value(k)).abs() / b.sigma(k);
            out.system_sigma = out.system_sigma.max(d);
        }
    }
    out
}

/// Asserts the agreement of a sequential solution with the converged batch
/// solution that DESIGN.md section 5 promises after every accepted change:
/// coordinates within 1 mm and 0.1 % of their sigma, sigmas within 0.1 %,
/// dof exactly, sigma0^2 within 0.1 %.
pub fn assert_sequential_matches_batch(seq: &Solution, batch: &Solution, what: &str) {
    let g = agreement(seq, batch);
    assert!(
        g.coord_m < 1e-3,
        "{what}: coordinates differ by {:.3e} m",
        g.coord_m
    );
    assert!(
        g.coord_sigma < 1e-3,
        "{what}: coordinates differ by {:.3e} sigma",
        g.coord_sigma
    );
    assert!(
        g.sigma_rel < 1e-3,
        "{what}: sigmas differ by {:.3e} relative",
        g.sigma_rel
    );
    assert_eq!(seq.dof(), batch.dof(), "{what}: dof");
    if let (Some(s), Some(b)) = (seq.sigma0_squared(), batch.sigma0_squared()) {
        assert!(
            (s - b).abs() <= 1e-3 * b,
            "{what}: sigma0^2 {s} against {b}"
        );
    }
}

/// Redundancy below which an observation's test is too weak to compare:
/// `r = 1 - (H P)_ii` is then a difference of numbers near 1 whose error
/// is that of `H = A Q A'` times the condition of the traverse's covariance
/// (correlated rows near r = 1e-6 came out 2.3e-6 against below 1e-6),
/// and DESIGN.md's 1e-6 boundary of "uncontrolled" may fall either side.
pub const WEAKLY_CONTROLLED: f64 = 1e-4;

/// The largest differences of the w-tests and redundancy numbers of every
/// traverse of `live` from those of `solved` (the same network after `POST
/// .../solve`): `(|w - w_batch| / max(1, |w_batch|), |r - r_batch|)` over
/// the observations both control with r of at least [`WEAKLY_CONTROLLED`].
/// Panics if one side controls an observation the other does not, unless
/// its r is below that.
pub fn test_differences(live: &Network, solved: &Network, what: &str) -> TestDifferences {
    let (mut dw, mut dr, mut low) = (0.0f64, 0.0f64, 0);
    for t in live.traverses() {
        let a = isnet::analysis::views::residuals(live, &t.id).unwrap();
        let b = isnet::analysis::views::residuals(solved, &t.id).unwrap();
        for (x, y) in a.iter().zip(&b) {
            for (w1, w2, r1, r2) in [
                (x.w_lat, y.w_lat, x.r_lat, y.r_lat),
                (x.w_lon, y.w_lon, x.r_lon, y.r_lon),
            ] {
                match (r1, r2) {
                    (Some(a), Some(b)) if a.min(b) >= WEAKLY_CONTROLLED => {
                        let (w1, w2) = (w1.expect("w where r is"), w2.expect("w where r is"));
                        dw = dw.max((w1 - w2).abs() / w2.abs().max(1.0));
                        dr = dr.max((a - b).abs());
                        low += usize::from(b < 1e-2);
                    }
                    (Some(_), Some(_)) | (None, None) => {}
                    (Some(r), None) | (None, Some(r)) => assert!(
                        r < WEAKLY_CONTROLLED,
                        "{what}: {} at {} controlled on one side only: r {r1:?} against {r2:?}",
                        t.id,
                        x.station
                    ),
                }
            }
        }
    }
    TestDifferences { w: dw, r: dr, low }
}

/// What [`test_differences`] found.
#[derive(Debug, Clone, Copy)]
pub struct TestDifferences {
    /// Largest |w - w_batch| / max(1, |w_batch|).
    pub w: f64,
    /// Largest |r - r_batch|.
    pub r: f64,
    /// Observations compared whose r after the solve is below 1e-2 (where a
    /// relative error e of `a Q a'` is an error above 100 e in `q_vv`).
    pub low: usize,
}

/// Asserts that the tests of every observation of `live` (w, r; DESIGN.md
/// section 6 and 8) equal those after `POST .../solve` (`solved`). The
/// bounds:
///
/// - r within 2e-3: the cofactors other traverses' rows give an
///   observation are those DESIGN.md section 5 allows to differ by 0.1 % in
///   sigma, 0.2 % in variance, and they enter `r = 1 - a Q a' / sigma^2`
///   with at most that.
/// - w within 0.5 % of max(1, |w|): the same 0.2 % in `q_vv` is 0.1 % in
///   w, and the replacement of the row's own rows in `Q` (the row's with
///   the diagonal model, its component block's with the correlated one) is
///   exact, leaving rounding (measured: 1.0e-3 at worst over 1,300 random
///   surveys with the diagonal model, 9.3e-4 over 1,600 revisions of
///   random correlated surveys; the first-order replacement the correlated
///   model had before left 5.3e-3, and none 2.4e-1).
pub fn assert_tests_match_batch(live: &Network, solved: &Network, what: &str) {
    let TestDifferences { w: dw, r: dr, .. } = test_differences(live, solved, what);
    let w_bound = 5e-3;
    assert!(
        dw <= w_bound,
        "{what}: w differs by {dw:.3e} of max(1, |w|)"
    );
    assert!(dr <= 2e-3, "{what}: r differs by {dr:.3e}");
}

/// Asserts that the quality summary and the largest station sigma found
/// with the bounds of earlier revisions ([`Bounds`]) are those that test
/// everything, bit for bit (their JSON, whose floats round-trip): the
/// bounds decide only what is tested, never what is found.
pub fn assert_bounded_summary_is_full(net: &Network, bounds: &mut Bounds, what: &str) {
    let sigma = bounds.max_station_sigma_m(net);
    let bounded = bounds.quality(net);
    assert_eq!(
        serde_json::to_string(&bounded).unwrap(),
        serde_json::to_string(&views::quality(net)).unwrap(),
        "{what}: the bounded quality summary differs"
    );
    assert_eq!(
        sigma.to_bits(),
        views::max_station_sigma_m(net).to_bits(),
        "{what}: the bounded largest station sigma differs ({sigma})"
    );
}

/// Asserts agreement after a re-solve: both are converged batch solutions of
/// the same data from different starting points, so coordinates agree to
/// 0.01 mm (DESIGN.md), far above the 1e-9" convergence threshold.
pub fn assert_resolved_matches_batch(solved: &Solution, batch: &Solution, what: &str) {
    let g = agreement(solved, batch);
    assert!(
        g.coord_m < 1e-5,
        "{what}: coordinates differ by {:.3e} m",
        g.coord_m
    );
    assert!(
        g.sigma_rel < 1e-9,
        "{what}: sigmas differ by {:.3e} relative",
        g.sigma_rel
    );
    assert_eq!(solved.dof(), batch.dof());
    assert!((solved.vtpv() - batch.vtpv()).abs() <= 1e-9 * batch.vtpv().max(1.0));
}

/// An HTTP client that returns 4xx and 5xx answers instead of failing on
/// them, so that tests can assert on their status and body.
pub fn agent() -> ureq::Agent {
    ureq::Agent::config_builder()
        .http_status_as_error(false)
        .build()
        .into()
}

/// The real `isnet serve` binary running as a child process. It is killed
/// and reaped when dropped, so a test that ends or panics leaves no server
/// behind; it derefs to the [`std::process::Child`] for tests that signal,
/// kill or wait for it themselves (a child already reaped is not killed
/// again: std keeps its status).
pub struct Server(std::process::Child);

impl std::ops::Deref for Server {
    type Target = std::process::Child;

    fn deref(&self) -> &Self::Target {
        &self.0
    }
}

impl std::ops::DerefMut for Server {
    fn deref_mut(&mut self) -> &mut Self::Target {
        &mut self.0
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Starts the real `isnet serve` binary on `dir` at a free loopback port and
/// returns it and the URL it printed.
pub fn start_binary(dir: &std::path::Path) -> (Server, String) {
    start_binary_with(dir, &[])
}

/// Where a started server's stderr goes (see [`start_serve_with`]).
fn server_log() -> std::process::Stdio {
    match std::env::var_os("ISNET_SERVER_LOG") {
        Some(path) => std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_or_else(|_| std::process::Stdio::null(), std::process::Stdio::from),
        None => std::process::Stdio::null(),
    }
}

/// [`start_binary`] with more `serve` settings.
pub fn start_binary_with(dir: &std::path::Path, settings: &[&str]) -> (Server, String) {
    start_serve_with(
        std::process::Command::new(env!("CARGO_BIN_EXE_isnet")),
        dir,
        settings,
    )
}

/// Runs `command` (the binary, or a wrapper that ends with it) with
/// `serve --listen 127.0.0.1:0 --data dir` and waits for the URL it prints.
pub fn start_serve(command: std::process::Command, dir: &std::path::Path) -> (Server, String) {
    start_serve_with(command, dir, &[])
}

/// [`start_serve`] with more `serve` settings after the data directory.
/// The server's log (stderr) goes nowhere, or to the file
/// `ISNET_SERVER_LOG` names (appended), so that a measurement can read the
/// server's own timings (`RUST_LOG=isnet=debug`: "write timed").
pub fn start_serve_with(
    mut command: std::process::Command,
    dir: &std::path::Path,
    settings: &[&str],
) -> (Server, String) {
    use std::io::{BufRead, BufReader};
    let mut server = Server(
        command
            .args(["serve", "--listen", "127.0.0.1:0", "--data"])
            .arg(dir)
            .args(settings)
            .stdout(std::process::Stdio::piped())
            .stderr(server_log())
            .spawn()
            .unwrap(),
    );
    let mut line = String::new();
    BufReader::new(server.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let url = line
        .trim()
        .strip_prefix("isnet listening on ")
        .expect("the URL line")
        .to_string();
    (server, url)
}

/// Builds a network from a simulated survey on `engine`, entering the
/// traverses in the order `order` and putting each constraint either before everything or
/// right after the last traverse that reaches it (`late[k]`).
pub fn build(ds: &Dataset, engine: Engine, order: &[usize], late: &[bool]) -> Network {
    build_checked(ds, engine, order, late, |_, _| {})
}

/// [`build`], calling `after(network, change)` after every accepted change
/// (each control record and each traverse), so that a test can hold the
/// solution to its bounds at every revision, not only at the end.
pub fn build_checked(
    ds: &Dataset,
    engine: Engine,
    order: &[usize],
    late: &[bool],
    mut after: impl FnMut(&Network, &str),
) -> Network {
    let mut net = Network::with_engine(&ds.network, ds.config.model, engine).unwrap();
    // Check records first, so that they cannot influence anything but origins
    // (which the simulator writes out explicitly anyway).
    for c in ds.control.iter().filter(|c| c.role == ControlRole::Check) {
        net.put_control(&c.station, &c.body()).unwrap();
    }
    let constraints: Vec<_> = ds
        .control
        .iter()
        .filter(|c| c.role == ControlRole::Constraint)
        .collect();
    for (k, c) in constraints.iter().enumerate() {
        if !late[k % late.len()] {
            net.put_control(&c.station, &c.body()).unwrap();
            after(&net, &format!("constraint {}", c.station));
        }
    }
    let mut pending: Vec<usize> = (0..constraints.len())
        .filter(|&k| late[k % late.len()])
        .collect();
    for (n, &t) in order.iter().enumerate() {
        net.add_traverse(&ds.traverses[t]).unwrap();
        after(&net, &format!("traverse {}", ds.traverses[t].id));
        // A late constraint goes in once no later traverse reaches its station.
        pending.retain(|&k| {
            let station = &constraints[k].station;
            let reached_later = order[n + 1..]
                .iter()
                .any(|&u| ds.traverses[u].points.iter().any(|p| &p.station == station));
            if reached_later {
                true
            } else {
                net.put_control(station, &constraints[k].body()).unwrap();
                after(&net, &format!("late constraint {station}"));
                false
            }
        });
    }
    net
}

/// The app of `isnet serve` running in this process (on its own thread
/// and runtime) on a free loopback port; stopped when dropped.
pub struct TestApp {
    pub addr: SocketAddr,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
    agent: ureq::Agent,
}

/// An answer: status, headers we care about, JSON body (Null when empty).
#[derive(Debug, Clone)]
pub struct Answer {
    pub status: u16,
    pub etag: Option<String>,
    pub body: Value,
}

impl Answer {
    /// The error code of an error answer.
    pub fn code(&self) -> &str {
        self.body["error"]["code"].as_str().unwrap_or("")
    }
}

/// A raw answer: status, content type, ETag and the body as text.
#[derive(Debug, Clone)]
pub struct TextAnswer {
    pub status: u16,
    pub content_type: Option<String>,
    pub etag: Option<String>,
    pub text: String,
}

/// Whether an outside tool (GDAL, promtool, Prometheus) is on the PATH.
/// Without it the test says it is skipped, unless `ISNET_TOOL_TESTS=require`
/// (set by `.ci/run`, which installs them) makes that a failure.
pub fn tool_available(tool: &str, package: &str) -> bool {
    let found = std::process::Command::new(tool)
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success());
    if !found {
        assert_ne!(
            std::env::var("ISNET_TOOL_TESTS").as_deref(),
            Ok("require"),
            "`{tool}` is missing; .ci/run installs Debian's `{package}`"
        );
        eprintln!("skipped: no `{tool}` here (apt-get install {package}, as .ci/run does)");
    }
    found
}

impl TestApp {
    /// Starts the app on `data` (created if needed).
    pub fn start_on(data: &Path, settings: Settings) -> Self {
        Self::start_with(data, settings, isnet::http::auth::Access::default(), None)
    }

    /// Starts the app with access rules and an optional store size cap.
    pub fn start_with(
        data: &Path,
        settings: Settings,
        access: isnet::http::auth::Access,
        max_store_bytes: Option<u64>,
    ) -> Self {
        let (tx_addr, rx_addr) = std::sync::mpsc::channel();
        let (tx_stop, rx_stop) = tokio::sync::oneshot::channel::<()>();
        let dir = data.to_path_buf();
        let thread = std::thread::spawn(move || {
            let rt = tokio::runtime::Builder::new_multi_thread()
                .worker_threads(2)
                .enable_all()
                .build()
                .unwrap();
            rt.block_on(async move {
                let state =
                    isnet::http::server::open_state_with(&dir, settings, access, max_store_bytes)
                        .expect("store opens");
                let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
                tx_addr.send(listener.local_addr().unwrap()).unwrap();
                isnet::http::server::serve_until(listener, state, async move {
                    let _ = rx_stop.await;
                })
                .await
                .unwrap();
            });
        });
        let addr = rx_addr.recv().expect("server started");
        Self {
            addr,
            stop: Some(tx_stop),
            thread: Some(thread),
            agent: agent(),
        }
    }

    /// Starts the app with default settings.
    pub fn start(data: &Path) -> Self {
        Self::start_on(data, Settings::default())
    }

    /// Stops the server and waits for it.
    pub fn stop(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        if let Some(tx) = self.stop.take() {
            let _ = tx.send(());
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }

    pub fn url(&self, path: &str) -> String {
        format!("http://{}{}", self.addr, path)
    }

    fn answer(resp: Result<ureq::http::Response<ureq::Body>, ureq::Error>) -> Answer {
        let mut resp = resp.expect("request went through");
        let status = resp.status().as_u16();
        let etag = resp
            .headers()
            .get("etag")
            .map(|v| v.to_str().unwrap().to_string());
        let text = resp.body_mut().read_to_string().unwrap_or_default();
        let body = if text.is_empty() {
            Value::Null
        } else {
            serde_json::from_str(&text).expect("JSON answer")
        };
        Answer { status, etag, body }
    }

    pub fn get(&self, path: &str) -> Answer {
        Self::answer(self.agent.get(&self.url(path)).call())
    }

    pub fn get_if_none_match(&self, path: &str, tag: &str) -> Answer {
        Self::answer(
            self.agent
                .get(&self.url(path))
                .header("If-None-Match", tag)
                .call(),
        )
    }

    /// A GET whose body is not JSON, with `If-None-Match` when given.
    pub fn get_text(&self, path: &str, if_none_match: Option<&str>) -> TextAnswer {
        let mut req = self.agent.get(&self.url(path));
        if let Some(tag) = if_none_match {
            req = req.header("If-None-Match", tag);
        }
        let mut resp = req.call().expect("request went through");
        let header = |name: &str| {
            resp.headers()
                .get(name)
                .map(|v| v.to_str().unwrap().to_string())
        };
        let (content_type, etag) = (header("content-type"), header("etag"));
        TextAnswer {
            status: resp.status().as_u16(),
            content_type,
            etag,
            text: resp.body_mut().read_to_string().unwrap_or_default(),
        }
    }

    /// Sends `body` with the given content type (CSV traverses).
    pub fn send_typed(&self, path: &str, content_type: &str, body: &[u8]) -> Answer {
        Self::answer(
            self.agent
                .post(&self.url(path))
                .header("Content-Type", content_type)
                .send(body),
        )
    }

    pub fn put(&self, path: &str, body: &Value) -> Answer {
        Self::answer(self.agent.put(&self.url(path)).send_json(body))
    }

    pub fn post(&self, path: &str, body: &Value) -> Answer {
        Self::answer(self.agent.post(&self.url(path)).send_json(body))
    }

    /// Sends raw bytes (for malformed bodies).
    pub fn send_raw(&self, method: &str, path: &str, body: &[u8]) -> Answer {
        let url = self.url(path);
        let req = match method {
            "PUT" => self.agent.put(&url),
            _ => self.agent.post(&url),
        };
        Self::answer(req.header("Content-Type", "application/json").send(body))
    }

    /// Sends a request with an `Authorization: Bearer` header.
    pub fn with_token(
        &self,
        method: &str,
        path: &str,
        token: &str,
        body: Option<&Value>,
    ) -> Answer {
        let url = self.url(path);
        let auth = format!("Bearer {token}");
        match method {
            "GET" => Self::answer(self.agent.get(&url).header("Authorization", &auth).call()),
            "DELETE" => Self::answer(
                self.agent
                    .delete(&url)
                    .header("Authorization", &auth)
                    .call(),
            ),
            "PUT" => Self::answer(
                self.agent
                    .put(&url)
                    .header("Authorization", &auth)
                    .send_json(body.unwrap_or(&Value::Null)),
            ),
            _ => Self::answer(
                self.agent
                    .post(&url)
                    .header("Authorization", &auth)
                    .send_json(body.unwrap_or(&Value::Null)),
            ),
        }
    }

    pub fn delete(&self, path: &str) -> Answer {
        Self::answer(self.agent.delete(&self.url(path)).call())
    }

    /// Puts a network, its control and its traverses, one request each,
    /// asserting success.
    pub fn load(&self, ds: &isnet::offline::dataset::Dataset) {
        let net = &ds.network;
        let a = self.put(
            &format!("/v1/networks/{net}"),
            &serde_json::json!({"model": ds.config.model}),
        );
        assert!(a.status == 201 || a.status == 200, "{a:?}");
        for c in &ds.control {
            let a = self.put(
                &format!("/v1/networks/{net}/control/{}", c.station),
                &serde_json::to_value(c.body()).unwrap(),
            );
            assert!(a.status == 201 || a.status == 200, "{a:?}");
        }
        for t in &ds.traverses {
            let a = self.post(
                &format!("/v1/networks/{net}/traverses"),
                &serde_json::to_value(t).unwrap(),
            );
            assert_eq!(a.status, 201, "{a:?}");
        }
    }
}

impl Drop for TestApp {
    fn drop(&mut self) {
        self.shutdown();
    }
}

/// The property tests' configuration: `cases` random cases, failing cases
/// kept in the `.proptest-regressions` file beside the test's source (with
/// one test binary, proptest's default would look in one directory for all).
pub fn property_config(cases: u32) -> proptest::test_runner::Config {
    proptest::test_runner::Config {
        cases,
        failure_persistence: Some(Box::new(
            proptest::test_runner::FileFailurePersistence::WithSource("proptest-regressions"),
        )),
        ..proptest::test_runner::Config::default()
    }
}

/// The simulated area survey of a size (`500` to `100k`, about that many
/// parameters) that the benchmark and the measurements run, and its label.
pub fn area_survey(size: &str, tau_minutes: Option<f64>) -> (String, Dataset) {
    let (ns, ew, between) = match size {
        "500" => (8, 6, 1),
        "2k" => (14, 12, 2),
        "5k" => (25, 20, 2),
        "20k" => (50, 40, 2),
        "50k" => (78, 62, 2),
        "100k" => (110, 88, 2),
        other => panic!("unknown size {other}"),
    };
    let mut plan = SurveyPlan {
        ns_routes: ns,
        ew_routes: ew,
        between,
        lat_range: (49.0, 50.0),
        lon_range: (-100.0, -97.0),
        ..SurveyPlan::default()
    };
    plan.model.correlation.tau_minutes = tau_minutes;
    let (ds, _) = simulate(&plan);
    (format!("{size}: {ns} x {ew} routes, {between} between"), ds)
}
