//! The REST service of API.md over the sequential engine.
//!
//! [`app`] builds the one router that `isnet serve` and the tests run. State
//! is an [`AppState`]: a shallow clone of shared handles (store, networks,
//! settings). Each network has one writer at a time; a write clones the
//! current state, applies the change on a blocking thread, commits its journal
//! entry to SQLite and only then publishes the new state, so readers never
//! wait for an update and never see a half-applied one, and nothing
//! acknowledged is lost. After publishing, the writer hands the published
//! state to the background [`crate::service::snapshot::Snapshotter`] without
//! waiting for it.

pub mod auth;
pub mod connection;
pub mod contract;
pub mod control;
pub mod dashboard;
pub mod error;
pub mod export;
pub mod metrics;
pub mod networks;
pub mod plan;
pub mod results;
pub mod server;
pub mod traverses;

use crate::core::survey::validate_id;
use crate::service::journal::JournalEntry;
use crate::service::served::ServedNetwork;
use crate::service::store::{Store, StoreError};
use axum::Router;
use axum::extract::DefaultBodyLimit;
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
pub use error::{ApiError, AppJson, AppPath};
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
    ("GET", "/v1/networks/{network}/reliability"),
    ("GET", "/v1/networks/{network}/quality"),
    ("GET", "/v1/networks/{network}/checkpoints"),
    ("GET", "/v1/networks/{network}/history"),
    ("POST", "/v1/networks/{network}/solve"),
    ("POST", "/v1/networks/{network}/plan"),
    ("GET", "/v1/networks/{network}/export"),
    ("GET", "/openapi.yaml"),
    ("GET", "/metrics"),
];

/// Server-wide settings: request and resource limits, and the engine every
/// network is served on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    /// Largest request body, bytes.
    pub body_bytes: usize,
    /// Most points in one traverse.
    pub max_points: usize,
    /// Most networks on one server.
    pub max_networks: usize,
    /// Longest time a request may take.
    pub request_timeout: Duration,
    /// Most writes that may wait for one network's writer; past that a write
    /// is answered 503 with `Retry-After` instead of piling up.
    pub max_pending_writes: usize,
    /// The engine of every network the server creates or replays.
    pub engine: crate::core::solution::Engine,
    /// Step size, metres, at which each network's relinearization after a
    /// change stops (DESIGN.md 5a; [`crate::core::relinearization`]).
    pub relinearization_tolerance_m: f64,
    /// When each network's served state is snapshotted (in the background).
    pub snapshots: crate::service::snapshot::SnapshotPolicy,
}

impl Settings {
    /// The solver of every network the server creates or replays.
    pub fn solver(&self) -> crate::network::Solver {
        crate::network::Solver {
            engine: self.engine,
            tolerance_m: self.relinearization_tolerance_m,
        }
    }
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            body_bytes: 4 << 20,
            max_points: 2_000,
            max_networks: 1_000,
            request_timeout: Duration::from_secs(120),
            max_pending_writes: 64,
            engine: crate::core::solution::Engine::Auto,
            relinearization_tolerance_m: crate::core::relinearization::DEFAULT_TOLERANCE_M,
            snapshots: crate::service::snapshot::SnapshotPolicy::default(),
        }
    }
}

/// One served network: its writer lock and its last published state.
#[derive(Debug)]
pub struct NetworkHandle {
    /// Held by the one writer of this network (owned by its blocking task).
    write: Arc<tokio::sync::Mutex<()>>,
    /// The last published state; readers clone the `Arc` and let go at once.
    current: RwLock<Arc<ServedNetwork>>,
    /// Writes waiting for or holding the writer lock.
    pending: std::sync::atomic::AtomicUsize,
}

impl NetworkHandle {
    fn new(state: ServedNetwork) -> Self {
        Self {
            write: Arc::new(tokio::sync::Mutex::new(())),
            current: RwLock::new(Arc::new(state)),
            pending: std::sync::atomic::AtomicUsize::new(0),
        }
    }

    /// The last published state.
    pub fn snapshot(&self) -> Arc<ServedNetwork> {
        self.current
            .read()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .clone()
    }

    fn publish(&self, state: ServedNetwork) -> Arc<ServedNetwork> {
        let state = Arc::new(state);
        *self
            .current
            .write()
            .unwrap_or_else(std::sync::PoisonError::into_inner) = state.clone();
        state
    }
}

