//! Service discovery against a DNS server of this test (a UDP responder built on hickory's
//! message types) and real env-servers over real gRPC, listening on one port on several loopback
//! addresses (127.0.0.1, 127.0.0.2, …), as the pods behind a headless Service do.

#![allow(clippy::unwrap_used)]

use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use hickory_resolver::proto::op::{Message, Metadata, ResponseCode};
use hickory_resolver::proto::rr::rdata::{A, AAAA};
use hickory_resolver::proto::rr::{RData, Record, RecordType};
use uavdc_client::{ConnectOptions, Connection, DnsTarget, EnvPool, LaneState, RetryPolicy, pb};
use uavdc_server::RunningServer;

const NAME: &str = "envs.uavdc.test";

use crate::common::{self, LANES, rt, scenario};

/// The fixed actions of step `t`.
fn actions(t: usize) -> Vec<[f32; 2]> {
    (0..LANES).map(|l| common::action(l, t)).collect()
}

fn retry(resolve_every: Duration) -> RetryPolicy {
    common::fast_retry(resolve_every)
}

fn bits(obs: &[f32]) -> Vec<u32> {
    obs.iter().map(|x| x.to_bits()).collect()
}

/// A DNS server on 127.0.0.1:0 that answers `NAME`'s A and AAAA queries with the addresses set
/// now (TTL 0) and every other name with NXDOMAIN.
struct StubDns {
    addr: SocketAddr,
    records: Arc<Mutex<Vec<IpAddr>>>,
    task: tokio::task::JoinHandle<()>,
}

impl StubDns {
    async fn start(records: &[IpAddr]) -> Self {
        let sock = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
        let addr = sock.local_addr().unwrap();
        let records = Arc::new(Mutex::new(records.to_vec()));
        let shared = records.clone();
        let task = tokio::spawn(async move {
            let mut buf = vec![0u8; 4096];
            loop {
                let Ok((n, peer)) = sock.recv_from(&mut buf).await else {
                    return;
                };
                let Ok(req) = Message::from_vec(&buf[..n]) else {
                    continue;
                };
                let ips = shared.lock().unwrap().clone();
                let reply = answer(&req, &ips);
                let _ = sock.send_to(&reply.to_vec().unwrap(), peer).await;
            }
        });
        Self {
            addr,
            records,
            task,
        }
    }

    fn set(&self, ips: &[IpAddr]) {
        *self.records.lock().unwrap() = ips.to_vec();
    }

    fn target(&self, port: u16) -> String {
        format!("dns://{}/{NAME}:{port}", self.addr)
    }
}

impl Drop for StubDns {
    fn drop(&mut self) {
        self.task.abort();
    }
}

fn answer(req: &Message, ips: &[IpAddr]) -> Message {
    let mut reply = Message::response(req.metadata.id, req.metadata.op_code);
    reply.metadata = Metadata::response_from_request(&req.metadata);
    reply.metadata.authoritative = true;
    reply.metadata.recursion_available = true;
    reply.queries = req.queries.clone();
    let Some(q) = req.queries.first() else {
        reply.metadata.response_code = ResponseCode::FormErr;
        return reply;
    };
    if !q
        .name
        .to_string()
        .trim_end_matches('.')
        .eq_ignore_ascii_case(NAME)
    {
        reply.metadata.response_code = ResponseCode::NXDomain;
        return reply;
    }
    for ip in ips {
        let data = match (ip, q.query_type) {
            (IpAddr::V4(v4), RecordType::A) => RData::A(A(*v4)),
            (IpAddr::V6(v6), RecordType::AAAA) => RData::AAAA(AAAA(*v6)),
            _ => continue,
        };
        reply.add_answer(Record::from_rdata(q.name.clone(), 0, data));
    }
    reply
}

fn loopback(last: u8) -> IpAddr {
    IpAddr::V4(Ipv4Addr::new(127, 0, 0, last))
}

/// An env-server on 127.0.0.`last`:`port`.
async fn server_on(last: u8, port: u16) -> RunningServer {
    uavdc_server::start(SocketAddr::new(loopback(last), port), Default::default())
        .await
        .unwrap()
}

fn url(last: u8, port: u16) -> String {
    format!("http://127.0.0.{last}:{port}")
}

async fn pool(urls: &[String], retry: RetryPolicy) -> (EnvPool, Vec<u32>) {
    let (pool, obs) = common::pool(urls, retry).await;
    (pool, bits(&obs))
}

