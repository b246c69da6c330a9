//! The paper's experiments (MODEL §7) as resumable job lists: `trainer experiment eN --preset
//! quick|paper` trains and evaluates what experiment N needs and writes, into its results folder,
//! `results.json` (every number), `table.md` and PNG figures.
//!
//! An experiment is a list of *jobs*, one training run each, named by what sets it apart
//! (`k25`, `k40-no-reward-shaping`, `k25-h140`); `--list-jobs` shows them and `--job I` runs one,
//! so a cluster runs an experiment as one process per job over a shared results folder. A job
//! trains its run in `<results>/jobs/<preset>/<name>/`, writes its policy-only checkpoint and
//! evaluates it (and, for the sweeps with baselines, the baselines at its point); a finished job
//! (`done.json`) is never redone, an interrupted one resumes from its checkpoint, and a job folder
//! that holds a run of another config is refused. Experiments that need the same run share it
//! (E2, E3, E5, E6 and E8 share the K sweep; E1 at H = 95 m is the sweep's K = 25). Once every
//! job of an experiment is done, its tables and figures are written.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};
use serde::{Deserialize, Serialize};
use tracing::{info, warn};

use crate::baseline_cache;
use crate::baselines;
use crate::checkpoint::write_atomic;
use crate::config::TrainConfig;
use crate::envs::Envs;
use crate::eval::{EvalReport, Paired, Td3Policy, evaluate};
use crate::metrics::{self, EpisodeRecord};
use crate::missions::TEST;
use crate::plot;
use crate::stats::{self, Bootstrap, Estimate, Scores};
use crate::train::{
    checkpoint_path, load_actor, policy_path, resolve_checkpoint, stop_path, train, write_policy,
};
use uavdc_learner::Hidden;

/// Budget presets.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize, Deserialize)]
pub enum Preset {
    /// Minutes: small K, small networks, few episodes (exercised by the test suite).
    Quick,
    /// The paper's configuration at real budgets: hours per run on a CPU.
    Paper,
}

impl Preset {
    /// Trainer seeds per job when `--seeds` is not given: the paper preset's results rest on
    /// five (the evaluation's standard), the quick preset's on one.
    pub fn default_seeds(self) -> u32 {
        match self {
            Self::Quick => 1,
            Self::Paper => 5,
        }
    }

    /// `quick` or `paper`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Quick => "quick",
            Self::Paper => "paper",
        }
    }
}

/// One policy evaluated at one sweep point.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Row {
    /// The sweep variable's name and value (e.g. "K", 25).
    pub x_name: String,
    /// Its value.
    pub x: f64,
    /// The policy (td3, scan, aco, rrt, oracle, or a TD3 variant name).
    pub policy: String,
    /// The evaluation.
    pub eval: EvalReport,
    /// The training run directory, for TD3 rows.
    pub run_dir: Option<PathBuf>,
}

/// Training settings of a preset, applied to a base config. The paper preset trains until the
/// convergence rule holds, at most 4000 episodes (the experiments that need other budgets set
/// theirs).
fn preset_config(p: Preset) -> TrainConfig {
    let mut c = TrainConfig {
        checkpoint_every: 100,
        ..TrainConfig::default()
    };
    match p {
        Preset::Paper => {
            c.episodes = 4000;
            c.convergence.enabled = true;
        }
        Preset::Quick => {
            c.episodes = 40;
            c.threads = 1;
            c.scenario.area_side = 500.0;
            c.scenario.max_steps = 80;
            c.td3.hidden = 64.into();
            c.td3.batch_size = 64;
            c.td3.learning_starts = 500;
            c.td3.sigma_decay = 0.97;
            c.eval.episodes = 5;
        }
    }
    c
}

/// An upper bound on the training wall-clock of `cfgs`: every episode at N_max steps, one
/// update per step at the update cost measured now for each network size.
fn expected_seconds(cfgs: &[&TrainConfig]) -> f64 {
    let mut memo: Vec<((usize, &Hidden, usize), f64)> = Vec::new();
    cfgs.iter()
        .map(|c| {
            let id = (c.scenario.k() as usize, &c.td3.hidden, c.td3.batch_size);
            let per = match memo.iter().find(|m| m.0 == id) {
                Some(m) => m.1,
                None => {
                    tch::set_num_threads(c.threads.max(1));
                    let ups = crate::bench::updates_per_second(
                        id.0,
                        &c.td3,
                        c.tricks,
                        c.threads.max(1) as usize,
                        0.3,
                    );
                    memo.push((id, 1.0 / ups));
                    1.0 / ups
                }
            };
            c.episodes as f64 * f64::from(c.scenario.max_steps) * c.lanes.max(1) as f64 * per
        })
        .sum()
}

/// Where the jobs of the experiments writing into `out` live: beside it, so that experiments
/// in the same results folder share their runs.
fn jobs_root(out: &Path, preset: Preset) -> PathBuf {
    out.parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."))
        .join("jobs")
        .join(preset.name())
}

/// The dotted paths of the fields in which `a` and `b` differ (TOML tables compared).
fn differing_fields(a: &toml::Value, b: &toml::Value, at: &str, out: &mut Vec<String>) {
    match (a, b) {
        (toml::Value::Table(x), toml::Value::Table(y)) => {
            let mut keys: Vec<&String> = x.keys().chain(y.keys()).collect();
            keys.sort();
            keys.dedup();
            for k in keys {
                let path = if at.is_empty() {
                    k.clone()
                } else {
                    format!("{at}.{k}")
                };
                match (x.get(k), y.get(k)) {
                    (Some(u), Some(v)) => differing_fields(u, v, &path, out),
                    _ => out.push(path),
                }
            }
        }
        _ if a != b => out.push(at.to_owned()),
        _ => {}
    }
}

/// One training run of an experiment.
#[derive(Clone, Debug)]
pub struct Job {
    /// Its name: the run's folder under `jobs/<preset>/` and its name under `models/`; a job of
    /// trainer seed s > 0 carries `-s<s>` after the name of its seed-0 job (`k25-s3`).
    pub name: String,
    /// The trainer seed (the run's `seed`: initialisation, exploration noise, replay sampling).
    pub seed: u64,
    /// The sweep variable's value (for the tables and figures).
    pub x: f64,
    /// The row name in the tables (`td3`, an ablation arm, a grid cell).
    pub label: String,
    /// The run.
    pub cfg: TrainConfig,
}

/// Where a job stands.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct JobStatus {
    /// Index in the experiment's job list (`--job`).
    pub index: usize,
    /// The job's name.
    pub name: String,
    /// Its run directory.
    pub dir: PathBuf,
    /// `done`, `training` (a process holds the job's lock), `partial` (a checkpoint exists) or
    /// `pending`.
    pub state: &'static str,
    /// Episodes trained so far (a finished job's from its `done.json`, else from the metrics).
    pub episodes: u64,
    /// The episode budget.
    pub budget: u64,
    /// How a finished run stopped (its `stop.json` detail).
    pub stop: Option<String>,
    /// With `--models`: the shipped model that a run restores this job from instead of training
    /// it (state `shipped`): the job's own, or the same run's under another name.
    pub shipped: Option<PathBuf>,
}

fn job_dir(root: &Path, job: &Job) -> PathBuf {
    root.join(&job.name)
}

/// The marker a finished job writes last: a folder holding it is never trained again.
const DONE: &str = "done.json";

/// Whether the run folder `dir` holds a finished run.
fn is_done(dir: &Path) -> bool {
    dir.join(DONE).exists()
}

/// Whether `job` is finished under `root`.
fn job_done(root: &Path, job: &Job) -> bool {
    is_done(&job_dir(root, job))
}

fn read_json(p: &Path) -> Option<serde_json::Value> {
    serde_json::from_str(&std::fs::read_to_string(p).ok()?).ok()
}

/// Episodes the run in `dir` has trained (its metrics' lines).
fn episodes_so_far(dir: &Path) -> u64 {
    std::fs::read_to_string(dir.join("metrics.jsonl"))
        .map(|t| t.lines().count() as u64)
        .unwrap_or(0)
}

/// Whether the run folder `dir` holds a run, finished or not (then nothing is restored into it).
fn holds_run(dir: &Path) -> bool {
    checkpoint_path(dir).exists() || dir.join("metrics.jsonl").exists() || is_done(dir)
}

/// Where `job` stands under `root`; with `models` (`--models`), a job whose folder holds no run
/// and that a run would restore from a shipped model ([`would_restore`]) is `shipped`.
fn status(
    root: &Path,
    index: usize,
    job: &Job,
    models: Option<(&Path, &TrainConfig)>,
) -> JobStatus {
    let dir = job_dir(root, job);
    let done = is_done(&dir);
    let state = if done {
        "done"
    } else if held_elsewhere(&dir.join(LOCK)) {
        "training"
    } else if checkpoint_path(&dir).exists() {
        "partial"
    } else {
        "pending"
    };
    let (shipped, shipped_stop) = models
        .filter(|_| state == "pending" && !holds_run(&dir))
        .and_then(|(m, cfg)| would_restore(m, root, job, cfg))
        .unzip();
    // A finished job's done.json records its episodes, also for a job restored from a shipped
    // model, which has no metrics.jsonl; a job in progress has its metrics so far; a shipped
    // one, its model's.
    let (episodes, stop) = match shipped_stop {
        Some(stop) => (
            stop.get("episode")
                .and_then(serde_json::Value::as_u64)
                .unwrap_or(0),
            Some(stop),
        ),
        None => (
            done.then(|| read_json(&dir.join(DONE))?.get("episodes")?.as_u64())
                .flatten()
                .unwrap_or_else(|| episodes_so_far(&dir)),
            read_json(&stop_path(&dir)),
        ),
    };
    JobStatus {
        index,
        name: job.name.clone(),
        state: if shipped.is_some() { "shipped" } else { state },
        dir,
        episodes,
        budget: job.cfg.episodes,
        stop: stop.and_then(|v| v.get("detail")?.as_str().map(str::to_owned)),
        shipped,
    }
}

