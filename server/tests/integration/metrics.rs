//! Prometheus metrics as operators scrape them: `env-server --metrics-addr` (or
//! `UAVDC_METRICS_ADDR`) over real gRPC, scraped over plain HTTP and parsed as OpenMetrics text.
//! Every call is counted with the code the client got (unary, on a `Session` stream, refused by
//! the token check), lane-steps are counted, the gauges follow the groups, lanes, streams and the
//! memory estimate and return to 0, and authentication failures are counted by reason.

#![allow(clippy::unwrap_used)]

use std::collections::{BTreeMap, HashMap};
use std::io::{Read, Write};
use std::net::TcpStream;
use std::process::Command;

use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use uavdc_proto::v1 as pb;
use uavdc_proto::v1::env_client::EnvClient;
use uavdc_proto::v1::session_request::Kind as Rq;
use uavdc_proto::v1::session_response::Kind as Rs;

use crate::common::{self, BIN, Server, runtime};

fn start(args: &[&str], env: &[(&str, &str)]) -> Server {
    common::start_metered(args, env)
}

/// `GET url` over plain HTTP/1.1: the status code, the headers (names lowercased) and the body.
fn get(url: &str) -> (u16, HashMap<String, String>, String) {
    let rest = url.strip_prefix("http://").expect(url);
    let (host, path) = rest.split_once('/').expect(url);
    let mut s = TcpStream::connect(host).unwrap();
    write!(
        s,
        "GET /{path} HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    let mut raw = String::new();
    s.read_to_string(&mut raw).unwrap();
    let (head, body) = raw.split_once("\r\n\r\n").expect(&raw);
    let mut lines = head.split("\r\n");
    let status = lines.next().unwrap();
    let code = status
        .strip_prefix("HTTP/1.1 ")
        .and_then(|r| r.get(..3))
        .expect(status)
        .parse()
        .unwrap();
    let headers: HashMap<String, String> = lines
        .map(|l| {
            let (k, v) = l.split_once(':').expect(l);
            (k.trim().to_ascii_lowercase(), v.trim().to_owned())
        })
        .collect();
    if let Some(n) = headers.get("content-length") {
        assert_eq!(n.parse::<usize>().unwrap(), body.len(), "{raw}");
    } else {
        panic!("no content-length (chunked replies are not read here): {raw}");
    }
    (code, headers, body.to_owned())
}

type Labels = BTreeMap<String, String>;

/// One metric family of an exposition.
#[derive(Debug, Default)]
struct Family {
    kind: String,
    help: String,
    unit: Option<String>,
}

/// A parsed OpenMetrics text exposition.
#[derive(Debug)]
struct Exposition {
    families: HashMap<String, Family>,
    samples: BTreeMap<(String, Labels), f64>,
}

impl Exposition {
    /// Parses `text` strictly: every line a descriptor (`# HELP`, `# TYPE`, `# UNIT`) or a sample
    /// of the family just described with a suffix its type allows, label values quoted (with
    /// escapes), no sample twice, `# EOF` last; panics on anything else.
    fn parse(text: &str) -> Self {
        let body = text.strip_suffix("# EOF\n").expect("no `# EOF` at the end");
        let mut families: HashMap<String, Family> = HashMap::new();
        let mut samples = BTreeMap::new();
        let mut current: Option<String> = None;
        for line in body.lines() {
            if let Some(rest) = line.strip_prefix("# ") {
                let (what, rest) = rest.split_once(' ').expect(line);
                let (name, arg) = rest.split_once(' ').expect(line);
                if current.as_deref() != Some(name) {
                    assert!(!families.contains_key(name), "family {name} twice");
                    current = Some(name.to_owned());
                }
                let f = families.entry(name.to_owned()).or_default();
                match what {
                    "HELP" => f.help = arg.to_owned(),
                    "TYPE" => f.kind = arg.to_owned(),
                    "UNIT" => {
                        assert!(name.ends_with(&format!("_{arg}")), "{line}");
                        f.unit = Some(arg.to_owned());
                    }
                    _ => panic!("unknown descriptor: {line}"),
                }
                continue;
            }
            let family = current.as_deref().expect(line);
            let (name, labels, value) = parse_sample(line);
            let kind = families[family].kind.as_str();
            let suffix = name.strip_prefix(family).expect(line);
            let allowed: &[&str] = match kind {
                "counter" => &["_total", "_created"],
                "gauge" => &[""],
                "histogram" => &["_bucket", "_sum", "_count", "_created"],
                _ => panic!("type {kind:?} of {family}"),
            };
            assert!(allowed.contains(&suffix), "{line} in a {kind}");
            assert_eq!(suffix == "_bucket", labels.contains_key("le"), "{line}");
            let old = samples.insert((name, labels), value);
            assert!(old.is_none(), "sample twice: {line}");
        }
        for (name, f) in &families {
            assert!(!f.kind.is_empty(), "{name} has no TYPE");
            assert!(f.help.len() > 10, "{name} has no real HELP: {:?}", f.help);
        }
        Self { families, samples }
    }

    /// The samples named `name`, by label set.
    fn series(&self, name: &str) -> BTreeMap<Labels, f64> {
        self.samples
            .iter()
            .filter(|((n, _), _)| n == name)
            .map(|((_, l), v)| (l.clone(), *v))
            .collect()
    }

    /// The one sample named `name` without labels.
    fn scalar(&self, name: &str) -> f64 {
        self.samples[&(name.to_owned(), Labels::new())]
    }

    /// `uavdc_calls_total` as `(method, code) -> count`.
    fn calls(&self) -> BTreeMap<(String, String), u64> {
        self.series("uavdc_calls_total")
            .into_iter()
            .map(|(l, v)| {
                assert_eq!(l.len(), 2, "{l:?}");
                ((l["method"].clone(), l["code"].clone()), v as u64)
            })
            .collect()
    }
}

/// `name{k="v",...} value`.
fn parse_sample(line: &str) -> (String, Labels, f64) {
    let end = line
        .find(|c: char| !(c.is_ascii_alphanumeric() || c == '_' || c == ':'))
        .expect(line);
    let (name, mut rest) = line.split_at(end);
    let mut labels = Labels::new();
    if let Some(r) = rest.strip_prefix('{') {
        let mut chars = r.chars();
        loop {
            let key: String = chars.by_ref().take_while(|&c| c != '=').collect();
            assert!(
                !key.is_empty() && key.chars().all(|c| c.is_ascii_alphanumeric() || c == '_'),
                "{line}"
            );
            assert_eq!(chars.next(), Some('"'), "{line}");
            let mut value = String::new();
            loop {
                match chars.next().expect(line) {
                    '"' => break,
                    '\\' => match chars.next().expect(line) {
                        'n' => value.push('\n'),
                        c @ ('\\' | '"') => value.push(c),
                        c => panic!("escape \\{c} in {line}"),
                    },
                    c => value.push(c),
                }
            }
            assert!(labels.insert(key, value).is_none(), "{line}");
            match chars.next() {
                Some(',') => {}
                Some('}') => break,
                c => panic!("{c:?} in {line}"),
            }
        }
        rest = chars.as_str();
    }
    let value = rest.strip_prefix(' ').expect(line);
    assert!(!value.contains(' '), "a timestamp or more: {line}");
    (name.to_owned(), labels, value.parse().expect(line))
}

/// Scrapes `url` and parses it.
fn scrape(url: &str) -> Exposition {
    let (code, headers, body) = get(url);
    assert_eq!(code, 200, "{body}");
    assert!(
        headers["content-type"].starts_with("application/openmetrics-text"),
        "{headers:?}"
    );
    Exposition::parse(&body)
}

fn calls(expected: &[(&str, &str, u64)]) -> BTreeMap<(String, String), u64> {
    expected
        .iter()
        .map(|&(m, c, n)| ((m.to_owned(), c.to_owned()), n))
        .collect()
}

fn create(lanes: u32) -> pb::CreateGroupRequest {
    pb::CreateGroupRequest {
        scenario: Some(pb::Scenario {
            num_nodes: Some(5),
            ..Default::default()
        }),
        num_lanes: lanes,
        autoreset: 0,
    }
}

fn reset(group: u64, lanes: u64) -> pb::ResetRequest {
    pb::ResetRequest {
        group_id: group,
        lanes: vec![],
        seeds: (0..lanes).collect(),
        want_info: false,
    }
}

fn step(group: u64, lanes: usize, v: f32) -> pb::StepRequest {
    pb::StepRequest {
        group_id: group,
        actions: [0.7, v].repeat(lanes),
        want_info: false,
        lanes: vec![],
    }
}

#[test]
fn every_call_is_counted_with_its_code_and_the_gauges_return_to_zero() {
    let budget: u64 = 1 << 30;
    let server = start(
        &[
            "--metrics-addr",
            "127.0.0.1:0",
            "--max-memory",
            "1GiB",
            "--max-message-bytes",
            "65536",
        ],
        &[],
    );
    let kinds = [
        ("uavdc_calls", "counter", None),
        ("uavdc_call_duration_seconds", "histogram", Some("seconds")),
        ("uavdc_lane_steps", "counter", None),
        ("uavdc_groups", "gauge", None),
        ("uavdc_lanes", "gauge", None),
        ("uavdc_sessions", "gauge", None),
        ("uavdc_memory_estimate_bytes", "gauge", Some("bytes")),
        ("uavdc_shared_maps", "gauge", None),
        ("uavdc_memory_budget_bytes", "gauge", Some("bytes")),
    ];
    let m = scrape(server.metrics_url());
    // Families without a sample yet (no call made) are left out.
    let mut names: Vec<&str> = m.families.keys().map(String::as_str).collect();
    names.sort_unstable();
    let mut want: Vec<&str> = kinds.iter().map(|k| k.0).skip(2).collect();
    want.sort_unstable();
    assert_eq!(names, want);
    assert!(m.calls().is_empty());
    assert_eq!(m.scalar("uavdc_lane_steps_total"), 0.0);
    assert_eq!(m.scalar("uavdc_groups"), 0.0);
    assert_eq!(m.scalar("uavdc_memory_budget_bytes"), budget as f64);

    runtime().block_on(async {
        let mut c = EnvClient::connect(server.url.clone()).await.unwrap();
        let g = c.create_group(create(2)).await.unwrap().into_inner();
        c.reset(reset(g.group_id, 2)).await.unwrap();
        for _ in 0..3 {
            c.step(step(g.group_id, 2, 15.0)).await.unwrap();
        }
        let e = c.step(step(g.group_id, 2, f32::NAN)).await.unwrap_err();
        assert_eq!(e.code(), tonic::Code::InvalidArgument, "{e}");
        // Refused by tonic's size limit (OUT_OF_RANGE there), rewritten for the client: counted
        // with the code the client gets.
        let e = c.step(step(g.group_id, 10_000, 15.0)).await.unwrap_err();
        assert_eq!(e.code(), tonic::Code::ResourceExhausted, "{e}");
        let e = c
            .describe(pb::DescribeRequest { group_id: 99 })
            .await
            .unwrap_err();
        assert_eq!(e.code(), tonic::Code::NotFound, "{e}");

        let m = scrape(server.metrics_url());
        assert_eq!(m.scalar("uavdc_groups"), 1.0);
        assert_eq!(m.scalar("uavdc_lanes"), 2.0);
        assert_eq!(m.scalar("uavdc_sessions"), 0.0);
        assert_eq!(
            m.scalar("uavdc_memory_estimate_bytes"),
            g.estimated_bytes as f64
        );
        assert_eq!(m.scalar("uavdc_lane_steps_total"), 6.0);

        // A Session stream: its requests count as Session/<call>.
        let mut session = common::Session::open(&mut c).await;
        let pong = session
            .call(Rq::Ping(pb::Ping {
                payload: vec![1u8].into(),
            }))
            .await;
        assert!(matches!(pong, Rs::Pong(_)), "{pong:?}");
        let Rs::CreateGroup(h) = session.call(Rq::CreateGroup(create(3))).await else {
            panic!("no group");
        };
        assert!(matches!(
            session.call(Rq::Reset(reset(h.group_id, 3))).await,
            Rs::Reset(_)
        ));
        for _ in 0..2 {
            assert!(matches!(
                session.call(Rq::Step(step(h.group_id, 3, 15.0))).await,
                Rs::Step(_)
            ));
        }
        let Rs::Error(e) = session
            .call(Rq::Step(step(h.group_id, 3, f32::INFINITY)))
            .await
        else {
            panic!("an infinite speed was accepted");
        };
        assert_eq!(e.code, tonic::Code::InvalidArgument as i32, "{e:?}");

        let m = scrape(server.metrics_url());
        assert_eq!(m.scalar("uavdc_sessions"), 1.0);
        assert_eq!(m.scalar("uavdc_groups"), 2.0);
        assert_eq!(m.scalar("uavdc_lanes"), 5.0);
        // Both groups are on one scenario: one map, paid for by the first.
        assert_eq!(m.scalar("uavdc_shared_maps"), 1.0);
        assert!(h.estimated_bytes < g.estimated_bytes, "{h:?} {g:?}");
        assert_eq!(
            m.scalar("uavdc_memory_estimate_bytes"),
            (g.estimated_bytes + h.estimated_bytes) as f64
        );
        assert_eq!(m.scalar("uavdc_lane_steps_total"), 12.0);
        // The stream is not counted before it ends.
        assert!(!m.calls().keys().any(|(method, _)| method == "Session"));

        c.close(pb::CloseRequest {
            group_id: g.group_id,
        })
        .await
        .unwrap();
        // The client ends the stream; the server closes the group created on it.
        session.finish().await;
    });

    let m = scrape(server.metrics_url());
    // Every family now, each with its type and unit; no token check, so no auth failures.
    assert_eq!(m.families.len(), kinds.len(), "{:?}", m.families.keys());
    for (name, kind, unit) in kinds {
        let f = &m.families[name];
        assert_eq!((f.kind.as_str(), f.unit.as_deref()), (kind, unit), "{name}");
    }
    let expected = calls(&[
        ("CreateGroup", "OK", 1),
        ("Reset", "OK", 1),
        ("Step", "OK", 3),
        ("Step", "INVALID_ARGUMENT", 1),
        ("Step", "RESOURCE_EXHAUSTED", 1),
        ("Describe", "NOT_FOUND", 1),
        ("Close", "OK", 1),
        ("Session", "OK", 1),
        ("Session/Ping", "OK", 1),
        ("Session/CreateGroup", "OK", 1),
        ("Session/Reset", "OK", 1),
        ("Session/Step", "OK", 2),
        ("Session/Step", "INVALID_ARGUMENT", 1),
    ]);
    assert_eq!(m.calls(), expected);
    assert_eq!(m.scalar("uavdc_lane_steps_total"), 12.0);
    for gauge in [
        "uavdc_groups",
        "uavdc_lanes",
        "uavdc_sessions",
        "uavdc_memory_estimate_bytes",
        "uavdc_shared_maps",
    ] {
        assert_eq!(m.scalar(gauge), 0.0, "{gauge}");
    }
    assert_eq!(m.scalar("uavdc_memory_budget_bytes"), budget as f64);

    // One latency histogram per method that was called, the stream itself left out; each
    // observed every call of its method.
    let mut per_method: BTreeMap<String, u64> = BTreeMap::new();
    for ((method, _), n) in &expected {
        if method != "Session" {
            *per_method.entry(method.clone()).or_default() += n;
        }
    }
    let counts = m.series("uavdc_call_duration_seconds_count");
    assert_eq!(counts.len(), per_method.len(), "{counts:?}");
    for (method, n) in &per_method {
        let method_only = Labels::from([("method".to_owned(), method.clone())]);
        assert_eq!(counts[&method_only], *n as f64, "{method}");
        let sum = m.samples[&("uavdc_call_duration_seconds_sum".to_owned(), method_only)];
        assert!(sum > 0.0 && sum < 60.0 * *n as f64, "{method}: {sum}");
        let mut buckets: Vec<(f64, f64)> = m
            .series("uavdc_call_duration_seconds_bucket")
            .into_iter()
            .filter(|(l, _)| l["method"] == *method)
            .map(|(l, v)| (l["le"].parse::<f64>().unwrap(), v))
            .collect();
        buckets.sort_by(|a, b| a.0.total_cmp(&b.0));
        let bounds: Vec<f64> = buckets.iter().map(|b| b.0).collect();
        let mut want = uavdc_server::metrics::LATENCY_BUCKETS.to_vec();
        want.push(f64::INFINITY);
        assert_eq!(bounds, want, "{method}");
        assert!(buckets.windows(2).all(|w| w[0].1 <= w[1].1), "{method}");
        assert_eq!(buckets.last().unwrap().1, *n as f64, "{method}");
    }
}

#[test]
fn refused_tokens_are_counted_by_reason_and_the_endpoint_needs_none() {
    let dir = std::env::temp_dir().join(format!("uavdc-metrics-auth-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let tokens = dir.join("tokens");
    std::fs::write(&tokens, "the-token\n").unwrap();
    // The address from the environment this time.
    let server = start(
        &[
            "--auth-token-file",
            tokens.to_str().unwrap(),
            "--max-memory",
            "none",
        ],
        &[("UAVDC_METRICS_ADDR", "127.0.0.1:0")],
    );
    let failures = |m: &Exposition| -> BTreeMap<String, f64> {
        m.series("uavdc_auth_failures_total")
            .into_iter()
            .map(|(l, v)| {
                assert_eq!(l.len(), 1, "{l:?}");
                (l["reason"].clone(), v)
            })
            .collect()
    };
    let reasons = |counts: [f64; 3]| {
        ["malformed", "missing", "wrong"]
            .into_iter()
            .map(str::to_owned)
            .zip(counts)
            .collect::<BTreeMap<_, _>>()
    };
    // With tokens, every reason is there from the start, at 0.
    let m = scrape(server.metrics_url());
    assert_eq!(failures(&m), reasons([0.0; 3]));
    assert!(m.calls().is_empty());
    runtime().block_on(async {
        let mut c = EnvClient::connect(server.url.clone()).await.unwrap();
        let with = |msg, value: Option<&str>| {
            let mut r = tonic::Request::new(msg);
            if let Some(v) = value {
                r.metadata_mut().insert("authorization", v.parse().unwrap());
            }
            r
        };
        for value in [None, Some("Bearer not-the-token")] {
            let e = c.create_group(with(create(1), value)).await.unwrap_err();
            assert_eq!(e.code(), tonic::Code::Unauthenticated, "{e}");
        }
        let describe = |value: Option<&str>| {
            let mut r = tonic::Request::new(pb::DescribeRequest { group_id: 1 });
            if let Some(v) = value {
                r.metadata_mut().insert("authorization", v.parse().unwrap());
            }
            r
        };
        let e = c
            .describe(describe(Some("Basic the-token")))
            .await
            .unwrap_err();
        assert_eq!(e.code(), tonic::Code::Unauthenticated, "{e}");
        let e = c
            .describe(describe(Some("Bearer the-token")))
            .await
            .unwrap_err();
        assert_eq!(e.code(), tonic::Code::NotFound, "{e}");
        let (_tx, rx) = mpsc::channel::<pb::SessionRequest>(1);
        let e = c.session(ReceiverStream::new(rx)).await.unwrap_err();
        assert_eq!(e.code(), tonic::Code::Unauthenticated, "{e}");
        // Health is not a uavdc.v1.Env call: not counted.
        let channel = tonic::transport::Channel::from_shared(server.url.clone())
            .unwrap()
            .connect()
            .await
            .unwrap();
        let h = tonic_health::pb::health_client::HealthClient::new(channel)
            .check(tonic_health::pb::HealthCheckRequest {
                service: String::new(),
            })
            .await
            .unwrap()
            .into_inner();
        assert_eq!(h.status, 1, "SERVING");
    });
    let m = scrape(server.metrics_url());
    assert_eq!(
        m.calls(),
        calls(&[
            ("CreateGroup", "UNAUTHENTICATED", 2),
            ("Describe", "UNAUTHENTICATED", 1),
            ("Describe", "NOT_FOUND", 1),
            ("Session", "UNAUTHENTICATED", 1),
        ])
    );
    assert_eq!(failures(&m), reasons([1.0, 2.0, 1.0]));
    // With --max-memory none there is no budget to export.
    assert!(!m.families.contains_key("uavdc_memory_budget_bytes"));
    assert!(
        m.samples
            .keys()
            .all(|(n, _)| n != "uavdc_memory_budget_bytes")
    );
    // Only /metrics is served.
    let other = server.metrics_url().replace("/metrics", "/other");
    assert_eq!(get(&other).0, 404);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_bad_or_taken_metrics_address_stops_the_start() {
    let out = Command::new(BIN)
        .args(["--addr", "127.0.0.1:0", "--metrics-addr", "localhost"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(64));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--metrics-addr"));
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let out = Command::new(BIN)
        .args(["--addr", "127.0.0.1:0", "--metrics-addr"])
        .arg(taken.local_addr().unwrap().to_string())
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--metrics-addr") && err.contains("cannot listen"),
        "{err}"
    );
}
