//! What TLS and the token check cost: step latency of a real `env-server` (the bench-built binary,
//! on 127.0.0.1) in plaintext, with TLS, and with TLS and `--auth-token-file`, measured in the same
//! run and printed side by side. Not a test: nothing is asserted about the times.
//!
//!   cargo bench -p uavdc-server --bench transport
//!   UAVDC_BENCH_STEPS=20000 cargo bench -p uavdc-server --bench transport   # more samples
//!
//! Workloads, each on its own group of the default scenario (1 km, K = 25), autoreset on:
//! - a single-lane step on a `Session` stream (request and reply in flight one at a time);
//! - a 64-lane batch step on a `Session` stream;
//! - a single-lane unary `Step` call (the token is checked on every call; on a stream only when
//!   it opens).
//!
//! The three servers run side by side and take turns in small slices of each workload (plaintext,
//! TLS, TLS + token, again), so that a drift of the machine spreads over all three; and this in
//! several rounds, each on freshly started servers, since on a busy machine one server process
//! can run slower than the others for a whole round. Each figure is the median over the rounds.

#![allow(clippy::unwrap_used)]

/// The tests' helpers that start the binary.
#[path = "../tests/integration/common.rs"]
mod common;

use std::path::Path;
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};

use rcgen::{BasicConstraints, CertificateParams, IsCa, Issuer, KeyPair};
use tonic::metadata::MetadataValue;
use tonic::service::Interceptor;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::{Certificate, Channel, ClientTlsConfig, Endpoint};
use uavdc_proto::v1 as pb;
use uavdc_proto::v1::env_client::EnvClient;
use uavdc_proto::v1::session_request::Kind as Rq;
use uavdc_proto::v1::session_response::Kind as Rs;

const TOKEN: &str = "bench-token-0123456789abcdef";
/// Rounds, each on fresh servers, and the slices each round cuts each workload into.
const ROUNDS: usize = 5;
const CHUNKS: usize = 20;

#[derive(Clone, Copy, Debug, PartialEq)]
enum Mode {
    Plain,
    Tls,
    TlsToken,
}

impl Mode {
    const ALL: [Mode; 3] = [Mode::Plain, Mode::Tls, Mode::TlsToken];

    fn name(self) -> &'static str {
        match self {
            Mode::Plain => "plaintext",
            Mode::Tls => "TLS",
            Mode::TlsToken => "TLS + token",
        }
    }
}

/// A server process, killed when dropped.
struct Server {
    child: Child,
    port: u16,
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn start(mode: Mode, dir: &Path) -> Server {
    let mut args: Vec<String> = ["--addr", "127.0.0.1:0", "--log", "warn"]
        .map(String::from)
        .to_vec();
    if mode != Mode::Plain {
        for (flag, file) in [("--tls-cert", "cert.pem"), ("--tls-key", "key.pem")] {
            args.extend([flag.to_owned(), dir.join(file).display().to_string()]);
        }
    }
    if mode == Mode::TlsToken {
        args.extend([
            "--auth-token-file".to_owned(),
            dir.join("tokens").display().to_string(),
        ]);
    }
    let (child, addr) = common::spawn(&args, Stdio::inherit());
    let port = addr.rsplit_once(':').unwrap().1.parse().unwrap();
    Server { child, port }
}

/// Adds the bearer token to every call (TLS + token), or nothing.
#[derive(Clone)]
struct Token(Option<MetadataValue<tonic::metadata::Ascii>>);

impl Interceptor for Token {
    fn call(&mut self, mut req: tonic::Request<()>) -> Result<tonic::Request<()>, tonic::Status> {
        if let Some(v) = &self.0 {
            req.metadata_mut().insert("authorization", v.clone());
        }
        Ok(req)
    }
}

type Client = EnvClient<InterceptedService<Channel, Token>>;

async fn connect(mode: Mode, port: u16, ca_pem: &str) -> Client {
    let channel = if mode == Mode::Plain {
        Endpoint::from_shared(format!("http://127.0.0.1:{port}"))
            .unwrap()
            .connect()
            .await
            .unwrap()
    } else {
        Endpoint::from_shared(format!("https://localhost:{port}"))
            .unwrap()
            .tls_config(ClientTlsConfig::new().ca_certificate(Certificate::from_pem(ca_pem)))
            .unwrap()
            .connect()
            .await
            .unwrap()
    };
    let token = (mode == Mode::TlsToken).then(|| format!("Bearer {TOKEN}").parse().unwrap());
    EnvClient::with_interceptor(channel, Token(token))
}

fn create(lanes: u32) -> pb::CreateGroupRequest {
    pb::CreateGroupRequest {
        scenario: None,
        num_lanes: lanes,
        autoreset: 0,
    }
}

fn step(group: u64, lanes: u32, i: usize) -> pb::StepRequest {
    pb::StepRequest {
        group_id: group,
        actions: (0..lanes)
            .flat_map(|l| [0.37 * (i as f32 + l as f32), 18.0])
            .collect(),
        want_info: false,
        lanes: vec![],
    }
}

/// A `Session` stream with one group of `lanes` lanes, reset, ready to step.
struct Stream {
    session: common::Session,
    group: u64,
    lanes: u32,
    steps: usize,
}

impl Stream {
    async fn open(c: &mut Client, lanes: u32) -> Self {
        let mut session = common::Session::open(c).await;
        let Rs::CreateGroup(g) = session.call(Rq::CreateGroup(create(lanes))).await else {
            panic!("no group");
        };
        let reset = session
            .call(Rq::Reset(pb::ResetRequest {
                group_id: g.group_id,
                lanes: vec![],
                seeds: (0..u64::from(lanes)).collect(),
                want_info: false,
            }))
            .await;
        assert!(matches!(reset, Rs::Reset(_)), "{reset:?}");
        Self {
            session,
            group: g.group_id,
            lanes,
            steps: 0,
        }
    }

