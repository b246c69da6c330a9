//! The training loop (MODEL §5): act with exploration noise, step every lane over gRPC, store the
//! transitions, one TD3 update per environment step once the buffer is warm, σ decayed per
//! episode; metrics per episode, checkpoints every N episodes, at the end and on SIGINT/SIGTERM,
//! and an exact resume.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use indicatif::{ProgressBar, ProgressStyle};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};
use tracing::{info, warn};
use uavdc_proto::v1 as pb;

use crate::checkpoint::{self, Tensors};
use crate::config::TrainConfig;
use crate::envs::{EnvPool, Envs, LaneState, RetryPolicy};
use crate::metrics::{EpisodeRecord, MetricsWriter};
use uavdc_learner::backend::Named;
use uavdc_learner::replay::{Batch, Replay};
use uavdc_learner::td3::Agent;
use uavdc_learner::{Backend, Learner};

/// The checkpoint file of a run directory.
pub fn checkpoint_path(run_dir: &Path) -> PathBuf {
    run_dir.join("checkpoint.safetensors")
}

/// Generator streams of one run, all from `TrainConfig::seed`.
const STREAM_INIT: u64 = 0;
const STREAM_EXPLORE: u64 = 1;
const STREAM_UPDATE: u64 = 2;

fn rng(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(stream);
    r
}

/// Losses accumulated since the last episode ended.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
struct LossAcc {
    critic_sum: f64,
    critic_n: u64,
    actor_sum: f64,
    actor_n: u64,
}

impl LossAcc {
    fn take(&mut self) -> (Option<f64>, Option<f64>) {
        let c = (self.critic_n > 0).then(|| self.critic_sum / self.critic_n as f64);
        let a = (self.actor_n > 0).then(|| self.actor_sum / self.actor_n as f64);
        *self = Self::default();
        (c, a)
    }
}

/// Everything of a run that is not a tensor, as saved in the checkpoint.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct State {
    format: u32,
    config: TrainConfig,
    episodes: u64,
    env_steps: u64,
    sigma: f64,
    updates: u64,
    actor_adam_step: u64,
    critic_adam_step: u64,
    /// ChaCha word positions, as decimal strings (u128).
    explore_pos: String,
    update_pos: String,
    replay_len: usize,
    replay_pos: usize,
    lanes: Vec<LaneState>,
    losses: LossAcc,
    metrics_rows: u64,
    wall_s: f64,
    update_s: f64,
}

/// How a training run ended.
#[derive(Clone, Debug, PartialEq)]
pub struct Summary {
    /// Episodes done in total.
    pub episodes: u64,
    /// Environment steps in total.
    pub env_steps: u64,
    /// Critic updates in total.
    pub updates: u64,
    /// Completion rate over the last `recent_episodes` episodes of this invocation.
    pub recent_completion: f64,
    /// Episodes behind `recent_completion` (≤ 100).
    pub recent_episodes: usize,
    /// Training seconds in total (resumes included).
    pub wall_s: f64,
    /// Seconds spent in TD3 updates.
    pub update_s: f64,
    /// Stopped by SIGINT/SIGTERM before the budget.
    pub interrupted: bool,
    /// Why it stopped: `budget`, `converged` or `interrupted`.
    pub stop: &'static str,
    /// The convergence rule's verdict when it stopped the run.
    pub stop_detail: Option<String>,
}

/// `stop.json` of a run directory: how a finished run (not an interrupted one) ended.
pub fn stop_path(run_dir: &Path) -> PathBuf {
    run_dir.join("stop.json")
}

/// Appends one line about this invocation of [`train`] to the run's `invocations.jsonl`: the
/// trainer's commit, the episodes it started and ended at, its threads, whether it flushed
/// subnormals and how it ended.
fn log_invocation(run_dir: &Path, line: &serde_json::Value) -> anyhow::Result<()> {
    use std::io::Write;
    let p = run_dir.join("invocations.jsonl");
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&p)
        .with_context(|| format!("cannot write {}", p.display()))?;
    writeln!(f, "{line}")?;
    f.sync_all()?;
    Ok(())
}

