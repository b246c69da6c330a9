//! Lanes spread over one or many environment servers, with failover and exact restore.
//!
//! A learner sees `L` global lanes. Each lives in a group on some server; the pool remembers,
//! per lane, the seed of its current episode and the actions taken in it. That is enough to
//! rebuild the lane exactly anywhere (reset with the seed, replay the actions: the servers are
//! deterministic), so when a server fails its lanes are re-created on a live server and the step
//! is re-issued; training goes on as if nothing happened. The same mechanism restores lanes when a
//! run resumes from a checkpoint. A failed server is retried after an exponential backoff; the
//! pool gives up only when every server has failed `max_failures` times in a row.
//!
//! A `dns:` target among the URLs ([`DnsTarget`]) stands for every address behind its name. The
//! pool re-resolves it every [`RetryPolicy::resolve_every`] (in the background: a step never
//! waits for DNS) and at once whenever no usable server is left. An address new to the answer
//! joins; an address that left the answer is dropped like a failed server (its lanes are rebuilt
//! exactly elsewhere, its groups closed in the background); one that comes back gets a clean
//! record, and so does one still listed that the pool had given up on, at a periodic
//! re-resolution only (so that the pool can still give up).
//!
//! Lanes placed, and lanes rebuilt after a failure, go to the least loaded server. After a server
//! joined or came back, the pool also moves running lanes onto it: at each step, while the most
//! and the least loaded usable servers differ by more than one lane, half the difference moves,
//! taken from the stepped lanes of the most loaded server with the shortest histories (the
//! cheapest to replay), each rebuilt exactly as after a failure. A group left with no lanes is
//! closed in the background.

use std::net::IpAddr;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use futures::future::join_all;
use serde::{Deserialize, Serialize};
use tonic::Code;
use tracing::{info, warn};
use uavdc_proto::convert::unpack_f32;
use uavdc_proto::v1 as pb;

use crate::{ConnectOptions, Connection, DnsTarget, Error, check_protocol};

/// How hard the pool tries before it gives up on the servers.
#[derive(Clone, Debug)]
pub struct RetryPolicy {
    /// First backoff after a failure; doubles per consecutive failure.
    pub base: Duration,
    /// Longest backoff.
    pub max: Duration,
    /// Consecutive failures after which a server is no longer used.
    pub max_failures: u32,
    /// Deadline of one call.
    pub call_timeout: Duration,
    /// How often `dns:` targets are re-resolved, in the background (besides at once whenever no
    /// usable server is left); the answer is taken in at the first step after it arrived.
    /// `Duration::ZERO`: a new re-resolution starts at every step that finds none in flight.
    pub resolve_every: Duration,
}

impl Default for RetryPolicy {
    fn default() -> Self {
        Self {
            base: Duration::from_millis(200),
            max: Duration::from_secs(5),
            max_failures: 5,
            call_timeout: Duration::from_secs(60),
            resolve_every: Duration::from_secs(30),
        }
    }
}

/// What the pool must know to rebuild one lane anywhere.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LaneState {
    /// Seed of the current episode.
    pub seed: u64,
    /// The actions taken so far in the current episode, one lane's action per step (`[θ, v]`
    /// in the paper's model; every UAV's with a fleet).
    pub history: Vec<Vec<f32>>,
}

/// One lane's end of episode within a step.
#[derive(Clone, Debug)]
pub struct Finished {
    /// Global lane.
    pub lane: usize,
    /// The last observation of the ended episode.
    pub final_obs: Vec<f32>,
    /// The episode's metrics.
    pub metrics: pb::EpisodeMetrics,
}

/// The results of one pool step, in the order of the stepped lanes.
#[derive(Clone, Debug, Default)]
pub struct StepOut {
    /// `[lanes][obs_dim]` (after autoreset).
    pub obs: Vec<f32>,
    /// Per stepped lane.
    pub rewards: Vec<f64>,
    /// Per stepped lane.
    pub terminated: Vec<bool>,
    /// Per stepped lane.
    pub truncated: Vec<bool>,
    /// Episodes that ended.
    pub finished: Vec<Finished>,
    /// Per stepped lane, each UAV's credit for the step (MODEL §8; the final step's for a lane
    /// whose episode ended): only with [`EnvPool::want_credits`], empty otherwise.
    pub credits: Vec<Vec<f64>>,
}

#[derive(Debug)]
struct Server {
    url: String,
    conn: Connection,
    /// Consecutive failures.
    failures: u32,
    /// Not used before this instant (backoff).
    retry_at: Option<Instant>,
    /// The `dns:` target (index into `Discovery::targets`) it was found through.
    source: Option<usize>,
    /// Found through a target whose last answer no longer lists it: not used.
    gone: bool,
}

