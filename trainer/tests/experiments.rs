//! Every experiment's quick preset runs end to end against an embedded server and writes its
//! numbers, table and figures; a second run skips the finished work.

#![allow(clippy::unwrap_used)]

use std::time::SystemTime;

use uavdc_trainer::experiments::{ALL, Preset, run};

#[test]
fn every_quick_experiment_writes_its_results_and_resumes_without_redoing_work() {
    let root = std::env::temp_dir().join(format!("uavdc-experiments-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    for id in ALL {
        let out = root.join(id);
        let files = run(id, Preset::Quick, &out, &[]).unwrap();
        for f in ["results.json", "table.md"] {
            assert!(files.contains(&out.join(f)), "{id}: {files:?}");
        }
        for f in &files {
            let len = std::fs::metadata(f).unwrap().len();
            assert!(len > 100, "{id}: {} has {len} bytes", f.display());
        }
        assert!(
            files
                .iter()
                .any(|f| f.extension().is_some_and(|e| e == "png")),
            "{id}"
        );
        let table = std::fs::read_to_string(out.join("table.md")).unwrap();
        let row = match id {
            "e4" => "no-reward-shaping",
            "e7" => "gamma=0.8",
            _ => "td3",
        };
        assert!(table.contains(row), "{id}: {table}");
    }
    assert!(root.join("e8/e8-3d.png").exists());
    let e2 = std::fs::read_to_string(root.join("e2/table.md")).unwrap();
    for p in ["scan", "aco", "rrt", "oracle"] {
        assert!(e2.contains(p), "{e2}");
    }
    // Resume: nothing is trained or evaluated again.
    let jobs = root.join("jobs");
    let stamp = |p: &std::path::Path| std::fs::metadata(p).unwrap().modified().unwrap();
    let before: Vec<(std::path::PathBuf, SystemTime)> = std::fs::read_dir(&jobs)
        .unwrap()
        .map(|e| e.unwrap().path())
        .map(|p| {
            let f = if p.is_dir() {
                p.join("checkpoint.safetensors")
            } else {
                p.clone()
            };
            (f.clone(), stamp(&f))
        })
        .collect();
    run("e2", Preset::Quick, &root.join("e2"), &[]).unwrap();
    run("e4", Preset::Quick, &root.join("e4"), &[]).unwrap();
    for (f, t) in before {
        assert_eq!(stamp(&f), t, "{} was redone", f.display());
    }
    std::fs::remove_dir_all(root).unwrap();
}
