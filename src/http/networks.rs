//! `PUT/GET /v1/networks/{network}` and `GET /v1/networks`.

use super::{ApiError, AppJson, AppPath, AppState, check_path_id, tagged};
use crate::analysis::views::Quality;
use crate::core::model::ModelConfig;
use axum::extract::State;
use axum::http::{HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use serde::{Deserialize, Serialize};

/// Body of `PUT /v1/networks/{network}`.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetworkBody {
    /// Model configuration; the paper's values where absent.
    #[serde(default)]
    pub model: ModelConfig,
}

/// A network with its model and quality.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct NetworkView {
    /// Name.
    pub network: String,
    /// Model configuration.
    pub model: ModelConfig,
    /// Quality summary.
    pub quality: Quality,
}

/// A network as listed.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct NetworkSummary {
    /// Name.
    pub network: String,
    /// Revision.
    pub revision: u64,
    /// Number of traverses.
    pub traverses: usize,
    /// Number of stations in the solution.
    pub stations: usize,
    /// Time of the last change.
    pub updated_at: String,
}

/// Routes of this module.
pub fn router() -> Router<AppState> {
    Router::new()
        .route("/v1/networks", get(list))
        .route("/v1/networks/{network}", get(show).put(put))
}

#[tracing::instrument(skip(state, body))]
async fn put(
    State(state): State<AppState>,
    AppPath(network): AppPath<String>,
    AppJson(body): AppJson<NetworkBody>,
) -> Result<Response, ApiError> {
    check_path_id("network", &network)?;
    body.model.validate()?;
    let created = state.create(&network, body.model).await?;
    let snap = state.snapshot(&network)?;
    let view = NetworkView {
        network: network.clone(),
        model: *snap.network.model(),
        quality: (*snap.quality).clone(),
    };
    let status = if created {
        StatusCode::CREATED
    } else {
        StatusCode::OK
    };
    if created {
        tracing::info!(%network, "network created");
    }
    Ok((
        status,
        [(axum::http::header::ETAG, super::etag(&snap))],
        Json(view),
    )
        .into_response())
}

#[tracing::instrument(skip(state, headers))]
async fn show(
    State(state): State<AppState>,
    AppPath(network): AppPath<String>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    let snap = state.snapshot(&network)?;
    Ok(tagged(&headers, &snap, || NetworkView {
        network: network.clone(),
        model: *snap.network.model(),
        quality: (*snap.quality).clone(),
    }))
}

#[tracing::instrument(skip(state))]
async fn list(State(state): State<AppState>) -> Json<Vec<NetworkSummary>> {
    Json(
        state
            .snapshots()
            .iter()
            .map(|s| NetworkSummary {
                network: s.network.name().into(),
                revision: s.network.revision(),
                traverses: s.network.traverse_count(),
                stations: s.network.solution().params().stations().len(),
                updated_at: s
                    .network
                    .updated_at()
                    .to_rfc3339_opts(chrono::SecondsFormat::Secs, true),
            })
            .collect(),
    )
}
