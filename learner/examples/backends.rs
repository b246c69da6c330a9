//! Updates per second of the two backends on the paper's networks (K = 25, hidden 400, batch
//! 256, policy delay 2), in alternating rounds on the same minibatches, one thread each: the
//! fused backend (`td3::Agent`) and the reference on tch's autograd (`reference::Reference`).
//! `cargo run --release -p uavdc-learner --example backends` (`BACKENDS_K`, `BACKENDS_SECONDS`;
//! `BACKENDS_UAVS=M` for a fleet of M UAVs, `BACKENDS_FLEET=shared` for its shared fleet learner,
//! which then runs on both backends beside the joint one on the fused backend).

use std::time::Instant;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tch::{Kind, Tensor};
use uavdc_learner::config::{BackendKind, FleetLearner, Td3Config, Tricks};
use uavdc_learner::nets::Shape;
use uavdc_learner::replay::{Batch, Replay};
use uavdc_learner::{Backend, Learner};

fn env<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// Updates per second of `l` over about `seconds`, sampling included.
fn rate(
    l: &mut Learner,
    r: &Replay,
    b: &mut Batch,
    noise: &Tensor,
    rng: &mut ChaCha8Rng,
    seconds: f64,
) -> f64 {
    let start = Instant::now();
    let mut n = 0u64;
    while start.elapsed().as_secs_f64() < seconds {
        r.sample_into(b, rng);
        l.update_with_noise(b, noise);
        n += 1;
    }
    n as f64 / start.elapsed().as_secs_f64()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let k: usize = env("BACKENDS_K", 25);
    let seconds: f64 = env("BACKENDS_SECONDS", 2.0);
    let uavs: usize = env("BACKENDS_UAVS", 1);
    let shared = std::env::var("BACKENDS_FLEET").is_ok_and(|v| v == "shared");
    assert!(uavs >= 1, "BACKENDS_UAVS: at least one UAV");
    tch::set_num_threads(1);
    let shape = Shape {
        k,
        uavs,
        altitude: false,
    };
    let cfg = |backend, fleet| Td3Config {
        backend,
        fleet,
        ..Td3Config::default()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let (dim, na) = (shape.obs_dim(), shape.action_dim());
    let mut replay = Replay::with_action_dim(4096, dim, na);
    for i in 0..4096 {
        let o: Vec<f32> = (0..dim).map(|_| rng.random::<f32>()).collect();
        let o2: Vec<f32> = (0..dim).map(|_| rng.random::<f32>()).collect();
        let a: Vec<f32> = (0..na).map(|_| rng.random::<f32>() * 2.0 - 1.0).collect();
        replay.push(&o, a, rng.random::<f32>(), &o2, i % 50 == 0, false);
    }
    let batch = Td3Config::default().batch_size;
    let noise = Tensor::zeros([batch as i64, na as i64], (Kind::Float, tch::Device::Cpu));
    let arms = if shared {
        vec![
            ("fused", BackendKind::Fused, FleetLearner::Joint),
            ("fused, shared", BackendKind::Fused, FleetLearner::Shared),
            (
                "reference, shared",
                BackendKind::Reference,
                FleetLearner::Shared,
            ),
        ]
    } else {
        vec![
            ("fused", BackendKind::Fused, FleetLearner::Joint),
            ("reference", BackendKind::Reference, FleetLearner::Joint),
        ]
    };
    let mut learners: Vec<(&str, Learner)> = arms
        .into_iter()
        .map(|(name, kind, fleet)| {
            let mut l = Learner::new(
                shape,
                &cfg(kind, fleet),
                Tricks::default(),
                &mut ChaCha8Rng::seed_from_u64(1),
            )
            .expect("an f32 learner");
            l.set_threads(1);
            (name, l)
        })
        .collect();
    let mut b = Batch::zeros_for(batch, dim, na);
    // Warm-up, then five alternating rounds.
    for (_, l) in &mut learners {
        rate(l, &replay, &mut b, &noise, &mut rng, 0.5);
    }
    let mut rates = vec![Vec::new(); learners.len()];
    for _ in 0..5 {
        for (i, (_, l)) in learners.iter_mut().enumerate() {
            rates[i].push(rate(l, &replay, &mut b, &noise, &mut rng, seconds));
        }
    }
    println!(
        "backends: K = {k}, M = {uavs}, hidden 400, batch {batch}, one thread, 5 alternating rounds of {seconds} s"
    );
    let fused = median(rates[0].clone());
    for ((name, _), r) in learners.iter().zip(&rates) {
        let m = median(r.clone());
        println!(
            "  {name:<17} {m:7.1} updates/s (rounds {:.1}-{:.1}), {:.2}x the fused backend",
            r.iter().copied().fold(f64::INFINITY, f64::min),
            r.iter().copied().fold(0.0, f64::max),
            m / fused
        );
    }
}
