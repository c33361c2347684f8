//! The REST service of API.md over the sequential engine.
//!
//! [`app`] builds the one router that `isnet serve` and the tests run. State
//! is an [`AppState`]: a shallow clone of shared handles (store, networks,
//! limits). Each network has one writer at a time; a write clones the
//! current state, applies the change on a blocking thread, commits its journal
//! entry to SQLite and only then publishes the new state, so readers never
//! wait for an update and never see a half-applied one, and nothing
//! acknowledged is lost.

pub mod control;
pub mod dashboard;
pub mod error;
pub mod networks;
pub mod solution;
pub mod traverses;

use crate::model::validate_id;
use crate::service::ServedNetwork;
use crate::store::{JournalEntry, Store, StoreError};
use axum::Router;
use axum::extract::DefaultBodyLimit;
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
pub use error::{ApiError, AppJson};
use serde::Serialize;
use std::collections::BTreeMap;
use std::sync::{Arc, RwLock};
use std::time::Duration;

/// Every route the service answers, as (method, path). The OpenAPI test
/// checks `api/openapi.yaml` against this list and this list against the
/// router.
pub const ROUTES: &[(&str, &str)] = &[
    ("GET", "/"),
    ("GET", "/dashboard.js"),
    ("GET", "/dashboard.css"),
    ("GET", "/v1/networks"),
    ("PUT", "/v1/networks/{network}"),
    ("GET", "/v1/networks/{network}"),
    ("GET", "/v1/networks/{network}/control"),
    ("PUT", "/v1/networks/{network}/control/{station}"),
    ("GET", "/v1/networks/{network}/control/{station}"),
    ("DELETE", "/v1/networks/{network}/control/{station}"),
    ("POST", "/v1/networks/{network}/traverses"),
    ("GET", "/v1/networks/{network}/traverses"),
    ("GET", "/v1/networks/{network}/traverses/{id}"),
    ("DELETE", "/v1/networks/{network}/traverses/{id}"),
    ("GET", "/v1/networks/{network}/stations"),
    ("GET", "/v1/networks/{network}/stations/{station}"),
    ("GET", "/v1/networks/{network}/covariance"),
    ("GET", "/v1/networks/{network}/quality"),
    ("GET", "/v1/networks/{network}/checkpoints"),
    ("GET", "/v1/networks/{network}/history"),
    ("POST", "/v1/networks/{network}/solve"),
];

/// Limits on what a client may send.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Largest request body, bytes.
    pub body_bytes: usize,
    /// Most points in one traverse.
    pub max_points: usize,
    /// Most networks on one server.
    pub max_networks: usize,
    /// Longest time a request may take.
    pub request_timeout: Duration,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            body_bytes: 4 << 20,
            max_points: 10_000,
            max_networks: 1_000,
            request_timeout: Duration::from_secs(120),
        }
    }
}

/// One served network: its writer lock and its last published state.
#[derive(Debug)]
pub struct NetworkHandle {
    /// Held by the one writer of this network.
    write: tokio::sync::Mutex<()>,
    /// The last published state; readers clone the `Arc` and let go at once.
    current: RwLock<Arc<ServedNetwork>>,
}

impl NetworkHandle {
    fn new(state: ServedNetwork) -> Self {
        Self {
            write: tokio::sync::Mutex::new(()),
            current: RwLock::new(Arc::new(state)),
        }
    }

    /// The last published state.
    pub fn snapshot(&self) -> Arc<ServedNetwork> {
        self.current
            .read()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }

    fn publish(&self, state: ServedNetwork) {
        *self.current.write().unwrap_or_else(|p| p.into_inner()) = Arc::new(state);
    }
}

#[derive(Debug)]
struct Shared {
    store: Store,
    networks: RwLock<BTreeMap<String, Arc<NetworkHandle>>>,
    /// Serializes network creation against the network limit.
    create: tokio::sync::Mutex<()>,
    limits: Limits,
}

/// Application state. Cloning is shallow: every clone shares one store and
/// one set of networks.
#[derive(Debug, Clone)]
pub struct AppState {
    shared: Arc<Shared>,
}

