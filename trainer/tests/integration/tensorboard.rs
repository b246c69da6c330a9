//! `trainer train` writes TensorBoard event files that TensorBoard's own reader
//! (`EventAccumulator`, from the `tensorboard` package in the project venv) reads back: every
//! per-episode metric with one point per episode, across a resume, and the config as text.

#![allow(clippy::unwrap_used)]

use std::process::Command;

use uavdc_trainer::TrainConfig;
use uavdc_trainer::train::train;

const READER: &str = r#"
import json, sys
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
ea = EventAccumulator(sys.argv[1], size_guidance={"scalars": 0, "tensors": 0})
ea.Reload()
tags = ea.Tags()
out = {t: [e.step for e in ea.Scalars(t)] for t in tags["scalars"]}
out["config"] = [e.tensor_proto.string_val[0].decode() for e in ea.Tensors("config")]
print(json.dumps(out))
"#;

#[test]
fn tensorboard_reads_every_metric_once_per_episode_across_a_resume() {
    let dir = std::env::temp_dir().join(format!("uavdc-tensorboard-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let quickstart = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/quickstart.toml");
    let mut c = TrainConfig {
        run_dir: dir.clone(),
        episodes: 25,
        checkpoint_every: 0,
        ..TrainConfig::from_path(std::path::Path::new(quickstart)).unwrap()
    };
    train(c.clone(), false, false).unwrap();
    c.episodes = 40;
    train(c, true, false).unwrap();
    let files = std::fs::read_dir(&dir)
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .file_name()
                .to_string_lossy()
                .starts_with("events.out.tfevents.")
        })
        .count();
    assert_eq!(files, 2, "one event file per invocation");

    let python = concat!(env!("CARGO_MANIFEST_DIR"), "/../.venv/bin/python");
    let out = Command::new(python)
        .args(["-c", READER])
        .arg(&dir)
        .output()
        .unwrap_or_else(|e| panic!("{python}: {e} (scripts/setup.sh --python makes the venv)"));
    assert!(
        out.status.success(),
        "TensorBoard's reader failed (is tensorboard in the venv? scripts/setup.sh --python): {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let read: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let episodes: Vec<u64> = (1..=40).collect();
    let recs = uavdc_trainer::metrics::read(&dir).unwrap();
    for tag in [
        "episode/return",
        "episode/steps",
        "episode/completed",
        "episode/completion_time",
        "episode/energy_kj",
        "episode/served",
        "episode/los_ratio",
        "episode/path_length",
        "episode/boundary_violations",
        "explore/sigma",
        "speed/updates_per_s",
        "speed/env_steps_per_s",
        "train/updates",
        "train/env_steps",
    ] {
        let steps: Vec<u64> = serde_json::from_value(read[tag].clone())
            .unwrap_or_else(|_| panic!("{tag} missing: {read}"));
        assert_eq!(steps, episodes, "{tag}");
    }
    // The losses: one point for every episode that had updates.
    let with_loss: Vec<u64> = recs
        .iter()
        .filter(|r| r.critic_loss.is_some())
        .map(|r| r.episode)
        .collect();
    assert!(!with_loss.is_empty());
    let critic: Vec<u64> = serde_json::from_value(read["loss/critic"].clone()).unwrap();
    assert_eq!(critic, with_loss);
    let config = read["config"].as_array().unwrap();
    assert_eq!(config.len(), 2);
    assert!(config[0].as_str().unwrap().contains("[td3]"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn no_tensorboard_writes_no_event_file() {
    let dir = std::env::temp_dir().join(format!("uavdc-no-tensorboard-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let quickstart = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/quickstart.toml");
    let c = TrainConfig {
        run_dir: dir.clone(),
        episodes: 3,
        tensorboard: false,
        ..TrainConfig::from_path(std::path::Path::new(quickstart)).unwrap()
    };
    train(c, false, false).unwrap();
    assert!(std::fs::read_dir(&dir).unwrap().all(|e| {
        !e.unwrap()
            .file_name()
            .to_string_lossy()
            .contains("tfevents")
    }));
    std::fs::remove_dir_all(&dir).unwrap();
}
