//! A fleet with altitude control over the wire (MODEL §8): the spec describes it, the wire
//! equals the library bit for bit with every UAV's info, and bad fleet actions and a fleet above
//! `--max-uavs` are refused by name and change nothing.

use tonic::Code;
use uavdc_proto::v1 as pb;
use uavdc_server::{Limits, ServerConfig};
use uavdc_sim::StepBatch;
use uavdc_tests::{TestServer, local_twin};

use crate::bad_input::{create, refused, step};

/// Three UAVs with altitude control, 30 m apart at least, K = 15 on 600 m.
fn fleet() -> pb::Scenario {
    pb::Scenario {
        num_nodes: Some(15),
        area_side: Some(600.0),
        max_steps: Some(40),
        num_uavs: Some(3),
        altitude_control: Some(true),
        min_separation: Some(30.0),
        ..Default::default()
    }
}

/// Deterministic fleet actions for step `t`: `[θ, v, h]` per UAV, altitudes within [60, 200].
fn fleet_actions(t: usize, lanes: usize) -> Vec<f32> {
    (0..lanes * 3)
        .flat_map(|u| {
            let x = ((t * 31 + u * 17) % 97) as f32 / 97.0;
            [
                x * std::f32::consts::TAU,
                5.0 + 15.0 * ((t + u) % 7) as f32 / 6.0,
                60.0 + 140.0 * ((t * 7 + u * 3) % 11) as f32 / 10.0,
            ]
        })
        .collect()
}

#[tokio::test]
async fn a_fleet_over_the_wire_equals_the_library_with_every_uavs_info() {
    let mut s = TestServer::default_config().await;
    let sc = fleet();
    let (id, spec) = s.create(sc.clone(), 2).await;
    assert_eq!((spec.num_uavs, spec.altitude_control), (3, true));
    assert_eq!(spec.obs_dim, 2 * 15 + 3 * 3 + 1);
    assert_eq!(spec.action_dim, 9);
    assert_eq!(
        spec.action_names,
        [
            "theta_1", "v_1", "h_1", "theta_2", "v_2", "h_2", "theta_3", "v_3", "h_3"
        ]
    );
    assert_eq!(spec.action_low[2], 60.0);
    assert_eq!(spec.action_high[2], 200.0);
    assert_eq!(spec.observation[32].name, "h_1/h_max");
    let mut local = local_twin(&sc, 2);
    s.reset_both(id, &mut local, &[3, 4]).await;
    let mut batch = StepBatch::default();
    let mut ended = 0;
    for t in 0..120 {
        let got = s
            .step_both(id, &mut local, &fleet_actions(t, 2), true, &mut batch)
            .await;
        assert_eq!(got.rewards, batch.rewards);
        for (g, w) in got.infos.iter().zip(&batch.infos) {
            assert_eq!(g.uavs.len(), 3);
            assert_eq!(g.step_energy.to_bits(), w.step_energy.to_bits());
            for (gu, wu) in g.uavs.iter().zip(&w.uavs) {
                assert_eq!(
                    (gu.x, gu.y, gu.altitude, gu.energy, gu.hover_time),
                    (wu.x, wu.y, wu.altitude, wu.energy, wu.hover_time)
                );
                assert_eq!(gu.served_now, wu.served_now);
                assert_eq!(gu.boundary_violation, wu.boundary_violation);
            }
        }
        ended += got.finished.len();
    }
    assert!(ended >= 2, "40-step episodes end within 120 steps: {ended}");
    // Describe lists every UAV of every lane.
    let d = s
        .client
        .describe(pb::DescribeRequest { group_id: id })
        .await
        .unwrap()
        .into_inner();
    assert!(d.lanes.iter().all(|l| l.uavs.len() == 3));
    let sc = d.scenario.unwrap();
    assert_eq!((sc.num_uavs, sc.altitude_min), (Some(3), Some(60.0)));
}

#[tokio::test]
async fn bad_fleet_requests_are_refused_by_name_and_change_nothing() {
    let config = ServerConfig {
        limits: Limits {
            max_uavs: 4,
            ..Limits::default()
        },
        ..ServerConfig::default()
    };
    let mut s = TestServer::start(config).await;
    let sc = fleet();
    let (id, _) = s.create(sc.clone(), 2).await;
    let mut local = local_twin(&sc, 2);
    s.reset_both(id, &mut local, &[1, 2]).await;
    // Today's two values per lane, to a fleet: the count names the layout.
    let r = s.client.step(step(id, vec![0.0, 1.0, 0.0, 1.0])).await;
    refused(
        r,
        Code::InvalidArgument,
        "expected 9 values ([theta_1, v_1, h_1",
    );
    // An altitude above h_max, in lane 1's second UAV.
    let mut a = fleet_actions(0, 2);
    a[9 + 5] = 250.0;
    let r = s.client.step(step(id, a)).await;
    refused(
        r,
        Code::InvalidArgument,
        "actions[14]: h_2 of lane 1 must lie in [altitude_min, altitude_max] = [60, 200], got 250",
    );
    // A fleet above --max-uavs.
    let big = pb::Scenario {
        num_uavs: Some(5),
        ..fleet()
    };
    refused(
        s.client.create_group(create(big, 1)).await,
        Code::ResourceExhausted,
        "scenario.num_uavs: M = 5 exceeds 4 UAVs per lane (server limit --max-uavs)",
    );
    // None of it changed the group: the next good step equals the library's.
    let mut batch = StepBatch::default();
    s.step_both(id, &mut local, &fleet_actions(1, 2), false, &mut batch)
        .await;
}
