//! `GET /openapi.yaml`: the wire contract the service answers by, served
//! byte for byte from `api/openapi.yaml` as it was built in.

use super::AppState;
use axum::Router;
use axum::http::header;
use axum::response::IntoResponse;
use axum::routing::get;

/// `api/openapi.yaml`, embedded at build time.
pub const OPENAPI_YAML: &str = include_str!("../../api/openapi.yaml");

/// Routes of this module.
pub fn router() -> Router<AppState> {
    Router::new().route("/openapi.yaml", get(openapi))
}

async fn openapi() -> impl IntoResponse {
    ([(header::CONTENT_TYPE, "application/yaml")], OPENAPI_YAML)
}