/// Sets a flag on SIGINT or SIGTERM (the loop checkpoints and stops at the next step).
fn install_signal_flag(rt: &tokio::runtime::Runtime) -> Arc<AtomicBool> {
    let flag = Arc::new(AtomicBool::new(false));
    let f = flag.clone();
    rt.spawn(async move {
        let ctrl_c = tokio::signal::ctrl_c();
        let mut term =
            match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
                Ok(t) => t,
                Err(_) => return,
            };
        tokio::select! {
            _ = ctrl_c => {}
            _ = term.recv() => {}
        }
        warn!("signal received: checkpointing and stopping after this step");
        f.store(true, Ordering::SeqCst);
    });
    flag
}

/// A training run in progress.
struct Trainer {
    cfg: TrainConfig,
    agent: Learner,
    replay: Replay,
    /// The minibatch each update samples into (reused: no allocation per update).
    batch: Batch,
    explore: ChaCha8Rng,
    update: ChaCha8Rng,
    episodes: u64,
    env_steps: u64,
    sigma: f64,
    losses: LossAcc,
    metrics: MetricsWriter,
    wall_before: f64,
    update_before: f64,
    started: Instant,
    update_time: Duration,
    recent: std::collections::VecDeque<bool>,
}

impl Trainer {
    /// The learner's tensors (in its backend's own names) and the replay's.
    fn tensors(&self) -> (Tensors, uavdc_learner::backend::State) {
        let learner = self.agent.state();
        let mut t = learner.tensors.clone();
        t.extend(self.replay.tensors());
        (t, learner)
    }

    fn state(&self, c: &uavdc_learner::backend::State, lanes: &[LaneState]) -> State {
        State {
            format: 1,
            config: self.cfg.clone(),
            episodes: self.episodes,
            env_steps: self.env_steps,
            sigma: self.sigma,
            updates: c.updates,
            actor_adam_step: c.actor_step,
            critic_adam_step: c.critic_step,
            explore_pos: self.explore.get_word_pos().to_string(),
            update_pos: self.update.get_word_pos().to_string(),
            replay_len: self.replay.len,
            replay_pos: self.replay.pos,
            lanes: lanes.to_vec(),
            losses: self.losses,
            metrics_rows: self.metrics.rows,
            wall_s: self.wall_s(),
            update_s: self.update_s(),
        }
    }

    fn wall_s(&self) -> f64 {
        self.wall_before + self.started.elapsed().as_secs_f64()
    }

    fn update_s(&self) -> f64 {
        self.update_before + self.update_time.as_secs_f64()
    }

    fn checkpoint(&self, lanes: &[LaneState]) -> anyhow::Result<()> {
        let (tensors, learner) = self.tensors();
        let state = serde_json::to_string(&self.state(&learner, lanes))?;
        checkpoint::write(&checkpoint_path(&self.cfg.run_dir), &tensors, &state)
    }

    /// One batched step of every lane, the transitions, and one update per environment step.
    fn step(
        &mut self,
        envs: &Envs,
        pool: &mut EnvPool,
        obs: &mut Vec<f32>,
    ) -> anyhow::Result<Vec<EpisodeRecord>> {
        let lanes = pool.num_lanes();
        let dim = pool.obs_dim();
        let map = self.cfg.action_map();
        let na = map.dim();
        let mean = self.agent.act(obs, lanes);
        let mut norm = Vec::with_capacity(lanes);
        for m in mean.chunks_exact(na) {
            let a: Vec<f32> = m
                .iter()
                .map(|&x| {
                    let e: f64 = self.explore.sample(StandardNormal);
                    (f64::from(x) + self.sigma * e).clamp(-1.0, 1.0) as f32
                })
                .collect();
            norm.push(a);
        }
        let env_actions: Vec<Vec<f32>> = norm.iter().map(|a| map.apply(a)).collect();
        let all: Vec<usize> = (0..lanes).collect();
        let out = envs.rt.block_on(pool.step(&all, &env_actions))?;
        for i in 0..lanes {
            let next = match out.finished.iter().find(|f| f.lane == i) {
                Some(f) => &f.final_obs[..],
                None => &out.obs[i * dim..(i + 1) * dim],
            };
            self.replay.push(
                &obs[i * dim..(i + 1) * dim],
                &norm[i],
                out.rewards[i] as f32,
                next,
                out.terminated[i],
                out.truncated[i],
            );
        }
        self.env_steps += lanes as u64;
        let t = &self.cfg.td3;
        for _ in 0..lanes {
            if self.replay.len <= t.learning_starts {
                break;
            }
            let started = Instant::now();
            self.replay.sample_into(&mut self.batch, &mut self.update);
            // The learner draws its target-policy noise from the same generator, after the
            // minibatch.
            let s = self.agent.update(&self.batch, &mut self.update);
            self.update_time += started.elapsed();
            tracing::trace!(
                update = self.agent.updates(),
                critic_loss = s.critic_loss,
                replay = self.replay.len,
                "update"
            );
            self.losses.critic_sum += s.critic_loss;
            self.losses.critic_n += 1;
            if let Some(a) = s.actor_loss {
                self.losses.actor_sum += a;
                self.losses.actor_n += 1;
            }
        }
        *obs = out.obs;
        let mut records = Vec::new();
        for f in out.finished {
            self.episodes += 1;
            let (critic_loss, actor_loss) = self.losses.take();
            let m = f.metrics;
            records.push(EpisodeRecord {
                episode: self.episodes,
                lane: f.lane as u32,
                episode_return: m.episode_return,
                steps: m.steps,
                completed: m.completed,
                completion_time: m.completion_time,
                energy: m.flight_energy,
                served: m.served,
                los_ratio: m.los_service_ratio,
                path_length: m.path_length,
                boundary_violations: m.boundary_violations,
                critic_loss,
                actor_loss,
                sigma: self.sigma,
                env_steps: self.env_steps,
                updates: self.agent.updates(),
                wall_s: self.wall_s(),
            });
            self.sigma *= t.sigma_decay;
        }
        Ok(records)
    }
}

