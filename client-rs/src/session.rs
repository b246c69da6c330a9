//! The `Session` stream: one long-lived stream, requests answered in order, groups that belong to
//! it (the server closes them when the stream ends).

use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use uavdc_proto::convert::unpack_f32;
use uavdc_proto::v1 as pb;
use uavdc_proto::v1::session_request::Kind as Rq;
use uavdc_proto::v1::session_response::Kind as Rs;

use crate::{Connection, Error, Step, check_protocol};

/// Requests that may be in flight before [`Session::send`] waits.
const DEPTH: usize = 8;

/// An open `Session` stream. Requests may be pipelined: [`Session::send`] several, then
/// [`Session::recv`] as many; replies come in request order.
#[derive(Debug)]
pub struct Session {
    url: String,
    tx: mpsc::Sender<pb::SessionRequest>,
    rx: tonic::Streaming<pb::SessionResponse>,
    next_id: u64,
    /// Ids sent and not yet answered, oldest first.
    in_flight: std::collections::VecDeque<u64>,
}

/// A group created on a session.
#[derive(Clone, Debug)]
pub struct SessionGroup {
    /// The server's id of the group.
    pub id: u64,
    /// Number of lanes.
    pub lanes: u32,
    /// Its spec.
    pub spec: pb::EnvSpec,
}

impl Session {
    /// Opens a stream on `conn` (with its token; the stream has no deadline).
    pub async fn open(conn: &Connection) -> Result<Self, Error> {
        let (tx, rx) = mpsc::channel(DEPTH);
        let mut req = tonic::Request::new(ReceiverStream::new(rx));
        // The connection's call deadline would end the stream; keep only its metadata.
        *req.metadata_mut() = conn.request(()).metadata().clone();
        let rx = conn.raw().session(req).await?.into_inner();
        Ok(Self {
            url: conn.url().to_owned(),
            tx,
            rx,
            next_id: 1,
            in_flight: Default::default(),
        })
    }

    /// Sends one request; returns its id.
    pub async fn send(&mut self, kind: Rq) -> Result<u64, Error> {
        let id = self.next_id;
        self.next_id += 1;
        self.tx
            .send(pb::SessionRequest {
                id,
                kind: Some(kind),
            })
            .await
            .map_err(|_| Error::Reply("the session stream is closed".into()))?;
        self.in_flight.push_back(id);
        Ok(id)
    }

    /// The reply to the oldest request in flight; an in-band error becomes [`Error::Status`].
    pub async fn recv(&mut self) -> Result<Rs, Error> {
        let want = self
            .in_flight
            .pop_front()
            .ok_or_else(|| Error::Reply("recv with no request in flight".into()))?;
        let r = self
            .rx
            .message()
            .await?
            .ok_or_else(|| Error::Reply(format!("{} ended the session stream", self.url)))?;
        if r.id != want {
            return Err(Error::Reply(format!(
                "reply {} came for request {want}: replies out of order",
                r.id
            )));
        }
        match r.kind {
            Some(Rs::Error(e)) => Err(Error::Status(tonic::Status::new(
                tonic::Code::from_i32(e.code),
                e.message,
            ))),
            Some(k) => Ok(k),
            None => Err(Error::Reply("an empty reply".into())),
        }
    }

    /// One request and its reply.
    pub async fn call(&mut self, kind: Rq) -> Result<Rs, Error> {
        self.send(kind).await?;
        self.recv().await
    }

    /// An empty round trip.
    pub async fn ping(&mut self) -> Result<(), Error> {
        match self.call(Rq::Ping(pb::Ping::default())).await? {
            Rs::Pong(_) => Ok(()),
            other => Err(unexpected("Ping", &other)),
        }
    }

    /// Creates a group that belongs to this stream; checks the protocol version.
    pub async fn create_group(
        &mut self,
        scenario: pb::Scenario,
        lanes: u32,
        autoreset: pb::AutoresetMode,
    ) -> Result<SessionGroup, Error> {
        match self
            .call(Rq::CreateGroup(pb::CreateGroupRequest {
                scenario: Some(scenario),
                num_lanes: lanes,
                autoreset: autoreset as i32,
            }))
            .await?
        {
            Rs::CreateGroup(c) => {
                let spec = c.spec.unwrap_or_default();
                if let Err(e) = check_protocol(&self.url, &spec) {
                    let _ = self
                        .call(Rq::Close(pb::CloseRequest {
                            group_id: c.group_id,
                        }))
                        .await;
                    return Err(e);
                }
                Ok(SessionGroup {
                    id: c.group_id,
                    lanes,
                    spec,
                })
            }
            other => Err(unexpected("CreateGroup", &other)),
        }
    }

    /// Resets every lane of `g` with one seed each; returns `[lanes][obs_dim]`.
    pub async fn reset(&mut self, g: &SessionGroup, seeds: &[u64]) -> Result<Vec<f32>, Error> {
        match self
            .call(Rq::Reset(pb::ResetRequest {
                group_id: g.id,
                lanes: vec![],
                seeds: seeds.to_vec(),
                want_info: false,
            }))
            .await?
        {
            Rs::Reset(r) => Ok(unpack_f32(&r.obs)),
            other => Err(unexpected("Reset", &other)),
        }
    }

    /// Sends a step of every lane of `g` without waiting (pair it with [`Session::step_recv`]).
    pub async fn step_send(&mut self, g: &SessionGroup, actions: &[f32]) -> Result<(), Error> {
        self.send(Rq::Step(pb::StepRequest {
            group_id: g.id,
            actions: actions.to_vec(),
            want_info: false,
            lanes: vec![],
        }))
        .await
        .map(drop)
    }

    /// The reply to the oldest step sent on `g`.
    pub async fn step_recv(&mut self, g: &SessionGroup) -> Result<Step, Error> {
        match self.recv().await? {
            Rs::Step(r) => Step::from_proto(r, g.lanes as usize, g.spec.obs_dim as usize),
            other => Err(unexpected("Step", &other)),
        }
    }

    /// Steps every lane of `g` and waits for the result.
    pub async fn step(&mut self, g: &SessionGroup, actions: &[f32]) -> Result<Step, Error> {
        self.step_send(g, actions).await?;
        self.step_recv(g).await
    }

    /// The map and parameters of `g`.
    pub async fn describe(&mut self, g: &SessionGroup) -> Result<pb::DescribeResponse, Error> {
        match self
            .call(Rq::Describe(pb::DescribeRequest { group_id: g.id }))
            .await?
        {
            Rs::Describe(d) => Ok(d),
            other => Err(unexpected("Describe", &other)),
        }
    }

    /// Closes `g` (the stream's end would close it too).
    pub async fn close(&mut self, g: SessionGroup) -> Result<(), Error> {
        match self
            .call(Rq::Close(pb::CloseRequest { group_id: g.id }))
            .await?
        {
            Rs::Close(_) => Ok(()),
            other => Err(unexpected("Close", &other)),
        }
    }
}

fn unexpected(call: &str, got: &Rs) -> Error {
    let kind = match got {
        Rs::CreateGroup(_) => "CreateGroup",
        Rs::Reset(_) => "Reset",
        Rs::Step(_) => "Step",
        Rs::Describe(_) => "Describe",
        Rs::Close(_) => "Close",
        Rs::Pong(_) => "Pong",
        Rs::Error(_) => "Error",
    };
    Error::Reply(format!("a {kind} reply to {call}"))
}
