//! Starting the real `env-server` binary in the tests of this crate.

#![allow(clippy::unwrap_used, dead_code)]

use std::ffi::OsStr;
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};

use tonic::codegen::{Body, Bytes, StdError};
use uavdc_proto::v1 as pb;
use uavdc_proto::v1::env_client::EnvClient;
use uavdc_proto::v1::session_request::Kind as Rq;
use uavdc_proto::v1::session_response::Kind as Rs;

/// The binary under test.
pub const BIN: &str = env!("CARGO_BIN_EXE_env-server");

/// A spawned `env-server`, killed (and reaped) when dropped.
pub struct Server {
    pub child: Child,
    /// Its gRPC URL, `http://ADDR`.
    pub url: String,
    /// Its metrics URL, when started with `--metrics-addr`.
    pub metrics: Option<String>,
}

impl Server {
    /// The metrics URL; panics for a server started without `--metrics-addr`.
    pub fn metrics_url(&self) -> &str {
        self.metrics
            .as_deref()
            .expect("a server started with --metrics-addr")
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Starts `env-server` with `args` (and `stderr` as given) and returns it with the address it
/// printed on its one stdout line.
pub fn spawn<I, S>(args: I, stderr: Stdio) -> (Child, String)
where
    I: IntoIterator<Item = S>,
    S: AsRef<OsStr>,
{
    spawn_with_env(args, std::iter::empty::<(&str, &str)>(), stderr)
}

/// [`spawn`] with environment variables set for the server.
pub fn spawn_with_env<I, S, E, K, V>(args: I, env: E, stderr: Stdio) -> (Child, String)
where
    I: IntoIterator<Item = S>,
    S: AsRef<OsStr>,
    E: IntoIterator<Item = (K, V)>,
    K: AsRef<OsStr>,
    V: AsRef<OsStr>,
{
    let (child, mut lines) = spawn_reading(args, env, stderr, 1);
    (child, address(&lines.remove(0)))
}

/// [`spawn_with_env`] for a server started with `--metrics-addr` (or `UAVDC_METRICS_ADDR`):
/// returns it with its gRPC address and the metrics URL it printed on its second stdout line.
pub fn spawn_with_metrics<I, S, E, K, V>(args: I, env: E, stderr: Stdio) -> (Child, String, String)
where
    I: IntoIterator<Item = S>,
    S: AsRef<OsStr>,
    E: IntoIterator<Item = (K, V)>,
    K: AsRef<OsStr>,
    V: AsRef<OsStr>,
{
    let (child, lines) = spawn_reading(args, env, stderr, 2);
    let url = lines[1]
        .trim()
        .strip_prefix("env-server metrics on ")
        .expect(&lines[1])
        .to_owned();
    (child, address(&lines[0]), url)
}

/// The binary on `127.0.0.1:0` with `args` and `env` (which must name a metrics address, as a
/// flag or `UAVDC_METRICS_ADDR`), logging warnings only to nowhere.
pub fn start_metered(args: &[&str], env: &[(&str, &str)]) -> Server {
    let mut all = vec!["--addr", "127.0.0.1:0", "--log", "warn"];
    all.extend_from_slice(args);
    let (child, addr, metrics) = spawn_with_metrics(all, env.iter().copied(), Stdio::null());
    Server {
        child,
        url: format!("http://{addr}"),
        metrics: Some(metrics),
    }
}

/// A `Session` stream driven in lockstep, as the trainer's client drives it: [`Session::call`]
/// sends one request with the next id and waits for the reply to it.
pub struct Session {
    tx: tokio::sync::mpsc::Sender<pb::SessionRequest>,
    replies: tonic::Streaming<pb::SessionResponse>,
    id: u64,
}

impl Session {
    /// Opens a stream on `c`: a plain channel (the tests) or one with an interceptor (the
    /// transport bench's token).
    pub async fn open<T>(c: &mut EnvClient<T>) -> Self
    where
        T: tonic::client::GrpcService<tonic::body::Body>,
        T::Error: Into<StdError>,
        T::ResponseBody: Body<Data = Bytes> + Send + 'static,
        <T::ResponseBody as Body>::Error: Into<StdError> + Send,
    {
        let (tx, rx) = tokio::sync::mpsc::channel(4);
        let replies = c
            .session(tokio_stream::wrappers::ReceiverStream::new(rx))
            .await
            .unwrap()
            .into_inner();
        Self { tx, replies, id: 0 }
    }

    /// Sends `kind` and returns the reply, which must carry the request's id.
    pub async fn call(&mut self, kind: Rq) -> Rs {
        self.id += 1;
        self.tx
            .send(pb::SessionRequest {
                id: self.id,
                kind: Some(kind),
            })
            .await
            .unwrap();
        let r = self.replies.message().await.unwrap().unwrap();
        assert_eq!(r.id, self.id);
        r.kind.unwrap()
    }

    /// Ends the client's side and checks that the server then ends the stream with OK.
    pub async fn finish(self) {
        let Self {
            tx, mut replies, ..
        } = self;
        drop(tx);
        assert!(replies.message().await.unwrap().is_none());
    }
}

/// A single-threaded runtime for a test's client calls.
pub fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap()
}

fn address(line: &str) -> String {
    line.trim()
        .strip_prefix("env-server listening on ")
        .expect(line)
        .to_owned()
}

/// Starts the binary and reads the first `n` lines of its stdout (with one reader: a second one
/// would lose what the first buffered).
fn spawn_reading<I, S, E, K, V>(args: I, env: E, stderr: Stdio, n: usize) -> (Child, Vec<String>)
where
    I: IntoIterator<Item = S>,
    S: AsRef<OsStr>,
    E: IntoIterator<Item = (K, V)>,
    K: AsRef<OsStr>,
    V: AsRef<OsStr>,
{
    let mut child = Command::new(BIN)
        .args(args)
        .envs(env)
        .stdout(Stdio::piped())
        .stderr(stderr)
        .spawn()
        .unwrap();
    let mut out = BufReader::new(child.stdout.take().unwrap());
    let lines = (0..n)
        .map(|_| {
            let mut line = String::new();
            out.read_line(&mut line).unwrap();
            line
        })
        .collect();
    (child, lines)
}

/// The value of the unlabelled sample `name` (a gauge, or `name_total` of a counter) in the
/// Prometheus text a server serves at `url` (its `--metrics-addr` URL); panics if absent.
pub fn metric(url: &str, name: &str) -> f64 {
    use std::io::{Read, Write};
    let rest = url.strip_prefix("http://").expect(url);
    let (host, path) = rest.split_once('/').expect(url);
    let mut s = std::net::TcpStream::connect(host).unwrap();
    write!(
        s,
        "GET /{path} HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    let mut raw = String::new();
    s.read_to_string(&mut raw).unwrap();
    let (head, body) = raw.split_once("\r\n\r\n").expect(&raw);
    assert!(head.starts_with("HTTP/1.1 200"), "{head}");
    body.lines()
        .find_map(|l| l.strip_prefix(name)?.strip_prefix(' '))
        .unwrap_or_else(|| panic!("no sample {name} in {body}"))
        .parse()
        .unwrap()
}

/// VmRSS of process `pid`, bytes; None without /proc.
pub fn rss(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let kb: u64 = status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))?
        .trim()
        .trim_end_matches("kB")
        .trim()
        .parse()
        .ok()?;
    Some(kb * 1024)
}
