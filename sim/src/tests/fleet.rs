//! The fleet and 3D-flight extensions (MODEL §8): the paper's model as the special case, service
//! assignment, separation, climbing energy and LoS at each UAV's own altitude.

use std::collections::HashSet;
use std::sync::Arc;

use proptest::prelude::*;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{field, full_trace, world};
use crate::energy::propulsion_power;
use crate::*;

/// One random action per lane for `w`: headings in [0, 7), speeds in [0, 22) and altitudes
/// uniform in `[h_min, h_max]`.
pub(super) fn random_fleet_actions(rng: &mut ChaCha8Rng, w: &World, lanes: usize) -> Vec<f32> {
    let (lo, hi) = w.altitude_range();
    let alt = w.cfg.altitude_control;
    (0..lanes * w.num_uavs())
        .flat_map(|_| {
            let mut a = vec![rng.random::<f32>() * 7.0, rng.random::<f32>() * 22.0];
            if alt {
                a.push((lo + rng.random::<f64>() * (hi - lo)) as f32);
            }
            a
        })
        .collect()
}

fn fleet(m: u32, altitude_control: bool) -> ScenarioConfig {
    ScenarioConfig {
        num_uavs: m,
        altitude_control,
        ..Default::default()
    }
}

/// A running lane of `cfg` with UAV `u` placed at `at[u]`.
fn placed(cfg: ScenarioConfig, at: &[(f64, f64, f64)]) -> (Arc<World>, Lane) {
    let w = world(cfg);
    let mut lane = Lane::new(&w);
    lane.reset(&w, 1);
    for (u, &p) in at.iter().enumerate() {
        lane.place(&w, u, p);
    }
    (w, lane)
}

#[test]
fn one_uav_at_a_fixed_altitude_is_the_paper_model_whatever_the_fleet_settings() {
    // The separation has nothing to separate with one UAV, and h_min, h_max, the climb rate
    // and the weight act only with altitude control: the default scenario's digest is unchanged.
    let cfg = ScenarioConfig {
        num_uavs: 1,
        min_separation: Some(80.0),
        altitude_min: Some(20.0),
        altitude_max: 150.0,
        climb_rate: 1.0,
        propulsion: Propulsion {
            weight: 55.0,
            ..Default::default()
        },
        ..Default::default()
    };
    assert_eq!(full_trace(cfg, 700, 24.0), 0x0708_6361_8de0_6583);
}

#[test]
fn the_layout_lists_every_uav_and_its_altitude() {
    let w = world(fleet(3, true));
    assert_eq!(w.obs_dim(), 2 * 25 + 3 * 3 + 1);
    assert_eq!(w.action_dim(), 9);
    let names: Vec<String> = w.observation_layout().into_iter().map(|f| f.0).collect();
    assert_eq!(
        names[50..],
        [
            "x_1/D",
            "y_1/D",
            "h_1/h_max",
            "x_2/D",
            "y_2/D",
            "h_2/h_max",
            "x_3/D",
            "y_3/D",
            "h_3/h_max",
            "zeta/(K*kappa_cov)"
        ]
    );
    let actions = w.action_layout();
    assert_eq!(actions[0], ("theta_1".into(), 0.0, std::f32::consts::TAU));
    assert_eq!(actions[1], ("v_1".into(), 0.0, 20.0));
    // h_min: the tallest lattice building (the clip, 50 m) plus the margin.
    assert_eq!(actions[8], ("h_3".into(), 60.0, 200.0));
    let mut env = Env::from_world(w.clone());
    let obs = env.reset(4);
    let at: Vec<_> = env.lane().uav_positions().collect();
    assert_eq!(at.len(), 3);
    for (u, &(x, y, h)) in at.iter().enumerate() {
        assert_eq!(obs[50 + 3 * u], (x / 1000.0) as f32);
        assert_eq!(obs[51 + 3 * u], (y / 1000.0) as f32);
        assert_eq!(h, 95.0);
        assert_eq!(obs[52 + 3 * u], (95.0 / 200.0) as f32);
    }
    // The first UAV's start is the single UAV's: x then y, UAV by UAV, from the same stream.
    let mut one = Env::new(ScenarioConfig::default()).unwrap();
    one.reset(4);
    assert_eq!(one.lane().position(), (at[0].0, at[0].1));
    // Two UAVs and fixed altitude: `x_m/D, y_m/D` only.
    let w2 = world(fleet(2, false));
    assert_eq!(w2.obs_dim(), 50 + 4 + 1);
    assert_eq!(w2.action_layout().len(), 4);
}

