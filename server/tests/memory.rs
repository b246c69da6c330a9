//! The memory budget as users run it: `env-server --max-memory` (or `UAVDC_MAX_MEMORY`) over real
//! gRPC. A group whose estimate would take the live total over the budget is refused with
//! `RESOURCE_EXHAUSTED` naming the flag, the estimate and the live total, and changes nothing;
//! closing, a stream's end and idle reclamation give the budget back; bad sizes exit 64. And the
//! estimate is checked against the RSS the server really grows by.

#![allow(clippy::unwrap_used)]

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use uavdc_proto::v1 as pb;
use uavdc_proto::v1::env_client::EnvClient;
use uavdc_proto::v1::session_request::Kind as Rq;
use uavdc_proto::v1::session_response::Kind as Rs;
use uavdc_server::registry::estimate_group;

mod common;
use common::{BIN, Server};

fn start(args: &[&str], env: &[(&str, String)]) -> Server {
    let mut all = vec!["--addr", "127.0.0.1:0", "--log", "warn"];
    all.extend_from_slice(args);
    let (child, addr) = common::spawn_with_env(
        all,
        env.iter().map(|(k, v)| (*k, v.as_str())),
        Stdio::null(),
    );
    Server {
        child,
        url: format!("http://{addr}"),
        metrics: None,
    }
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap()
}

fn scenario(side: f64, k: u32) -> pb::Scenario {
    pb::Scenario {
        area_side: Some(side),
        num_nodes: Some(k),
        ..Default::default()
    }
}

fn request(sc: &pb::Scenario, lanes: u32) -> pb::CreateGroupRequest {
    pb::CreateGroupRequest {
        scenario: Some(sc.clone()),
        num_lanes: lanes,
        autoreset: 0,
    }
}

/// The estimate the server will make, from the library (the test checks the wire says the same).
fn estimate(sc: &pb::Scenario, lanes: u32) -> u64 {
    estimate_group(&uavdc_server::convert::scenario_from_proto(Some(sc)), lanes).total()
}

/// Resets every lane of `group` and steps it `steps` times.
async fn exercise(
    c: &mut EnvClient<tonic::transport::Channel>,
    group: u64,
    lanes: u32,
    steps: u32,
) {
    c.reset(pb::ResetRequest {
        group_id: group,
        lanes: vec![],
        seeds: (0..u64::from(lanes)).collect(),
        want_info: false,
    })
    .await
    .unwrap();
    for _ in 0..steps {
        let r = c
            .step(pb::StepRequest {
                group_id: group,
                actions: [0.7, 15.0].repeat(lanes as usize),
                want_info: false,
                lanes: vec![],
            })
            .await
            .unwrap()
            .into_inner();
        assert_eq!(r.rewards.len(), lanes as usize);
    }
}