/// The fields in which two runs' configs differ (beyond what does not change a run), `, `-joined;
/// `None` when they are the same run.
fn run_difference(a: &TrainConfig, b: &TrainConfig) -> anyhow::Result<Option<String>> {
    let (a, b) = (a.execution_cleared(), b.execution_cleared());
    if a == b {
        return Ok(None);
    }
    let mut fields = Vec::new();
    differing_fields(
        &toml::Value::try_from(&a)?,
        &toml::Value::try_from(&b)?,
        "",
        &mut fields,
    );
    Ok(Some(fields.join(", ")))
}

/// Refuses a job folder that holds a run of another config than `cfg`, naming the fields.
fn check_same_run(dir: &Path, cfg: &TrainConfig) -> anyhow::Result<()> {
    let p = dir.join("config.toml");
    if !p.exists() {
        return Ok(());
    }
    let have = TrainConfig::from_path(&p)?;
    if let Some(fields) = run_difference(&have, cfg)? {
        bail!(
            "{} holds a run of another config (differs in {fields}); move it away or choose another --out",
            dir.display(),
        );
    }
    Ok(())
}

/// The lock a process holds on a job folder while it trains the job, evaluates its baselines and
/// ships its model: one process works on a job at a time (experiments share runs, and a cluster or
/// the campaign's lanes may start two that need the same one). The lock goes with the file, so
/// with the process if it dies.
struct JobLock {
    _file: std::fs::File,
}

/// Takes `dir`'s job lock (creating the folder), or returns `None` while another process holds it.
fn try_claim(dir: &Path) -> anyhow::Result<Option<JobLock>> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let path = dir.join(LOCK);
    let lock = open_lock(&path)?;
    match lock.try_lock() {
        Ok(()) => Ok(Some(JobLock { _file: lock })),
        Err(std::fs::TryLockError::WouldBlock) => Ok(None),
        // A file system without locks (some network or FUSE volumes): go on unlocked, as one
        // process alone would.
        Err(std::fs::TryLockError::Error(e)) => {
            warn!(lock = %path.display(), error = %e, "cannot lock: going on without the lock");
            Ok(Some(JobLock { _file: lock }))
        }
    }
}

/// Takes `dir`'s lock, waiting for another process's hold on it to end (saying so, of `what`).
fn claim(dir: &Path, what: &str) -> anyhow::Result<JobLock> {
    if let Some(l) = try_claim(dir)? {
        return Ok(l);
    }
    println!("{what}: another process is working on it; waiting for it to finish");
    let path = dir.join(LOCK);
    let lock = open_lock(&path)?;
    lock.lock()
        .with_context(|| format!("cannot lock {}", path.display()))?;
    Ok(JobLock { _file: lock })
}

/// A job folder's lock file.
const LOCK: &str = ".lock";

fn open_lock(path: &Path) -> anyhow::Result<std::fs::File> {
    std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(path)
        .with_context(|| format!("cannot open {}", path.display()))
}

/// Whether another process holds the lock on `path` now.
fn held_elsewhere(path: &Path) -> bool {
    path.exists()
        && open_lock(path)
            .is_ok_and(|f| matches!(f.try_lock(), Err(std::fs::TryLockError::WouldBlock)))
}

/// The config `job` trains with: the preset's, with `opts`' thread count and precision.
fn job_config(job: &Job, opts: &Options) -> TrainConfig {
    let mut cfg = job.cfg.clone();
    if let Some(t) = opts.threads {
        cfg.threads = t;
    }
    if let Some(p) = opts.precision {
        cfg.td3.precision = p;
    }
    cfg
}

/// Trains (or resumes, or reuses) `job` under `root`, writes its policy-only checkpoint, evaluates
/// it into the run's `eval.json` and plots the run; returns its run directory. The caller holds
/// the job's lock ([`claim`]).
fn train_job(root: &Path, envs: &Envs, job: &Job, opts: &Options) -> anyhow::Result<PathBuf> {
    let dir = job_dir(root, job);
    let mut cfg = job_config(job, opts);
    cfg.run_dir = dir.clone();
    // An embedded server's URL dies with this process: the job then records no servers, so that
    // it trains on one of its own and `trainer train --resume` of its folder starts one again.
    cfg.envs = if envs.is_embedded() {
        Vec::new()
    } else {
        envs.urls.clone()
    };
    if is_done(&dir) {
        check_same_run(&dir, &cfg)?;
        info!(job = %dir.display(), "done already: skipped");
        return Ok(dir);
    }
    check_same_run(&dir, &cfg)?;
    let resume = checkpoint_path(&dir).exists();
    println!(
        "job {}: {} ({} of at most {} episodes{})",
        job.name,
        if resume { "resuming" } else { "training" },
        episodes_so_far(&dir),
        cfg.episodes,
        if cfg.convergence.enabled {
            ", stops once converged"
        } else {
            ""
        }
    );
    let started = Instant::now();
    let s = train(cfg.clone(), resume, true)?;
    if s.interrupted {
        bail!("interrupted: run the same command again to resume");
    }
    write_policy(&checkpoint_path(&dir), &policy_path(&dir))?;
    let eval = eval_td3(envs, &cfg, &dir)?;
    write_atomic(
        &dir.join("eval.json"),
        serde_json::to_string_pretty(&eval)?.as_bytes(),
    )?;
    plot::run_plots(&dir)?;
    let done = serde_json::json!({
        "episodes": s.episodes,
        "stop": s.stop,
        "stop_detail": s.stop_detail,
        "wall_s": s.wall_s,
        "this_invocation_s": started.elapsed().as_secs_f64(),
        "commit": crate::COMMIT,
    });
    write_atomic(&dir.join(DONE), done.to_string().as_bytes())?;
    println!(
        "job {}: {} at episode {} ({:.0} s of training): completed {}/{} evaluation episodes, {:.2} ± {:.2} s",
        job.name,
        s.stop,
        s.episodes,
        s.wall_s,
        (eval.completion_rate * eval.episodes as f64).round(),
        eval.episodes,
        eval.completion_time.mean,
        eval.completion_time.std
    );
    Ok(dir)
}

/// The episode at which the shipped run in `model` (its config `shipped` and `stop.json` `stop`)
/// stopped, when it is the run `cfg` would train although their episode caps differ: every other
/// field is the same, every invocation of it ran on the thread count `cfg` trains with and
/// flushed subnormals as `cfg` does (the update's bits depend on both), and the convergence rule
/// stopped it within `cfg`'s cap. Training is deterministic and the cap changes nothing before
/// the last episode (only the progress log's interval and when checkpoints are written), so up
/// to that episode the two runs are one, and there the rule stops both.
fn converged_within(
    model: &Path,
    shipped: &TrainConfig,
    stop: &serde_json::Value,
    cfg: &TrainConfig,
) -> anyhow::Result<Option<u64>> {
    let capped = TrainConfig {
        episodes: cfg.episodes,
        ..shipped.clone()
    };
    if run_difference(&capped, cfg)?.is_some()
        || shipped.td3.flush_denormals != cfg.td3.flush_denormals
    {
        return Ok(None);
    }
    let threads = i64::from(crate::train::thread_count(cfg));
    let Ok(invocations) = std::fs::read_to_string(model.join("invocations.jsonl")) else {
        return Ok(None);
    };
    let mut lines = invocations.lines().peekable();
    let as_run = lines.peek().is_some()
        && lines.all(|l| {
            serde_json::from_str::<serde_json::Value>(l).is_ok_and(|v| {
                v.get("threads").and_then(serde_json::Value::as_i64) == Some(threads)
                    && v.get("flush_denormals")
                        .is_none_or(|f| f.as_bool() == Some(cfg.td3.flush_denormals))
            })
        });
    let episode = stop.get("episode").and_then(serde_json::Value::as_u64);
    let converged = stop.get("reason").and_then(serde_json::Value::as_str) == Some("converged");
    Ok(episode.filter(|&e| as_run && converged && e <= cfg.episodes))
}

/// The shipped model in `models` that is the run `cfg` would train under another job's name (the
/// same config, or one with a larger episode cap that converged within `cfg`'s:
/// [`converged_within`]), and why it is; the first by name. Folders that are not a finished
/// run's model, and models whose job another process holds under `root`, are passed over.
fn same_run_shipped(models: &Path, root: &Path, cfg: &TrainConfig) -> Option<(PathBuf, String)> {
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(models)
        .ok()?
        .filter_map(|e| Some(e.ok()?.path()))
        .filter(|d| RESTORE_NEEDS.iter().all(|f| d.join(f).is_file()))
        // Not one whose job another process holds: it may be writing the model just now.
        .filter(|d| {
            d.file_name()
                .is_some_and(|n| !held_elsewhere(&root.join(n).join(LOCK)))
        })
        .collect();
    dirs.sort();
    dirs.into_iter().find_map(|d| {
        let (_, _, same) = shipped_run(&d, cfg).ok()??;
        Some((d, same.ok()?))
    })
}

/// The finished run's model in `model` (it has the [`RESTORE_NEEDS`]): its config, its
/// `stop.json`, and whether it is the run `cfg` would train ([`same_run`]: `Ok(why)`, or `Err`
/// naming the fields that differ); `None` when `model` is not such a model.
#[allow(clippy::type_complexity)]
fn shipped_run(
    model: &Path,
    cfg: &TrainConfig,
) -> anyhow::Result<Option<(TrainConfig, serde_json::Value, Result<String, String>)>> {
    if !RESTORE_NEEDS.iter().all(|f| model.join(f).is_file()) {
        return Ok(None);
    }
    let shipped = TrainConfig::from_path(&model.join("config.toml"))?;
    let stop = read_json(&model.join("stop.json"))
        .with_context(|| format!("{} is not JSON", model.join("stop.json").display()))?;
    let same = same_run(model, &shipped, &stop, cfg)?;
    Ok(Some((shipped, stop, same)))
}

