//! The baselines (Scan, ACO, RRT, Greedy) and the Oracle, driving a real env-server over gRPC,
//! complete every episode of a small scenario, and the Oracle is the fastest; their fleet versions
//! complete it faster than one UAV, and with one UAV they fly as they did before the fleet.

#![allow(clippy::unwrap_used)]

use uavdc_sim::ScenarioConfig;
use uavdc_trainer::baselines::{BaselineConfig, by_name};
use uavdc_trainer::envs::Envs;
use uavdc_trainer::eval::{EvalReport, evaluate};

/// The small scenario of these tests: 8 nodes on a 500 m square.
fn small() -> ScenarioConfig {
    ScenarioConfig {
        area_side: 500.0,
        num_nodes: Some(8),
        max_steps: 100,
        ..ScenarioConfig::default()
    }
}

/// Five episodes (seeds 100 …) of every baseline on `cfg`, with ACO at 20 iterations.
fn evaluate_all(cfg: &ScenarioConfig) -> Vec<(&'static str, EvalReport)> {
    let envs = Envs::start(&[]).unwrap();
    let scenario = uavdc_proto::convert::scenario_to_proto(cfg, true);
    let b = BaselineConfig {
        aco_iterations: 20,
        ..BaselineConfig::default()
    };
    let reports = uavdc_trainer::baselines::NAMES
        .into_iter()
        .map(|name| {
            let mut policy = by_name(name, &b).unwrap();
            let r = evaluate(&envs, scenario.clone(), policy.as_mut(), 5, 100, true).unwrap();
            (name, r)
        })
        .collect();
    envs.stop();
    reports
}

#[test]
fn every_baseline_completes_every_episode_of_a_small_scenario() {
    let mut times = Vec::new();
    for (name, r) in evaluate_all(&small()) {
        assert_eq!(r.episodes, 5);
        assert_eq!(r.completion_rate, 1.0, "{name}: {}", r.table());
        assert!(
            r.per_episode
                .iter()
                .all(|e| e.trajectory.len() == e.steps as usize + 1)
        );
        times.push((name, r.completion_time.mean));
    }
    // The full-information planner is the yardstick: every other baseline is slower, Greedy
    // flight (the strongest of them) included.
    let oracle = times.iter().find(|t| t.0 == "oracle").unwrap().1;
    for (name, t) in times.iter().filter(|t| t.0 != "oracle") {
        assert!(*t > oracle, "{name} {t} vs oracle {oracle}");
    }
    assert!(by_name("nope", &BaselineConfig::default()).is_err());
}

/// Steps and energy of the five episodes of [`evaluate_all`] on [`small`], flown by the
/// single-UAV baselines as they were before their fleet versions (commit 52c6ad6).
const BEFORE_THE_FLEET: [(&str, [(u32, f64); 5]); 5] = [
    (
        "scan",
        [
            (7, 3715.332151599002),
            (30, 13746.76082922174),
            (13, 6104.731813386219),
            (36, 16474.1670672671),
            (34, 15284.87738973836),
        ],
    ),
    (
        "aco",
        [
            (12, 5764.873572363074),
            (15, 6905.777136915937),
            (17, 7756.606310547188),
            (19, 8490.978587968168),
            (17, 7647.94287999497),
        ],
    ),
    (
        "rrt",
        [
            (15, 6965.763891528748),
            (12, 5829.496589393575),
            (15, 7037.67646213272),
            (20, 9649.467459520045),
            (16, 7616.577507676315),
        ],
    ),
    (
        "greedy",
        [
            (10, 4955.2472192120595),
            (8, 4147.7702979077885),
            (11, 5308.460245222745),
            (13, 6300.45351948016),
            (12, 5613.050069057155),
        ],
    ),
    (
        "oracle",
        [
            (7, 3431.723175644314),
            (6, 2837.41487888134),
            (8, 3866.255814389407),
            (10, 4891.453317194741),
            (11, 5062.094153301069),
        ],
    ),
];

#[test]
fn with_one_uav_every_baseline_flies_as_before_the_fleet() {
    for ((name, r), (pinned, episodes)) in evaluate_all(&small()).into_iter().zip(BEFORE_THE_FLEET)
    {
        assert_eq!(name, pinned);
        let flown: Vec<(u32, f64)> = r.per_episode.iter().map(|e| (e.steps, e.energy)).collect();
        assert_eq!(flown, episodes, "{name}");
    }
}

