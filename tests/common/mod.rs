//! Shared helpers of the integration tests (and of the benchmark, which
//! includes this file): comparisons of two solutions of the same network by
//! name with the tolerances of DESIGN.md section 5, a network built in a
//! given order, and the real server started on a free port.

#![allow(dead_code)]

use isnet::dataset::Dataset;
use isnet::geodesy::metres_per_arcsec;
use isnet::model::ControlRole;
use isnet::network::Network;
use isnet::params::ParamKey;
use isnet::solution::{Engine, Solution};

/// Largest differences between two solutions of one network.
#[derive(Debug, Default)]
pub struct Agreement {
    /// Largest horizontal coordinate difference, metres.
    pub max_coord_m: f64,
    /// Largest coordinate difference over its sigma.
    pub max_coord_sigma: f64,
    /// Largest relative difference of a station sigma.
    pub max_sigma_rel: f64,
    /// Largest difference of a system parameter over its sigma.
    pub max_system_sigma: f64,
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
            out.max_coord_m = out.max_coord_m.max(d * scale);
            out.max_coord_sigma = out.max_coord_sigma.max(d / b.sigma(j + k));
            let rel = (a.sigma(i + k) - b.sigma(j + k)).abs() / b.sigma(j + k);
            out.max_sigma_rel = out.max_sigma_rel.max(rel);
        }
    }
    for k in 0..b.parameter_count() {
        if let ParamKey::System(..) = b.params().key(k) {
            let i = a.params().index(b.params().key(k)).unwrap();
            let d = (a.value(i) - b.value(k)).abs() / b.sigma(k);
            out.max_system_sigma = out.max_system_sigma.max(d);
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
        g.max_coord_m < 1e-3,
        "{what}: coordinates differ by {:.3e} m",
        g.max_coord_m
    );
    assert!(
        g.max_coord_sigma < 1e-3,
        "{what}: coordinates differ by {:.3e} sigma",
        g.max_coord_sigma
    );
    assert!(
        g.max_sigma_rel < 1e-3,
        "{what}: sigmas differ by {:.3e} relative",
        g.max_sigma_rel
    );
    assert_eq!(seq.dof(), batch.dof(), "{what}: dof");
    if let (Some(s), Some(b)) = (seq.sigma0_squared(), batch.sigma0_squared()) {
        assert!(
            (s - b).abs() <= 1e-3 * b,
            "{what}: sigma0^2 {s} against {b}"
        );
    }
}

/// Asserts agreement after a re-solve: both are converged batch solutions of
/// the same data from different starting points, so coordinates agree to
/// 0.01 mm (DESIGN.md), far above the 1e-9" convergence threshold.
pub fn assert_resolved_matches_batch(solved: &Solution, batch: &Solution, what: &str) {
    let g = agreement(solved, batch);
    assert!(
        g.max_coord_m < 1e-5,
        "{what}: coordinates differ by {:.3e} m",
        g.max_coord_m
    );
    assert!(
        g.max_sigma_rel < 1e-9,
        "{what}: sigmas differ by {:.3e} relative",
        g.max_sigma_rel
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

/// Starts the real `isnet serve` binary on `dir` at a free loopback port and
/// returns the child and the URL it printed.
pub fn start_binary(dir: &std::path::Path) -> (std::process::Child, String) {
    start_binary_with(dir, &[])
}

/// [`start_binary`] with more `serve` settings.
pub fn start_binary_with(
    dir: &std::path::Path,
    settings: &[&str],
) -> (std::process::Child, String) {
    start_serve_with(
        std::process::Command::new(env!("CARGO_BIN_EXE_isnet")),
        dir,
        settings,
    )
}

/// Runs `command` (the binary, or a wrapper that ends with it) with
/// `serve --listen 127.0.0.1:0 --data dir` and waits for the URL it prints.
pub fn start_serve(
    command: std::process::Command,
    dir: &std::path::Path,
) -> (std::process::Child, String) {
    start_serve_with(command, dir, &[])
}

/// [`start_serve`] with more `serve` settings after the data directory.
pub fn start_serve_with(
    mut command: std::process::Command,
    dir: &std::path::Path,
    settings: &[&str],
) -> (std::process::Child, String) {
    use std::io::{BufRead, BufReader};
    let mut child = command
        .args(["serve", "--listen", "127.0.0.1:0", "--data"])
        .arg(dir)
        .args(settings)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let url = line
        .trim()
        .strip_prefix("isnet listening on ")
        .expect("the URL line")
        .to_string();
    (child, url)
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

/// A child process that is killed and reaped when this is dropped, so that
/// a test that ends or panics leaves no server running.
pub struct KillOnDrop(pub std::process::Child);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}
