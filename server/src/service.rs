//! The `uavdc.v1.Env` service: unary calls for notebooks and the `Session` stream for
//! low-latency stepping, both served by the same handlers over the [`Registry`].

use std::collections::HashSet;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::pin::Pin;
use std::sync::Arc;
use std::time::Instant;

use futures::Stream;
use tokio_util::sync::CancellationToken;
use tonic::{Request, Response, Status, Streaming};
use tracing::{debug, error, info};
use uavdc_proto::v1 as pb;
use uavdc_proto::v1::env_server::Env;

use crate::convert;
use crate::error::ServiceError;
use crate::metrics::Metrics;
use crate::registry::{Group, Registry, step_reply_bytes};

/// State shared by every call and stream.
#[derive(Debug)]
pub struct Shared {
    /// The groups.
    pub registry: Registry,
    /// Cancelled when the server begins shutting down; ends open streams.
    pub shutdown: CancellationToken,
    /// What the server counts (`--metrics-addr` serves it).
    pub metrics: Arc<Metrics>,
}

/// The tonic service.
#[derive(Clone, Debug)]
pub struct EnvService {
    shared: Arc<Shared>,
}

/// Node-lanes above which a step or reset leaves the async workers (see `step_async`).
const BLOCKING_NODE_LANES: usize = 2048;

/// Runs simulation code, turning a panic (a bug) into `INTERNAL` instead of a dead connection.
fn guarded<T>(what: &str, f: impl FnOnce() -> Result<T, ServiceError>) -> Result<T, ServiceError> {
    catch_unwind(AssertUnwindSafe(f))
        .unwrap_or_else(|_| Err(ServiceError::Internal(format!("{what} panicked"))))
}

impl EnvService {
    /// A service over `shared`.
    pub fn new(shared: Arc<Shared>) -> Self {
        Self { shared }
    }

    /// Runs a reset or step of group `id` like [`guarded`], and closes the group when it
    /// panics: its lanes may be half-stepped, and nothing about them can be trusted any more.
    /// The client is told so (`INTERNAL`, naming the group) and a later call on the group is
    /// `NOT_FOUND`.
    fn guarded_group<T>(
        &self,
        what: &str,
        id: u64,
        f: impl FnOnce() -> Result<T, ServiceError>,
    ) -> Result<T, ServiceError> {
        match catch_unwind(AssertUnwindSafe(f)) {
            Ok(r) => r,
            Err(_) => {
                let closed = self.shared.registry.close(id).is_ok();
                error!(
                    group = id,
                    call = what,
                    closed,
                    "panicked: the group is closed"
                );
                Err(ServiceError::Internal(format!(
                    "{what} panicked (a bug in env-server): group {id} is closed, as its lanes cannot be trusted after it; create a new group"
                )))
            }
        }
    }

    async fn create(
        &self,
        req: pb::CreateGroupRequest,
    ) -> Result<pb::CreateGroupResponse, ServiceError> {
        let cfg = convert::scenario_from_proto(req.scenario.as_ref());
        let mode = pb::AutoresetMode::try_from(req.autoreset).map_err(|_| {
            ServiceError::invalid("autoreset", format!("unknown mode {}", req.autoreset))
        })?;
        let shared = self.shared.clone();
        let lanes = req.num_lanes;
        // Building a large map takes a while: keep it off the async workers.
        let (id, slot) = tokio::task::spawn_blocking(move || {
            guarded("create", || {
                shared
                    .registry
                    .create(cfg, lanes, convert::autoreset_from_proto(mode))
            })
        })
        .await
        .map_err(|e| ServiceError::Internal(format!("create task: {e}")))??;
        let spec = convert::spec(&slot.group.lock().env);
        let estimated_bytes = slot.estimated_bytes;
        info!(
            group = id,
            lanes,
            k = spec.num_nodes,
            estimated_bytes,
            live_bytes = self.shared.registry.live_bytes(),
            "group created"
        );
        Ok(pb::CreateGroupResponse {
            group_id: id,
            spec: Some(spec),
            estimated_bytes,
        })
    }

