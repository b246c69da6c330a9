//! In-process step cost of the simulation core (no gRPC), per-step info off.
//!
//! - `step/k`: one lane on the default 1 km city for K = 10…200.
//! - `step/side`: K = 25 on cities of 1…5 km side at the same building density.
//! - `step/fleet`: K = 25 with M = 1, 2, 4 UAVs per lane, at a fixed altitude and with altitude
//!   control (`M1` is the paper's model: compare it with `step/k/25` of an earlier build).
//! - `vec_step/64`: a 64-lane group at K = 25, per environment step.
//!
//! Run: `cargo bench -p uavdc-sim --bench step`.

use std::sync::Arc;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use uavdc_sim::{Autoreset, Lane, ScenarioConfig, StepBatch, VecEnv, World};

/// Pre-drawn random one-lane actions for `world` (every UAV, altitudes within the range).
fn lane_actions(world: &World, n: usize) -> Vec<Vec<f32>> {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let (lo, hi) = world.altitude_range();
    (0..n)
        .map(|_| {
            (0..world.num_uavs())
                .flat_map(|_| {
                    let mut a = vec![
                        rng.random::<f32>() * std::f32::consts::TAU,
                        rng.random::<f32>() * 20.0,
                    ];
                    if world.cfg.altitude_control {
                        a.push((lo + rng.random::<f64>() * (hi - lo)) as f32);
                    }
                    a
                })
                .collect()
        })
        .collect()
}

/// Pre-drawn random actions so the benchmark measures the step, not the action generator.
fn actions(n: usize) -> Vec<(f32, f32)> {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    (0..n)
        .map(|_| {
            (
                rng.random::<f32>() * std::f32::consts::TAU,
                rng.random::<f32>() * 20.0,
            )
        })
        .collect()
}

fn bench_lane(c: &mut Criterion, group: &str, id: BenchmarkId, cfg: ScenarioConfig) {
    let world = World::new(cfg).expect("valid scenario");
    let acts = lane_actions(&world, 4096);
    let mut lane = Lane::new(&world);
    lane.reset(&world, 0);
    let mut g = c.benchmark_group(group);
    g.throughput(Throughput::Elements(1));
    let mut i = 0usize;
    let mut seed = 0u64;
    g.bench_function(id, |b| {
        b.iter(|| {
            let a = &acts[i & 4095];
            i += 1;
            let r = lane.step(&world, a);
            if r.terminated || r.truncated {
                seed += 1;
                lane.reset(&world, seed);
            }
            r.reward
        })
    });
    g.finish();
}

fn by_k(c: &mut Criterion) {
    for k in [10u32, 25, 40, 100, 200] {
        let cfg = ScenarioConfig {
            num_nodes: Some(k),
            ..Default::default()
        };
        bench_lane(c, "step/k", BenchmarkId::from_parameter(k), cfg);
    }
}

fn by_side(c: &mut Criterion) {
    for side in [1000.0f64, 2000.0, 3000.0, 4000.0, 5000.0] {
        let cfg = ScenarioConfig {
            area_side: side,
            ..Default::default()
        };
        let buildings = cfg.building_count();
        bench_lane(
            c,
            "step/side",
            BenchmarkId::new(
                format!("{}m", side as u32),
                format!("{buildings}_buildings"),
            ),
            cfg,
        );
    }
}

fn by_fleet(c: &mut Criterion) {
    for altitude_control in [false, true] {
        for m in [1u32, 2, 4] {
            let cfg = ScenarioConfig {
                num_uavs: m,
                altitude_control,
                ..Default::default()
            };
            let id = format!("M{m}{}", if altitude_control { "-3d" } else { "" });
            bench_lane(c, "step/fleet", BenchmarkId::from_parameter(id), cfg);
        }
    }
}

fn vec_step(c: &mut Criterion) {
    let lanes = 64;
    let world = Arc::new(World::new(ScenarioConfig::default()).expect("valid scenario"));
    let mut env = VecEnv::new(world, lanes, Autoreset::SameStep);
    let mut obs = Vec::new();
    env.reset(None, &(0..lanes as u64).collect::<Vec<_>>(), &mut obs, None)
        .expect("reset");
    let acts: Vec<f32> = actions(lanes * 64)
        .into_iter()
        .flat_map(|(t, v)| [t, v])
        .collect();
    let mut out = StepBatch::default();
    let mut g = c.benchmark_group("vec_step");
    g.throughput(Throughput::Elements(lanes as u64));
    let mut i = 0usize;
    g.bench_function(BenchmarkId::from_parameter(lanes), |b| {
        b.iter(|| {
            let off = (i % 64) * lanes * 2;
            i += 1;
            env.step(&acts[off..off + lanes * 2], &mut out, false)
                .expect("step");
            out.rewards[0]
        })
    });
    g.finish();
}

criterion_group!(benches, by_k, by_side, by_fleet, vec_step);
criterion_main!(benches);