#[test]
fn a_group_over_the_budget_is_refused_and_closing_gives_the_budget_back() {
    let sc = scenario(3000.0, 100);
    let lanes = 8;
    let e = estimate(&sc, lanes);
    // Room for two such groups and a small one, not for three.
    let budget = 2 * e + e / 2;
    let server = start(&["--max-memory", &budget.to_string()], &[]);
    runtime().block_on(async {
        let mut c = EnvClient::connect(server.url.clone()).await.unwrap();
        let mut ids = Vec::new();
        for want in [1, 2] {
            let g = c
                .create_group(request(&sc, lanes))
                .await
                .unwrap()
                .into_inner();
            assert_eq!((g.group_id, g.estimated_bytes), (want, e));
            exercise(&mut c, g.group_id, lanes, 2).await;
            ids.push(g.group_id);
        }
        let d = c
            .describe(pb::DescribeRequest { group_id: 1 })
            .await
            .unwrap()
            .into_inner();
        assert_eq!(d.estimated_bytes, e);

        let refused = c.create_group(request(&sc, lanes)).await.unwrap_err();
        assert_eq!(
            refused.code(),
            tonic::Code::ResourceExhausted,
            "{refused:?}"
        );
        let msg = refused.message();
        for part in [
            "--max-memory".to_owned(),
            format!("estimated {e} bytes"),
            format!("with the {} bytes", 2 * e),
            format!("budget of {budget} bytes"),
        ] {
            assert!(msg.contains(&part), "{part:?} not in {msg:?}");
        }
        // Nothing changed: both groups step on, and the refusal took no group id.
        for &g in &ids {
            exercise(&mut c, g, lanes, 1).await;
        }
        let small = pb::Scenario::default();
        assert!(estimate(&small, 1) < budget - 2 * e);
        let g = c
            .create_group(request(&small, 1))
            .await
            .unwrap()
            .into_inner();
        assert_eq!(g.group_id, 3);
        // Closing one large group makes room for another.
        c.close(pb::CloseRequest { group_id: 1 }).await.unwrap();
        let g = c
            .create_group(request(&sc, lanes))
            .await
            .unwrap()
            .into_inner();
        assert_eq!(g.group_id, 4);
        exercise(&mut c, g.group_id, lanes, 1).await;

        // On a stream: refused in-band while full; a group created there is given back when the
        // stream ends.
        let (tx, rx) = mpsc::channel(4);
        let mut replies = c
            .session(ReceiverStream::new(rx))
            .await
            .unwrap()
            .into_inner();
        let mut ask = async |id: u64| {
            tx.send(pb::SessionRequest {
                id,
                kind: Some(Rq::CreateGroup(request(&sc, lanes))),
            })
            .await
            .unwrap();
            replies.message().await.unwrap().unwrap().kind.unwrap()
        };
        match ask(1).await {
            Rs::Error(err) => {
                assert_eq!(err.code, tonic::Code::ResourceExhausted as i32);
                assert!(err.message.contains("--max-memory"), "{}", err.message);
            }
            other => panic!("expected a refusal, got {other:?}"),
        }
        c.close(pb::CloseRequest { group_id: 2 }).await.unwrap();
        match ask(2).await {
            Rs::CreateGroup(g) => assert_eq!((g.group_id, g.estimated_bytes), (5, e)),
            other => panic!("expected a group, got {other:?}"),
        }
        assert_eq!(
            c.create_group(request(&sc, lanes))
                .await
                .unwrap_err()
                .code(),
            tonic::Code::ResourceExhausted
        );
        drop(tx);
        drop(replies);
        let started = Instant::now();
        loop {
            match c.create_group(request(&sc, lanes)).await {
                Ok(g) => break assert_eq!(g.into_inner().group_id, 6),
                Err(s) => assert_eq!(s.code(), tonic::Code::ResourceExhausted, "{s:?}"),
            }
            assert!(
                started.elapsed() < Duration::from_secs(10),
                "the stream's group was not given back"
            );
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    });
}

#[test]
fn idle_reclaimed_groups_give_their_budget_back_and_the_variable_sets_it() {
    let sc = scenario(2000.0, 50);
    let e = estimate(&sc, 4);
    let server = start(
        &["--idle-timeout", "0.3"],
        &[("UAVDC_MAX_MEMORY", (e + e / 2).to_string())],
    );
    runtime().block_on(async {
        let mut c = EnvClient::connect(server.url.clone()).await.unwrap();
        c.create_group(request(&sc, 4)).await.unwrap();
        let e2 = c.create_group(request(&sc, 4)).await.unwrap_err();
        assert_eq!(e2.code(), tonic::Code::ResourceExhausted);
        assert!(e2.message().contains("--max-memory"), "{e2:?}");
        // Untouched, the first group is reclaimed within the timeout and a sweep.
        let started = Instant::now();
        loop {
            tokio::time::sleep(Duration::from_millis(100)).await;
            match c.create_group(request(&sc, 4)).await {
                Ok(g) => break assert_eq!(g.into_inner().group_id, 2),
                Err(s) => assert_eq!(s.code(), tonic::Code::ResourceExhausted, "{s:?}"),
            }
            assert!(
                started.elapsed() < Duration::from_secs(10),
                "the idle group was not given back"
            );
        }
    });
}

#[test]
fn bad_max_memory_values_exit_64_naming_the_flag() {
    for (value, why) in [
        ("2GB", "unknown unit \"GB\""),
        ("1.5GiB", "fraction"),
        ("0", "at least 1 byte"),
        ("lots", "expected bytes"),
        ("16777216TiB", "exceeds 2^64 - 1 bytes"),
    ] {
        let out = Command::new(BIN)
            .args(["--max-memory", value])
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(64), "{value}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains("--max-memory") && err.contains(value) && err.contains(why),
            "{value}: {err}"
        );
    }
    let out = Command::new(BIN)
        .env("UAVDC_MAX_MEMORY", "2 GB")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(64));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--max-memory") && err.contains("2 GB"),
        "{err}"
    );
}

/// VmRSS of `pid`, bytes.
fn rss(pid: u32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    let kb: u64 = status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .unwrap()
        .trim()
        .trim_end_matches("kB")
        .trim()
        .parse()
        .unwrap();
    kb * 1024
}

/// The factor the RSS growth of large groups must lie within, either way, of their estimate.
const RSS_FACTOR: f64 = 2.0;

#[test]
fn the_estimate_tracks_the_measured_rss_of_large_groups() {
    if !std::path::Path::new("/proc/self/status").exists() {
        eprintln!("no /proc: skipped");
        return;
    }
    // A map-heavy group (the 41 km city: 242 064 buildings) and a lane-heavy one.
    for (side, k, lanes) in [(41_000.0, 1000, 64), (1000.0, 1000, 256)] {
        let sc = scenario(side, k);
        let e = estimate(&sc, lanes);
        let groups = 3;
        let server = start(&["--max-memory", "1TiB"], &[]);
        let pid = server.child.id();
        let (before, after) = runtime().block_on(async {
            let mut c = EnvClient::connect(server.url.clone()).await.unwrap();
            // A first small group warms the runtime's threads and buffers up.
            let g = c
                .create_group(request(&pb::Scenario::default(), 1))
                .await
                .unwrap()
                .into_inner();
            exercise(&mut c, g.group_id, 1, 1).await;
            let before = rss(pid);
            for _ in 0..groups {
                let g = c
                    .create_group(request(&sc, lanes))
                    .await
                    .unwrap()
                    .into_inner();
                assert_eq!(g.estimated_bytes, e);
                exercise(&mut c, g.group_id, lanes, 1).await;
            }
            (before, rss(pid))
        });
        let growth = after.saturating_sub(before) as f64 / f64::from(groups);
        let ratio = growth / e as f64;
        let parts = estimate_group(
            &uavdc_server::convert::scenario_from_proto(Some(&sc)),
            lanes,
        );
        eprintln!(
            "side {side} m, K = {k}, {lanes} lanes: estimate {e} bytes ({parts:?}), RSS growth {growth:.0} bytes per group, ratio {ratio:.2}"
        );
        assert!(
            (1.0 / RSS_FACTOR..=RSS_FACTOR).contains(&ratio),
            "side {side}, K = {k}, {lanes} lanes: RSS grew {growth:.0} bytes per group for an estimate of {e}"
        );
    }
}
