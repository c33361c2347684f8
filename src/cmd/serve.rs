//! `isnet serve`: the REST service ([`crate::http::server`]) with the settings of
//! the command line.

use super::{Failure, read_token};
use crate::core::solution::Engine;
use crate::http::Settings;
use crate::http::auth::Access;
use crate::service::snapshot::SnapshotPolicy;
use std::path::PathBuf;
use std::time::Duration;

/// Options of `isnet serve`.
#[derive(Debug, clap::Args)]
pub struct ServeArgs {
    /// Address to listen on (loopback by default).
    #[arg(long, default_value = "127.0.0.1:8080")]
    pub listen: std::net::SocketAddr,
    /// Data directory of the store.
    #[arg(long, default_value = "./isnet-data")]
    pub data: PathBuf,
    /// Largest request body, bytes.
    #[arg(long, default_value_t = Settings::default().body_bytes)]
    pub max_body_bytes: usize,
    /// Most points in one traverse.
    #[arg(long, default_value_t = Settings::default().max_points)]
    pub max_points: usize,
    /// Most networks on the server.
    #[arg(long, default_value_t = Settings::default().max_networks)]
    pub max_networks: usize,
    /// Longest time a request may take, seconds.
    #[arg(long, default_value_t = Settings::default().request_timeout.as_secs())]
    pub request_timeout_s: u64,
    /// Most writes that may wait for one network before 503.
    #[arg(long, default_value_t = Settings::default().max_pending_writes)]
    pub max_pending_writes: usize,
    /// Largest size of the store, MiB (writes past it get 503).
    #[arg(long)]
    pub max_store_mib: Option<u64>,
    /// File holding the bearer token for writes (instead of ISNET_TOKEN).
    #[arg(long)]
    pub token_file: Option<PathBuf>,
    /// Require the token for reads too.
    #[arg(long)]
    pub protect_reads: bool,
    /// Engine of the networks: `auto` (dense, then Helmert blocks from
    /// 1000 parameters), `dense` or `blocked`.
    #[arg(long, default_value = "auto")]
    pub engine: Engine,
    /// Millimetres, at least 0.001: after every change, each network is
    /// relinearized (DESIGN.md 5a) until the error the last step leaves is
    /// predicted below 5 % of this (the first step is the last when it
    /// moves no station and no adjusted observation by more than this), so
    /// the default keeps the solution within micrometres of the batch one.
    /// Below 0.001 mm a step's rounding floor would keep the rule from
    /// ever being met.
    #[arg(long, default_value_t = crate::core::relinearization::DEFAULT_TOLERANCE_M * 1e3, value_parser = tolerance_mm)]
    pub relinearization_tolerance_mm: f64,
    /// Snapshot a network after this many journal entries at most
    /// (0: no snapshots, every restart replays whole journals).
    #[arg(long, default_value_t = SnapshotPolicy::default().every)]
    pub snapshot_every: usize,
    /// Snapshot a network once the entries since its last snapshot took
    /// this long to apply (about what a restart would replay), ms.
    #[arg(long, default_value_t = SnapshotPolicy::default().after.as_millis() as u64)]
    pub snapshot_after_ms: u64,
}

/// Starts logging, reads the token and serves until a shutdown signal.
pub fn run(args: &ServeArgs) -> Result<(), Failure> {
    crate::telemetry::init();
    let access = access(args)?;
    crate::http::server::run(
        args.listen,
        &args.data,
        settings(args),
        access,
        args.max_store_mib,
    )
    .map_err(Failure::failed)
}

/// The server's settings from the options.
fn settings(args: &ServeArgs) -> Settings {
    Settings {
        body_bytes: args.max_body_bytes,
        max_points: args.max_points,
        max_networks: args.max_networks,
        request_timeout: Duration::from_secs(args.request_timeout_s),
        max_pending_writes: args.max_pending_writes,
        engine: args.engine,
        relinearization_tolerance_m: args.relinearization_tolerance_mm * 1e-3,
        snapshots: SnapshotPolicy {
            every: args.snapshot_every,
            after: Duration::from_millis(args.snapshot_after_ms),
            ..Default::default()
        },
    }
}

/// Who may do what: the token (a bad token file is bad input) and whether
/// reads need it too.
fn access(args: &ServeArgs) -> Result<Access, Failure> {
    let token = read_token(args.token_file.as_deref())?;
    if args.protect_reads && token.is_none() {
        return Err(Failure::input(
            "--protect-reads needs a token (ISNET_TOKEN or --token-file)",
        ));
    }
    Ok(Access {
        token,
        protect_reads: args.protect_reads,
    })
}

/// A positive, finite number of millimetres.
fn tolerance_mm(s: &str) -> Result<f64, String> {
    let min = crate::core::relinearization::MIN_TOLERANCE_M * 1e3;
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v >= min => Ok(v),
        _ => Err(format!(
            "`{s}` is not a number of millimetres of at least {min} (below it no relinearization step can meet the stopping rule)"
        )),
    }
}
