//! The baselines of SPEC §6 and the Oracle, driving a real env-server over gRPC, complete every
//! episode of a small scenario.

#![allow(clippy::unwrap_used)]

use uavdc_sim::ScenarioConfig;
use uavdc_trainer::baselines::{BaselineConfig, by_name};
use uavdc_trainer::eval::evaluate;
use uavdc_trainer::train::Envs;

#[test]
fn every_baseline_completes_every_episode_of_a_small_scenario() {
    let cfg = ScenarioConfig {
        area_side: 500.0,
        num_nodes: Some(8),
        max_steps: 100,
        ..ScenarioConfig::default()
    };
    let envs = Envs::start(&[]).unwrap();
    let scenario = uavdc_server::convert::scenario_to_proto(&cfg, true);
    let b = BaselineConfig {
        aco_iterations: 20,
        ..BaselineConfig::default()
    };
    let mut times = Vec::new();
    for name in ["scan", "aco", "rrt", "oracle"] {
        let mut policy = by_name(name, &cfg, &b).unwrap();
        let r = evaluate(&envs, scenario.clone(), policy.as_mut(), 5, 100, true).unwrap();
        assert_eq!(r.episodes, 5);
        assert_eq!(r.completion_rate, 1.0, "{name}: {}", r.table());
        assert!(
            r.per_episode
                .iter()
                .all(|e| e.trajectory.len() == e.steps as usize + 1)
        );
        times.push((name, r.completion_time.mean));
    }
    // The full-information planner is the yardstick: no baseline beats it by much.
    let oracle = times[3].1;
    for (name, t) in &times {
        assert!(*t >= 0.9 * oracle, "{name} {t} vs oracle {oracle}");
    }
    assert!(by_name("nope", &cfg, &b).is_err());
    envs.stop();
}