    fn reset(&self, req: &pb::ResetRequest) -> Result<pb::ResetResponse, ServiceError> {
        let slot = self.shared.registry.get(req.group_id)?;
        let mut g = slot.group.lock();
        let Group { env, obs, .. } = &mut *g;
        let lanes = (!req.lanes.is_empty()).then_some(req.lanes.as_slice());
        let mut infos = Vec::new();
        self.guarded_group("reset", req.group_id, || {
            env.reset(lanes, &req.seeds, obs, req.want_info.then_some(&mut infos))
                .map_err(ServiceError::from)
        })?;
        Ok(pb::ResetResponse {
            obs: convert::pack_f32(obs),
            infos: infos.iter().map(convert::info_to_proto).collect(),
        })
    }

    /// A step (or reset) of a large group runs on the blocking pool, so that one client's big
    /// batch never holds an async worker that health checks and other clients need. Small ones
    /// run inline: a thread hop would cost more than the step.
    async fn step_async(&self, req: pb::StepRequest) -> Result<pb::StepResponse, ServiceError> {
        if self.is_large(req.group_id, req.actions.len() / 2)? {
            let svc = self.clone();
            tokio::task::spawn_blocking(move || svc.step(&req))
                .await
                .map_err(|e| ServiceError::Internal(format!("step task: {e}")))?
        } else {
            self.step(&req)
        }
    }

    async fn reset_async(&self, req: pb::ResetRequest) -> Result<pb::ResetResponse, ServiceError> {
        if self.is_large(req.group_id, req.seeds.len())? {
            let svc = self.clone();
            tokio::task::spawn_blocking(move || svc.reset(&req))
                .await
                .map_err(|e| ServiceError::Internal(format!("reset task: {e}")))?
        } else {
            self.reset(&req)
        }
    }

    /// Whether `lanes` lanes of group `id` are enough work for the blocking pool: more than
    /// [`BLOCKING_NODE_LANES`] node-lanes (about 0.2 ms at 0.1 µs per node and lane).
    fn is_large(&self, id: u64, lanes: usize) -> Result<bool, ServiceError> {
        let slot = self.shared.registry.get(id)?;
        Ok(lanes.saturating_mul(slot.num_nodes) > BLOCKING_NODE_LANES)
    }

    fn step(&self, req: &pb::StepRequest) -> Result<pb::StepResponse, ServiceError> {
        let slot = self.shared.registry.get(req.group_id)?;
        let mut g = slot.group.lock();
        let Group { env, batch, .. } = &mut *g;
        let limit = self.shared.registry.limits().max_message_bytes;
        let lanes = (!req.lanes.is_empty()).then_some(req.lanes.as_slice());
        let stepped = lanes.map_or(env.num_lanes(), <[u32]>::len);
        if req.want_info && step_reply_bytes(stepped, &env.world().cfg, true) > limit {
            return Err(ServiceError::exhausted(
                "want_info",
                format!(
                    "a step reply with infos for {} lanes at K = {} could exceed {limit} bytes; step without infos",
                    stepped,
                    env.world().num_nodes()
                ),
                "--max-message-bytes",
            ));
        }
        self.guarded_group("step", req.group_id, || {
            env.step_lanes(lanes, &req.actions, batch, req.want_info)
                .map_err(ServiceError::from)
        })?;
        self.shared.metrics.lane_steps(stepped);
        Ok(convert::step_response(batch))
    }

    fn describe(&self, req: &pb::DescribeRequest) -> Result<pb::DescribeResponse, ServiceError> {
        let slot = self.shared.registry.get(req.group_id)?;
        let g = slot.group.lock();
        Ok(convert::describe(&g.env, slot.estimated_bytes))
    }

