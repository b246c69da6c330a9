//! The training loop (MODEL §5): act with exploration noise, step every lane over gRPC, store the
//! transitions, one TD3 update per environment step once the buffer is warm, σ decayed per
//! episode; metrics per episode, checkpoints every N episodes, at the end and on SIGINT/SIGTERM,
//! and an exact resume.
//!
//! [`train`] reads as the loop: `state` holds the run (started fresh or from its checkpoint,
//! and one step of it), `sinks` takes each finished episode (metrics, TensorBoard, progress,
//! log), `finish` records how it ended; `policy` is the policy-only file a run ships.

mod finish;
mod policy;
mod select;
mod sinks;
mod state;

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::{Context, bail};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tracing::{info, warn};
use uavdc_proto::v1 as pb;

pub use policy::{load_actor, write_policy};
pub use select::best_policy_path;

use crate::checkpoint::{self, Tensors};
use crate::config::TrainConfig;
use crate::envs::{EnvPool, Envs, LaneState};
use finish::{Outcome, finish};
use sinks::Sinks;
use state::{Run, State};

/// The checkpoint file of a run directory.
pub fn checkpoint_path(run_dir: &Path) -> PathBuf {
    run_dir.join("checkpoint.safetensors")
}

/// Generator streams of one run, all from `TrainConfig::seed`.
const STREAM_INIT: u64 = 0;
const STREAM_EXPLORE: u64 = 1;
const STREAM_UPDATE: u64 = 2;
// Stream 3 is the noise of the teacher's demonstration flights (`crate::teacher`).

fn rng(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(stream);
    r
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
    /// Why it stopped: `budget`, `converged`, `validation` (`[selection] patience`) or
    /// `interrupted`.
    pub stop: &'static str,
    /// The convergence rule's (or the selection rule's) verdict when it stopped the run.
    pub stop_detail: Option<String>,
}

/// `stop.json` of a run directory: how a finished run (not an interrupted one) ended.
pub fn stop_path(run_dir: &Path) -> PathBuf {
    run_dir.join("stop.json")
}