/// One server as the pool sees it ([`EnvPool::servers`]).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ServerState {
    /// Its URL (for a discovered server, `http(s)://IP:PORT`).
    pub url: String,
    /// The `dns:` target it was found through.
    pub target: Option<String>,
    /// Whether lanes may be placed on it (not given up on, still listed by its target).
    pub usable: bool,
    /// Lanes living on it now.
    pub lanes: usize,
}

/// Every target's answer, in the order of the targets.
type Answers = Vec<Result<Vec<IpAddr>, Error>>;

/// The `dns:` targets and their re-resolution.
#[derive(Debug, Default)]
struct Discovery {
    targets: Vec<DnsTarget>,
    /// When the next background re-resolution starts.
    next_at: Option<Instant>,
    /// The background re-resolution in flight: every target's answer, in order.
    inflight: Option<tokio::task::JoinHandle<Answers>>,
}

async fn resolve_all(targets: Vec<DnsTarget>) -> Answers {
    join_all(targets.iter().map(DnsTarget::resolve)).await
}

#[derive(Debug)]
struct Group {
    server: usize,
    id: u64,
    /// Global lane of each local lane.
    lanes: Vec<usize>,
}

/// Where a lane lives now.
#[derive(Clone, Copy, Debug)]
struct Place {
    group: usize,
    local: u32,
}

/// `L` lanes over one or many servers.
#[derive(Debug)]
pub struct EnvPool {
    servers: Vec<Server>,
    /// Groups; a slot is `None` once its server failed.
    groups: Vec<Option<Group>>,
    places: Vec<Option<Place>>,
    /// Per-lane rebuild state.
    pub lanes: Vec<LaneState>,
    scenario: pb::Scenario,
    autoreset: pb::AutoresetMode,
    /// The spec of the groups (identical everywhere).
    pub spec: pb::EnvSpec,
    retry: RetryPolicy,
    opts: ConnectOptions,
    discovery: Discovery,
    /// A server joined or came back, and the lanes may not be spread evenly yet.
    rebalance: bool,
    /// Steps ask for the per-step info, for [`StepOut::credits`].
    credits: bool,
}

impl Drop for EnvPool {
    fn drop(&mut self) {
        if let Some(h) = self.discovery.inflight.take() {
            h.abort();
        }
    }
}

/// Checks a step reply for `n` lanes of a group of `group_lanes` (observations of `dim` values,
/// `obs_len` of them unpacked) before any of it is used: every per-lane field holds one entry per
/// lane, and every finished lane is one of the group's with a whole final observation.
fn check_step_reply(
    r: &pb::StepResponse,
    obs_len: usize,
    n: usize,
    dim: usize,
    group_lanes: usize,
) -> anyhow::Result<()> {
    for (field, got, want) in [
        ("obs", obs_len, n * dim),
        ("rewards", r.rewards.len(), n),
        ("terminated", r.terminated.len(), n),
        ("truncated", r.truncated.len(), n),
    ] {
        if got != want {
            bail!(
                "malformed step reply: {field} holds {got} values for {n} lanes (expected {want})"
            );
        }
    }
    for f in &r.finished {
        if f.lane as usize >= group_lanes {
            bail!(
                "malformed step reply: finished lane {} of a group of {group_lanes} lanes",
                f.lane
            );
        }
        let got = unpack_f32(&f.final_obs).len();
        if got != dim {
            bail!(
                "malformed step reply: the final observation of lane {} holds {got} values (expected {dim})",
                f.lane
            );
        }
    }
    Ok(())
}

/// Whether an error means "this server (or its group) is gone" rather than a bad request.
fn is_server_failure(s: &tonic::Status) -> bool {
    matches!(
        s.code(),
        Code::Unavailable
            | Code::Unknown
            | Code::Cancelled
            | Code::DeadlineExceeded
            | Code::Aborted
            | Code::NotFound
    )
}

