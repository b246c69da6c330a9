//! Connections: the URL forms, TLS and the bearer token.

use std::path::Path;
use std::time::Duration;

use tonic::metadata::AsciiMetadataValue;
use tonic::transport::{Certificate, Channel, ClientTlsConfig, Endpoint};
use uavdc_proto::v1::env_client::EnvClient;

use crate::Error;

/// Largest message a client sends or accepts (a large city's `Describe` is tens of MB).
pub const MAX_MESSAGE_BYTES: usize = 256 << 20;

/// How a client reaches its servers: the CA it trusts for `https://` URLs and the token it sends.
#[derive(Clone, Debug)]
pub struct ConnectOptions {
    /// PEM certificate(s) trusted for `https://` servers; `None`: the system's roots.
    pub ca_pem: Option<Vec<u8>>,
    /// Sent as `authorization: Bearer <token>` on every call, for servers started with
    /// `--auth-token-file`.
    pub token: Option<String>,
    /// Deadline of a TCP (and TLS) connect.
    pub connect_timeout: Duration,
    /// Deadline of one call; `None`: none.
    pub call_timeout: Option<Duration>,
}

impl Default for ConnectOptions {
    fn default() -> Self {
        Self {
            ca_pem: None,
            token: None,
            connect_timeout: Duration::from_secs(5),
            call_timeout: Some(Duration::from_secs(60)),
        }
    }
}

impl ConnectOptions {
    /// Trusts the PEM certificate(s) in `path` for `https://` servers.
    pub fn with_ca_file(mut self, path: &Path) -> Result<Self, Error> {
        let pem = std::fs::read(path).map_err(|e| Error::File {
            what: "CA file",
            path: path.to_owned(),
            why: e.to_string(),
        })?;
        if !String::from_utf8_lossy(&pem).contains("-----BEGIN CERTIFICATE-----") {
            return Err(Error::File {
                what: "CA file",
                path: path.to_owned(),
                why: "no PEM certificate in it".into(),
            });
        }
        self.ca_pem = Some(pem);
        Ok(self)
    }

    /// Sends the token in `path`: its first line that is neither blank nor a `#` comment (the
    /// format of the server's `--auth-token-file`).
    pub fn with_token_file(self, path: &Path) -> Result<Self, Error> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::File {
            what: "token file",
            path: path.to_owned(),
            why: e.to_string(),
        })?;
        let token = uavdc_proto::auth::token_lines(&text)
            .next()
            .ok_or_else(|| Error::File {
                what: "token file",
                path: path.to_owned(),
                why: "holds no token".into(),
            })?
            .to_owned();
        self.with_token(token).map_err(|e| match e {
            Error::Token(why) => Error::File {
                what: "token file",
                path: path.to_owned(),
                why,
            },
            e => e,
        })
    }

    /// Sends `token` (printable ASCII without spaces).
    pub fn with_token(mut self, token: impl Into<String>) -> Result<Self, Error> {
        let token = token.into();
        if token.is_empty() || !uavdc_proto::auth::is_header_safe(token.as_bytes()) {
            return Err(Error::Token(
                "the token has a character a header cannot carry (printable ASCII without spaces only)"
                    .into(),
            ));
        }
        self.token = Some(token);
        Ok(self)
    }

    pub(crate) fn authorization(&self) -> Option<AsciiMetadataValue> {
        // Checked by `with_token`; a token set directly that a header cannot carry is not sent,
        // and the server answers UNAUTHENTICATED naming the missing header.
        self.token
            .as_ref()
            .and_then(|t| format!("Bearer {t}").parse().ok())
    }
}

/// One server: its URL, its lazily connected channel and what every request carries.
#[derive(Clone, Debug)]
pub struct Connection {
    url: String,
    client: EnvClient<Channel>,
    authorization: Option<AsciiMetadataValue>,
    call_timeout: Option<Duration>,
}