/// The shipped model in `models` that a run of `job` (its config `cfg`) with `--models` restores
/// it from, as [`run_with`] chooses, without restoring anything: the job's own model when that is
/// the job's run; when the job has no model of its own name, one of another name that is
/// ([`same_run_shipped`]). Its folder and `stop.json`.
fn would_restore(
    models: &Path,
    root: &Path,
    job: &Job,
    cfg: &TrainConfig,
) -> Option<(PathBuf, serde_json::Value)> {
    let own = models.join(&job.name);
    match shipped_run(&own, cfg) {
        Ok(Some((_, stop, Ok(_)))) => Some((own, stop)),
        Ok(None) if !own.exists() => {
            let (other, _) = same_run_shipped(models, root, cfg)?;
            let stop = read_json(&other.join("stop.json"))?;
            Some((other, stop))
        }
        _ => None,
    }
}

/// Whether the shipped run in `model` (its config `shipped` and `stop.json` `stop`) is the run
/// `cfg` would train: `Ok(why)` when it is (the same config, or the same but for a larger cap
/// within which it converged: [`converged_within`]), else `Err` naming the fields that differ.
fn same_run(
    model: &Path,
    shipped: &TrainConfig,
    stop: &serde_json::Value,
    cfg: &TrainConfig,
) -> anyhow::Result<Result<String, String>> {
    let Some(fields) = run_difference(shipped, cfg)? else {
        return Ok(Ok("the same config".to_owned()));
    };
    Ok(match converged_within(model, shipped, stop, cfg)? {
        Some(episode) => Ok(format!(
            "the same config but for its cap of {} episodes, and it converged at episode {episode}, within this job's {}",
            shipped.episodes, cfg.episodes
        )),
        None => Err(fields),
    })
}

/// The files a shipped model needs for a job to be restored from it.
const RESTORE_NEEDS: [&str; 4] = [
    "config.toml",
    "policy.safetensors",
    "metrics.csv",
    "stop.json",
];

/// Makes `dir` a finished job again from the model shipped in `model` (its [`MODEL_FILES`] and a
/// `done.json` from its `stop.json`), so a fresh clone's experiment reuses the committed runs
/// instead of training them again. Does nothing and returns false when `dir` holds a run already,
/// when `model` is not a finished run's model, or when it was trained with another config than
/// `cfg` (then it says which fields differ, and the job trains), unless only the episode cap
/// differs and the run converged within `cfg`'s ([`converged_within`]; the restored config
/// then carries `cfg`'s cap).
fn restore_shipped(model: &Path, dir: &Path, cfg: &TrainConfig) -> anyhow::Result<bool> {
    if holds_run(dir) {
        return Ok(false);
    }
    let Some((mut shipped, stop, same)) = shipped_run(model, cfg)? else {
        return Ok(false);
    };
    if let Err(fields) = same {
        println!(
            "{} was trained with another config (differs in {fields}): training the job instead",
            model.display(),
        );
        return Ok(false);
    }
    // The job's own cap (the shipped one's where they are the same config).
    shipped.episodes = cfg.episodes;
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    for f in MODEL_FILES {
        let from = model.join(f);
        if !from.exists() {
            continue;
        }
        let bytes = if f == "config.toml" {
            toml::to_string(&TrainConfig {
                run_dir: dir.to_path_buf(),
                ..shipped.clone()
            })?
            .into_bytes()
        } else {
            std::fs::read(&from).with_context(|| format!("cannot read {}", from.display()))?
        };
        write_atomic(&dir.join(f), &bytes)?;
    }
    let done = serde_json::json!({
        "episodes": stop.get("episode"),
        "stop": stop.get("reason"),
        "stop_detail": stop.get("detail"),
        "wall_s": stop.get("wall_s"),
        "commit": stop.get("commit"),
        "restored_from": model,
    });
    // done.json last: a restore cut short leaves a folder that the next call restores again.
    write_atomic(&dir.join(DONE), done.to_string().as_bytes())?;
    Ok(true)
}

/// The files of a finished run that ship as a model: small, enough to evaluate and plot it.
pub const MODEL_FILES: [&str; 8] = [
    "config.toml",
    "policy.safetensors",
    "eval.json",
    TEST_EVAL,
    "metrics.csv",
    "map.json",
    "stop.json",
    "invocations.jsonl",
];

/// Copies a finished run's [`MODEL_FILES`] into `out` (a `models/<name>/` folder), writing a
/// policy-only checkpoint first if the run has none.
pub fn export_model(run_dir: &Path, out: &Path) -> anyhow::Result<()> {
    if !policy_path(run_dir).exists() {
        write_policy(&checkpoint_path(run_dir), &policy_path(run_dir))?;
    }
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    for f in MODEL_FILES {
        let from = run_dir.join(f);
        if !from.exists() {
            if matches!(f, "config.toml" | "policy.safetensors" | "metrics.csv") {
                bail!("{} is missing", from.display());
            }
            continue;
        }
        let bytes = if f == "config.toml" {
            // The model folder is the run directory a user evaluates or plots; the servers it
            // trained against are gone.
            let cfg = TrainConfig {
                run_dir: out.to_path_buf(),
                envs: Vec::new(),
                ..TrainConfig::from_path(&from)?
            };
            toml::to_string(&cfg)?.into_bytes()
        } else {
            std::fs::read(&from).with_context(|| format!("cannot read {}", from.display()))?
        };
        write_atomic(&out.join(f), &bytes)?;
    }
    Ok(())
}

fn eval_td3(envs: &Envs, cfg: &TrainConfig, dir: &Path) -> anyhow::Result<EvalReport> {
    eval_td3_on(envs, cfg, dir, cfg.eval.seed, cfg.eval.episodes)
}

/// The run in `dir`'s deterministic policy on the missions `first_seed .. first_seed + count`.
fn eval_td3_on(
    envs: &Envs,
    cfg: &TrainConfig,
    dir: &Path,
    first_seed: u64,
    count: u32,
) -> anyhow::Result<EvalReport> {
    let (agent, c) = load_actor(&resolve_checkpoint(dir))?;
    let mut p = Td3Policy {
        agent,
        map: c.action_map(),
    };
    let scenario = uavdc_proto::convert::scenario_to_proto(&cfg.env_scenario(), true);
    evaluate(envs, scenario, &mut p, count, first_seed, true)
}

/// A finished job's evaluation on the test missions, with its paired ratio to the Oracle
/// (`eval-test.json` in its folder): read, or flown now when the folder has none (a job
/// trained, or a model shipped, before the sets). Evaluating trains nothing.
fn test_eval(root: &Path, envs: &Envs, job: &Job, dir: &Path) -> anyhow::Result<EvalReport> {
    let path = dir.join(TEST_EVAL);
    if let Some(r) = std::fs::read_to_string(&path)
        .ok()
        .and_then(|t| serde_json::from_str::<EvalReport>(&t).ok())
        .filter(|r| r.missions == Some(TEST.missions()) && r.versus_oracle.is_some())
    {
        return Ok(r);
    }
    let mut report = eval_td3_on(envs, &job.cfg, dir, TEST.first_seed, TEST.count)?;
    let oracle =
        baseline_cache::cached_eval(root, envs, &job.cfg, "oracle", TEST.first_seed, TEST.count)?;
    report.versus_oracle = Some(Paired::of(&report, &oracle)?);
    write_atomic(&path, serde_json::to_string(&report)?.as_bytes())?;
    Ok(report)
}

/// A job's evaluation on the test missions, beside its `eval.json` (the paper's missions).
pub const TEST_EVAL: &str = "eval-test.json";

/// Evaluates a baseline on `cfg`'s scenario and its [eval] missions (or reuses the stored report:
/// [`baseline_cache::cached_eval`], under `root`).
fn eval_baseline(
    root: &Path,
    envs: &Envs,
    cfg: &TrainConfig,
    policy: &str,
) -> anyhow::Result<EvalReport> {
    baseline_cache::cached_eval(root, envs, cfg, policy, cfg.eval.seed, cfg.eval.episodes)
}

/// The experiments, by id.
pub const ALL: [&str; 11] = [
    "e1", "e2", "e3", "e4", "e5", "e6", "e6-nlos", "e7", "e8", "e9", "e10",
];

/// η_NLoS of the E6 variant in which NLoS links close: at the default altitude and power, the
/// NLoS coverage radius is then about half the LoS one (≈ 93 m against 187 m); at the paper's
/// 21 dB it is below the altitude, so no NLoS link ever closes and E6 measures nothing.
pub const E6_NLOS_ETA_DB: f64 = 4.0;

/// The baselines every sweep with baselines evaluates.
pub const BASELINES: [&str; 5] = baselines::NAMES;

/// What one experiment trains and how it is shown.
struct Plan {
    title: String,
    x_name: &'static str,
    jobs: Vec<Job>,
    /// The baselines are evaluated at every job's scenario.
    baselines: bool,
    show: Show,
}

/// How an experiment's results are shown.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Show {
    /// A table and a figure of `metric` over the sweep.
    Sweep(Metric),
    /// Learning curves (E5).
    Curves,
    /// Learning curves and the table of every arm (E4).
    Ablation,
    /// The table of every cell and a figure of each cell's completion time against the replay
    /// size, a line per γ and per width (E7).
    Grid,
    /// The trajectory of the one run, 2D and 3D (E8).
    Trajectory,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Metric {
    Time,
    Energy,
    Los,
}