async fn step(pool: &mut EnvPool, t: usize) -> Vec<u32> {
    let all: Vec<usize> = (0..LANES).collect();
    bits(
        &pool
            .step(&all, &actions(t))
            .await
            .expect("the pool steps")
            .obs,
    )
}

/// The observations of `steps` steps (and the first) through one plain server.
async fn reference(steps: usize) -> Vec<Vec<u32>> {
    let alone = uavdc_server::start("127.0.0.1:0".parse().unwrap(), Default::default())
        .await
        .unwrap();
    let (mut p, first) = pool(&[alone.url()], retry(Duration::from_secs(3600))).await;
    let mut out = vec![first];
    for t in 0..steps {
        out.push(step(&mut p, t).await);
    }
    p.close().await;
    alone.shutdown().await.unwrap();
    out
}

/// Lanes per server URL, as the pool reports them.
fn lanes_on(pool: &EnvPool, url: &str) -> usize {
    (0..LANES)
        .filter(|&l| pool.lane_server(l) == Some(url))
        .count()
}

#[test]
fn the_pool_spreads_over_every_address_and_follows_the_record_set_bit_for_bit() {
    let rt = rt();
    rt.block_on(async {
        let a = server_on(1, 0).await;
        let port = a.addr().port();
        let b = server_on(2, port).await;
        let dns = StubDns::start(&[loopback(1), loopback(2)]).await;
        let target = dns.target(port);
        let (mut p, first) = pool(
            std::slice::from_ref(&target),
            retry(Duration::from_secs(3600)),
        )
        .await;
        let mut seen = vec![first];
        // Every address is one server, and the lanes are spread over both.
        let servers = p.servers();
        assert_eq!(
            servers.iter().map(|s| s.url.as_str()).collect::<Vec<_>>(),
            [url(1, port), url(2, port)],
            "{servers:?}"
        );
        assert!(
            servers
                .iter()
                .all(|s| s.usable && s.lanes == 2 && s.target.as_deref() == Some(target.as_str())),
            "{servers:?}"
        );
        for t in 0..20 {
            seen.push(step(&mut p, t).await);
        }

        // 127.0.0.2 leaves the answer while its server still runs: its lanes move to 127.0.0.1.
        dns.set(&[loopback(1)]);
        p.refresh().await.unwrap();
        assert_eq!(p.live_servers(), 1);
        for t in 20..40 {
            seen.push(step(&mut p, t).await);
        }
        assert_eq!(lanes_on(&p, &url(1, port)), LANES);
        assert!(!p.servers()[1].usable && p.servers()[1].lanes == 0);
        b.shutdown().await.unwrap();
        for t in 40..50 {
            seen.push(step(&mut p, t).await);
        }

        // 127.0.0.3 joins: at the next step half the running lanes move onto it (rebuilt
        // exactly), and the lanes stay where they are from then on; then 127.0.0.1's server stops
        // (still listed): its lanes are rebuilt on the newcomer.
        let c = server_on(3, port).await;
        dns.set(&[loopback(1), loopback(3)]);
        p.refresh().await.unwrap();
        assert_eq!(p.live_servers(), 2);
        assert_eq!(p.servers()[2].url, url(3, port));
        assert_eq!(
            lanes_on(&p, &url(3, port)),
            0,
            "nothing moves before a step"
        );
        seen.push(step(&mut p, 50).await);
        let moved: Vec<Option<String>> = (0..LANES)
            .map(|l| p.lane_server(l).map(str::to_owned))
            .collect();
        assert_eq!(lanes_on(&p, &url(1, port)), LANES / 2, "{:?}", p.servers());
        assert_eq!(lanes_on(&p, &url(3, port)), LANES / 2, "{:?}", p.servers());
        for t in 51..60 {
            seen.push(step(&mut p, t).await);
        }
        let stayed: Vec<Option<String>> = (0..LANES)
            .map(|l| p.lane_server(l).map(str::to_owned))
            .collect();
        assert_eq!(moved, stayed, "balanced lanes stay put");
        a.shutdown().await.unwrap();
        for t in 60..80 {
            seen.push(step(&mut p, t).await);
        }
        assert_eq!(lanes_on(&p, &url(3, port)), LANES);
        p.close().await;
        c.shutdown().await.unwrap();

        assert_eq!(seen, reference(80).await);
    });
}

