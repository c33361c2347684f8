//! `PUT/GET/DELETE /v1/networks/{network}/control/{station}` and the list.

use super::{ApiError, AppJson, AppPath, AppState, check_path_id, tagged};
use crate::core::survey::{ControlInput, ControlPoint};
use crate::network::Change;
use crate::service::journal::JournalEntry;
use axum::extract::State;
use axum::http::{HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use serde::{Deserialize, Serialize};

/// The answer to a control write.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ControlWritten {
    /// Network name.
    pub network: String,
    /// Revision after the write.
    pub revision: u64,
    /// The record as stored (absent after a delete).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub control: Option<ControlPoint>,
}

/// Routes of this module.
pub fn router() -> Router<AppState> {
    Router::new()
        .route("/v1/networks/{network}/control", get(list))
        .route(
            "/v1/networks/{network}/control/{station}",
            get(show).put(put).delete(delete),
        )
}

#[tracing::instrument(skip(state, body))]
async fn put(
    State(state): State<AppState>,
    AppPath((network, station)): AppPath<(String, String)>,
    AppJson(body): AppJson<ControlInput>,
) -> Result<Response, ApiError> {
    check_path_id("station", &station)?;
    body.check_sigmas(&station)?;
    let (status, answer) = state
        .write(&network, move |s| {
            let existed = s.network.controls().contains_key(&station);
            let entry = JournalEntry::PutControl {
                station: station.clone(),
                control: body,
            };
            let change = s.apply(&entry)?;
            let answer = ControlWritten {
                network: s.network.name().into(),
                revision: s.network.revision(),
                control: s.network.controls().get(&station).cloned(),
            };
            let status = if existed {
                StatusCode::OK
            } else {
                StatusCode::CREATED
            };
            Ok(match change {
                Change::Applied => (Some(entry), (status, answer)),
                Change::Unchanged => (None, (StatusCode::OK, answer)),
            })
        })
        .await?;
    Ok((status, Json(answer)).into_response())
}

#[tracing::instrument(skip(state))]
async fn delete(
    State(state): State<AppState>,
    AppPath((network, station)): AppPath<(String, String)>,
) -> Result<Json<ControlWritten>, ApiError> {
    let answer = state
        .write(&network, move |s| {
            let entry = JournalEntry::DeleteControl { station };
            s.apply(&entry)?;
            let answer = ControlWritten {
                network: s.network.name().into(),
                revision: s.network.revision(),
                control: None,
            };
            Ok((Some(entry), answer))
        })
        .await?;
    Ok(Json(answer))
}

#[tracing::instrument(skip(state, headers))]
async fn show(
    State(state): State<AppState>,
    AppPath((network, station)): AppPath<(String, String)>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    let snap = state.snapshot(&network)?;
    let control = snap
        .network
        .controls()
        .get(&station)
        .cloned()
        .ok_or_else(|| {
            ApiError::from(crate::core::error::AdjustmentError::UnknownControl(station))
        })?;
    Ok(tagged(&headers, &snap, || control))
}

#[tracing::instrument(skip(state, headers))]
async fn list(
    State(state): State<AppState>,
    AppPath(network): AppPath<String>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    let snap = state.snapshot(&network)?;
    Ok(tagged(&headers, &snap, || {
        snap.network
            .controls()
            .values()
            .cloned()
            .collect::<Vec<_>>()
    }))
}
