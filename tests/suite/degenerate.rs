//! Degenerate input is a typed error with a message, never a panic or a NaN,
//! and a failed change leaves the network as it was.

use isnet::analysis::views;
use isnet::core::error::AdjustmentError;
use isnet::core::{
    model::ModelConfig,
    survey::{ControlInput, ControlRole, TraverseInput},
};
use isnet::network::Network;
use isnet::offline::dataset::{Dataset, DatasetError};

fn traverse(json: &str) -> TraverseInput {
    serde_json::from_str(json).unwrap()
}

const GOOD: &str = r#"{"id": "T1", "points": [
  {"station": "A", "time": "1980-06-10T14:00:00Z", "lat": 49.0, "lon": -98.0},
  {"station": "B", "time": "1980-06-10T14:30:00Z", "lat": 49.2, "lon": -98.0}]}"#;

fn is_invalid_traverse(e: &AdjustmentError, needle: &str) -> bool {
    matches!(e, AdjustmentError::InvalidTraverse { .. }) && e.to_string().contains(needle)
}

#[test]
fn bad_traverses_are_typed_errors() {
    let mut net = Network::new("n", ModelConfig::default()).unwrap();
    let cases = [
        (
            r#"{"id": "T", "points": [{"station": "A", "time": "1980-06-10T14:00:00Z", "lat": 49.0, "lon": -98.0}]}"#,
            "at least two points",
        ),
        (
            r#"{"id": "T", "points": [
            {"station": "A", "time": "1980-06-10T14:00:00Z", "lat": 49.0, "lon": -98.0},
            {"station": "B", "time": "1980-06-10T14:00:00Z", "lat": 49.1, "lon": -98.0}]}"#,
            "does not come after",
        ),
        (
            r#"{"id": "T", "points": [
            {"station": "A", "time": "yesterday", "lat": 49.0, "lon": -98.0},
            {"station": "B", "time": "1980-06-10T14:00:00Z", "lat": 49.1, "lon": -98.0}]}"#,
            "RFC 3339",
        ),
        (
            r#"{"id": "T", "points": [
            {"station": "A", "time": "1980-06-10T14:00:00Z", "lat": 91.0, "lon": -98.0},
            {"station": "B", "time": "1980-06-10T14:10:00Z", "lat": 49.1, "lon": -98.0}]}"#,
            "latitude",
        ),
        (
            r#"{"id": "T", "points": [
            {"station": "", "time": "1980-06-10T14:00:00Z", "lat": 49.0, "lon": -98.0},
            {"station": "B", "time": "1980-06-10T14:10:00Z", "lat": 49.1, "lon": -98.0}]}"#,
            "empty",
        ),
        (
            r#"{"id": "a/b", "points": [
            {"station": "A", "time": "1980-06-10T14:00:00Z", "lat": 49.0, "lon": -98.0},
            {"station": "B", "time": "1980-06-10T14:10:00Z", "lat": 49.1, "lon": -98.0}]}"#,
            "contains `/`",
        ),
    ];
    for (json, needle) in cases {
        let e = net.add_traverse(&traverse(json)).unwrap_err();
        assert!(is_invalid_traverse(&e, needle), "{json}: {e}");
    }
    assert_eq!(net.revision(), 0);
    assert_eq!(net.solution().parameter_count(), 0);
}

#[test]
fn non_positive_sigmas_are_rejected() {
    let mut m = ModelConfig::default();
    m.origin_sigma_arcsec.control = 0.0;
    let e = Network::new("n", m).unwrap_err();
    assert!(
        matches!(e, AdjustmentError::InvalidModel { ref field, .. } if field == "origin_sigma_arcsec.control"),
        "{e}"
    );
    let mut m = ModelConfig::default();
    m.prior_sigma.scale = -1e-4;
    assert!(matches!(
        Network::new("n", m),
        Err(AdjustmentError::InvalidModel { .. })
    ));
    let mut m = ModelConfig::default();
    m.drift_arcsec_per_hour.along = f64::NAN;
    assert!(matches!(
        Network::new("n", m),
        Err(AdjustmentError::InvalidModel { .. })
    ));

    let mut net = Network::new("n", ModelConfig::default()).unwrap();
    let control = ControlInput {
        lat: 49.0,
        lon: -98.0,
        sigma_arcsec: Some(-0.01),
        sigma_lat_arcsec: None,
        sigma_lon_arcsec: None,
        role: ControlRole::Constraint,
    };
    let e = net.put_control("A", &control).unwrap_err();
    assert!(
        matches!(e, AdjustmentError::InvalidControl { .. }) && e.to_string().contains("sigma"),
        "{e}"
    );
    assert!(net.controls().is_empty());
}

