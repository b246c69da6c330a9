//! Prometheus metrics (`--metrics-addr`): what the server counts, and the plain-HTTP endpoint that
//! serves it at `/metrics` in the OpenMetrics text format (which Prometheus scrapes natively),
//! without a token, like health.
//!
//! Calls are counted in one place, [`MetricsLayer`], a tower layer around the whole gRPC server:
//! it reads the status every `uavdc.v1.Env` call ends with on the wire (the trailers, or the
//! headers of a trailers-only reply), so refusals by the token check, by tonic's size limits and
//! by the handlers are all counted with the code the client sees. Requests on a `Session` stream
//! are answered in-band, so [`Session`](crate::service) counts them itself, as `Session/<call>`.
//! Groups, lanes, shared maps and the memory estimate are read from the
//! [`Registry`](crate::Registry) when scraped.
//!
//! | metric | type | labels | |
//! | --- | --- | --- | --- |
//! | `uavdc_calls_total` | counter | `method`, `code` | finished calls of `uavdc.v1.Env` |
//! | `uavdc_call_duration_seconds` | histogram | `method` | their latency, request to status |
//! | `uavdc_lane_steps_total` | counter | | lanes stepped by successful `Step`s |
//! | `uavdc_groups` | gauge | | live groups |
//! | `uavdc_lanes` | gauge | | lanes of the live groups |
//! | `uavdc_sessions` | gauge | | open `Session` streams |
//! | `uavdc_memory_estimate_bytes` | gauge | | estimated bytes of the live groups |
//! | `uavdc_shared_maps` | gauge | | live worlds (map and LoS index), one per distinct scenario |
//! | `uavdc_memory_budget_bytes` | gauge | | `--max-memory`; absent without a budget |
//! | `uavdc_auth_failures_total` | counter | `reason` | calls refused by the token check |
//!
//! `method` is the `uavdc.v1.Env` method (`CreateGroup`, `Reset`, `Step`, `Describe`, `Close`,
//! `Session`; `unknown` for any other name under the service), or `Session/<call>` for a request
//! on a stream (`Session/CreateGroup` … `Session/Close`, `Session/Ping`, and `Session/Empty` for
//! one that carries no call). A `Session` stream itself is counted once, when it ends, with the
//! status it ends with; its lifetime is not a latency and is left out of the histogram. `code` is
//! the gRPC code's canonical name (`OK`, `INVALID_ARGUMENT`, `UNAUTHENTICATED`, …); a call whose
//! reply ended without a status (the client went away) counts as `CANCELLED`. `reason` is
//! `missing` (no `authorization`), `malformed` (not `Bearer <token>`) or `wrong` (not a token of
//! the file).

use std::future::Future;
use std::net::SocketAddr;
use std::pin::Pin;
use std::sync::Arc;
use std::task::{Context, Poll};
use std::time::Instant;

use http_body_util::BodyExt;
use prometheus_client::encoding::EncodeLabelSet;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::Histogram;
use prometheus_client::registry::Unit;
use tokio::net::TcpListener;
use tokio_util::sync::CancellationToken;

use crate::registry::Registry;

/// Upper bounds of the latency buckets, seconds: 50 µs to 10 s in 1-2.5-5 steps.
pub const LATENCY_BUCKETS: [f64; 17] = [
    50e-6, 100e-6, 250e-6, 500e-6, 1e-3, 2.5e-3, 5e-3, 10e-3, 25e-3, 50e-3, 100e-3, 250e-3, 500e-3,
    1.0, 2.5, 5.0, 10.0,
];

/// The content type of the scrape reply.
pub const CONTENT_TYPE: &str = "application/openmetrics-text; version=1.0.0; charset=utf-8";