impl EnvPool {
    /// Connects to `urls` (with `opts`' CA and token) and places the lanes (`lanes[i]` says how
    /// to start or rebuild lane i), spreading them evenly; returns the pool and every lane's
    /// current observation. `retry.call_timeout` is the deadline of every call. A `dns:` target
    /// in `urls` ([`DnsTarget`]) is resolved now and stands for every address behind its name;
    /// one that is malformed or resolves to no address is an error naming it.
    pub async fn connect(
        urls: &[String],
        opts: &ConnectOptions,
        scenario: pb::Scenario,
        lanes: Vec<LaneState>,
        autoreset: pb::AutoresetMode,
        retry: RetryPolicy,
    ) -> anyhow::Result<(Self, Vec<f32>)> {
        if urls.is_empty() {
            bail!("no environment server given");
        }
        let opts = ConnectOptions {
            call_timeout: Some(retry.call_timeout),
            ..opts.clone()
        };
        let mut servers = Vec::with_capacity(urls.len());
        let mut discovery = Discovery::default();
        for u in urls {
            if DnsTarget::is_dns(u) {
                let t = DnsTarget::parse(u)?;
                let ips = t.resolve().await?;
                info!(target = %u, addresses = ?ips, "resolved");
                for ip in ips {
                    servers.push(discovered(&t, discovery.targets.len(), ip, &opts)?);
                }
                discovery.targets.push(t);
            } else {
                servers.push(Server {
                    url: u.clone(),
                    conn: Connection::lazy(u, &opts).with_context(|| format!("server {u:?}"))?,
                    failures: 0,
                    retry_at: None,
                    source: None,
                    gone: false,
                });
            }
        }
        if !discovery.targets.is_empty() {
            discovery.next_at = Some(Instant::now() + retry.resolve_every);
        }
        let n = lanes.len();
        let mut pool = Self {
            servers,
            groups: Vec::new(),
            places: vec![None; n],
            lanes,
            scenario,
            autoreset,
            spec: pb::EnvSpec::default(),
            retry,
            opts,
            discovery,
            rebalance: false,
            credits: false,
        };
        let mut obs = vec![Vec::new(); n];
        // Contiguous blocks: server s first gets lanes [s·n/S, (s+1)·n/S).
        let s = pool.servers.len();
        for srv in 0..s {
            let block: Vec<usize> = (srv * n / s..(srv + 1) * n / s).collect();
            if block.is_empty() {
                continue;
            }
            for (lane, o) in pool.place(&block, Some(srv)).await? {
                obs[lane] = o;
            }
        }
        Ok((pool, obs.concat()))
    }

    /// Observation length.
    pub fn obs_dim(&self) -> usize {
        self.spec.obs_dim as usize
    }

    /// Values of one lane's action: 2 (`[θ, v]`) in the paper's model; a server that predates
    /// fleets does not send it, and means 2.
    pub fn action_dim(&self) -> usize {
        match self.spec.action_dim {
            0 => 2,
            n => n as usize,
        }
    }

    /// Number of lanes.
    pub fn num_lanes(&self) -> usize {
        self.lanes.len()
    }

    /// Servers not (yet) given up on (and still listed by their `dns:` target).
    pub fn live_servers(&self) -> usize {
        (0..self.servers.len()).filter(|&i| self.usable(i)).count()
    }

    /// Every server the pool knows, in the order it learnt of them; a discovered server that
    /// left its target's answer stays listed, not usable.
    pub fn servers(&self) -> Vec<ServerState> {
        (0..self.servers.len())
            .map(|i| ServerState {
                url: self.servers[i].url.clone(),
                target: self.servers[i]
                    .source
                    .map(|t| self.discovery.targets[t].target().to_owned()),
                usable: self.usable(i),
                lanes: self.load(i),
            })
            .collect()
    }

    /// The URL of the server lane `lane` lives on now (`None` while it waits to be rebuilt).
    pub fn lane_server(&self, lane: usize) -> Option<&str> {
        Some(&self.servers[self.server_of(lane)?].url)
    }

    /// The server lane `lane` lives on now (`None` while it waits to be rebuilt).
    fn server_of(&self, lane: usize) -> Option<usize> {
        let place = self.places.get(lane).copied().flatten()?;
        Some(self.groups[place.group].as_ref()?.server)
    }

    fn usable(&self, srv: usize) -> bool {
        let s = &self.servers[srv];
        !s.gone && s.failures < self.retry.max_failures
    }

    /// Usable and not backing off at `now`: lanes may be placed on it at once.
    fn ready(&self, srv: usize, now: Instant) -> bool {
        self.usable(srv) && self.servers[srv].retry_at.is_none_or(|t| t <= now)
    }

    /// Lanes living on server `srv` (a group keeps the lanes moved away from it, unstepped).
    fn load(&self, srv: usize) -> usize {
        (0..self.places.len())
            .filter(|&l| self.server_of(l) == Some(srv))
            .count()
    }

    /// Moves lanes of `stepped` from the most loaded usable server towards the least loaded one
    /// (see the module's doc): they lose their place and are rebuilt at once by the step. Ends the
    /// rebalancing once the loads differ by at most one lane.
    fn rebalance(&mut self, stepped: &[usize]) {
        let now = Instant::now();
        let ready: Vec<(usize, usize)> = (0..self.servers.len())
            .filter(|&s| self.ready(s, now))
            .map(|s| (self.load(s), s))
            .collect();
        let (Some(&(most, from)), Some(&(least, _))) = (
            ready
                .iter()
                .max_by_key(|&&(l, s)| (l, std::cmp::Reverse(s))),
            ready.iter().min(),
        ) else {
            self.rebalance = false;
            return;
        };
        if most <= least + 1 {
            self.rebalance = false;
            return;
        }
        let mut movable: Vec<usize> = stepped
            .iter()
            .copied()
            .filter(|&l| self.server_of(l) == Some(from))
            .collect();
        movable.sort_by_key(|&l| (self.lanes[l].history.len(), l));
        movable.truncate((most - least) / 2);
        let mut left = Vec::new();
        for &l in &movable {
            if let Some(p) = self.places[l].take() {
                left.push(p.group);
            }
        }
        left.sort_unstable();
        left.dedup();
        info!(server = %self.servers[from].url, lanes = movable.len(), "moving lanes to a less loaded server");
        for g in left {
            if !self.places.iter().flatten().any(|p| p.group == g)
                && let Some(group) = self.groups[g].take()
            {
                self.close_in_background(group.server, vec![group.id]);
            }
        }
    }

