//! A bounded churn of a real `env-server` over real gRPC: concurrent clients create, reset, step
//! and close groups, unary and on `Session` streams, on shared and on scenarios of their own,
//! with bad actions mixed in, and some vanish without closing (a dropped stream, a group left
//! for the idle reaper). A fixed number of rounds, then: every group, lane, stream, map and byte
//! of the memory estimate is given back, every call the clients made is counted in the metrics
//! with the code they got, health is SERVING, and the RSS is back within a stated bound of its
//! idle level.

#![allow(clippy::unwrap_used)]

use std::collections::BTreeMap;
use std::process::Stdio;
use std::time::{Duration, Instant};

use tonic::transport::Channel;
use uavdc_proto::v1 as pb;
use uavdc_proto::v1::env_client::EnvClient;
use uavdc_proto::v1::session_request::Kind as Rq;
use uavdc_proto::v1::session_response::Kind as Rs;

use crate::common::{self, Server};

/// Concurrent clients, and rounds each.
const CLIENTS: u64 = 12;
const ROUNDS: u64 = 10;
/// Steps per group and round.
const STEPS: u32 = 4;
/// Seconds a group left behind lives (`--idle-timeout`).
const IDLE_TIMEOUT_S: f64 = 2.0;
/// After the churn the RSS must come back within this many bytes of its idle level, within
/// [`RSS_WAIT`] (jemalloc's background purging; docs/SERVER.md, "Memory given back").
const RSS_SLACK: u64 = 32 << 20;
const RSS_WAIT: Duration = Duration::from_secs(12);

fn scenario(side: f64, k: u32, seed: u64) -> pb::Scenario {
    pb::Scenario {
        area_side: Some(side),
        num_nodes: Some(k),
        scenario_seed: Some(seed),
        ..Default::default()
    }
}

/// What a round does.
#[derive(Clone, Copy, Debug)]
enum Round {
    /// Unary create, reset, steps (one with a NaN action), close.
    Unary,
    /// The same on a `Session` stream, closed in-band, the stream ended by the client.
    Session,
    /// On a stream that the client drops without closing its group.
    SessionVanish,
    /// Unary, and the group is left for the idle reaper.
    UnaryVanish,
}

/// The calls a client made, as `(method, code) -> count`.
type Counts = BTreeMap<(String, String), u64>;

fn count(c: &mut Counts, method: &str, code: tonic::Code) {
    let name = uavdc_server::metrics::code_name(code);
    *c.entry((method.to_owned(), name.to_owned())).or_default() += 1;
}

/// The scenario, lane count and round kind of client `client`'s round `round`: large groups on
/// the 41 km city (242 064 buildings, K = 1000), shared by four clients at once or on a map of
/// their own; a quarter of the rounds on a smaller scenario every client shares; the rest on a
/// seed of their own.
fn plan(client: u64, round: u64) -> (pb::Scenario, u32, Round) {
    let kind = match (client + round) % 4 {
        0 => Round::Unary,
        1 => Round::Session,
        2 => Round::SessionVanish,
        _ => Round::UnaryVanish,
    };
    let sc = match (client, round) {
        (0..4, 1 | 6) => scenario(41_000.0, 1000, 1),
        (0..2, 3) => scenario(41_000.0, 1000, 2 + client),
        _ if (client * ROUNDS + round).is_multiple_of(4) => scenario(4000.0, 200, 1),
        _ => scenario(3000.0, 100, 1000 + client * ROUNDS + round),
    };
    let lanes = 1 + ((client + 3 * round) % 16) as u32;
    (sc, lanes, kind)
}

fn actions(lanes: u32, round: u32) -> Vec<f32> {
    (0..lanes)
        .flat_map(|l| [0.4 * (round + l) as f32, 12.0 + l as f32])
        .collect()
}

