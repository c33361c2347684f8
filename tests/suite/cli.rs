//! The `isnet` binary end to end.

use crate::common;

use std::process::Command;

fn isnet() -> Command {
    Command::new(env!("CARGO_BIN_EXE_isnet"))
}

/// Fails the test with the command's standard error unless it succeeded.
fn assert_success(out: &std::process::Output) {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn adjust_prints_the_solution_of_a_fixture() {
    let out = isnet()
        .args(["adjust", "-q", "fixtures/manitoba-like.json"])
        .output()
        .unwrap();
    assert_success(&out);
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
        include_str!("../../fixtures/manitoba-like.json")
    );
    assert_eq!(
        std::fs::read_to_string(&truth).unwrap(),
        include_str!("../../fixtures/manitoba-like.truth.json")
    );
}

/// `--tau-minutes` draws correlated noise and puts the correlated model in
/// the data set, which `isnet adjust` then uses; a tau outside (0, 10000]
/// is bad input. `isnet report --correlation-study` adds its section and
/// figure.
#[test]
fn simulate_and_report_take_the_correlated_model() {
    let dir = tempfile::tempdir().unwrap();
    let (data, truth) = (dir.path().join("d.json"), dir.path().join("t.json"));
    let simulate = |tau: &str| {
        isnet()
            .args([
                "simulate",
                "--ns-routes",
                "2",
                "--ew-routes",
                "2",
                &format!("--tau-minutes={tau}"),
                "--out",
            ])
            .arg(&data)
            .arg("--truth")
            .arg(&truth)
            .output()
            .unwrap()
    };
    for bad in ["0", "-5", "20000"] {
        let out = simulate(bad);
        assert_eq!(out.status.code(), Some(2), "tau {bad}");
        assert!(String::from_utf8_lossy(&out.stderr).contains("tau_minutes"));
    }
    let out = simulate("45");
    assert_success(&out);
    let ds: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&data).unwrap()).unwrap();
    assert_eq!(ds["config"]["model"]["correlation"]["tau_minutes"], 45.0);
    let out = isnet().args(["adjust", "-q"]).arg(&data).output().unwrap();
    assert_success(&out);
    let report = dir.path().join("report");
    let out = isnet()
        .arg("report")
        .arg(&data)
        .arg("--truth")
        .arg(&truth)
        .arg("--out")
        .arg(&report)
        .args(["--correlation-study", "3", "--study-tau-minutes", "10,100"])
        .output()
        .unwrap();
    assert_success(&out);
    let md = std::fs::read_to_string(report.join("report.md")).unwrap();
    assert!(md.contains("## Correlated observations: when to switch the model on"));
    assert!(md.contains("| 100 | correlated |"), "{md}");
    assert!(report.join("correlation.svg").exists());
}

#[test]
fn serve_refuses_a_tolerance_below_the_rounding_floor() {
    // 0.0001 mm: the stopping rule's target (5 % of it, 5e-9 m) is at the
    // rounding floor of a step, so every relinearization would end in a
    // batch re-solve. The server must not start; nothing is listened on.
    let dir = tempfile::tempdir().unwrap();
    for value in ["0.0001", "0", "-1", "NaN"] {
        let out = isnet()
            .args(["serve", "--listen", "127.0.0.1:0", "--data"])
            .arg(dir.path())
            .arg(format!("--relinearization-tolerance-mm={value}"))
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{value}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("at least 0.001"), "{value}: {err}");
    }
}

#[test]
fn serve_prints_its_url_and_stops_cleanly_on_sigterm() {
    let dir = tempfile::tempdir().unwrap();
    let (mut child, url) = common::start_binary(dir.path());
    let agent = common::agent();
    let mut resp = agent.get(&format!("{url}/v1/networks")).call().unwrap();
    assert_eq!(resp.status().as_u16(), 200);
    assert_eq!(resp.body_mut().read_to_string().unwrap(), "[]");
    sigterm(&child);
    assert_stops_cleanly(&mut child);
}

/// Sends SIGTERM to a started server, with `kill` as a supervisor would.
fn sigterm(child: &common::Server) {
    let status = Command::new("kill")
        .arg("-TERM")
        .arg(child.id().to_string())
        .status()
        .unwrap();
    assert!(status.success());
}