/// The canonical names of the gRPC codes, by number.
const CODE_NAMES: [&str; 17] = [
    "OK",
    "CANCELLED",
    "UNKNOWN",
    "INVALID_ARGUMENT",
    "DEADLINE_EXCEEDED",
    "NOT_FOUND",
    "ALREADY_EXISTS",
    "PERMISSION_DENIED",
    "RESOURCE_EXHAUSTED",
    "FAILED_PRECONDITION",
    "ABORTED",
    "OUT_OF_RANGE",
    "UNIMPLEMENTED",
    "INTERNAL",
    "UNAVAILABLE",
    "DATA_LOSS",
    "UNAUTHENTICATED",
];

/// The canonical name of `code` (`INVALID_ARGUMENT`).
pub fn code_name(code: tonic::Code) -> &'static str {
    CODE_NAMES.get(code as usize).copied().unwrap_or("UNKNOWN")
}

/// Labels of `uavdc_calls_total`.
#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct CallLabels {
    method: &'static str,
    code: &'static str,
}

/// Labels of `uavdc_call_duration_seconds`.
#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct MethodLabels {
    method: &'static str,
}

/// Labels of `uavdc_auth_failures_total`.
#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct ReasonLabels {
    reason: &'static str,
}

fn latency_histogram() -> Histogram {
    Histogram::new(LATENCY_BUCKETS)
}

/// Everything the server counts; shared by the layer, the service, the token check and the
/// endpoint.
#[derive(Debug)]
pub struct Metrics {
    registry: prometheus_client::registry::Registry,
    calls: Family<CallLabels, Counter>,
    latency: Family<MethodLabels, Histogram, fn() -> Histogram>,
    lane_steps: Counter,
    sessions: Gauge,
    groups: Gauge,
    lanes: Gauge,
    memory: Gauge,
    maps: Gauge,
    auth_failures: Family<ReasonLabels, Counter>,
}

impl Metrics {
    /// The metrics of a server whose memory budget is `budget` (`--max-memory`; None: none, and
    /// then `uavdc_memory_budget_bytes` is not exported).
    pub fn new(budget: Option<u64>) -> Self {
        let mut registry = prometheus_client::registry::Registry::with_prefix("uavdc");
        let calls = Family::<CallLabels, Counter>::default();
        registry.register(
            "calls",
            "Finished calls of uavdc.v1.Env by method and gRPC status code; requests on a Session stream count as Session/<call>, the stream itself once when it ends",
            calls.clone(),
        );
        let latency = Family::<MethodLabels, Histogram, fn() -> Histogram>::new_with_constructor(
            latency_histogram,
        );
        registry.register_with_unit(
            "call_duration",
            "Latency of uavdc.v1.Env calls by method, from the request's arrival to its status (Session streams themselves excluded)",
            Unit::Seconds,
            latency.clone(),
        );
        let lane_steps = Counter::default();
        registry.register(
            "lane_steps",
            "Lanes stepped by successful Step calls, unary and on Session streams",
            lane_steps.clone(),
        );
        let groups = Gauge::default();
        registry.register("groups", "Live groups", groups.clone());
        let lanes = Gauge::default();
        registry.register("lanes", "Lanes of the live groups", lanes.clone());
        let sessions = Gauge::default();
        registry.register("sessions", "Open Session streams", sessions.clone());
        let memory = Gauge::default();
        registry.register_with_unit(
            "memory_estimate",
            "Estimated bytes held by the live groups and those being built (what --max-memory counts)",
            Unit::Bytes,
            memory.clone(),
        );
        let maps = Gauge::default();
        registry.register(
            "shared_maps",
            "Live built worlds (map, LoS index, nodes), each shared by every live group on its scenario",
            maps.clone(),
        );
        if let Some(b) = budget {
            let g: Gauge = Gauge::default();
            g.set(i64::try_from(b).unwrap_or(i64::MAX));
            registry.register_with_unit(
                "memory_budget",
                "The memory budget of all live groups (--max-memory); absent when there is none",
                Unit::Bytes,
                g,
            );
        }
        let auth_failures = Family::<ReasonLabels, Counter>::default();
        registry.register(
            "auth_failures",
            "uavdc.v1.Env calls refused by the token check (--auth-token-file), by reason: missing, malformed or wrong",
            auth_failures.clone(),
        );
        Self {
            registry,
            calls,
            latency,
            lane_steps,
            sessions,
            groups,
            lanes,
            memory,
            maps,
            auth_failures,
        }
    }

