//! Lanes spread over one or many environment servers, with failover.
//!
//! The trainer sees `L` global lanes. Each lives in a group on some server; the pool remembers,
//! per lane, the seed of its current episode and the actions taken in it. That is enough to
//! rebuild the lane exactly anywhere (reset with the seed, replay the actions: the servers are
//! deterministic), so when a server fails its lanes are re-created on a live server and the step
//! is re-issued; training goes on as if nothing happened. The same mechanism restores lanes when a
//! run resumes from a checkpoint. A failed server is retried after an exponential backoff; the
//! pool gives up only when every server has failed `max_failures` times in a row.

use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use futures::future::join_all;
use serde::{Deserialize, Serialize};
use tonic::Code;
use tonic::transport::{Channel, Endpoint};
use tracing::{info, warn};
use uavdc_proto::v1 as pb;
use uavdc_proto::v1::env_client::EnvClient;
use uavdc_server::convert::unpack_f32;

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
}

impl Default for RetryPolicy {
    fn default() -> Self {
        Self {
            base: Duration::from_millis(200),
            max: Duration::from_secs(5),
            max_failures: 5,
            call_timeout: Duration::from_secs(60),
        }
    }
}

/// What the pool must know to rebuild one lane anywhere.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LaneState {
    /// Seed of the current episode.
    pub seed: u64,
    /// `[θ, v]` actions taken so far in the current episode.
    pub history: Vec<[f32; 2]>,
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
}

#[derive(Debug)]
struct Server {
    url: String,
    client: EnvClient<Channel>,
    /// Consecutive failures.
    failures: u32,
    /// Not used before this instant (backoff).
    retry_at: Option<Instant>,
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
    /// `Bearer <token>` for servers started with `--auth-token-file`.
    token: Option<tonic::metadata::AsciiMetadataValue>,
}

/// The CA the trainer trusts for `https://` servers (`--ca`; without it, the system's roots).
static CA: std::sync::OnceLock<Vec<u8>> = std::sync::OnceLock::new();

/// Trusts the CA certificate(s) in `path` (PEM) for every `https://` server of this process.
pub fn use_ca_file(path: &std::path::Path) -> anyhow::Result<()> {
    let pem = std::fs::read(path).with_context(|| format!("--ca {}", path.display()))?;
    if !String::from_utf8_lossy(&pem).contains("-----BEGIN CERTIFICATE-----") {
        bail!("--ca {}: no PEM certificate in it", path.display());
    }
    CA.set(pem)
        .map_err(|_| anyhow::anyhow!("a CA is set already"))
}

/// The token the trainer sends to its servers (`--token-file`), set once for the process.
static TOKEN: std::sync::OnceLock<String> = std::sync::OnceLock::new();

