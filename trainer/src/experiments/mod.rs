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
//!
//! One concept per module, each using only those before it: `catalogue` (the experiments and
//! their jobs, typed), `evals` (evaluating a job), `lock` (one process per job), `jobs` (job
//! folders and training a job), `restore` (shipped models), `status` (where a job stands) and
//! `report` (tables and figures); this module runs them.

mod catalogue;
mod evals;
mod jobs;
mod lock;
mod report;
mod restore;
mod status;

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};

pub use catalogue::{
    Arm, BASELINES, E6_NLOS_ETA_DB, Experiment, GridCell, Job, Preset, Varied, baselines_at,
};
pub use evals::TEST_EVAL;
pub use report::{Row, TestArm};
pub use restore::{MODEL_FILES, export_model};
pub use status::JobStatus;

use crate::baseline_cache;
use crate::config::TrainConfig;
use crate::envs::Envs;
use crate::missions::TEST;
use catalogue::{Plan, distinct, seeded_plan};
use evals::{eval_baseline, test_eval};
use jobs::{expected_seconds, job_config, job_dir, job_done, jobs_root, train_job};
use lock::{JobLock, claim, try_claim};
use report::tabulate;
use restore::{restore_shipped, restored_from, same_run_shipped, ship_test_eval};
use status::status;

/// Experiment `id`'s jobs and where each stands, for `--list-jobs`.
/// With `opts.models`, a job that a run would restore from a shipped model is `shipped` (the
/// run's thread count and precision, which decide that, are `opts`'); nothing is written.
pub fn list_jobs(
    id: Experiment,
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
    id: Experiment,
    preset: Preset,
    out: &Path,
    envs_urls: &[String],
) -> anyhow::Result<Vec<PathBuf>> {
    run_with(id, preset, out, envs_urls, &Options::default())
}

/// Runs experiment `id` (every job, or `opts.job` only) and, once every job is done, writes its
/// results; returns the files written.
pub fn run_with(
    id: Experiment,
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
        for b in baselines_at(&job.cfg) {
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

/// The tables and figures of the jobs of `plan` done so far, training nothing; those of an
/// unfinished experiment open with the jobs still to run.
fn tables_so_far(
    id: Experiment,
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
