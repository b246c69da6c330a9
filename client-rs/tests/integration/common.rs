//! What the client's tests share: a runtime, a short-episode scenario and fixed actions.

#![allow(dead_code)]

use std::time::Duration;

use uavdc_client::{ConnectOptions, EnvPool, LaneState, RetryPolicy, pb};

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

/// Lanes in the tests' pools.
pub const LANES: usize = 4;

/// Quick retries, so that a lost server is given up on within a test's time; re-resolving a
/// `dns:` target every `resolve_every`.
pub fn fast_retry(resolve_every: Duration) -> RetryPolicy {
    RetryPolicy {
        base: Duration::from_millis(20),
        max: Duration::from_millis(100),
        max_failures: 3,
        call_timeout: Duration::from_secs(10),
        resolve_every,
    }
}

/// A pool of [`LANES`] lanes (episode seeds 10, 11, …) over `urls` on [`scenario`], and their
/// first observations.
pub async fn pool(urls: &[String], retry: RetryPolicy) -> (EnvPool, Vec<f32>) {
    let lanes: Vec<LaneState> = (0..LANES as u64)
        .map(|i| LaneState {
            seed: 10 + i,
            history: vec![],
        })
        .collect();
    EnvPool::connect(
        urls,
        &ConnectOptions::default(),
        scenario(),
        lanes,
        pb::AutoresetMode::AutoresetSameStep,
        retry,
    )
    .await
    .expect("the pool connects")
}