/// Why the service cannot start on a store.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    /// The store itself failed.
    #[error(transparent)]
    Store(#[from] StoreError),
    /// A journal does not replay: the store and the engine disagree.
    #[error("network `{network}` does not replay at journal entry {seq}: {error}")]
    Replay {
        /// The network.
        network: String,
        /// The entry that failed.
        seq: i64,
        /// Why.
        error: crate::error::AdjustmentError,
    },
}

impl AppState {
    /// Loads every network of the store by replaying its journal. Blocking.
    pub fn load(store: Store, limits: Limits) -> Result<Self, StartError> {
        let mut networks = BTreeMap::new();
        for stored in store.networks()? {
            let started = std::time::Instant::now();
            let rows = store.journal(&stored.name)?;
            let state = ServedNetwork::replay(&stored.name, stored.model, &rows).map_err(
                |(seq, error)| StartError::Replay {
                    network: stored.name.clone(),
                    seq,
                    error,
                },
            )?;
            tracing::info!(
                network = %stored.name,
                entries = rows.len(),
                revision = state.network.revision(),
                ms = started.elapsed().as_millis() as u64,
                "network replayed"
            );
            networks.insert(stored.name.clone(), Arc::new(NetworkHandle::new(state)));
        }
        Ok(Self {
            shared: Arc::new(Shared {
                store,
                networks: RwLock::new(networks),
                create: tokio::sync::Mutex::new(()),
                limits,
            }),
        })
    }

    /// The limits in force.
    pub fn limits(&self) -> &Limits {
        &self.shared.limits
    }

    /// The store.
    pub fn store(&self) -> &Store {
        &self.shared.store
    }

    /// A network's handle, or 404.
    pub fn network(&self, name: &str) -> Result<Arc<NetworkHandle>, ApiError> {
        self.shared
            .networks
            .read()
            .unwrap_or_else(|p| p.into_inner())
            .get(name)
            .cloned()
            .ok_or_else(|| ApiError::no_network(name))
    }

    /// A network's last published state, or 404.
    pub fn snapshot(&self, name: &str) -> Result<Arc<ServedNetwork>, ApiError> {
        Ok(self.network(name)?.snapshot())
    }

    /// Every network's last published state, by name.
    pub fn snapshots(&self) -> Vec<Arc<ServedNetwork>> {
        let map = self
            .shared
            .networks
            .read()
            .unwrap_or_else(|p| p.into_inner());
        map.values().map(|h| h.snapshot()).collect()
    }

    /// Runs one write on network `name`: `change` gets a clone of the current
    /// state on a blocking thread and returns the journal entry of what it
    /// did (`None`: nothing changed) and the answer. The entry is committed to
    /// the store before the new state is published and the answer returned.
    pub async fn write<T, F>(&self, name: &str, change: F) -> Result<T, ApiError>
    where
        T: Send + 'static,
        F: FnOnce(&mut ServedNetwork) -> Result<(Option<JournalEntry>, T), ApiError>
            + Send
            + 'static,
    {
        let handle = self.network(name)?;
        let _writer = handle.write.lock().await;
        let current = handle.snapshot();
        let store = self.shared.store.clone();
        let network = name.to_string();
        let outcome = tokio::task::spawn_blocking(move || {
            let now = chrono::Utc::now();
            let at = now.to_rfc3339_opts(chrono::SecondsFormat::Micros, true);
            let mut next = (*current).clone();
            // The journal's time is the change's time, so a replay shows the
            // same `updated_at` (the clone is dropped if nothing changes).
            next.network.set_updated_at(now);
            let (entry, answer) = change(&mut next)?;
            match entry {
                Some(entry) => {
                    store.append(&network, &at, &entry)?;
                    Ok::<_, ApiError>((Some(next), answer))
                }
                None => Ok((None, answer)),
            }
        })
        .await??;
        let (next, answer) = outcome;
        if let Some(next) = next {
            handle.publish(next);
        }
        Ok(answer)
    }

