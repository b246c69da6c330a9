//! Shipped models: exporting a finished run's small files into `models/<name>/`, and restoring a
//! job from them instead of training it again (on a fresh clone, say).

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};

use super::catalogue::Job;
use super::evals::TEST_EVAL;
use super::jobs::{DONE, holds_run, read_json, run_difference};
use super::lock::{LOCK, held_elsewhere};
use crate::checkpoint::write_atomic;
use crate::config::TrainConfig;
use crate::train::{policy_path, ship_policy};

/// The episode at which the shipped run in `model` (its config `shipped` and `stop.json` `stop`)
/// stopped, when it is the run `cfg` would train although their episode caps differ: every other
/// field is the same, every invocation of it ran on the thread count `cfg` trains with and
/// flushed subnormals as `cfg` does (the update's bits depend on both), and the convergence rule
/// stopped it within `cfg`'s cap. Training is deterministic and the cap changes nothing before
/// the last episode (only the progress log's interval and when checkpoints are written), so up
/// to that episode the two runs are one, and there the rule stops both.
pub(super) fn converged_within(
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
pub(super) fn same_run_shipped(
    models: &Path,
    root: &Path,
    cfg: &TrainConfig,
) -> Option<(PathBuf, String)> {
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
pub(super) fn shipped_run(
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
pub(super) fn would_restore(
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
pub(super) fn same_run(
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
pub(super) const RESTORE_NEEDS: [&str; 4] = [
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
pub(super) fn restore_shipped(model: &Path, dir: &Path, cfg: &TrainConfig) -> anyhow::Result<bool> {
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
pub const MODEL_FILES: [&str; 9] = [
    "config.toml",
    "policy.safetensors",
    "eval.json",
    TEST_EVAL,
    "metrics.csv",
    "map.json",
    "stop.json",
    "invocations.jsonl",
    // With [selection]: every validation evaluation.
    "selection.jsonl",
];

/// Copies a finished run's [`MODEL_FILES`] into `out` (a `models/<name>/` folder), writing a
/// policy-only checkpoint first if the run has none.
pub fn export_model(run_dir: &Path, out: &Path) -> anyhow::Result<()> {
    if !policy_path(run_dir).exists() {
        ship_policy(run_dir)?;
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

/// The shipped model a finished job folder was restored from (its `done.json` says), if any.
pub(super) fn restored_from(dir: &Path) -> Option<PathBuf> {
    read_json(&dir.join(DONE)).and_then(|d| d.get("restored_from")?.as_str().map(PathBuf::from))
}

/// A job restored from the model in `from`, shipped before the test missions: its evaluation on
/// them (flown by [`test_eval`]) is copied into that model folder, which then ships it too (an evaluation:
/// the model's training is untouched).
pub(super) fn ship_test_eval(job: &Job, dir: &Path, from: &Path) -> anyhow::Result<()> {
    let (have, shipped) = (dir.join(TEST_EVAL), from.join(TEST_EVAL));
    if have.exists() && !shipped.exists() && from.is_dir() {
        write_atomic(&shipped, &std::fs::read(&have)?)?;
        println!("job {}: wrote {}", job.name, shipped.display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::experiments::catalogue::Arm;
    use crate::experiments::lock::claim;
    use crate::experiments::status::status;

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
            seeds: None,
            name: name.to_owned(),
            x: 0.0,
            arm: Arm::Td3,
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