    /// Counts a finished call of `method` with `code`, and its latency unless it is a stream.
    pub fn call(&self, method: &'static str, code: tonic::Code, elapsed_s: Option<f64>) {
        self.calls
            .get_or_create(&CallLabels {
                method,
                code: code_name(code),
            })
            .inc();
        if let Some(s) = elapsed_s {
            self.latency
                .get_or_create(&MethodLabels { method })
                .observe(s);
        }
    }

    /// Exports every `uavdc_auth_failures_total` reason at 0 from the start (for a server with
    /// tokens), so that rates over them work before the first refusal.
    pub fn expect_auth(&self) {
        for reason in crate::auth::Refusal::ALL {
            let _ = self.auth_failures.get_or_create(&ReasonLabels {
                reason: reason.reason(),
            });
        }
    }

    /// Counts `lanes` lanes stepped.
    pub fn lane_steps(&self, lanes: usize) {
        self.lane_steps.inc_by(lanes as u64);
    }

    /// A `Session` stream opened.
    pub fn session_opened(&self) {
        self.sessions.inc();
    }

    /// A `Session` stream ended.
    pub fn session_closed(&self) {
        self.sessions.dec();
    }

    /// Counts a call refused by the token check for `reason`.
    pub fn auth_failure(&self, reason: &'static str) {
        self.auth_failures
            .get_or_create(&ReasonLabels { reason })
            .inc();
    }

    /// The exposition, with the gauges read from `registry` now.
    pub fn render(&self, registry: &Registry) -> String {
        let clamp = |v: u64| i64::try_from(v).unwrap_or(i64::MAX);
        self.groups.set(clamp(registry.len() as u64));
        self.lanes.set(clamp(registry.live_lanes() as u64));
        self.memory.set(clamp(registry.live_bytes()));
        self.maps.set(clamp(registry.live_maps() as u64));
        let mut out = String::new();
        // Writing into a String cannot fail.
        let _ = prometheus_client::encoding::text::encode(&mut out, &self.registry);
        out
    }
}

/// The `uavdc.v1.Env` method a request path names, as a label; None for other services.
fn env_method(path: &str) -> Option<&'static str> {
    let name = path.strip_prefix("/uavdc.v1.Env/")?;
    Some(match name {
        "CreateGroup" => "CreateGroup",
        "Reset" => "Reset",
        "Step" => "Step",
        "Describe" => "Describe",
        "Close" => "Close",
        "Session" => "Session",
        // A label per name a client makes up would let it grow the series without bound.
        _ => "unknown",
    })
}

/// The `grpc-status` of a header map (headers of a trailers-only reply, or trailers).
fn status_of(headers: &http::HeaderMap) -> Option<tonic::Code> {
    let v = headers
        .get("grpc-status")?
        .to_str()
        .ok()?
        .parse::<i32>()
        .ok()?;
    Some(tonic::Code::from_i32(v))
}

/// A call in flight: counted once, when its status is seen or, failing that, when its reply is
/// dropped (as `CANCELLED`).
struct InFlight {
    metrics: Arc<Metrics>,
    method: &'static str,
    start: Instant,
    done: bool,
}

impl InFlight {
    fn finish(&mut self, code: tonic::Code) {
        if std::mem::replace(&mut self.done, true) {
            return;
        }
        let elapsed = (self.method != "Session").then(|| self.start.elapsed().as_secs_f64());
        self.metrics.call(self.method, code, elapsed);
    }
}

impl Drop for InFlight {
    fn drop(&mut self) {
        self.finish(tonic::Code::Cancelled);
    }
}

