//! The end of an invocation: how the run stopped (`stop.json`, for a run that finished), this
//! invocation's line in `invocations.jsonl`, and the [`Summary`] returned.

use tracing::info;

use super::sinks::Sinks;
use super::state::Run;
use super::{Summary, checkpoint_path, stop_path};
use crate::checkpoint;
use uavdc_learner::Backend;

/// Why the loop ended.
pub(super) struct Outcome {
    /// The episode this invocation started at.
    pub(super) from_episode: u64,
    /// The update threads it ran on.
    pub(super) threads: i32,
    /// Stopped by SIGINT/SIGTERM.
    pub(super) interrupted: bool,
    /// The convergence rule's verdict, when it held.
    pub(super) converged: Option<String>,
    /// The selection rule's verdict, when it held (`[selection] patience`).
    pub(super) selected: Option<String>,
}

/// Records how the invocation ended (`invocations.jsonl`; `stop.json` unless it was
/// interrupted, when an earlier one is removed) and sums it up. The run's last checkpoint is
/// written already.
pub(super) fn finish(run: &Run, sinks: &Sinks, o: Outcome) -> anyhow::Result<Summary> {
    let cfg = &run.cfg;
    let (recent_completion, recent_episodes) = sinks.recent_completion();
    let stop_reason = if o.interrupted {
        "interrupted"
    } else if o.converged.is_some() {
        "converged"
    } else if o.selected.is_some() {
        "validation"
    } else {
        "budget"
    };
    let verdict = o.converged.or(o.selected);
    let summary = Summary {
        episodes: run.episodes,
        env_steps: run.env_steps,
        updates: run.agent.updates(),
        recent_completion,
        recent_episodes,
        wall_s: run.wall_s(),
        update_s: run.update_s(),
        interrupted: o.interrupted,
        stop: stop_reason,
        stop_detail: verdict.clone(),
    };
    // One line about this invocation: the trainer's commit, the episodes it started and ended
    // at, its threads, whether it flushed subnormals and how it ended.
    checkpoint::append_line(
        &cfg.run_dir.join("invocations.jsonl"),
        &serde_json::json!({
            "commit": crate::COMMIT,
            "version": env!("CARGO_PKG_VERSION"),
            "from_episode": o.from_episode,
            "to_episode": run.episodes,
            "threads": o.threads,
            "flush_denormals": cfg.td3.flush_denormals,
            "wall_s": run.this_invocation_s(),
            "stop": stop_reason,
        })
        .to_string(),
    )?;
    if o.interrupted {
        let _ = std::fs::remove_file(stop_path(&cfg.run_dir));
    } else {
        let detail = verdict.unwrap_or_else(|| {
            format!(
                "budget: {} of {} episodes trained{}",
                run.episodes,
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
                "episode": run.episodes,
                "reason": stop_reason,
                "detail": detail,
                "rule": cfg.convergence,
                "wall_s": run.wall_s(),
                "commit": crate::COMMIT,
            }))?
            .as_bytes(),
        )?;
    }
    info!(?summary, checkpoint = %checkpoint_path(&cfg.run_dir).display(), "training stopped");
    Ok(summary)
}