/// The learner's part of a checkpoint: its tensors (everything but the replay's) and counters.
fn learner_state(t: &Tensors, s: &State) -> uavdc_learner::backend::State {
    uavdc_learner::backend::State {
        tensors: t
            .iter()
            .filter(|(k, _)| !k.starts_with("replay."))
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect(),
        updates: s.updates,
        actor_step: s.actor_adam_step,
        critic_step: s.critic_adam_step,
    }
}

/// Reads the config saved in a run's checkpoint.
pub fn checkpoint_config(run_dir: &Path) -> anyhow::Result<TrainConfig> {
    let (_, state) = checkpoint::read(&checkpoint_path(run_dir))?;
    let s: State = serde_json::from_str(&state).context("checkpoint state")?;
    Ok(s.config)
}

/// The policy-only checkpoint of a run directory (written by [`write_policy`]).
pub fn policy_path(run_dir: &Path) -> PathBuf {
    run_dir.join("policy.safetensors")
}

/// The checkpoint a run directory (or a shipped model's directory) evaluates with: the full
/// checkpoint when there is one, else the policy-only one.
pub fn resolve_checkpoint(p: &Path) -> PathBuf {
    if !p.is_dir() {
        return p.to_path_buf();
    }
    let full = checkpoint_path(p);
    if full.exists() { full } else { policy_path(p) }
}

/// Observations in a policy file's probe (`probe.obs`, `probe.actions`).
const PROBE_ROWS: usize = 16;

/// What a policy-only checkpoint says about itself, beside its tensors.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct PolicyState {
    /// `"uavdc.policy"`.
    format: String,
    /// Version of this layout.
    version: u32,
    config: TrainConfig,
    /// The actor's parameter names, in storage order (each a tensor `actor.<name>`).
    params: Vec<String>,
    /// The observation layout the actor reads (K, and which tricks shape its input).
    k: usize,
    information_enhancement: bool,
    dimension_spread: bool,
    /// The maps from the actor's `[-1, 1]²` to `[θ, v]`.
    v_max: f64,
    /// M, UAVs per lane: the actor outputs `[θ, v(, h)]` for each (absent in files of the
    /// single-UAV trainer: 1).
    #[serde(default = "one_uav")]
    num_uavs: usize,
    /// `[h_min, h_max]` with altitude control: the map of each UAV's third output (MODEL §8).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    altitude_range: Option<[f64; 2]>,
    episodes: u64,
    updates: u64,
    commit: String,
}

fn one_uav() -> usize {
    1
}