#[derive(Debug)]
struct Shared {
    store: Store,
    networks: RwLock<BTreeMap<String, Arc<NetworkHandle>>>,
    /// Serializes network creation against the network limit.
    create: Arc<tokio::sync::Mutex<()>>,
    settings: Settings,
    access: auth::Access,
    /// The background writer of snapshots; `None` when they are off or the
    /// store is read-only.
    snapshotter: Option<crate::service::snapshot::Snapshotter>,
    /// The request counter and latency histogram of `GET /metrics`.
    metrics: metrics::Metrics,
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
        error: crate::core::error::AdjustmentError,
    },
}

impl AppState {
    /// Loads every network of the store by replaying its journal, with the
    /// service open to all. Blocking.
    pub fn load(store: Store, settings: Settings) -> Result<Self, StartError> {
        Self::load_with(store, settings, auth::Access::default())
    }

    /// Loads every network of the store, with `access` in force. Blocking.
    pub fn load_with(
        store: Store,
        settings: Settings,
        access: auth::Access,
    ) -> Result<Self, StartError> {
        let writable = !store.is_read_only();
        let snapshots = open_snapshots(&store, writable);
        let mut networks = BTreeMap::new();
        let mut covered = std::collections::HashMap::new();
        let mut owed = Vec::new();
        for stored in store.networks()? {
            let (state, restored) = crate::service::snapshot::restore(
                snapshots.as_ref(),
                &store,
                &stored,
                settings.solver(),
            )
            .map_err(|e| match e {
                crate::service::snapshot::RestoreError::Store(e) => StartError::Store(e),
                crate::service::snapshot::RestoreError::Replay { seq, error } => {
                    StartError::Replay {
                        network: stored.name.clone(),
                        seq,
                        error,
                    }
                }
            })?;
            tracing::info!(
                network = %stored.name,
                snapshot = restored.from_snapshot,
                replayed = restored.replayed,
                revision = state.network.revision(),
                ms = restored.elapsed.as_millis() as u64,
                "network restored"
            );
            if let Some(seq) = restored.from_snapshot {
                covered.insert(stored.name.clone(), seq);
            }
            let handle = Arc::new(NetworkHandle::new(state));
            if restored.replayed > 0 {
                owed.push((stored.name.clone(), handle.snapshot(), restored.elapsed));
            }
            networks.insert(stored.name.clone(), handle);
        }
        let snapshotter = match snapshots {
            Some(snapshots) if writable && settings.snapshots.every > 0 => {
                crate::service::snapshot::Snapshotter::start(snapshots, settings.snapshots, covered)
                    .map_err(|e| tracing::warn!(error = %e, "snapshots off: no writer thread"))
                    .ok()
            }
            _ => None,
        };
        // What a restart replayed is owed a snapshot like any other change.
        if let Some(s) = &snapshotter {
            for (name, state, cost) in &owed {
                if let Ok(Some(at)) = store.entry_time(name, state.journal_seq) {
                    s.published(name, state.journal_seq, &at, state, *cost);
                }
            }
        }
        Ok(Self {
            shared: Arc::new(Shared {
                store,
                networks: RwLock::new(networks),
                create: Arc::new(tokio::sync::Mutex::new(())),
                settings,
                access,
                snapshotter,
                metrics: metrics::Metrics::new(),
            }),
        })
    }

    /// The service's request metrics.
    pub fn metrics(&self) -> &metrics::Metrics {
        &self.shared.metrics
    }

    /// The settings in force.
    pub fn settings(&self) -> &Settings {
        &self.shared.settings
    }

    /// Who may do what.
    pub fn access(&self) -> &auth::Access {
        &self.shared.access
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
            .unwrap_or_else(std::sync::PoisonError::into_inner)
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
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        map.values().map(|h| h.snapshot()).collect()
    }

