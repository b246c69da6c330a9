//! Tests of the decision process as a whole: step order, service, end conditions, rewards,
//! autoreset and bitwise determinism.

use std::sync::Arc;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::energy::propulsion_power;
use crate::*;

mod fleet;

fn world(cfg: ScenarioConfig) -> Arc<World> {
    Arc::new(World::new(cfg).unwrap())
}

/// An open field with one node in the middle: always LoS, always covered nearby.
fn field(nodes: Vec<Point>) -> ScenarioConfig {
    ScenarioConfig {
        map: Some(ExplicitMap {
            buildings: vec![],
            nodes,
        }),
        ..Default::default()
    }
}

fn random_actions(rng: &mut ChaCha8Rng, n: usize) -> Vec<f32> {
    (0..n)
        .flat_map(|_| [rng.random::<f32>() * 7.0, rng.random::<f32>() * 22.0])
        .collect()
}

#[test]
fn runs_are_bitwise_identical() {
    let cfg = ScenarioConfig {
        num_nodes: Some(30),
        scenario_seed: 5,
        ..Default::default()
    };
    let a = full_trace(cfg.clone(), 600, 22.0);
    assert_eq!(
        a,
        full_trace(cfg.clone(), 600, 22.0),
        "the runs must be bitwise identical"
    );
    let c = full_trace(
        ScenarioConfig {
            scenario_seed: 6,
            ..cfg
        },
        600,
        22.0,
    );
    assert_ne!(a, c, "another scenario seed gives another run");
}

#[test]
fn a_lane_is_independent_of_its_group() {
    // Lane 2 of a 4-lane group equals a single env with the same seed and actions.
    let w = world(ScenarioConfig::default());
    let mut group = VecEnv::new(w.clone(), 4, Autoreset::Disabled);
    let mut single = Env::from_world(w);
    let mut obs = Vec::new();
    group
        .reset(None, &[10, 11, 12, 13], &mut obs, None)
        .unwrap();
    let first = single.reset(12);
    assert_eq!(&obs[2 * 53..3 * 53], &first[..]);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut out = StepBatch::default();
    for _ in 0..50 {
        let a = random_actions(&mut rng, 4);
        if group.step(&a, &mut out, false).is_err() {
            break;
        }
        let r = single.step(&[a[4], a[5]]).unwrap();
        assert_eq!(r.reward.to_bits(), out.rewards[2].to_bits());
        assert_eq!(&out.obs[2 * 53..3 * 53], &single.obs()[..]);
    }
}

#[test]
fn leaving_the_area_cancels_the_move_and_costs_the_penalty() {
    let w = world(field(vec![Point { x: 900.0, y: 900.0 }]));
    let mut lane = Lane::new(&w);
    lane.reset(&w, 1);
    let (x, y) = lane.position();
    // Head straight out of the area through the nearest wall, far enough to leave it.
    let (theta, dist) = [
        (std::f32::consts::PI, x),
        (0.0, 1000.0 - x),
        (1.5 * std::f32::consts::PI, y),
        (0.5 * std::f32::consts::PI, 1000.0 - y),
    ]
    .into_iter()
    .min_by(|a, b| a.1.total_cmp(&b.1))
    .unwrap();
    // Walk to within one move of the wall, then try to cross it.
    let mut steps = (dist / 50.0).floor() as u32;
    while steps > 0 {
        lane.step(&w, &[theta, 20.0]);
        steps -= 1;
    }
    let before = lane.position();
    let zeta_before = lane.info().pheromone;
    lane.step(&w, &[theta, 20.0]);
    let info = lane.info();
    assert!(info.boundary_violation);
    assert_eq!(lane.position(), before);
    // No node can be newly served 900 m away, so ζ loses κ_dis + P_ob = 1 + 1/K = 2.
    assert!(
        (info.pheromone - (zeta_before - 2.0)).abs() < 1e-12,
        "{}",
        info.pheromone
    );
    // A cancelled move is flown at v = 0: the step costs P(0)·δ_ft.
    let p0 = propulsion_power(&w.cfg.propulsion, 0.0);
    assert!((info.step_energy - p0 * 2.5).abs() < 1e-9);
    assert_eq!(lane.metrics(&w).boundary_violations, 1);
}

