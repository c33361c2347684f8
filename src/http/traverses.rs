//! `POST/GET /v1/networks/{network}/traverses` and one traverse. A posted
//! traverse is JSON, or CSV points with the id, direction and origin in the
//! query (`Content-Type: text/csv`); either way it is the same
//! [`TraverseInput`], validated and compared for re-posts alike.

use super::error::read_body;
use super::{ApiError, AppJson, AppPath, AppState, etag, tagged};
use crate::analysis::views;
use crate::core::error::AdjustmentError;
use crate::core::survey::{Traverse, TraverseInput};
use crate::offline::csv_in::{parse_direction, parse_origin, parse_points, point_index};
use crate::service::journal::JournalEntry;
use axum::extract::{FromRequest, Query, Request, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use serde::{Deserialize, Serialize};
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

/// The answer to `DELETE .../traverses/{id}`: the network's revision after
/// the traverse left it. (Its two keys are in alphabetical order, as the
/// `json!` it replaces wrote them.)
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct TraverseDeleted {
    /// Network name.
    pub network: String,
    /// Revision after the deletion.
    pub revision: u64,
}

fn conflict(id: &str) -> ApiError {
    ApiError::new(
        StatusCode::CONFLICT,
        "traverse_conflict",
        format!("traverse `{id}` exists with a different body; delete it first to replace it"),
    )
    .with_details(json!({"traverse": id}))
}

/// Query of a CSV traverse: what the JSON body's other fields carry.
#[derive(Debug, Deserialize)]
struct CsvQuery {
    /// The traverse id.
    id: Option<String>,
    /// `NS` or `EW`; derived when absent.
    direction: Option<String>,
    /// `control` or `smoothed`; derived when absent.
    origin: Option<String>,
}

/// A posted traverse, from a JSON body or (with `Content-Type: text/csv`)
/// from CSV points and the query; with the CSV line of each point, so that
/// a validation error can say where it is.
struct TraverseBody {
    input: TraverseInput,
    csv_lines: Option<Vec<u64>>,
}

fn is_csv(headers: &HeaderMap) -> bool {
    headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.split(';').next())
        .is_some_and(|m| m.trim().eq_ignore_ascii_case("text/csv"))
}

fn bad_query(message: String, details: serde_json::Value) -> ApiError {
    ApiError::new(StatusCode::BAD_REQUEST, "invalid_query", message).with_details(details)
}

impl<S: Send + Sync> FromRequest<S> for TraverseBody {
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &S) -> Result<Self, Self::Rejection> {
        if !is_csv(req.headers()) {
            let AppJson(input) = AppJson::<TraverseInput>::from_request(req, state).await?;
            return Ok(Self {
                input,
                csv_lines: None,
            });
        }
        // The body is read before any answer, so that a rejection never
        // leaves request bytes unread on the connection.
        let query = Query::<CsvQuery>::try_from_uri(req.uri());
        let bytes = read_body(req, state).await?;
        let Query(query) =
            query.map_err(|e| bad_query(format!("the query does not parse: {e}"), json!({})))?;
        let Some(id) = query.id else {
            return Err(ApiError::new(
                StatusCode::BAD_REQUEST,
                "missing_id",
                "a CSV traverse takes its id from the query: ?id=R03-D[&direction=NS][&origin=control]",
            ));
        };
        let direction = match query.direction.as_deref() {
            None | Some("") => None,
            Some(d) => Some(parse_direction(d).ok_or_else(|| {
                bad_query(
                    format!("direction must be NS or EW, not `{d}`"),
                    json!({"direction": d}),
                )
            })?),
        };
        let origin = match query.origin.as_deref() {
            None | Some("") => None,
            Some(o) => Some(parse_origin(o).ok_or_else(|| {
                bad_query(
                    format!("origin must be control or smoothed, not `{o}`"),
                    json!({"origin": o}),
                )
            })?),
        };
        let (points, lines) = parse_points(&bytes).map_err(|e| {
            ApiError::new(StatusCode::BAD_REQUEST, "invalid_csv", e.to_string())
                .with_details(json!({"line": e.line(), "column": e.column()}))
        })?;
        Ok(Self {
            input: TraverseInput {
                id,
                direction,
                origin,
                points,
            },
            csv_lines: Some(lines),
        })
    }
}

/// A validation error of a CSV traverse with the line of the point it is
/// about (the engine names points by index: `point 3: ...`).
fn on_csv_line(error: ApiError, lines: Option<&[u64]>) -> ApiError {
    let Some(lines) = lines else { return error };
    let Some(line) = point_index(&error.message).and_then(|i| lines.get(i)) else {
        return error;
    };
    let mut error = error;
    error.message = format!("CSV line {line}: {}", error.message);
    if let serde_json::Value::Object(map) = &mut error.details {
        map.insert("line".into(), json!(line));
    }
    error
}

#[tracing::instrument(skip(state, body), fields(traverse = %body.input.id, points = body.input.points.len()))]
async fn post(
    State(state): State<AppState>,
    AppPath(network): AppPath<String>,
    body: TraverseBody,
) -> Result<Response, ApiError> {
    let lines = body.csv_lines;
    post_traverse(state, network, body.input)
        .await
        .map_err(|e| on_csv_line(e, lines.as_deref()))
}

async fn post_traverse(
    state: AppState,
    network: String,
    body: TraverseInput,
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
            rows = result.arrival.observations,
            new_stations = result.arrival.new_stations.len(),
            innovation_vtpv = result.arrival.innovation.vtpv,
            innovation_dof = result.arrival.innovation.dof,
            passed = result.arrival.innovation.passed,
            revision = result.revision,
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
            let answer = TraverseDeleted {
                network: s.network.name().into(),
                revision: s.network.revision(),
            };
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
