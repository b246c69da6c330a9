//! Every malformed request gets a precise status naming the field and changes no state; afterwards
//! the server still serves another client correctly.

use tonic::Code;
use uavdc_proto::v1 as pb;
use uavdc_server::{Limits, ServerConfig};
use uavdc_sim::StepBatch;
use uavdc_tests::{TestServer, local_twin, obs, scenario};

use crate::unary::actions;

/// Checks that `r` was refused with `code` and a message containing `needle`.
#[track_caller]
pub(crate) fn refused<T: std::fmt::Debug>(
    r: Result<tonic::Response<T>, tonic::Status>,
    code: Code,
    needle: &str,
) {
    let e = r.expect_err("the request must be refused");
    assert_eq!(e.code(), code, "{}", e.message());
    assert!(
        e.message().contains(needle),
        "{:?} should name {needle:?}",
        e.message()
    );
}

pub(crate) fn create(sc: pb::Scenario, lanes: u32) -> pb::CreateGroupRequest {
    pb::CreateGroupRequest {
        scenario: Some(sc),
        num_lanes: lanes,
        autoreset: 0,
    }
}

pub(crate) fn step(id: u64, actions: Vec<f32>) -> pb::StepRequest {
    pb::StepRequest {
        lanes: vec![],
        group_id: id,
        actions,
        want_info: false,
    }
}

