//! The Rust client of uavdc env-servers.
//!
//! - [`Connection`] and [`ConnectOptions`]: one server, `http://` or `https://` (a CA file or the
//!   system's roots), with the bearer token of servers started with `--auth-token-file`.
//! - [`Client`] and [`Group`]: groups of lanes stepped with unary calls.
//! - [`Session`]: the low-latency stream, with pipelined requests; its groups close with it.
//! - [`EnvPool`]: `L` lanes spread over one or many servers, with failover that rebuilds a lane
//!   exactly on another server (reset with its seed, replay its actions). Its servers may be
//!   discovered: a [`DnsTarget`] (`dns:///NAME:PORT`) stands for every address behind a name, and
//!   the pool follows the name as servers come and go.
//! - [`embedded::LocalServer`] (feature `embedded`): an env-server inside this process;
//!   [`ServerProcess`]: an `env-server` binary as a child process on a free port.
//!
//! Every group creation checks that the server speaks this crate's [`PROTOCOL_VERSION`].
//!
//! ```no_run
//! # async fn run() -> Result<(), uavdc_client::Error> {
//! use uavdc_client::{Client, ConnectOptions, pb};
//! let client = Client::connect("http://127.0.0.1:50051", &ConnectOptions::default()).await?;
//! let scenario = pb::Scenario { num_nodes: Some(10), ..Default::default() };
//! let group = client.create_group(scenario, 4, pb::AutoresetMode::AutoresetSameStep).await?;
//! let mut obs = group.reset(&[0, 1, 2, 3]).await?;
//! for _ in 0..100 {
//!     let actions: Vec<f32> = (0..4).flat_map(|_| [0.5, 20.0]).collect();
//!     obs = group.step(&actions).await?.obs;
//! }
//! # let _ = obs;
//! group.close().await
//! # }
//! ```

mod client;
mod connect;
mod discovery;
#[cfg(feature = "embedded")]
pub mod embedded;
mod pool;
mod process;
mod session;

pub use client::{Client, Group, Step};
pub use connect::{ConnectOptions, Connection, MAX_MESSAGE_BYTES};
pub use discovery::{DNS_FORMS, DnsTarget};
pub use pool::{EnvPool, Finished, LaneState, RetryPolicy, ServerState, StepOut};
pub use process::{LISTENING, ServerProcess};
pub use session::{Session, SessionGroup};
pub use uavdc_proto::PROTOCOL_VERSION;
pub use uavdc_proto::convert::{pack_f32, unpack_f32};
/// The wire messages.
pub use uavdc_proto::v1 as pb;

use std::path::PathBuf;

/// What can go wrong talking to a server.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A URL this client cannot use.
    #[error("server URL {url:?}: {why}")]
    Url {
        /// The URL given.
        url: String,
        /// Why.
        why: String,
    },
    /// A `dns:` target whose name could not be resolved, or resolved to no address.
    #[error("{target}: {why}")]
    Resolve {
        /// The target given.
        target: String,
        /// Why.
        why: String,
    },
    /// The server could not be reached.
    #[error("cannot connect to {url}: {why}")]
    Connect {
        /// The server.
        url: String,
        /// The transport's reason.
        why: String,
    },
    /// A file the options name could not be used.
    #[error("{what} {}: {why}", path.display())]
    File {
        /// Which file (`CA file`, `token file`).
        what: &'static str,
        /// Its path.
        path: PathBuf,
        /// Why.
        why: String,
    },
    /// A token a header cannot carry.
    #[error("token: {0}")]
    Token(String),
    /// The server speaks another protocol version.
    #[error(
        "{url} speaks uavdc protocol version {server}, this client version {client}: use a client and a server of the same release"
    )]
    Protocol {
        /// The server.
        url: String,
        /// Its version.
        server: u32,
        /// This crate's.
        client: u32,
    },
    /// The server refused or failed a call (on the stream: its in-band error).
    #[error("{}: {}", .0.code(), .0.message())]
    Status(#[from] tonic::Status),
    /// A reply that does not fit its request.
    #[error("malformed reply: {0}")]
    Reply(String),
}

/// Refuses a group whose spec reports another protocol version than this crate's.
pub fn check_protocol(url: &str, spec: &pb::EnvSpec) -> Result<(), Error> {
    if spec.protocol_version == PROTOCOL_VERSION {
        Ok(())
    } else {
        Err(Error::Protocol {
            url: url.to_owned(),
            server: spec.protocol_version,
            client: PROTOCOL_VERSION,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn another_protocol_version_is_refused_naming_both() {
        let spec = pb::EnvSpec {
            protocol_version: PROTOCOL_VERSION + 1,
            ..Default::default()
        };
        let e = check_protocol("http://h:1", &spec).unwrap_err().to_string();
        assert!(
            e.contains(&format!("version {}", PROTOCOL_VERSION + 1))
                && e.contains(&format!("client version {PROTOCOL_VERSION}"))
                && e.contains("http://h:1"),
            "{e}"
        );
        let ok = pb::EnvSpec {
            protocol_version: PROTOCOL_VERSION,
            ..Default::default()
        };
        assert!(check_protocol("http://h:1", &ok).is_ok());
    }

    #[test]
    fn urls_and_tokens_are_checked_before_any_call() {
        let o = ConnectOptions::default();
        let e = Connection::lazy("127.0.0.1:50051", &o)
            .unwrap_err()
            .to_string();
        assert!(e.contains("http://HOST:PORT"), "{e}");
        let e = ConnectOptions::default()
            .with_token("has space")
            .unwrap_err()
            .to_string();
        assert!(e.contains("printable ASCII"), "{e}");
    }
}