/// Steps (from step `t` on) until `done` holds. Bounded: the answer of a loopback DNS server is
/// due within a few steps, and a pause between steps lets the lookup finish.
async fn until(
    p: &mut EnvPool,
    seen: &mut Vec<Vec<u32>>,
    t: &mut usize,
    done: impl Fn(&EnvPool) -> bool,
) {
    for _ in 0..2000 {
        if done(p) {
            return;
        }
        seen.push(step(p, *t).await);
        *t += 1;
        tokio::time::sleep(Duration::from_millis(2)).await;
    }
    panic!("the pool never followed the change: {:?}", p.servers());
}

#[test]
fn the_pool_re_resolves_in_the_background_and_when_no_server_is_left() {
    let rt = rt();
    rt.block_on(async {
        let a = server_on(1, 0).await;
        let port = a.addr().port();
        let b = server_on(2, port).await;
        let dns = StubDns::start(&[loopback(1)]).await;
        // Re-resolved before every step, in the background.
        let (mut p, first) = pool(&[dns.target(port)], retry(Duration::ZERO)).await;
        let mut seen = vec![first];
        let mut t = 0;
        dns.set(&[loopback(1), loopback(2)]);
        assert_eq!(p.live_servers(), 1);
        until(&mut p, &mut seen, &mut t, |p| p.live_servers() == 2).await;
        // The newcomer takes half the lanes at the next step.
        seen.push(step(&mut p, t).await);
        t += 1;
        assert_eq!(lanes_on(&p, &url(2, port)), LANES / 2, "{:?}", p.servers());
        // 127.0.0.1 leaves: its lanes move too.
        dns.set(&[loopback(2)]);
        until(&mut p, &mut seen, &mut t, |p| {
            lanes_on(p, &url(2, port)) == LANES
        })
        .await;
        assert_eq!(p.live_servers(), 1);
        p.close().await;
        a.shutdown().await.unwrap();
        b.shutdown().await.unwrap();
        let steps = seen.len() - 1;
        assert_eq!(seen, reference(steps).await);

        // No background re-resolution for an hour: the only server stops and the name now
        // points at another; with no usable server left, the pool re-resolves at once.
        let c = server_on(3, port).await;
        let d = server_on(4, port).await;
        dns.set(&[loopback(3)]);
        let (mut p, first) = pool(&[dns.target(port)], retry(Duration::from_secs(3600))).await;
        let mut seen = vec![first];
        for t in 0..15 {
            seen.push(step(&mut p, t).await);
        }
        dns.set(&[loopback(4)]);
        c.shutdown().await.unwrap();
        for t in 15..40 {
            seen.push(step(&mut p, t).await);
        }
        assert_eq!(lanes_on(&p, &url(4, port)), LANES);
        p.close().await;
        d.shutdown().await.unwrap();
        assert_eq!(seen, reference(40).await);
    });
}

#[test]
fn a_name_without_addresses_and_malformed_targets_are_errors_naming_them() {
    let rt = rt();
    rt.block_on(async {
        let a = server_on(1, 0).await;
        let port = a.addr().port();
        let dns = StubDns::start(&[]).await;
        let connect = |urls: Vec<String>| async move {
            EnvPool::connect(
                &urls,
                &ConnectOptions::default(),
                scenario(),
                vec![LaneState::default()],
                pb::AutoresetMode::AutoresetSameStep,
                retry(Duration::from_secs(3600)),
            )
            .await
            .map(|_| ())
            .unwrap_err()
            .to_string()
        };
        // The name exists with no address; another does not exist.
        let target = dns.target(port);
        let e = connect(vec![target.clone()]).await;
        assert!(
            e.contains(&target) && e.contains("no A or AAAA record"),
            "{e}"
        );
        let other = format!("dns://{}/nothing.uavdc.test:{port}", dns.addr);
        let e = connect(vec![url(1, port), other.clone()]).await;
        assert!(e.contains(&other) && e.contains("does not exist"), "{e}");
        for (bad, why) in [
            (format!("dns://{}/{NAME}", dns.addr), "no :PORT"),
            ("dns://resolver/envs:1".to_owned(), "not IP[:PORT]"),
        ] {
            let e = connect(vec![bad.clone()]).await;
            assert!(e.contains(&bad) && e.contains(why), "{e}");
        }
        // A Connection is one server: a target is refused with where it belongs.
        let e = Connection::lazy(&target, &ConnectOptions::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains(&target) && e.contains("EnvPool"), "{e}");

        // A running pool whose name loses every address keeps its servers (a DNS hiccup is no
        // reason to drop them); once they fail too, it stops, naming the target.
        dns.set(&[loopback(1)]);
        let (mut p, _) = pool(
            std::slice::from_ref(&target),
            retry(Duration::from_secs(3600)),
        )
        .await;
        dns.set(&[]);
        let e = p.refresh().await.unwrap_err().to_string();
        assert!(
            e.contains(&target) && e.contains("no A or AAAA record"),
            "{e}"
        );
        assert_eq!(p.live_servers(), 1);
        step(&mut p, 0).await;
        a.shutdown().await.unwrap();
        let all: Vec<usize> = (0..LANES).collect();
        let e = p.step(&all, &actions(1)).await.unwrap_err().to_string();
        assert!(
            e.contains("no environment server left") && e.contains(&target),
            "{e}"
        );
        assert_eq!(
            DnsTarget::parse(&target)
                .unwrap()
                .resolve()
                .await
                .unwrap_err()
                .to_string(),
            format!("{target}: {NAME} has no A or AAAA record")
        );
    });
}