    /// Runs one write on network `name`: `change` gets a clone of the current
    /// state on a blocking thread and returns the journal entry of what it
    /// did (`None`: nothing changed) and the answer. The entry is committed to
    /// the store and the new state published before the answer returns.
    ///
    /// The blocking task owns the writer lock and does the commit and the
    /// publication together, so a request that is dropped half-way (a
    /// timeout, a client that hangs up) cannot leave a committed change
    /// unpublished or let another writer start from a stale state.
    pub async fn write<T, F>(&self, name: &str, change: F) -> Result<T, ApiError>
    where
        T: Send + 'static,
        F: FnOnce(&mut ServedNetwork) -> Result<(Option<JournalEntry>, T), ApiError>
            + Send
            + 'static,
    {
        let handle = self.network(name)?;
        let queued = Pending::enter(handle.clone(), self.shared.settings.max_pending_writes)?;
        let writer = handle.write.clone().lock_owned().await;
        let shared = self.shared.clone();
        let network = name.to_string();
        tokio::task::spawn_blocking(move || {
            let (_queued, _writer) = (queued, writer);
            let now = chrono::Utc::now();
            let at = now.to_rfc3339_opts(chrono::SecondsFormat::Micros, true);
            let cloning = std::time::Instant::now();
            let mut next = (*handle.snapshot()).clone();
            // The journal's time is the change's time, so a replay shows the
            // same `updated_at` (the clone is dropped if nothing changes).
            next.network.set_updated_at(now);
            let applying = std::time::Instant::now();
            let (entry, answer) = crate::service::on_rayon_pool(|| change(&mut next))?;
            let cost = applying.elapsed();
            if let Some(entry) = entry {
                let appending = std::time::Instant::now();
                next.journal_seq = shared.store.append(&network, &at, &entry)?;
                let publishing = std::time::Instant::now();
                let published = handle.publish(next);
                if let Some(s) = &shared.snapshotter {
                    s.published(&network, published.journal_seq, &at, &published, cost);
                }
                let ms = |d: std::time::Duration| d.as_secs_f64() * 1e3;
                tracing::debug!(
                    network,
                    revision = published.network.revision(),
                    clone_ms = ms(applying - cloning),
                    change_ms = ms(cost),
                    journal_ms = ms(publishing - appending),
                    publish_ms = ms(publishing.elapsed()),
                    "write timed"
                );
            }
            Ok(answer)
        })
        .await?
    }

    /// Creates a network; `Ok(false)` when it exists already with this model.
    /// Like [`AppState::write`], the commit and the publication happen
    /// together on a task that a dropped request cannot interrupt.
    pub async fn create(
        &self,
        name: &str,
        model: crate::core::model::ModelConfig,
    ) -> Result<bool, ApiError> {
        let creating = self.shared.create.clone().lock_owned().await;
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
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .len();
        if count >= self.shared.settings.max_networks {
            return Err(ApiError::new(
                StatusCode::UNPROCESSABLE_ENTITY,
                "too_many_networks",
                format!(
                    "this server holds at most {} networks",
                    self.shared.settings.max_networks
                ),
            ));
        }
        let state = ServedNetwork::with_solver(name, model, self.settings().solver())?;
        let shared = self.shared.clone();
        let owned = name.to_string();
        tokio::task::spawn_blocking(move || {
            let _creating = creating;
            let at = chrono::Utc::now().to_rfc3339_opts(chrono::SecondsFormat::Micros, true);
            shared.store.create_network(&owned, &model, &at)?;
            shared
                .networks
                .write()
                .unwrap_or_else(std::sync::PoisonError::into_inner)
                .insert(owned, Arc::new(NetworkHandle::new(state)));
            Ok::<_, ApiError>(())
        })
        .await??;
        Ok(true)
    }
}

/// The snapshot database beside `store`, or `None` (with a warning) when it
/// cannot be opened: the server then replays journals and writes none.
fn open_snapshots(
    store: &Store,
    writable: bool,
) -> Option<crate::service::snapshot::SnapshotStore> {
    let dir = store.path().parent()?;
    if !writable && !dir.join(crate::service::snapshot::SNAPSHOT_FILE).exists() {
        return None;
    }
    crate::service::snapshot::SnapshotStore::open(dir, writable)
        .map_err(|e| tracing::warn!(error = %e, "snapshots unavailable; replaying journals"))
        .ok()
}

/// A place in a network's write queue, given back on drop.
struct Pending(Arc<NetworkHandle>);

impl Pending {
    fn enter(handle: Arc<NetworkHandle>, max: usize) -> Result<Self, ApiError> {
        use std::sync::atomic::Ordering;
        if handle.pending.fetch_add(1, Ordering::SeqCst) >= max {
            handle.pending.fetch_sub(1, Ordering::SeqCst);
            return Err(ApiError::new(
                StatusCode::SERVICE_UNAVAILABLE,
                "busy",
                format!("{max} writes are already waiting for this network; retry shortly"),
            ));
        }
        Ok(Self(handle))
    }
}

