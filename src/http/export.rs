//! `GET .../export?format=geojson|csv`: the solution for GIS and
//! spreadsheets (API.md "Export"), tagged and answered 304 like every other
//! solution read.

use super::{ApiError, AppPath, AppState, tagged_body_built};
use crate::analysis::export::{self, EllipseLevel};
use axum::Router;
use axum::extract::{Query, State};
use axum::http::{HeaderMap, StatusCode};
use axum::response::Response;
use axum::routing::get;
use serde::Deserialize;
use serde_json::json;

/// Routes of this module.
pub fn router() -> Router<AppState> {
    Router::new().route("/v1/networks/{network}/export", get(export_network))
}

/// Query of `GET .../export`; kept as text so that a bad value gets an
/// error that names it.
#[derive(Debug, Deserialize)]
struct ExportQuery {
    /// `geojson` or `csv`.
    format: Option<String>,
    /// `standard` or `95`: add an ellipse polygon per station (GeoJSON only).
    ellipses: Option<String>,
}

/// The content type of RFC 7946.
const GEOJSON: &str = "application/geo+json";
/// The content type of RFC 4180, with the charset spreadsheets look for.
const CSV: &str = "text/csv; charset=utf-8";

fn bad_query(code: &'static str, message: String, details: serde_json::Value) -> ApiError {
    ApiError::new(StatusCode::BAD_REQUEST, code, message).with_details(details)
}

#[tracing::instrument(skip(state, headers, query))]
async fn export_network(
    State(state): State<AppState>,
    AppPath(network): AppPath<String>,
    query: Result<Query<ExportQuery>, axum::extract::rejection::QueryRejection>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    let snap = state.snapshot(&network)?;
    let Query(query) = query.map_err(|e| {
        bad_query(
            "invalid_query",
            format!("the query does not parse: {e}"),
            json!({}),
        )
    })?;
    let ellipses = match query.ellipses.as_deref() {
        None => None,
        Some("standard") => Some(EllipseLevel::Standard),
        Some("95") => Some(EllipseLevel::Confidence95),
        Some(other) => {
            return Err(bad_query(
                "bad_ellipses",
                format!("ellipses must be `standard` or `95`, not `{other}`"),
                json!({"ellipses": other}),
            ));
        }
    };
    match query.format.as_deref() {
        Some("geojson") => {
            tagged_body_built(&headers, snap, GEOJSON, move |s| {
                let collection =
                    export::geojson(&s.network, ellipses).map_err(ApiError::internal)?;
                serde_json::to_vec(&collection).map_err(ApiError::internal)
            })
            .await
        }
        Some("csv") => {
            if ellipses.is_some() {
                return Err(bad_query(
                    "bad_ellipses",
                    "ellipses are polygons: they come with format=geojson only".into(),
                    json!({"format": "csv"}),
                ));
            }
            tagged_body_built(&headers, snap, CSV, |s| {
                export::stations_csv(&s.network)
                    .map(String::into_bytes)
                    .map_err(ApiError::internal)
            })
            .await
        }
        other => Err(bad_query(
            "bad_format",
            "give the format as ?format=geojson or ?format=csv".into(),
            json!({"format": other}),
        )),
    }
}