async fn unary(c: &mut EnvClient<Channel>, counts: &mut Counts, client: u64, round: u64) {
    let (sc, lanes, kind) = plan(client, round);
    let g = c
        .create_group(pb::CreateGroupRequest {
            scenario: Some(sc),
            num_lanes: lanes,
            autoreset: 0,
        })
        .await
        .unwrap()
        .into_inner();
    count(counts, "CreateGroup", tonic::Code::Ok);
    let id = g.group_id;
    c.reset(pb::ResetRequest {
        group_id: id,
        lanes: vec![],
        seeds: (0..u64::from(lanes)).map(|s| s + 10 * client).collect(),
        want_info: false,
    })
    .await
    .unwrap();
    count(counts, "Reset", tonic::Code::Ok);
    for s in 0..STEPS {
        let r = c
            .step(pb::StepRequest {
                group_id: id,
                actions: actions(lanes, s),
                want_info: false,
                lanes: vec![],
            })
            .await
            .unwrap()
            .into_inner();
        assert_eq!(r.rewards.len(), lanes as usize);
        count(counts, "Step", tonic::Code::Ok);
    }
    let mut bad = actions(lanes, 0);
    bad[1] = f32::NAN;
    let e = c
        .step(pb::StepRequest {
            group_id: id,
            actions: bad,
            want_info: false,
            lanes: vec![],
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::InvalidArgument, "{e}");
    count(counts, "Step", tonic::Code::InvalidArgument);
    if matches!(kind, Round::Unary) {
        c.close(pb::CloseRequest { group_id: id }).await.unwrap();
        count(counts, "Close", tonic::Code::Ok);
        let e = c
            .close(pb::CloseRequest { group_id: id })
            .await
            .unwrap_err();
        assert_eq!(e.code(), tonic::Code::NotFound, "{e}");
        count(counts, "Close", tonic::Code::NotFound);
    }
}

async fn session(c: &mut EnvClient<Channel>, counts: &mut Counts, client: u64, round: u64) {
    let (sc, lanes, kind) = plan(client, round);
    let mut stream = common::Session::open(c).await;
    let Rs::CreateGroup(g) = stream
        .call(Rq::CreateGroup(pb::CreateGroupRequest {
            scenario: Some(sc),
            num_lanes: lanes,
            autoreset: 0,
        }))
        .await
    else {
        panic!("no group");
    };
    count(counts, "Session/CreateGroup", tonic::Code::Ok);
    let id = g.group_id;
    let reset = stream
        .call(Rq::Reset(pb::ResetRequest {
            group_id: id,
            lanes: vec![],
            seeds: (0..u64::from(lanes)).collect(),
            want_info: false,
        }))
        .await;
    assert!(matches!(reset, Rs::Reset(_)), "{reset:?}");
    count(counts, "Session/Reset", tonic::Code::Ok);
    for s in 0..STEPS {
        let step = stream
            .call(Rq::Step(pb::StepRequest {
                group_id: id,
                actions: actions(lanes, s),
                want_info: false,
                lanes: vec![],
            }))
            .await;
        assert!(matches!(step, Rs::Step(_)), "{step:?}");
        count(counts, "Session/Step", tonic::Code::Ok);
    }
    let pong = stream.call(Rq::Ping(pb::Ping::default())).await;
    assert!(matches!(pong, Rs::Pong(_)), "{pong:?}");
    count(counts, "Session/Ping", tonic::Code::Ok);
    match kind {
        Round::Session => {
            let closed = stream
                .call(Rq::Close(pb::CloseRequest { group_id: id }))
                .await;
            assert!(matches!(closed, Rs::Close(_)), "{closed:?}");
            count(counts, "Session/Close", tonic::Code::Ok);
            // The client ends its side; the server ends the stream with OK.
            stream.finish().await;
            count(counts, "Session", tonic::Code::Ok);
        }
        _ => {
            // Gone without a word: the server closes the group when it sees the stream go.
            drop(stream);
        }
    }
}

#[test]
fn concurrent_churn_gives_everything_back_and_counts_every_call() {
    let idle = IDLE_TIMEOUT_S.to_string();
    let (child, addr, metrics) = common::spawn_with_metrics(
        [
            "--addr",
            "127.0.0.1:0",
            "--metrics-addr",
            "127.0.0.1:0",
            "--log",
            "warn",
            "--max-memory",
            "4GiB",
            "--idle-timeout",
            idle.as_str(),
        ],
        std::iter::empty::<(&str, &str)>(),
        Stdio::null(),
    );
    let server = Server {
        child,
        url: format!("http://{addr}"),
        metrics: Some(metrics),
    };
    let metrics = server.metrics_url().to_owned();
    let pid = server.child.id();
    let gauge = |name: &str| common::metric(&metrics, name);
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let started = Instant::now();
    let (idle_rss, peak, counts) = runtime.block_on(async {
        // A first small group warms the server's threads and buffers up.
        let mut c = EnvClient::connect(server.url.clone()).await.unwrap();
        let mut counts = Counts::new();
        let g = c
            .create_group(pb::CreateGroupRequest {
                scenario: None,
                num_lanes: 1,
                autoreset: 0,
            })
            .await
            .unwrap()
            .into_inner();
        c.close(pb::CloseRequest {
            group_id: g.group_id,
        })
        .await
        .unwrap();
        count(&mut counts, "CreateGroup", tonic::Code::Ok);
        count(&mut counts, "Close", tonic::Code::Ok);
        let idle_rss = common::rss(pid);

        let clients: Vec<_> = (0..CLIENTS)
            .map(|client| {
                let url = server.url.clone();
                tokio::spawn(async move {
                    // A connection of its own, as separate processes would have.
                    let mut c = EnvClient::connect(url).await.unwrap();
                    let mut counts = Counts::new();
                    for round in 0..ROUNDS {
                        match plan(client, round).2 {
                            Round::Unary | Round::UnaryVanish => {
                                unary(&mut c, &mut counts, client, round).await;
                            }
                            Round::Session | Round::SessionVanish => {
                                session(&mut c, &mut counts, client, round).await;
                            }
                        }
                    }
                    counts
                })
            })
            .collect();
        let mut peak = 0;
        let mut pending = clients;
        while !pending.is_empty() {
            tokio::time::sleep(Duration::from_millis(100)).await;
            peak = peak.max(common::rss(pid).unwrap_or(0));
            let mut still = Vec::new();
            for h in pending {
                if h.is_finished() {
                    for (k, n) in h.await.unwrap() {
                        *counts.entry(k).or_default() += n;
                    }
                } else {
                    still.push(h);
                }
            }
            pending = still;
        }
        (idle_rss, peak, counts)
    });
    let churn_s = started.elapsed().as_secs_f64();

    // Every call counted with the code the client saw. A stream the client dropped ends with
    // CANCELLED or with the error the server saw, so streams are checked in number, and those
    // that ended cleanly as OK.
    let opened = (0..CLIENTS)
        .flat_map(|c| (0..ROUNDS).map(move |r| plan(c, r).2))
        .filter(|k| matches!(k, Round::Session | Round::SessionVanish))
        .count() as u64;
    let streams = |c: &Counts| -> u64 {
        c.iter()
            .filter(|((m, _), _)| m == "Session")
            .map(|(_, n)| n)
            .sum()
    };

    // Dropped streams go at once; groups left behind within the idle timeout and a sweep.
    let deadline = Instant::now() + Duration::from_secs_f64(IDLE_TIMEOUT_S + 8.0);
    let names = [
        "uavdc_groups",
        "uavdc_lanes",
        "uavdc_sessions",
        "uavdc_memory_estimate_bytes",
        "uavdc_shared_maps",
    ];
    let mut seen = loop {
        let live: Vec<f64> = names.iter().map(|n| gauge(n)).collect();
        let seen = calls_counted(&metrics);
        if live.iter().all(|&v| v == 0.0) && streams(&seen) == opened {
            break seen;
        }
        assert!(
            Instant::now() < deadline,
            "still live after the churn: {:?}; {} of {opened} streams counted",
            names.iter().zip(&live).collect::<Vec<_>>(),
            streams(&seen)
        );
        std::thread::sleep(Duration::from_millis(100));
    };
    let ok = ("Session".to_owned(), "OK".to_owned());
    assert!(seen[&ok] >= counts[&ok], "{seen:?}");
    seen.retain(|(m, _), _| m != "Session");
    let mut want = counts.clone();
    want.retain(|(m, _), _| m != "Session");
    assert_eq!(seen, want);

    runtime.block_on(async {
        let channel = Channel::from_shared(server.url.clone())
            .unwrap()
            .connect()
            .await
            .unwrap();
        let h = tonic_health::pb::health_client::HealthClient::new(channel)
            .check(tonic_health::pb::HealthCheckRequest {
                service: "uavdc.v1.Env".into(),
            })
            .await
            .unwrap()
            .into_inner();
        assert_eq!(h.status, 1, "SERVING");
    });
    let calls: u64 = counts.values().sum();
    match idle_rss {
        Some(idle) => {
            // The allocator gives freed pages back over its decay time: poll a while.
            let since = Instant::now();
            let mut trace = Vec::new();
            let after = loop {
                let now = common::rss(pid).unwrap();
                trace.push((since.elapsed().as_secs_f32(), now >> 20));
                if now <= idle + RSS_SLACK || since.elapsed() > RSS_WAIT {
                    break now;
                }
                std::thread::sleep(Duration::from_millis(200));
            };
            eprintln!(
                "{CLIENTS} clients × {ROUNDS} rounds, {calls} calls in {churn_s:.1} s: RSS idle {idle} bytes, peak {peak}, after {after} ({trace:?} as (s, MiB))"
            );
            assert!(
                after <= idle + RSS_SLACK,
                "RSS {after} bytes after the churn, {idle} idle (peak {peak})"
            );
        }
        None => eprintln!("no /proc: RSS not checked"),
    }
}

/// `uavdc_calls_total` of the server whose metrics are at `url`, as `(method, code) -> count`.
fn calls_counted(url: &str) -> Counts {
    use std::io::{Read, Write};
    let rest = url.strip_prefix("http://").unwrap();
    let (host, path) = rest.split_once('/').unwrap();
    let mut s = std::net::TcpStream::connect(host).unwrap();
    write!(
        s,
        "GET /{path} HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    let mut raw = String::new();
    s.read_to_string(&mut raw).unwrap();
    let mut seen = Counts::new();
    for line in raw.lines() {
        let Some(rest) = line.strip_prefix("uavdc_calls_total{method=\"") else {
            continue;
        };
        let (method, rest) = rest.split_once("\",code=\"").expect(line);
        let (code, value) = rest.split_once("\"} ").expect(line);
        seen.insert((method.to_owned(), code.to_owned()), value.parse().unwrap());
    }
    seen
}