/// The tower layer that counts every `uavdc.v1.Env` call; put it outermost, so that it sees the
/// status the client gets.
#[derive(Clone, Debug)]
pub struct MetricsLayer(pub Arc<Metrics>);

impl<S> tower::Layer<S> for MetricsLayer {
    type Service = MetricsService<S>;

    fn layer(&self, inner: S) -> Self::Service {
        MetricsService {
            inner,
            metrics: self.0.clone(),
        }
    }
}

/// The service [`MetricsLayer`] makes.
#[derive(Clone, Debug)]
pub struct MetricsService<S> {
    inner: S,
    metrics: Arc<Metrics>,
}

impl<S, ReqBody, ResBody> tower::Service<http::Request<ReqBody>> for MetricsService<S>
where
    S: tower::Service<http::Request<ReqBody>, Response = http::Response<ResBody>>,
    S::Future: Send + 'static,
    ResBody: tonic::codegen::Body<Data = bytes::Bytes> + Send + 'static,
    ResBody::Error: Into<tonic::codegen::StdError>,
{
    type Response = http::Response<tonic::body::Body>;
    type Error = S::Error;
    type Future = Pin<Box<dyn Future<Output = Result<Self::Response, S::Error>> + Send>>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, req: http::Request<ReqBody>) -> Self::Future {
        let method = env_method(req.uri().path());
        let start = Instant::now();
        let metrics = self.metrics.clone();
        let reply = self.inner.call(req);
        Box::pin(async move {
            let resp = reply.await?;
            let Some(method) = method else {
                return Ok(resp.map(tonic::body::Body::new));
            };
            let mut call = InFlight {
                metrics,
                method,
                start,
                done: false,
            };
            if let Some(code) = status_of(resp.headers()) {
                // Trailers-only: the status is already known.
                call.finish(code);
            }
            Ok(resp.map(|body| {
                tonic::body::Body::new(body.map_frame(move |frame| {
                    if let Some(code) = frame.trailers_ref().and_then(status_of) {
                        call.finish(code);
                    }
                    frame
                }))
            }))
        })
    }
}

/// Serves `GET /metrics` on `listener` until `token` is cancelled, not behind the token check:
/// each scrape's body is `render()` (the server's [`Metrics::render`] of its registry).
pub async fn serve(
    listener: TcpListener,
    render: impl Fn() -> String + Clone + Send + Sync + 'static,
    token: CancellationToken,
) -> std::io::Result<()> {
    let app = axum::Router::new().route(
        "/metrics",
        axum::routing::get(move || {
            let body = render();
            async move { ([(http::header::CONTENT_TYPE, CONTENT_TYPE)], body) }
        }),
    );
    axum::serve(listener, app)
        .with_graceful_shutdown(token.cancelled_owned())
        .await
}

/// Binds `addr` for [`serve`]; the error names the flag.
pub async fn bind(addr: SocketAddr) -> Result<TcpListener, String> {
    TcpListener::bind(addr)
        .await
        .map_err(|e| format!("--metrics-addr {addr}: cannot listen: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_have_their_canonical_names_and_paths_their_methods() {
        assert_eq!(code_name(tonic::Code::Ok), "OK");
        assert_eq!(code_name(tonic::Code::InvalidArgument), "INVALID_ARGUMENT");
        assert_eq!(code_name(tonic::Code::Unauthenticated), "UNAUTHENTICATED");
        assert_eq!(code_name(tonic::Code::DataLoss), "DATA_LOSS");
        assert_eq!(env_method("/uavdc.v1.Env/Step"), Some("Step"));
        assert_eq!(env_method("/uavdc.v1.Env/Session"), Some("Session"));
        assert_eq!(env_method("/uavdc.v1.Env/Nope"), Some("unknown"));
        assert_eq!(env_method("/grpc.health.v1.Health/Check"), None);
    }
}
