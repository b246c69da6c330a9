//! The end-to-end learning test: TD3-TDCTM with small networks on a small scenario (K = 5 nodes
//! in a 500 m city, 100-step episodes) must learn to complete missions within 1500 episodes.
//!
//! It trains on `configs/quickstart.toml`, the main job's configuration. Measured (release
//! build, trainer seeds 0, 1, 2, 3): completion 16 %, 40 %, 2 %, 26 % over episodes 1–50 and
//! 100 %, 100 %, 94 %, 100 % over episodes 1451–1500; the deterministic policy of seed 0
//! completes 25 of 25 evaluation episodes in 33.96 ± 8.91 s. Another rounding of the update or of
//! acting (other CPU kernels) changes the run; on one machine runs are bit-identical.
//!
//! The same run in bf16 (`[td3] precision = "bf16"`, seed 0): completion 42 % over episodes 1–50
//! and 100 % over 1451–1500; its policy completes 25 of 25 evaluation episodes in
//! 39.92 ± 24.11 s.

#![allow(clippy::unwrap_used)]

use uavdc_trainer::TrainConfig;
use uavdc_trainer::config::Precision;
use uavdc_trainer::train::train;

#[test]
fn td3_learns_to_complete_missions_on_a_small_scenario() {
    learns(Precision::F32);
}

#[test]
fn td3_learns_to_complete_missions_on_a_small_scenario_in_bf16() {
    if let Err(e) = Precision::Bf16.check_supported() {
        // Refused up front, naming what the CPU lacks, rather than emulated.
        assert!(e.contains("avx512_bf16 nor amx_bf16"), "{e}");
        eprintln!("not run: {e}");
        return;
    }
    learns(Precision::Bf16);
}

fn learns(precision: Precision) {
    let dir =
        std::env::temp_dir().join(format!("uavdc-learning-{precision}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    // The main job's configuration, so that the README's quick start and this test are one run.
    let quickstart = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/quickstart.toml");
    let mut c = TrainConfig {
        run_dir: dir.clone(),
        checkpoint_every: 0,
        ..TrainConfig::from_path(std::path::Path::new(quickstart)).unwrap()
    };
    c.td3.precision = precision;
    train(c, false, false).unwrap();
    let recs = uavdc_trainer::metrics::read(&dir).unwrap();
    let rate = |r: &[uavdc_trainer::metrics::EpisodeRecord]| {
        r.iter().filter(|e| e.completed).count() as f64 / r.len() as f64
    };
    let n = recs.len();
    assert_eq!(n, 1500);
    let (first, last) = (rate(&recs[..50]), rate(&recs[n - 50..]));
    assert!(last >= 0.7, "completion over the last 50 episodes: {last}");
    assert!(last >= first + 0.2, "no learning: {first} → {last}");
    std::fs::remove_dir_all(dir).unwrap();
}
