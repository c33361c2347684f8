//! The `isnet` binary end to end.

mod common;

use std::process::Command;

fn isnet() -> Command {
    Command::new(env!("CARGO_BIN_EXE_isnet"))
}

#[test]
fn adjust_prints_the_solution_of_a_fixture() {
    let out = isnet()
        .args(["adjust", "-q", "fixtures/manitoba-like.json"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["stations"].as_array().unwrap().len(), 141);
    assert_eq!(v["traverses"].as_array().unwrap().len(), 24);
    assert_eq!(v["quality"]["dof"], 470);
    assert!(v["checkpoints"]["points"].as_array().unwrap().len() >= 15);
    assert!(v["traverses"][0]["residuals"][1]["w_lat"].is_number());
}

#[test]
fn malformed_data_sets_exit_2_with_a_message() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        ("{not json", "malformed"),
        (
            r#"{"network": "x", "traverses": [{"id": "T", "points": []}]}"#,
            "at least two points",
        ),
        (r#"{"network": "x", "traverses": 3}"#, "malformed"),
    ];
    for (text, needle) in cases {
        let path = dir.path().join("bad.json");
        std::fs::write(&path, text).unwrap();
        let out = isnet().arg("adjust").arg(&path).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "{text}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "{text}: {err}");
        assert!(!err.contains("panicked"));
    }
    let out = isnet()
        .args(["adjust", "/nonexistent.json"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn simulate_reproduces_the_committed_fixture() {
    let dir = tempfile::tempdir().unwrap();
    let (data, truth) = (dir.path().join("d.json"), dir.path().join("t.json"));
    let out = isnet()
        .args(["simulate", "--preset", "manitoba-like", "--out"])
        .arg(&data)
        .arg("--truth")
        .arg(&truth)
        .output()
        .unwrap();
    assert!(out.status.success());
    assert_eq!(
        std::fs::read_to_string(&data).unwrap(),
        include_str!("../fixtures/manitoba-like.json")
    );
    assert_eq!(
        std::fs::read_to_string(&truth).unwrap(),
        include_str!("../fixtures/manitoba-like.truth.json")
    );
}

#[test]
fn serve_prints_its_url_and_stops_cleanly_on_sigterm() {
    let dir = tempfile::tempdir().unwrap();
    let (mut child, url) = common::start_binary(dir.path());
    let agent = common::agent();
    let mut resp = agent.get(&format!("{url}/v1/networks")).call().unwrap();
    assert_eq!(resp.status().as_u16(), 200);
    assert_eq!(resp.body_mut().read_to_string().unwrap(), "[]");
    let status = Command::new("kill")
        .arg("-TERM")
        .arg(child.id().to_string())
        .status()
        .unwrap();
    assert!(status.success());
    // The drain timeout is 10 s; with nothing in flight it stops at once.
    let start = std::time::Instant::now();
    loop {
        if let Some(exit) = child.try_wait().unwrap() {
            assert!(exit.success(), "{exit:?}");
            break;
        }
        assert!(start.elapsed().as_secs() < 15, "server did not stop");
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
}

/// `isnet plan` on the fixture with the runs of docs/planning.md held back:
/// its ranking is the JSON prediction's own numbers, the figure is written,
/// and a plan that reuses a stored id without `--withhold` exits 2.
#[test]
fn plan_ranks_held_back_runs_and_draws_their_ellipses() {
    let dir = tempfile::tempdir().unwrap();
    let svg = dir.path().join("plan.svg");
    let args = [
        "plan",
        "fixtures/manitoba-like.json",
        "docs/planning/held-back.json",
        "--withhold",
    ];
    let out = isnet()
        .args(args)
        .arg("--rank")
        .arg("--svg")
        .arg(&svg)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    let json = isnet().args(args).arg("--json").output().unwrap();
    let plan: serde_json::Value = serde_json::from_slice(&json.stdout).unwrap();
    let before = plan["largest_sigma_m"]["before"].as_f64().unwrap();
    let after = plan["largest_sigma_m"]["after"].as_f64().unwrap();
    assert!(after < before, "{before} -> {after}");
    assert!(
        text.contains(&format!("{before:.3} m before, {after:.3} m after")),
        "{text}"
    );
    // Six runs ranked, each line `k. ID today's new`, today's ascending.
    let ranked: Vec<f64> = text
        .lines()
        .skip_while(|l| !l.starts_with("each planned traverse alone"))
        .skip(2)
        .map(|l| l.split_whitespace().nth(2).unwrap().parse().unwrap())
        .collect();
    assert_eq!(ranked.len(), 6, "{text}");
    assert!(ranked.windows(2).all(|w| w[0] <= w[1]), "{ranked:?}");
    assert!(ranked.iter().all(|&v| v <= before + 1e-9));
    let figure = std::fs::read_to_string(&svg).unwrap();
    assert!(figure.starts_with("<svg") && figure.matches("<ellipse").count() > 100);

    let out = isnet().args(&args[..3]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("duplicate traverse id `NS03-D`"),
        "{out:?}"
    );
}