/// A CA and a certificate it signed for `names`: (CA PEM, cert PEM, key PEM).
fn certificates(names: &[&str]) -> (String, String, String) {
    use rcgen::{BasicConstraints, CertificateParams, IsCa, Issuer, KeyPair};
    let mut ca = CertificateParams::new(Vec::<String>::new()).unwrap();
    ca.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    let ca_key = KeyPair::generate().unwrap();
    let ca_pem = ca.self_signed(&ca_key).unwrap().pem();
    let issuer = Issuer::new(ca, ca_key);
    let leaf =
        CertificateParams::new(names.iter().map(|s| s.to_string()).collect::<Vec<_>>()).unwrap();
    let key = KeyPair::generate().unwrap();
    let cert = leaf.signed_by(&key, &issuer).unwrap();
    (ca_pem, cert.pem(), key.serialize_pem())
}

#[test]
fn dns_https_checks_each_servers_certificate_against_the_name() {
    let rt = rt();
    rt.block_on(async {
        // Certified for the name only, not for the addresses it resolves to.
        let (ca, cert, key) = certificates(&[NAME]);
        let config = || uavdc_server::ServerConfig {
            tls: Some(uavdc_server::TlsFiles {
                cert: cert.clone().into_bytes(),
                key: key.clone().into_bytes(),
                client_ca: None,
            }),
            ..Default::default()
        };
        let a = uavdc_server::start(SocketAddr::new(loopback(1), 0), config())
            .await
            .unwrap();
        let port = a.addr().port();
        let b = uavdc_server::start(SocketAddr::new(loopback(2), port), config())
            .await
            .unwrap();
        let dns = StubDns::start(&[loopback(1), loopback(2)]).await;
        let target = format!("dns+https://{}/{NAME}:{port}", dns.addr);
        let opts = ConnectOptions {
            ca_pem: Some(ca.into_bytes()),
            ..Default::default()
        };
        let lanes: Vec<LaneState> = (0..LANES as u64)
            .map(|i| LaneState {
                seed: 10 + i,
                history: vec![],
            })
            .collect();
        let connect = |urls: Vec<String>, opts: ConnectOptions| {
            let lanes = lanes.clone();
            async move {
                EnvPool::connect(
                    &urls,
                    &opts,
                    scenario(),
                    lanes,
                    pb::AutoresetMode::AutoresetSameStep,
                    retry(Duration::from_secs(3600)),
                )
                .await
            }
        };
        let (mut p, first) = connect(vec![target.clone()], opts.clone()).await.unwrap();
        let servers = p.servers();
        assert_eq!(
            servers
                .iter()
                .map(|s| (s.url.clone(), s.lanes))
                .collect::<Vec<_>>(),
            [
                (format!("https://127.0.0.1:{port}"), 2),
                (format!("https://127.0.0.2:{port}"), 2)
            ]
        );
        let mut seen = vec![bits(&first)];
        for t in 0..30 {
            seen.push(step(&mut p, t).await);
        }
        p.close().await;
        assert_eq!(seen, reference(30).await);

        // The same servers as plain https:// URLs: their certificate is not valid for
        // 127.0.0.1, and the pool gives up on them.
        let e = connect(vec![format!("https://127.0.0.1:{port}")], opts.clone())
            .await
            .map(|_| ())
            .unwrap_err();
        let e = format!("{e:#}");
        assert!(e.contains("no environment server left"), "{e}");
        a.shutdown().await.unwrap();
        b.shutdown().await.unwrap();
    });
}
