//! What the client's tests share: a runtime, a short-episode scenario and fixed actions.

#![allow(dead_code)]

use uavdc_client::pb;

pub fn rt() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("a runtime")
}

pub fn scenario() -> pb::Scenario {
    // Short episodes, so that the tests' steps cross episode ends (and autoresets).
    pb::Scenario {
        num_nodes: Some(8),
        max_steps: Some(40),
        ..Default::default()
    }
}

/// Lane `l`'s `[θ, v]` at step `t`.
pub fn action(l: usize, t: usize) -> [f32; 2] {
    [
        ((t * 7 + l * 13) % 628) as f32 / 100.0,
        5.0 + (l % 3) as f32 * 5.0,
    ]
}