    /// Re-resolves every `dns:` target now and follows the answers (see the module's doc); an
    /// error names a target that failed to resolve or resolved to no address, and changes
    /// nothing for that target. Without `dns:` targets, does nothing.
    pub async fn refresh(&mut self) -> anyhow::Result<()> {
        if self.discovery.targets.is_empty() {
            return Ok(());
        }
        if let Some(h) = self.discovery.inflight.take() {
            h.abort();
        }
        let answers = resolve_all(self.discovery.targets.clone()).await;
        self.discovery.next_at = Some(Instant::now() + self.retry.resolve_every);
        let mut first_error = None;
        for (t, answer) in answers.into_iter().enumerate() {
            match answer {
                Ok(ips) => self.follow(t, &ips, true)?,
                Err(e) => {
                    warn!(cause = %e, "re-resolution failed: the servers stay as they were");
                    first_error.get_or_insert(e);
                }
            }
        }
        match first_error {
            Some(e) => Err(e.into()),
            None => Ok(()),
        }
    }

    /// Takes a finished background re-resolution in, and starts the next when it is due.
    async fn poll_discovery(&mut self) -> anyhow::Result<()> {
        if self
            .discovery
            .inflight
            .as_ref()
            .is_some_and(tokio::task::JoinHandle::is_finished)
            && let Some(h) = self.discovery.inflight.take()
        {
            match h.await {
                Ok(answers) => {
                    for (t, answer) in answers.into_iter().enumerate() {
                        match answer {
                            Ok(ips) => self.follow(t, &ips, true)?,
                            // A DNS outage, or a name that lists no ready server for a moment,
                            // is no reason to drop servers that may well be serving.
                            Err(e) => {
                                warn!(cause = %e, "re-resolution failed: the servers stay as they were");
                            }
                        }
                    }
                }
                Err(e) => warn!(cause = %e, "re-resolution task failed"),
            }
        }
        let now = Instant::now();
        if self.discovery.inflight.is_none() && self.discovery.next_at.is_some_and(|t| t <= now) {
            self.discovery.next_at = Some(now + self.retry.resolve_every);
            self.discovery.inflight =
                Some(tokio::spawn(resolve_all(self.discovery.targets.clone())));
        }
        Ok(())
    }

    /// Makes target `t`'s servers those at `ips`: new addresses join, listed ones come back (and,
    /// with `revive`, listed ones given up on get a clean record), the others leave.
    fn follow(&mut self, t: usize, ips: &[IpAddr], revive: bool) -> anyhow::Result<()> {
        let target = self.discovery.targets[t].clone();
        let urls: Vec<String> = ips.iter().map(|&ip| target.url_of(ip)).collect();
        for (ip, url) in ips.iter().zip(&urls) {
            match self
                .servers
                .iter()
                .position(|s| s.source == Some(t) && &s.url == url)
            {
                Some(i) => {
                    let s = &mut self.servers[i];
                    let given_up = s.failures >= self.retry.max_failures;
                    if s.gone || (revive && given_up) {
                        info!(server = %s.url, target = %target.target(), "environment server listed again");
                        s.gone = false;
                        s.failures = 0;
                        s.retry_at = None;
                        self.rebalance = true;
                    }
                }
                None => {
                    let s = discovered(&target, t, *ip, &self.opts)?;
                    info!(server = %s.url, target = %target.target(), "environment server joined");
                    self.servers.push(s);
                    self.rebalance = true;
                }
            }
        }
        for i in 0..self.servers.len() {
            let s = &self.servers[i];
            if s.source == Some(t) && !s.gone && !urls.contains(&s.url) {
                info!(server = %s.url, target = %target.target(), "environment server left: its lanes move");
                self.servers[i].gone = true;
                self.drop_groups(i, true);
            }
        }
        Ok(())
    }

    /// Forgets server `srv`'s groups (their lanes must be placed again); with `close`, closes
    /// them in the background (best effort: a server that left DNS may still be running).
    fn drop_groups(&mut self, srv: usize, close: bool) {
        let mut ids = Vec::new();
        for slot in &mut self.groups {
            if slot.as_ref().is_some_and(|g| g.server == srv)
                && let Some(g) = slot.take()
            {
                for lane in g.lanes {
                    self.places[lane] = None;
                }
                ids.push(g.id);
            }
        }
        if close {
            self.close_in_background(srv, ids);
        }
    }

