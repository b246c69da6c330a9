//! Groups over unary calls.

use uavdc_proto::convert::unpack_f32;
use uavdc_proto::v1 as pb;

use crate::{ConnectOptions, Connection, Error, check_protocol};

/// A connected server.
#[derive(Clone, Debug)]
pub struct Client {
    conn: Connection,
}

impl Client {
    /// Connects to `url` (`http://HOST:PORT` or `https://HOST:PORT`).
    pub async fn connect(url: &str, opts: &ConnectOptions) -> Result<Self, Error> {
        Ok(Self {
            conn: Connection::connect(url, opts).await?,
        })
    }

    /// The connection, for the calls this type does not wrap.
    pub fn connection(&self) -> &Connection {
        &self.conn
    }

    /// Creates a group of `lanes` environments on `scenario` (its unset fields take the server's
    /// defaults); checks that the server speaks this client's protocol version.
    pub async fn create_group(
        &self,
        scenario: pb::Scenario,
        lanes: u32,
        autoreset: pb::AutoresetMode,
    ) -> Result<Group, Error> {
        let r = self
            .conn
            .raw()
            .create_group(self.conn.request(pb::CreateGroupRequest {
                scenario: Some(scenario),
                num_lanes: lanes,
                autoreset: autoreset as i32,
            }))
            .await?
            .into_inner();
        let spec = r.spec.unwrap_or_default();
        if let Err(e) = check_protocol(self.conn.url(), &spec) {
            // Do not leave the group behind on a server this client cannot speak to.
            let _ = self
                .conn
                .raw()
                .close(self.conn.request(pb::CloseRequest {
                    group_id: r.group_id,
                }))
                .await;
            return Err(e);
        }
        Ok(Group {
            conn: self.conn.clone(),
            id: r.group_id,
            lanes,
            spec,
            estimated_bytes: r.estimated_bytes,
        })
    }
}

/// The results of one step of a group (or of the lanes stepped).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Step {
    /// `[lanes][obs_dim]`, after autoreset where the group resets.
    pub obs: Vec<f32>,
    /// Per stepped lane.
    pub rewards: Vec<f64>,
    /// Per stepped lane: the mission ended (all nodes served).
    pub terminated: Vec<bool>,
    /// Per stepped lane: the step budget ran out.
    pub truncated: Vec<bool>,
    /// The episodes that ended in this step.
    pub finished: Vec<pb::EpisodeEnd>,
}

impl Step {
    pub(crate) fn from_proto(
        r: pb::StepResponse,
        lanes: usize,
        obs_dim: usize,
    ) -> Result<Self, Error> {
        let obs = unpack_f32(&r.obs);
        if obs.len() != lanes * obs_dim
            || r.rewards.len() != lanes
            || r.terminated.len() != lanes
            || r.truncated.len() != lanes
        {
            return Err(Error::Reply(format!(
                "a step of {lanes} lanes came back with {} observation values, {} rewards",
                obs.len(),
                r.rewards.len()
            )));
        }
        Ok(Self {
            obs,
            rewards: r.rewards,
            terminated: r.terminated,
            truncated: r.truncated,
            finished: r.finished,
        })
    }
}

/// A group of lanes on one server, stepped with unary calls (see [`crate::Session`] for the
/// stream). Close it with [`Group::close`]; a group nobody closes is reclaimed by the server's
/// idle reaper.
#[derive(Debug)]
pub struct Group {
    conn: Connection,
    id: u64,
    lanes: u32,
    spec: pb::EnvSpec,
    estimated_bytes: u64,
}

impl Group {
    /// The server's id of the group.
    pub fn id(&self) -> u64 {
        self.id
    }

    /// Its spec: observation layout, action bounds, protocol version.
    pub fn spec(&self) -> &pb::EnvSpec {
        &self.spec
    }

    /// Observation length of one lane.
    pub fn obs_dim(&self) -> usize {
        self.spec.obs_dim as usize
    }

    /// Number of lanes.
    pub fn num_lanes(&self) -> usize {
        self.lanes as usize
    }

    /// The bytes the server expects the group to hold (what its memory budget counts).
    pub fn estimated_bytes(&self) -> u64 {
        self.estimated_bytes
    }

    /// Resets every lane with one seed each; returns `[lanes][obs_dim]`.
    pub async fn reset(&self, seeds: &[u64]) -> Result<Vec<f32>, Error> {
        let r = self
            .conn
            .raw()
            .reset(self.conn.request(pb::ResetRequest {
                group_id: self.id,
                lanes: vec![],
                seeds: seeds.to_vec(),
                want_info: false,
            }))
            .await?
            .into_inner();
        Ok(unpack_f32(&r.obs))
    }

    /// Steps every lane with its `[θ, v]` (`actions` is `[lanes][2]`, flat).
    pub async fn step(&self, actions: &[f32]) -> Result<Step, Error> {
        let r = self
            .conn
            .raw()
            .step(self.conn.request(pb::StepRequest {
                group_id: self.id,
                actions: actions.to_vec(),
                want_info: false,
                lanes: vec![],
            }))
            .await?
            .into_inner();
        Step::from_proto(r, self.num_lanes(), self.obs_dim())
    }

    /// The map, the parameters and every lane's position.
    pub async fn describe(&self) -> Result<pb::DescribeResponse, Error> {
        Ok(self
            .conn
            .raw()
            .describe(self.conn.request(pb::DescribeRequest { group_id: self.id }))
            .await?
            .into_inner())
    }

    /// Frees the group on the server.
    pub async fn close(self) -> Result<(), Error> {
        self.conn
            .raw()
            .close(self.conn.request(pb::CloseRequest { group_id: self.id }))
            .await?;
        Ok(())
    }
}
