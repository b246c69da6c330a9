//! Profiler of the TD3 update at K = 25 with the paper's networks (hidden 400, batch 256).
//!
//! First the phases of one shard's work as each of the update's threads runs it (256 / threads
//! rows, one BLAS thread; the actor phase every update), the best of several rounds; then
//! the whole update on that many threads; then the raw matmuls for reference.
//! `cargo run --release -p uavdc-learner --example prof` (`PROF_THREADS`, default 2;
//! `PROF_PRECISION`, `f32` or `bf16`, default `f32`).
use rand::RngExt;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::time::Instant;
use tch::{Kind, Tensor};
use uavdc_learner::blas::{Mat, gemm_bf16};
use uavdc_learner::config::{Precision, Td3Config, Tricks};
use uavdc_learner::kernels::{Halves, adam_step, with_memory};
use uavdc_learner::passes::{self, CriticSlices, Dims, Flat, TargetRule, Workspace};
use uavdc_learner::replay::Replay;
use uavdc_learner::shards::Shards;
use uavdc_learner::td3::Agent;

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

// The profiler lends tensors to the passes as the agent does (`kernels::with_memory`).
#[allow(unsafe_code)]
fn main() {
    let threads: usize = std::env::var("PROF_THREADS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(2);
    let (k, batch) = (25, 256usize);
    let rows = batch / threads;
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
        "target actions",
        "target critics",
        "critic fwd+bwd+adam",
        "actor fwd+bwd",
        "actor adam",
    ];
    // Thread 0's work: its rows of the batch-split phases, and its critics (both on one thread)
    // on the whole minibatch.
    let critics: Vec<usize> = (0..2).filter(|c| c % threads == 0).collect();
    let numel = |t: &Tensor| t.numel() as i64;
    let a_share = agent
        .actor
        .params
        .flat()
        .narrow(0, 0, numel(agent.actor.params.flat()) / threads as i64)
        .copy();
    let ags: Vec<Tensor> = (0..threads).map(|_| a_share.rand_like()).collect();
    let mut a_opt = uavdc_learner::adam::Adam::new(&a_share, 1e-4);
    let d = Dims::new(&agent.layout, &cfg.hidden.widths(), dim);
    let rule = TargetRule {
        gamma: cfg.gamma as f32,
        noise_clip: cfg.target_noise_clip as f32,
        done_or_terminated: true,
    };
    let (critic_grad, actor_grad) = (
        agent.critic.params.flat().zeros_like(),
        agent.actor.params.flat().zeros_like(),
    );
    let mut ws = Workspace::default();
    let mut best_ms = [f64::MAX; 5];
    let n = 50;
    for round in 0..8 {
        let mut t = [0f64; 5];
        for _ in 0..n {
            let b = r.sample(batch, &mut rng);
            let reads = [
                agent.actor_target.params.flat(),
                agent.critic_target.params.flat(),
                agent.actor.params.flat(),
                &b.obs,
                &b.act,
                &b.next_obs,
                &noise,
            ];
            let step = agent.critic_opt.next_step();
            let (ta_h, tc_h) = (
                agent.actor_target.params.half(),
                agent.critic_target.params.half(),
            );
            let (critic, critic_h) = agent.critic.params.flat_and_half();
            let writes = [
                critic,
                &agent.critic_opt.m,
                &agent.critic_opt.v,
                &critic_grad,
                &actor_grad,
            ];
            let mut ts = vec![Instant::now()];
            // SAFETY: the profiled agent's and buffers' tensors, used by nothing else meanwhile.
            unsafe {
                with_memory(&reads, &writes, |r, w| {
                    let mut w = w.into_iter();
                    let mut a2 = vec![0.0f32; 2 * batch];
                    let shard = (&r[5][..rows * dim], &r[6][..2 * rows]);
                    let ta = Flat { f: r[0], h: ta_h };
                    passes::target_actions(&d, rule, ta, shard, &mut ws, &mut a2[..2 * rows]);
                    ts.push(Instant::now());
                    let mut q = vec![0.0f32; batch];
                    let targets = passes::critic_nets(&d, Flat { f: r[1], h: tc_h });
                    for &c in &critics {
                        passes::target_q(&d, &targets[c], (r[5], &a2), &mut ws, &mut q);
                    }
                    ts.push(Instant::now());
                    let mut next = || passes::critic_layers(&d, w.next().expect("writes"));
                    let (ps, ms, vs, gs) = (next(), next(), next(), next());
                    let hs = passes::critic_halves(&d, critic_h);
                    let each = ps.into_iter().zip(ms).zip(vs).zip(gs).zip(hs).enumerate();
                    for (c, ((((p, m), v), g), h)) in each {
                        if critics.contains(&c) {
                            let mut state: Vec<_> = m.parts().into_iter().zip(v.parts()).collect();
                            let mut adam =
                                |i: usize, p: &mut [f32], g: &[f32], h: Option<&mut [u16]>| {
                                    let (m, v) = &mut state[i];
                                    let halves = Halves {
                                        params: h,
                                        target: None,
                                    };
                                    adam_step(step, (p, m, v), &[g], None, halves);
                                };
                            let input = (r[3], r[4], &q[..]);
                            passes::critic_loss_and_gradient(
                                &d,
                                CriticSlices { p, h, g },
                                input,
                                batch,
                                &mut ws,
                                &mut adam,
                            );
                        }
                    }
                    ts.push(Instant::now());
                })
            };
            // The actor reads Q1, which the critic phase wrote: a scope of its own.
            let reads = [
                agent.actor.params.flat(),
                agent.critic.params.flat(),
                &b.obs,
            ];
            let (ah, ch) = (agent.actor.params.half(), agent.critic.params.half());
            // SAFETY: the profiled agent's and buffers' tensors, used by nothing else meanwhile.
            unsafe {
                with_memory(&reads, &[&actor_grad], |r, mut g| {
                    let obs = &r[2][..rows * dim];
                    let nets = (Flat { f: r[0], h: ah }, Flat { f: r[1], h: ch });
                    passes::actor_loss_and_gradient(&d, nets, obs, batch, &mut *g[0], &mut ws);
                })
            };
            ts.push(Instant::now());
            // SAFETY: the profiler's own tensors.
            unsafe { a_opt.update(&one, &a_share, &ags, None, Default::default()) };
            ts.push(Instant::now());
            for (j, tj) in t.iter_mut().enumerate() {
                *tj += (ts[j + 1] - ts[j]).as_secs_f64();
            }
        }
        if round > 0 {
            for (bj, tj) in best_ms.iter_mut().zip(t) {
                *bj = bj.min(tj / n as f64 * 1e3);
            }
        }
    }
    println!("precision {precision}");
    println!(
        "thread 0 of {threads}: {rows} rows, critics {critics:?} on all {batch}, one BLAS thread:"
    );
    for (nm, v) in names.iter().zip(best_ms) {
        println!("{nm:>16}: {v:.3} ms");
    }
    let delayed = best_ms[..3].iter().sum::<f64>() + (best_ms[3] + best_ms[4]) / 2.0;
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