    /// Closes the groups `ids` of server `srv` in the background (best effort).
    fn close_in_background(&self, srv: usize, ids: Vec<u64>) {
        if ids.is_empty() {
            return;
        }
        let conn = self.servers[srv].conn.clone();
        tokio::spawn(async move {
            for id in ids {
                let _ = conn
                    .raw()
                    .close(conn.request(pb::CloseRequest { group_id: id }))
                    .await;
            }
        });
    }

    fn mark_failed(&mut self, srv: usize, why: &str) {
        let s = &mut self.servers[srv];
        s.failures += 1;
        let backoff = (self.retry.base * 2u32.saturating_pow(s.failures - 1)).min(self.retry.max);
        s.retry_at = Some(Instant::now() + backoff);
        warn!(server = %s.url, failures = s.failures, backoff_ms = backoff.as_millis() as u64, cause = why, "environment server failed");
        // Its groups are gone (or unreachable): their lanes must be placed again.
        self.drop_groups(srv, false);
    }

    /// The server to place lanes on: `prefer` if usable, else the usable one holding the fewest
    /// lanes; waits out a backoff when every usable server is backing off. With none usable, the
    /// `dns:` targets are re-resolved first (addresses new or back in their answers join).
    async fn pick_server(&mut self, prefer: Option<usize>) -> anyhow::Result<usize> {
        let mut usable: Vec<usize> = (0..self.servers.len())
            .filter(|&i| self.usable(i))
            .collect();
        // What re-resolving found, for the error below.
        let mut found = Vec::new();
        if usable.is_empty() && !self.discovery.targets.is_empty() {
            if let Some(h) = self.discovery.inflight.take() {
                h.abort();
            }
            let answers = resolve_all(self.discovery.targets.clone()).await;
            self.discovery.next_at = Some(Instant::now() + self.retry.resolve_every);
            for (t, answer) in answers.into_iter().enumerate() {
                match answer {
                    // No revival of listed servers given up on: the pool must be able to give up.
                    Ok(ips) => {
                        found.push(format!(
                            "{} lists only {}",
                            self.discovery.targets[t].target(),
                            ips.iter()
                                .map(ToString::to_string)
                                .collect::<Vec<_>>()
                                .join(", ")
                        ));
                        self.follow(t, &ips, false)?;
                    }
                    Err(e) => {
                        warn!(cause = %e, "re-resolution with no usable server left failed");
                        found.push(e.to_string());
                    }
                }
            }
            usable = (0..self.servers.len())
                .filter(|&i| self.usable(i))
                .collect();
        }
        if usable.is_empty() {
            let tried: Vec<&str> = self.servers.iter().map(|s| s.url.as_str()).collect();
            bail!(
                "no environment server left: every server failed {} times in a row{} ({}){}",
                self.retry.max_failures,
                if self.discovery.targets.is_empty() {
                    ""
                } else {
                    " or left its name"
                },
                tried.join(", "),
                if found.is_empty() {
                    String::new()
                } else {
                    format!("; re-resolved: {}", found.join("; "))
                }
            );
        }
        let now = Instant::now();
        let ready: Vec<usize> = usable
            .iter()
            .copied()
            .filter(|&i| self.ready(i, now))
            .collect();
        if let Some(p) = prefer.filter(|p| ready.contains(p)) {
            return Ok(p);
        }
        if let Some(&best) = ready
            .iter()
            .min_by_key(|&&s| (self.load(s), self.servers[s].failures, s))
        {
            return Ok(best);
        }
        let (srv, at) = usable
            .iter()
            .filter_map(|&i| self.servers[i].retry_at.map(|t| (i, t)))
            .min_by_key(|&(_, t)| t)
            .context("a backing-off server")?;
        tokio::time::sleep_until(at.into()).await;
        Ok(srv)
    }

    /// Creates a group for `lanes` on one server and rebuilds each lane there (reset with its seed,
    /// replay its history); on failure tries the next server. Returns each lane's observation.
    async fn place(
        &mut self,
        lanes: &[usize],
        prefer: Option<usize>,
    ) -> anyhow::Result<Vec<(usize, Vec<f32>)>> {
        let mut prefer = prefer;
        loop {
            let srv = self.pick_server(prefer.take()).await?;
            match self.try_place(srv, lanes).await {
                Ok(obs) => {
                    self.servers[srv].failures = 0;
                    self.servers[srv].retry_at = None;
                    return Ok(obs);
                }
                Err(status) if is_server_failure(&status) => {
                    self.mark_failed(srv, &status.to_string());
                }
                Err(status) => {
                    return Err(anyhow::anyhow!(
                        "{} refused the group: {}: {}",
                        self.servers[srv].url,
                        status.code(),
                        status.message()
                    ));
                }
            }
        }
    }

