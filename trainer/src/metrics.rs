//! Per-episode training metrics, appended to `metrics.jsonl` and `metrics.csv` in the run
//! directory and flushed after every episode.

use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};

use anyhow::Context;
use serde::{Deserialize, Serialize};

/// One finished training episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRecord {
    /// 1-based episode number over the whole run.
    pub episode: u64,
    /// The lane it ran in.
    pub lane: u32,
    /// Σ rewards.
    pub episode_return: f64,
    /// Steps taken.
    pub steps: u32,
    /// All nodes served.
    pub completed: bool,
    /// Mission time at the end, s.
    pub completion_time: f64,
    /// Flight energy, J.
    pub energy: f64,
    /// Nodes served.
    pub served: u32,
    /// Share of served nodes served in LoS.
    pub los_ratio: f64,
    /// Distance flown, m.
    pub path_length: f64,
    /// Cancelled moves.
    pub boundary_violations: u32,
    /// Mean critic loss of the updates since the previous episode ended (None: no update yet).
    pub critic_loss: Option<f64>,
    /// Mean actor loss of those updates.
    pub actor_loss: Option<f64>,
    /// Exploration σ during the episode.
    pub sigma: f64,
    /// Environment steps so far (all lanes).
    pub env_steps: u64,
    /// Critic updates so far.
    pub updates: u64,
    /// Seconds of training so far.
    pub wall_s: f64,
}

const CSV_HEADER: &str = "episode,lane,episode_return,steps,completed,completion_time,energy,served,los_ratio,path_length,boundary_violations,critic_loss,actor_loss,sigma,env_steps,updates,wall_s";

fn opt(v: Option<f64>) -> String {
    v.map(|x| x.to_string()).unwrap_or_default()
}

impl EpisodeRecord {
    fn csv(&self) -> String {
        format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            self.episode,
            self.lane,
            self.episode_return,
            self.steps,
            self.completed,
            self.completion_time,
            self.energy,
            self.served,
            self.los_ratio,
            self.path_length,
            self.boundary_violations,
            opt(self.critic_loss),
            opt(self.actor_loss),
            self.sigma,
            self.env_steps,
            self.updates,
            self.wall_s
        )
    }
}

/// Appends records to both files.
#[derive(Debug)]
pub struct MetricsWriter {
    jsonl: File,
    csv: File,
    /// Records written (header excluded).
    pub rows: u64,
}

impl MetricsWriter {
    /// Opens the files in `dir`, keeping the first `keep` records (a resumed run drops what came
    /// after its checkpoint); `keep = 0` starts them afresh.
    pub fn open(dir: &Path, keep: u64) -> anyhow::Result<Self> {
        let jp = dir.join("metrics.jsonl");
        let cp = dir.join("metrics.csv");
        truncate_lines(&jp, keep as usize)?;
        truncate_lines(&cp, keep as usize + 1)?;
        let jsonl = OpenOptions::new()
            .create(true)
            .append(true)
            .open(&jp)
            .with_context(|| jp.display().to_string())?;
        let mut csv = OpenOptions::new()
            .create(true)
            .append(true)
            .open(&cp)
            .with_context(|| cp.display().to_string())?;
        if csv.metadata()?.len() == 0 {
            writeln!(csv, "{CSV_HEADER}")?;
        }
        Ok(Self {
            jsonl,
            csv,
            rows: keep,
        })
    }

    /// Appends one record and flushes.
    pub fn write(&mut self, r: &EpisodeRecord) -> anyhow::Result<()> {
        writeln!(self.jsonl, "{}", serde_json::to_string(r)?)?;
        writeln!(self.csv, "{}", r.csv())?;
        self.jsonl.flush()?;
        self.csv.flush()?;
        self.rows += 1;
        Ok(())
    }
}

/// Keeps the first `n` lines of `path` (atomically); a missing file stays missing.
fn truncate_lines(path: &PathBuf, n: usize) -> anyhow::Result<()> {
    let Ok(f) = File::open(path) else {
        return Ok(());
    };
    let lines: Vec<String> = BufReader::new(f)
        .lines()
        .take(n)
        .collect::<Result<_, _>>()?;
    let mut text = lines.join("\n");
    if !lines.is_empty() {
        text.push('\n');
    }
    crate::checkpoint::write_atomic(path, text.as_bytes())
}

/// Reads `metrics.jsonl` of a run.
pub fn read(dir: &Path) -> anyhow::Result<Vec<EpisodeRecord>> {
    let p = dir.join("metrics.jsonl");
    let f = File::open(&p).with_context(|| format!("cannot read {}", p.display()))?;
    BufReader::new(f)
        .lines()
        .map(|l| Ok(serde_json::from_str(&l?)?))
        .collect()
}
