//! `trainer bench`: TD3 updates per second of the paper's networks (hidden 400, batch 256) at the
//! given K, in each precision of the learner's products (f32, bf16), next to PyTorch
//! implementations of the identical update run in the same invocation
//! (`trainer/bench/td3_update.py` with the venv's torch: eager f32, and autocast bf16 with fused
//! Adam); the achieved GFLOP/s next to a 2048² matmul of the same precision on the same threads;
//! and the share of a short real training run's wall-clock spent outside updates.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::{Context, bail};
use clap::Args;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tch::{Kind, Tensor};

use crate::config::{Precision, Td3Config, TrainConfig, Tricks};
use uavdc_learner::blas::{self, Mat};
use uavdc_learner::nets::forward_macs;
use uavdc_learner::replay::{Batch, Replay};
use uavdc_learner::td3::Agent;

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
    /// Precisions of our update to measure (default: f32, and bf16 where the CPU has native
    /// bf16 products).
    #[arg(long, value_delimiter = ',')]
    pub precision: Vec<Precision>,
    /// Whether our update flushes subnormal floats to zero ([td3] flush_denormals: true, the
    /// default, or false).
    #[arg(long, value_name = "BOOL", default_value_t = true, action = clap::ArgAction::Set)]
    pub flush_denormals: bool,
}

