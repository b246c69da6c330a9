//! Profiler of the TD3 update at K = 25 with the SPEC networks (hidden 400, batch 256).
//!
//! First the phases of one shard's work as each of the update's threads runs it (256 / threads
//! rows, libtorch on one thread; the actor phase every update), the best of several rounds; then
//! the whole update on that many threads; then the raw matmuls for reference.
//! `cargo run --release -p uavdc-trainer --example prof` (`PROF_THREADS`, default 2).
use rand::RngExt;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::time::Instant;
use tch::{Kind, Tensor};
use uavdc_trainer::config::{Td3Config, Tricks};
use uavdc_trainer::replay::Replay;
use uavdc_trainer::shards::Shards;
use uavdc_trainer::td3::Agent;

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

fn main() {
    let threads: usize = std::env::var("PROF_THREADS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(2);
    let (k, batch) = (25, 256usize);
    let rows = batch / threads;
    let cfg = Td3Config::default();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut agent = Agent::new(k, &cfg, Tricks::default(), &mut rng);
    let dim = 2 * k + 3;
    let mut r = Replay::new(4096, dim);
    for _ in 0..4096 {
        let o: Vec<f32> = (0..dim).map(|_| rng.random::<f32>()).collect();
        r.push(&o, [0.1, 0.2], 0.3, &o, false, false);
    }
    tch::set_num_threads(1);
    let one = Shards::new(1);
    let noise = Tensor::zeros([rows as i64, 2], (Kind::Float, tch::Device::Cpu));
    let names = [
        "target",
        "critic fwd+bwd",
        "actor fwd+bwd",
        "critic adam",
        "actor adam",
    ];
    // The optimiser passes are split over the threads: one thread's share, with one gradient
    // per shard to sum.
    let share = |g: &Tensor| g.narrow(0, 0, g.numel() as i64 / threads as i64).copy();
    let (cs, a_s) = (
        share(agent.critic.params.flat()),
        share(agent.actor.params.flat()),
    );
    let (cgs, ags): (Vec<Tensor>, Vec<Tensor>) = (0..threads)
        .map(|_| (cs.rand_like(), a_s.rand_like()))
        .unzip();
    let mut c_opt = uavdc_trainer::adam::Adam::new(&cs, 1e-3);
    let mut a_opt = uavdc_trainer::adam::Adam::new(&a_s, 1e-4);
    let mut best_ms = [f64::MAX; 5];
    let n = 50;
    for round in 0..8 {
        let mut t = [0f64; 5];
        for _ in 0..n {
            let b = r.sample(rows, &mut rng);
            let mut ts = vec![Instant::now()];
            let y = agent.target(&b, &noise);
            ts.push(Instant::now());
            let s = agent.state(&b.obs);
            let (_, cg) = agent.critic.loss_and_gradient(&s, &b.act, &y, batch as i64);
            ts.push(Instant::now());
            let (_, ag) = agent
                .actor
                .loss_and_gradient(&agent.critic, &s, batch as i64);
            ts.push(Instant::now());
            let _ = (cg, ag);
            ts.push(Instant::now());
            c_opt.update(&one, &cs, &cgs, None);
            ts.push(Instant::now());
            a_opt.update(&one, &a_s, &ags, None);
            ts.push(Instant::now());
            for (j, tj) in t.iter_mut().enumerate() {
                let j2 = if j < 3 { j } else { j + 1 };
                *tj += (ts[j2 + 1] - ts[j2]).as_secs_f64();
            }
        }
        if round > 0 {
            for (bj, tj) in best_ms.iter_mut().zip(t) {
                *bj = bj.min(tj / n as f64 * 1e3);
            }
        }
    }
    println!("one shard of {rows} rows, libtorch on one thread:");
    for (nm, v) in names.iter().zip(best_ms) {
        println!("{nm:>16}: {v:.3} ms");
    }
    let delayed = best_ms[0] + best_ms[1] + best_ms[3] + (best_ms[2] + best_ms[4]) / 2.0;
    println!("  with delay 2: {delayed:.3} ms per update and thread");

    agent.set_threads(threads);
    let noise = Tensor::zeros([batch as i64, 2], (Kind::Float, tch::Device::Cpu));
    let mut upd = rng.clone();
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
}
