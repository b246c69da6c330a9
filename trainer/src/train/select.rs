//! Model selection on the validation missions (`[selection]`, beyond the paper): every `every`
//! episodes the run's deterministic policy flies the validation set, the best so far is kept as
//! `best-policy.safetensors` (the policy the run ships), each evaluation is a line of
//! `selection.jsonl`, and with `patience` the run stops once that many evaluations in a row
//! found nothing better.
//!
//! Better means fewer missed missions, then a lower mean completion time (a missed mission at
//! its step cap). Evaluating draws nothing from the training generators: a run with selection
//! trains the same bits as one without, up to where its rule stops it.

use std::path::{Path, PathBuf};

use anyhow::Context;
use serde::{Deserialize, Serialize};
use tracing::info;

use super::policy::write_policy_of;
use super::state::Run;
use crate::envs::Envs;
use crate::eval::{EvalReport, Paired, Td3Policy, evaluate};
use crate::missions::VALIDATION;
use uavdc_learner::Backend;

/// The selected policy of a run directory (with `[selection]`).
pub fn best_policy_path(run_dir: &Path) -> PathBuf {
    run_dir.join("best-policy.safetensors")
}

/// Where selection stands, as a checkpoint saves it.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub(super) struct SelectionState {
    /// The best evaluation so far: missed missions, mean completion time, its episode.
    best: Option<(u32, f64, u64)>,
    /// Evaluations since the best.
    since_best: u32,
    /// Evaluations so far (the lines of `selection.jsonl`).
    evaluations: u64,
}

impl SelectionState {
    /// Whether (missed, mean time) beats the best so far.
    fn improves(&self, missed: u32, time: f64) -> bool {
        self.best
            .is_none_or(|(m, t, _)| missed < m || (missed == m && time < t))
    }
}

/// Evaluates `run`'s policy on the validation missions after episode `episode` (when it is one
/// of `[selection] every`'s), keeps it if it is the best so far, and returns the stopping
/// rule's verdict when it holds.
pub(super) fn after_episode(
    run: &mut Run,
    envs: &Envs,
    episode: u64,
) -> anyhow::Result<Option<String>> {
    let sel = run.cfg.selection;
    if !sel.is_on() || !episode.is_multiple_of(sel.every) {
        return Ok(None);
    }
    let (missed, time, _) = validate(run, envs, episode, None)?;
    if sel.patience > 0 && run.selection.since_best >= sel.patience {
        let (m, t, e) = run.selection.best.unwrap_or((missed, time, episode));
        let whose = if e == 0 {
            "the DAgger rounds' best actor's".to_owned()
        } else {
            format!("episode {e}'s")
        };
        return Ok(Some(format!(
            "validation: {} evaluations in a row found no better policy than {whose} ({}/{} validation missions completed, mean completion time {t:.2} s)",
            run.selection.since_best,
            VALIDATION.count - m,
            VALIDATION.count
        )));
    }
    Ok(None)
}

/// Flies `run`'s deterministic policy on the validation missions (after episode `episode`, or,
/// with `round`, after that DAgger round's cloning, episode 0), keeps it as the run's selected
/// policy if it is the best so far, and writes its line of `selection.jsonl`: the missed
/// missions, the mean completion time, and whether it was the best so far.
pub(super) fn validate(
    run: &mut Run,
    envs: &Envs,
    episode: u64,
    round: Option<u32>,
) -> anyhow::Result<(u32, f64, bool)> {
    let cfg = &run.cfg;
    let actor = run.agent.networks().actor;
    let mut policy = Td3Policy {
        agent: super::policy::acting_agent(cfg, &actor)?,
        map: cfg.action_map(),
    };
    let scenario = uavdc_proto::convert::scenario_to_proto(&cfg.env_scenario(), true);
    let r = evaluate(
        envs,
        scenario,
        &mut policy,
        VALIDATION.count,
        VALIDATION.first_seed,
        false,
    )?;
    // The Oracle on the same missions, flown once per run (beside it, `validation-oracle.json`):
    // each evaluation's line carries its paired ratio to it.
    if run.validation_oracle.is_none() {
        run.validation_oracle = Some(validation_oracle(envs, cfg)?);
    }
    let oracle = run
        .validation_oracle
        .as_ref()
        .context("the Oracle's flights")?;
    let paired = Paired::of(&r, oracle)?;
    let done = paired.completed as u32;
    let missed = VALIDATION.count - done;
    let time = r.completion_time.mean;
    let better = run.selection.improves(missed, time);
    if better {
        write_policy_of(
            cfg,
            &actor,
            run.episodes,
            run.agent.updates(),
            &best_policy_path(&cfg.run_dir),
        )?;
        run.selection.best = Some((missed, time, episode));
        run.selection.since_best = 0;
    } else {
        run.selection.since_best += 1;
    }
    run.selection.evaluations += 1;
    let mut line = serde_json::json!({
        "episode": episode,
        "completed": done,
        "missions": VALIDATION.count,
        "mean_completion_time": time,
        "ratio_iqm": paired.ratio_iqm.point,
        "ratio_median": paired.ratio_median,
        "wall_s": run.wall_s(),
        "best": better,
        "since_best": run.selection.since_best,
    });
    if let Some(r) = round {
        line["dagger_round"] = r.into();
    }
    crate::checkpoint::append_line(&cfg.run_dir.join("selection.jsonl"), &line.to_string())?;
    info!(
        episode,
        dagger_round = round,
        completed = done,
        mean_completion_time = time,
        ratio_iqm = paired.ratio_iqm.point,
        best = better,
        "validation"
    );
    Ok((missed, time, better))
}

/// The Oracle's report on the validation missions of `cfg`'s scenario: the run's
/// `validation-oracle.json`, flown and written when it has none (read once per invocation: the
/// run keeps it).
fn validation_oracle(envs: &Envs, cfg: &crate::config::TrainConfig) -> anyhow::Result<EvalReport> {
    let p = cfg.run_dir.join("validation-oracle.json");
    if let Some(r) = std::fs::read_to_string(&p)
        .ok()
        .and_then(|t| serde_json::from_str::<EvalReport>(&t).ok())
    {
        return Ok(r);
    }
    let mut oracle = crate::baselines::by_name("oracle", &cfg.baselines)?;
    let scenario = uavdc_proto::convert::scenario_to_proto(&cfg.env_scenario(), true);
    let r = evaluate(
        envs,
        scenario,
        oracle.as_mut(),
        VALIDATION.count,
        VALIDATION.first_seed,
        false,
    )?;
    crate::checkpoint::write_atomic(&p, serde_json::to_string(&r)?.as_bytes())?;
    Ok(r)
}

/// A resumed run's `selection.jsonl` cut to the evaluations its checkpoint counted (one made
/// after the checkpoint is made again).
pub(super) fn resume(run_dir: &Path, s: &SelectionState) -> anyhow::Result<()> {
    let p = run_dir.join("selection.jsonl");
    let Ok(text) = std::fs::read_to_string(&p) else {
        return Ok(());
    };
    let kept: String = text
        .lines()
        .take(s.evaluations as usize)
        .map(|l| format!("{l}\n"))
        .collect();
    crate::checkpoint::write_atomic(&p, kept.as_bytes())
}
