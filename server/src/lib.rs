//! The uavdc environment server: the `uavdc.v1.Env` gRPC service over the simulation core
//! ([`uavdc_sim`]), plus `grpc.health.v1`, server reflection, idle-group reclamation and graceful
//! shutdown. The server owns the world; clients only send actions.
//!
//! Layout, in the order a request flows:
//! - [`config`]: the `env-server` flags ([`ServerArgs`]), [`Limits`] and [`ServerConfig`].
//! - [`metrics`]: the tower layer that counts every call, and the Prometheus endpoint
//!   (`--metrics-addr`).
//! - [`auth`]: token authentication of `uavdc.v1.Env` (`--auth-token-file`).
//! - [`service`]: the tonic service; unary calls and the `Session` stream share its handlers.
//! - [`convert`]: wire messages ↔ simulation types (scenario, spec, step batches, metrics).
//! - [`registry`]: the live groups, the limits, the memory budget and its estimate, and the idle
//!   reaper's sweep.
//! - [`error`]: [`ServiceError`] and its one conversion into a gRPC status.
//! - [`run`] / [`serve`] / [`start`]: serve on a listener (and metrics on another) until a
//!   shutdown future resolves.
//!
//! ```no_run
//! # async fn demo() -> anyhow::Result<()> {
//! let server = uavdc_server::start("127.0.0.1:0".parse()?, Default::default()).await?;
//! println!("serving on {}", server.addr());
//! server.shutdown().await?;
//! # Ok(()) }
//! ```

pub mod auth;
pub mod config;
pub mod error;
pub mod guard;
pub mod metrics;
pub mod registry;
pub mod service;

use std::future::Future;
use std::net::SocketAddr;
use std::sync::Arc;

use futures::StreamExt;
use tokio::net::TcpListener;
use tokio_util::sync::CancellationToken;
use tracing::{error, info, warn};
use uavdc_proto::v1::env_server::EnvServer;

pub use config::{Limits, LogFormat, ServerArgs, ServerConfig, TlsFiles};
pub use error::ServiceError;
pub use registry::Registry;
pub use service::{EnvService, Shared};
/// The conversions between the messages and the simulation core's types, which moved to the
/// wire crate (`uavdc_proto::convert`); kept here under the old path.
pub use uavdc_proto::convert;

