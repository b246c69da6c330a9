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

/// Reads the episodes of a run: `metrics.jsonl`, or where a shipped model carries only the CSV,
/// `metrics.csv`.
pub fn read(dir: &Path) -> anyhow::Result<Vec<EpisodeRecord>> {
    let p = dir.join("metrics.jsonl");
    if !p.exists() && dir.join("metrics.csv").exists() {
        return read_csv(&dir.join("metrics.csv"));
    }
    let f = File::open(&p).with_context(|| format!("cannot read {}", p.display()))?;
    BufReader::new(f)
        .lines()
        .map(|l| Ok(serde_json::from_str(&l?)?))
        .collect()
}

/// Reads a `metrics.csv` written by [`MetricsWriter`].
fn read_csv(p: &Path) -> anyhow::Result<Vec<EpisodeRecord>> {
    let f = File::open(p).with_context(|| format!("cannot read {}", p.display()))?;
    let mut lines = BufReader::new(f).lines();
    let header = lines.next().transpose()?.unwrap_or_default();
    if header != CSV_HEADER {
        anyhow::bail!("{}: unexpected header {header:?}", p.display());
    }
    lines
        .enumerate()
        .map(|(i, l)| {
            let l = l?;
            let c: Vec<&str> = l.split(',').collect();
            let bad = || anyhow::anyhow!("{} line {}: {l:?}", p.display(), i + 2);
            if c.len() != 17 {
                return Err(bad());
            }
            let f = |j: usize| c[j].parse::<f64>().map_err(|_| bad());
            let u = |j: usize| c[j].parse::<u64>().map_err(|_| bad());
            let o = |j: usize| {
                if c[j].is_empty() {
                    Ok(None)
                } else {
                    f(j).map(Some)
                }
            };
            Ok(EpisodeRecord {
                episode: u(0)?,
                lane: u(1)? as u32,
                episode_return: f(2)?,
                steps: u(3)? as u32,
                completed: c[4].parse().map_err(|_| bad())?,
                completion_time: f(5)?,
                energy: f(6)?,
                served: u(7)? as u32,
                los_ratio: f(8)?,
                path_length: f(9)?,
                boundary_violations: u(10)? as u32,
                critic_loss: o(11)?,
                actor_loss: o(12)?,
                sigma: f(13)?,
                env_steps: u(14)?,
                updates: u(15)?,
                wall_s: f(16)?,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_csv_reads_back_exactly_what_the_jsonl_holds() {
        let dir = std::env::temp_dir().join(format!("uavdc-metrics-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let mut w = MetricsWriter::open(&dir, 0).unwrap();
        for i in 1..=3u64 {
            w.write(&EpisodeRecord {
                episode: i,
                lane: 0,
                episode_return: -12.345_678_9 * i as f64,
                steps: 40 + i as u32,
                completed: i != 2,
                completion_time: 123.456_789_012_3 + i as f64,
                energy: 2.1e4 / 3.0,
                served: 7,
                los_ratio: 1.0 / 3.0,
                path_length: 1234.5,
                boundary_violations: 1,
                critic_loss: (i > 1).then_some(0.1 + 0.2),
                actor_loss: None,
                sigma: 0.6 * 0.999f64.powi(i as i32),
                env_steps: 100 * i,
                updates: 90 * i,
                wall_s: 1.5 * i as f64,
            })
            .unwrap();
        }
        let from_jsonl = read(&dir).unwrap();
        std::fs::remove_file(dir.join("metrics.jsonl")).unwrap();
        assert_eq!(read(&dir).unwrap(), from_jsonl);
        assert_eq!(from_jsonl.len(), 3);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
