//! `POST/GET /v1/networks/{network}/traverses` and one traverse.

use super::{ApiError, AppJson, AppPath, AppState, etag, tagged};
use crate::error::AdjustmentError;
use crate::model::{Traverse, TraverseInput};
use crate::store::JournalEntry;
use crate::views;
use axum::extract::State;
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use serde_json::json;
use std::time::Instant;

/// Routes of this module.
pub fn router() -> Router<AppState> {
    Router::new()
        .route("/v1/networks/{network}/traverses", get(list).post(post))
        .route(
            "/v1/networks/{network}/traverses/{id}",
            get(show).delete(delete),
        )
}

fn conflict(id: &str) -> ApiError {
    ApiError::new(
        StatusCode::CONFLICT,
        "traverse_conflict",
        format!("traverse `{id}` exists with a different body; delete it first to replace it"),
    )
    .with_details(json!({"traverse": id}))
}

#[tracing::instrument(skip(state, body), fields(traverse = %body.id, points = body.points.len()))]
async fn post(
    State(state): State<AppState>,
    AppPath(network): AppPath<String>,
    AppJson(body): AppJson<TraverseInput>,
) -> Result<Response, ApiError> {
    let max = state.settings().max_points;
    if body.points.len() > max {
        return Err(ApiError::new(
            StatusCode::PAYLOAD_TOO_LARGE,
            "too_many_points",
            format!(
                "a traverse may have at most {max} points, this one has {}",
                body.points.len()
            ),
        ));
    }
    // An identical re-post is answered from the published state, without a write.
    let snap = state.snapshot(&network)?;
    if let Some(p) = snap.posted.get(&body.id) {
        return if p.input == body {
            Ok((
                StatusCode::OK,
                [(header::ETAG, etag(&snap))],
                Json(p.result.clone()),
            )
                .into_response())
        } else {
            Err(conflict(&body.id))
        };
    }
    let started = Instant::now();
    let (status, tag, result) = state
        .write(&network, move |s| {
            if let Some(p) = s.posted.get(&body.id) {
                return if p.input == body {
                    Ok((None, (StatusCode::OK, etag(s), p.result.clone())))
                } else {
                    Err(conflict(&body.id))
                };
            }
            let traverse = Traverse::from_input(&body, |st| s.network.controls().contains_key(st))?;
            let result = s.add_traverse(body.clone(), traverse.clone(), None)?;
            let entry = JournalEntry::AddTraverse {
                input: body,
                traverse,
                result: result.clone(),
            };
            Ok((Some(entry), (StatusCode::CREATED, etag(s), result)))
        })
        .await?;
    if status == StatusCode::CREATED {
        tracing::info!(
            ms = started.elapsed().as_secs_f64() * 1e3,
            rows = %result["observations"],
            new_stations = result["new_stations"].as_array().map_or(0, Vec::len),
            innovation_vtpv = %result["innovation"]["vtpv"],
            innovation_dof = %result["innovation"]["dof"],
            passed = %result["innovation"]["passed"],
            revision = %result["revision"],
            "traverse ingested"
        );
    }
    Ok((status, [(header::ETAG, tag)], Json(result)).into_response())
}

#[tracing::instrument(skip(state))]
async fn delete(
    State(state): State<AppState>,
    AppPath((network, id)): AppPath<(String, String)>,
) -> Result<Response, ApiError> {
    let answer = state
        .write(&network, move |s| {
            let entry = JournalEntry::DeleteTraverse { id };
            s.apply(&entry)?;
            let answer = json!({"network": s.network.name(), "revision": s.network.revision()});
            Ok((Some(entry), answer))
        })
        .await?;
    Ok(Json(answer).into_response())
}

#[tracing::instrument(skip(state, headers))]
async fn show(
    State(state): State<AppState>,
    AppPath((network, id)): AppPath<(String, String)>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    let snap = state.snapshot(&network)?;
    if snap.network.traverse(&id).is_none() {
        return Err(AdjustmentError::UnknownTraverse(id).into());
    }
    Ok(tagged(&headers, &snap, || {
        views::traverse(&snap.network, &id)
    }))
}

#[tracing::instrument(skip(state, headers))]
async fn list(
    State(state): State<AppState>,
    AppPath(network): AppPath<String>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    let snap = state.snapshot(&network)?;
    Ok(tagged(&headers, &snap, || {
        views::traverse_summaries(&snap.network)
    }))
}