    async fn try_place(
        &mut self,
        srv: usize,
        lanes: &[usize],
    ) -> Result<Vec<(usize, Vec<f32>)>, tonic::Status> {
        let conn = self.servers[srv].conn.clone();
        let mut c = conn.raw();
        let created = c
            .create_group(conn.request(pb::CreateGroupRequest {
                scenario: Some(self.scenario.clone()),
                num_lanes: lanes.len() as u32,
                autoreset: self.autoreset as i32,
            }))
            .await?
            .into_inner();
        let id = created.group_id;
        let spec = created.spec.unwrap_or_default();
        if let Err(e) = check_protocol(conn.url(), &spec) {
            let _ = c
                .close(conn.request(pb::CloseRequest { group_id: id }))
                .await;
            // Not a server failure: no other server of the same release would do better.
            return Err(tonic::Status::failed_precondition(e.to_string()));
        }
        self.spec = spec;
        let dim = self.spec.obs_dim as usize;
        let r = c
            .reset(conn.request(pb::ResetRequest {
                group_id: id,
                lanes: vec![],
                seeds: lanes.iter().map(|&l| self.lanes[l].seed).collect(),
                want_info: false,
            }))
            .await?
            .into_inner();
        let mut obs: Vec<Vec<f32>> = unpack_f32(&r.obs)
            .chunks_exact(dim)
            .map(<[f32]>::to_vec)
            .collect();
        // Replay every lane's history in lockstep: step t moves the lanes with more than t actions.
        let longest = lanes
            .iter()
            .map(|&l| self.lanes[l].history.len())
            .max()
            .unwrap_or(0);
        for t in 0..longest {
            let local: Vec<u32> = (0..lanes.len() as u32)
                .filter(|&j| self.lanes[lanes[j as usize]].history.len() > t)
                .collect();
            let actions: Vec<f32> = local
                .iter()
                .flat_map(|&j| self.lanes[lanes[j as usize]].history[t].iter().copied())
                .collect();
            let s = c
                .step(conn.request(pb::StepRequest {
                    group_id: id,
                    actions,
                    want_info: false,
                    lanes: local.clone(),
                }))
                .await?
                .into_inner();
            for (j, o) in local.iter().zip(unpack_f32(&s.obs).chunks_exact(dim)) {
                obs[*j as usize] = o.to_vec();
            }
            if let Some(f) = s.finished.first() {
                return Err(tonic::Status::internal(format!(
                    "replaying lane {} ended its episode early: the server is not deterministic or the history is corrupt",
                    lanes[f.lane as usize]
                )));
            }
        }
        let g = self.groups.len();
        self.groups.push(Some(Group {
            server: srv,
            id,
            lanes: lanes.to_vec(),
        }));
        for (j, &lane) in lanes.iter().enumerate() {
            self.places[lane] = Some(Place {
                group: g,
                local: j as u32,
            });
        }
        info!(server = %self.servers[srv].url, group = id, lanes = lanes.len(), replayed = longest, "lanes placed");
        Ok(lanes.iter().copied().zip(obs).collect())
    }

