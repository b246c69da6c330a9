//! The baselines (Scan, ACO, RRT, Greedy) and the Oracle, driving a real env-server over gRPC,
//! complete every episode of a small scenario, and the Oracle is the fastest.

#![allow(clippy::unwrap_used)]

use uavdc_sim::ScenarioConfig;
use uavdc_trainer::baselines::{BaselineConfig, by_name};
use uavdc_trainer::envs::Envs;
use uavdc_trainer::eval::evaluate;

#[test]
fn every_baseline_completes_every_episode_of_a_small_scenario() {
    let cfg = ScenarioConfig {
        area_side: 500.0,
        num_nodes: Some(8),
        max_steps: 100,
        ..ScenarioConfig::default()
    };
    let envs = Envs::start(&[]).unwrap();
    let scenario = uavdc_proto::convert::scenario_to_proto(&cfg, true);
    let b = BaselineConfig {
        aco_iterations: 20,
        ..BaselineConfig::default()
    };
    let mut times = Vec::new();
    for name in uavdc_trainer::baselines::NAMES {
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
    // The full-information planner is the yardstick: every other baseline is slower, Greedy
    // flight (the strongest of them) included.
    let oracle = times.iter().find(|t| t.0 == "oracle").unwrap().1;
    for (name, t) in times.iter().filter(|t| t.0 != "oracle") {
        assert!(*t > oracle, "{name} {t} vs oracle {oracle}");
    }
    assert!(by_name("nope", &cfg, &b).is_err());
    envs.stop();
}

#[test]
fn the_oracle_is_clearly_faster_than_greedy_flight_on_the_default_scenario() {
    // The paper's scenario at K = 25, 8 of the evaluation protocol's episodes.
    let cfg = ScenarioConfig::default();
    let envs = Envs::start(&[]).unwrap();
    let scenario = uavdc_proto::convert::scenario_to_proto(&cfg, true);
    let b = BaselineConfig::default();
    let mean = |name: &str| {
        let mut policy = by_name(name, &cfg, &b).unwrap();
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
