//! `isnet serve`: open the store, replay it, listen, shut down gracefully.

use crate::http::auth::Access;
use crate::http::{AppState, Settings, StartError, app};
use crate::service::store::Store;
use std::net::SocketAddr;
use std::path::Path;
use std::time::Duration;
use tokio::net::TcpListener;

/// How long in-flight requests may take to finish after a shutdown signal.
pub const DRAIN_TIMEOUT: Duration = Duration::from_secs(10);

/// Opens the store in `data` and loads every network (blocking), open to all.
pub fn open_state(data: &Path, settings: Settings) -> Result<AppState, StartError> {
    open_state_with(data, settings, Access::default(), None)
}

/// Opens the store in `data`, capped at `max_store_bytes` if given, and
/// loads every network with `access` in force (blocking).
pub fn open_state_with(
    data: &Path,
    settings: Settings,
    access: Access,
    max_store_bytes: Option<u64>,
) -> Result<AppState, StartError> {
    let store = Store::open(data)?;
    if let Some(bytes) = max_store_bytes {
        store.limit_size(bytes)?;
    }
    tracing::info!(path = %store.path().display(), protected = access.token.is_some(), "store opened");
    AppState::load_with(store, settings, access)
}

/// Serves `state` on `listener` until `shutdown` resolves, then drains
/// in-flight requests for at most [`DRAIN_TIMEOUT`].
pub async fn serve_until(
    listener: TcpListener,
    state: AppState,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    let server = axum::serve(listener, app(state)).with_graceful_shutdown(async move {
        shutdown.await;
        let _ = tx.send(());
    });
    let drain = async move {
        if rx.await.is_ok() {
            tokio::time::sleep(DRAIN_TIMEOUT).await;
        } else {
            std::future::pending::<()>().await;
        }
    };
    tokio::select! {
        result = server => result,
        () = drain => {
            tracing::warn!("drain timeout reached; closing remaining connections");
            Ok(())
        }
    }
}

/// Installs the handlers for ctrl-c (SIGINT) and SIGTERM at once and
/// returns the future that resolves on either.
///
/// At once, not when the future is first polled: `run` calls this before
/// it prints the URL, so a supervisor that sends SIGTERM as soon as the
/// server has said where it listens gets a graceful drain. A handler
/// installed on the first poll left a window after the URL in which
/// SIGTERM still had its default action and killed the process (2 of 9
/// fresh-clone runs of `cli::serve_prints_its_url_and_stops_cleanly_on_sigterm`
/// ended by signal 15). Must be called inside the runtime.
pub fn shutdown_signal() -> impl std::future::Future<Output = ()> + Send + 'static {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{SignalKind, signal};
        // A handler that cannot be installed leaves that signal's default
        // action, as before; the other still drains.
        let interrupt = signal(SignalKind::interrupt()).ok();
        let terminate = signal(SignalKind::terminate()).ok();
        async move {
            let on = |s: Option<tokio::signal::unix::Signal>| async move {
                match s {
                    Some(mut s) => {
                        s.recv().await;
                    }
                    None => std::future::pending::<()>().await,
                }
            };
            tokio::select! {
                () = on(interrupt) => {},
                () = on(terminate) => {},
            }
            tracing::info!("shutdown signal received; draining");
        }
    }
    #[cfg(not(unix))]
    async {
        let _ = tokio::signal::ctrl_c().await;
        tracing::info!("shutdown signal received; draining");
    }
}

/// The whole `isnet serve`: returns an error message for the exit status.
pub fn run(
    listen: SocketAddr,
    data: &Path,
    settings: Settings,
    access: Access,
    max_store_mib: Option<u64>,
) -> Result<(), String> {
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| e.to_string())?;
    runtime.block_on(async {
        let data = data.to_path_buf();
        let state = tokio::task::spawn_blocking(move || {
            crate::service::on_rayon_pool(|| {
                open_state_with(&data, settings, access, max_store_mib.map(|m| m << 20))
            })
        })
        .await
        .map_err(|e| e.to_string())?
        .map_err(|e| e.to_string())?;
        let listener = TcpListener::bind(listen)
            .await
            .map_err(|e| format!("cannot listen on {listen}: {e}"))?;
        let addr = listener.local_addr().map_err(|e| e.to_string())?;
        // Before the URL: from the moment a client can know where the
        // server is, SIGTERM drains it.
        let shutdown = shutdown_signal();
        println!("isnet listening on http://{addr}");
        tracing::info!(%addr, "listening");
        serve_until(listener, state, shutdown)
            .await
            .map_err(|e| e.to_string())
    })
}
