//! `trainer bench`: TD3 updates per second of the paper's networks (hidden 400, batch 256) at the
//! given K, next to a PyTorch eager implementation of the identical update run in the same
//! invocation (`trainer/bench/td3_update.py` with the venv's torch), the achieved GFLOP/s next to
//! a large single-precision matmul on the same threads, and the share of a short real training
//! run's wall-clock spent outside updates.

use std::path::PathBuf;
use std::process::Command;
use std::time::Instant;

use anyhow::{Context, bail};
use clap::Args;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tch::{Kind, Tensor};

use crate::config::{Td3Config, TrainConfig, Tricks};
use crate::nets::forward_macs;
use crate::replay::{Batch, Replay};
use crate::td3::Agent;

/// Flags of `trainer bench`.
#[derive(Debug, Args)]
pub struct BenchArgs {
    /// K values to measure.
    #[arg(long, value_delimiter = ',', default_value = "25,40")]
    pub k: Vec<usize>,
    /// Threads for libtorch (and PyTorch).
    #[arg(long, default_value_t = 2)]
    pub threads: i32,
    /// Seconds of updates per K, split over the rounds (each between two runs of the matmul,
    /// half as long).
    #[arg(long, default_value_t = 5.0)]
    pub seconds: f64,
    /// Python with torch for the eager reference (default: .venv/bin/python).
    #[arg(long)]
    pub python: Option<PathBuf>,
    /// Skip the PyTorch reference.
    #[arg(long)]
    pub no_pytorch: bool,
    /// Episodes of the short training run that measures time outside updates (0: skip).
    #[arg(long, default_value_t = 12)]
    pub train_episodes: u64,
}

/// FLOPs of one TD3 update, averaged over the policy delay: target (π' + 2 critics), critic
/// training (forward + backward ≈ 3× forward, both critics), and every `delay` updates the actor
/// (π forward + backward ≈ 3×, Q1 forward + input-only backward ≈ 2×).
pub fn update_flops(k: usize, hidden: i64, batch: i64, delay: u64) -> f64 {
    let layout = crate::nets::InputLayout {
        k,
        information_enhancement: true,
        dimension_spread: true,
    };
    let (a, c) = forward_macs(&layout, hidden, batch);
    let (a, c) = (a as f64, c as f64);
    let per = a + 2.0 * c + 6.0 * c + (3.0 * a + 2.0 * c) / delay as f64;
    2.0 * per
}

fn filled_replay(k: usize, n: usize, rng: &mut ChaCha8Rng) -> Replay {
    let dim = 2 * k + 3;
    let mut r = Replay::new(n, dim);
    for _ in 0..n {
        let o: Vec<f32> = (0..dim).map(|_| rng.random::<f32>()).collect();
        let o2: Vec<f32> = (0..dim).map(|_| rng.random::<f32>()).collect();
        r.push(
            &o,
            [
                rng.random::<f32>() * 2.0 - 1.0,
                rng.random::<f32>() * 2.0 - 1.0,
            ],
            rng.random::<f32>(),
            &o2,
            false,
            false,
        );
    }
    r
}

/// Updates of one agent on a filled replay buffer, measured in timed stretches.
struct UpdateLoop {
    agent: Agent,
    replay: Replay,
    noise: Tensor,
    rng: ChaCha8Rng,
    batch: Batch,
}

impl UpdateLoop {
    /// The update of `cfg`'s networks at K on `threads` threads, warmed up.
    fn new(k: usize, cfg: &Td3Config, tricks: Tricks, threads: usize) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let mut agent = Agent::new(k, cfg, tricks, &mut rng);
        agent.set_threads(threads);
        let replay = filled_replay(k, 4096.max(cfg.batch_size), &mut rng);
        let noise = Tensor::zeros([cfg.batch_size as i64, 2], (Kind::Float, tch::Device::Cpu));
        let mut lp = Self {
            agent,
            replay,
            noise,
            rng,
            batch: Batch::zeros(cfg.batch_size, 2 * k + 3),
        };
        for _ in 0..20 {
            lp.step();
        }
        lp
    }

    fn step(&mut self) {
        self.replay.sample_into(&mut self.batch, &mut self.rng);
        self.agent.update(&self.batch, &self.noise);
    }

    /// Updates per second over about `seconds` (sampling included).
    fn measure(&mut self, seconds: f64) -> f64 {
        let start = Instant::now();
        let mut n = 0u64;
        while start.elapsed().as_secs_f64() < seconds {
            self.step();
            n += 1;
        }
        n as f64 / start.elapsed().as_secs_f64()
    }
}

/// Updates per second of the update of `cfg`'s networks at K on `threads` threads, measured for
/// about `seconds`.
pub fn updates_per_second(
    k: usize,
    cfg: &Td3Config,
    tricks: Tricks,
    threads: usize,
    seconds: f64,
) -> f64 {
    UpdateLoop::new(k, cfg, tricks, threads).measure(seconds)
}

/// A 2048² single-precision matmul.
struct Matmul {
    a: Tensor,
    b: Tensor,
}

impl Matmul {
    const N: i64 = 2048;

