//! `GET /metrics` (API.md "Monitoring"): the Prometheus text exposition,
//! written by the `prometheus` crate.
//!
//! Two kinds of series. The service's own: a request counter and a latency
//! histogram by method, matched route template (`/v1/networks/{network}/
//! traverses`, never the raw path, so that ids cannot blow up the label
//! space; `unmatched` for 404s of no route) and status, kept in the
//! [`Metrics`] of the app (one per server, not process-global, so that two
//! servers in one process keep apart). And per network (label `network`),
//! the quality summary as gauges, read from each network's published state
//! at scrape time into a fresh registry: a scrape never shows a value the
//! network no longer has (a sigma0^2 that turned null disappears instead of
//! staying at its last number).

use super::{ApiError, AppState};
use crate::service::served::ServedNetwork;
use axum::Router;
use axum::extract::{MatchedPath, Request, State};
use axum::http::{Method, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use prometheus::{Encoder, GaugeVec, HistogramOpts, HistogramVec, IntCounterVec, Opts, Registry};
use std::time::Instant;

/// Upper bounds of the latency buckets, seconds: reads take milliseconds,
/// a traverse on a national network about a second, a batch re-solve up to
/// the request time limit (120 s by default).
pub const LATENCY_BUCKETS_S: [f64; 15] = [
    0.001, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0, 120.0,
];

/// The service's request metrics.
#[derive(Debug)]
pub struct Metrics {
    /// Holds the two series below.
    registry: Registry,
    /// `isnet_http_requests_total{method, route, status}`.
    requests: IntCounterVec,
    /// `isnet_http_request_duration_seconds{method, route, status}`.
    latency: HistogramVec,
}

const REQUEST_LABELS: [&str; 3] = ["method", "route", "status"];

impl Metrics {
    /// Empty series, registered.
    pub fn new() -> Self {
        let requests = IntCounterVec::new(
            Opts::new(
                "isnet_http_requests_total",
                "HTTP requests answered, by method, route template and status.",
            ),
            &REQUEST_LABELS,
        )
        .expect("valid metric");
        let latency = HistogramVec::new(
            HistogramOpts::new(
                "isnet_http_request_duration_seconds",
                "Time from a request's arrival to its answer, by method, route template and status.",
            )
            .buckets(LATENCY_BUCKETS_S.to_vec()),
            &REQUEST_LABELS,
        )
        .expect("valid metric");
        let registry = Registry::new();
        registry
            .register(Box::new(requests.clone()))
            .expect("registered once");
        registry
            .register(Box::new(latency.clone()))
            .expect("registered once");
        Self {
            registry,
            requests,
            latency,
        }
    }

    /// Counts one answered request.
    pub fn observe(&self, method: &str, route: &str, status: u16, seconds: f64) {
        let status = status.to_string();
        let labels = [method, route, status.as_str()];
        self.requests.with_label_values(&labels).inc();
        self.latency.with_label_values(&labels).observe(seconds);
    }

    /// The exposition of the request series and of the quality gauges of
    /// `networks`.
    pub fn render(&self, networks: &[std::sync::Arc<ServedNetwork>]) -> Result<String, ApiError> {
        let mut families = network_gauges(networks)
            .map_err(ApiError::internal)?
            .gather();
        families.extend(self.registry.gather());
        let mut out = Vec::new();
        prometheus::TextEncoder::new()
            .encode(&families, &mut out)
            .map_err(ApiError::internal)?;
        String::from_utf8(out).map_err(ApiError::internal)
    }
}

impl Default for Metrics {
    fn default() -> Self {
        Self::new()
    }
}

/// The per-network gauges of API.md, in a registry of their own.
fn network_gauges(networks: &[std::sync::Arc<ServedNetwork>]) -> prometheus::Result<Registry> {
    let registry = Registry::new();
    let gauge = |name: &str, help: &str| -> prometheus::Result<GaugeVec> {
        let g = GaugeVec::new(Opts::new(name, help), &["network"])?;
        registry.register(Box::new(g.clone()))?;
        Ok(g)
    };
    let revision = gauge("isnet_revision", "The network's revision.")?;
    let traverses = gauge("isnet_traverses", "Traverses in the network.")?;
    let stations = gauge("isnet_stations", "Stations in the solution.")?;
    let dof = gauge("isnet_dof", "Degrees of freedom n1 + n2 - u.")?;
    let vtpv = gauge("isnet_vtpv", "Weighted sum of squared residuals v'Pv.")?;
    let sigma0 = gauge(
        "isnet_sigma0_squared",
        "A posteriori variance of unit weight (absent without redundancy).",
    )?;
    let global = gauge(
        "isnet_global_test_passed",
        "1 when the global chi-square test of v'Pv passes, else 0.",
    )?;
    let max_w = gauge(
        "isnet_max_abs_w",
        "The largest standardized residual |w| (absent when no observation is controlled).",
    )?;
    let max_sigma = gauge(
        "isnet_max_station_sigma_meters",
        "The largest station sigma, north or east, metres.",
    )?;
    let innovation = gauge(
        "isnet_last_innovation_p_value",
        "p-value of the innovation test of the latest traverse still in the network.",
    )?;
    for snap in networks {
        let net = &snap.network;
        let q = &snap.quality;
        let name = [net.name()];
        revision.with_label_values(&name).set(q.revision as f64);
        traverses.with_label_values(&name).set(q.traverses as f64);
        stations.with_label_values(&name).set(q.stations as f64);
        dof.with_label_values(&name).set(q.dof as f64);
        vtpv.with_label_values(&name).set(q.vtpv);
        if let Some(s) = q.sigma0_squared {
            sigma0.with_label_values(&name).set(s);
        }
        global
            .with_label_values(&name)
            .set(f64::from(u8::from(q.global_test.passed)));
        if let Some(w) = &q.max_abs_w {
            max_w.with_label_values(&name).set(w.value);
        }
        if let Some(h) = snap.history.last() {
            max_sigma
                .with_label_values(&name)
                .set(h.max_station_sigma_m);
        }
        let last = net.traverses().last().and_then(|t| net.record(&t.id));
        if let Some(r) = last {
            innovation
                .with_label_values(&name)
                .set(r.arrival.innovation.p_value);
        }
    }
    Ok(registry)
}

/// Routes of this module.
pub fn router() -> Router<AppState> {
    Router::new().route("/metrics", get(metrics))
}

#[tracing::instrument(skip(state))]
async fn metrics(State(state): State<AppState>) -> Result<Response, ApiError> {
    let text = state.metrics().render(&state.snapshots())?;
    Ok(([(header::CONTENT_TYPE, prometheus::TEXT_FORMAT)], text).into_response())
}

/// The middleware that counts every request with its route template,
/// status and time.
pub async fn track(State(state): State<AppState>, req: Request, next: Next) -> Response {
    let started = Instant::now();
    // Methods outside the standard set would be a label a client can
    // make up at will.
    let method = match *req.method() {
        Method::GET
        | Method::HEAD
        | Method::POST
        | Method::PUT
        | Method::DELETE
        | Method::PATCH
        | Method::OPTIONS => req.method().as_str().to_string(),
        _ => "other".to_string(),
    };
    let route = req
        .extensions()
        .get::<MatchedPath>()
        .map_or_else(|| "unmatched".to_string(), |p| p.as_str().to_string());
    let response = next.run(req).await;
    state.metrics().observe(
        &method,
        &route,
        response.status().as_u16(),
        started.elapsed().as_secs_f64(),
    );
    response
}