impl Metric {
    fn name(self) -> &'static str {
        match self {
            Self::Time => "completion time [s]",
            Self::Energy => "flight energy [kJ]",
            Self::Los => "LoS service ratio",
        }
    }

    fn of(self, r: &EvalReport) -> (f64, f64) {
        match self {
            Self::Time => (r.completion_time.mean, r.completion_time.std),
            Self::Energy => (r.energy.mean / 1e3, r.energy.std / 1e3),
            Self::Los => (r.los_ratio.mean, r.los_ratio.std),
        }
    }
}

fn ks(p: Preset) -> Vec<u32> {
    match p {
        Preset::Quick => vec![4, 6],
        Preset::Paper => vec![10, 15, 20, 25, 30, 35, 40],
    }
}

fn with_k(base: &TrainConfig, k: u32) -> TrainConfig {
    let mut c = base.clone();
    c.scenario.num_nodes = Some(k);
    c
}

fn k_sweep(p: Preset) -> Vec<Job> {
    let base = preset_config(p);
    ks(p)
        .into_iter()
        .map(|k| Job {
            seed: 0,
            name: format!("k{k}"),
            x: f64::from(k),
            label: "td3".into(),
            cfg: with_k(&base, k),
        })
        .collect()
}

/// Experiment `id`'s plan with every job run at trainer seeds 0..`seeds`: seed 0 is the job as
/// [`plan`] has it (so the shipped models are restored, not retrained), seed s > 0 the same run
/// with `seed = s`, named `<job>-s<s>`. The jobs are listed seed by seed (every seed-0 job first,
/// in [`plan`]'s order, then every seed-1 job, ...), so a job's `--job` index does not change with
/// `--seeds`.
fn seeded_plan(id: &str, p: Preset, seeds: u32) -> anyhow::Result<Plan> {
    if seeds == 0 {
        bail!("--seeds must be at least 1 (seed 0 is the job as shipped)");
    }
    let mut plan = plan(id, p)?;
    let base = std::mem::take(&mut plan.jobs);
    for s in 0..u64::from(seeds) {
        plan.jobs.extend(base.iter().map(|j| {
            let mut job = j.clone();
            if s > 0 {
                job.seed = s;
                job.cfg.seed = s;
                job.name = format!("{}-s{s}", j.name);
            }
            job
        }));
    }
    Ok(plan)
}

fn plan(id: &str, p: Preset) -> anyhow::Result<Plan> {
    let base = preset_config(p);
    let sweep = |title: &str, show| Plan {
        title: title.into(),
        x_name: "K",
        jobs: k_sweep(p),
        baselines: show != Show::Curves,
        show,
    };
    Ok(match id {
        "e1" => {
            let hs: Vec<f64> = match p {
                Preset::Quick => vec![70.0, 95.0],
                Preset::Paper => vec![50.0, 65.0, 80.0, 95.0, 110.0, 125.0, 140.0],
            };
            let k = if p == Preset::Quick { 5 } else { 25 };
            let default_h = TrainConfig::default().scenario.altitude;
            Plan {
                title: "E1: completion time vs altitude H".into(),
                x_name: "H [m]",
                jobs: hs
                    .into_iter()
                    .map(|h| {
                        let mut c = with_k(&base, k);
                        c.scenario.altitude = h;
                        Job {
                            seed: 0,
                            // At the default altitude it is the K sweep's run.
                            name: if h == default_h {
                                format!("k{k}")
                            } else {
                                format!("k{k}-h{h}")
                            },
                            x: h,
                            label: "td3".into(),
                            cfg: c,
                        }
                    })
                    .collect(),
                // The planners at each altitude say whether the channel favours one.
                baselines: true,
                show: Show::Sweep(Metric::Time),
            }
        }
        "e2" => sweep("E2: completion time vs K", Show::Sweep(Metric::Time)),
        "e3" => sweep("E3: flight energy vs K", Show::Sweep(Metric::Energy)),
        "e5" => sweep(
            "E5: accumulated reward vs episode for several K",
            Show::Curves,
        ),
        "e6" => sweep("E6: LoS service ratio vs K", Show::Sweep(Metric::Los)),
        "e6-nlos" => {
            let ks: Vec<u32> = match p {
                Preset::Quick => vec![4, 6],
                Preset::Paper => vec![10, 25, 40],
            };
            Plan {
                title: format!(
                    "E6 with NLoS links that close (η_NLoS = {E6_NLOS_ETA_DB} dB): LoS service ratio vs K"
                ),
                x_name: "K",
                jobs: ks
                    .into_iter()
                    .map(|k| {
                        let mut c = with_k(&base, k);
                        c.scenario.eta_nlos = E6_NLOS_ETA_DB;
                        Job {
                            seed: 0,
                            name: format!("k{k}-nlos{E6_NLOS_ETA_DB}"),
                            x: f64::from(k),
                            label: "td3".into(),
                            cfg: c,
                        }
                    })
                    .collect(),
                baselines: true,
                show: Show::Sweep(Metric::Los),
            }
        }
        "e4" => {
            // The same fixed budget for every arm, no early stop, so that the curves compare.
            let k = if p == Preset::Quick { 5 } else { 40 };
            let mut base = with_k(&base, k);
            if p == Preset::Paper {
                base.episodes = 3000;
            }
            base.convergence.enabled = false;
            let arm = |name: &str, off: fn(&mut crate::config::Tricks)| {
                let mut c = base.clone();
                off(&mut c.tricks);
                (name.to_owned(), c)
            };
            let arms = vec![
                arm("all-tricks", |_| {}),
                arm("no-information-enhancement", |t| {
                    t.information_enhancement = false
                }),
                arm("no-reward-shaping", |t| t.reward_shaping = false),
                arm("no-dimension-spread", |t| t.dimension_spread = false),
                arm("no-done-or-terminated", |t| t.done_or_terminated = false),
            ];
            Plan {
                title: format!("E4: ablation of the tricks at K = {k}"),
                x_name: "arm",
                jobs: arms
                    .into_iter()
                    .enumerate()
                    .map(|(i, (name, cfg))| Job {
                        seed: 0,
                        name: format!("k{k}-{name}"),
                        x: i as f64,
                        label: name,
                        cfg,
                    })
                    .collect(),
                baselines: false,
                show: Show::Ablation,
            }
        }
        "e7" => {
            let k = if p == Preset::Quick { 5 } else { 25 };
            let mut base = with_k(&base, k);
            if p == Preset::Paper {
                base.episodes = 3000;
            }
            let (gammas, buffers, hidden): (Vec<f64>, Vec<usize>, Vec<i64>) = match p {
                Preset::Quick => (vec![0.8, 0.99], vec![5_000], vec![32]),
                Preset::Paper => (
                    vec![0.8, 0.9, 0.99],
                    vec![50_000, 100_000, 150_000],
                    vec![200, 400, 600],
                ),
            };
            let mut cells: Vec<(String, TrainConfig)> = Vec::new();
            for &b in &buffers {
                for &g in &gammas {
                    let mut c = base.clone();
                    c.td3.gamma = g;
                    c.td3.replay_capacity = b;
                    cells.push((format!("gamma={g} buffer={b}"), c));
                }
                for &h in &hidden {
                    let mut c = base.clone();
                    c.td3.hidden = h.into();
                    c.td3.replay_capacity = b;
                    cells.push((format!("hidden={h} buffer={b}"), c));
                }
            }
            // A cell equal to an earlier one (the default γ and the default width) shares its run.
            let mut jobs: Vec<Job> = Vec::new();
            for (i, (label, cfg)) in cells.into_iter().enumerate() {
                let name = jobs
                    .iter()
                    .find(|j| j.cfg == cfg)
                    .map(|j| j.name.clone())
                    .unwrap_or_else(|| {
                        format!("k{k}-grid-{}", label.replace("=", "").replace(' ', "-"))
                    });
                jobs.push(Job {
                    seed: 0,
                    name,
                    x: i as f64,
                    label,
                    cfg,
                });
            }
            Plan {
                title: format!("E7: hyper-parameter grids at K = {k}"),
                x_name: "cell",
                jobs,
                baselines: false,
                show: Show::Grid,
            }
        }
        "e8" => {
            let k = if p == Preset::Quick { 8 } else { 40 };
            Plan {
                title: format!("E8: trajectory of TD3 at K = {k}"),
                x_name: "K",
                jobs: vec![Job {
                    seed: 0,
                    name: format!("k{k}"),
                    x: f64::from(k),
                    label: "td3".into(),
                    cfg: with_k(&base, k),
                }],
                baselines: false,
                show: Show::Trajectory,
            }
        }
        "e9" => {
            // Beyond the paper (MODEL §8): the fleet size. M = 1 is the K sweep's run.
            let k = if p == Preset::Quick { 5 } else { 40 };
            let ms: Vec<u32> = match p {
                Preset::Quick => vec![1, 2],
                Preset::Paper => vec![1, 2, 3],
            };
            Plan {
                title: format!("E9: completion time vs fleet size M at K = {k}"),
                x_name: "M",
                jobs: ms
                    .into_iter()
                    .map(|m| {
                        let mut c = with_k(&base, k);
                        c.scenario.num_uavs = m;
                        Job {
                            seed: 0,
                            name: if m == 1 {
                                format!("k{k}")
                            } else {
                                format!("k{k}-m{m}")
                            },
                            x: f64::from(m),
                            label: "td3".into(),
                            cfg: c,
                        }
                    })
                    .collect(),
                // The fleet baselines share the nodes out between the UAVs (MODEL §6).
                baselines: true,
                show: Show::Sweep(Metric::Time),
            }
        }
        "e10" => {
            // Beyond the paper (MODEL §8): the fixed altitude against altitude control, which
            // starts at the same altitude. The fixed arm is the K sweep's run.
            let k = if p == Preset::Quick { 5 } else { 25 };
            let fixed = with_k(&base, k);
            let mut control = fixed.clone();
            control.scenario.altitude_control = true;
            Plan {
                title: format!("E10: fixed altitude against altitude control at K = {k}"),
                x_name: "arm",
                jobs: vec![
                    Job {
                        seed: 0,
                        name: format!("k{k}"),
                        x: 0.0,
                        label: "fixed-altitude".into(),
                        cfg: fixed,
                    },
                    Job {
                        seed: 0,
                        name: format!("k{k}-altitude-control"),
                        x: 1.0,
                        label: "altitude-control".into(),
                        cfg: control,
                    },
                ],
                baselines: false,
                show: Show::Ablation,
            }
        }
        other => bail!(
            "unknown experiment {other:?}; expected one of {}",
            ALL.join(", ")
        ),
    })
}