    /// Steps the given global lanes (ascending, no duplicates) with one action each: `[θ, v]`
    /// in the paper's model, or `spec.action_dim` values (every UAV's) with a fleet or altitude
    /// control.
    pub async fn step<A: AsRef<[f32]>>(
        &mut self,
        lanes: &[usize],
        actions: &[A],
    ) -> anyhow::Result<StepOut> {
        let dim = self.obs_dim();
        let n = lanes.len();
        let want = self.action_dim();
        if actions.len() != n {
            bail!("{} actions for {n} lanes", actions.len());
        }
        if let Some(a) = actions.iter().find(|a| a.as_ref().len() != want) {
            bail!(
                "an action of {} values; a lane's action has {want} ({})",
                a.as_ref().len(),
                self.spec.action_names.join(", ")
            );
        }
        // Checked before anything is sent: a lane out of range would index past the pool's
        // state, and one given twice would record its history twice, which breaks the exact
        // rebuild after a server fails.
        let mut seen = vec![false; self.lanes.len()];
        for &l in lanes {
            match seen.get_mut(l) {
                None => bail!(
                    "lane {l} is not one of the pool's {} lanes (0..{})",
                    self.lanes.len(),
                    self.lanes.len()
                ),
                Some(true) => bail!("lane {l} is given twice in one step"),
                Some(s) => *s = true,
            }
        }
        let mut out = StepOut {
            obs: vec![0.0; n * dim],
            rewards: vec![0.0; n],
            terminated: vec![false; n],
            truncated: vec![false; n],
            finished: Vec::new(),
            credits: if self.credits {
                vec![Vec::new(); n]
            } else {
                Vec::new()
            },
        };
        self.poll_discovery().await?;
        if self.rebalance {
            self.rebalance(lanes);
        }
        let mut pending: Vec<usize> = (0..n).collect(); // positions in `lanes`
        while !pending.is_empty() {
            // Lanes whose server failed are placed again first.
            let homeless: Vec<usize> = pending
                .iter()
                .map(|&p| lanes[p])
                .filter(|&l| self.places[l].is_none())
                .collect();
            if !homeless.is_empty() {
                self.place(&homeless, None).await?;
            }
            // One request per group.
            let mut per_group: Vec<(usize, Vec<usize>)> = Vec::new();
            for &p in &pending {
                let place = self.places[lanes[p]].context("placed lane")?;
                match per_group.iter_mut().find(|(g, _)| *g == place.group) {
                    Some((_, v)) => v.push(p),
                    None => per_group.push((place.group, vec![p])),
                }
            }
            let calls: Vec<_> = per_group
                .iter()
                .map(|(g, ps)| {
                    let group = self.groups[*g].as_ref().map(|gr| (gr.server, gr.id));
                    let local: Vec<u32> = ps
                        .iter()
                        .filter_map(|&p| self.places[lanes[p]].map(|pl| pl.local))
                        .collect();
                    let acts: Vec<f32> = ps
                        .iter()
                        .flat_map(|&p| actions[p].as_ref().iter().copied())
                        .collect();
                    let req = pb::StepRequest {
                        group_id: group.map_or(0, |g| g.1),
                        actions: acts,
                        want_info: self.credits,
                        lanes: local,
                    };
                    let conn = group.map(|(s, _)| self.servers[s].conn.clone());
                    async move {
                        match conn {
                            Some(c) => c
                                .raw()
                                .step(c.request(req))
                                .await
                                .map(tonic::Response::into_inner),
                            None => Err(tonic::Status::not_found("group lost")),
                        }
                    }
                })
                .collect();
            let results: Vec<_> = per_group.into_iter().zip(join_all(calls).await).collect();
            // Successes first: a failure below drops every group of its server, and a success on
            // that server in this same round must be recorded before.
            let mut failed = Vec::new();
            for ((g, ps), res) in results {
                match res {
                    Ok(r) => {
                        let srv = self.groups[g].as_ref().map_or(0, |gr| gr.server);
                        self.servers[srv].failures = 0;
                        self.absorb(lanes, actions, &ps, g, r, &mut out)?;
                    }
                    Err(status) if is_server_failure(&status) => failed.push((g, ps, status)),
                    Err(status) => bail!("step refused: {}: {}", status.code(), status.message()),
                }
            }
            let mut retry = Vec::new();
            for (g, ps, status) in failed {
                if let Some(srv) = self.groups[g].as_ref().map(|gr| gr.server) {
                    self.mark_failed(srv, &status.to_string());
                }
                retry.extend(ps);
            }
            pending = retry;
        }
        Ok(out)
    }

    fn absorb<A: AsRef<[f32]>>(
        &mut self,
        lanes: &[usize],
        actions: &[A],
        ps: &[usize],
        g: usize,
        r: pb::StepResponse,
        out: &mut StepOut,
    ) -> anyhow::Result<()> {
        let dim = self.obs_dim();
        let obs = unpack_f32(&r.obs);
        let group_lanes = self.groups[g].as_ref().context("group")?.lanes.len();
        // Everything is checked before anything is written: a malformed reply changes no lane.
        check_step_reply(&r, obs.len(), ps.len(), dim, group_lanes)?;
        let credits = if self.credits {
            self.reply_credits(lanes, ps, &r)?
        } else {
            Vec::new()
        };
        for (&p, c) in ps.iter().zip(credits) {
            out.credits[p] = c;
        }
        for (j, &p) in ps.iter().enumerate() {
            out.obs[p * dim..(p + 1) * dim].copy_from_slice(&obs[j * dim..(j + 1) * dim]);
            out.rewards[p] = r.rewards[j];
            out.terminated[p] = r.terminated[j];
            out.truncated[p] = r.truncated[j];
            self.lanes[lanes[p]]
                .history
                .push(actions[p].as_ref().to_vec());
        }
        let group_lanes = &self.groups[g].as_ref().context("group")?.lanes;
        for f in r.finished {
            let lane = *group_lanes
                .get(f.lane as usize)
                .context("finished lane out of range")?;
            let st = &mut self.lanes[lane];
            st.history.clear();
            st.seed = f.next_seed;
            out.finished.push(Finished {
                lane,
                final_obs: unpack_f32(&f.final_obs),
                metrics: f.metrics.unwrap_or_default(),
            });
        }
        out.finished.sort_by_key(|f| f.lane);
        Ok(())
    }

    /// Whether steps ask the servers for the per-step info, to give each UAV's credit
    /// ([`StepOut::credits`]); off by default (the info is large).
    pub fn want_credits(&mut self, on: bool) {
        self.credits = on;
    }