#[test]
fn every_baseline_shares_the_work_of_a_fleet_and_holds_its_altitude() {
    let one = evaluate_all(&small());
    let two = evaluate_all(&ScenarioConfig {
        num_uavs: 2,
        ..small()
    });
    for ((name, a), (_, b)) in one.iter().zip(&two) {
        assert_eq!(
            b.completion_rate,
            1.0,
            "{name} with two UAVs: {}",
            b.table()
        );
        assert!(
            b.completion_time.mean < a.completion_time.mean,
            "{name}: two UAVs take {} s, one {} s",
            b.completion_time.mean,
            a.completion_time.mean
        );
        assert!(
            b.per_episode.iter().all(|e| e.uav_trajectories.len() == 2),
            "{name}: a path per UAV"
        );
    }
    // Altitude control with every UAV holding the altitude it starts at flies the fixed-altitude
    // episodes step for step.
    let holding = evaluate_all(&ScenarioConfig {
        num_uavs: 2,
        altitude_control: true,
        ..small()
    });
    for ((name, a), (_, b)) in two.iter().zip(&holding) {
        let steps = |r: &EvalReport| r.per_episode.iter().map(|e| e.steps).collect::<Vec<_>>();
        assert_eq!(steps(a), steps(b), "{name}");
        for (x, y) in a.per_episode.iter().zip(&b.per_episode) {
            assert!((x.energy - y.energy).abs() <= 1e-9 * x.energy, "{name}");
        }
    }
}

#[test]
fn the_oracle_is_clearly_faster_than_greedy_flight_on_the_default_scenario() {
    // The paper's scenario at K = 25, 8 of the evaluation protocol's episodes.
    let cfg = ScenarioConfig::default();
    let envs = Envs::start(&[]).unwrap();
    let scenario = uavdc_proto::convert::scenario_to_proto(&cfg, true);
    let b = BaselineConfig::default();
    let mean = |name: &str| {
        let mut policy = by_name(name, &b).unwrap();
        let r = evaluate(
            &envs,
            scenario.clone(),
            policy.as_mut(),
            8,
            1_000_000,
            false,
        )
        .unwrap();
        assert_eq!(r.completion_rate, 1.0, "{name}: {}", r.table());
        r.completion_time.mean
    };
    let (oracle, greedy) = (mean("oracle"), mean("greedy"));
    assert!(
        oracle < 0.9 * greedy,
        "oracle {oracle} s vs greedy {greedy} s"
    );
    envs.stop();
}

/// The altitude Oracle over a real server: without altitude control it flies the Oracle's
/// episodes exactly; with it each UAV climbs or descends to one altitude of its candidates and
/// holds it, and every mission completes, with one UAV and with two.
#[test]
fn the_altitude_oracle_holds_one_chosen_altitude_and_is_the_oracle_without_control() {
    let envs = Envs::start(&[]).unwrap();
    let b = BaselineConfig::default();
    let fly = |name: &str, cfg: &ScenarioConfig| {
        let scenario = uavdc_proto::convert::scenario_to_proto(cfg, true);
        let mut policy = by_name(name, &b).unwrap();
        evaluate(&envs, scenario, policy.as_mut(), 5, 100, true).unwrap()
    };
    let fixed = ScenarioConfig {
        num_nodes: Some(25),
        ..ScenarioConfig::default()
    };
    let (o, a) = (fly("oracle", &fixed), fly("oracle-alt", &fixed));
    for (x, y) in o.per_episode.iter().zip(&a.per_episode) {
        assert_eq!((x.steps, x.energy.to_bits()), (y.steps, y.energy.to_bits()));
    }
    let mut left_95 = 0;
    for m in [1, 2] {
        let cfg = ScenarioConfig {
            altitude_control: true,
            num_uavs: m,
            ..fixed.clone()
        };
        let r = fly("oracle-alt", &cfg);
        assert_eq!(r.completion_rate, 1.0, "M = {m}: {}", r.table());
        for e in &r.per_episode {
            assert_eq!(e.uav_trajectories.len(), m as usize);
            for path in &e.uav_trajectories {
                // Climbing or descending at most 12.5 m a step towards one altitude, then holding it.
                let last = path.last().unwrap()[2];
                let first_at = path
                    .iter()
                    .position(|p| (p[2] - last).abs() < 1e-3)
                    .unwrap();
                assert!(first_at as f64 <= ((last - 95.0).abs() / 12.5).ceil() + 1e-9);
                assert!(path[first_at..].iter().all(|p| (p[2] - last).abs() < 1e-3));
                left_95 += usize::from((last - 95.0).abs() > 1e-3);
            }
        }
    }
    assert!(left_95 > 0, "every UAV kept the start altitude");
    envs.stop();
}