/// Waits for a server sent SIGTERM to exit with success: the drain timeout
/// is 10 s, and with nothing in flight it stops at once.
fn assert_stops_cleanly(child: &mut common::Server) {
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

/// SIGTERM the moment the URL is printed drains too: the handler is
/// installed before the URL (it used to be installed when the server's
/// future first ran, and 2 of 9 fresh-clone runs of the test above were
/// killed by the signal's default action; this one failed 3 of 4 runs on
/// that code). Five servers, each signalled as soon as its URL line is
/// read.
#[test]
fn sigterm_right_after_the_url_still_stops_cleanly() {
    for _ in 0..5 {
        let dir = tempfile::tempdir().unwrap();
        let (mut child, _url) = common::start_binary(dir.path());
        sigterm(&child);
        assert_stops_cleanly(&mut child);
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
        assert_success(&out);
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

/// A data set's traverses as a survey CSV, written with `format!` (shortest
/// round-trip doubles), with the direction and origin on the first row of
/// each traverse only, as a crew would fill them in.
fn survey_csv(ds: &isnet::offline::dataset::Dataset) -> String {
    let word = |v: serde_json::Value| v.as_str().unwrap_or_default().to_string();
    let mut out = String::from("traverse,direction,origin,station,time,lat,lon\n");
    for t in &ds.traverses {
        for (k, p) in t.points.iter().enumerate() {
            let (d, o) = if k == 0 {
                (
                    t.direction.map(|d| word(serde_json::to_value(d).unwrap())),
                    t.origin.map(|o| word(serde_json::to_value(o).unwrap())),
                )
            } else {
                (None, None)
            };
            out.push_str(&format!(
                "{},{},{},{},{},{},{}\n",
                t.id,
                d.unwrap_or_default(),
                o.unwrap_or_default(),
                p.station,
                p.time,
                p.lat,
                p.lon
            ));
        }
    }
    out
}

#[test]
fn post_takes_a_whole_survey_as_csv() {
    let text = std::fs::read_to_string("fixtures/small.json").unwrap();
    let ds = isnet::offline::dataset::Dataset::from_json(&text).unwrap();
    let (dir_json, dir_csv) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let (json_server, json_url) = common::start_binary(dir_json.path());
    let (csv_server, csv_url) = common::start_binary(dir_csv.path());
    let _servers = (json_server, csv_server);
    let post = |args: &[&str], url: &str| {
        isnet()
            .arg("post")
            .args(args)
            .args(["--url", url, "-q"])
            .output()
            .unwrap()
    };
    let out = post(&["fixtures/small.json"], &json_url);
    assert_success(&out);
    // The CSV server gets the network and control from a data set without
    // traverses, then the traverses from the survey CSV.
    let mut bare = ds.clone();
    bare.traverses.clear();
    let bare_path = dir_csv.path().join("bare.json");
    std::fs::write(&bare_path, serde_json::to_string(&bare).unwrap()).unwrap();
    let out = post(&[bare_path.to_str().unwrap()], &csv_url);
    assert_success(&out);
    let survey = dir_csv.path().join("survey.csv");
    std::fs::write(&survey, survey_csv(&ds)).unwrap();
    let survey = survey.to_str().unwrap();
    let out = post(&[survey, "--network", &ds.network], &csv_url);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains("3 traverses posted, 0 already there"),
        "{stderr}"
    );
    let agent = common::agent();
    let read = |url: &str, path: &str| {
        agent
            .get(format!("{url}/v1/networks/{}{path}", ds.network))
            .call()
            .unwrap()
            .body_mut()
            .read_to_string()
            .unwrap()
    };
    // Bit for bit: the text of the stations and of each traverse.
    assert_eq!(read(&json_url, "/stations"), read(&csv_url, "/stations"));
    for t in &ds.traverses {
        let path = format!("/traverses/{}", t.id);
        assert_eq!(read(&json_url, &path), read(&csv_url, &path));
    }
    // A re-run skips what the server has.
    let out = post(&[survey, "--network", &ds.network], &csv_url);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("0 traverses posted, 3 already there"),
        "{stderr}"
    );

    // Without --network the file's name is the network, created with the
    // paper's model.
    let fresh = dir_csv.path().join("fresh.csv");
    std::fs::write(&fresh, survey_csv(&ds)).unwrap();
    let out = post(&[fresh.to_str().unwrap()], &csv_url);
    assert_success(&out);
    let fresh_quality: serde_json::Value = serde_json::from_str(
        &agent
            .get(format!("{csv_url}/v1/networks/fresh/quality"))
            .call()
            .unwrap()
            .body_mut()
            .read_to_string()
            .unwrap(),
    )
    .unwrap();
    assert_eq!(fresh_quality["traverses"], 3);

    // A survey that does not read names its line and column, and posts
    // nothing.
    let broken = dir_csv.path().join("broken.csv");
    let text = survey_csv(&ds).replacen(",49", ",4 9", 1);
    let line = 1 + text.lines().position(|l| l.contains(",4 9")).unwrap();
    std::fs::write(&broken, &text).unwrap();
    let out = post(&[broken.to_str().unwrap()], &csv_url);
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains(&format!("line {line}, column 6 (`lat`)")),
        "{stderr}"
    );
    let networks = agent
        .get(format!("{csv_url}/v1/networks"))
        .call()
        .unwrap()
        .body_mut()
        .read_to_string()
        .unwrap();
    assert!(!networks.contains("\"broken\""), "{networks}");

    // A point the server rejects is reported with its line in the file.
    let backwards = dir_csv.path().join("backwards.csv");
    let mut lines: Vec<String> = survey_csv(&ds).lines().map(String::from).collect();
    let mut fields: Vec<String> = lines[2].split(',').map(String::from).collect();
    fields[4] = "1970-01-01T00:00:00Z".into();
    lines[2] = fields.join(",");
    std::fs::write(&backwards, lines.join("\n") + "\n").unwrap();
    let out = post(&[backwards.to_str().unwrap()], &csv_url);
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("invalid_traverse") && stderr.contains("(CSV line 3)"),
        "{stderr}"
    );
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
    assert_success(&out);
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