/// The distinct runs of a plan, in order (a grid's repeated cell is one job).
fn distinct(jobs: &[Job]) -> Vec<&Job> {
    let mut out: Vec<&Job> = Vec::new();
    for j in jobs {
        if !out.iter().any(|o| o.name == j.name) {
            out.push(j);
        }
    }
    out
}

/// Experiment `id`'s jobs and where each stands, for `--list-jobs`.
/// With `opts.models`, a job that a run would restore from a shipped model is `shipped` (the
/// run's thread count and precision, which decide that, are `opts`'); nothing is written.
pub fn list_jobs(
    id: &str,
    preset: Preset,
    out: &Path,
    opts: &Options,
) -> anyhow::Result<Vec<JobStatus>> {
    let plan = seeded_plan(id, preset, opts.seeds(preset))?;
    let root = jobs_root(out, preset);
    Ok(distinct(&plan.jobs)
        .into_iter()
        .enumerate()
        .map(|(i, j)| {
            let cfg = job_config(j, opts);
            status(&root, i, j, opts.models.as_deref().map(|m| (m, &cfg)))
        })
        .collect())
}

/// What [`run_with`] does beyond the whole experiment.
#[derive(Clone, Debug, Default)]
pub struct Options {
    /// Only this job (an index into [`list_jobs`]); the tables are written only once every job
    /// is done.
    pub job: Option<usize>,
    /// Train nothing: write the tables and figures of the jobs done so far (after restoring the
    /// shipped models), naming the jobs still to run.
    pub tables_only: bool,
    /// Copy every finished run's model files into `<models>/<job name>/`, and restore every job
    /// of the experiment (not only `job`) that a model there holds instead of training it.
    pub models: Option<PathBuf>,
    /// Threads of the training runs (None: the preset's).
    pub threads: Option<i32>,
    /// Precision of the training runs' products (None: the preset's, f32). A run keeps the
    /// precision it started with: a job folder holding a run of the other one is refused.
    pub precision: Option<crate::config::Precision>,
    /// Leave a job that another process is working on to that process instead of waiting for
    /// it at the end (the tables are then written by a process that finds every job of the
    /// experiment done, or by a later run of it).
    pub no_wait: bool,
    /// Trainer seeds per job, 0..N (None: the preset's [`Preset::default_seeds`]).
    pub seeds: Option<u32>,
}

impl Options {
    /// The trainer seeds per job with `preset`.
    pub fn seeds(&self, preset: Preset) -> u32 {
        self.seeds.unwrap_or_else(|| preset.default_seeds())
    }
}

/// Runs experiment `id` with `preset`, writing into `out`; returns the files written.
pub fn run(
    id: &str,
    preset: Preset,
    out: &Path,
    envs_urls: &[String],
) -> anyhow::Result<Vec<PathBuf>> {
    run_with(id, preset, out, envs_urls, &Options::default())
}

/// Runs experiment `id` (every job, or `opts.job` only) and, once every job is done, writes its
/// results; returns the files written.
pub fn run_with(
    id: &str,
    preset: Preset,
    out: &Path,
    envs_urls: &[String],
    opts: &Options,
) -> anyhow::Result<Vec<PathBuf>> {
    let plan = seeded_plan(id, preset, opts.seeds(preset))?;
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let root = jobs_root(out, preset);
    let jobs = distinct(&plan.jobs);
    if opts.tables_only && opts.job.is_some() {
        bail!("--tables-only writes the whole experiment's tables: it takes no --job");
    }
    if opts.no_wait && (opts.job.is_some() || opts.tables_only) {
        bail!("--no-wait is for a run of the whole experiment: it takes no --job or --tables-only");
    }
    let chosen: Vec<&Job> = match opts.job {
        Some(i) => vec![*jobs.get(i).with_context(|| {
            format!(
                "--job {i}: {id} ({}) has {} jobs, 0..={} (see --list-jobs)",
                preset.name(),
                jobs.len(),
                jobs.len().saturating_sub(1)
            )
        })?],
        None => jobs.clone(),
    };
    // Every shipped job is restored, also with --job: the jobs still to run are then the ones
    // nobody has trained, and the process that finishes the last of them writes the tables.
    if let Some(m) = &opts.models {
        for job in &jobs {
            let cfg = job_config(job, opts);
            let model = m.join(&job.name);
            let dir = job_dir(&root, job);
            // Never into a folder another process is training in.
            let Some(_lock) = try_claim(&dir)? else {
                continue;
            };
            if restore_shipped(&model, &dir, &cfg)? {
                println!(
                    "job {}: trained before, restored from the shipped model in {}",
                    job.name,
                    model.display()
                );
            } else if !model.exists()
                && let Some((other, why)) = same_run_shipped(m, &root, &cfg)
                && restore_shipped(&other, &dir, &cfg)?
            {
                println!(
                    "job {}: the same run as the shipped model in {} ({why}): restored from it",
                    job.name,
                    other.display(),
                );
            }
        }
    }
    if opts.tables_only {
        return tables_so_far(id, plan, &root, envs_urls, out, opts.models.is_some());
    }
    let todo: Vec<&TrainConfig> = chosen
        .iter()
        .filter(|j| !job_done(&root, j))
        .map(|j| &j.cfg)
        .collect();
    println!(
        "{}, preset {}: {} of {} training runs to do{}",
        plan.title,
        preset.name(),
        todo.len(),
        chosen.len(),
        if plan.baselines {
            ", and the baselines"
        } else {
            ""
        },
    );
    // Not with nothing to train: there is nothing to estimate (and an empty f64 sum prints as
    // "-0").
    if !todo.is_empty() {
        println!(
            "expected: at most {:.0} s of TD3 updates (every episode at N_max steps, update cost measured now), plus environment steps and evaluations",
            expected_seconds(&todo)
        );
    }
    let envs = Envs::start(envs_urls)?;
    // Running the whole experiment, a job another process is working on is left for the end, so
    // that processes started alike share the jobs out between them (the campaign's lanes); each
    // such job is then waited for, unless `no_wait` leaves it to that process. A chosen --job is
    // waited for at once.
    let mut deferred = Vec::new();
    for job in &chosen {
        match take_job(&root, job, opts.job.is_some())? {
            Some(lock) => finish_job(&root, &envs, job, opts, plan.baselines, lock)?,
            None => {
                println!(
                    "job {}: another process is working on it; on to the next",
                    job.name
                );
                deferred.push(*job);
            }
        }
    }
    for job in deferred {
        // With no_wait, a job is still taken if its holder has let go since (finished, died, or
        // was only `--list-jobs` looking).
        match take_job(&root, job, !opts.no_wait)? {
            Some(lock) => finish_job(&root, &envs, job, opts, plan.baselines, lock)?,
            None => println!("job {}: left to the process working on it", job.name),
        }
    }
    let pending = pending_names(&root, &jobs);
    if !pending.is_empty() {
        println!(
            "{id}: {} jobs still to run ({}); the tables are written once all are done",
            pending.len(),
            pending.join(", ")
        );
        envs.stop();
        return Ok(Vec::new());
    }
    // Processes that ran the same experiment side by side all get here: they write the tables
    // one at a time.
    let _tables = claim(out, &format!("{id}'s tables"))?;
    let written = tabulate(id, &plan, &root, &envs, out, "");
    envs.stop();
    written
}

/// `job`'s lock: waited for if `wait`, else `None` while another process holds it.
fn take_job(root: &Path, job: &Job, wait: bool) -> anyhow::Result<Option<JobLock>> {
    let dir = job_dir(root, job);
    if wait {
        claim(&dir, &format!("job {}", job.name)).map(Some)
    } else {
        try_claim(&dir)
    }
}

/// Trains `job` (or finds it done), evaluates the baselines at its point when the experiment has
/// them, and ships its model with `--models`; `lock` is the job's, held until this returns.
fn finish_job(
    root: &Path,
    envs: &Envs,
    job: &Job,
    opts: &Options,
    baselines: bool,
    lock: JobLock,
) -> anyhow::Result<()> {
    let dir = train_job(root, envs, job, opts)?;
    test_eval(root, envs, job, &dir)?;
    if baselines {
        for b in BASELINES {
            eval_baseline(root, envs, &job.cfg, b)?;
            baseline_cache::cached_eval(root, envs, &job.cfg, b, TEST.first_seed, TEST.count)?;
        }
    }
    if let Some(m) = &opts.models {
        let model = m.join(&job.name);
        // A restored job's model is shipped already (its own, or the same run's under another
        // name): writing it again would only copy it, or change a shipped model's config.
        match restored_from(&dir) {
            Some(from) => {
                ship_test_eval(job, &dir, &from)?;
                println!("job {}: its model is {}", job.name, from.display());
            }
            None => {
                export_model(&dir, &model)?;
                println!("job {}: model in {}", job.name, model.display());
            }
        }
    }
    drop(lock);
    Ok(())
}

/// The shipped model a finished job folder was restored from (its `done.json` says), if any.
fn restored_from(dir: &Path) -> Option<PathBuf> {
    read_json(&dir.join(DONE)).and_then(|d| d.get("restored_from")?.as_str().map(PathBuf::from))
}