#[test]
fn service_is_capped_at_k_up_largest_snr_first_and_hover_follows_the_slowest() {
    // Ten nodes in a 40 m field: every node is covered from everywhere (LoS, ≤ 100 m slant).
    let nodes: Vec<Point> = (0..10)
        .map(|i| Point {
            x: 5.0 + 3.0 * i as f64,
            y: 35.0 - 2.5 * i as f64,
        })
        .collect();
    let mut cfg = field(nodes);
    cfg.area_side = 40.0;
    let w = world(cfg);
    let mut env = Env::from_world(w.clone());
    env.reset(3);
    assert!(!env.step(&[0.0, 0.0]).unwrap().terminated);
    let first = env.lane().info();
    assert_eq!(
        first.served_now.len(),
        6,
        "K_up = 6 caps the first service step"
    );
    // The six served have the six largest SNRs.
    let mut snrs: Vec<f32> = first.snr_db.clone();
    snrs.sort_by(|a, b| b.total_cmp(a));
    let served_min = first
        .served_now
        .iter()
        .map(|&k| first.snr_db[k as usize])
        .fold(f32::INFINITY, f32::min);
    assert_eq!(served_min, snrs[5], "{served_min} vs {snrs:?}");
    // Hover time = the slowest served node's D_file / R.
    let slowest = first
        .served_now
        .iter()
        .map(|&k| {
            let snr = 10f64.powf(f64::from(first.snr_db[k as usize]) / 10.0);
            10e6 / (10e6 * (1.0 + snr).log2() + 1e-9)
        })
        .fold(0.0, f64::max);
    assert!(
        (first.hover_time - slowest).abs() / slowest < 1e-5,
        "{} vs {slowest}",
        first.hover_time
    );
    assert!((first.step_time - (2.5 + first.hover_time)).abs() < 1e-12);
    // Energy: hovering in place for δ_ft + δ_ht costs P(0) throughout.
    let p0 = propulsion_power(&w.cfg.propulsion, 0.0);
    assert!((first.step_energy - p0 * first.step_time).abs() < 1e-9);
    // ζ = 6·κ_cov − κ_dis.
    assert_eq!(first.pheromone, 59.0);
    let r = env.step(&[0.0, 0.0]).unwrap();
    assert!(r.terminated);
    assert_eq!(env.lane().info().served_now.len(), 4);
    let m = env.lane().metrics(&w);
    assert!(m.completed);
    assert_eq!(m.steps, 2);
    assert_eq!(m.los_service_ratio, 1.0, "an open field serves only in LoS");
}

#[test]
fn completion_terminates_with_the_remaining_steps_as_bonus() {
    let w = world(field(vec![Point { x: 500.0, y: 500.0 }]));
    let mut env = Env::from_world(w.clone());
    env.reset(0);
    let mut last = None;
    for _ in 0..200 {
        let (x, y) = env.lane().position();
        let theta = (500.0 - y)
            .atan2(500.0 - x)
            .rem_euclid(std::f64::consts::TAU) as f32;
        let r = env.step(&[theta, 20.0]).unwrap();
        if r.terminated {
            last = Some(r);
            break;
        }
        assert!(!r.truncated);
    }
    let r = last.expect("the single node is reached");
    let n = env.lane().steps();
    let zeta = env.lane().info().pheromone;
    let dense = 2.0 / (1.0 + (-zeta / 10.0).exp()) - 1.0;
    assert_eq!(r.reward, dense + f64::from(200 - n));
    assert!(matches!(
        env.step(&[0.0, 1.0]),
        Err(SimError::FailedPrecondition(_))
    ));
}

#[test]
fn sparse_reward_is_zero_until_completion() {
    let mut cfg = field(vec![Point { x: 500.0, y: 500.0 }]);
    cfg.reward_shaping = false;
    let mut env = Env::new(cfg).unwrap();
    env.reset(0);
    for _ in 0..200 {
        let (x, y) = env.lane().position();
        let theta = (500.0 - y)
            .atan2(500.0 - x)
            .rem_euclid(std::f64::consts::TAU) as f32;
        let r = env.step(&[theta, 20.0]).unwrap();
        if r.terminated {
            assert_eq!(r.reward, f64::from(200 - env.lane().steps()));
            return;
        }
        assert_eq!(r.reward, 0.0);
    }
    panic!("never completed");
}

#[test]
fn truncation_at_n_max_is_not_termination() {
    let cfg = ScenarioConfig {
        max_steps: 7,
        ..Default::default()
    };
    let mut env = Env::new(cfg).unwrap();
    env.reset(4);
    for n in 1..=7 {
        let r = env.step(&[0.0, 0.0]).unwrap();
        assert!(!r.terminated);
        assert_eq!(r.truncated, n == 7);
    }
    let m = env.lane().metrics(env.world());
    assert!(!m.completed);
    assert_eq!(m.steps, 7);
    assert_eq!(m.path_length, 0.0);
}

