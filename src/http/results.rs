//! The results of the adjustment (stations, covariance, station reliability,
//! quality, check points, history) and `POST .../solve`.

use super::{ApiError, AppPath, AppState, tagged, tagged_built};
use crate::analysis::views::{self, ViewError};
use crate::service::journal::JournalEntry;
use axum::extract::{Query, State};
use axum::http::{HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use serde::Deserialize;
use serde_json::json;

/// Routes of this module.
pub fn router() -> Router<AppState> {
    Router::new()
        .route("/v1/networks/{network}/stations", get(stations))
        .route("/v1/networks/{network}/stations/{station}", get(station))
        .route("/v1/networks/{network}/covariance", get(covariance))
        .route("/v1/networks/{network}/reliability", get(reliability))
        .route("/v1/networks/{network}/quality", get(quality))
        .route("/v1/networks/{network}/checkpoints", get(checkpoints))
        .route("/v1/networks/{network}/history", get(history))
        .route("/v1/networks/{network}/solve", post(solve))
}

#[tracing::instrument(skip(state, headers))]
async fn stations(
    State(state): State<AppState>,
    AppPath(network): AppPath<String>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    let snap = state.snapshot(&network)?;
    tagged_built(&headers, snap, |s| views::stations(&s.network)).await
}

#[tracing::instrument(skip(state, headers))]
async fn station(
    State(state): State<AppState>,
    AppPath((network, station)): AppPath<(String, String)>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    let snap = state.snapshot(&network)?;
    let view = views::station(&snap.network, &station).ok_or_else(|| {
        ApiError::new(
            StatusCode::NOT_FOUND,
            "station_not_found",
            format!("no station `{station}` in the solution"),
        )
        .with_details(json!({"station": station}))
    })?;
    Ok(tagged(&headers, &snap, || view))
}

/// Query of `GET .../covariance`.
#[derive(Debug, Deserialize)]
struct CovarianceQuery {
    params: Option<String>,
}

#[tracing::instrument(skip(state, headers, query))]
async fn covariance(
    State(state): State<AppState>,
    AppPath(network): AppPath<String>,
    query: Result<Query<CovarianceQuery>, axum::extract::rejection::QueryRejection>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    let snap = state.snapshot(&network)?;
    let names: Vec<String> = query
        .ok()
        .and_then(|q| q.0.params)
        .map(|p| {
            p.split(',')
                .map(str::trim)
                .filter(|s| !s.is_empty())
                .map(String::from)
                .collect()
        })
        .unwrap_or_default();
    if names.is_empty() {
        return Err(ApiError::new(
            StatusCode::BAD_REQUEST,
            "missing_params",
            "give the parameters as ?params=station/<id>/lat,traverse/<id>/scale_lat,...",
        ));
    }
    if names.len() > 1000 {
        return Err(ApiError::new(
            StatusCode::BAD_REQUEST,
            "too_many_params",
            "at most 1000 parameters per request",
        ));
    }
    let found = views::named_parameters(&snap.network, &names).map_err(|e| match e {
        ViewError::BadName(n) => ApiError::new(
            StatusCode::BAD_REQUEST,
            "bad_parameter_name",
            format!(
                "`{n}` is not a parameter name (station/<id>/lat|lon, traverse/<id>/<parameter>)"
            ),
        )
        .with_details(json!({"param": n})),
        ViewError::UnknownParameter(n) => ApiError::new(
            StatusCode::NOT_FOUND,
            "parameter_not_found",
            format!("`{n}` is not in the solution"),
        )
        .with_details(json!({"param": n})),
    })?;
    tagged_built(&headers, snap, move |s| {
        views::covariance_of(&s.network, &found)
    })
    .await
}

#[tracing::instrument(skip(state, headers))]
async fn reliability(
    State(state): State<AppState>,
    AppPath(network): AppPath<String>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    let snap = state.snapshot(&network)?;
    tagged_built(&headers, snap, |s| views::reliability(&s.network)).await
}

#[tracing::instrument(skip(state, headers))]
async fn quality(
    State(state): State<AppState>,
    AppPath(network): AppPath<String>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    let snap = state.snapshot(&network)?;
    Ok(tagged(&headers, &snap, || (*snap.quality).clone()))
}

#[tracing::instrument(skip(state, headers))]
async fn checkpoints(
    State(state): State<AppState>,
    AppPath(network): AppPath<String>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    let snap = state.snapshot(&network)?;
    Ok(tagged(&headers, &snap, || {
        views::checkpoints(&snap.network)
    }))
}

#[tracing::instrument(skip(state, headers))]
async fn history(
    State(state): State<AppState>,
    AppPath(network): AppPath<String>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    let snap = state.snapshot(&network)?;
    Ok(tagged(&headers, &snap, || snap.history.clone()))
}

/// The answer to `POST .../solve`: the quality after the re-solve, the
/// largest coordinate change and the Gauss-Newton iterations. Its JSON has
/// its keys in alphabetical order at every level, as the `json!` value it
/// replaces had ([`crate::service::journal::sorted_keys`]).
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct Solved {
    /// Quality after the re-solve.
    pub quality: crate::analysis::views::Quality,
    /// Largest change of a station position, metres.
    pub max_change_m: f64,
    /// Gauss-Newton iterations.
    pub iterations: usize,
}

impl serde::Serialize for Solved {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        #[derive(serde::Serialize)]
        struct Fields<'a> {
            quality: &'a crate::analysis::views::Quality,
            max_change_m: f64,
            iterations: usize,
        }
        // Destructured without `..`, so a new field cannot be forgotten here.
        let Self {
            quality,
            max_change_m,
            iterations,
        } = self;
        let fields = Fields {
            quality,
            max_change_m: *max_change_m,
            iterations: *iterations,
        };
        crate::service::journal::sorted_keys(&fields, serializer)
    }
}

#[tracing::instrument(skip(state))]
async fn solve(
    State(state): State<AppState>,
    AppPath(network): AppPath<String>,
) -> Result<Response, ApiError> {
    let (tag, answer) = state
        .write(&network, move |s| {
            let report = s.solve()?;
            let answer = Solved {
                quality: (*s.quality).clone(),
                max_change_m: report.max_change_m,
                iterations: report.iterations,
            };
            Ok((Some(JournalEntry::Solve), (super::etag(s), answer)))
        })
        .await?;
    Ok(([(axum::http::header::ETAG, tag)], Json(answer)).into_response())
}