/// A job restored from the model in `from`, shipped before the test missions: its evaluation on
/// them (flown by [`test_eval`]) is copied into that model folder, which then ships it too (an evaluation:
/// the model's training is untouched).
fn ship_test_eval(job: &Job, dir: &Path, from: &Path) -> anyhow::Result<()> {
    let (have, shipped) = (dir.join(TEST_EVAL), from.join(TEST_EVAL));
    if have.exists() && !shipped.exists() && from.is_dir() {
        write_atomic(&shipped, &std::fs::read(&have)?)?;
        println!("job {}: wrote {}", job.name, shipped.display());
    }
    Ok(())
}

/// The tables and figures of the jobs of `plan` done so far, training nothing; those of an
/// unfinished experiment open with the jobs still to run.
fn tables_so_far(
    id: &str,
    plan: Plan,
    root: &Path,
    envs_urls: &[String],
    out: &Path,
    models: bool,
) -> anyhow::Result<Vec<PathBuf>> {
    // After a process writing the whole experiment's tables, never over them.
    let _tables = claim(out, &format!("{id}'s tables"))?;
    let jobs = distinct(&plan.jobs);
    let all = jobs.len();
    let pending: Vec<String> = pending_names(root, &jobs)
        .into_iter()
        .map(str::to_owned)
        .collect();
    let plan = Plan {
        jobs: plan
            .jobs
            .iter()
            .filter(|j| !pending.contains(&j.name))
            .cloned()
            .collect(),
        ..plan
    };
    if plan.jobs.is_empty() {
        bail!(
            "{id}: none of its {all} jobs is done yet ({}), so there is nothing to tabulate",
            pending.join(", ")
        );
    }
    let note = if pending.is_empty() {
        String::new()
    } else {
        format!(
            "> Partial: {} of {all} jobs done; still to run: {}.\n\n",
            all - pending.len(),
            pending.join(", ")
        )
    };
    let envs = Envs::start(envs_urls)?;
    let written = tabulate(id, &plan, root, &envs, out, &note);
    envs.stop();
    let written = written?;
    if models {
        for job in distinct(&plan.jobs) {
            let dir = job_dir(root, job);
            if let Some(from) = restored_from(&dir) {
                ship_test_eval(job, &dir, &from)?;
            }
        }
    }
    if !pending.is_empty() {
        println!(
            "{id}: {} of {all} jobs done; the tables cover those ({} still to run)",
            all - pending.len(),
            pending.join(", ")
        );
    }
    Ok(written)
}

/// The names of `jobs` not done yet.
fn pending_names<'a>(root: &Path, jobs: &[&'a Job]) -> Vec<&'a str> {
    jobs.iter()
        .filter(|j| !job_done(root, j))
        .map(|j| j.name.as_str())
        .collect()
}

/// Reads every job's evaluation (and the baselines') and writes the experiment's results;
/// `table.md` opens with `note`.
fn tabulate(
    id: &str,
    plan: &Plan,
    root: &Path,
    envs: &Envs,
    out: &Path,
    note: &str,
) -> anyhow::Result<Vec<PathBuf>> {
    let mut rows = Vec::new();
    let mut runs: Vec<(&Job, PathBuf)> = Vec::new();
    for job in &plan.jobs {
        let dir = job_dir(root, job);
        if !runs.iter().any(|r| r.0.name == job.name) {
            runs.push((job, dir.clone()));
        }
        // The paper-missions tables are seed 0's, as before the seeds (one trainer seed on the
        // paper's 25 missions); every seed is in the test-missions table.
        if job.seed != 0 {
            continue;
        }
        let eval: EvalReport = serde_json::from_str(
            &std::fs::read_to_string(dir.join("eval.json"))
                .with_context(|| format!("{}: no eval.json", dir.display()))?,
        )?;
        rows.push(Row {
            x_name: plan.x_name.into(),
            x: job.x,
            policy: job.label.clone(),
            eval,
            run_dir: Some(dir.clone()),
        });
        if plan.baselines {
            for b in BASELINES {
                rows.push(Row {
                    x_name: plan.x_name.into(),
                    x: job.x,
                    policy: b.into(),
                    eval: eval_baseline(root, envs, &job.cfg, b)?,
                    run_dir: None,
                });
            }
        }
    }
    let mut written = Vec::new();
    let json = out.join("results.json");
    write_atomic(&json, serde_json::to_string_pretty(&rows)?.as_bytes())?;
    written.push(json);
    let mut md = note.to_owned();
    md.push_str(&match plan.show {
        Show::Sweep(m) => markdown(plan, m, &rows),
        Show::Curves => markdown(plan, Metric::Time, &rows),
        Show::Ablation | Show::Grid | Show::Trajectory => run_table(&plan.title, &rows),
    });
    let arms = test_arms(plan, root, envs)?;
    let (test_md, panels) = test_table(plan, &arms);
    md.push_str(&test_md);
    md.push_str(&runs_table(&runs));
    let test_json = out.join("results-test.json");
    write_atomic(&test_json, serde_json::to_string_pretty(&arms)?.as_bytes())?;
    written.push(test_json);
    let profile_fig = out.join(format!("{id}-profile.png"));
    plot::profiles(
        &panels,
        &format!(
            "{}: performance profiles on the {} test missions (bands: 95 % intervals)",
            plan.title, TEST.count
        ),
        &profile_fig,
    )?;
    written.push(profile_fig);
    let table = out.join("table.md");
    write_atomic(&table, md.as_bytes())?;
    written.push(table);
    let fig = out.join(format!("{id}.png"));
    // Seed 0's curves, as the paper-missions tables (every seed's curves would repeat the
    // palette's colours).
    let curves = || -> anyhow::Result<Vec<(String, Vec<EpisodeRecord>)>> {
        runs.iter()
            .filter(|(j, _)| j.seed == 0)
            .map(|(j, d)| {
                let label = if plan.show == Show::Ablation {
                    j.label.clone()
                } else {
                    format!("{} = {}", plan.x_name, j.x)
                };
                Ok((label, metrics::read(d)?))
            })
            .collect()
    };
    match plan.show {
        Show::Sweep(m) => {
            plot::sweep(&series(&rows, m), plan.x_name, m.name(), &plan.title, &fig)?;
        }
        Show::Curves => plot::curves(
            &curves()?,
            &format!("{} (mean of 10 episodes)", plan.title),
            &fig,
        )?,
        Show::Ablation => plot::curves(&curves()?, &plan.title, &fig)?,
        Show::Grid => {
            // Completion time against the replay size, a line per γ and one per width (a cell's
            // label is "gamma=0.8 buffer=50000"); a line whose runs are all another's (the
            // default γ is the default width) is drawn once, named for both.
            struct Line<'a> {
                name: &'a str,
                runs: Vec<&'a str>,
                pts: Vec<(f64, f64)>,
            }
            let mut lines: Vec<Line> = Vec::new();
            for r in &rows {
                let Some(job) = plan.jobs.iter().find(|j| j.label == r.policy) else {
                    continue;
                };
                let name = r.policy.split(" buffer=").next().unwrap_or(&r.policy);
                let p = (
                    job.cfg.td3.replay_capacity as f64,
                    r.eval.completion_time.mean,
                );
                match lines.iter_mut().find(|l| l.name == name) {
                    Some(l) => {
                        l.runs.push(&job.name);
                        l.pts.push(p);
                    }
                    None => lines.push(Line {
                        name,
                        runs: vec![&job.name],
                        pts: vec![p],
                    }),
                }
            }
            let mut series: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
            let mut seen: Vec<Vec<&str>> = Vec::new();
            for l in lines {
                match seen.iter().position(|r| *r == l.runs) {
                    Some(i) => series[i].0 = format!("{} = {}", series[i].0, l.name),
                    None => {
                        seen.push(l.runs);
                        series.push((l.name.to_owned(), l.pts));
                    }
                }
            }
            plot::sweep(
                &series,
                "replay size",
                "completion time [s]",
                "E7: completion time per cell",
                &fig,
            )?;
        }
        Show::Trajectory => {
            // Seed 0's run, the one the paper-missions rows are of.
            let Some((job, dir)) = runs.iter().find(|(j, _)| j.seed == 0) else {
                bail!("{id}: seed 0's run is not done yet: its trajectory is the figure");
            };
            let map: plot::MapInfo =
                serde_json::from_str(&std::fs::read_to_string(dir.join("map.json"))?)
                    .context("map.json")?;
            let eval = &rows.first().context("no seed-0 evaluation")?.eval;
            let ep = eval
                .per_episode
                .iter()
                .find(|e| e.completed)
                .or(eval.per_episode.first())
                .context("no evaluation episode")?;
            let title = format!(
                "E8: TD3, K = {}, seed {}: {} steps, {:.1} s, {}",
                job.x,
                ep.seed,
                ep.steps,
                ep.completion_time,
                if ep.completed {
                    "every node served"
                } else {
                    "incomplete"
                }
            );
            plot::trajectory(&map, &ep.trajectory, &title, &fig)?;
            let fig3d = out.join(format!("{id}-3d.png"));
            plot::trajectory_3d(
                &map,
                &ep.trajectory,
                job.cfg.scenario.altitude,
                &title,
                &fig3d,
            )?;
            written.push(fig3d);
        }
    }
    written.push(fig);
    Ok(written)
}