    /// Each UAV's credit per lane of a step reply for the pool positions `ps`: from the lane's
    /// info, or, for a lane whose episode ended (its info is the next episode's reset state),
    /// from its episode's final info.
    fn reply_credits(
        &self,
        lanes: &[usize],
        ps: &[usize],
        r: &pb::StepResponse,
    ) -> anyhow::Result<Vec<Vec<f64>>> {
        let uavs = |i: &pb::StepInfo| i.uavs.iter().map(|u| u.credit).collect::<Vec<f64>>();
        if r.infos.len() != ps.len() {
            bail!(
                "malformed step reply: infos holds {} entries for {} lanes (asked for)",
                r.infos.len(),
                ps.len()
            );
        }
        let mut out: Vec<Vec<f64>> = r.infos.iter().map(uavs).collect();
        for f in &r.finished {
            let info = f.final_info.as_ref().with_context(|| {
                format!(
                    "malformed step reply: lane {} ended without its final info",
                    f.lane
                )
            })?;
            let j = ps
                .iter()
                .position(|&p| self.places[lanes[p]].is_some_and(|pl| pl.local == f.lane))
                .with_context(|| format!("finished lane {} was not stepped", f.lane))?;
            out[j] = uavs(info);
        }
        Ok(out)
    }

    /// The map and parameters, from any live group (all run the same scenario).
    pub async fn describe(&self) -> anyhow::Result<pb::DescribeResponse> {
        let g = self
            .groups
            .iter()
            .flatten()
            .next()
            .context("no live group")?;
        let conn = &self.servers[g.server].conn;
        Ok(conn
            .raw()
            .describe(conn.request(pb::DescribeRequest { group_id: g.id }))
            .await
            .with_context(|| format!("Describe on {}", self.servers[g.server].url))?
            .into_inner())
    }

    /// Closes every group (best effort).
    pub async fn close(&mut self) {
        for g in self.groups.iter_mut().filter_map(Option::take) {
            let conn = &self.servers[g.server].conn;
            let _ = conn
                .raw()
                .close(conn.request(pb::CloseRequest { group_id: g.id }))
                .await;
        }
    }
}

/// The server at `ip` found through target `t`.
fn discovered(
    target: &DnsTarget,
    t: usize,
    ip: IpAddr,
    opts: &ConnectOptions,
) -> anyhow::Result<Server> {
    let url = target.url_of(ip);
    let domain = target.tls().then(|| target.name().trim_end_matches('.'));
    Ok(Server {
        conn: Connection::lazy_as(&url, domain, opts)
            .with_context(|| format!("server {url:?} of {}", target.target()))?,
        url,
        failures: 0,
        retry_at: None,
        source: Some(t),
        gone: false,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use uavdc_proto::convert::pack_f32;

    /// A well-formed reply for `n` lanes of `dim` values, lane 1 of them finished.
    fn reply(n: usize, dim: usize) -> pb::StepResponse {
        pb::StepResponse {
            obs: pack_f32(&vec![0.5; n * dim]),
            rewards: vec![0.0; n],
            terminated: vec![false; n],
            truncated: vec![false; n],
            finished: vec![pb::EpisodeEnd {
                lane: 1,
                final_obs: pack_f32(&vec![0.25; dim]),
                ..Default::default()
            }],
            infos: Vec::new(),
        }
    }

    fn check(r: &pb::StepResponse) -> Result<(), String> {
        check_step_reply(r, unpack_f32(&r.obs).len(), 3, 7, 4).map_err(|e| e.to_string())
    }

    #[test]
    fn a_malformed_step_reply_is_refused_naming_the_field() {
        assert_eq!(check(&reply(3, 7)), Ok(()));
        let mut cases: Vec<(pb::StepResponse, &str)> = Vec::new();
        let mut r = reply(3, 7);
        r.obs = pack_f32(&[0.0; 20]);
        cases.push((r, "obs holds 20 values for 3 lanes (expected 21)"));
        let mut r = reply(3, 7);
        r.rewards.pop();
        cases.push((r, "rewards holds 2 values for 3 lanes (expected 3)"));
        let mut r = reply(3, 7);
        r.terminated.push(true);
        cases.push((r, "terminated holds 4 values for 3 lanes (expected 3)"));
        let mut r = reply(3, 7);
        r.truncated.clear();
        cases.push((r, "truncated holds 0 values for 3 lanes (expected 3)"));
        let mut r = reply(3, 7);
        r.finished[0].lane = 4;
        cases.push((r, "finished lane 4 of a group of 4 lanes"));
        let mut r = reply(3, 7);
        r.finished[0].final_obs = pack_f32(&[0.0; 6]);
        cases.push((
            r,
            "the final observation of lane 1 holds 6 values (expected 7)",
        ));
        for (r, says) in cases {
            let e = check(&r).unwrap_err();
            assert_eq!(e, format!("malformed step reply: {says}"));
        }
    }
}