    /// The round-trip time of one step.
    async fn step(&mut self) -> Duration {
        self.steps += 1;
        let req = step(self.group, self.lanes, self.steps);
        let t = Instant::now();
        let r = self.session.call(Rq::Step(req)).await;
        let dt = t.elapsed();
        assert!(matches!(r, Rs::Step(_)), "{r:?}");
        dt
    }
}

/// One server under test and what steps it.
struct Bench {
    _server: Server,
    client: Client,
    one: Stream,
    batch: Stream,
    unary_group: u64,
    unary_steps: usize,
}

impl Bench {
    async fn new(mode: Mode, dir: &Path, ca: &str) -> Self {
        let server = start(mode, dir);
        let mut client = connect(mode, server.port, ca).await;
        let one = Stream::open(&mut client, 1).await;
        let batch = Stream::open(&mut client, 64).await;
        let g = client.create_group(create(1)).await.unwrap().into_inner();
        client
            .reset(pb::ResetRequest {
                group_id: g.group_id,
                lanes: vec![],
                seeds: vec![1],
                want_info: false,
            })
            .await
            .unwrap();
        Self {
            _server: server,
            client,
            one,
            batch,
            unary_group: g.group_id,
            unary_steps: 0,
        }
    }

    /// The round-trip time of one unary single-lane `Step`.
    async fn unary(&mut self) -> Duration {
        self.unary_steps += 1;
        let req = step(self.unary_group, 1, self.unary_steps);
        let t = Instant::now();
        self.client.step(req).await.unwrap();
        t.elapsed()
    }
}

/// `(p50, p99, mean)` in microseconds.
fn summary(times: &mut [Duration]) -> (f64, f64, f64) {
    times.sort_unstable();
    let us = |d: Duration| d.as_secs_f64() * 1e6;
    let at = |q: f64| us(times[((times.len() - 1) as f64 * q).round() as usize]);
    let mean = times.iter().map(|&d| us(d)).sum::<f64>() / times.len() as f64;
    (at(0.5), at(0.99), mean)
}

fn certificates(dir: &Path) -> String {
    let mut params = CertificateParams::new(Vec::<String>::new()).unwrap();
    params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    params
        .distinguished_name
        .push(rcgen::DnType::CommonName, "uavdc bench CA");
    let ca_key = KeyPair::generate().unwrap();
    let ca = params.self_signed(&ca_key).unwrap();
    let issuer = Issuer::new(params, ca_key);
    let leaf = CertificateParams::new(vec!["localhost".to_owned()]).unwrap();
    let key = KeyPair::generate().unwrap();
    let cert = leaf.signed_by(&key, &issuer).unwrap();
    std::fs::write(dir.join("cert.pem"), cert.pem()).unwrap();
    std::fs::write(dir.join("key.pem"), key.serialize_pem()).unwrap();
    std::fs::write(dir.join("tokens"), format!("{TOKEN}\n")).unwrap();
    ca.pem()
}

fn main() {
    // `cargo bench` passes `--bench`; under `cargo test --benches` a short run only checks that
    // it works.
    let benching = std::env::args().any(|a| a == "--bench");
    let steps: usize = std::env::var("UAVDC_BENCH_STEPS")
        .ok()
        .map(|v| v.parse().expect("UAVDC_BENCH_STEPS: a count of steps"))
        .unwrap_or(if benching { 20_000 } else { 500 });
    let dir = std::env::temp_dir().join(format!("uavdc-bench-transport-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let ca = certificates(&dir);
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    // [round][mode][workload] -> samples
    let mut rounds: Vec<Vec<[Vec<Duration>; 3]>> = Vec::new();
    let per = |n: usize| (n / ROUNDS / CHUNKS).max(1);
    for round in 0..ROUNDS {
        let mut samples: Vec<[Vec<Duration>; 3]> =
            Mode::ALL.iter().map(|_| Default::default()).collect();
        runtime.block_on(async {
            // Fresh servers each round, started in a rotated order: one that the scheduler
            // treats badly for a while spoils one round, not the figures.
            let mut benches = Vec::new();
            for k in 0..Mode::ALL.len() {
                let m = (k + round) % Mode::ALL.len();
                benches.push((m, Bench::new(Mode::ALL[m], &dir, &ca).await));
            }
            benches.sort_by_key(|(m, _)| *m);
            // Small slices of each workload, the three servers in turn: a drift of the machine
            // spreads over all three. The first slice warms up and is not kept.
            for chunk in 0..=CHUNKS {
                for ((_, b), s) in benches.iter_mut().zip(&mut samples) {
                    for _ in 0..per(steps) {
                        let t = b.one.step().await;
                        if chunk > 0 {
                            s[0].push(t);
                        }
                    }
                    for _ in 0..per(steps / 5) {
                        let t = b.batch.step().await;
                        if chunk > 0 {
                            s[1].push(t);
                        }
                    }
                    for _ in 0..per(steps / 2) {
                        let t = b.unary().await;
                        if chunk > 0 {
                            s[2].push(t);
                        }
                    }
                }
            }
        });
        eprintln!("round {} of {ROUNDS} done", round + 1);
        rounds.push(samples);
    }
    let _ = std::fs::remove_dir_all(&dir);
    let workloads = [
        "Session step, 1 lane",
        "Session step, 64 lanes",
        "unary Step, 1 lane",
    ];
    println!(
        "env-server step round trips on 127.0.0.1, {ROUNDS} rounds of fresh servers, each {} single-lane stream steps, {} 64-lane batches and {} unary calls per server in {CHUNKS} interleaved slices.",
        rounds[0][0][0].len(),
        rounds[0][0][1].len(),
        rounds[0][0][2].len()
    );
    println!(
        "µs: the median over rounds of each round's p50 / p99 / mean [lowest-highest round p50]; lane-steps/s from the median round mean."
    );
    print!("{:<24}", "");
    for mode in Mode::ALL {
        print!("{:>32}", mode.name());
    }
    println!();
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    for (w, name) in workloads.iter().enumerate() {
        print!("{name:<24}");
        let (mut medians, mut means) = (Vec::new(), Vec::new());
        for m in 0..Mode::ALL.len() {
            let per_round: Vec<(f64, f64, f64)> =
                rounds.iter_mut().map(|r| summary(&mut r[m][w])).collect();
            let p50s: Vec<f64> = per_round.iter().map(|r| r.0).collect();
            let (lo, hi) = p50s
                .iter()
                .fold((f64::MAX, 0.0f64), |(a, b), &x| (a.min(x), b.max(x)));
            let p50 = median(p50s);
            let p99 = median(per_round.iter().map(|r| r.1).collect());
            let mean = median(per_round.iter().map(|r| r.2).collect());
            medians.push(p50);
            means.push(mean);
            print!(
                "{:>32}",
                format!("{p50:.0} / {p99:.0} / {mean:.0} [{lo:.0}-{hi:.0}]")
            );
        }
        println!();
        print!("{:<24}", "  lane-steps/s");
        let lanes = if w == 1 { 64.0 } else { 1.0 };
        for mean in &means {
            print!("{:>32}", format!("{:.0}", lanes * 1e6 / mean));
        }
        println!();
        // Relative to plaintext by the median: the mean follows the machine's hiccups.
        print!("{:<24}", "  vs plaintext (p50)");
        for p50 in &medians {
            let change = 100.0 * (p50 / medians[0] - 1.0);
            print!("{:>32}", format!("{change:+.1}%"));
        }
        println!();
    }
}