/// One arm of the test-missions table at one sweep point: every seed's ratios to the Oracle.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TestArm {
    /// The sweep variable's value.
    pub x: f64,
    /// `td3` (or the arm's label) or a baseline's name.
    pub arm: String,
    /// The jobs (one per trainer seed) of a learned arm; empty for a planner.
    pub runs: Vec<String>,
    /// Missions completed, per run.
    pub completed: Vec<usize>,
    /// Missions per run.
    pub missions: usize,
    /// Completed over all runs' missions, with its Wilson 95 % interval.
    pub completion: Estimate,
    /// The time over the Oracle's, per run and mission (runs × missions).
    pub ratios: Scores,
    /// The ratios' IQM with its 95 % interval (over `interval_over`).
    pub ratio_iqm: Estimate,
    /// `seeds` (rliable's stratified bootstrap, the missions as tasks) or `missions` (one run).
    pub interval_over: String,
    /// The ratios' median and mean.
    pub ratio_median: f64,
    /// The ratios' mean.
    pub ratio_mean: f64,
    /// Each run's IQM (the seeds' spread).
    pub run_iqm: Vec<f64>,
    /// For a planner: the probability that the learned arm at this point improves on it (has the
    /// lower ratio on a mission), with its interval.
    pub learned_improves: Option<Estimate>,
}

/// τ of the performance profiles: 0.8 to 2.0 in steps of 0.01.
fn profile_taus() -> Vec<f64> {
    (0..=120).map(|i| 0.8 + 0.01 * f64::from(i)).collect()
}

/// The arms of the test-missions table: per sweep point, each learned arm over its seeds (from
/// its jobs' `eval-test.json`, flown now where missing) and, with baselines, each planner, all
/// against the Oracle on the same missions.
fn test_arms(plan: &Plan, root: &Path, envs: &Envs) -> anyhow::Result<Vec<TestArm>> {
    let b = Bootstrap::default();
    let mut arms: Vec<TestArm> = Vec::new();
    // (x, label) in plan order, each with its seeds' jobs.
    let mut groups: Vec<(f64, String, Vec<&Job>)> = Vec::new();
    for job in &plan.jobs {
        match groups.iter_mut().find(|g| g.0 == job.x && g.1 == job.label) {
            Some(g) => {
                if !g.2.iter().any(|j| j.name == job.name) {
                    g.2.push(job);
                }
            }
            None => groups.push((job.x, job.label.clone(), vec![job])),
        }
    }
    let arm = |x: f64, name: String, runs: Vec<String>, reports: Vec<EvalReport>| {
        let paired: Vec<&Paired> = reports
            .iter()
            .filter_map(|r| r.versus_oracle.as_ref())
            .collect();
        let rows: Vec<Vec<f64>> = paired.iter().map(|p| p.ratios.clone()).collect();
        let ratios = Scores::from_rows(&rows).map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
        let completed: Vec<usize> = paired.iter().map(|p| p.completed).collect();
        let missions = ratios.tasks;
        Ok::<_, anyhow::Error>(TestArm {
            x,
            arm: name,
            runs,
            completion: stats::wilson(completed.iter().sum(), missions * completed.len(), 1.96),
            completed,
            missions,
            ratio_iqm: stats::ratio_iqm(&ratios, b),
            interval_over: stats::interval_over(ratios.runs).to_owned(),
            ratio_median: stats::median(&ratios.values),
            ratio_mean: stats::mean(&ratios.values),
            run_iqm: rows.iter().map(|r| stats::iqm(r)).collect(),
            ratios,
            learned_improves: None,
        })
    };
    let mut xs_done: Vec<f64> = Vec::new();
    for (x, label, jobs) in &groups {
        let mut reports = Vec::new();
        for j in jobs {
            reports.push(test_eval(root, envs, j, &job_dir(root, j))?);
        }
        let runs = jobs.iter().map(|j| j.name.clone()).collect();
        let learned = arm(*x, label.clone(), runs, reports)?;
        let learned_ratios = learned.ratios.clone();
        arms.push(learned);
        if plan.baselines && !xs_done.contains(x) {
            xs_done.push(*x);
            let cfg = &jobs[0].cfg;
            let oracle = baseline_cache::cached_eval(
                root,
                envs,
                cfg,
                "oracle",
                TEST.first_seed,
                TEST.count,
            )?;
            for name in BASELINES {
                let mut r = if name == "oracle" {
                    oracle.clone()
                } else {
                    baseline_cache::cached_eval(root, envs, cfg, name, TEST.first_seed, TEST.count)?
                };
                r.versus_oracle = Some(Paired::of(&r, &oracle)?);
                let mut a = arm(*x, name.to_owned(), Vec::new(), vec![r])?;
                if name != "oracle" {
                    a.learned_improves = Some(stats::improvement(&learned_ratios, &a.ratios, b));
                }
                arms.push(a);
            }
        }
    }
    Ok(arms)
}

/// The test-missions table of `arms` (markdown) and, per sweep point, its performance profiles.
fn test_table(plan: &Plan, arms: &[TestArm]) -> (String, Vec<(String, Vec<plot::Profile>)>) {
    let mut md = format!(
        "\n## On the test missions ({} missions, episode seeds {}–{}), every trainer seed\n\n\
         Completed: over all runs' missions, with the Wilson 95 % interval; `worst` is the seed that completed fewest. \
         Time over the Oracle's on the same mission: IQM with its 95 % interval (over the trainer seeds, rliable's stratified \
         bootstrap with the missions as tasks, where an arm has two seeds or more; over the missions where it has one: a planner, or a \
         single seed, which then says nothing of other seeds), median and mean; {}. `P(learned better)`: the probability \
         that the learned arm's ratio is below the planner's on a mission (rliable's probability of improvement), with its interval.\n\n\
         | {} | arm | seeds | completed | 95 % interval | worst seed | time / Oracle's: IQM [95 %] | over | median | mean | P(learned better) [95 %] |\n\
         |---|---|---|---|---|---|---|---|---|---|---|\n",
        TEST.count,
        TEST.first_seed,
        TEST.first_seed + u64::from(TEST.count) - 1,
        crate::eval::MISSED_MISSION_RULE,
        plan.x_name
    );
    let taus = profile_taus();
    let profile_b = Bootstrap {
        reps: 2000,
        ..Bootstrap::default()
    };
    let mut panels: Vec<(String, Vec<plot::Profile>)> = Vec::new();
    for a in arms {
        let seeds = if a.runs.is_empty() {
            "–".to_owned()
        } else {
            a.runs.len().to_string()
        };
        let total: usize = a.completed.iter().sum();
        let worst = if a.runs.len() > 1 {
            format!(
                "{}/{}",
                a.completed.iter().min().copied().unwrap_or(0),
                a.missions
            )
        } else {
            "–".to_owned()
        };
        md.push_str(&format!(
            "| {} | {} | {} | {}/{} | {:.1}–{:.1} % | {} | {} | {} | {:.3} | {:.3} | {} |\n",
            a.x,
            a.arm,
            seeds,
            total,
            a.missions * a.completed.len(),
            100.0 * a.completion.lo,
            100.0 * a.completion.hi,
            worst,
            a.ratio_iqm.show(3),
            a.interval_over,
            a.ratio_median,
            a.ratio_mean,
            a.learned_improves
                .map_or_else(|| "–".to_owned(), |e| e.show(2)),
        ));
        if a.arm == "oracle" {
            continue;
        }
        let name = format!("{} = {}", plan.x_name, a.x);
        let curve = plot::Profile {
            name: if a.runs.is_empty() {
                a.arm.clone()
            } else {
                format!(
                    "{} ({} seed{})",
                    a.arm,
                    a.runs.len(),
                    if a.runs.len() == 1 { "" } else { "s" }
                )
            },
            values: stats::ratio_profile(&a.ratios, &taus, profile_b),
            taus: taus.clone(),
        };
        match panels.iter_mut().find(|p| p.0 == name) {
            Some(p) => p.1.push(curve),
            None => panels.push((name, vec![curve])),
        }
    }
    (md, panels)
}

/// A commit hash cut to 12 digits, its `-dirty` mark kept.
fn short_commit(c: &str) -> String {
    let (hash, dirty) = c.split_once('-').unwrap_or((c, ""));
    let short: String = hash.chars().take(12).collect();
    if dirty.is_empty() {
        short
    } else {
        format!("{short}-{dirty}")
    }
}

/// Where each run stopped and why, and what trained it.
fn runs_table(runs: &[(&Job, PathBuf)]) -> String {
    let mut s = String::from(
        "\n## Runs\n\n| run | stopped at episode | why | training wall-clock [s] | trainer commit |\n|---|---|---|---|---|\n",
    );
    for (job, dir) in runs {
        let stop = read_json(&stop_path(dir)).unwrap_or_default();
        let commits: Vec<String> = std::fs::read_to_string(dir.join("invocations.jsonl"))
            .unwrap_or_default()
            .lines()
            .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
            .filter_map(|v| v.get("commit").and_then(|c| c.as_str()).map(short_commit))
            .fold(Vec::new(), |mut acc: Vec<String>, c: String| {
                if !acc.contains(&c) {
                    acc.push(c);
                }
                acc
            });
        s.push_str(&format!(
            "| {} | {} | {} | {:.0} | {} |\n",
            job.name,
            stop.get("episode")
                .map(|v| v.to_string())
                .unwrap_or_default(),
            stop.get("detail").and_then(|v| v.as_str()).unwrap_or(""),
            stop.get("wall_s").and_then(|v| v.as_f64()).unwrap_or(0.0),
            commits.join(", ")
        ));
    }
    s
}

fn series(rows: &[Row], m: Metric) -> Vec<(String, Vec<(f64, f64)>)> {
    let mut out: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
    for r in rows {
        let v = (r.x, m.of(&r.eval).0);
        match out.iter_mut().find(|s| s.0 == r.policy) {
            Some(s) => s.1.push(v),
            None => out.push((r.policy.clone(), vec![v])),
        }
    }
    out
}