/// FLOPs of one TD3 update, averaged over the policy delay: target (π' + 2 critics), critic
/// training (forward + backward ≈ 3× forward, both critics), and every `delay` updates the actor
/// (π forward + backward ≈ 3×, Q1 forward + input-only backward ≈ 2×).
pub fn update_flops(k: usize, hidden: &[i64], batch: i64, delay: u64) -> f64 {
    let layout = uavdc_learner::nets::InputLayout::new(k.into(), true, true);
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

/// A 2048² matmul through the BLAS the update calls ([`uavdc_learner::blas`]), in one precision, on
/// `threads` BLAS threads.
struct Matmul {
    precision: Precision,
    threads: usize,
    a: Vec<f32>,
    b: Vec<f32>,
    ah: Vec<u16>,
    bh: Vec<u16>,
    c: Vec<f32>,
}

impl Matmul {
    const N: usize = 2048;

    fn new(precision: Precision, threads: usize) -> Self {
        let n = Self::N;
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut vals = || -> Vec<f32> { (0..n * n).map(|_| rng.random::<f32>()).collect() };
        let (a, b) = (vals(), vals());
        let half = |v: &[f32]| {
            v.iter()
                .map(|x| uavdc_learner::bf16::from_f32(*x))
                .collect()
        };
        let (ah, bh) = match precision {
            Precision::Bf16 => (half(&a), half(&b)),
            Precision::F32 => (Vec::new(), Vec::new()),
        };
        let mut m = Self {
            precision,
            threads,
            a,
            b,
            ah,
            bh,
            c: vec![0.0; n * n],
        };
        m.once();
        m
    }

    fn once(&mut self) {
        let n = Self::N;
        let prev = blas::set_local_threads(self.threads);
        match self.precision {
            Precision::F32 => {
                let (a, b) = (Mat::new(&self.a[..], n), Mat::new(&self.b[..], n));
                blas::gemm(n, n, n, 1.0, a, b, 0.0, &mut self.c, n);
            }
            Precision::Bf16 => {
                let (a, b) = (Mat::new(&self.ah[..], n), Mat::new(&self.bh[..], n));
                blas::gemm_bf16(n, n, n, 1.0, a, b, 0.0, &mut self.c, n);
            }
        }
        blas::set_local_threads(prev);
    }

    /// GFLOP/s over about `seconds`.
    fn measure(&mut self, seconds: f64) -> f64 {
        let start = Instant::now();
        let mut reps = 0u64;
        while start.elapsed().as_secs_f64() < seconds {
            self.once();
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

/// Runs the PyTorch reference script with `args`; its output once it succeeded. The script exits
/// with status 3 and says how to get torch where `import torch` fails (the default set-up).
fn reference(python: &Path, args: &[&str]) -> anyhow::Result<std::process::Output> {
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("bench/td3_update.py");
    let out = Command::new(python)
        .arg(&script)
        .args(args)
        .output()
        .with_context(|| {
            format!(
                "cannot run {} {} for the PyTorch reference (`scripts/setup.sh --python` sets up .venv with PyTorch; or --python PATH, or --no-pytorch)",
                python.display(),
                script.display()
            )
        })?;
    let stderr = String::from_utf8_lossy(&out.stderr);
    match out.status.code() {
        Some(0) => Ok(out),
        Some(3) => bail!("{}", stderr.trim()),
        _ => bail!("{} failed: {stderr}", script.display()),
    }
}

/// Updates per second of the PyTorch reference in `mode` (`eager` or `autocast-fused`).
fn pytorch(python: &Path, mode: &str, k: usize, threads: i32, seconds: f64) -> anyhow::Result<f64> {
    let out = reference(
        python,
        &[
            "--k",
            &k.to_string(),
            "--threads",
            &threads.to_string(),
            "--seconds",
            &seconds.to_string(),
            "--mode",
            mode,
        ],
    )?;
    let text = String::from_utf8_lossy(&out.stdout);
    let v: serde_json::Value =
        serde_json::from_str(text.trim()).with_context(|| format!("unexpected output: {text}"))?;
    v["updates_per_s"].as_f64().context("updates_per_s")
}

/// Share of wall-clock outside updates in a short real training run (embedded server, K = 25).
fn outside_updates(
    episodes: u64,
    threads: i32,
    precision: Precision,
    flush_denormals: bool,
) -> anyhow::Result<(f64, f64, u64)> {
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
    cfg.td3.precision = precision;
    cfg.td3.flush_denormals = flush_denormals;
    let s = crate::train::train(cfg, false, false)?;
    let _ = std::fs::remove_dir_all(&dir);
    Ok((1.0 - s.update_s / s.wall_s, s.wall_s, s.updates))
}

/// One precision's figures at one K: updates/s, their GFLOP/s, the matmul's, and the share of
/// it the update reaches (median over the rounds, with the rounds' range).
struct Figures {
    updates: f64,
    gflops: f64,
    matmul: f64,
    share: f64,
    range: (f64, f64),
}

/// Measures each precision's update at K in rounds between runs of the matmul of that precision,
/// the precisions in turn within each round (in alternate orders), so that a drift of the host's
/// speed reaches all of them alike; also each round's updates/s of every precision over the first's (the ratio of two
/// measurements a second apart).
fn measure(
    k: usize,
    precisions: &[Precision],
    a: &BenchArgs,
    mms: &mut [Matmul],
) -> (Vec<Figures>, Vec<Vec<f64>>) {
    let mut loops: Vec<UpdateLoop> = precisions
        .iter()
        .map(|&precision| {
            let cfg = Td3Config {
                precision,
                flush_denormals: a.flush_denormals,
                ..Td3Config::default()
            };
            UpdateLoop::new(k, &cfg, Tricks::default(), a.threads as usize)
        })
        .collect();
    let flops = update_flops(k, &[400, 400], 256, 2);
    let (us, ms) = (a.seconds / ROUNDS as f64, a.seconds / ROUNDS as f64 / 2.0);
    let mut before: Vec<f64> = mms.iter_mut().map(|mm| mm.measure(ms)).collect();
    // rounds[p][r]: precision p's (updates/s, mean matmul GFLOP/s around them) in round r.
    let mut rounds: Vec<Vec<(f64, f64)>> = vec![Vec::new(); precisions.len()];
    for round in 0..ROUNDS {
        // Every other round in the other order, so that no precision always follows the same
        // one.
        let mut order: Vec<usize> = (0..precisions.len()).collect();
        if round % 2 == 1 {
            order.reverse();
        }
        for p in order {
            let u = loops[p].measure(us);
            let after = mms[p].measure(ms);
            rounds[p].push((u, (before[p] + after) / 2.0));
            before[p] = after;
        }
    }
    let ratios = rounds
        .iter()
        .map(|r| r.iter().zip(&rounds[0]).map(|(x, f)| x.0 / f.0).collect())
        .collect();
    let figures = rounds
        .iter()
        .map(|rounds| {
            let shares: Vec<f64> = rounds.iter().map(|(u, m)| u * flops / 1e9 / m).collect();
            let updates = median(rounds.iter().map(|r| r.0).collect());
            Figures {
                updates,
                gflops: updates * flops / 1e9,
                matmul: median(rounds.iter().map(|r| r.1).collect()),
                range: range(&shares),
                share: median(shares),
            }
        })
        .collect();
    (figures, ratios)
}

/// The smallest and the largest of `v`.
fn range(v: &[f64]) -> (f64, f64) {
    v.iter()
        .fold((f64::MAX, f64::MIN), |(l, h), s| (l.min(*s), h.max(*s)))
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
    if !a.no_pytorch {
        // Before our measurements, so that a Python without torch is reported at once.
        reference(&python, &["--check"])?;
    }
    let precisions = if a.precision.is_empty() {
        let mut v = vec![Precision::F32];
        match Precision::Bf16.check_supported() {
            Ok(()) => v.push(Precision::Bf16),
            Err(e) => println!("trainer bench: not measuring bf16: {e}"),
        }
        v
    } else {
        for p in &a.precision {
            p.check_supported()
                .map_err(|e| anyhow::anyhow!("--precision: {e}"))?;
        }
        // f32 first (the ratios' base), each once.
        [Precision::F32, Precision::Bf16]
            .into_iter()
            .filter(|p| a.precision.contains(p))
            .collect()
    };
    let mut mms: Vec<Matmul> = precisions
        .iter()
        .map(|p| Matmul::new(*p, a.threads as usize))
        .collect();
    println!(
        "trainer bench: {} threads, hidden 400, batch 256, policy delay 2, subnormals {}; {ROUNDS} rounds, each measuring the precisions in turn (in alternate orders): {:.2} s of updates, each between two {:.2} s runs of a 2048x2048 matmul of that precision",
        a.threads,
        if a.flush_denormals {
            "flushed to zero"
        } else {
            "kept"
        },
        a.seconds / ROUNDS as f64,
        a.seconds / ROUNDS as f64 / 2.0
    );
    let modes = [
        ("eager", "PyTorch eager f32"),
        ("autocast-fused", "PyTorch autocast bf16 + fused Adam"),
    ];
    let mut table = Vec::new();
    for &k in &a.k {
        let (figures, ratios) = measure(k, &precisions, a, &mut mms);
        let mut ours = Vec::new();
        for ((p, f), ratio) in precisions.iter().zip(figures).zip(ratios) {
            println!(
                "  K = {k:>3} {p:>4}: ours {:7.1} updates/s, {:6.1} GFLOP/s; {p} matmul {:6.1} GFLOP/s; share {:4.1}% (rounds {:4.1}-{:4.1}%)",
                f.updates,
                f.gflops,
                f.matmul,
                100.0 * f.share,
                100.0 * f.range.0,
                100.0 * f.range.1
            );
            let (lo, hi) = range(&ratio);
            let over_f32 = median(ratio);
            if *p != precisions[0] {
                println!(
                    "  K = {k:>3} {p:>4} / {}: {over_f32:.2}x, the median of the rounds' ratios (rounds {lo:.2}-{hi:.2}x)",
                    precisions[0]
                );
            }
            ours.push((*p, f, over_f32));
        }
        let mut theirs = Vec::new();
        if !a.no_pytorch {
            for (mode, name) in modes {
                let v = pytorch(&python, mode, k, a.threads, a.seconds)?;
                println!("  K = {k:>3}: {name} {v:7.1} updates/s");
                theirs.push(v);
            }
        }
        table.push((k, ours, theirs));
    }
    // One table of every figure measured above.
    println!();
    let mut head = String::from("| K |");
    for p in &precisions {
        head += &format!(" ours {p} (updates/s) | share of the {p} matmul |");
    }
    if !a.no_pytorch {
        for (_, name) in modes {
            head += &format!(" {name} |");
        }
    }
    let best = *precisions.last().expect("at least one precision");
    let paired = precisions.len() > 1;
    if paired {
        head += &format!(" ours {best} / ours f32 |");
    }
    if !a.no_pytorch {
        head += &format!(" ours {best} / PyTorch eager | ours {best} / PyTorch autocast + fused |");
    }
    println!("{head}");
    let columns = head.matches('|').count() - 1;
    println!("|{}", " --- |".repeat(columns));
    for (k, ours, theirs) in &table {
        let mut row = format!("| {k} |");
        for (_, f, _) in ours {
            row += &format!(
                " {:.1} | {:.0} % of {:.0} GFLOP/s |",
                f.updates,
                100.0 * f.share,
                f.matmul
            );
        }
        for v in theirs {
            row += &format!(" {v:.1} |");
        }
        let (top, over_f32) = ours.last().map_or((0.0, 0.0), |(_, f, r)| (f.updates, *r));
        if paired {
            row += &format!(" {over_f32:.2}× |");
        }
        if let [eager, fused] = theirs[..] {
            row += &format!(" {:.2}× | {:.2}× |", top / eager, top / fused);
        }
        println!("{row}");
    }
    if a.train_episodes > 0 {
        for p in &precisions {
            let (share, wall, updates) =
                outside_updates(a.train_episodes, a.threads, *p, a.flush_denormals)?;
            println!(
                "  training run ({p}, K = 25, 1 lane, embedded server, {} episodes, {updates} updates, {wall:.1} s): {:.1}% of wall-clock outside updates",
                a.train_episodes,
                100.0 * share
            );
        }
    }
    Ok(())
}