impl Drop for Pending {
    fn drop(&mut self) {
        self.0
            .pending
            .fetch_sub(1, std::sync::atomic::Ordering::SeqCst);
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

/// Whether `If-None-Match` names the current revision's `tag`.
fn not_modified(headers: &HeaderMap, tag: &str) -> bool {
    headers
        .get_all(header::IF_NONE_MATCH)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(','))
        .map(str::trim)
        .any(|t| t == tag || t == "*" || t.strip_prefix("W/") == Some(tag))
}

/// A solution-dependent answer: `304` when `If-None-Match` names the current
/// revision, else `200` with the body `make()` builds and the `ETag`.
pub fn tagged<T: Serialize>(
    headers: &HeaderMap,
    state: &ServedNetwork,
    make: impl FnOnce() -> T,
) -> Response {
    match tag_unless_held(headers, state) {
        Ok(value) => (StatusCode::OK, [(header::ETAG, value)], axum::Json(make())).into_response(),
        Err(not_modified) => not_modified,
    }
}

/// The `ETag` of `state`, or the `304` answer when `If-None-Match` already
/// names it: the check [`tagged`] and [`tagged_body_built`] make first.
fn tag_unless_held(headers: &HeaderMap, state: &ServedNetwork) -> Result<HeaderValue, Response> {
    let tag = etag(state);
    let value = HeaderValue::from_str(&tag).expect("ids are header-safe");
    if not_modified(headers, &tag) {
        Err((StatusCode::NOT_MODIFIED, [(header::ETAG, value)]).into_response())
    } else {
        Ok(value)
    }
}

/// [`tagged`] for a body built from every station or every traverse (at
/// 100,000 parameters that takes hundreds of milliseconds), JSON of a view
/// or not (`content_type`): the ETag is checked first, and only when the
/// answer is not 304 does `make` build the bytes, on a blocking thread, on
/// rayon's pool ([`crate::service::on_rayon_pool`]), so that it holds none
/// of the runtime's threads, which every other request is served on.
pub async fn tagged_body_built(
    headers: &HeaderMap,
    state: Arc<ServedNetwork>,
    content_type: &'static str,
    make: impl FnOnce(&ServedNetwork) -> Result<Vec<u8>, ApiError> + Send + 'static,
) -> Result<Response, ApiError> {
    let value = match tag_unless_held(headers, &state) {
        Ok(value) => value,
        Err(not_modified) => return Ok(not_modified),
    };
    let body = tokio::task::spawn_blocking(move || crate::service::on_rayon_pool(|| make(&state)))
        .await??;
    let kind = HeaderValue::from_static(content_type);
    Ok((
        StatusCode::OK,
        [(header::ETAG, value), (header::CONTENT_TYPE, kind)],
        body,
    )
        .into_response())
}

/// [`tagged`] for a view built from every station or every traverse, as
/// [`tagged_body_built`] builds it (and its JSON, the same bytes
/// `axum::Json` writes).
pub async fn tagged_built<T: Serialize>(
    headers: &HeaderMap,
    state: Arc<ServedNetwork>,
    make: impl FnOnce(&ServedNetwork) -> T + Send + 'static,
) -> Result<Response, ApiError> {
    tagged_body_built(headers, state, "application/json", |s| {
        serde_json::to_vec(&make(s)).map_err(ApiError::internal)
    })
    .await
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

/// Answers 408 in the error shape when a request outlives the time limit.
/// A write that was already running still completes (see
/// [`AppState::write`]), so the message says to look before repeating it.
async fn time_limit(
    axum::extract::State(state): axum::extract::State<AppState>,
    req: axum::extract::Request,
    next: axum::middleware::Next,
) -> Response {
    let limit = state.settings().request_timeout;
    match tokio::time::timeout(limit, next.run(req)).await {
        Ok(resp) => resp,
        Err(_) => ApiError::new(
            StatusCode::REQUEST_TIMEOUT,
            "timeout",
            format!("the request took longer than {} s; a write may still complete, so look before repeating it", limit.as_secs_f64()),
        )
        .into_response(),
    }
}

/// The service's router: every resource module's routes, the error-shaped
/// fallbacks, the body limit, the request timeout, `Connection: close` on
/// answers given before the body was read, request tracing and the
/// request metrics (outermost, so that they count 401s and 408s too).
pub fn app(state: AppState) -> Router {
    let settings = *state.settings();
    Router::new()
        .merge(dashboard::router())
        .merge(networks::router())
        .merge(control::router())
        .merge(traverses::router())
        .merge(results::router())
        .merge(plan::router())
        .merge(export::router())
        .merge(contract::router())
        .merge(metrics::router())
        .fallback(route_not_found)
        .method_not_allowed_fallback(method_not_allowed)
        .layer(DefaultBodyLimit::max(settings.body_bytes))
        .layer(axum::middleware::from_fn_with_state(
            state.clone(),
            time_limit,
        ))
        .layer(axum::middleware::from_fn_with_state(
            state.clone(),
            auth::require_token,
        ))
        .layer(axum::middleware::from_fn(connection::close_if_body_unread))
        .layer(crate::telemetry::trace_layer())
        .layer(axum::middleware::from_fn_with_state(
            state.clone(),
            metrics::track,
        ))
        .with_state(state)
}
