//! `api/openapi.yaml` and the router list the same routes.

use axum::body::Body;
use axum::http::{Method, Request, StatusCode};
use isnet::http::{AppState, ROUTES, Settings, app};
use isnet::service::store::Store;
use std::collections::BTreeSet;
use tower::ServiceExt;

const SPEC: &str = include_str!("../../api/openapi.yaml");

/// (METHOD, path) pairs of the spec: paths are the two-space-indented keys
/// under `paths:`, methods the four-space-indented keys under each path.
fn spec_routes() -> BTreeSet<(String, String)> {
    let mut out = BTreeSet::new();
    let mut in_paths = false;
    let mut path = None;
    for line in SPEC.lines() {
        if !line.starts_with(' ') {
            in_paths = line.trim_end() == "paths:";
            continue;
        }
        if !in_paths {
            continue;
        }
        if let Some(p) = line.strip_prefix("  /") {
            path = Some(format!("/{}", p.trim_end().trim_end_matches(':')));
        } else if let Some(m) = line.strip_prefix("    ") {
            let m = m.trim_end().trim_end_matches(':');
            if ["get", "put", "post", "delete", "patch"].contains(&m) {
                out.insert((m.to_uppercase(), path.clone().expect("method under a path")));
            }
        }
    }
    out
}

fn concrete(path: &str) -> String {
    path.replace("{network}", "n")
        .replace("{station}", "S")
        .replace("{id}", "T")
}

#[tokio::test]
async fn the_spec_and_the_router_list_the_same_routes() {
    let listed: BTreeSet<(String, String)> = ROUTES
        .iter()
        .map(|(m, p)| (m.to_string(), p.to_string()))
        .collect();
    assert_eq!(
        spec_routes(),
        listed,
        "api/openapi.yaml and isnet::http::ROUTES differ"
    );

    let dir = tempfile::tempdir().unwrap();
    let state = AppState::load(Store::open(dir.path()).unwrap(), Settings::default()).unwrap();
    let router = app(state);
    let paths: BTreeSet<&str> = ROUTES.iter().map(|(_, p)| *p).collect();
    for path in paths {
        for method in [
            Method::GET,
            Method::PUT,
            Method::POST,
            Method::DELETE,
            Method::PATCH,
        ] {
            let req = Request::builder()
                .method(method.clone())
                .uri(concrete(path))
                .body(Body::from("{}"))
                .unwrap();
            let resp = router.clone().oneshot(req).await.unwrap();
            let routed = listed.contains(&(method.to_string(), path.to_string()));
            let status = resp.status();
            let body = axum::body::to_bytes(resp.into_body(), 1 << 20)
                .await
                .unwrap();
            let code = serde_json::from_slice::<serde_json::Value>(&body)
                .map(|v| v["error"]["code"].clone())
                .unwrap_or_default();
            if routed {
                assert!(
                    status != StatusCode::METHOD_NOT_ALLOWED && code != "route_not_found",
                    "{method} {path} is in the list but not routed"
                );
            } else {
                assert_eq!(
                    status,
                    StatusCode::METHOD_NOT_ALLOWED,
                    "{method} {path} is routed but not in the list"
                );
            }
        }
    }
}