#[test]
fn a_fleet_run_is_bitwise_identical_run_to_run_and_a_lane_is_independent_of_its_group() {
    let cfg = ScenarioConfig {
        min_separation: Some(40.0),
        num_nodes: Some(30),
        ..fleet(3, true)
    };
    let w = world(cfg);
    assert_eq!(w.obs_dim(), 70);
    let run = || {
        let mut env = VecEnv::new(w.clone(), 4, Autoreset::SameStep);
        let mut obs = Vec::new();
        env.reset(None, &[5, 6, 7, 8], &mut obs, None).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut out = StepBatch::default();
        let mut bits: Vec<u32> = obs.iter().map(|v| v.to_bits()).collect();
        let mut lane2 = Vec::new();
        for _ in 0..300 {
            let a = random_fleet_actions(&mut rng, &w, 4);
            env.step(&a, &mut out, true).unwrap();
            bits.extend(out.obs.iter().map(|v| v.to_bits()));
            bits.extend(out.rewards.iter().map(|v| v.to_bits() as u32));
            bits.extend(out.infos.iter().map(|i| i.energy.to_bits() as u32));
            lane2.push((
                a[18..27].to_vec(),
                out.obs[2 * 70..3 * 70].to_vec(),
                out.rewards[2],
            ));
        }
        (bits, lane2)
    };
    let (a, lane2) = run();
    assert!(a == run().0, "fleet runs must be bitwise identical");
    // Lane 2 alone, with its actions, until its first episode ends.
    let mut single = Env::from_world(w.clone());
    single.reset(7);
    for (act, obs, reward) in lane2 {
        let r = single.step(&act).unwrap();
        assert_eq!(r.reward.to_bits(), reward.to_bits());
        if r.terminated || r.truncated {
            break;
        }
        assert_eq!(single.obs(), obs);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// A node is served at most once per episode and by one UAV, a UAV serves at most K_up nodes
    /// per step, and the fleet's time and energy are its UAVs' (MODEL §8).
    #[test]
    fn service_never_serves_a_node_twice_nor_a_uav_beyond_k_up(
        m in 1u32..=4,
        k in 4u32..=40,
        cap in 1u32..=4,
        seed in 0u64..1000,
        alt in any::<bool>(),
    ) {
        let cfg = ScenarioConfig {
            num_uavs: m,
            num_nodes: Some(k),
            max_served_per_step: cap,
            altitude_control: alt,
            scenario_seed: seed,
            area_side: 500.0,
            ..Default::default()
        };
        let w = world(cfg);
        let mut lane = Lane::new(&w);
        lane.reset(&w, seed);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut served = HashSet::new();
        let ft = w.cfg.flight_time;
        for _ in 0..200 {
            let a = random_fleet_actions(&mut rng, &w, 1);
            let before = lane.info().elapsed_time;
            let r = lane.step(&w, &a);
            let i = lane.info();
            prop_assert_eq!(i.uavs.len(), m as usize);
            let mut now = Vec::new();
            for u in &i.uavs {
                prop_assert!(u.served_now.len() <= cap as usize);
                prop_assert_eq!(u.hover_time > 0.0, !u.served_now.is_empty());
                now.extend(u.served_now.iter().copied());
            }
            let mut listed = i.served_now.clone();
            listed.sort_unstable();
            now.sort_unstable();
            prop_assert_eq!(&listed, &now);
            for n in now {
                prop_assert!(served.insert(n), "node {} served twice", n);
            }
            prop_assert_eq!(i.served_total as usize, served.len());
            let hover = i.uavs.iter().map(|u| u.hover_time).fold(0.0, f64::max);
            prop_assert_eq!(i.hover_time, hover);
            prop_assert_eq!(i.step_time, ft + hover);
            prop_assert_eq!(i.elapsed_time, before + (ft + hover));
            let sum: f64 = i.uavs.iter().map(|u| u.step_energy).sum();
            prop_assert_eq!(i.step_energy, sum);
            if r.terminated || r.truncated {
                prop_assert_eq!(r.terminated, served.len() == k as usize);
                break;
            }
        }
    }
}

#[test]
fn a_node_covered_by_two_uavs_is_served_once_by_the_stronger_link() {
    // Both UAVs near the only node; the nearer one has the larger SNR unless fading says
    // otherwise, so compare with the info's per-node best link instead of assuming.
    let cfg = ScenarioConfig {
        num_uavs: 2,
        rician_k_db: 60.0, // almost no fading: the nearer UAV's link is the stronger
        ..field(vec![Point { x: 500.0, y: 500.0 }])
    };
    let (w, mut lane) = placed(cfg, &[(520.0, 500.0, 95.0), (500.0, 560.0, 95.0)]);
    lane.step(&w, &[0.0, 0.0, 0.0, 0.0]);
    let i = lane.info();
    assert_eq!(i.served_now, [0]);
    assert_eq!(i.uavs[0].served_now, [0]);
    assert!(i.uavs[1].served_now.is_empty());
    assert_eq!(i.uavs[1].hover_time, 0.0);
    assert!(i.uavs[0].hover_time > 0.0);
    // The UAV that served nothing waits for the other: both hover for the fleet's time.
    let p0 = propulsion_power(&w.cfg.propulsion, 0.0);
    for u in &i.uavs {
        assert_eq!(u.step_energy, p0 * 2.5 + p0 * i.hover_time);
    }
    assert_eq!(i.step_energy, 2.0 * i.uavs[0].step_energy);
    assert_eq!(i.step_time, 2.5 + i.uavs[0].hover_time);
    assert!(lane.metrics(&w).completed);
}

#[test]
fn k_up_is_per_uav_so_a_fleet_serves_more_in_one_step() {
    // Six nodes in two clusters of three, K_up = 2: one UAV over each cluster serves four nodes
    // in the first step, where one UAV could serve two.
    let nodes = [
        (100.0, 100.0),
        (110.0, 100.0),
        (100.0, 110.0),
        (900.0, 900.0),
        (890.0, 900.0),
        (900.0, 890.0),
    ]
    .map(|(x, y)| Point { x, y })
    .to_vec();
    let cfg = ScenarioConfig {
        num_uavs: 2,
        max_served_per_step: 2,
        ..field(nodes)
    };
    let (w, mut lane) = placed(cfg, &[(105.0, 105.0, 95.0), (895.0, 895.0, 95.0)]);
    lane.step(&w, &[0.0, 0.0, 0.0, 0.0]);
    let i = lane.info();
    assert_eq!(i.uavs[0].served_now.len(), 2);
    assert_eq!(i.uavs[1].served_now.len(), 2);
    assert!(i.uavs[0].served_now.iter().all(|&n| n < 3));
    assert!(i.uavs[1].served_now.iter().all(|&n| n >= 3));
    // κ_cov per newly served node, κ_dis per step.
    assert_eq!(i.pheromone, 4.0 * 10.0 - 1.0);
}

#[test]
fn a_move_that_breaks_the_separation_is_cancelled_like_a_boundary_violation() {
    let cfg = ScenarioConfig {
        num_uavs: 2,
        min_separation: Some(25.0),
        ..field(vec![Point { x: 0.0, y: 0.0 }])
    };
    let pi = std::f32::consts::PI;
    // 30 m apart, each flying 10 m towards the other: 10 m apart would break 25 m.
    let (w, mut lane) = placed(cfg.clone(), &[(500.0, 500.0, 95.0), (530.0, 500.0, 95.0)]);
    lane.step(&w, &[0.0, 4.0, pi, 4.0]);
    let i = lane.info();
    assert_eq!((i.uavs[0].x, i.uavs[1].x), (500.0, 530.0));
    assert!(i.uavs.iter().all(|u| u.boundary_violation));
    assert!(i.boundary_violation);
    let pob = w.cfg.boundary_penalty();
    assert_eq!(i.pheromone, -1.0 - pob * 2.0);
    assert_eq!(lane.metrics(&w).boundary_violations, 2);
    // A cancelled move is flown as hover: no distance, hover power.
    let p0 = propulsion_power(&w.cfg.propulsion, 0.0);
    assert_eq!(i.uavs[0].step_energy, p0 * 2.5);
    assert_eq!(lane.metrics(&w).path_length, 0.0);
    // Moving apart is allowed, and so is one chasing the other while the gap grows.
    let near = |a: f64, b: f64| (a - b).abs() < 1e-9;
    lane.step(&w, &[pi, 4.0, 0.0, 8.0]);
    let i = lane.info();
    assert!(
        near(i.uavs[0].x, 490.0) && near(i.uavs[1].x, 550.0),
        "{i:?}"
    );
    assert!(!i.boundary_violation);
    lane.step(&w, &[0.0, 4.0, 0.0, 8.0]);
    assert!(near(lane.info().uavs[0].x, 500.0));
    // Two UAVs already closer than the separation may still move apart; only closing in is
    // refused.
    let (w, mut lane) = placed(cfg, &[(500.0, 500.0, 95.0), (510.0, 500.0, 95.0)]);
    lane.step(&w, &[pi, 2.0, 0.0, 0.0]);
    let x = lane.info().uavs[0].x;
    assert!(near(x, 495.0));
    lane.step(&w, &[0.0, 2.0, 0.0, 0.0]);
    assert_eq!(lane.info().uavs[0].x, x);
    assert!(lane.info().uavs[0].boundary_violation);
    assert!(!lane.info().uavs[1].boundary_violation);
}

#[test]
fn climbing_costs_weight_times_height_and_is_bounded_by_the_climb_rate() {
    // One node far away: nothing is served, so a step is δ_ft of flight.
    let cfg = ScenarioConfig {
        altitude_control: true,
        ..field(vec![Point { x: 0.0, y: 0.0 }])
    };
    let (w, mut lane) = placed(cfg, &[(900.0, 900.0, 95.0)]);
    // No buildings: h_min = 0 + 10 m margin.
    assert_eq!(w.altitude_range(), (10.0, 200.0));
    let p0 = propulsion_power(&w.cfg.propulsion, 0.0);
    // Asking for 120 m climbs 5 m/s × 2.5 s = 12.5 m, costing W·Δh = 20 N × 12.5 m = 250 J.
    lane.step(&w, &[0.0, 0.0, 120.0]);
    let i = lane.info();
    assert_eq!(i.uavs[0].altitude, 107.5);
    assert_eq!(i.step_energy, p0 * 2.5 + 250.0);
    // [b, c, x/D, y/D, h/h_max, ζ]
    assert_eq!(lane.obs(&w)[4], (107.5 / 200.0) as f32);
    // Descending recovers nothing: level-flight power only.
    lane.step(&w, &[0.0, 0.0, 100.0]);
    let i = lane.info();
    assert_eq!(i.uavs[0].altitude, 100.0);
    assert_eq!(i.step_energy, p0 * 2.5);
    // A horizontal move with a climb: both terms, and the 3D distance.
    let v = 8.0;
    lane.step(&w, &[std::f32::consts::PI, v, 106.0]);
    let i = lane.info();
    assert!((i.uavs[0].x - 880.0).abs() < 1e-9);
    assert_eq!(
        i.step_energy,
        propulsion_power(&w.cfg.propulsion, 8.0) * 2.5 + 20.0 * 6.0
    );
    let path = lane.metrics(&w).path_length;
    assert_eq!(path, 12.5 + 7.5 + 20.0f64.hypot(6.0));
}

#[test]
fn line_of_sight_and_path_loss_use_each_uavs_own_altitude() {
    // A 50 m building between x = 140 and 160; the node at x = 100, the UAV above x = 200. The
    // segment enters the building's footprint at 40 % of its length, at 0.4·h: blocked for
    // h ≤ 125 m, clear above.
    let cfg = ScenarioConfig {
        altitude_control: true,
        num_uavs: 2,
        map: Some(ExplicitMap {
            buildings: vec![Building {
                x0: 140.0,
                y0: 480.0,
                x1: 160.0,
                y1: 520.0,
                height: 50.0,
            }],
            nodes: vec![Point { x: 100.0, y: 500.0 }],
        }),
        rician_k_db: 60.0,
        ..Default::default()
    };
    // UAV 1 blocked at 120 m, UAV 2 far away; both see only the one node.
    let (w, mut lane) = placed(cfg, &[(200.0, 500.0, 120.0), (900.0, 900.0, 150.0)]);
    assert_eq!(w.altitude_range().0, 60.0);
    let info = lane.info();
    assert!(!info.los[0], "blocked at 120 m");
    // Climbing 10 m to 130 m clears the roof: LoS, and the SNR of a LoS link at the slant
    // distance from UAV 1's own altitude (fading ≈ 1 at K = 60 dB).
    lane.step(&w, &[0.0, 0.0, 130.0, 0.0, 0.0, 150.0]);
    let info = lane.info();
    assert_eq!(info.uavs[0].altitude, 130.0);
    assert!(info.los[0], "clear at 130 m");
    let d2: f64 = 100.0 * 100.0 + 130.0 * 130.0;
    let want = channel::lin_to_db(w.channel.gain_los / d2);
    assert!(
        (f64::from(info.snr_db[0]) - want).abs() < 0.01,
        "{} vs {want}",
        info.snr_db[0]
    );
    assert_eq!(info.uavs[0].served_now, [0]);
}

#[test]
fn bad_fleet_actions_are_refused_by_name_and_change_nothing() {
    let w = world(ScenarioConfig {
        num_uavs: 2,
        ..fleet(2, true)
    });
    let mut env = VecEnv::new(w.clone(), 2, Autoreset::SameStep);
    let mut twin = env.clone();
    let mut obs = Vec::new();
    env.reset(None, &[1, 2], &mut obs, None).unwrap();
    twin.reset(None, &[1, 2], &mut obs, None).unwrap();
    let mut out = StepBatch::default();
    let good = [0.5, 10.0, 100.0, 1.0, 10.0, 120.0];
    let e = env.step(&good, &mut out, false).unwrap_err().to_string();
    assert_eq!(
        e,
        "actions: expected 6 values ([theta_1, v_1, h_1, theta_2, v_2, h_2]) per stepped lane, \
         12 for 2 lanes, got 6"
    );
    let mut bad = [good, good].concat();
    bad[11] = 250.0;
    let e = env.step(&bad, &mut out, false).unwrap_err().to_string();
    assert_eq!(
        e,
        "actions[11]: h_2 of lane 1 must lie in [altitude_min, altitude_max] = [60, 200], got 250"
    );
    bad[11] = 120.0;
    bad[6] = f32::NAN;
    let e = env.step(&bad, &mut out, false).unwrap_err().to_string();
    assert_eq!(e, "actions[6]: theta_1 of lane 1 must be finite, got NaN");
    // Nothing changed: the same good step gives the twin's results.
    let mut twin_out = StepBatch::default();
    let both = [good, good].concat();
    env.step(&both, &mut out, true).unwrap();
    twin.step(&both, &mut twin_out, true).unwrap();
    assert_eq!(out, twin_out);
    // The single env names the component too.
    let mut one = Env::from_world(w);
    one.reset(3);
    let e = one.step(&[0.0, 1.0, 59.0, 0.0, 1.0, 100.0]).unwrap_err();
    assert_eq!(
        e.to_string(),
        "action[2]: h_1 must lie in [altitude_min, altitude_max] = [60, 200], got 59"
    );
    let e = one.step(&[0.0, 1.0]).unwrap_err();
    assert_eq!(
        e.to_string(),
        "action: action must hold 6 values (2 UAV(s) × 3), got 2"
    );
}

#[test]
fn fleet_settings_are_validated_by_name() {
    let bad = ScenarioConfig {
        num_uavs: 0,
        min_separation: Some(-1.0),
        altitude_control: true,
        altitude_min: Some(120.0),
        altitude_max: 100.0,
        climb_rate: 0.0,
        propulsion: Propulsion {
            weight: f64::NAN,
            ..Default::default()
        },
        ..Default::default()
    };
    let ConfigError::Invalid(errs) = bad.validate().unwrap_err() else {
        panic!("expected Invalid");
    };
    let fields: Vec<_> = errs.iter().map(|e| e.field.as_str()).collect();
    assert_eq!(
        fields,
        [
            "propulsion.weight",
            "num_uavs",
            "min_separation",
            "altitude_max",
            "altitude",
            "climb_rate"
        ]
    );
    // Without altitude control the altitude settings are not used and not checked.
    let off = ScenarioConfig {
        altitude_max: -5.0,
        ..Default::default()
    };
    assert!(off.validate().is_ok());
    // The start altitude must lie in the range.
    let low = ScenarioConfig {
        altitude: 55.0,
        ..fleet(1, true)
    };
    assert!(
        low.validate()
            .unwrap_err()
            .to_string()
            .contains("altitude:")
    );
}

/// Each UAV's credit (MODEL §8): its own pheromone counts its own services and cancelled moves,
/// the UAVs' pheromones sum to the lane's but for the M − 1 extra step costs, and its credit is
/// §4's reward of it (with the fleet's completion bonus); with one UAV both are the lane's, bit
/// for bit, shaped or not.
#[test]
fn each_uav_is_credited_with_its_own_pheromone() {
    for (m, shaping) in [(1, true), (1, false), (3, true), (2, false)] {
        let cfg = ScenarioConfig {
            num_nodes: Some(12),
            max_steps: 60,
            reward_shaping: shaping,
            ..fleet(m, m == 3)
        };
        let w = world(cfg);
        let (kc, kd, pob) = (w.cfg.kappa_cov, w.cfg.kappa_dis, w.cfg.boundary_penalty());
        let mut env = Env::from_world(w.clone());
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let (mut served, mut cancelled) = (0, 0);
        for seed in 0..6 {
            env.reset(seed);
            let mut own = vec![0.0f64; m as usize];
            assert!(
                env.lane()
                    .info()
                    .uavs
                    .iter()
                    .all(|u| u.pheromone == 0.0 && u.credit == 0.0)
            );
            loop {
                let r = env.step(&random_fleet_actions(&mut rng, &w, 1)).unwrap();
                let info = env.lane().info();
                for (z, u) in own.iter_mut().zip(&info.uavs) {
                    *z += u.served_now.len() as f64 * kc
                        - kd
                        - pob * f64::from(u8::from(u.boundary_violation));
                    served += u.served_now.len();
                    cancelled += usize::from(u.boundary_violation);
                    assert!(
                        (u.pheromone - *z).abs() < 1e-9,
                        "ζ_m {} against {z}",
                        u.pheromone
                    );
                    let bonus = if r.terminated {
                        f64::from(w.cfg.max_steps - info.steps)
                    } else {
                        0.0
                    };
                    let want = if shaping {
                        2.0 / (1.0 + (-u.pheromone * w.zeta_scale).exp()) - 1.0 + bonus
                    } else {
                        bonus
                    };
                    assert_eq!(u.credit.to_bits(), want.to_bits());
                }
                let sum: f64 = own.iter().sum();
                let extra = f64::from(m - 1) * kd * f64::from(info.steps);
                assert!((sum - (info.pheromone - extra)).abs() < 1e-9);
                if m == 1 {
                    let u = &info.uavs[0];
                    assert_eq!(u.pheromone.to_bits(), info.pheromone.to_bits());
                    assert_eq!(u.credit.to_bits(), r.reward.to_bits());
                }
                if r.terminated || r.truncated {
                    break;
                }
            }
        }
        // Not vacuous: services and cancelled moves happened.
        assert!(
            served > 10 && cancelled > 0,
            "M = {m}: {served} served, {cancelled} cancelled"
        );
    }
}
