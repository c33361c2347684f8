//! Bad input gets a 4xx with API.md's error JSON, and changes nothing.

use crate::common::TestApp;
use isnet::http::Settings;
use serde_json::json;

fn traverse_with(points: &serde_json::Value) -> String {
    json!({"id": "BAD", "points": points}).to_string()
}

fn two_points(a: &serde_json::Value, b: &serde_json::Value) -> String {
    traverse_with(&json!([a, b]))
}

fn point(station: &str, time: &str, lat: f64, lon: f64) -> serde_json::Value {
    json!({"station": station, "time": time, "lat": lat, "lon": lon})
}

/// A write the service must refuse: method, path, body, the status and the
/// error code it answers (an empty code: any code, only the status is fixed).
type BadWrite = (&'static str, String, String, u16, &'static str);

#[test]
fn bad_requests_are_4xx_in_the_error_shape_and_change_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let (app, good) = one_traverse_network(dir.path());
    let before = app.get("/v1/networks/t/quality").body;

    for case in bad_writes(&good) {
        assert_refused(&app, &case);
    }
    for (path, status, code) in bad_reads() {
        let a = app.get(&path);
        assert_eq!((a.status, a.code()), (status, code), "{path}: {a:?}");
    }
    for path in [
        "/v1/networks/t/traverses/ZZ",
        "/v1/networks/t/control/ZZ",
        "/v1/networks/nope/traverses/T1",
    ] {
        let a = app.delete(path);
        assert_eq!(a.status, 404, "{path}: {a:?}");
    }
    let a = app.send_raw("POST", "/v1/networks/t/quality", b"{}");
    assert_eq!((a.status, a.code()), (405, "method_not_allowed"));

    // Nothing changed.
    assert_eq!(app.get("/v1/networks/t/quality").body, before);
    assert_eq!(app.get("/v1/networks/t/control").body, json!([]));
    assert_eq!(app.get("/v1/networks").body.as_array().unwrap().len(), 1);
}

/// A service with small limits (64 KiB bodies, 500 points) and network `t`
/// holding one good traverse, which is returned.
fn one_traverse_network(data: &std::path::Path) -> (TestApp, serde_json::Value) {
    let settings = Settings {
        body_bytes: 64 << 10,
        max_points: 500,
        ..Settings::default()
    };
    let app = TestApp::start_on(data, settings);
    assert_eq!(app.put("/v1/networks/t", &json!({})).status, 201);
    let good = json!({"id": "T1", "points": [
        point("A", "1980-06-10T14:00:00Z", 49.0, -98.0),
        point("B", "1980-06-10T14:30:00Z", 49.2, -98.0),
        point("C", "1980-06-10T15:00:00Z", 49.4, -98.0)]});
    assert_eq!(app.post("/v1/networks/t/traverses", &good).status, 201);
    (app, good)
}

