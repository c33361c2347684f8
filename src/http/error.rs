//! The HTTP error: API.md's `{"error": {"code", "message", "details"}}` shape
//! for every failure, and the [`AppJson`] extractor that sends rejected
//! bodies through the same shape.
//!
//! Client errors carry what went wrong; server faults are logged in full and
//! answered with a generic message.

use crate::core::error::AdjustmentError;
use crate::service::store::StoreError;
use axum::extract::rejection::BytesRejection;
use axum::extract::{FromRequest, FromRequestParts, Request};
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use serde::de::DeserializeOwned;
use serde_json::{Value, json};

/// A failed request.
#[derive(Debug, Clone, PartialEq)]
pub struct ApiError {
    /// HTTP status.
    pub status: StatusCode,
    /// Stable snake_case code clients can match on.
    pub code: &'static str,
    /// A sentence for people.
    pub message: String,
    /// Structured details (may be empty).
    pub details: Value,
}

impl ApiError {
    /// An error with empty details.
    pub fn new(status: StatusCode, code: &'static str, message: impl Into<String>) -> Self {
        Self {
            status,
            code,
            message: message.into(),
            details: json!({}),
        }
    }

    /// Adds structured details.
    #[must_use]
    pub fn with_details(mut self, details: Value) -> Self {
        self.details = details;
        self
    }

    /// 404 for a network that does not exist.
    pub fn no_network(name: &str) -> Self {
        Self::new(
            StatusCode::NOT_FOUND,
            "network_not_found",
            format!("no network `{name}`"),
        )
        .with_details(json!({"network": name}))
    }

    /// 500 for a fault of the server; the details go to the log only.
    pub fn internal(detail: impl std::fmt::Display) -> Self {
        tracing::error!(%detail, "internal error");
        Self::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            "internal_error",
            "the server failed; the request changed nothing",
        )
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let body =
            json!({"error": {"code": self.code, "message": self.message, "details": self.details}});
        (self.status, axum::Json(body)).into_response()
    }
}

impl From<AdjustmentError> for ApiError {
    fn from(e: AdjustmentError) -> Self {
        use AdjustmentError as E;
        let unprocessable = StatusCode::UNPROCESSABLE_ENTITY;
        let message = e.to_string();
        match &e {
            E::InvalidModel { field, .. } => Self::new(unprocessable, "invalid_model", message)
                .with_details(json!({"field": field})),
            E::InvalidTraverse { traverse, .. } => {
                Self::new(unprocessable, "invalid_traverse", message)
                    .with_details(json!({"traverse": traverse}))
            }
            E::InvalidControl { station, .. } => {
                Self::new(unprocessable, "invalid_control", message)
                    .with_details(json!({"station": station}))
            }
            E::DuplicateTraverse(id) => {
                Self::new(StatusCode::CONFLICT, "traverse_conflict", message)
                    .with_details(json!({"traverse": id}))
            }
            E::DuplicateControl(s) => Self::new(StatusCode::CONFLICT, "control_conflict", message)
                .with_details(json!({"station": s})),
            E::UnknownTraverse(id) => {
                Self::new(StatusCode::NOT_FOUND, "traverse_not_found", message)
                    .with_details(json!({"traverse": id}))
            }
            E::UnknownControl(s) => Self::new(StatusCode::NOT_FOUND, "control_not_found", message)
                .with_details(json!({"station": s})),
            E::Undetermined {
                traverse,
                parameter,
            } => Self::new(unprocessable, "undetermined", message)
                .with_details(json!({"traverse": traverse, "parameter": parameter})),
            E::NotPositiveDefinite { .. } => {
                Self::new(unprocessable, "not_positive_definite", message)
            }
            E::NotConverged { .. } => Self::new(unprocessable, "not_converged", message),
            E::Diverges { change, .. } => Self::new(unprocessable, "not_converged", message)
                .with_details(json!({"change": change})),
            E::NotFinite(_) => Self::new(unprocessable, "not_finite", message),
        }
    }
}

impl From<StoreError> for ApiError {
    fn from(e: StoreError) -> Self {
        tracing::error!(error = %e, "store write failed");
        Self::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "storage_unavailable",
            "the store cannot take writes now; nothing was changed, try again later",
        )
    }
}

impl From<tokio::task::JoinError> for ApiError {
    fn from(e: tokio::task::JoinError) -> Self {
        Self::internal(e)
    }
}

/// A JSON body whose rejections (syntax, types, unknown fields, size) answer
/// in the API.md error shape. The content type is not required: a body that
/// parses is accepted.
#[derive(Debug, Clone)]
pub struct AppJson<T>(pub T);

impl<S, T> FromRequest<S> for AppJson<T>
where
    T: DeserializeOwned,
    S: Send + Sync,
{
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &S) -> Result<Self, Self::Rejection> {
        let bytes = read_body(req, state).await?;
        parse_body(&bytes).map(AppJson)
    }
}

/// The body's bytes, a body over the limit answering 413 and an unreadable
/// one 400, in the error shape.
pub async fn read_body<S: Send + Sync>(
    req: Request,
    state: &S,
) -> Result<axum::body::Bytes, ApiError> {
    axum::body::Bytes::from_request(req, state)
        .await
        .map_err(|e: BytesRejection| {
            if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
                ApiError::new(
                    StatusCode::PAYLOAD_TOO_LARGE,
                    "payload_too_large",
                    "the request body is over the size limit",
                )
            } else {
                ApiError::new(StatusCode::BAD_REQUEST, "unreadable_body", e.body_text())
            }
        })
}

/// Parses a JSON body, an empty body reading as `{}`.
pub fn parse_body<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, ApiError> {
    let text: &[u8] = if bytes.iter().all(u8::is_ascii_whitespace) {
        b"{}"
    } else {
        bytes
    };
    serde_json::from_slice(text).map_err(|e| {
        let (code, what) = match e.classify() {
            serde_json::error::Category::Data => (
                "invalid_body",
                "the body does not have the expected fields and types",
            ),
            _ => ("malformed_json", "the body is not valid JSON"),
        };
        ApiError::new(StatusCode::BAD_REQUEST, code, format!("{what}: {e}"))
            .with_details(json!({"line": e.line(), "column": e.column()}))
    })
}

/// Path parameters whose rejections answer in the API.md error shape.
#[derive(Debug, Clone)]
pub struct AppPath<T>(pub T);

impl<S, T> FromRequestParts<S> for AppPath<T>
where
    T: DeserializeOwned + Send,
    S: Send + Sync,
{
    type Rejection = ApiError;

    async fn from_request_parts(
        parts: &mut axum::http::request::Parts,
        state: &S,
    ) -> Result<Self, Self::Rejection> {
        axum::extract::Path::<T>::from_request_parts(parts, state)
            .await
            .map(|axum::extract::Path(t)| AppPath(t))
            .map_err(|e| ApiError::new(StatusCode::BAD_REQUEST, "invalid_path", e.body_text()))
    }
}