#[test]
fn actions_are_wrapped_and_clipped() {
    let w = world(field(vec![Point { x: 1.0, y: 1.0 }]));
    let mut a = Lane::new(&w);
    let mut b = Lane::new(&w);
    a.reset(&w, 9);
    b.reset(&w, 9);
    a.step(&w, &[0.5 + std::f32::consts::TAU, 100.0]);
    b.step(&w, &[0.5, 20.0]);
    let (pa, pb) = (a.position(), b.position());
    assert!(
        (pa.0 - pb.0).abs() < 1e-4 && (pa.1 - pb.1).abs() < 1e-4,
        "{pa:?} {pb:?}"
    );
    let mut c = Lane::new(&w);
    c.reset(&w, 9);
    let start = c.position();
    c.step(&w, &[1.0, -5.0]);
    assert_eq!(c.position(), start);
}

#[test]
fn bad_steps_change_nothing() {
    let w = world(ScenarioConfig::default());
    let mut env = VecEnv::new(w, 2, Autoreset::SameStep);
    let mut out = StepBatch::default();
    let fresh = env
        .step(&[0.0, 1.0, 0.0, 1.0], &mut out, false)
        .unwrap_err();
    assert!(
        matches!(fresh, SimError::FailedPrecondition(ref m) if m.contains("lane 0")),
        "{fresh}"
    );
    let mut obs = Vec::new();
    env.reset(None, &[1, 2], &mut obs, None).unwrap();
    let snapshot = format!("{:?}", env.lanes());
    for bad in [
        vec![0.0, 1.0],
        vec![0.0, 1.0, f32::NAN, 1.0],
        vec![0.0, f32::INFINITY, 0.0, 1.0],
    ] {
        let e = env.step(&bad, &mut out, false).unwrap_err();
        assert!(matches!(e, SimError::InvalidArgument { .. }), "{e}");
        assert_eq!(format!("{:?}", env.lanes()), snapshot);
    }
    let e = env
        .step(&[0.0, 1.0, f32::NAN, 1.0], &mut out, false)
        .unwrap_err();
    assert_eq!(
        e.to_string(),
        "actions[2]: theta of lane 1 must be finite, got NaN"
    );
    for (lanes, seeds, field) in [
        (Some(&[0u32, 0][..]), &[1u64, 2][..], "lanes[1]"),
        (Some(&[5u32][..]), &[1u64][..], "lanes[0]"),
        (None, &[1u64][..], "seeds"),
    ] {
        let e = env.reset(lanes, seeds, &mut obs, None).unwrap_err();
        assert!(
            matches!(&e, SimError::InvalidArgument { field: f, .. } if f == field),
            "{e}"
        );
        assert_eq!(format!("{:?}", env.lanes()), snapshot);
    }
}

#[test]
fn autoreset_returns_the_final_observation_and_restarts_with_the_next_seed() {
    let cfg = ScenarioConfig {
        max_steps: 3,
        ..Default::default()
    };
    let w = world(cfg);
    let mut env = VecEnv::new(w.clone(), 2, Autoreset::SameStep);
    let mut obs = Vec::new();
    env.reset(None, &[7, 8], &mut obs, None).unwrap();
    let mut out = StepBatch::default();
    for _ in 0..2 {
        env.step(&[0.0, 0.0, 0.0, 0.0], &mut out, false).unwrap();
        assert!(out.finished.is_empty());
    }
    env.step(&[0.0, 0.0, 0.0, 0.0], &mut out, true).unwrap();
    assert_eq!(out.truncated, [true, true]);
    assert_eq!(out.finished.len(), 2);
    let f = &out.finished[1];
    assert_eq!((f.lane, f.seed, f.next_seed), (1, 8, next_episode_seed(8)));
    assert_eq!(f.metrics.steps, 3);
    assert_eq!(f.final_info.as_ref().unwrap().steps, 3);
    // The returned obs is the new episode's first observation, the same as a reset would give.
    let mut fresh = Env::from_world(w);
    assert_eq!(&out.obs[53..106], &fresh.reset(next_episode_seed(8))[..]);
    assert_eq!(out.infos[1].steps, 0);
    assert_eq!(env.lanes()[1].steps(), 0);
    // The final observation still shows the end state: steps taken with v = 0 keep the start.
    assert_ne!(f.final_obs, out.obs[53..106].to_vec());
}