/// Every refused write, each with the status and code it must get; `good`
/// is a valid traverse, posted to a network that does not exist.
fn bad_writes(good: &serde_json::Value) -> Vec<BadWrite> {
    let t0 = "1980-06-10T14:00:00Z";
    let t1 = "1980-06-10T14:10:00Z";
    let long_id = "S".repeat(65);
    let many: Vec<_> = (0..501)
        .map(|k| {
            point(
                &format!("P{k}"),
                &format!("1980-06-10T{:02}:{:02}:00Z", 10 + k / 60, k % 60),
                49.0 + f64::from(k) * 1e-3,
                -98.0,
            )
        })
        .collect();
    let huge = format!(
        r#"{{"id": "H", "points": [], "pad": "{}"}}"#,
        "x".repeat(100 << 10)
    );
    let traverses = "/v1/networks/t/traverses";
    vec![
        ("POST", traverses.into(), r#"{"id": "X", "points": ["#.into(), 400, "malformed_json"),
        ("POST", traverses.into(), r#"{"id": 5, "points": []}"#.into(), 400, "invalid_body"),
        ("POST", traverses.into(), r#"{"id": "X", "points": [], "colour": "red"}"#.into(), 400, "invalid_body"),
        ("POST", traverses.into(), r#"{"id": "X", "points": [{"station": "A", "time": "1980-06-10T14:00:00Z", "lat": NaN, "lon": 1}]}"#.into(), 400, "malformed_json"),
        ("POST", traverses.into(), r#"{"id": "X", "points": [{"station": "A", "time": "1980-06-10T14:00:00Z", "lat": 1e400, "lon": 1}]}"#.into(), 400, ""),
        ("POST", traverses.into(), two_points(&point("A", t0, 95.0, -98.0), &point("B", t1, 49.1, -98.0)), 422, "invalid_traverse"),
        ("POST", traverses.into(), two_points(&point("A", t0, 49.0, -198.0), &point("B", t1, 49.1, -98.0)), 422, "invalid_traverse"),
        ("POST", traverses.into(), traverse_with(&json!([point("A", t0, 49.0, -98.0)])), 422, "invalid_traverse"),
        ("POST", traverses.into(), two_points(&point("A", t1, 49.0, -98.0), &point("B", t0, 49.1, -98.0)), 422, "invalid_traverse"),
        ("POST", traverses.into(), two_points(&point("A", t0, 49.0, -98.0), &point("B", t0, 49.1, -98.0)), 422, "invalid_traverse"),
        ("POST", traverses.into(), two_points(&point("A", "10 June 1980", 49.0, -98.0), &point("B", t1, 49.1, -98.0)), 422, "invalid_traverse"),
        ("POST", traverses.into(), two_points(&point("", t0, 49.0, -98.0), &point("B", t1, 49.1, -98.0)), 422, "invalid_traverse"),
        ("POST", traverses.into(), two_points(&point(&long_id, t0, 49.0, -98.0), &point("B", t1, 49.1, -98.0)), 422, "invalid_traverse"),
        ("POST", traverses.into(), json!({"id": "X", "direction": "NE", "points": []}).to_string(), 400, "invalid_body"),
        ("POST", traverses.into(), json!({"id": "X", "origin": "moon", "points": []}).to_string(), 400, "invalid_body"),
        ("POST", traverses.into(), traverse_with(&json!(many)), 413, "too_many_points"),
        ("POST", traverses.into(), huge, 413, "payload_too_large"),
        ("POST", "/v1/networks/nope/traverses".into(), good.to_string(), 404, "network_not_found"),
        ("PUT", "/v1/networks/t/control/A".into(), r#"{"lat": 49.0, "lon": -98.0, "sigma_arcsec": -0.01, "role": "constraint"}"#.into(), 422, "invalid_control"),
        // Sigmas outside the documented 1e-6 to 1e4 arcsec: sigma^2 (1e600)
        // or sigma^-2 would leave f64, and the station's sigmas read null
        // (schemathesis found the first).
        ("PUT", "/v1/networks/t/control/A".into(), r#"{"lat": 49.0, "lon": -98.0, "sigma_lat_arcsec": 1e300, "role": "constraint"}"#.into(), 422, "invalid_control"),
        ("PUT", "/v1/networks/t/control/A".into(), r#"{"lat": 49.0, "lon": -98.0, "sigma_arcsec": 1e-300, "role": "constraint"}"#.into(), 422, "invalid_control"),
        ("PUT", "/v1/networks/t/control/A".into(), r#"{"lat": 49.0, "lon": -98.0, "sigma_lon_arcsec": 10000.5, "role": "check"}"#.into(), 422, "invalid_control"),
        ("PUT", "/v1/networks/t/control/A".into(), r#"{"lat": 49.0, "lon": -98.0, "role": "fixed"}"#.into(), 400, "invalid_body"),
        ("PUT", "/v1/networks/t/control/A".into(), r#"{"lat": 49.0, "role": "check"}"#.into(), 400, "invalid_body"),
        ("PUT", "/v1/networks/t/control/A".into(), r#"{"lat": 490.0, "lon": -98.0, "role": "check"}"#.into(), 422, "invalid_control"),
        ("PUT", "/v1/networks/t/control/a%20b".into(), r#"{"lat": 49.0, "lon": -98.0, "role": "check"}"#.into(), 422, "invalid_id"),
        ("PUT", "/v1/networks/t".into(), r#"{"model": {"drift_arcsec_per_hour": {"along": -1}}}"#.into(), 422, "invalid_model"),
        ("PUT", "/v1/networks/t".into(), r#"{"model": {"schuler_period": 84}}"#.into(), 400, "invalid_body"),
        ("PUT", "/v1/networks/t".into(), r#"{"model": {"schuler_period_minutes": 80}}"#.into(), 409, "model_conflict"),
        ("PUT", "/v1/networks/x%2Fy".into(), "{}".into(), 422, "invalid_id"),
        // The correlated model (DESIGN.md section 8): tau must be a positive
        // number of minutes up to 10,000; a network's model stays as made.
        ("PUT", "/v1/networks/c".into(), r#"{"model": {"correlation": {"tau_minutes": 0}}}"#.into(), 422, "invalid_model"),
        ("PUT", "/v1/networks/c".into(), r#"{"model": {"correlation": {"tau_minutes": -30}}}"#.into(), 422, "invalid_model"),
        ("PUT", "/v1/networks/c".into(), r#"{"model": {"correlation": {"tau_minutes": 10000.5}}}"#.into(), 422, "invalid_model"),
        ("PUT", "/v1/networks/c".into(), r#"{"model": {"correlation": {"tau_minutes": NaN}}}"#.into(), 400, "malformed_json"),
        ("PUT", "/v1/networks/c".into(), r#"{"model": {"correlation": {"tau_minutes": "30"}}}"#.into(), 400, "invalid_body"),
        ("PUT", "/v1/networks/c".into(), r#"{"model": {"correlation": {"tau": 30}}}"#.into(), 400, "invalid_body"),
        ("PUT", "/v1/networks/t".into(), r#"{"model": {"correlation": {"tau_minutes": 30}}}"#.into(), 409, "model_conflict"),
    ]
}

/// Sends one refused write and checks its status, its code and the error
/// shape of API.md.
fn assert_refused(app: &TestApp, (method, path, body, status, code): &BadWrite) {
    let a = app.send_raw(method, path, body.as_bytes());
    assert_eq!(
        a.status,
        *status,
        "{method} {path} {}: {a:?}",
        &body[..body.len().min(120)]
    );
    if !code.is_empty() {
        assert_eq!(a.code(), *code, "{method} {path}: {a:?}");
    }
    assert!(
        a.body["error"]["message"]
            .as_str()
            .is_some_and(|m| !m.is_empty()),
        "{a:?}"
    );
    assert!(a.body["error"]["details"].is_object(), "{a:?}");
}

/// Reads of what does not exist, each with the status and code it must get.
fn bad_reads() -> Vec<(String, u16, &'static str)> {
    vec![
        ("/v1/networks/nope".into(), 404, "network_not_found"),
        ("/v1/networks/nope/quality".into(), 404, "network_not_found"),
        (
            "/v1/networks/t/stations/ZZ".into(),
            404,
            "station_not_found",
        ),
        (
            "/v1/networks/t/traverses/ZZ".into(),
            404,
            "traverse_not_found",
        ),
        ("/v1/networks/t/control/ZZ".into(), 404, "control_not_found"),
        ("/v1/networks/t/covariance".into(), 400, "missing_params"),
        (
            "/v1/networks/t/covariance?params=station/ZZ/lat".into(),
            404,
            "parameter_not_found",
        ),
        (
            "/v1/networks/t/covariance?params=station/A/height".into(),
            400,
            "bad_parameter_name",
        ),
        ("/v1/nothing".into(), 404, "route_not_found"),
    ]
}
