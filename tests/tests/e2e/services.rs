//! Health, reflection, idle reclamation and graceful shutdown.

use std::time::Duration;

use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use tonic_health::pb::HealthCheckRequest;
use tonic_health::pb::health_check_response::ServingStatus;
use tonic_health::pb::health_client::HealthClient;
use uavdc_proto::v1 as pb;
use uavdc_server::ServerConfig;
use uavdc_tests::{TestServer, scenario};

async fn channel(s: &TestServer) -> tonic::transport::Channel {
    tonic::transport::Channel::from_shared(s.server.url())
        .unwrap()
        .connect()
        .await
        .unwrap()
}

#[tokio::test]
async fn health_reports_serving_for_the_env_service() {
    let s = TestServer::default_config().await;
    let mut h = HealthClient::new(channel(&s).await);
    for service in ["", "uavdc.v1.Env"] {
        let r = h
            .check(HealthCheckRequest {
                service: service.into(),
            })
            .await
            .unwrap()
            .into_inner();
        assert_eq!(r.status, ServingStatus::Serving as i32, "{service:?}");
    }
}

/// The service names the reflection service of version `$v` (`v1`, `v1alpha`) lists.
macro_rules! reflected_services {
    ($v:ident, $s:expr) => {{
        use tonic_reflection::pb::$v::ServerReflectionRequest;
        use tonic_reflection::pb::$v::server_reflection_client::ServerReflectionClient;
        use tonic_reflection::pb::$v::server_reflection_request::MessageRequest;
        use tonic_reflection::pb::$v::server_reflection_response::MessageResponse;
        let mut c = ServerReflectionClient::new(channel($s).await);
        let req = ServerReflectionRequest {
            host: String::new(),
            message_request: Some(MessageRequest::ListServices(String::new())),
        };
        let mut stream = c
            .server_reflection_info(tokio_stream::iter([req]))
            .await
            .unwrap()
            .into_inner();
        let r = stream.message().await.unwrap().unwrap();
        let Some(MessageResponse::ListServicesResponse(list)) = r.message_response else {
            panic!("{r:?}")
        };
        list.service
            .into_iter()
            .map(|s| s.name)
            .collect::<Vec<String>>()
    }};
}

#[tokio::test]
async fn reflection_lists_the_env_service() {
    let s = TestServer::default_config().await;
    let names = reflected_services!(v1, &s);
    assert!(names.iter().any(|n| n == "uavdc.v1.Env"), "{names:?}");
    assert!(
        names.iter().any(|n| n == "grpc.health.v1.Health"),
        "{names:?}"
    );
}

#[tokio::test]
async fn reflection_v1alpha_lists_the_env_service_too() {
    let s = TestServer::default_config().await;
    let names = reflected_services!(v1alpha, &s);
    assert!(names.iter().any(|n| n == "uavdc.v1.Env"), "{names:?}");
}

#[tokio::test]
async fn idle_groups_are_reclaimed() {
    let mut s = TestServer::start(ServerConfig {
        idle_timeout: Duration::from_millis(200),
        ..ServerConfig::default()
    })
    .await;
    let (idle, _) = s.create(scenario(3), 1).await;
    let (busy, _) = s.create(scenario(3), 1).await;
    for _ in 0..12 {
        tokio::time::sleep(Duration::from_millis(50)).await;
        s.client
            .describe(pb::DescribeRequest { group_id: busy })
            .await
            .unwrap();
    }
    let e = s
        .client
        .describe(pb::DescribeRequest { group_id: idle })
        .await
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::NotFound);
    s.client
        .describe(pb::DescribeRequest { group_id: busy })
        .await
        .unwrap();
}

#[tokio::test]
async fn shutdown_ends_open_streams_within_the_grace_period() {
    let s = TestServer::start(ServerConfig {
        grace_period: Duration::from_millis(500),
        ..ServerConfig::default()
    })
    .await;
    let mut client = s.connect().await;
    let (tx, rx) = mpsc::channel(1);
    let mut replies = client
        .session(ReceiverStream::new(rx))
        .await
        .unwrap()
        .into_inner();
    tx.send(pb::SessionRequest {
        id: 1,
        kind: Some(pb::session_request::Kind::CreateGroup(
            pb::CreateGroupRequest {
                scenario: Some(scenario(3)),
                num_lanes: 1,
                autoreset: 0,
            },
        )),
    })
    .await
    .unwrap();
    replies.message().await.unwrap().unwrap();
    let started = std::time::Instant::now();
    tokio::time::timeout(Duration::from_secs(3), s.server.shutdown())
        .await
        .expect("shutdown within the grace period")
        .unwrap();
    assert!(started.elapsed() < Duration::from_secs(2));
    let end = replies.message().await;
    assert!(
        matches!(&end, Err(st) if st.code() == tonic::Code::Unavailable) || matches!(end, Ok(None)),
        "{end:?}"
    );
    drop(tx);
}