#[test]
fn disabled_autoreset_keeps_the_lane_done() {
    let cfg = ScenarioConfig {
        max_steps: 1,
        ..Default::default()
    };
    let mut env = VecEnv::new(world(cfg), 1, Autoreset::Disabled);
    let mut obs = Vec::new();
    env.reset(None, &[7], &mut obs, None).unwrap();
    let mut out = StepBatch::default();
    env.step(&[0.0, 5.0], &mut out, false).unwrap();
    assert_eq!(out.finished[0].next_seed, 7);
    assert_eq!(out.finished[0].final_obs, out.obs);
    assert!(matches!(
        env.step(&[0.0, 5.0], &mut out, false),
        Err(SimError::FailedPrecondition(_))
    ));
    env.reset(Some(&[0]), &[9], &mut obs, None).unwrap();
    env.step(&[0.0, 5.0], &mut out, false).unwrap();
}

#[test]
fn observation_layout_matches_the_spec() {
    let w = world(ScenarioConfig::default());
    let layout = w.observation_layout();
    assert_eq!(layout.len(), 53);
    assert_eq!(layout[0].0, "b_1");
    assert_eq!(layout[25].0, "c_1");
    assert_eq!(layout[50].0, "x/D");
    assert_eq!(layout[52].0, "zeta/(K*kappa_cov)");
    let mut env = Env::from_world(w.clone());
    let obs = env.reset(3);
    let (x, y) = env.lane().position();
    assert_eq!(obs[50], (x / 1000.0) as f32);
    assert_eq!(obs[51], (y / 1000.0) as f32);
    assert_eq!(obs[52], 0.0);
    assert!(obs[25..50].iter().all(|&c| c == 0.0));
    let (lo, hi) = (layout[52].1, layout[52].2);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    for _ in 0..200 {
        if env
            .step(&[rng.random::<f32>() * 7.0, 20.0])
            .map(|r| r.terminated || r.truncated)
            .unwrap_or(true)
        {
            break;
        }
        let z = env.obs()[52];
        assert!(z >= lo && z <= hi, "{z} not in [{lo}, {hi}]");
    }
}

#[test]
fn nlos_links_practically_never_close() {
    // Every covered node in a long random run on the default city is in LoS.
    let w = world(ScenarioConfig::default());
    let mut env = VecEnv::new(w, 16, Autoreset::SameStep);
    let mut obs = Vec::new();
    env.reset(None, &(0..16).collect::<Vec<u64>>(), &mut obs, None)
        .unwrap();
    let mut out = StepBatch::default();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let (mut covered, mut nlos_cover) = (0, 0);
    for _ in 0..300 {
        env.step(&random_actions(&mut rng, 16), &mut out, true)
            .unwrap();
        for info in &out.infos {
            for (s, &l) in info.snr_db.iter().zip(&info.los) {
                if *s >= 0.0 {
                    covered += 1;
                    nlos_cover += usize::from(!l);
                }
            }
        }
    }
    assert!(covered > 1000, "{covered}");
    assert_eq!(nlos_cover, 0);
}

#[test]
fn stepping_a_subset_leaves_the_other_lanes_untouched() {
    let w = world(ScenarioConfig::default());
    let mut all = VecEnv::new(w.clone(), 3, Autoreset::SameStep);
    let mut some = VecEnv::new(w, 3, Autoreset::SameStep);
    let mut obs = Vec::new();
    all.reset(None, &[1, 2, 3], &mut obs, None).unwrap();
    some.reset(None, &[1, 2, 3], &mut obs, None).unwrap();
    let mut a = StepBatch::default();
    let mut b = StepBatch::default();
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    for _ in 0..30 {
        let act = random_actions(&mut rng, 3);
        all.step(&act, &mut a, false).unwrap();
        // Lane 2 then lane 0, in two calls; lane 1 once.
        some.step_lanes(
            Some(&[2, 0]),
            &[act[4], act[5], act[0], act[1]],
            &mut b,
            false,
        )
        .unwrap();
        assert_eq!(&b.obs[..53], &a.obs[2 * 53..]);
        assert_eq!(&b.obs[53..], &a.obs[..53]);
        assert_eq!(b.rewards, [a.rewards[2], a.rewards[0]]);
        some.step_lanes(Some(&[1]), &act[2..4], &mut b, false)
            .unwrap();
        assert_eq!(&b.obs[..], &a.obs[53..106]);
    }
    let steps: Vec<u32> = some.lanes().iter().map(Lane::steps).collect();
    assert_eq!(
        steps,
        all.lanes().iter().map(Lane::steps).collect::<Vec<_>>()
    );
    let e = some
        .step_lanes(Some(&[0, 3]), &[0.0; 4], &mut b, false)
        .unwrap_err();
    assert!(
        matches!(&e, SimError::InvalidArgument { field, .. } if field == "lanes[1]"),
        "{e}"
    );
    let e = some
        .step_lanes(Some(&[1]), &[0.0; 4], &mut b, false)
        .unwrap_err();
    assert!(e.to_string().contains("per stepped lane"), "{e}");
}