/// Writes the actor of the checkpoint at `checkpoint` to `out` as a policy-only safetensors file:
/// one tensor per parameter (`actor.l1.w`, …, weights `[in, out]`) and, in the metadata, the
/// config and the input layout: enough to act and evaluate, a few hundred KB, no critics,
/// optimiser state or replay buffer. `probe.obs` and `probe.actions` hold 16 observations and
/// the actor's outputs on them (in `[-1, 1]²`), for checking another implementation: computed
/// in `f32`, whatever precision the run trained in (the weights are `f32` either way; a bf16
/// run acts with bf16 products, which round differently by up to about 1 %).
pub fn write_policy(checkpoint: &Path, out: &Path) -> anyhow::Result<()> {
    let (mut agent, cfg, episodes, updates) = read_actor(checkpoint)?;
    agent.set_precision(crate::config::Precision::F32);
    let mut t = Tensors::new();
    let actor = agent.actor_named();
    for p in &actor {
        let shape: Vec<usize> = p.shape.iter().map(|&d| d as usize).collect();
        t.insert(format!("actor.{}", p.name), (p.values.clone(), shape));
    }
    // A probe for other implementations of the policy (the Python client's, say): observations
    // drawn in [0, 1] and this trainer's deterministic actions on them.
    let l = agent.layout();
    let (dim, na) = (l.shape().obs_dim(), l.action_dim());
    let mut g = rng(0, STREAM_INIT);
    let probe: Vec<f32> = (0..PROBE_ROWS * dim).map(|_| g.random::<f32>()).collect();
    let acts = agent.act(&probe, PROBE_ROWS);
    t.insert("probe.obs".into(), (probe, vec![PROBE_ROWS, dim]));
    t.insert("probe.actions".into(), (acts, vec![PROBE_ROWS, na]));
    let meta = PolicyState {
        format: "uavdc.policy".into(),
        version: 1,
        config: TrainConfig {
            envs: Vec::new(),
            ..cfg.clone()
        },
        params: actor.into_iter().map(|p| p.name).collect(),
        k: l.k,
        information_enhancement: l.information_enhancement,
        dimension_spread: l.dimension_spread,
        v_max: cfg.scenario.max_speed,
        num_uavs: l.uavs,
        altitude_range: l
            .altitude
            .then(|| [cfg.scenario.altitude_min(), cfg.scenario.altitude_max]),
        episodes,
        updates,
        commit: crate::COMMIT.into(),
    };
    checkpoint::write(out, &t, &serde_json::to_string(&meta)?)
}

/// Loads the actor of a checkpoint (for evaluation), with its config: a full training
/// checkpoint or a policy-only one ([`write_policy`]; its critics stay as initialised).
pub fn load_actor(path: &Path) -> anyhow::Result<(Agent, TrainConfig)> {
    let (agent, cfg, _, _) = read_actor(path)?;
    Ok((agent, cfg))
}

/// [`load_actor`], and the episodes and critic updates the checkpoint's run had trained.
fn read_actor(path: &Path) -> anyhow::Result<(Agent, TrainConfig, u64, u64)> {
    let (t, state) = checkpoint::read(path)?;
    if let Ok(p) = serde_json::from_str::<PolicyState>(&state)
        && p.format == "uavdc.policy"
    {
        let mut actor = Vec::with_capacity(p.params.len());
        for name in &p.params {
            let (v, shape) = t
                .get(&format!("actor.{name}"))
                .with_context(|| format!("{}: lacks actor.{name}", path.display()))?;
            actor.push(Named {
                name: name.clone(),
                shape: shape.iter().map(|&d| d as i64).collect(),
                values: v.clone(),
            });
        }
        let agent =
            acting_agent(&p.config, &actor).with_context(|| format!("{}", path.display()))?;
        return Ok((agent, p.config, p.episodes, p.updates));
    }
    let s: State = serde_json::from_str(&state).context("checkpoint state")?;
    let c = &s.config;
    // The run's own backend reads its state; its actor then acts on the fused passes.
    let mut learner = Learner::new(c.shape(), &c.td3, c.tricks, &mut rng(c.seed, STREAM_INIT))
        .map_err(|e| anyhow::anyhow!("{}: invalid config: {e}", path.display()))?;
    learner
        .load_state(&learner_state(&t, &s))
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let agent = acting_agent(c, &learner.networks().actor)
        .with_context(|| format!("{}", path.display()))?;
    Ok((agent, s.config, s.episodes, s.updates))
}

/// A fused agent of `cfg`'s networks that acts with the actor parameters `actor`; its critics
/// are unused.
fn acting_agent(cfg: &TrainConfig, actor: &[Named]) -> anyhow::Result<Agent> {
    let mut agent = Agent::new(
        cfg.shape(),
        &cfg.td3,
        cfg.tricks,
        &mut rng(cfg.seed, STREAM_INIT),
    );
    agent
        .load_actor(actor)
        .map_err(|e| anyhow::anyhow!("the policy's parameters are not this trainer's: {e}"))?;
    Ok(agent)
}

