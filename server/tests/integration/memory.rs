//! The memory budget as users run it: `env-server --max-memory` (or `UAVDC_MAX_MEMORY`) over real
//! gRPC. A group whose estimate would take the live total over the budget is refused with
//! `RESOURCE_EXHAUSTED` naming the flag, the estimate and the live total, and changes nothing;
//! closing, a stream's end and idle reclamation give the budget back; bad sizes exit 64. Groups of
//! one scenario share one map, counted once. The estimate is checked against the RSS the server
//! really grows by, and the RSS against its idle level after large groups close.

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

use crate::common::{self, BIN, Server, runtime};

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

/// [`start`] with `--metrics-addr` too.
fn start_with_metrics(args: &[&str]) -> Server {
    common::start_metered(&[&["--metrics-addr", "127.0.0.1:0"], args].concat(), &[])
}

fn scenario(side: f64, k: u32) -> pb::Scenario {
    pb::Scenario {
        area_side: Some(side),
        num_nodes: Some(k),
        ..Default::default()
    }
}

/// `sc` with scenario seed `seed`: the same estimate, another map (groups on distinct seeds
/// never share one).
fn seeded(sc: &pb::Scenario, seed: u64) -> pb::Scenario {
    pb::Scenario {
        scenario_seed: Some(seed),
        ..sc.clone()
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
/// A small group created, stepped and closed: the runtime's threads and buffers are warm, and
/// nothing of it stays live.
async fn warm_up(c: &mut EnvClient<tonic::transport::Channel>) {
    let g = c
        .create_group(request(&pb::Scenario::default(), 1))
        .await
        .expect("a default group")
        .into_inner();
    exercise(c, g.group_id, 1, 1).await;
    c.close(pb::CloseRequest {
        group_id: g.group_id,
    })
    .await
    .expect("its close");
}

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
    // Every group on a scenario seed of its own: none shares a map.
    let sc = scenario(3000.0, 100);
    let sc = |seed| seeded(&sc, seed);
    let lanes = 8;
    let e = estimate(&sc(0), lanes);
    // Room for two such groups and a small one, not for three.
    let budget = 2 * e + e / 2;
    let server = start(&["--max-memory", &budget.to_string()], &[]);
    runtime().block_on(async {
        let mut c = EnvClient::connect(server.url.clone()).await.unwrap();
        let mut ids = Vec::new();
        for want in [1, 2] {
            let g = c
                .create_group(request(&sc(want), lanes))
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

        let refused = c.create_group(request(&sc(3), lanes)).await.unwrap_err();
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
            .create_group(request(&sc(1), lanes))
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
                kind: Some(Rq::CreateGroup(request(&sc(10 + id), lanes))),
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
            c.create_group(request(&sc(20), lanes))
                .await
                .unwrap_err()
                .code(),
            tonic::Code::ResourceExhausted
        );
        drop(tx);
        drop(replies);
        let started = Instant::now();
        loop {
            match c.create_group(request(&sc(21), lanes)).await {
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
        c.create_group(request(&seeded(&sc, 1), 4)).await.unwrap();
        let e2 = c
            .create_group(request(&seeded(&sc, 2), 4))
            .await
            .unwrap_err();
        assert_eq!(e2.code(), tonic::Code::ResourceExhausted);
        assert!(e2.message().contains("--max-memory"), "{e2:?}");
        // Untouched, the first group is reclaimed within the timeout and a sweep.
        let started = Instant::now();
        loop {
            tokio::time::sleep(Duration::from_millis(100)).await;
            match c.create_group(request(&seeded(&sc, 3), 4)).await {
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
        ("0", "use none for no budget"),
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
    common::rss(pid).unwrap()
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
        let groups: u32 = 3;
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
            // Distinct seeds: each group builds its own map.
            for seed in 0..groups {
                let g = c
                    .create_group(request(&seeded(&sc, u64::from(seed)), lanes))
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

#[test]
fn groups_of_one_scenario_share_one_map_counted_once_and_freed_with_the_last() {
    if !std::path::Path::new("/proc/self/status").exists() {
        eprintln!("no /proc: skipped");
        return;
    }
    // The 41 km city (242 064 buildings), K = 1000, one lane a group: the map is nearly all of a
    // group. 100 groups on it would hold 100 maps unshared.
    let sc = scenario(41_000.0, 1000);
    let parts = estimate_group(&uavdc_server::convert::scenario_from_proto(Some(&sc)), 1);
    let (full, joined) = (parts.total(), parts.without_world());
    assert!(parts.world > 100 * joined, "{parts:?}");
    let groups = 100;
    let server = start_with_metrics(&["--max-memory", "1TiB"]);
    let metrics = server.metrics_url().to_owned();
    let gauge = |name: &str| common::metric(&metrics, name) as u64;
    let pid = server.child.id();
    runtime().block_on(async {
        let mut c = EnvClient::connect(server.url.clone()).await.unwrap();
        warm_up(&mut c).await;
        assert_eq!(gauge("uavdc_shared_maps"), 0);
        let before = rss(pid);
        let mut ids = Vec::new();
        for i in 0..groups {
            let g = c.create_group(request(&sc, 1)).await.unwrap().into_inner();
            // The first builds the map and pays for it; the others share it.
            assert_eq!(g.estimated_bytes, if i == 0 { full } else { joined }, "group {i}");
            exercise(&mut c, g.group_id, 1, 1).await;
            ids.push(g.group_id);
        }
        let grown = rss(pid).saturating_sub(before);
        let live = full + (groups - 1) * joined;
        assert_eq!(gauge("uavdc_shared_maps"), 1);
        assert_eq!(gauge("uavdc_groups"), groups);
        assert_eq!(gauge("uavdc_memory_estimate_bytes"), live);
        // Describe sends the 242 064 buildings: more than tonic's default 4 MiB a message.
        let d = c
            .clone()
            .max_decoding_message_size(64 << 20)
            .describe(pb::DescribeRequest { group_id: ids[50] })
            .await
            .unwrap()
            .into_inner();
        assert_eq!(d.estimated_bytes, joined);
        eprintln!(
            "{groups} groups on one scenario: estimate {live} bytes (map {} once, {joined} a group), RSS grew {grown} bytes; unshared maps would be {} bytes",
            parts.world,
            groups * parts.world
        );
        assert!(
            (grown as f64) < RSS_FACTOR * live as f64,
            "RSS grew {grown} bytes for {groups} groups on one map, estimated {live}"
        );

        // Another seed is another map, paid in full.
        let other = c
            .create_group(request(&seeded(&sc, 7), 1))
            .await
            .unwrap()
            .into_inner();
        assert_eq!(other.estimated_bytes, full);
        assert_eq!(gauge("uavdc_shared_maps"), 2);
        assert_eq!(gauge("uavdc_memory_estimate_bytes"), live + full);
        c.close(pb::CloseRequest {
            group_id: other.group_id,
        })
        .await
        .unwrap();
        assert_eq!(gauge("uavdc_shared_maps"), 1);

        // The group that built the map goes first: the map stays, counted, for the others.
        c.close(pb::CloseRequest { group_id: ids[0] }).await.unwrap();
        assert_eq!(gauge("uavdc_shared_maps"), 1);
        assert_eq!(gauge("uavdc_memory_estimate_bytes"), live - joined);
        for &id in &ids[1..] {
            c.close(pb::CloseRequest { group_id: id }).await.unwrap();
        }
        assert_eq!(gauge("uavdc_shared_maps"), 0);
        assert_eq!(gauge("uavdc_memory_estimate_bytes"), 0);
        // Built and paid for again once freed.
        let again = c.create_group(request(&sc, 1)).await.unwrap().into_inner();
        assert_eq!(again.estimated_bytes, full);
    });
}

/// After large groups close, the RSS must come back within this many bytes of its idle level, and
/// within [`RSS_RETURN_WAIT`]. Measured on the 2-core development machine (debug build, the test
/// below): idle 18.9 to 19.3 MB, 240 MB with the ten groups (estimate 223 MB), 44.5 MB 0.2 s
/// after closing them and 26.6 MB after 14 s, as jemalloc's background thread purges (glibc's
/// malloc, before: idle 16.0 MB, 257 MB, still 150 MB 10 s after).
const RSS_RETURN_SLACK: u64 = 32 << 20;
const RSS_RETURN_WAIT: Duration = Duration::from_secs(12);

#[test]
fn memory_is_given_back_after_large_groups_close() {
    if !std::path::Path::new("/proc/self/status").exists() {
        eprintln!("no /proc: skipped");
        return;
    }
    // The shape: the 41 km city with K = 1000, each group on a map of its own (distinct
    // seeds), built, reset and stepped, then closed: some by Close, some by their stream's end.
    let sc = scenario(41_000.0, 1000);
    let lanes = 16;
    let groups: u64 = 8;
    let server = start_with_metrics(&["--max-memory", "1TiB"]);
    let metrics = server.metrics_url().to_owned();
    let pid = server.child.id();
    runtime().block_on(async {
        let mut c = EnvClient::connect(server.url.clone()).await.unwrap();
        warm_up(&mut c).await;
        let idle = rss(pid);
        let mut ids = Vec::new();
        for seed in 0..groups {
            let g = c
                .create_group(request(&seeded(&sc, seed), lanes))
                .await
                .unwrap()
                .into_inner();
            exercise(&mut c, g.group_id, lanes, 2).await;
            ids.push(g.group_id);
        }
        // Two more on a stream that is dropped without closing them.
        let (tx, rx) = mpsc::channel(4);
        let mut replies = c
            .session(ReceiverStream::new(rx))
            .await
            .unwrap()
            .into_inner();
        for id in 0..2 {
            tx.send(pb::SessionRequest {
                id,
                kind: Some(Rq::CreateGroup(request(&seeded(&sc, 100 + id), lanes))),
            })
            .await
            .unwrap();
            let r = replies.message().await.unwrap().unwrap();
            assert!(matches!(r.kind, Some(Rs::CreateGroup(_))), "{r:?}");
        }
        let peak = rss(pid);
        let estimate = common::metric(&metrics, "uavdc_memory_estimate_bytes") as u64;
        for id in ids {
            c.close(pb::CloseRequest { group_id: id }).await.unwrap();
        }
        drop(tx);
        drop(replies);
        // The stream's groups go when the server sees it end; the allocator gives pages back
        // within its decay time.
        let started = Instant::now();
        let mut trace = Vec::new();
        let after = loop {
            tokio::time::sleep(Duration::from_millis(200)).await;
            let gone = common::metric(&metrics, "uavdc_groups") == 0.0;
            let now = rss(pid);
            trace.push((started.elapsed().as_secs_f32(), gone, now >> 20));
            if gone && now <= idle + RSS_RETURN_SLACK || started.elapsed() > RSS_RETURN_WAIT {
                break now;
            }
        };
        eprintln!("(s, groups gone, RSS MiB) after closing: {trace:?}");
        eprintln!(
            "RSS idle {idle} bytes, with {} large groups {peak} (estimate {estimate}), {:.1} s after closing them {after}",
            groups + 2,
            started.elapsed().as_secs_f64()
        );
        assert_eq!(common::metric(&metrics, "uavdc_memory_estimate_bytes"), 0.0);
        assert!(
            peak > idle + estimate / 2,
            "the groups did not grow the RSS: idle {idle}, peak {peak}, estimate {estimate}"
        );
        assert!(
            after <= idle + RSS_RETURN_SLACK,
            "RSS {after} bytes after closing, idle {idle}: more than {RSS_RETURN_SLACK} bytes kept (peak {peak})"
        );
    });
}