fn markdown(plan: &Plan, metric: Metric, rows: &[Row]) -> String {
    let mut policies: Vec<&str> = Vec::new();
    for r in rows {
        if !policies.contains(&r.policy.as_str()) {
            policies.push(&r.policy);
        }
    }
    let mut xs: Vec<f64> = rows.iter().map(|r| r.x).collect();
    xs.dedup();
    let mut s = format!(
        "# {}\n\n{} (mean ± std over the evaluation episodes; completed/episodes in brackets). One trainer seed (seed 0) on the paper's 25 missions: the seeds and their intervals are in the test-missions table below.\n\n| {} |",
        plan.title,
        metric.name(),
        plan.x_name
    );
    for p in &policies {
        s.push_str(&format!(" {p} |"));
    }
    s.push_str("\n|---|");
    s.push_str(&"---|".repeat(policies.len()));
    s.push('\n');
    for x in xs {
        s.push_str(&format!("| {x} |"));
        for p in &policies {
            match rows.iter().find(|r| r.x == x && r.policy == *p) {
                Some(r) => {
                    let (m, d) = metric.of(&r.eval);
                    let done = (r.eval.completion_rate * r.eval.episodes as f64).round();
                    s.push_str(&format!(" {m:.2} ± {d:.2} ({done}/{}) |", r.eval.episodes));
                }
                None => s.push_str(" – |"),
            }
        }
        s.push('\n');
    }
    // How good the learned policy is: its gap to the Oracle, the full-information planner.
    let at = |x: f64, p: &str| rows.iter().find(|r| r.x == x && r.policy == p);
    if metric != Metric::Los && policies.contains(&"td3") && policies.contains(&"oracle") {
        s.push_str(&format!(
            "\nTD3-TDCTM against the Oracle ({}):\n\n| {} | td3 | oracle | gap |\n|---|---|---|---|\n",
            metric.name(),
            plan.x_name
        ));
        let mut seen: Vec<f64> = Vec::new();
        for r in rows {
            if seen.contains(&r.x) {
                continue;
            }
            seen.push(r.x);
            if let (Some(t), Some(o)) = (at(r.x, "td3"), at(r.x, "oracle")) {
                let (t, o) = (metric.of(&t.eval).0, metric.of(&o.eval).0);
                s.push_str(&format!(
                    "| {} | {t:.2} | {o:.2} | {:+.1} % |\n",
                    r.x,
                    100.0 * (t / o - 1.0)
                ));
            }
        }
    }
    s
}

/// The table of every run: completion, time, energy, LoS (E4, E7, E8).
fn run_table(title: &str, rows: &[Row]) -> String {
    let mut md = format!(
        "# {title}\n\nOne trainer seed (seed 0) on the paper's 25 missions: the seeds and their intervals are in the test-missions table below.\n\n| run | completed | completion time [s] | flight energy [kJ] | LoS service ratio |\n|---|---|---|---|---|\n"
    );
    for r in rows {
        let e = &r.eval;
        md.push_str(&format!(
            "| {} | {}/{} | {:.2} ± {:.2} | {:.2} ± {:.2} | {:.3} |\n",
            r.policy,
            (e.completion_rate * e.episodes as f64).round(),
            e.episodes,
            e.completion_time.mean,
            e.completion_time.std,
            e.energy.mean / 1e3,
            e.energy.std / 1e3,
            e.los_ratio.mean
        ));
    }
    md
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    /// A job's lock keeps out every other holder, even another file handle of the same process
    /// (the locks are per open file, as for two processes), and goes when its holder drops it.
    #[test]
    fn a_claimed_job_is_skipped_by_try_claim_and_shown_as_held() {
        let dir = std::env::temp_dir().join(format!("uavdc-claim-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        assert!(!held_elsewhere(&dir.join(LOCK)), "no lock file yet");
        let lock = try_claim(&dir).unwrap().expect("free");
        assert!(try_claim(&dir).unwrap().is_none(), "claimed twice");
        assert!(held_elsewhere(&dir.join(LOCK)));
        drop(lock);
        assert!(!held_elsewhere(&dir.join(LOCK)));
        let again = claim(&dir, "j").unwrap();
        assert!(try_claim(&dir).unwrap().is_none());
        drop(again);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// A shipped model as `trainer experiment --models` writes one, with `stop` as its
    /// `stop.json`, trained in one invocation on `cfg.threads` threads (the other files'
    /// contents are only copied).
    fn ship(dir: &Path, cfg: &TrainConfig, stop: serde_json::Value) {
        std::fs::create_dir_all(dir).unwrap();
        std::fs::write(dir.join("config.toml"), toml::to_string(cfg).unwrap()).unwrap();
        std::fs::write(dir.join("stop.json"), stop.to_string()).unwrap();
        std::fs::write(dir.join("policy.safetensors"), b"weights").unwrap();
        std::fs::write(dir.join("metrics.csv"), b"episode\n").unwrap();
        let invocation = serde_json::json!({
            "threads": cfg.threads,
            "flush_denormals": cfg.td3.flush_denormals,
        });
        std::fs::write(dir.join("invocations.jsonl"), format!("{invocation}\n")).unwrap();
    }

    fn stopped(episode: u64, reason: &str) -> serde_json::Value {
        serde_json::json!({"episode": episode, "reason": reason, "detail": reason, "wall_s": 1.0, "commit": "c"})
    }

    /// A job whose run was shipped under another name with a larger episode cap is restored
    /// from it when that run converged within the job's cap, on the job's thread count and
    /// subnormal mode, and only then; the restored run carries the job's config.
    #[test]
    fn a_run_that_converged_within_the_cap_serves_a_job_of_another_name() {
        let root = std::env::temp_dir().join(format!("uavdc-same-run-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let (models, jobs) = (root.join("models"), root.join("jobs"));
        let job = TrainConfig {
            episodes: 3000,
            threads: 2,
            ..TrainConfig::default()
        };
        let capped = |episodes| TrainConfig {
            episodes,
            ..job.clone()
        };
        // Stopped by its budget within the job's cap; converged past it; another γ; another
        // thread count or subnormal mode (other bits); no policy: none is the job's run.
        ship(
            &models.join("a-budget"),
            &capped(2000),
            stopped(2000, "budget"),
        );
        ship(
            &models.join("b-late"),
            &capped(8000),
            stopped(3500, "converged"),
        );
        let mut gamma = capped(4000);
        gamma.td3.gamma = 0.9;
        ship(&models.join("c-gamma"), &gamma, stopped(1000, "converged"));
        let threads = TrainConfig {
            threads: 1,
            ..capped(4000)
        };
        ship(
            &models.join("d-threads"),
            &threads,
            stopped(1500, "converged"),
        );
        let mut kept = capped(4000);
        kept.td3.flush_denormals = false;
        ship(
            &models.join("e-subnormals"),
            &kept,
            stopped(1500, "converged"),
        );
        ship(
            &models.join("f-no-policy"),
            &capped(4000),
            stopped(1500, "converged"),
        );
        std::fs::remove_file(models.join("f-no-policy/policy.safetensors")).unwrap();
        assert_eq!(same_run_shipped(&models, &jobs, &job), None);
        ship(
            &models.join("k25"),
            &capped(4000),
            stopped(2319, "converged"),
        );
        let found = same_run_shipped(&models, &jobs, &job).expect("k25 is the job's run");
        assert_eq!(found.0, models.join("k25"));
        let why = &found.1;
        assert!(
            why.contains("converged at episode 2319, within this job's 3000"),
            "{why}"
        );
        // A job of a smaller cap than 2319 is not that run; one of the same config is.
        let same = same_run_shipped(&models, &jobs, &capped(2000)).unwrap();
        assert_eq!(same.1, "the same config");
        assert_eq!(same_run_shipped(&models, &jobs, &capped(2318)), None);
        // Not while another process holds k25's job (it may be writing the model just now).
        let held = claim(&jobs.join("k25"), "k25").unwrap();
        let other = std::thread::spawn({
            let (models, jobs, job) = (models.clone(), jobs.clone(), job.clone());
            move || same_run_shipped(&models, &jobs, &job)
        });
        assert_eq!(other.join().unwrap(), None);
        drop(held);

        // --list-jobs --models says so without restoring; a job whose own model is another
        // run is not restored from one of another name (as the run does).
        let grid = |name: &str| Job {
            seed: 0,
            name: name.to_owned(),
            x: 0.0,
            label: String::new(),
            cfg: job.clone(),
        };
        let listed = status(&jobs, 0, &grid("k25-grid"), Some((&models, &job)));
        assert_eq!(
            (listed.state, listed.episodes, listed.shipped),
            ("shipped", 2319, Some(models.join("k25")))
        );
        assert_eq!(listed.stop.as_deref(), Some("converged"));
        assert!(!jobs.join("k25-grid").exists());
        assert_eq!(would_restore(&models, &jobs, &grid("c-gamma"), &job), None);
        assert_eq!(status(&jobs, 0, &grid("k25-grid"), None).state, "pending");

        let dir = jobs.join("k25-grid");
        assert!(restore_shipped(&found.0, &dir, &job).unwrap());
        assert_eq!(
            status(&jobs, 0, &grid("k25-grid"), Some((&models, &job))).state,
            "done"
        );
        let restored = TrainConfig::from_path(&dir.join("config.toml")).unwrap();
        assert_eq!(run_difference(&restored, &job).unwrap(), None);
        assert_eq!(restored.run_dir, dir);
        let done = read_json(&dir.join(DONE)).unwrap();
        assert_eq!(done["episodes"], 2319);
        assert_eq!(done["restored_from"], models.join("k25").to_str().unwrap());
        let policy = std::fs::read(dir.join("policy.safetensors")).unwrap();
        assert_eq!(policy, b"weights");
        // A folder holding a run is never overwritten.
        assert!(!restore_shipped(&found.0, &dir, &job).unwrap());
        // Under its own name, a run that converged past the job's cap is refused.
        assert!(!restore_shipped(&models.join("b-late"), &jobs.join("late"), &job).unwrap());
        std::fs::remove_dir_all(&root).unwrap();
    }
}