/// Sets a flag on SIGINT or SIGTERM (the loop checkpoints and stops at the next step). The
/// handlers are installed before this returns, so a signal that comes at once is never the
/// default action's (which would end the run without its checkpoint).
fn install_signal_flag(rt: &tokio::runtime::Runtime) -> anyhow::Result<Arc<AtomicBool>> {
    use tokio::signal::unix::{SignalKind, signal};
    let flag = Arc::new(AtomicBool::new(false));
    let f = flag.clone();
    let _in = rt.enter();
    let mut int = signal(SignalKind::interrupt()).context("installing the SIGINT handler")?;
    let mut term = signal(SignalKind::terminate()).context("installing the SIGTERM handler")?;
    rt.spawn(async move {
        tokio::select! {
            _ = int.recv() => {}
            _ = term.recv() => {}
        }
        warn!("signal received: checkpointing and stopping after this step");
        f.store(true, Ordering::SeqCst);
    });
    Ok(flag)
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

/// The checkpoint a run directory (or a shipped model's directory) evaluates with: the policy
/// model selection chose (`best-policy.safetensors`, with `[selection]`) when there is one, else
/// the full checkpoint when there is one, else the policy-only one.
pub fn resolve_checkpoint(p: &Path) -> PathBuf {
    if !p.is_dir() {
        return p.to_path_buf();
    }
    let (best, full) = (best_policy_path(p), checkpoint_path(p));
    if best.exists() {
        best
    } else if full.exists() {
        full
    } else {
        policy_path(p)
    }
}

/// Writes the policy a finished run in `run_dir` ships (`policy.safetensors`): the one model
/// selection chose when the run has one, else its last actor.
pub fn ship_policy(run_dir: &Path) -> anyhow::Result<()> {
    let best = best_policy_path(run_dir);
    if best.exists() {
        let bytes =
            std::fs::read(&best).with_context(|| format!("cannot read {}", best.display()))?;
        checkpoint::write_atomic(&policy_path(run_dir), &bytes)
    } else {
        write_policy(&checkpoint_path(run_dir), &policy_path(run_dir))
    }
}

/// The update threads a run of `cfg` trains with: `threads`, or every core for 0.
pub fn thread_count(cfg: &TrainConfig) -> i32 {
    if cfg.threads > 0 {
        cfg.threads
    } else {
        std::thread::available_parallelism().map_or(1, |n| n.get() as i32)
    }
}

/// Checks `cfg` and its run folder, reads the checkpoint to continue (with `resume`; without,
/// a folder that holds one is refused) and writes `config.toml`; returns the checkpoint's
/// tensors and state, and the config as written.
fn prepare(cfg: &TrainConfig, resume: bool) -> anyhow::Result<(Option<(Tensors, State)>, String)> {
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
        if norm(&s.config) != norm(cfg) {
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
    let toml = toml::to_string(cfg)?;
    checkpoint::write_atomic(&cfg.run_dir.join("config.toml"), toml.as_bytes())?;
    Ok((loaded, toml))
}

/// Connects the run's lanes (`lanes`: their seeds and histories) to `envs` and writes the map
/// the server describes (`map.json`, for the plots); returns the pool, its first observations
/// and the Describe reply.
fn connect(
    envs: &Envs,
    cfg: &TrainConfig,
    lanes: Vec<LaneState>,
) -> anyhow::Result<(EnvPool, Vec<f32>, pb::DescribeResponse)> {
    let dim = cfg.shape().obs_dim();
    let scenario = uavdc_proto::convert::scenario_to_proto(&cfg.env_scenario(), true);
    let (mut pool, obs) = envs.connect(scenario, lanes, pb::AutoresetMode::AutoresetSameStep)?;
    // A shared fleet learner is rewarded per UAV: its steps ask for the credits.
    pool.want_credits(cfg.shared_fleet());
    if pool.obs_dim() != dim {
        bail!(
            "server reports obs_dim {} but the scenario implies {dim}",
            pool.obs_dim()
        );
    }
    let described = envs.rt.block_on(pool.describe())?;
    let map = crate::plot::MapInfo::from_describe(&described);
    checkpoint::write_atomic(
        &cfg.run_dir.join("map.json"),
        serde_json::to_string(&map)?.as_bytes(),
    )?;
    Ok((pool, obs, described))
}

/// Trains per `cfg` (or continues the run in `cfg.run_dir` when `resume`).
pub fn train(cfg: TrainConfig, resume: bool, progress: bool) -> anyhow::Result<Summary> {
    let (loaded, toml) = prepare(&cfg, resume)?;
    let threads = thread_count(&cfg);
    let mut run = Run::start(&cfg, threads, loaded)?;
    let mut sinks = Sinks::open(&cfg, &run, &toml, progress)?;
    let envs = Envs::start(&cfg.envs)?;
    let stop = install_signal_flag(&envs.rt)?;
    let lanes = run.take_lanes();
    let (mut pool, mut obs, described) = connect(&envs, &cfg, lanes.clone())?;
    run.start_clock();
    if cfg.teacher.label {
        let mut t = crate::teacher::Teacher::new(&cfg, &described)?;
        if run.resumed {
            t.replay(&cfg, &lanes)?;
        } else {
            for (lane, o) in obs.chunks_exact(pool.obs_dim()).enumerate() {
                t.start(lane, o);
            }
        }
        run.teacher = Some(t);
    }
    if run.resumed {
        select::resume(&cfg.run_dir, &run.selection)?;
    } else if let Some(demos) = run.demos.as_mut() {
        if cfg.teacher.demos > 0 {
            crate::teacher::fly_demos(&envs, &cfg, demos)?;
        }
        run.pretrain()?;
        run.dagger(&envs)?;
    }
    let from_episode = run.episodes;
    // What the convergence rule sees: every episode so far (a resumed run reads its metrics).
    let mut history: Vec<crate::convergence::Episode> = if run.metrics_rows > 0 {
        crate::metrics::read(&cfg.run_dir)?
            .iter()
            .map(|r| (r.completed, r.completion_time))
            .collect()
    } else {
        Vec::new()
    };
    let mut converged = crate::convergence::converged(&cfg.convergence, &history);
    let mut interrupted = false;
    let mut selected: Option<String> = None;
    while converged.is_none() && selected.is_none() && run.episodes < cfg.episodes {
        if stop.load(Ordering::SeqCst) {
            interrupted = true;
            break;
        }
        let records = run.step(&envs, &mut pool, &mut obs)?;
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
            sinks.episode(r)?;
            if selected.is_none() {
                selected = select::after_episode(&mut run, &envs, r.episode)?;
                if let Some(why) = &selected {
                    info!(episode = r.episode, "{why}");
                }
            }
            if cfg.checkpoint_every > 0
                && r.episode % cfg.checkpoint_every == 0
                && r.episode < cfg.episodes
                && converged.is_none()
                && selected.is_none()
            {
                run.checkpoint(&pool.lanes, sinks.metrics_rows())?;
            }
        }
    }
    sinks.close();
    run.checkpoint(&pool.lanes, sinks.metrics_rows())?;
    envs.rt.block_on(pool.close());
    envs.stop();
    finish(
        &run,
        &sinks,
        Outcome {
            from_episode,
            threads,
            interrupted,
            converged,
            selected,
        },
    )
}