    fn close(&self, req: &pb::CloseRequest) -> Result<pb::CloseResponse, ServiceError> {
        self.shared.registry.close(req.group_id)?;
        info!(group = req.group_id, "group closed");
        Ok(pb::CloseResponse {})
    }
}

/// Logs a refused request at debug level and converts it for the wire.
fn reply<T>(call: &str, r: Result<T, ServiceError>) -> Result<Response<T>, Status> {
    match r {
        Ok(v) => Ok(Response::new(v)),
        Err(e) => {
            debug!(call, code = ?e.code(), error = %e, "request refused");
            Err(e.into())
        }
    }
}

type SessionStream = Pin<Box<dyn Stream<Item = Result<pb::SessionResponse, Status>> + Send>>;

#[tonic::async_trait]
impl Env for EnvService {
    async fn create_group(
        &self,
        request: Request<pb::CreateGroupRequest>,
    ) -> Result<Response<pb::CreateGroupResponse>, Status> {
        reply("CreateGroup", self.create(request.into_inner()).await)
    }

    async fn reset(
        &self,
        request: Request<pb::ResetRequest>,
    ) -> Result<Response<pb::ResetResponse>, Status> {
        reply("Reset", self.reset_async(request.into_inner()).await)
    }

    async fn step(
        &self,
        request: Request<pb::StepRequest>,
    ) -> Result<Response<pb::StepResponse>, Status> {
        reply("Step", self.step_async(request.into_inner()).await)
    }

    async fn describe(
        &self,
        request: Request<pb::DescribeRequest>,
    ) -> Result<Response<pb::DescribeResponse>, Status> {
        reply("Describe", EnvService::describe(self, request.get_ref()))
    }

    async fn close(
        &self,
        request: Request<pb::CloseRequest>,
    ) -> Result<Response<pb::CloseResponse>, Status> {
        reply("Close", EnvService::close(self, request.get_ref()))
    }

    type SessionStream = SessionStream;

    async fn session(
        &self,
        request: Request<Streaming<pb::SessionRequest>>,
    ) -> Result<Response<Self::SessionStream>, Status> {
        let peer = request.remote_addr();
        let inbound = request.into_inner();
        self.shared.metrics.session_opened();
        let session = Session {
            svc: self.clone(),
            owned: HashSet::new(),
        };
        debug!(?peer, "session opened");
        let shutdown = self.shared.shutdown.clone();
        // Requests are handled in order, one at a time, inside the response stream itself: no task
        // hop per message. Dropping the stream (client gone) drops the session, which closes the
        // groups it created.
        let stream = futures::stream::unfold(Some((inbound, session)), move |state| {
            let shutdown = shutdown.clone();
            async move {
                let (mut inbound, mut session) = state?;
                let next = tokio::select! {
                    biased;
                    m = inbound.message() => m,
                    () = shutdown.cancelled() => {
                        return Some((Err(ServiceError::ShuttingDown.into()), None));
                    }
                };
                match next {
                    Ok(Some(req)) => {
                        let resp = session.handle(req).await;
                        Some((Ok(resp), Some((inbound, session))))
                    }
                    Ok(None) => None,
                    Err(status) => {
                        debug!(%status, "session stream failed");
                        Some((Err(oversized(status)), None))
                    }
                }
            }
        });
        Ok(Response::new(Box::pin(stream)))
    }
}

/// A stream message over the size limit arrives as tonic's `OUT_OF_RANGE`; report it as the limit
/// it is.
fn oversized(status: Status) -> Status {
    if status.code() == tonic::Code::OutOfRange
        && status.message().contains("message length too large")
    {
        Status::resource_exhausted(format!(
            "request: {} (server limit --max-message-bytes)",
            status.message().trim_start_matches("Error, ")
        ))
    } else {
        status
    }
}

/// One client's stream: the groups it created are closed when it ends.
#[derive(Debug)]
struct Session {
    svc: EnvService,
    /// Groups created on this stream and not yet closed.
    owned: HashSet<u64>,
}