#[tokio::test]
async fn malformed_requests_are_refused_precisely_and_change_nothing() {
    let config = ServerConfig {
        limits: Limits {
            max_groups: 8,
            max_lanes: 64,
            max_nodes: 200,
            max_message_bytes: 1 << 20,
            ..Limits::default()
        },
        ..ServerConfig::default()
    };
    let mut s = TestServer::start(config).await;

    // A reference group, stepped in lockstep with a local copy; bad requests must not disturb it.
    let sc = scenario(12);
    let (gid, _) = s.create(sc.clone(), 2).await;
    let mut local = local_twin(&sc, 2);
    let (fresh, _) = s.create(scenario(4), 1).await; // never reset

    let c = &mut s.client;
    // CreateGroup
    refused(
        c.create_group(create(scenario(0), 1)).await,
        Code::InvalidArgument,
        "scenario.num_nodes",
    );
    refused(
        c.create_group(create(scenario(5), 0)).await,
        Code::InvalidArgument,
        "num_lanes",
    );
    refused(
        c.create_group(create(scenario(5), 65)).await,
        Code::ResourceExhausted,
        "num_lanes",
    );
    refused(
        c.create_group(create(scenario(5), u32::MAX)).await,
        Code::ResourceExhausted,
        "--max-lanes",
    );
    refused(
        c.create_group(create(scenario(201), 1)).await,
        Code::ResourceExhausted,
        "scenario.num_nodes",
    );
    for (sc, field) in [
        (
            pb::Scenario {
                area_side: Some(-5.0),
                ..Default::default()
            },
            "scenario.area_side",
        ),
        (
            pb::Scenario {
                area_side: Some(f64::NAN),
                ..Default::default()
            },
            "scenario.area_side",
        ),
        (
            pb::Scenario {
                altitude: Some(f64::INFINITY),
                ..Default::default()
            },
            "scenario.altitude",
        ),
        (
            pb::Scenario {
                max_steps: Some(0),
                ..Default::default()
            },
            "scenario.max_steps",
        ),
        (
            pb::Scenario {
                built_up_ratio: Some(1.5),
                ..Default::default()
            },
            "scenario.built_up_ratio",
        ),
        (
            pb::Scenario {
                height_min: Some(60.0),
                ..Default::default()
            },
            "scenario.height_max",
        ),
        (
            pb::Scenario {
                propulsion: Some(pb::Propulsion {
                    tip_speed: Some(0.0),
                    ..Default::default()
                }),
                ..Default::default()
            },
            "scenario.propulsion.tip_speed",
        ),
        (
            pb::Scenario {
                explicit_map: Some(pb::ExplicitMap {
                    buildings: vec![],
                    nodes: vec![pb::Point { x: 5.0, y: 5.0 }, pb::Point { x: -1.0, y: 5.0 }],
                }),
                ..Default::default()
            },
            "scenario.map.nodes[1]",
        ),
        (
            pb::Scenario {
                explicit_map: Some(pb::ExplicitMap {
                    buildings: vec![pb::Building {
                        x0: 0.0,
                        y0: 0.0,
                        x1: 10.0,
                        y1: 10.0,
                        height: 20.0,
                    }],
                    nodes: vec![pb::Point { x: 5.0, y: 5.0 }],
                }),
                ..Default::default()
            },
            "inside building 0",
        ),
        (
            pb::Scenario {
                explicit_map: Some(pb::ExplicitMap {
                    buildings: vec![pb::Building {
                        x0: 10.0,
                        y0: 0.0,
                        x1: 0.0,
                        y1: 10.0,
                        height: 20.0,
                    }],
                    nodes: vec![pb::Point { x: 50.0, y: 50.0 }],
                }),
                ..Default::default()
            },
            "scenario.map.buildings[0]",
        ),
        (
            pb::Scenario {
                num_nodes: Some(3),
                explicit_map: Some(pb::ExplicitMap {
                    buildings: vec![],
                    nodes: vec![pb::Point { x: 5.0, y: 5.0 }],
                }),
                ..Default::default()
            },
            "scenario.num_nodes",
        ),
    ] {
        refused(
            c.create_group(create(sc, 1)).await,
            Code::InvalidArgument,
            field,
        );
    }
    refused(
        c.create_group(create(
            pb::Scenario {
                area_side: Some(1e9),
                ..Default::default()
            },
            1,
        ))
        .await,
        Code::ResourceExhausted,
        "scenario.area_side",
    );
    refused(
        c.create_group(create(
            pb::Scenario {
                max_steps: Some(u32::MAX),
                ..Default::default()
            },
            1,
        ))
        .await,
        Code::ResourceExhausted,
        "scenario.max_steps",
    );
    refused(
        c.create_group(pb::CreateGroupRequest {
            autoreset: 9,
            ..create(scenario(3), 1)
        })
        .await,
        Code::InvalidArgument,
        "autoreset",
    );
    // A huge request body: over the message limit.
    let huge = pb::Scenario {
        explicit_map: Some(pb::ExplicitMap {
            buildings: vec![
                pb::Building {
                    x0: 1.0,
                    y0: 1.0,
                    x1: 2.0,
                    y1: 2.0,
                    height: 3.0
                };
                40_000
            ],
            nodes: vec![pb::Point { x: 5.0, y: 5.0 }],
        }),
        ..Default::default()
    };
    refused(
        c.create_group(create(huge, 1)).await,
        Code::ResourceExhausted,
        "--max-message-bytes",
    );

    // Reset
    let reset = |id: u64, lanes: Vec<u32>, seeds: Vec<u64>| pb::ResetRequest {
        group_id: id,
        lanes,
        seeds,
        want_info: false,
    };
    refused(
        c.reset(reset(12345, vec![], vec![1, 2])).await,
        Code::NotFound,
        "group 12345",
    );
    refused(
        c.reset(reset(gid, vec![], vec![1])).await,
        Code::InvalidArgument,
        "seeds",
    );
    refused(
        c.reset(reset(gid, vec![2], vec![1])).await,
        Code::InvalidArgument,
        "lanes[0]",
    );
    refused(
        c.reset(reset(gid, vec![1, 1], vec![1, 2])).await,
        Code::InvalidArgument,
        "lanes[1]",
    );

    // Step before reset, on any lane.
    refused(
        c.step(step(gid, actions(0, 2))).await,
        Code::FailedPrecondition,
        "lane 0",
    );
    refused(
        c.step(step(fresh, vec![0.0, 1.0])).await,
        Code::FailedPrecondition,
        "Reset",
    );

    let r = c
        .reset(reset(gid, vec![], vec![8, 9]))
        .await
        .unwrap()
        .into_inner();
    let mut want = Vec::new();
    local.reset(None, &[8, 9], &mut want, None).unwrap();
    assert_eq!(obs(&r.obs), want);
    let mut batch = StepBatch::default();
    for t in 0..20 {
        c.step(step(gid, actions(t, 2))).await.unwrap();
        local.step(&actions(t, 2), &mut batch, false).unwrap();
    }

    // Step
    refused(
        c.step(step(gid, vec![0.0, 1.0])).await,
        Code::InvalidArgument,
        "actions",
    );
    refused(
        c.step(step(gid, vec![0.0; 5])).await,
        Code::InvalidArgument,
        "expected 2 values",
    );
    refused(
        c.step(step(gid, vec![0.0, 1.0, f32::NAN, 1.0])).await,
        Code::InvalidArgument,
        "actions[2]",
    );
    refused(
        c.step(step(gid, vec![0.0, 1.0, 0.0, f32::NEG_INFINITY]))
            .await,
        Code::InvalidArgument,
        "actions[3]",
    );
    refused(
        c.step(step(777, vec![0.0, 1.0])).await,
        Code::NotFound,
        "group 777",
    );
    let subset = |lanes: Vec<u32>, actions: Vec<f32>| pb::StepRequest {
        lanes,
        ..step(gid, actions)
    };
    refused(
        c.step(subset(vec![2], vec![0.0, 1.0])).await,
        Code::InvalidArgument,
        "lanes[0]",
    );
    refused(
        c.step(subset(vec![0, 0], vec![0.0; 4])).await,
        Code::InvalidArgument,
        "lanes[1]",
    );
    refused(
        c.step(subset(vec![1], vec![0.0; 4])).await,
        Code::InvalidArgument,
        "per stepped lane",
    );
    // Describe / Close
    refused(
        c.describe(pb::DescribeRequest { group_id: 0 }).await,
        Code::NotFound,
        "group 0",
    );
    refused(
        c.close(pb::CloseRequest { group_id: 4242 }).await,
        Code::NotFound,
        "group 4242",
    );
    c.close(pb::CloseRequest { group_id: fresh }).await.unwrap();
    refused(
        c.step(step(fresh, vec![0.0, 1.0])).await,
        Code::NotFound,
        "closed",
    );
    refused(
        c.close(pb::CloseRequest { group_id: fresh }).await,
        Code::NotFound,
        "group",
    );

    // Too many groups.
    let mut extra = Vec::new();
    loop {
        match c.create_group(create(scenario(2), 1)).await {
            Ok(r) => extra.push(r.into_inner().group_id),
            Err(e) => {
                assert_eq!(e.code(), Code::ResourceExhausted);
                assert!(e.message().contains("--max-groups"), "{}", e.message());
                break;
            }
        }
        assert!(extra.len() <= 8);
    }
    assert_eq!(
        extra.len(),
        7,
        "8 groups at most, the reference group included"
    );
    for id in extra {
        c.close(pb::CloseRequest { group_id: id }).await.unwrap();
    }

    // The reference group continues exactly where it was.
    for t in 20..60 {
        let got = c.step(step(gid, actions(t, 2))).await.unwrap().into_inner();
        local.step(&actions(t, 2), &mut batch, false).unwrap();
        assert_eq!(obs(&got.obs), batch.obs, "step {t}");
        assert_eq!(got.rewards, batch.rewards);
    }
    // And another client is served correctly.
    let mut other = s.connect().await;
    let r = other
        .create_group(create(scenario(6), 3))
        .await
        .unwrap()
        .into_inner();
    let o = other
        .reset(reset(r.group_id, vec![], vec![1, 2, 3]))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(obs(&o.obs).len(), 3 * 15);
}