#[test]
fn memory_estimates_equal_what_worlds_and_lanes_hold() {
    let b = |x0: f64, y0: f64, x1: f64, y1: f64, height: f64| Building {
        x0,
        y0,
        x1,
        y1,
        height,
    };
    let explicit = ScenarioConfig {
        map: Some(ExplicitMap {
            buildings: vec![
                b(100.0, 100.0, 400.0, 180.0, 30.0), // spans several cells
                b(-50.0, -50.0, -10.0, -10.0, 20.0), // outside the area: not indexed
                b(600.0, 600.0, 620.0, 620.0, 0.0),  // flat: not indexed
                b(900.0, 0.0, 1000.0, 1000.0, 60.0), // the whole height of the area
            ],
            nodes: vec![Point { x: 50.0, y: 50.0 }, Point { x: 500.0, y: 500.0 }],
        }),
        ..Default::default()
    };
    let cases = [
        ScenarioConfig::default(),
        ScenarioConfig {
            area_side: 5000.0,
            num_nodes: Some(300),
            buildings_per_km2: 500.0,
            built_up_ratio: 0.6,
            ..Default::default()
        },
        // No buildings, but a fine grid: the offsets alone are 4 MiB.
        ScenarioConfig {
            area_side: 1000.0,
            built_up_ratio: 0.0,
            buildings_per_km2: 1e6,
            ..Default::default()
        },
        explicit,
        field(vec![Point { x: 1.0, y: 2.0 }]),
        ScenarioConfig {
            num_uavs: 3,
            altitude_control: true,
            min_separation: Some(30.0),
            num_nodes: Some(40),
            ..Default::default()
        },
    ];
    for cfg in cases {
        let w = World::new(cfg.clone()).unwrap();
        assert_eq!(World::estimated_bytes(&cfg), w.heap_bytes(), "{cfg:?}");
        let mut env = VecEnv::new(Arc::new(w), 3, Autoreset::SameStep);
        let (k, m) = (env.world().num_nodes(), env.world().num_uavs());
        let per = env.world().action_dim();
        let lane_bytes =
            |env: &VecEnv| env.lanes().iter().map(Lane::heap_bytes).collect::<Vec<_>>();
        assert_eq!(lane_bytes(&env), vec![Lane::estimated_bytes(k, m); 3]);
        let mut obs = Vec::new();
        env.reset(None, &[1, 2, 3], &mut obs, None).unwrap();
        let mut out = StepBatch::default();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for _ in 0..50 {
            let a = fleet::random_fleet_actions(&mut rng, env.world(), 3);
            assert_eq!(a.len(), 3 * per);
            env.step(&a, &mut out, true).unwrap();
        }
        assert_eq!(lane_bytes(&env), vec![Lane::estimated_bytes(k, m); 3]);
    }
    // The estimate is computed, not a constant: it grows with the map and with K.
    let big = ScenarioConfig {
        area_side: 4000.0,
        num_nodes: Some(1000),
        ..Default::default()
    };
    assert!(World::estimated_bytes(&big) > 16 * World::estimated_bytes(&ScenarioConfig::default()));
    assert!(Lane::estimated_bytes(1000, 1) > 10 * Lane::estimated_bytes(25, 1));
    assert!(Lane::estimated_bytes(100, 4) > 2 * Lane::estimated_bytes(100, 1));
}

/// FNV-1a over 64-bit words.
fn fnv(words: impl IntoIterator<Item = u64>) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for w in words {
        for b in w.to_le_bytes() {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    }
    h
}

