//! Where each finished episode goes: the metrics files, TensorBoard, the progress bar and the
//! log. Each is a sink of its own; [`Sinks`] feeds them in order.

use indicatif::{ProgressBar, ProgressStyle};
use tracing::info;

use super::state::Run;
use crate::config::TrainConfig;
use crate::metrics::{EpisodeRecord, MetricsWriter};
use crate::tensorboard::EventWriter;
use uavdc_learner::Backend;

/// TensorBoard's event file: every episode's scalars, and the config as text.
struct Board {
    writer: EventWriter,
    /// Wall-clock, updates and environment steps at the previous episode, for the rates.
    last: (f64, u64, u64),
}

impl Board {
    /// Opens the run's event file; a resumed run continues after its checkpoint's episode
    /// (TensorBoard drops what earlier files wrote from there on: episodes the checkpoint did not
    /// keep).
    fn open(cfg: &TrainConfig, run: &Run, config_toml: &str) -> anyhow::Result<Self> {
        let mut writer =
            EventWriter::create(&cfg.run_dir, run.resumed.then_some(run.episodes + 1))?;
        let text = config_toml
            .lines()
            .map(|l| format!("    {l}\n"))
            .collect::<String>();
        writer.text(run.episodes, "config", &text)?;
        writer.flush()?;
        Ok(Self {
            writer,
            last: (run.wall_before, run.agent.updates(), run.env_steps),
        })
    }

    fn episode(&mut self, r: &EpisodeRecord) -> anyhow::Result<()> {
        let (w0, u0, e0) = self.last;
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
        self.writer.scalars(r.episode, &v)?;
        self.writer.flush()?;
        self.last = (r.wall_s, r.updates, r.env_steps);
        Ok(())
    }
}

/// The progress bar, the completion rate of the last 100 episodes it shows, and the log line
/// every twentieth of the budget.
struct Progress {
    bar: ProgressBar,
    recent: std::collections::VecDeque<bool>,
    log_every: u64,
}

impl Progress {
    fn new(cfg: &TrainConfig, episodes: u64, shown: bool) -> anyhow::Result<Self> {
        let bar = if shown {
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
        bar.set_position(episodes);
        Ok(Self {
            bar,
            recent: std::collections::VecDeque::new(),
            log_every: (cfg.episodes / 20).max(1),
        })
    }

    fn rate(&self) -> f64 {
        if self.recent.is_empty() {
            0.0
        } else {
            self.recent.iter().filter(|&&c| c).count() as f64 / self.recent.len() as f64
        }
    }

    fn episode(&mut self, r: &EpisodeRecord) {
        self.recent.push_back(r.completed);
        if self.recent.len() > 100 {
            self.recent.pop_front();
        }
        let rate = self.rate();
        self.bar.set_position(r.episode);
        self.bar.set_message(format!(
            "return {:.1}, completion {:.0}% (last 100), σ {:.3}",
            r.episode_return,
            100.0 * rate,
            r.sigma
        ));
        if r.episode.is_multiple_of(self.log_every) {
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
    }
}

/// Every sink of a run, fed each finished episode in order: metrics, TensorBoard, progress.
pub(super) struct Sinks {
    metrics: MetricsWriter,
    board: Option<Board>,
    progress: Progress,
}

impl Sinks {
    /// The sinks of `run` (continuing its metrics files and event file when it is resumed);
    /// `config_toml` is its config as written, `progress` whether the bar is shown.
    pub(super) fn open(
        cfg: &TrainConfig,
        run: &Run,
        config_toml: &str,
        progress: bool,
    ) -> anyhow::Result<Self> {
        Ok(Self {
            metrics: MetricsWriter::open(&cfg.run_dir, run.metrics_rows)?,
            board: if cfg.tensorboard {
                Some(Board::open(cfg, run, config_toml)?)
            } else {
                None
            },
            progress: Progress::new(cfg, run.episodes, progress)?,
        })
    }

    /// One finished episode, into every sink.
    pub(super) fn episode(&mut self, r: &EpisodeRecord) -> anyhow::Result<()> {
        self.metrics.write(r)?;
        if let Some(b) = self.board.as_mut() {
            b.episode(r)?;
        }
        self.progress.episode(r);
        Ok(())
    }

    /// Rows the metrics files hold (a checkpoint records them).
    pub(super) fn metrics_rows(&self) -> u64 {
        self.metrics.rows
    }

    /// The completion rate over the last (at most 100) episodes of this invocation, and how
    /// many episodes that is.
    pub(super) fn recent_completion(&self) -> (f64, usize) {
        (self.progress.rate(), self.progress.recent.len())
    }

    /// Clears the progress bar.
    pub(super) fn close(&self) {
        self.progress.bar.finish_and_clear();
    }
}