/// A server that could not start or failed while serving.
#[derive(Debug, thiserror::Error)]
pub enum ServerError {
    /// Binding the address failed.
    #[error("cannot listen on {addr}: {source}")]
    Bind {
        /// The address.
        addr: SocketAddr,
        /// The cause.
        source: std::io::Error,
    },
    /// The reflection service could not be built from the descriptor set.
    #[error("reflection: {0}")]
    Reflection(#[from] tonic_reflection::server::Error),
    /// The transport failed.
    #[error("transport: {0}")]
    Transport(#[from] tonic::transport::Error),
}

/// Serves on `listener` until `shutdown` resolves; then open streams are told `UNAVAILABLE`,
/// open calls get `config.grace_period` to finish, and whatever is left is dropped.
pub async fn run(
    listener: TcpListener,
    config: ServerConfig,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<(), ServerError> {
    serve(listener, None, config, shutdown).await
}

/// [`run`], and with `metrics` the Prometheus endpoint `GET /metrics` on that listener (plain
/// HTTP, no token), until the server stops.
pub async fn serve(
    listener: TcpListener,
    metrics: Option<TcpListener>,
    config: ServerConfig,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<(), ServerError> {
    let token = CancellationToken::new();
    let shared = Arc::new(Shared {
        registry: Registry::new(config.limits.clone()),
        shutdown: token.clone(),
        metrics: Arc::new(metrics::Metrics::new(config.limits.max_memory)),
    });
    if config.auth.is_some() {
        shared.metrics.expect_auth();
    }
    let metrics_task = metrics.map(|l| {
        let (shared, token) = (shared.clone(), token.clone());
        let render = move || shared.metrics.render(&shared.registry);
        tokio::spawn(async move {
            if let Err(e) = metrics::serve(l, render, token).await {
                error!(cause = %e, "metrics endpoint failed");
            }
        })
    });
    let max_msg = config.limits.max_message_bytes;
    let env = EnvServer::new(EnvService::new(shared.clone()))
        .max_decoding_message_size(max_msg)
        .max_encoding_message_size(max_msg);
    // Only uavdc.v1.Env needs a token; health and reflection stay open for probes and tools.
    let env = tonic::service::interceptor::InterceptedService::new(
        env,
        guard::Auth {
            tokens: config.auth.clone(),
            metrics: shared.metrics.clone(),
        },
    );
    let (health, health_service) = tonic_health::server::health_reporter();
    health.set_serving::<EnvServer<EnvService>>().await;
    // Reflection in both versions: v1, and v1alpha for grpcio-reflection's client and older tools.
    let reflection_builder = || {
        tonic_reflection::server::Builder::configure()
            .register_encoded_file_descriptor_set(uavdc_proto::FILE_DESCRIPTOR_SET)
            .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
    };
    let reflection = reflection_builder().build_v1()?;
    let reflection_v1alpha = reflection_builder().build_v1alpha()?;

    let reaper = tokio::spawn(reap_idle(
        shared.clone(),
        config.idle_timeout,
        token.clone(),
    ));
    let incoming = tokio_stream::wrappers::TcpListenerStream::new(listener).map(|conn| {
        if let Ok(c) = &conn {
            // Small request/response pairs: never wait for Nagle.
            let _ = c.set_nodelay(true);
        }
        conn
    });
    let signal = {
        let token = token.clone();
        let health = health.clone();
        async move {
            shutdown.await;
            info!("shutdown requested: draining");
            health.set_not_serving::<EnvServer<EnvService>>().await;
            // The whole server ("") drains too: probes of either name see it go.
            health
                .set_service_status("", tonic_health::ServingStatus::NotServing)
                .await;
            token.cancel();
        }
    };
    let mut builder = tonic::transport::Server::builder();
    if let Some(t) = &config.tls {
        let mut tls = tonic::transport::ServerTlsConfig::new()
            .identity(tonic::transport::Identity::from_pem(&t.cert, &t.key));
        if let Some(ca) = &t.client_ca {
            tls = tls.client_ca_root(tonic::transport::Certificate::from_pem(ca));
        }
        builder = builder.tls_config(tls)?;
    }
    // Outermost, the counting: it sees the status the client gets, rewritten below or not.
    let server = builder
        .layer(metrics::MetricsLayer(shared.metrics.clone()))
        .layer(tower::util::MapResponseLayer::new(move |r| {
            oversized_to_exhausted(r, max_msg)
        }))
        .add_service(health_service)
        .add_service(reflection)
        .add_service(reflection_v1alpha)
        .add_service(env)
        .serve_with_incoming_shutdown(incoming, signal);
    let grace = config.grace_period;
    let result = tokio::select! {
        r = server => r.map_err(ServerError::from),
        () = async { token.cancelled().await; tokio::time::sleep(grace).await } => {
            warn!(grace_s = grace.as_secs_f64(), "grace period over: dropping open connections");
            Ok(())
        }
    };
    token.cancel();
    let _ = reaper.await;
    if let Some(t) = metrics_task {
        // A scraper's keep-alive connection must not hold the exit.
        t.abort();
    }
    if let Err(e) = &result {
        error!(cause = %e, "server failed");
    }
    info!(groups = shared.registry.len(), "server stopped");
    result
}

/// tonic refuses a request over the size limit with `OUT_OF_RANGE`; the contract says a limit
/// exceeded is `RESOURCE_EXHAUSTED`, naming the limit. Rewrites exactly that trailers-only reply.
fn oversized_to_exhausted<B>(mut resp: http::Response<B>, limit: usize) -> http::Response<B> {
    let h = resp.headers();
    let is_oversized = h.get("grpc-status").is_some_and(|v| v == "11")
        && h.get("grpc-message")
            .and_then(|v| v.to_str().ok())
            .is_some_and(|m| m.contains("decoded%20message%20length%20too%20large"));
    if is_oversized {
        let h = resp.headers_mut();
        h.insert("grpc-status", http::HeaderValue::from_static("8"));
        let msg = format!(
            "request: message exceeds the server limit of {limit} bytes (--max-message-bytes)"
        );
        if let Ok(v) = http::HeaderValue::from_str(&msg.replace(' ', "%20")) {
            h.insert("grpc-message", v);
        }
    }
    resp
}

/// Closes groups idle for longer than `timeout`, checking a few times per timeout.
async fn reap_idle(shared: Arc<Shared>, timeout: std::time::Duration, token: CancellationToken) {
    let period = (timeout / 4).clamp(
        std::time::Duration::from_millis(50),
        std::time::Duration::from_secs(30),
    );
    let mut tick = tokio::time::interval(period);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        tokio::select! {
            _ = tick.tick() => {
                for id in shared.registry.reap_idle(timeout) {
                    info!(group = id, idle_s = timeout.as_secs_f64(), "closed idle group");
                }
            }
            () = token.cancelled() => return,
        }
    }
}

/// A server running in the background of the current tokio runtime.
#[derive(Debug)]
pub struct RunningServer {
    addr: SocketAddr,
    tls: bool,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    task: tokio::task::JoinHandle<Result<(), ServerError>>,
}

impl RunningServer {
    /// The bound address (the real port when 0 was asked for).
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// The URL clients connect to: `http://ADDR`, or `https://ADDR` with TLS.
    pub fn url(&self) -> String {
        let scheme = if self.tls { "https" } else { "http" };
        format!("{scheme}://{}", self.addr)
    }

    /// Shuts down gracefully and waits until the server has stopped.
    pub async fn shutdown(mut self) -> Result<(), ServerError> {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        (&mut self.task)
            .await
            .unwrap_or_else(|e| panic!("server task failed: {e}"))
    }
}

/// Binds `addr` and runs the server in the background until [`RunningServer::shutdown`] (or until
/// the handle is dropped).
pub async fn start(addr: SocketAddr, config: ServerConfig) -> Result<RunningServer, ServerError> {
    let listener = TcpListener::bind(addr)
        .await
        .map_err(|source| ServerError::Bind { addr, source })?;
    let addr = listener
        .local_addr()
        .map_err(|source| ServerError::Bind { addr, source })?;
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let tls = config.tls.is_some();
    let task = tokio::spawn(run(listener, config, async move {
        // A dropped handle stops the server too.
        let _ = stopped.await;
    }));
    Ok(RunningServer {
        addr,
        tls,
        stop: Some(stop),
        task,
    })
}