/// The bits of every field a step info had in the single-UAV simulator.
fn info_bits(bits: &mut Vec<u64>, i: &StepInfo) {
    bits.extend(
        [
            i.x,
            i.y,
            i.pheromone,
            i.hover_time,
            i.step_time,
            i.step_energy,
            i.elapsed_time,
            i.energy,
        ]
        .map(f64::to_bits),
    );
    bits.extend(i.snr_db.iter().map(|v| u64::from(v.to_bits())));
    bits.extend(i.los.iter().map(|&v| u64::from(v)));
    bits.extend(i.served_now.iter().map(|&v| u64::from(v)));
    bits.extend([
        u64::from(i.boundary_violation),
        u64::from(i.steps),
        u64::from(i.served_total),
    ]);
}

/// A digest of every output bit of `steps` batched steps with infos on 6 lanes: observations,
/// rewards, flags, episode ends (final observation, metrics, seeds, final info) and infos.
/// Speeds are drawn in `[-1, speed - 1)` and headings in `[-0.5, 6.5)`, so clipping and wrapping
/// are exercised.
fn full_trace(cfg: ScenarioConfig, steps: usize, speed: f32) -> u64 {
    let lanes = 6;
    let mut env = VecEnv::new(world(cfg), lanes, Autoreset::SameStep);
    let mut obs = Vec::new();
    let seeds: Vec<u64> = (0..lanes as u64).map(|s| s * 7919 + 11).collect();
    let mut infos = Vec::new();
    env.reset(None, &seeds, &mut obs, Some(&mut infos)).unwrap();
    let mut bits: Vec<u64> = obs.iter().map(|v| u64::from(v.to_bits())).collect();
    for i in &infos {
        info_bits(&mut bits, i);
    }
    let mut rng = ChaCha8Rng::seed_from_u64(2024);
    let mut out = StepBatch::default();
    for _ in 0..steps {
        let a: Vec<f32> = (0..lanes)
            .flat_map(|_| {
                [
                    rng.random::<f32>() * 7.0 - 0.5,
                    rng.random::<f32>() * speed - 1.0,
                ]
            })
            .collect();
        env.step(&a, &mut out, true).unwrap();
        bits.extend(out.obs.iter().map(|v| u64::from(v.to_bits())));
        bits.extend(out.rewards.iter().map(|v| v.to_bits()));
        bits.extend(out.terminated.iter().map(|&v| u64::from(v)));
        bits.extend(out.truncated.iter().map(|&v| u64::from(v)));
        for f in &out.finished {
            let m = f.metrics;
            bits.extend(f.final_obs.iter().map(|v| u64::from(v.to_bits())));
            bits.extend([
                m.completion_time.to_bits(),
                m.flight_energy.to_bits(),
                m.path_length.to_bits(),
                m.episode_return.to_bits(),
                m.los_service_ratio.to_bits(),
                u64::from(m.completed),
                u64::from(m.steps),
                u64::from(m.boundary_violations),
                u64::from(m.served),
                u64::from(f.lane),
                f.seed,
                f.next_seed,
            ]);
            info_bits(&mut bits, f.final_info.as_ref().unwrap());
        }
        for i in &out.infos {
            info_bits(&mut bits, i);
        }
    }
    fnv(bits)
}

/// The paper's model (one UAV at a fixed altitude) computes exactly what the simulator computed
/// before the fleet and 3D flight were added: the digests below were produced by this same trace
/// on the single-UAV simulator (commit cfb7c4d), on four scenarios that between them serve, cap
/// service at K_up, truncate, complete, leave the area and use both reward forms. A change that
/// alters them is a change of the simulator: raise `crate::REVISION` with it.
#[test]
fn the_paper_model_is_bit_identical_to_the_single_uav_simulator() {
    let cases = [
        (ScenarioConfig::default(), 24.0, 0x0708_6361_8de0_6583_u64),
        (
            ScenarioConfig {
                num_nodes: Some(40),
                scenario_seed: 3,
                ..Default::default()
            },
            24.0,
            0x957a_9db1_37ec_7354,
        ),
        (
            ScenarioConfig {
                num_nodes: Some(10),
                max_served_per_step: 2,
                reward_shaping: false,
                max_steps: 60,
                ..Default::default()
            },
            12.0,
            0xb66c_eb9d_73c5_7cee,
        ),
        (
            ScenarioConfig {
                altitude: 60.0,
                eta_nlos: 30.0,
                area_side: 600.0,
                ..Default::default()
            },
            30.0,
            0x8b07_7c34_8ccf_99a9,
        ),
    ];
    for (cfg, speed, want) in cases {
        let got = full_trace(cfg.clone(), 700, speed);
        assert_eq!(got, want, "digest {got:#018x} for {cfg:?}");
    }
}
