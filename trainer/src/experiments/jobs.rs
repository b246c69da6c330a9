//! Job folders: where a job's run lives, where it stands, whether a folder holds the same run,
//! and training a job.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::bail;
use tracing::info;

use super::Options;
use super::catalogue::{Job, Preset};
use super::evals::eval_td3;
use crate::checkpoint::write_atomic;
use crate::config::TrainConfig;
use crate::envs::Envs;
use crate::plot;
use crate::train::{checkpoint_path, ship_policy, train};
use uavdc_learner::Hidden;

/// Where the jobs of the experiments writing into `out` live: beside it, so that experiments
/// in the same results folder share their runs.
pub(super) fn jobs_root(out: &Path, preset: Preset) -> PathBuf {
    out.parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."))
        .join("jobs")
        .join(preset.name())
}

pub(super) fn job_dir(root: &Path, job: &Job) -> PathBuf {
    root.join(&job.name)
}

/// The marker a finished job writes last: a folder holding it is never trained again.
pub(super) const DONE: &str = "done.json";

/// Whether the run folder `dir` holds a finished run.
pub(super) fn is_done(dir: &Path) -> bool {
    dir.join(DONE).exists()
}

/// Whether `job` is finished under `root`.
pub(super) fn job_done(root: &Path, job: &Job) -> bool {
    is_done(&job_dir(root, job))
}

pub(super) fn read_json(p: &Path) -> Option<serde_json::Value> {
    serde_json::from_str(&std::fs::read_to_string(p).ok()?).ok()
}

/// Episodes the run in `dir` has trained (its metrics' lines).
pub(super) fn episodes_so_far(dir: &Path) -> u64 {
    std::fs::read_to_string(dir.join("metrics.jsonl"))
        .map(|t| t.lines().count() as u64)
        .unwrap_or(0)
}

/// Whether the run folder `dir` holds a run, finished or not (then nothing is restored into it).
pub(super) fn holds_run(dir: &Path) -> bool {
    checkpoint_path(dir).exists() || dir.join("metrics.jsonl").exists() || is_done(dir)
}

/// The dotted paths of the fields in which `a` and `b` differ (TOML tables compared).
pub(super) fn differing_fields(a: &toml::Value, b: &toml::Value, at: &str, out: &mut Vec<String>) {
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

/// The fields in which two runs' configs differ (beyond what does not change a run), `, `-joined;
/// `None` when they are the same run.
pub(super) fn run_difference(a: &TrainConfig, b: &TrainConfig) -> anyhow::Result<Option<String>> {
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
pub(super) fn check_same_run(dir: &Path, cfg: &TrainConfig) -> anyhow::Result<()> {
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

/// The config `job` trains with: the preset's, with `opts`' thread count and precision.
pub(super) fn job_config(job: &Job, opts: &Options) -> TrainConfig {
    let mut cfg = job.cfg.clone();
    if let Some(t) = opts.threads {
        cfg.threads = t;
    }
    if let Some(p) = opts.precision {
        cfg.td3.precision = p;
    }
    cfg
}

/// An upper bound on the training wall-clock of `cfgs`: every episode at N_max steps, one
/// update per step at the update cost measured now for each network size.
pub(super) fn expected_seconds(cfgs: &[&TrainConfig]) -> f64 {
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

/// Trains (or resumes, or reuses) `job` under `root`, writes its policy-only checkpoint, evaluates
/// it into the run's `eval.json` and plots the run; returns its run directory. The caller holds
/// the job's lock ([`claim`]).
pub(super) fn train_job(
    root: &Path,
    envs: &Envs,
    job: &Job,
    opts: &Options,
) -> anyhow::Result<PathBuf> {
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
    ship_policy(&dir)?;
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
