//! Profiler: per-phase times of one TD3 update at K = 25 with the SPEC networks (the
//! actor part every update), the best of several rounds, and the raw matmuls for reference.
//! `cargo run --release -p uavdc-trainer --example prof`
use rand::RngExt;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::time::Instant;
use tch::{Kind, Tensor};
use uavdc_trainer::config::{Td3Config, Tricks};
use uavdc_trainer::replay::Replay;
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
    tch::set_num_threads(2);
    let k = 25;
    let cfg = Td3Config::default();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut agent = Agent::new(k, &cfg, Tricks::default(), &mut rng);
    let dim = 2 * k + 3;
    let mut r = Replay::new(4096, dim);
    for _ in 0..4096 {
        let o: Vec<f32> = (0..dim).map(|_| rng.random::<f32>()).collect();
        r.push(&o, [0.1, 0.2], 0.3, &o, false, false);
    }
    let noise = Tensor::zeros([256, 2], (Kind::Float, tch::Device::Cpu));
    let names = [
        "sample",
        "target",
        "critic fwd+bwd",
        "critic adam",
        "actor fwd+bwd",
        "actor adam",
        "polyak",
    ];
    let mut best_ms = [f64::MAX; 7];
    let n = 50;
    for round in 0..8 {
        let mut t = [0f64; 7];
        for _ in 0..n {
            let mut ts = vec![Instant::now()];
            let b = r.sample(256, &mut rng);
            ts.push(Instant::now());
            let y = agent.target(&b, &noise);
            ts.push(Instant::now());
            let s = agent.state(&b.obs);
            let (_, g) = agent.critic.loss_and_gradient(&s, &b.act, &y);
            ts.push(Instant::now());
            agent.critic_opt.update(agent.critic.params.flat(), g);
            ts.push(Instant::now());
            let (_, g) = agent.actor.loss_and_gradient(&agent.critic, &s);
            ts.push(Instant::now());
            agent.actor_opt.update(agent.actor.params.flat(), g);
            ts.push(Instant::now());
            agent.polyak(0.005);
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
    for (nm, v) in names.iter().zip(best_ms) {
        println!("{nm:>14}: {v:.3} ms");
    }
    let total: f64 = best_ms.iter().sum();
    let delayed = total - best_ms[4..].iter().sum::<f64>() / 2.0;
    println!(
        "         total: {total:.3} ms (actor every update); with delay 2: {delayed:.3} ms -> {:.1} updates/s",
        1e3 / delayed
    );
    let zero = agent
        .critic_opt
        .v
        .eq(0.0)
        .sum(Kind::Float)
        .double_value(&[]);
    println!(
        "critic Adam v: {:.1}% exact zeros",
        zero / agent.critic_opt.v.numel() as f64 * 100.0
    );
    let o = (Kind::Float, tch::Device::Cpu);
    let (x, w) = (Tensor::rand([256, 400], o), Tensor::rand([400, 400], o));
    let ms = best(&|| {
        let _ = x.mm(&w);
    });
    println!(
        "mm 256x400x400: {ms:.3} ms, {:.1} GFLOP/s",
        2.0 * 256.0 * 400.0 * 400.0 / ms / 1e6
    );
    let (xb, wb) = (
        Tensor::rand([2, 256, 400], o),
        Tensor::rand([2, 400, 400], o),
    );
    let ms = best(&|| {
        let _ = xb.bmm(&wb);
    });
    println!(
        "bmm 2x256x400x400: {ms:.3} ms, {:.1} GFLOP/s",
        4.0 * 256.0 * 400.0 * 400.0 / ms / 1e6
    );
}