    fn new() -> Self {
        let n = Self::N;
        let m = Self {
            a: Tensor::rand([n, n], (Kind::Float, tch::Device::Cpu)),
            b: Tensor::rand([n, n], (Kind::Float, tch::Device::Cpu)),
        };
        let _ = m.a.mm(&m.b);
        m
    }

    /// GFLOP/s over about `seconds`.
    fn measure(&self, seconds: f64) -> f64 {
        let start = Instant::now();
        let mut reps = 0u64;
        while start.elapsed().as_secs_f64() < seconds {
            let _ = self.a.mm(&self.b);
            reps += 1;
        }
        2.0 * (Self::N as f64).powi(3) * reps as f64 / start.elapsed().as_secs_f64() / 1e9
    }
}

/// Rounds of update measurements, each between two matmul measurements: the host's speed may
/// drift during a run, and each round's share compares its updates with the mean of the matmul
/// just before and just after them, which cancels a steady drift.
const ROUNDS: usize = 9;

/// The median of `v` (not empty).
fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn pytorch(python: &PathBuf, k: usize, threads: i32, seconds: f64) -> anyhow::Result<f64> {
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("bench/td3_update.py");
    let out = Command::new(python)
        .arg(&script)
        .args([
            "--k",
            &k.to_string(),
            "--threads",
            &threads.to_string(),
            "--seconds",
            &seconds.to_string(),
        ])
        .output()
        .with_context(|| format!("cannot run {} {}", python.display(), script.display()))?;
    if !out.status.success() {
        bail!(
            "{} failed: {}",
            script.display(),
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let v: serde_json::Value =
        serde_json::from_str(text.trim()).with_context(|| format!("unexpected output: {text}"))?;
    v["updates_per_s"].as_f64().context("updates_per_s")
}

/// Share of wall-clock outside updates in a short real training run (embedded server, K = 25).
fn outside_updates(episodes: u64, threads: i32) -> anyhow::Result<(f64, f64, u64)> {
    let dir = std::env::temp_dir().join(format!("uavdc-bench-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut cfg = TrainConfig {
        run_dir: dir.clone(),
        episodes,
        threads,
        checkpoint_every: 0,
        ..TrainConfig::default()
    };
    // Warm the buffer quickly so most of the run is spent training.
    cfg.td3.learning_starts = 256;
    let s = crate::train::train(cfg, false, false)?;
    let _ = std::fs::remove_dir_all(&dir);
    Ok((1.0 - s.update_s / s.wall_s, s.wall_s, s.updates))
}

/// Runs the benchmark and prints its figures.
pub fn run(a: &BenchArgs) -> anyhow::Result<()> {
    if a.threads < 1 || a.seconds.is_nan() || a.seconds <= 0.0 {
        bail!("--threads must be >= 1 and --seconds > 0");
    }
    tch::set_num_threads(a.threads);
    let python = a
        .python
        .clone()
        .unwrap_or_else(|| PathBuf::from(".venv/bin/python"));
    let mm = Matmul::new();
    println!(
        "trainer bench: {} threads, hidden 400, batch 256, policy delay 2; {ROUNDS} rounds of {:.2} s of updates, each between two {:.2} s runs of a 2048x2048 f32 matmul",
        a.threads,
        a.seconds / ROUNDS as f64,
        a.seconds / ROUNDS as f64 / 2.0
    );
    for &k in &a.k {
        let mut lp = UpdateLoop::new(
            k,
            &Td3Config::default(),
            Tricks::default(),
            a.threads as usize,
        );
        let flops = update_flops(k, 400, 256, 2);
        let (us, ms) = (a.seconds / ROUNDS as f64, a.seconds / ROUNDS as f64 / 2.0);
        let mut before = mm.measure(ms);
        let rounds: Vec<(f64, f64)> = (0..ROUNDS)
            .map(|_| {
                let u = lp.measure(us);
                let after = mm.measure(ms);
                let m = (before + after) / 2.0;
                before = after;
                (u, m)
            })
            .collect();
        let shares: Vec<f64> = rounds.iter().map(|(u, m)| u * flops / 1e9 / m).collect();
        let (lo, hi) = shares
            .iter()
            .fold((f64::MAX, f64::MIN), |(l, h), s| (l.min(*s), h.max(*s)));
        let u = median(rounds.iter().map(|r| r.0).collect());
        let m = median(rounds.iter().map(|r| r.1).collect());
        print!(
            "  K = {k:>3}: ours {u:7.1} updates/s, {:6.1} GFLOP/s; matmul {m:6.1} GFLOP/s; share {:4.1}% (rounds {:4.1}-{:4.1}%)",
            u * flops / 1e9,
            100.0 * median(shares),
            100.0 * lo,
            100.0 * hi
        );
        if a.no_pytorch {
            println!();
        } else {
            let p = pytorch(&python, k, a.threads, a.seconds)?;
            println!("; pytorch eager {p:7.1} updates/s; ratio {:.2}x", u / p);
        }
    }
    if a.train_episodes > 0 {
        let (share, wall, updates) = outside_updates(a.train_episodes, a.threads)?;
        println!(
            "  training run (K = 25, 1 lane, embedded server, {} episodes, {updates} updates, {wall:.1} s): {:.1}% of wall-clock outside updates",
            a.train_episodes,
            100.0 * share
        );
    }
    Ok(())
}