impl Session {
    async fn handle(&mut self, req: pb::SessionRequest) -> pb::SessionResponse {
        use pb::session_request::Kind as Rq;
        use pb::session_response::Kind as Rs;
        let start = Instant::now();
        let method = match &req.kind {
            Some(Rq::CreateGroup(_)) => "Session/CreateGroup",
            Some(Rq::Reset(_)) => "Session/Reset",
            Some(Rq::Step(_)) => "Session/Step",
            Some(Rq::Describe(_)) => "Session/Describe",
            Some(Rq::Close(_)) => "Session/Close",
            Some(Rq::Ping(_)) => "Session/Ping",
            None => "Session/Empty",
        };
        let result = match req.kind {
            Some(Rq::CreateGroup(r)) => self.svc.create(r).await.map(|v| {
                self.owned.insert(v.group_id);
                Rs::CreateGroup(v)
            }),
            Some(Rq::Reset(r)) => self.svc.reset_async(r).await.map(Rs::Reset),
            Some(Rq::Step(r)) => self.svc.step_async(r).await.map(Rs::Step),
            Some(Rq::Describe(r)) => self.svc.describe(&r).map(Rs::Describe),
            Some(Rq::Close(r)) => self.svc.close(&r).map(|v| {
                self.owned.remove(&r.group_id);
                Rs::Close(v)
            }),
            Some(Rq::Ping(p)) => Ok(Rs::Pong(pb::Pong { payload: p.payload })),
            None => Err(ServiceError::invalid("kind", "the request carries no call")),
        };
        let code = result
            .as_ref()
            .map_or_else(ServiceError::code, |_| tonic::Code::Ok);
        self.svc
            .shared
            .metrics
            .call(method, code, Some(start.elapsed().as_secs_f64()));
        let kind = result.unwrap_or_else(|e| {
            debug!(id = req.id, code = ?e.code(), error = %e, "session request refused");
            Rs::Error(pb::Error {
                code: e.code() as i32,
                message: e.to_string(),
            })
        });
        pb::SessionResponse {
            id: req.id,
            kind: Some(kind),
        }
    }
}

impl Drop for Session {
    fn drop(&mut self) {
        self.svc.shared.metrics.session_closed();
        for id in self.owned.drain() {
            if self.svc.shared.registry.close(id).is_ok() {
                info!(group = id, "session ended: closed the group it held");
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use uavdc_sim::{Autoreset, ScenarioConfig};

    #[test]
    fn a_group_whose_step_panics_is_closed_and_its_client_told() {
        let shared = Arc::new(Shared {
            registry: Registry::new(crate::Limits::default()),
            shutdown: CancellationToken::new(),
            metrics: Arc::new(Metrics::new(None)),
        });
        let svc = EnvService::new(shared.clone());
        let cfg = ScenarioConfig {
            num_nodes: Some(3),
            ..ScenarioConfig::default()
        };
        let (id, _) = shared
            .registry
            .create(cfg.clone(), 2, Autoreset::SameStep)
            .unwrap();
        let (other, _) = shared.registry.create(cfg, 1, Autoreset::SameStep).unwrap();
        let ok: Result<u8, _> = svc.guarded_group("step", id, || Ok(7));
        assert_eq!(ok.unwrap(), 7);
        let e = svc
            .guarded_group::<()>("step", id, || panic!("a bug"))
            .unwrap_err();
        assert!(matches!(e, ServiceError::Internal(_)), "{e:?}");
        assert!(
            e.to_string().contains(&format!("group {id} is closed")),
            "{e}"
        );
        assert!(matches!(
            shared.registry.get(id),
            Err(ServiceError::NotFound(_))
        ));
        // Other groups are untouched; an error that is not a panic closes nothing.
        let refused: Result<(), _> = svc.guarded_group("step", other, || {
            Err(ServiceError::invalid("actions", "bad"))
        });
        assert!(refused.is_err());
        shared.registry.get(other).unwrap();
    }
}