/// The update threads a run of `cfg` trains with: `threads`, or every core for 0.
pub fn thread_count(cfg: &TrainConfig) -> i32 {
    if cfg.threads > 0 {
        cfg.threads
    } else {
        std::thread::available_parallelism().map_or(1, |n| n.get() as i32)
    }
}

/// Trains per `cfg` (or continues the run in `cfg.run_dir` when `resume`).
pub fn train(cfg: TrainConfig, resume: bool, progress: bool) -> anyhow::Result<Summary> {
    cfg.validate()
        .map_err(|e| anyhow::anyhow!("invalid config: {e}"))?;
    std::fs::create_dir_all(&cfg.run_dir)
        .with_context(|| format!("cannot create {}", cfg.run_dir.display()))?;
    let ckpt = checkpoint_path(&cfg.run_dir);
    let loaded = if resume {
        let (t, state) = checkpoint::read(&ckpt).context("--resume needs the run's checkpoint")?;
        let s: State = serde_json::from_str(&state).context("checkpoint state")?;
        Some((t, s))
    } else {
        if ckpt.exists() {
            bail!(
                "{} already holds a run (checkpoint.safetensors); pass --resume to continue it or choose another --run-dir",
                cfg.run_dir.display()
            );
        }
        None
    };
    if let Some((_, s)) = &loaded {
        // Only how the run executes may differ on resume (`execution_cleared`: threads may
        // change the floating-point reduction order and flushing the rounding of subnormals, so
        // a bitwise-equal resume keeps them too), and what takes no part in training: the
        // episode budget, the convergence rule and the evaluation protocol.
        let norm = |c: &TrainConfig| TrainConfig {
            episodes: 0,
            convergence: Default::default(),
            eval: Default::default(),
            ..c.execution_cleared()
        };
        if norm(&s.config) != norm(&cfg) {
            bail!(
                "the config differs from the checkpoint's in more than episodes, convergence, eval, baselines, envs, threads, td3.flush_denormals, checkpoint_every, tensorboard or run_dir"
            );
        }
        if cfg.episodes < s.episodes {
            bail!(
                "episodes = {} is below the {} the checkpoint has done already",
                cfg.episodes,
                s.episodes
            );
        }
    }
    let toml = toml::to_string(&cfg)?;
    checkpoint::write_atomic(&cfg.run_dir.join("config.toml"), toml.as_bytes())?;
    let threads = thread_count(&cfg);
    tch::set_num_threads(threads);
    tch::manual_seed(cfg.seed as i64);

    let shape = cfg.shape();
    let (k, dim) = (shape.k, shape.obs_dim());
    cfg.td3
        .precision
        .check_supported()
        .map_err(|e| anyhow::anyhow!("td3.precision: {e}"))?;
    let mut agent = Learner::new(shape, &cfg.td3, cfg.tricks, &mut rng(cfg.seed, STREAM_INIT))
        .map_err(|e| anyhow::anyhow!("invalid config: {e}"))?;
    agent.set_threads(threads as usize);
    info!(
        threads,
        precision = %cfg.td3.precision,
        backend = ?cfg.td3.backend,
        flush_denormals = cfg.td3.flush_denormals,
        k,
        uavs = shape.uavs,
        altitude_control = shape.altitude,
        hidden = %cfg.td3.hidden,
        "training"
    );
    if threads > 1 && agent.kind() == uavdc_learner::BackendKind::Fused {
        // The update runs on its own threads; what is left on this one (acting on one
        // observation, sampling) is too small to split, and an idle libtorch thread team would
        // spin on the cores the update needs. (The reference backend's update is libtorch's.)
        tch::set_num_threads(1);
    }
    let mut replay = Replay::with_action_dim(cfg.td3.replay_capacity, dim, shape.action_dim());
    let mut explore = rng(cfg.seed, STREAM_EXPLORE);
    let mut update = rng(cfg.seed, STREAM_UPDATE);
    let lanes: Vec<LaneState>;
    let (mut episodes, mut env_steps, mut sigma, mut losses, mut rows, mut wall, mut upd) =
        (0, 0, cfg.td3.sigma_start, LossAcc::default(), 0, 0.0, 0.0);
    if let Some((t, s)) = &loaded {
        // Both are checked whole before either is written: a corrupt checkpoint changes nothing.
        agent
            .load_state(&learner_state(t, s))
            .map_err(|e| anyhow::anyhow!("checkpoint: {e}"))?;
        replay
            .load_tensors(t, s.replay_len, s.replay_pos)
            .map_err(|e| anyhow::anyhow!("checkpoint: {e}"))?;
        explore.set_word_pos(s.explore_pos.parse().context("explore_pos")?);
        update.set_word_pos(s.update_pos.parse().context("update_pos")?);
        lanes = s.lanes.clone();
        (episodes, env_steps, sigma, losses, rows, wall, upd) = (
            s.episodes,
            s.env_steps,
            s.sigma,
            s.losses,
            s.metrics_rows,
            s.wall_s,
            s.update_s,
        );
        info!(episodes, env_steps, "resuming");
    } else {
        lanes = (0..cfg.lanes)
            .map(|i| LaneState {
                seed: cfg.episode_seed.wrapping_add(u64::from(i)),
                history: Vec::new(),
            })
            .collect();
    }
    let metrics = MetricsWriter::open(&cfg.run_dir, rows)?;
    let mut board = if cfg.tensorboard {
        // A resume continues with the episode after the checkpoint's: TensorBoard drops what
        // earlier files wrote from there on (episodes the checkpoint did not keep).
        let mut b = crate::tensorboard::EventWriter::create(
            &cfg.run_dir,
            loaded.as_ref().map(|(_, s)| s.episodes + 1),
        )?;
        let text = toml
            .lines()
            .map(|l| format!("    {l}\n"))
            .collect::<String>();
        b.text(episodes, "config", &text)?;
        b.flush()?;
        Some(b)
    } else {
        None
    };
    // The rates of the last episode's span, for TensorBoard.
    let mut last_rate_point = (wall, agent.updates(), env_steps);
    let envs = Envs::start(&cfg.envs)?;
    let stop = install_signal_flag(&envs.rt);
    let scenario = uavdc_proto::convert::scenario_to_proto(&cfg.env_scenario(), true);
    let (mut pool, mut obs) = envs.rt.block_on(EnvPool::connect(
        &envs.urls,
        &crate::envs::connect_options(),
        scenario,
        lanes,
        pb::AutoresetMode::AutoresetSameStep,
        RetryPolicy::default(),
    ))?;
    if pool.obs_dim() != dim {
        bail!(
            "server reports obs_dim {} but the scenario implies {dim}",
            pool.obs_dim()
        );
    }
    let map = crate::plot::MapInfo::from_describe(&envs.rt.block_on(pool.describe())?);
    checkpoint::write_atomic(
        &cfg.run_dir.join("map.json"),
        serde_json::to_string(&map)?.as_bytes(),
    )?;
    let mut tr = Trainer {
        cfg: cfg.clone(),
        agent,
        batch: Batch::zeros_for(cfg.td3.batch_size, dim, shape.action_dim()),
        replay,
        explore,
        update,
        episodes,
        env_steps,
        sigma,
        losses,
        metrics,
        wall_before: wall,
        update_before: upd,
        started: Instant::now(),
        update_time: Duration::ZERO,
        recent: std::collections::VecDeque::new(),
    };
    let bar = if progress {
        ProgressBar::new(cfg.episodes)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{elapsed_precise} [{bar:30}] {pos}/{len} episodes ({per_sec}, ETA {eta}) {msg}",
        )?
        .progress_chars("=> "),
    );
    bar.set_position(tr.episodes);
    let log_every = (cfg.episodes / 20).max(1);
    let mut interrupted = false;
    let started_at = tr.episodes;
    // What the convergence rule sees: every episode so far (a resumed run reads its metrics).
    let mut history: Vec<crate::convergence::Episode> = if rows > 0 {
        crate::metrics::read(&cfg.run_dir)?
            .iter()
            .map(|r| (r.completed, r.completion_time))
            .collect()
    } else {
        Vec::new()
    };
    let mut converged = crate::convergence::converged(&cfg.convergence, &history);
    while converged.is_none() && tr.episodes < cfg.episodes {
        if stop.load(Ordering::SeqCst) {
            interrupted = true;
            break;
        }
        let records = tr.step(&envs, &mut pool, &mut obs)?;
        // After every episode (several may end in one step of many lanes); the run stops at the
        // end of the step.
        for r in &records {
            history.push((r.completed, r.completion_time));
            if converged.is_none() {
                converged = crate::convergence::converged(&cfg.convergence, &history);
                if let Some(why) = &converged {
                    info!(episode = r.episode, "{why}");
                }
            }
        }
        for r in &records {
            tr.metrics.write(r)?;
            if let Some(b) = board.as_mut() {
                let (w0, u0, e0) = last_rate_point;
                let dt = (r.wall_s - w0).max(1e-9);
                let mut v = vec![
                    ("episode/return", r.episode_return),
                    ("episode/steps", f64::from(r.steps)),
                    ("episode/completed", f64::from(u8::from(r.completed))),
                    ("episode/completion_time", r.completion_time),
                    ("episode/energy_kj", r.energy / 1e3),
                    ("episode/served", f64::from(r.served)),
                    ("episode/los_ratio", r.los_ratio),
                    ("episode/path_length", r.path_length),
                    (
                        "episode/boundary_violations",
                        f64::from(r.boundary_violations),
                    ),
                    ("explore/sigma", r.sigma),
                    (
                        "speed/updates_per_s",
                        r.updates.saturating_sub(u0) as f64 / dt,
                    ),
                    (
                        "speed/env_steps_per_s",
                        r.env_steps.saturating_sub(e0) as f64 / dt,
                    ),
                    ("train/updates", r.updates as f64),
                    ("train/env_steps", r.env_steps as f64),
                ];
                if let Some(c) = r.critic_loss {
                    v.push(("loss/critic", c));
                }
                if let Some(a) = r.actor_loss {
                    v.push(("loss/actor", a));
                }
                b.scalars(r.episode, &v)?;
                b.flush()?;
                last_rate_point = (r.wall_s, r.updates, r.env_steps);
            }
            tr.recent.push_back(r.completed);
            if tr.recent.len() > 100 {
                tr.recent.pop_front();
            }
            let rate = tr.recent.iter().filter(|&&c| c).count() as f64 / tr.recent.len() as f64;
            bar.set_position(r.episode);
            bar.set_message(format!(
                "return {:.1}, completion {:.0}% (last 100), σ {:.3}",
                r.episode_return,
                100.0 * rate,
                r.sigma
            ));
            if r.episode % log_every == 0 {
                info!(
                    episode = r.episode,
                    episode_return = r.episode_return,
                    completed = r.completed,
                    completion_rate = rate,
                    critic_loss = r.critic_loss,
                    sigma = r.sigma,
                    "progress"
                );
            }
            if cfg.checkpoint_every > 0
                && r.episode % cfg.checkpoint_every == 0
                && r.episode < cfg.episodes
                && converged.is_none()
            {
                tr.checkpoint(&pool.lanes)?;
            }
        }
    }
    bar.finish_and_clear();
    tr.checkpoint(&pool.lanes)?;
    envs.rt.block_on(pool.close());
    envs.stop();
    let recent = if tr.recent.is_empty() {
        0.0
    } else {
        tr.recent.iter().filter(|&&c| c).count() as f64 / tr.recent.len() as f64
    };
    let stop_reason = if interrupted {
        "interrupted"
    } else if converged.is_some() {
        "converged"
    } else {
        "budget"
    };
    let summary = Summary {
        episodes: tr.episodes,
        env_steps: tr.env_steps,
        updates: tr.agent.updates(),
        recent_completion: recent,
        recent_episodes: tr.recent.len(),
        wall_s: tr.wall_s(),
        update_s: tr.update_s(),
        interrupted,
        stop: stop_reason,
        stop_detail: converged.clone(),
    };
    log_invocation(
        &cfg.run_dir,
        &serde_json::json!({
            "commit": crate::COMMIT,
            "version": env!("CARGO_PKG_VERSION"),
            "from_episode": started_at,
            "to_episode": tr.episodes,
            "threads": threads,
            "flush_denormals": cfg.td3.flush_denormals,
            "wall_s": tr.started.elapsed().as_secs_f64(),
            "stop": stop_reason,
        }),
    )?;
    if interrupted {
        let _ = std::fs::remove_file(stop_path(&cfg.run_dir));
    } else {
        let detail = converged.unwrap_or_else(|| {
            format!(
                "budget: {} of {} episodes trained{}",
                tr.episodes,
                cfg.episodes,
                if cfg.convergence.enabled {
                    " without meeting the convergence rule"
                } else {
                    " (no convergence rule)"
                }
            )
        });
        checkpoint::write_atomic(
            &stop_path(&cfg.run_dir),
            serde_json::to_string_pretty(&serde_json::json!({
                "episode": tr.episodes,
                "reason": stop_reason,
                "detail": detail,
                "rule": cfg.convergence,
                "wall_s": tr.wall_s(),
                "commit": crate::COMMIT,
            }))?
            .as_bytes(),
        )?;
    }
    info!(?summary, checkpoint = %checkpoint_path(&cfg.run_dir).display(), "training stopped");
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Td3Config, Tricks};
    use tch::Tensor;
    use uavdc_learner::BackendKind;

    fn batch(seed: u64) -> (uavdc_learner::replay::Batch, Tensor) {
        let mut r = Replay::new(64, 11);
        let mut g = rng(seed, 9);
        for _ in 0..64 {
            let o: Vec<f32> = (0..11).map(|_| g.random::<f32>()).collect();
            r.push(
                &o,
                [g.random::<f32>() - 0.5, 0.3],
                g.random::<f32>(),
                &o,
                false,
                g.random::<f32>() < 0.1,
            );
        }
        let b = r.sample(16, &mut g);
        let noise: Vec<f32> = (0..32).map(|_| g.random::<f32>() * 0.4 - 0.2).collect();
        (b, Tensor::from_slice(&noise).view([16, 2]))
    }

    #[test]
    fn save_then_load_gives_identical_outputs_and_updates() {
        for backend in [BackendKind::Fused, BackendKind::Reference] {
            let cfg = Td3Config {
                hidden: 24.into(),
                backend,
                ..Td3Config::default()
            };
            let fresh =
                |seed| Learner::new(4, &cfg, Tricks::default(), &mut rng(seed, STREAM_INIT));
            let mut a = fresh(1).unwrap();
            // An even count: the last update before the save also updated the actor and the
            // targets.
            for i in 0..6 {
                let (b, n) = batch(i);
                a.update_with_noise(&b, &n);
            }
            let dir = std::env::temp_dir()
                .join(format!("uavdc-agent-{}-{backend:?}", std::process::id()));
            let path = dir.join("a.safetensors");
            let saved = a.state();
            checkpoint::write(&path, &saved.tensors, "{}").unwrap();
            let (t, _) = checkpoint::read(&path).unwrap();
            let mut b = fresh(2).unwrap();
            assert_ne!(a.networks(), b.networks());
            b.load_state(&uavdc_learner::backend::State {
                tensors: t,
                ..saved.clone()
            })
            .unwrap();
            assert_eq!(a.networks(), b.networks(), "{backend:?}");
            let (probe, _) = batch(99);
            let obs = probe.obs_values();
            let bits = |x: Vec<f32>| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(a.act(&obs, 16)), bits(b.act(&obs, 16)), "{backend:?}");
            // The optimiser state came along: the next updates are identical too.
            for i in 10..14 {
                let (bt, n) = batch(i);
                let (sa, sb) = (a.update_with_noise(&bt, &n), b.update_with_noise(&bt, &n));
                assert_eq!(
                    sa.critic_loss.to_bits(),
                    sb.critic_loss.to_bits(),
                    "{backend:?} update {i}"
                );
            }
            assert_eq!(a.state(), b.state(), "{backend:?}");
            std::fs::remove_dir_all(dir).unwrap();
        }
    }
}

#[cfg(test)]
mod rng_tests {
    use super::*;

    #[test]
    fn generator_positions_round_trip() {
        let mut a = rng(7, STREAM_EXPLORE);
        for _ in 0..13 {
            let _: f64 = a.sample(StandardNormal);
        }
        let _ = a.random_range(0..1000usize);
        let mut b = rng(7, STREAM_EXPLORE);
        b.set_word_pos(a.get_word_pos().to_string().parse().unwrap());
        for _ in 0..100 {
            let (x, y): (f64, f64) = (a.sample(StandardNormal), b.sample(StandardNormal));
            assert_eq!(x.to_bits(), y.to_bits());
            assert_eq!(a.random_range(0..1000usize), b.random_range(0..1000usize));
        }
    }
}
