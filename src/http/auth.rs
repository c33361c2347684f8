//! Bearer-token protection of writes (and, optionally, reads).
//!
//! With a token set, every PUT, POST and DELETE needs
//! `Authorization: Bearer <token>`; without it the answer is 401 in the error
//! shape. The comparison takes the same time whatever the token sent, and
//! the token is never logged (its `Debug` is redacted).

use super::{ApiError, AppState};
use axum::extract::{Request, State};
use axum::http::{HeaderValue, Method, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

/// Who may do what.
#[derive(Clone, Default)]
pub struct Access {
    /// The bearer token; `None` leaves the service open.
    pub token: Option<String>,
    /// Require the token for reads too.
    pub protect_reads: bool,
}

impl std::fmt::Debug for Access {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Access")
            .field("token", &self.token.as_ref().map(|_| "<redacted>"))
            .field("protect_reads", &self.protect_reads)
            .finish()
    }
}

/// Equality of two byte strings in time that depends only on their lengths.
///
/// ```
/// assert!(isnet::http::auth::constant_time_eq(b"secret", b"secret"));
/// assert!(!isnet::http::auth::constant_time_eq(b"secret", b"secreT"));
/// assert!(!isnet::http::auth::constant_time_eq(b"secret", b"secret2"));
/// ```
pub fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    let mut diff = (a.len() ^ b.len()) as u64;
    for i in 0..a.len().max(b.len()) {
        let x = a.get(i).copied().unwrap_or(0);
        let y = b.get(i).copied().unwrap_or(0);
        diff |= u64::from(x ^ y);
    }
    diff == 0
}

fn is_write(method: &Method) -> bool {
    matches!(
        *method,
        Method::PUT | Method::POST | Method::DELETE | Method::PATCH
    )
}

/// The middleware: 401 unless the request may pass.
pub async fn require_token(State(state): State<AppState>, req: Request, next: Next) -> Response {
    let access = state.access();
    let Some(token) = access.token.as_deref() else {
        return next.run(req).await;
    };
    if !is_write(req.method()) && !access.protect_reads {
        return next.run(req).await;
    }
    let given = req
        .headers()
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer "))
        .unwrap_or("");
    if constant_time_eq(given.as_bytes(), token.as_bytes()) {
        return next.run(req).await;
    }
    // Read the body (up to the body limit) before answering: a connection
    // closed with request bytes still unread is reset, and the client can
    // lose the 401 it was sent.
    let limit = state.settings().body_bytes;
    let _ = axum::body::to_bytes(req.into_body(), limit).await;
    let mut resp = ApiError::new(
        StatusCode::UNAUTHORIZED,
        "unauthorized",
        "this request needs `Authorization: Bearer <token>` with the server's token",
    )
    .into_response();
    resp.headers_mut()
        .insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
    resp
}
