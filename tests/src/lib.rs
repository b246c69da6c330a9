//! Helpers shared by the end-to-end tests: start a real server on `127.0.0.1:0`, connect a real
//! gRPC client, and decode replies.
//!
//! Layout: [`TestServer`] (server + client, and lockstep calls against the library's own lanes),
//! [`obs`] (unpack observations), [`scenario`].

use tonic::transport::Channel;
use uavdc_proto::v1 as pb;
use uavdc_proto::v1::env_client::EnvClient;
use uavdc_server::{RunningServer, ServerConfig};

/// A server running in this process, reached over TCP like any other.
#[derive(Debug)]
pub struct TestServer {
    /// The server.
    pub server: RunningServer,
    /// A connected client.
    pub client: EnvClient<Channel>,
}

impl TestServer {
    /// Starts a server with `config` on `127.0.0.1:0` and connects to it.
    pub async fn start(config: ServerConfig) -> Self {
        let server = uavdc_server::start("127.0.0.1:0".parse().expect("addr"), config)
            .await
            .expect("server starts");
        let client = Self::connect_to(&server.url()).await;
        Self { server, client }
    }

    /// Starts a server with the default configuration.
    pub async fn default_config() -> Self {
        Self::start(ServerConfig::default()).await
    }

    /// A fresh client (its own connection) to this server.
    pub async fn connect(&self) -> EnvClient<Channel> {
        Self::connect_to(&self.server.url()).await
    }

    async fn connect_to(url: &str) -> EnvClient<Channel> {
        EnvClient::connect(url.to_owned())
            .await
            .expect("client connects")
            .max_decoding_message_size(256 << 20)
            .max_encoding_message_size(256 << 20)
    }

    /// Resets every lane of group `id` over the wire and `local` (its [`local_twin`]) with `seeds`,
    /// and checks that both give the same observations.
    pub async fn reset_both(
        &mut self,
        id: u64,
        local: &mut uavdc_sim::VecEnv,
        seeds: &[u64],
    ) -> pb::ResetResponse {
        let r = self
            .client
            .reset(pb::ResetRequest {
                group_id: id,
                seeds: seeds.to_vec(),
                ..Default::default()
            })
            .await
            .expect("reset")
            .into_inner();
        let mut want = Vec::new();
        local
            .reset(None, seeds, &mut want, None)
            .expect("local reset");
        assert_eq!(obs(&r.obs), want, "reset observations");
        r
    }

    /// Steps every lane of group `id` over the wire and `local` into `batch` with `actions`, and
    /// checks that both give the same observation bits; returns the wire's reply for more checks.
    pub async fn step_both(
        &mut self,
        id: u64,
        local: &mut uavdc_sim::VecEnv,
        actions: &[f32],
        want_info: bool,
        batch: &mut uavdc_sim::StepBatch,
    ) -> pb::StepResponse {
        let got = self
            .client
            .step(pb::StepRequest {
                lanes: vec![],
                group_id: id,
                actions: actions.to_vec(),
                want_info,
            })
            .await
            .expect("step")
            .into_inner();
        local.step(actions, batch, want_info).expect("local step");
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&obs(&got.obs)), bits(&batch.obs), "step observations");
        got
    }

    /// Creates a group and returns its id and spec.
    pub async fn create(&mut self, scenario: pb::Scenario, lanes: u32) -> (u64, pb::EnvSpec) {
        let r = self
            .client
            .create_group(pb::CreateGroupRequest {
                scenario: Some(scenario),
                num_lanes: lanes,
                autoreset: pb::AutoresetMode::AutoresetSameStep as i32,
            })
            .await
            .expect("create_group")
            .into_inner();
        (r.group_id, r.spec.expect("spec"))
    }
}

/// The library's own lanes on the scenario a request names: the reference the wire must equal.
pub fn local_twin(scenario: &pb::Scenario, lanes: usize) -> uavdc_sim::VecEnv {
    let cfg = uavdc_server::convert::scenario_from_proto(Some(scenario));
    let world = uavdc_sim::World::new(cfg).expect("a valid scenario");
    uavdc_sim::VecEnv::new(
        std::sync::Arc::new(world),
        lanes,
        uavdc_sim::Autoreset::SameStep,
    )
}

/// Unpacks a little-endian float32 observation buffer.
pub fn obs(bytes: &[u8]) -> Vec<f32> {
    uavdc_server::convert::unpack_f32(bytes)
}

/// A scenario with K nodes and every other field at its model default.
pub fn scenario(k: u32) -> pb::Scenario {
    pb::Scenario {
        num_nodes: Some(k),
        ..Default::default()
    }
}
