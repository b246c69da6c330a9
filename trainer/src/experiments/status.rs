//! Where a job stands (`--list-jobs`): done, training, partial, pending, or shipped (a run would
//! restore it from a shipped model).

use std::path::{Path, PathBuf};

use serde::Serialize;

use super::catalogue::Job;
use super::jobs::{DONE, episodes_so_far, holds_run, is_done, job_dir, read_json};
use super::lock::{LOCK, held_elsewhere};
use super::restore::would_restore;
use crate::config::TrainConfig;
use crate::train::{checkpoint_path, stop_path};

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

/// Where `job` stands under `root`; with `models` (`--models`), a job whose folder holds no run
/// and that a run would restore from a shipped model ([`would_restore`]) is `shipped`.
pub(super) fn status(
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