    /// Creates a network; `Ok(false)` when it exists already with this model.
    pub async fn create(
        &self,
        name: &str,
        model: crate::model::ModelConfig,
    ) -> Result<bool, ApiError> {
        let _creating = self.shared.create.lock().await;
        if let Ok(h) = self.network(name) {
            let existing = *h.snapshot().network.model();
            return if existing == model {
                Ok(false)
            } else {
                Err(ApiError::new(
                    StatusCode::CONFLICT,
                    "model_conflict",
                    format!("network `{name}` exists with another model"),
                )
                .with_details(serde_json::json!({"network": name, "model": existing})))
            };
        }
        let count = self
            .shared
            .networks
            .read()
            .unwrap_or_else(|p| p.into_inner())
            .len();
        if count >= self.shared.limits.max_networks {
            return Err(ApiError::new(
                StatusCode::UNPROCESSABLE_ENTITY,
                "too_many_networks",
                format!(
                    "this server holds at most {} networks",
                    self.shared.limits.max_networks
                ),
            ));
        }
        let state = ServedNetwork::new(name, model)?;
        let store = self.shared.store.clone();
        let owned = name.to_string();
        tokio::task::spawn_blocking(move || {
            let at = chrono::Utc::now().to_rfc3339_opts(chrono::SecondsFormat::Micros, true);
            store.create_network(&owned, &model, &at)
        })
        .await??;
        self.shared
            .networks
            .write()
            .unwrap_or_else(|p| p.into_inner())
            .insert(name.to_string(), Arc::new(NetworkHandle::new(state)));
        Ok(true)
    }
}

/// Checks an id from a path, 422 when it is not a valid id.
pub fn check_path_id(what: &'static str, id: &str) -> Result<(), ApiError> {
    validate_id(id).map_err(|reason| {
        ApiError::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid_id",
            format!("{what} {reason}"),
        )
        .with_details(serde_json::json!({ what: id }))
    })
}

/// The `ETag` of a network revision.
pub fn etag(state: &ServedNetwork) -> String {
    format!("\"{}-{}\"", state.network.name(), state.network.revision())
}

/// A solution-dependent answer: `304` when `If-None-Match` names the current
/// revision, else `200` with the body `make()` builds and the `ETag`.
pub fn tagged<T: Serialize>(
    headers: &HeaderMap,
    state: &ServedNetwork,
    make: impl FnOnce() -> T,
) -> Response {
    let tag = etag(state);
    let matches = headers
        .get_all(header::IF_NONE_MATCH)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(','))
        .map(str::trim)
        .any(|t| t == tag || t == "*" || t.strip_prefix("W/") == Some(tag.as_str()));
    let value = HeaderValue::from_str(&tag).expect("ids are header-safe");
    if matches {
        return (StatusCode::NOT_MODIFIED, [(header::ETAG, value)]).into_response();
    }
    (StatusCode::OK, [(header::ETAG, value)], axum::Json(make())).into_response()
}

async fn route_not_found() -> ApiError {
    ApiError::new(
        StatusCode::NOT_FOUND,
        "route_not_found",
        "no such endpoint; see api/openapi.yaml",
    )
}

async fn method_not_allowed() -> ApiError {
    ApiError::new(
        StatusCode::METHOD_NOT_ALLOWED,
        "method_not_allowed",
        "this endpoint does not take that method",
    )
}

/// The service's router: every resource module's routes, the error-shaped
/// fallbacks, the body limit, the request timeout and request tracing.
pub fn app(state: AppState) -> Router {
    let limits = *state.limits();
    Router::new()
        .merge(dashboard::router())
        .merge(networks::router())
        .merge(control::router())
        .merge(traverses::router())
        .merge(solution::router())
        .fallback(route_not_found)
        .method_not_allowed_fallback(method_not_allowed)
        .layer(DefaultBodyLimit::max(limits.body_bytes))
        .layer(tower_http::timeout::TimeoutLayer::with_status_code(
            StatusCode::SERVICE_UNAVAILABLE,
            limits.request_timeout,
        ))
        .layer(crate::telemetry::trace_layer())
        .with_state(state)
}
