//! The trainer's side of the environment servers: the Rust client's lane pool
//! ([`uavdc_client::EnvPool`]) with the CA and token this process was given (`--ca`,
//! `--token-file`).

use std::sync::Mutex;

use tracing::info;

pub use uavdc_client::{ConnectOptions, EnvPool, Finished, LaneState, RetryPolicy, StepOut};

/// The CA and token of every connection of this process, set by the command line.
static OPTIONS: Mutex<Option<ConnectOptions>> = Mutex::new(None);

fn update(
    f: impl FnOnce(ConnectOptions) -> Result<ConnectOptions, uavdc_client::Error>,
) -> anyhow::Result<()> {
    let mut o = OPTIONS
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    *o = Some(f(o.clone().unwrap_or_default())?);
    Ok(())
}

/// Trusts the CA certificate(s) in `path` (PEM) for every `https://` server of this process.
pub fn use_ca_file(path: &std::path::Path) -> anyhow::Result<()> {
    update(|o| o.with_ca_file(path)).map_err(|e| e.context("--ca"))
}

/// Reads the token the trainer sends as `authorization: Bearer <token>` from `path` (its first
/// line that is neither blank nor a `#` comment) and uses it for every server of this process.
pub fn use_token_file(path: &std::path::Path) -> anyhow::Result<()> {
    update(|o| o.with_token_file(path)).map_err(|e| e.context("--token-file"))
}

/// The options every connection of this process uses.
pub fn connect_options() -> ConnectOptions {
    OPTIONS
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
        .clone()
        .unwrap_or_default()
}

/// A tokio runtime for the gRPC client and, when no server is given, an embedded env-server.
#[derive(Debug)]
pub struct Envs {
    /// The runtime (its worker serves the embedded server).
    pub rt: tokio::runtime::Runtime,
    /// Server URLs to use.
    pub urls: Vec<String>,
    embedded: Option<uavdc_client::embedded::LocalServer>,
}

impl Envs {
    /// Uses `urls`, or starts an embedded server on 127.0.0.1:0 when empty.
    pub fn start(urls: &[String]) -> anyhow::Result<Self> {
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .enable_all()
            .build()?;
        let (urls, embedded) = if urls.is_empty() {
            let s = rt.block_on(uavdc_client::embedded::LocalServer::start())?;
            info!(url = %s.url(), "started an embedded env-server");
            (vec![s.url()], Some(s))
        } else {
            (urls.to_vec(), None)
        };
        Ok(Self { rt, urls, embedded })
    }

    /// A new group of `scenario` on these servers holding `lanes` (their seeds and histories),
    /// with the process's connection options; the pool and its first observations.
    pub fn connect(
        &self,
        scenario: uavdc_proto::v1::Scenario,
        lanes: Vec<LaneState>,
        autoreset: uavdc_proto::v1::AutoresetMode,
    ) -> anyhow::Result<(EnvPool, Vec<f32>)> {
        self.rt.block_on(EnvPool::connect(
            &self.urls,
            &connect_options(),
            scenario,
            lanes,
            autoreset,
            RetryPolicy::default(),
        ))
    }

    /// Whether the servers are one embedded here (no URL was given).
    pub fn is_embedded(&self) -> bool {
        self.embedded.is_some()
    }

    /// Stops the embedded server, if any.
    pub fn stop(mut self) {
        if let Some(s) = self.embedded.take() {
            let _ = self.rt.block_on(s.shutdown());
        }
    }
}

/// Lanes that start fresh episodes from the seeds `first_seed .. first_seed + n` (one mission
/// each, as an evaluation flies them).
pub fn fresh_lanes(first_seed: u64, n: u64) -> Vec<LaneState> {
    (0..n)
        .map(|i| LaneState {
            seed: first_seed + i,
            history: Vec::new(),
        })
        .collect()
}