#[test]
fn a_traverse_whose_new_stations_cannot_be_determined_is_an_error_and_changes_nothing() {
    // Weights at the two ends of the accepted ranges: station B is observed
    // only once, ten hours after a 1e-6" origin, with a drift of 1e4"/h. Its
    // whitened column is 1e-11 of the origin's: numerically undetermined.
    let mut model = ModelConfig::default();
    model.origin_sigma_arcsec.control = 1e-6;
    model.origin_sigma_arcsec.smoothed = 1e-6;
    model.drift_arcsec_per_hour.along = 1e4;
    model.drift_arcsec_per_hour.across = 1e4;
    let mut net = Network::new("n", model).unwrap();
    let json = r#"{"id": "T1", "points": [
      {"station": "A", "time": "1980-06-10T14:00:00Z", "lat": 49.0, "lon": -98.0},
      {"station": "B", "time": "1980-06-11T00:00:00Z", "lat": 49.2, "lon": -98.0}]}"#;
    let e = net.add_traverse(&traverse(json)).unwrap_err();
    match &e {
        AdjustmentError::Undetermined {
            traverse,
            parameter,
        } => {
            assert_eq!(traverse, "T1");
            assert!(parameter.starts_with("station/B/"), "{parameter}");
        }
        other => panic!("expected Undetermined, got {other}"),
    }
    assert!(e.to_string().contains("cannot be determined"));
    assert_eq!(net.revision(), 0);
    assert_eq!(net.solution().parameter_count(), 0);
    assert_eq!(net.traverse_count(), 0);
}

#[test]
fn duplicates_in_a_data_set_are_typed_errors() {
    let t = traverse(GOOD);
    let ds = Dataset {
        network: "d".into(),
        config: isnet::offline::dataset::DatasetConfig::default(),
        control: vec![],
        traverses: vec![t.clone(), t],
    };
    match ds.to_network(|_, _| {}) {
        Err(DatasetError::Adjustment(AdjustmentError::DuplicateTraverse(id))) => {
            assert_eq!(id, "T1");
        }
        other => panic!("expected a duplicate traverse error, got {other:?}"),
    }
    let text = r#"{"network": "d", "control": [
        {"station": "A", "lat": 49.0, "lon": -98.0, "role": "constraint"},
        {"station": "A", "lat": 49.0, "lon": -98.0, "role": "check"}], "traverses": []}"#;
    let e = Dataset::from_json(text)
        .unwrap()
        .to_network(|_, _| {})
        .unwrap_err();
    assert!(
        matches!(e, DatasetError::Adjustment(AdjustmentError::DuplicateControl(ref s)) if s == "A"),
        "{e}"
    );
    // A control sigma beyond the documented range, as over HTTP.
    let text = r#"{"network": "d", "control": [
        {"station": "A", "lat": 49.0, "lon": -98.0, "sigma_lat_arcsec": 1e300, "role": "constraint"}], "traverses": []}"#;
    let e = Dataset::from_json(text)
        .unwrap()
        .to_network(|_, _| {})
        .unwrap_err();
    assert!(
        matches!(e, DatasetError::Adjustment(AdjustmentError::InvalidControl { ref station, .. }) if station == "A"),
        "{e}"
    );
    let e = Dataset::from_json(r#"{"network": "d", "traverses": [], "extra": 1}"#).unwrap_err();
    assert!(e.to_string().contains("unknown field"), "{e}");
}

#[test]
fn a_network_without_redundancy_reports_no_sigma0_and_no_nan() {
    let mut net = Network::new("n", ModelConfig::default()).unwrap();
    net.add_traverse(&traverse(GOOD)).unwrap();
    let q = views::quality(&net);
    assert_eq!(q.dof, 0);
    assert_eq!(q.sigma0_squared, None);
    assert!(q.global_test.passed && q.global_test.lower.is_none());
    // Every observation is uncontrolled (r = 0): w is null, never huge.
    let t = views::traverse(&net, "T1").unwrap();
    for r in &t.residuals {
        assert!(r.w_lat.is_none() && r.w_lon.is_none(), "{r:?}");
        assert!(r.v_lat_arcsec.is_finite() && r.v_lon_arcsec.is_finite());
    }
    let text = serde_json::to_string(&isnet::offline::dataset::adjusted(&net)).unwrap();
    assert!(!text.contains("NaN") && !text.contains("inf"));
}
