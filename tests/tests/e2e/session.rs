//! The `Session` stream: ordered replies, in-band errors, ping, and cleanup when a client vanishes.

use std::time::Duration;

use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use uavdc_proto::v1 as pb;
use uavdc_proto::v1::session_request::Kind as Rq;
use uavdc_proto::v1::session_response::Kind as Rs;
use uavdc_tests::{TestServer, obs, scenario};

use crate::unary::actions;

/// An open stream: send a request, await its reply.
pub struct Stream {
    tx: mpsc::Sender<pb::SessionRequest>,
    rx: tonic::Streaming<pb::SessionResponse>,
    next: u64,
}

impl Stream {
    pub async fn open(s: &TestServer) -> Self {
        let mut client = s.connect().await;
        let (tx, rx) = mpsc::channel(4);
        let rx = client
            .session(ReceiverStream::new(rx))
            .await
            .unwrap()
            .into_inner();
        Self { tx, rx, next: 1 }
    }

    pub async fn call(&mut self, kind: Rq) -> Rs {
        let id = self.next;
        self.next += 1;
        self.tx
            .send(pb::SessionRequest {
                id,
                kind: Some(kind),
            })
            .await
            .unwrap();
        let r = self.rx.message().await.unwrap().expect("a reply");
        assert_eq!(r.id, id);
        r.kind.expect("kind")
    }
}

#[tokio::test]
async fn stream_and_unary_give_the_same_bits() {
    let mut s = TestServer::default_config().await;
    let mut st = Stream::open(&s).await;
    let Rs::CreateGroup(c) = st
        .call(Rq::CreateGroup(pb::CreateGroupRequest {
            scenario: Some(scenario(10)),
            num_lanes: 2,
            autoreset: 0,
        }))
        .await
    else {
        panic!("create")
    };
    let (uid, _) = s.create(scenario(10), 2).await;
    let Rs::Reset(r1) = st
        .call(Rq::Reset(pb::ResetRequest {
            group_id: c.group_id,
            seeds: vec![3, 4],
            ..Default::default()
        }))
        .await
    else {
        panic!("reset")
    };
    let r2 = s
        .client
        .reset(pb::ResetRequest {
            group_id: uid,
            seeds: vec![3, 4],
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(r1.obs, r2.obs);
    for t in 0..250 {
        let a = actions(t, 2);
        let Rs::Step(x) = st
            .call(Rq::Step(pb::StepRequest {
                lanes: vec![],
                group_id: c.group_id,
                actions: a.clone(),
                want_info: false,
            }))
            .await
        else {
            panic!("step")
        };
        let y = s
            .client
            .step(pb::StepRequest {
                lanes: vec![],
                group_id: uid,
                actions: a,
                want_info: false,
            })
            .await
            .unwrap()
            .into_inner();
        assert_eq!(x, y, "step {t}");
    }
    let Rs::Pong(p) = st
        .call(Rq::Ping(pb::Ping {
            payload: b"hi".to_vec().into(),
        }))
        .await
    else {
        panic!("pong")
    };
    assert_eq!(&p.payload[..], b"hi");
}

#[tokio::test]
async fn errors_are_in_band_and_the_stream_stays_open() {
    let s = TestServer::default_config().await;
    let mut st = Stream::open(&s).await;
    let Rs::Error(e) = st
        .call(Rq::Step(pb::StepRequest {
            lanes: vec![],
            group_id: 999,
            actions: vec![0.0, 1.0],
            want_info: false,
        }))
        .await
    else {
        panic!("error expected")
    };
    assert_eq!(e.code, tonic::Code::NotFound as i32);
    st.tx
        .send(pb::SessionRequest { id: 77, kind: None })
        .await
        .unwrap();
    let r = st.rx.message().await.unwrap().unwrap();
    assert_eq!(r.id, 77);
    let Some(Rs::Error(e)) = r.kind else {
        panic!("error expected")
    };
    assert_eq!(e.code, tonic::Code::InvalidArgument as i32);
    assert!(e.message.starts_with("kind:"), "{}", e.message);
    st.next = 78;
    let Rs::CreateGroup(c) = st
        .call(Rq::CreateGroup(pb::CreateGroupRequest {
            scenario: Some(scenario(3)),
            num_lanes: 1,
            autoreset: 0,
        }))
        .await
    else {
        panic!("create after errors")
    };
    let Rs::Reset(r) = st
        .call(Rq::Reset(pb::ResetRequest {
            group_id: c.group_id,
            seeds: vec![1],
            ..Default::default()
        }))
        .await
    else {
        panic!("reset")
    };
    assert_eq!(obs(&r.obs).len(), 9);
}

#[tokio::test]
async fn a_vanished_client_frees_its_groups() {
    let mut s = TestServer::default_config().await;
    let mut st = Stream::open(&s).await;
    let mut ids = Vec::new();
    for _ in 0..3 {
        let Rs::CreateGroup(c) = st
            .call(Rq::CreateGroup(pb::CreateGroupRequest {
                scenario: Some(scenario(5)),
                num_lanes: 8,
                autoreset: 0,
            }))
            .await
        else {
            panic!("create")
        };
        ids.push(c.group_id);
    }
    // Mid-episode: reset and step, then vanish without closing anything.
    st.call(Rq::Reset(pb::ResetRequest {
        group_id: ids[0],
        seeds: (0..8).collect(),
        ..Default::default()
    }))
    .await;
    drop(st);
    for id in ids {
        let mut gone = false;
        for _ in 0..100 {
            match s
                .client
                .describe(pb::DescribeRequest { group_id: id })
                .await
            {
                Err(e) if e.code() == tonic::Code::NotFound => {
                    gone = true;
                    break;
                }
                _ => tokio::time::sleep(Duration::from_millis(20)).await,
            }
        }
        assert!(gone, "group {id} should be closed with its stream");
    }
}
