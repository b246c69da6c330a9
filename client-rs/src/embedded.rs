//! An env-server inside the client's process (feature `embedded`).

use std::net::SocketAddr;

/// A server on `127.0.0.1:0` in this process, with the default limits; stopped by
/// [`LocalServer::shutdown`] (or with the runtime).
#[derive(Debug)]
pub struct LocalServer {
    running: uavdc_server::RunningServer,
}

impl LocalServer {
    /// Starts one on a free loopback port (call inside a Tokio runtime).
    pub async fn start() -> anyhow::Result<Self> {
        Self::start_with(
            SocketAddr::from(([127, 0, 0, 1], 0)),
            uavdc_server::ServerConfig::default(),
        )
        .await
    }

    /// Starts one on `addr` with `config`.
    pub async fn start_with(
        addr: SocketAddr,
        config: uavdc_server::ServerConfig,
    ) -> anyhow::Result<Self> {
        Ok(Self {
            running: uavdc_server::start(addr, config).await?,
        })
    }

    /// Its URL, `http://127.0.0.1:PORT`.
    pub fn url(&self) -> String {
        self.running.url()
    }

    /// Stops it and waits until it has.
    pub async fn shutdown(self) -> anyhow::Result<()> {
        Ok(self.running.shutdown().await?)
    }
}
