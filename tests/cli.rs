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

#[test]
fn adjust_writes_geojson_and_csv_of_the_same_solution() {
    let run = |args: &[&str]| {
        let out = isnet()
            .args(["adjust", "-q", "fixtures/small.json"])
            .args(args)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8(out.stdout).unwrap()
    };
    let json: serde_json::Value = serde_json::from_str(&run(&["--format", "json"])).unwrap();
    let stations = json["stations"].as_array().unwrap();
    let geojson: serde_json::Value =
        serde_json::from_str(&run(&["--format", "geojson", "--ellipses", "standard"])).unwrap();
    assert_eq!(geojson["type"], "FeatureCollection");
    let features = geojson["features"].as_array().unwrap();
    let of_kind = |k: &str| {
        features
            .iter()
            .filter(|f| f["properties"]["kind"] == k)
            .collect::<Vec<_>>()
    };
    assert_eq!(of_kind("station").len(), stations.len());
    assert_eq!(of_kind("ellipse").len(), stations.len());
    assert_eq!(
        of_kind("traverse").len(),
        json["traverses"].as_array().unwrap().len()
    );
    let csv = run(&["--format", "csv"]);
    let mut reader = csv::Reader::from_reader(csv.as_bytes());
    let rows: Vec<csv::StringRecord> = reader.records().map(Result::unwrap).collect();
    assert_eq!(rows.len(), stations.len());
    for ((row, s), point) in rows.iter().zip(stations).zip(of_kind("station")) {
        // The same doubles in all three outputs (each written shortest
        // round-trip), and longitude first in GeoJSON.
        assert_eq!(&row[0], s["station"].as_str().unwrap());
        assert_eq!(row[1].parse::<f64>().unwrap(), s["lat"].as_f64().unwrap());
        assert_eq!(row[2].parse::<f64>().unwrap(), s["lon"].as_f64().unwrap());
        assert_eq!(point["geometry"]["coordinates"][0], s["lon"]);
        assert_eq!(point["geometry"]["coordinates"][1], s["lat"]);
    }
    let out = isnet()
        .args(["adjust", "-q", "fixtures/small.json", "--format", "csv"])
        .args(["--ellipses", "95"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
}