impl Connection {
    /// A connection to `url` (`http://HOST:PORT` or `https://HOST:PORT`) that connects on first
    /// use and reconnects after a failure. A `dns:` target is refused (it names many servers:
    /// [`crate::EnvPool`] takes it).
    pub fn lazy(url: &str, opts: &ConnectOptions) -> Result<Self, Error> {
        Self::lazy_as(url, None, opts)
    }

    /// [`Connection::lazy`], with an `https://` server's certificate checked against
    /// `tls_domain` instead of the URL's host (a server found through a `dns+https:` target is
    /// reached at its IP address but certified for the name).
    pub(crate) fn lazy_as(
        url: &str,
        tls_domain: Option<&str>,
        opts: &ConnectOptions,
    ) -> Result<Self, Error> {
        Ok(Self {
            url: url.to_owned(),
            client: client(endpoint(url, tls_domain, opts)?.connect_lazy()),
            authorization: opts.authorization(),
            call_timeout: opts.call_timeout,
        })
    }

    /// A connection to `url`, connected now: an unreachable server is an error here.
    pub async fn connect(url: &str, opts: &ConnectOptions) -> Result<Self, Error> {
        let channel = endpoint(url, None, opts)?
            .connect()
            .await
            .map_err(|e| Error::Connect {
                url: url.to_owned(),
                why: error_chain(&e),
            })?;
        Ok(Self {
            url: url.to_owned(),
            client: client(channel),
            authorization: opts.authorization(),
            call_timeout: opts.call_timeout,
        })
    }

    /// The server's URL.
    pub fn url(&self) -> &str {
        &self.url
    }

    /// The generated client, for calls this crate does not wrap. Its requests carry no token:
    /// build them with [`Connection::request`].
    pub fn raw(&self) -> EnvClient<Channel> {
        self.client.clone()
    }

    /// `msg` as a request with the token and the call deadline.
    pub fn request<T>(&self, msg: T) -> tonic::Request<T> {
        let mut r = tonic::Request::new(msg);
        if let Some(t) = self.call_timeout {
            r.set_timeout(t);
        }
        if let Some(a) = &self.authorization {
            r.metadata_mut().insert("authorization", a.clone());
        }
        r
    }
}

fn client(channel: Channel) -> EnvClient<Channel> {
    EnvClient::new(channel)
        .max_decoding_message_size(MAX_MESSAGE_BYTES)
        .max_encoding_message_size(MAX_MESSAGE_BYTES)
}

fn endpoint(url: &str, tls_domain: Option<&str>, opts: &ConnectOptions) -> Result<Endpoint, Error> {
    let bad = |why: String| Error::Url {
        url: url.to_owned(),
        why,
    };
    if crate::DnsTarget::is_dns(url) {
        return Err(bad(
            "a dns: target stands for every server behind a name: give it to EnvPool, or list its servers with DnsTarget::resolve".into(),
        ));
    }
    if !(url.starts_with("http://") || url.starts_with("https://")) {
        return Err(bad("expected http://HOST:PORT or https://HOST:PORT".into()));
    }
    let mut ep = Endpoint::from_shared(url.to_owned())
        .map_err(|e| bad(e.to_string()))?
        .connect_timeout(opts.connect_timeout)
        .tcp_nodelay(true);
    if url.starts_with("https://") {
        let tls = ClientTlsConfig::new();
        let tls = match &opts.ca_pem {
            Some(pem) => tls.ca_certificate(Certificate::from_pem(pem)),
            None => tls.with_native_roots(),
        };
        let tls = match tls_domain {
            Some(d) => tls.domain_name(d),
            None => tls,
        };
        ep = ep.tls_config(tls).map_err(|e| bad(format!("TLS: {e}")))?;
    }
    Ok(ep)
}

/// An error and its sources, `: `-joined (tonic's transport errors say little at the top).
pub(crate) fn error_chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut cur = e.source();
    while let Some(c) = cur {
        s.push_str(": ");
        s.push_str(&c.to_string());
        cur = c.source();
    }
    s
}
