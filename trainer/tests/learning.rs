//! The end-to-end learning test: TD3-TDCTM with small networks on a small scenario (K = 5 nodes
//! in a 500 m city, 100-step episodes) must learn to complete missions within 500 episodes.
//!
//! It trains on `configs/quickstart.toml`, the main job's configuration. Measured (release
//! build): completion 22% over episodes 1–50 and 94% over episodes 451–500; the deterministic
//! policy completes 23 of 25 evaluation episodes. With trainer seeds 1, 2, 3 the last 50 episodes complete 88%, 86% and 92%
//! (after 300 episodes the same seeds were only at 42–90%, too close to any bar). The bar below
//! leaves that margin for other libtorch CPU kernels, which round differently.

#![allow(clippy::unwrap_used)]

use uavdc_trainer::TrainConfig;
use uavdc_trainer::train::train;

#[test]
fn td3_learns_to_complete_missions_on_a_small_scenario() {
    let dir = std::env::temp_dir().join(format!("uavdc-learning-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    // The main job's configuration, so that the README's quick start and this test are one run.
    let quickstart = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/quickstart.toml");
    let c = TrainConfig {
        run_dir: dir.clone(),
        checkpoint_every: 0,
        ..TrainConfig::from_path(std::path::Path::new(quickstart)).unwrap()
    };
    train(c, false, false).unwrap();
    let recs = uavdc_trainer::metrics::read(&dir).unwrap();
    let rate = |r: &[uavdc_trainer::metrics::EpisodeRecord]| {
        r.iter().filter(|e| e.completed).count() as f64 / r.len() as f64
    };
    let (first, last) = (rate(&recs[..50]), rate(&recs[450..]));
    assert!(last >= 0.7, "completion over the last 50 episodes: {last}");
    assert!(last >= first + 0.2, "no learning: {first} → {last}");
    std::fs::remove_dir_all(dir).unwrap();
}
