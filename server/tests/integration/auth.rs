//! Token authentication as users run it: `env-server --auth-token-file` over real gRPC. No token
//! and a wrong token get `UNAUTHENTICATED` saying which (never the token) and change nothing;
//! the right one works, unary and on a `Session` stream; health answers without one; SIGHUP
//! swaps the tokens without dropping an open stream.

#![allow(clippy::unwrap_used)]

use std::process::{Command, Stdio};
use std::time::Duration;

use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use uavdc_proto::v1 as pb;
use uavdc_proto::v1::env_client::EnvClient;
use uavdc_proto::v1::session_request::Kind as Rq;
use uavdc_proto::v1::session_response::Kind as Rs;

use crate::common::{self, BIN, Server};

fn start(tokens: &std::path::Path) -> Server {
    let (child, addr) = common::spawn(
        [
            std::ffi::OsStr::new("--addr"),
            "127.0.0.1:0".as_ref(),
            "--auth-token-file".as_ref(),
            tokens.as_os_str(),
        ],
        Stdio::null(),
    );
    Server {
        child,
        url: format!("http://{addr}"),
        metrics: None,
    }
}

fn with_token<T>(msg: T, token: Option<&str>) -> tonic::Request<T> {
    let mut r = tonic::Request::new(msg);
    if let Some(t) = token {
        r.metadata_mut()
            .insert("authorization", format!("Bearer {t}").parse().unwrap());
    }
    r
}

fn create() -> pb::CreateGroupRequest {
    pb::CreateGroupRequest {
        scenario: Some(pb::Scenario {
            num_nodes: Some(5),
            ..Default::default()
        }),
        num_lanes: 2,
        autoreset: 0,
    }
}

#[test]
fn tokens_guard_every_env_call_and_sighup_swaps_them_without_dropping_streams() {
    let dir = std::env::temp_dir().join(format!("uavdc-auth-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let tokens = dir.join("tokens");
    std::fs::write(
        &tokens,
        "# who may use this server\nfirst-token\nsecond-token\n",
    )
    .unwrap();
    let server = start(&tokens);
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let mut c = EnvClient::connect(server.url.clone()).await.unwrap();
        // Probes need no token.
        let channel = tonic::transport::Channel::from_shared(server.url.clone())
            .unwrap()
            .connect()
            .await
            .unwrap();
        let mut health = tonic_health::pb::health_client::HealthClient::new(channel);
        let h = health
            .check(tonic_health::pb::HealthCheckRequest {
                service: "uavdc.v1.Env".into(),
            })
            .await
            .unwrap()
            .into_inner();
        assert_eq!(h.status, 1, "SERVING");

        for (token, says) in [
            (None, "missing token"),
            (Some("first-tokeN"), "wrong token"),
        ] {
            let e = c
                .create_group(with_token(create(), token))
                .await
                .unwrap_err();
            assert_eq!(e.code(), tonic::Code::Unauthenticated, "{e}");
            assert!(e.message().contains(says), "{e}");
            assert!(!e.message().contains("first"), "the token leaks: {e}");
            let e = c
                .describe(with_token(pb::DescribeRequest { group_id: 1 }, token))
                .await
                .unwrap_err();
            assert_eq!(e.code(), tonic::Code::Unauthenticated);
        }
        // The refused calls created nothing: the first group is group 1.
        let g = c
            .create_group(with_token(create(), Some("second-token")))
            .await
            .unwrap()
            .into_inner();
        assert_eq!(g.group_id, 1);

        // A Session stream opened with the first token.
        let (tx, rx) = mpsc::channel(4);
        let mut replies = c
            .session(with_token(ReceiverStream::new(rx), Some("first-token")))
            .await
            .unwrap()
            .into_inner();
        let ping = |id: u64| {
            let tx = tx.clone();
            async move {
                tx.send(pb::SessionRequest {
                    id,
                    kind: Some(Rq::Ping(pb::Ping {
                        payload: vec![7u8].into(),
                    })),
                })
                .await
                .unwrap();
            }
        };
        ping(1).await;
        let r = replies.message().await.unwrap().unwrap();
        assert!(matches!(r.kind, Some(Rs::Pong(_))), "{r:?}");

        // Swap the tokens and send SIGHUP.
        std::fs::write(&tokens, "third-token\n").unwrap();
        assert!(
            Command::new("kill")
                .args(["-HUP", &server.child.id().to_string()])
                .status()
                .unwrap()
                .success()
        );
        let mut swapped = false;
        for _ in 0..100 {
            tokio::time::sleep(Duration::from_millis(20)).await;
            let r = c
                .describe(with_token(
                    pb::DescribeRequest { group_id: 1 },
                    Some("third-token"),
                ))
                .await;
            if r.is_ok() {
                swapped = true;
                break;
            }
        }
        assert!(swapped, "the new token is not accepted after SIGHUP");
        let e = c
            .describe(with_token(
                pb::DescribeRequest { group_id: 1 },
                Some("first-token"),
            ))
            .await
            .unwrap_err();
        assert_eq!(e.code(), tonic::Code::Unauthenticated);
        // The stream opened with the old token goes on.
        ping(2).await;
        let r = replies.message().await.unwrap().unwrap();
        assert_eq!(r.id, 2);
        assert!(matches!(r.kind, Some(Rs::Pong(_))), "{r:?}");
    });
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_token_file_without_tokens_is_refused_at_start() {
    let p = std::env::temp_dir().join(format!("uavdc-no-tokens-{}", std::process::id()));
    std::fs::write(&p, "# none yet\n\n").unwrap();
    let out = Command::new(BIN)
        .args(["--addr", "127.0.0.1:0", "--auth-token-file"])
        .arg(&p)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(64));
    assert!(String::from_utf8_lossy(&out.stderr).contains("holds no token"));
    std::fs::remove_file(&p).unwrap();
}
