//! `POST /v1/networks/{network}/plan`: predicted precision of planned
//! traverses (DESIGN.md section 9, API.md Planning).
//!
//! A plan reads the published state and works on a copy of it on a blocking
//! thread, without the writer lock: it never changes the network (revision,
//! journal and ETag stay), never waits behind writes and never holds up one.

use super::{ApiError, AppJson, AppPath, AppState, etag};
use crate::analysis::planning::{self, PlanError, PlanInput};
use axum::extract::State;
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::post;
use axum::{Json, Router};

/// Routes of this module.
pub fn router() -> Router<AppState> {
    Router::new().route("/v1/networks/{network}/plan", post(plan))
}

impl From<PlanError> for ApiError {
    fn from(e: PlanError) -> Self {
        match e {
            PlanError::Empty => ApiError::new(
                StatusCode::UNPROCESSABLE_ENTITY,
                "empty_plan",
                e.to_string(),
            ),
            PlanError::Adjustment(e) => e.into(),
        }
    }
}

#[tracing::instrument(skip(state, body), fields(traverses = body.traverses.len()))]
async fn plan(
    State(state): State<AppState>,
    AppPath(network): AppPath<String>,
    AppJson(body): AppJson<PlanInput>,
) -> Result<Response, ApiError> {
    let max = state.settings().max_points;
    if let Some(t) = body.traverses.iter().find(|t| t.points.len() > max) {
        return Err(ApiError::new(
            StatusCode::PAYLOAD_TOO_LARGE,
            "too_many_points",
            format!(
                "a traverse may have at most {max} points, planned traverse `{}` has {}",
                t.id,
                t.points.len()
            ),
        ));
    }
    let snap = state.snapshot(&network)?;
    let (tag, plan) = tokio::task::spawn_blocking(move || {
        let plan =
            crate::service::on_rayon_pool(|| planning::plan(&snap.network, &body.traverses))?;
        Ok::<_, ApiError>((etag(&snap), plan))
    })
    .await??;
    Ok((StatusCode::OK, [(header::ETAG, tag)], Json(plan)).into_response())
}
