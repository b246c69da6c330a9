//! How a job's policy is evaluated: on the paper's missions (`eval.json`), on the test missions
//! against the Oracle (`eval-test.json`), and the baselines at its point.

use std::path::Path;

use super::catalogue::Job;
use crate::baseline_cache;
use crate::checkpoint::write_atomic;
use crate::config::TrainConfig;
use crate::envs::Envs;
use crate::eval::{EvalReport, Paired, Td3Policy, evaluate};
use crate::missions::TEST;
use crate::train::{load_actor, resolve_checkpoint};

pub(super) fn eval_td3(envs: &Envs, cfg: &TrainConfig, dir: &Path) -> anyhow::Result<EvalReport> {
    eval_td3_on(envs, cfg, dir, cfg.eval.seed, cfg.eval.episodes)
}

/// The run in `dir`'s deterministic policy on the missions `first_seed .. first_seed + count`.
pub(super) fn eval_td3_on(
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
pub(super) fn test_eval(
    root: &Path,
    envs: &Envs,
    job: &Job,
    dir: &Path,
) -> anyhow::Result<EvalReport> {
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
pub(super) fn eval_baseline(
    root: &Path,
    envs: &Envs,
    cfg: &TrainConfig,
    policy: &str,
) -> anyhow::Result<EvalReport> {
    baseline_cache::cached_eval(root, envs, cfg, policy, cfg.eval.seed, cfg.eval.episodes)
}