/// Reads the token the trainer sends as `authorization: Bearer <token>` from `path` (its first
/// line that is neither blank nor a `#` comment) and uses it for every server of this process.
pub fn use_token_file(path: &std::path::Path) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("--token-file {}", path.display()))?;
    let token = uavdc_server::auth::token_lines(&text)
        .next()
        .with_context(|| format!("--token-file {}: holds no token", path.display()))?;
    if !uavdc_server::auth::is_header_safe(token.as_bytes()) {
        bail!(
            "--token-file {}: the token has a character a header cannot carry (printable ASCII without spaces only)",
            path.display()
        );
    }
    TOKEN
        .set(token.to_owned())
        .map_err(|_| anyhow::anyhow!("a token is set already"))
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
    /// Connects to `urls` and places the lanes (`lanes[i]` says how to start or rebuild lane i),
    /// spreading them evenly; returns the pool and every lane's current observation.
    pub async fn connect(
        urls: &[String],
        scenario: pb::Scenario,
        lanes: Vec<LaneState>,
        autoreset: pb::AutoresetMode,
        retry: RetryPolicy,
    ) -> anyhow::Result<(Self, Vec<f32>)> {
        if urls.is_empty() {
            bail!("no environment server given");
        }
        let mut servers = Vec::with_capacity(urls.len());
        for u in urls {
            let mut ep = Endpoint::from_shared(u.clone())
                .with_context(|| format!("invalid server URL {u:?}"))?
                .connect_timeout(Duration::from_secs(5))
                .tcp_nodelay(true);
            if u.starts_with("https://") {
                let tls = tonic::transport::ClientTlsConfig::new();
                let tls = match CA.get() {
                    Some(pem) => tls.ca_certificate(tonic::transport::Certificate::from_pem(pem)),
                    None => tls.with_native_roots(),
                };
                ep = ep.tls_config(tls).with_context(|| format!("TLS for {u}"))?;
            }
            servers.push(Server {
                url: u.clone(),
                client: EnvClient::new(ep.connect_lazy())
                    .max_decoding_message_size(256 << 20)
                    .max_encoding_message_size(256 << 20),
                failures: 0,
                retry_at: None,
            });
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
            token: TOKEN
                .get()
                .map(|t| format!("Bearer {t}").parse())
                .transpose()
                .context("--token-file: the token is not a valid header value")?,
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

    /// Number of lanes.
    pub fn num_lanes(&self) -> usize {
        self.lanes.len()
    }

    /// Servers not (yet) given up on.
    pub fn live_servers(&self) -> usize {
        self.servers
            .iter()
            .filter(|s| s.failures < self.retry.max_failures)
            .count()
    }

    fn mark_failed(&mut self, srv: usize, why: &str) {
        let s = &mut self.servers[srv];
        s.failures += 1;
        let backoff = (self.retry.base * 2u32.saturating_pow(s.failures - 1)).min(self.retry.max);
        s.retry_at = Some(Instant::now() + backoff);
        warn!(server = %s.url, failures = s.failures, backoff_ms = backoff.as_millis() as u64, cause = why, "environment server failed");
        // Its groups are gone (or unreachable): their lanes must be placed again.
        for slot in &mut self.groups {
            if slot.as_ref().is_some_and(|g| g.server == srv)
                && let Some(g) = slot.take()
            {
                for lane in g.lanes {
                    self.places[lane] = None;
                }
            }
        }
    }

    /// The server to place lanes on: `prefer` if usable, else the usable one holding the fewest
    /// lanes; waits out a backoff when every usable server is backing off.
    async fn pick_server(&self, prefer: Option<usize>) -> anyhow::Result<usize> {
        let usable: Vec<usize> = (0..self.servers.len())
            .filter(|&i| self.servers[i].failures < self.retry.max_failures)
            .collect();
        if usable.is_empty() {
            bail!(
                "no environment server left: every server failed {} times in a row ({})",
                self.retry.max_failures,
                self.servers
                    .iter()
                    .map(|s| s.url.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            );
        }
        let now = Instant::now();
        let ready: Vec<usize> = usable
            .iter()
            .copied()
            .filter(|&i| self.servers[i].retry_at.is_none_or(|t| t <= now))
            .collect();
        if let Some(p) = prefer.filter(|p| ready.contains(p)) {
            return Ok(p);
        }
        let load = |srv: usize| {
            self.groups
                .iter()
                .flatten()
                .filter(|g| g.server == srv)
                .map(|g| g.lanes.len())
                .sum::<usize>()
        };
        if let Some(&best) = ready
            .iter()
            .min_by_key(|&&s| (load(s), self.servers[s].failures, s))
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

    fn request<T>(&self, msg: T) -> tonic::Request<T> {
        let mut r = tonic::Request::new(msg);
        r.set_timeout(self.retry.call_timeout);
        if let Some(t) = &self.token {
            r.metadata_mut().insert("authorization", t.clone());
        }
        r
    }

    async fn try_place(
        &mut self,
        srv: usize,
        lanes: &[usize],
    ) -> Result<Vec<(usize, Vec<f32>)>, tonic::Status> {
        let mut c = self.servers[srv].client.clone();
        let created = c
            .create_group(self.request(pb::CreateGroupRequest {
                scenario: Some(self.scenario.clone()),
                num_lanes: lanes.len() as u32,
                autoreset: self.autoreset as i32,
            }))
            .await?
            .into_inner();
        let id = created.group_id;
        self.spec = created.spec.unwrap_or_default();
        let dim = self.spec.obs_dim as usize;
        let r = c
            .reset(self.request(pb::ResetRequest {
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
                .flat_map(|&j| self.lanes[lanes[j as usize]].history[t])
                .collect();
            let s = c
                .step(self.request(pb::StepRequest {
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

    /// Steps the given global lanes (ascending, no duplicates) with one `[θ, v]` each.
    pub async fn step(&mut self, lanes: &[usize], actions: &[[f32; 2]]) -> anyhow::Result<StepOut> {
        let dim = self.obs_dim();
        let n = lanes.len();
        let mut out = StepOut {
            obs: vec![0.0; n * dim],
            rewards: vec![0.0; n],
            terminated: vec![false; n],
            truncated: vec![false; n],
            finished: Vec::new(),
        };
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
                    let acts: Vec<f32> = ps.iter().flat_map(|&p| actions[p]).collect();
                    let req = pb::StepRequest {
                        group_id: group.map_or(0, |g| g.1),
                        actions: acts,
                        want_info: false,
                        lanes: local,
                    };
                    let mut client = group.map(|(s, _)| self.servers[s].client.clone());
                    let req = self.request(req);
                    async move {
                        match client.as_mut() {
                            Some(c) => c.step(req).await.map(tonic::Response::into_inner),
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

    fn absorb(
        &mut self,
        lanes: &[usize],
        actions: &[[f32; 2]],
        ps: &[usize],
        g: usize,
        r: pb::StepResponse,
        out: &mut StepOut,
    ) -> anyhow::Result<()> {
        let dim = self.obs_dim();
        let obs = unpack_f32(&r.obs);
        if obs.len() != ps.len() * dim || r.rewards.len() != ps.len() {
            bail!(
                "malformed step reply: {} values for {} lanes",
                obs.len(),
                ps.len()
            );
        }
        for (j, &p) in ps.iter().enumerate() {
            out.obs[p * dim..(p + 1) * dim].copy_from_slice(&obs[j * dim..(j + 1) * dim]);
            out.rewards[p] = r.rewards[j];
            out.terminated[p] = r.terminated[j];
            out.truncated[p] = r.truncated[j];
            self.lanes[lanes[p]].history.push(actions[p]);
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

    /// The map and parameters, from any live group (all run the same scenario).
    pub async fn describe(&self) -> anyhow::Result<pb::DescribeResponse> {
        let g = self
            .groups
            .iter()
            .flatten()
            .next()
            .context("no live group")?;
        let mut c = self.servers[g.server].client.clone();
        Ok(
            c.describe(self.request(pb::DescribeRequest { group_id: g.id }))
                .await
                .with_context(|| format!("Describe on {}", self.servers[g.server].url))?
                .into_inner(),
        )
    }

    /// Closes every group (best effort).
    pub async fn close(&mut self) {
        for g in self.groups.iter_mut().filter_map(Option::take) {
            let mut c = self.servers[g.server].client.clone();
            let _ = c.close(pb::CloseRequest { group_id: g.id }).await;
        }
    }
}
