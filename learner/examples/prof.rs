//! Profiler of the TD3 update at K = 25 with the paper's networks (hidden 400, batch 256).
//!
//! First the phases of the whole update on `PROF_THREADS` threads, timed at each phase's end
//! (`Agent::update_marked`: target actions, target critics, TD target, the critics' passes with
//! their Adam steps, and the actor's on every other update), the best of five rounds of 200
//! updates; then the whole update with sampling; then a raw matmul of one thread's rows for
//! reference (and, with bf16, MKL's bf16 product). `cargo run --release -p uavdc-learner
//! --example prof` (`PROF_THREADS`, default 2; `PROF_PRECISION`, `f32` or `bf16`, default `f32`).
use rand::RngExt;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::time::Instant;
use tch::{Kind, Tensor};
use uavdc_learner::blas::{Mat, gemm_bf16};
use uavdc_learner::config::{Precision, Td3Config, Tricks};
use uavdc_learner::replay::Replay;
use uavdc_learner::td3::{Agent, Phase};

/// Best-of-10 mean time of `f` in ms.
fn best(f: &dyn Fn()) -> f64 {
    for _ in 0..20 {
        f();
    }
    let mut b = f64::MAX;
    for _ in 0..10 {
        let st = Instant::now();
        for _ in 0..30 {
            f();
        }
        b = b.min(st.elapsed().as_secs_f64() / 30.0);
    }
    b * 1e3
}

const PHASES: [Phase; 5] = [
    Phase::TargetActions,
    Phase::TargetCritics,
    Phase::TdTargets,
    Phase::Critics,
    Phase::Actor,
];

fn main() {
    let threads: usize = std::env::var("PROF_THREADS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(2);
    let (k, batch) = (25, 256usize);
    let precision: Precision = std::env::var("PROF_PRECISION")
        .unwrap_or_else(|_| "f32".into())
        .parse()
        .unwrap_or_else(|e| panic!("PROF_PRECISION: {e}"));
    precision
        .check_supported()
        .unwrap_or_else(|e| panic!("{e}"));
    let cfg = Td3Config {
        precision,
        ..Td3Config::default()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut agent = Agent::new(k, &cfg, Tricks::default(), &mut rng);
    agent.set_threads(threads);
    let dim = 2 * k + 3;
    let mut r = Replay::new(4096, dim);
    for i in 0..4096 {
        let o: Vec<f32> = (0..dim).map(|_| rng.random::<f32>()).collect();
        let a = [
            rng.random::<f32>() * 2.0 - 1.0,
            rng.random::<f32>() * 2.0 - 1.0,
        ];
        r.push(&o, a, rng.random::<f32>(), &o, i % 97 == 0, false);
    }
    let noise = Tensor::zeros([batch as i64, 2], (Kind::Float, tch::Device::Cpu));
    let mut upd = rng.clone();
    let batches: Vec<_> = (0..200).map(|_| r.sample(batch, &mut upd)).collect();

    // Per phase: the best round's mean, over the updates that ran it.
    let mut best_ms = [f64::MAX; 5];
    for round in 0..6 {
        let mut sum = [0.0f64; 5];
        let mut count = [0u32; 5];
        for b in &batches {
            let mut last = Instant::now();
            agent.update_marked(b, &noise, &mut |p| {
                let i = PHASES.iter().position(|&q| q == p).expect("a phase");
                sum[i] += last.elapsed().as_secs_f64();
                count[i] += 1;
                last = Instant::now();
            });
        }
        // The first round warms the threads and the caches up.
        if round > 0 {
            for i in 0..5 {
                if count[i] > 0 {
                    best_ms[i] = best_ms[i].min(sum[i] / f64::from(count[i]) * 1e3);
                }
            }
        }
    }
    println!("precision {precision}, {threads} threads, K = {k}, hidden 400, batch {batch}:");
    for (p, v) in PHASES.iter().zip(best_ms) {
        println!("{:>16}: {v:.3} ms", format!("{p:?}"));
    }
    let delayed = best_ms[..4].iter().sum::<f64>() + best_ms[4] / 2.0;
    println!("  with delay 2: {delayed:.3} ms per update");

    let mut total = f64::MAX;
    for _ in 0..5 {
        let st = Instant::now();
        for _ in 0..100 {
            let b = r.sample(batch, &mut upd);
            agent.update(&b, &noise);
        }
        total = total.min(st.elapsed().as_secs_f64() / 100.0 * 1e3);
    }
    println!(
        "whole update on {threads} threads (sampling included): {total:.3} ms -> {:.1} updates/s",
        1e3 / total
    );

    let rows = batch / threads.max(1);
    let o = (Kind::Float, tch::Device::Cpu);
    let (x, w) = (
        Tensor::rand([rows as i64, 400], o),
        Tensor::rand([400, 400], o),
    );
    let ms = best(&|| {
        let _ = x.mm(&w);
    });
    println!(
        "mm {rows}x400x400 on one thread: {ms:.3} ms, {:.1} GFLOP/s",
        2.0 * rows as f64 * 400.0 * 400.0 / ms / 1e6
    );
    if precision == Precision::Bf16 {
        let (xh, wh) = (vec![0x3f80u16; rows * 400], vec![0x3c00u16; 400 * 400]);
        let c = std::cell::RefCell::new(vec![0.0f32; rows * 400]);
        let prev = uavdc_learner::blas::set_local_threads(1);
        let ms = best(&|| {
            let (x, w) = (Mat::new(&xh[..], 400), Mat::new(&wh[..], 400));
            gemm_bf16(rows, 400, 400, 1.0, x, w, 0.0, &mut c.borrow_mut(), 400);
        });
        uavdc_learner::blas::set_local_threads(prev);
        println!(
            "bf16 gemm {rows}x400x400 on one thread: {ms:.3} ms, {:.1} GFLOP/s",
            2.0 * rows as f64 * 400.0 * 400.0 / ms / 1e6
        );
    }
}
