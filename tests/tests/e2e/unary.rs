//! The unary calls: create, reset, step, describe, close; the wire equals the library bit for bit.

use uavdc_proto::v1 as pb;
use uavdc_sim::{ScenarioConfig, StepBatch, World};
use uavdc_tests::{TestServer, local_twin, obs, scenario};

/// Deterministic pseudo-random actions for step `t`.
pub fn actions(t: usize, lanes: usize) -> Vec<f32> {
    (0..lanes)
        .flat_map(|l| {
            let x = ((t * 31 + l * 17) % 97) as f32 / 97.0;
            [
                x * std::f32::consts::TAU,
                5.0 + 15.0 * ((t + l) % 7) as f32 / 6.0,
            ]
        })
        .collect()
}

#[tokio::test]
async fn spec_describes_the_layout_bounds_and_autoreset_rule() {
    let mut s = TestServer::default_config().await;
    let (_, spec) = s.create(scenario(25), 3).await;
    assert_eq!(spec.protocol_version, uavdc_proto::PROTOCOL_VERSION);
    assert_eq!(
        (spec.num_nodes, spec.obs_dim, spec.num_lanes, spec.max_steps),
        (25, 53, 3, 200)
    );
    assert_eq!(spec.observation.len(), 53);
    assert_eq!(spec.observation[0].name, "b_1");
    assert_eq!(spec.observation[49].name, "c_25");
    assert_eq!(spec.observation[51].name, "y/D");
    assert_eq!(spec.action_low, [0.0, 0.0]);
    assert_eq!(spec.action_high, [std::f32::consts::TAU, 20.0]);
    assert_eq!(spec.autoreset, pb::AutoresetMode::AutoresetSameStep as i32);
    assert!(
        spec.autoreset_rule.contains("same-step"),
        "{}",
        spec.autoreset_rule
    );
}

#[tokio::test]
async fn the_wire_equals_the_library_bit_for_bit() {
    let mut s = TestServer::default_config().await;
    let sc = pb::Scenario {
        num_nodes: Some(20),
        scenario_seed: Some(11),
        max_steps: Some(60),
        ..Default::default()
    };
    let (id, spec) = s.create(sc.clone(), 4).await;
    let mut local = local_twin(&sc, 4);
    s.reset_both(id, &mut local, &[5, 6, 7, 8]).await;
    let mut batch = StepBatch::default();
    let mut finished = 0;
    for t in 0..300 {
        let a = actions(t, 4);
        let got = s
            .step_both(id, &mut local, &a, t % 50 == 0, &mut batch)
            .await;
        assert_eq!(
            got.rewards.iter().map(|r| r.to_bits()).collect::<Vec<_>>(),
            batch
                .rewards
                .iter()
                .map(|r| r.to_bits())
                .collect::<Vec<_>>()
        );
        assert_eq!(got.terminated, batch.terminated);
        assert_eq!(got.truncated, batch.truncated);
        assert_eq!(got.finished.len(), batch.finished.len());
        for (g, w) in got.finished.iter().zip(&batch.finished) {
            assert_eq!(obs(&g.final_obs), w.final_obs);
            let m = g.metrics.as_ref().unwrap();
            assert_eq!(
                m.completion_time.to_bits(),
                w.metrics.completion_time.to_bits()
            );
            assert_eq!(m.flight_energy.to_bits(), w.metrics.flight_energy.to_bits());
            assert_eq!((g.seed, g.next_seed), (w.seed, w.next_seed));
            assert_eq!(obs(&g.final_obs).len(), spec.obs_dim as usize);
        }
        finished += got.finished.len();
        assert_eq!(got.infos.len(), if t % 50 == 0 { 4 } else { 0 });
    }
    assert!(
        finished >= 16,
        "300 steps of 60-step episodes end at least 4 per lane: {finished}"
    );
}

#[tokio::test]
async fn describe_returns_the_map_nodes_and_lanes() {
    let mut s = TestServer::default_config().await;
    let (id, _) = s.create(scenario(25), 2).await;
    s.client
        .reset(pb::ResetRequest {
            group_id: id,
            lanes: vec![1],
            seeds: vec![42],
            want_info: true,
        })
        .await
        .unwrap();
    let d = s
        .client
        .describe(pb::DescribeRequest { group_id: id })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(d.buildings.len(), 144);
    assert_eq!(d.nodes.len(), 25);
    assert!(
        (d.coverage_radius - 187.1).abs() < 0.5,
        "{}",
        d.coverage_radius
    );
    let sc = d.scenario.unwrap();
    assert_eq!(sc.altitude, Some(95.0));
    assert_eq!(sc.carrier_frequency, Some(2e9));
    assert_eq!(sc.boundary_penalty, Some(0.04));
    assert!(!d.lanes[0].active && d.lanes[1].active);
    assert_eq!(d.lanes[1].seed, 42);
    let want = World::new(ScenarioConfig::default()).unwrap();
    assert_eq!(d.nodes[3].x, want.map.nodes[3].x);
    assert_eq!(d.buildings[100].height, want.map.buildings[100].height);
}

#[tokio::test]
async fn explicit_maps_are_served_as_given() {
    let mut s = TestServer::default_config().await;
    let sc = pb::Scenario {
        area_side: Some(200.0),
        explicit_map: Some(pb::ExplicitMap {
            buildings: vec![pb::Building {
                x0: 90.0,
                y0: 0.0,
                x1: 110.0,
                y1: 200.0,
                height: 200.0,
            }],
            nodes: vec![
                pb::Point { x: 10.0, y: 100.0 },
                pb::Point { x: 190.0, y: 100.0 },
            ],
        }),
        ..Default::default()
    };
    let (id, spec) = s.create(sc, 1).await;
    assert_eq!(spec.num_nodes, 2);
    let r = s
        .client
        .reset(pb::ResetRequest {
            group_id: id,
            seeds: vec![1],
            want_info: true,
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    // A 200 m wall splits the map: the UAV sees exactly one side.
    let info = &r.infos[0];
    assert_eq!(info.los.iter().filter(|&&l| l).count(), 1, "{info:?}");
    assert_eq!(info.los[0], info.x < 90.0);
}

#[tokio::test]
async fn closed_groups_are_gone() {
    let mut s = TestServer::default_config().await;
    let (id, _) = s.create(scenario(5), 1).await;
    s.client
        .close(pb::CloseRequest { group_id: id })
        .await
        .unwrap();
    let e = s
        .client
        .describe(pb::DescribeRequest { group_id: id })
        .await
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::NotFound);
    assert!(
        e.message().contains(&format!("group {id}")),
        "{}",
        e.message()
    );
}

#[tokio::test]
async fn large_groups_step_off_the_async_workers_with_the_same_bits() {
    // 128 lanes × K = 25 is above the inline threshold: reset and step run on the blocking pool.
    let mut s = TestServer::default_config().await;
    let (id, _) = s.create(scenario(25), 128).await;
    let mut local = local_twin(&scenario(25), 128);
    let seeds: Vec<u64> = (0..128).collect();
    s.reset_both(id, &mut local, &seeds).await;
    let mut batch = StepBatch::default();
    for t in 0..5 {
        s.step_both(id, &mut local, &actions(t, 128), false, &mut batch)
            .await;
    }
}
