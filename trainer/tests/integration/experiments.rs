//! Every experiment's quick preset runs end to end against an embedded server and writes its
//! numbers, table and figures; a second run skips the finished work.

#![allow(clippy::unwrap_used)]

use std::time::SystemTime;

use uavdc_trainer::experiments::{Experiment, Preset, run};

#[test]
fn every_quick_experiment_writes_its_results_and_resumes_without_redoing_work() {
    let root = std::env::temp_dir().join(format!("uavdc-experiments-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    for id in Experiment::ALL {
        let out = root.join(id.id());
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
            Experiment::E4 => "no-reward-shaping",
            Experiment::E7 => "gamma=0.8",
            Experiment::E10 => "altitude-control",
            _ => "td3",
        };
        assert!(table.contains(row), "{id}: {table}");
    }
    assert!(root.join("e8/e8-3d.png").exists());
    let e2 = std::fs::read_to_string(root.join("e2/table.md")).unwrap();
    for p in ["scan", "aco", "rrt", "oracle"] {
        assert!(e2.contains(p), "{e2}");
    }
    // E9 has the shared fleet learner beside the joint one at M = 2.
    let e9 = std::fs::read_to_string(root.join("e9/table.md")).unwrap();
    assert!(e9.contains("td3-shared"), "{e9}");
    // E10 evaluates the baselines at both arms, and the altitude Oracle where altitude control is
    // on (only there).
    let e10 = std::fs::read_to_string(root.join("e10/table.md")).unwrap();
    assert!(
        e10.contains("| greedy |") && e10.matches("| oracle-alt |").count() == 2,
        "{e10}"
    );
    // Its test table names each row's arm point by the learned arm there.
    assert!(
        e10.contains("| at | arm |") && e10.contains("| altitude-control | greedy |"),
        "{e10}"
    );
    // Every finished job ships its policy-only checkpoint, evaluation and how it stopped.
    for name in ["k4", "k6", "k5-all-tricks", "k5-no-reward-shaping", "k8"] {
        let dir = root.join("jobs/quick").join(name);
        for f in ["policy.safetensors", "eval.json", "stop.json", "done.json"] {
            assert!(dir.join(f).exists(), "{}: no {f}", dir.display());
        }
    }
    let e4 = std::fs::read_to_string(root.join("e4/table.md")).unwrap();
    assert!(
        e4.contains("## Runs") && e4.contains("budget: 40 of 40"),
        "{e4}"
    );
    // Resume: nothing is trained or evaluated again.
    let jobs = root.join("jobs/quick");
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
    run(Experiment::E2, Preset::Quick, &root.join("e2"), &[]).unwrap();
    run(Experiment::E4, Preset::Quick, &root.join("e4"), &[]).unwrap();
    for (f, t) in before {
        assert_eq!(stamp(&f), t, "{} was redone", f.display());
    }
    // A job trained on the experiment's embedded server records no server URL (that one died
    // with the experiment), so a plain `trainer train --resume` of its folder starts its own.
    let job = jobs.join("k5-all-tricks");
    let cfg = std::fs::read_to_string(job.join("config.toml")).unwrap();
    assert!(cfg.contains("envs = []"), "{cfg}");
    let resumed = std::process::Command::new(env!("CARGO_BIN_EXE_trainer"))
        .args([
            "--log",
            "warn",
            "train",
            "--resume",
            "--no-progress",
            "--episodes",
            "41",
        ])
        .arg("--run-dir")
        .arg(&job)
        .output()
        .unwrap();
    assert!(
        resumed.status.success(),
        "{}",
        String::from_utf8_lossy(&resumed.stderr)
    );
    let metrics = std::fs::read_to_string(job.join("metrics.csv")).unwrap();
    assert!(metrics.lines().any(|l| l.starts_with("41,")), "{metrics}");
    std::fs::remove_dir_all(root).unwrap();
}

/// The table part of a `table.md` (the Runs section below it has wall-clock times).
fn tables(p: &std::path::Path) -> String {
    let t = std::fs::read_to_string(p).unwrap();
    t.split("\n## Runs").next().unwrap().to_owned()
}

#[test]
fn jobs_run_as_separate_processes_at_once_merge_into_the_sequential_table() {
    let root = std::env::temp_dir().join(format!("uavdc-jobs-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let (seq, par) = (root.join("seq"), root.join("par"));
    run(Experiment::E2, Preset::Quick, &seq.join("e2"), &[]).unwrap();

    let trainer = env!("CARGO_BIN_EXE_trainer");
    // `trainer experiment e2 --preset quick --out OUT EXTRA…`
    let e2 = |out: &std::path::Path, extra: &[&str]| {
        let mut c = std::process::Command::new(trainer);
        c.args([
            "--log",
            "warn",
            "experiment",
            "e2",
            "--preset",
            "quick",
            "--out",
        ])
        .arg(out)
        .args(extra);
        c
    };
    let out = par.join("e2");
    let cmd = |extra: &[&str]| e2(&out, extra);
    let listed = cmd(&["--list-jobs"]).output().unwrap();
    let listed = String::from_utf8(listed.stdout).unwrap();
    assert!(
        listed.contains("2 jobs") && listed.contains("k4") && listed.contains("pending"),
        "{listed}"
    );
    let models = par.join("models");
    let children: Vec<_> = ["0", "1"]
        .iter()
        .map(|i| {
            cmd(&["--job", i, "--models"])
                .arg(&models)
                .stdout(std::process::Stdio::null())
                .spawn()
                .unwrap()
        })
        .collect();
    // E3 shares E2's runs: its job 0 (K = 4) started at the same time waits for E2's and skips it.
    let shared = std::process::Command::new(trainer)
        .args([
            "--log",
            "warn",
            "experiment",
            "e3",
            "--preset",
            "quick",
            "--job",
            "0",
            "--out",
        ])
        .arg(par.join("e3"))
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    for mut c in children.into_iter().chain([shared]) {
        assert!(c.wait().unwrap().success());
    }
    let k4 = par.join("jobs/quick/k4");
    let invocations = std::fs::read_to_string(k4.join("invocations.jsonl")).unwrap();
    assert_eq!(
        invocations.lines().count(),
        1,
        "k4 trained twice: {invocations}"
    );
    for m in ["k4", "k6"] {
        for f in [
            "config.toml",
            "policy.safetensors",
            "eval.json",
            "metrics.csv",
        ] {
            assert!(models.join(m).join(f).exists(), "models/{m}/{f}");
        }
    }
    let out_of_range = cmd(&["--job", "2"]).output().unwrap();
    assert!(!out_of_range.status.success());
    assert!(String::from_utf8_lossy(&out_of_range.stderr).contains("has 2 jobs"));
    // Every job is done: a run of the whole experiment only merges.
    let merged = cmd(&[]).output().unwrap();
    assert!(
        merged.status.success(),
        "{}",
        String::from_utf8_lossy(&merged.stderr)
    );
    assert!(String::from_utf8_lossy(&merged.stdout).contains("0 of 2 training runs to do"));
    assert_eq!(
        tables(&out.join("table.md")),
        tables(&seq.join("e2/table.md"))
    );
    let listed = cmd(&["--list-jobs"]).output().unwrap();
    assert!(String::from_utf8(listed.stdout).unwrap().contains("done"));
    // A fresh clone has the shipped models but no results: the experiment restores its runs from
    // them instead of training again, and its tables are the same.
    let fresh = root.join("fresh");
    // Before that, --list-jobs with --models shows them as shipped, with the episodes their runs
    // trained and the model each is restored from, and writes nothing; without it, as pending.
    let list = |c: &mut std::process::Command| -> serde_json::Value {
        serde_json::from_slice(&c.output().unwrap().stdout).unwrap()
    };
    let listing = ["--list-jobs", "--json"];
    let trained = list(&mut e2(&seq.join("e2"), &listing));
    let shipped = list(e2(&fresh.join("e2"), &listing).arg("--models").arg(&models));
    for ((j, t), name) in shipped
        .as_array()
        .unwrap()
        .iter()
        .zip(trained.as_array().unwrap())
        .zip(["k4", "k6"])
    {
        assert_eq!(j["state"], "shipped", "{j}");
        assert_eq!(j["shipped"], models.join(name).to_str().unwrap(), "{j}");
        assert_eq!(j["episodes"], t["episodes"], "{j} against {t}");
        assert_eq!(j["stop"], t["stop"], "{j} against {t}");
    }
    assert!(
        !fresh.exists(),
        "--list-jobs wrote into {}",
        fresh.display()
    );
    let plain = list(&mut e2(&fresh.join("e2"), &listing));
    assert!(
        plain
            .as_array()
            .unwrap()
            .iter()
            .all(|j| j["state"] == "pending" && j["shipped"].is_null()),
        "{plain}"
    );
    // A run with `--models` that must succeed: what it printed.
    let with_models = |out: &std::path::Path, extra: &[&str]| -> String {
        let o = e2(out, extra)
            .arg("--models")
            .arg(&models)
            .output()
            .unwrap();
        let said = String::from_utf8_lossy(&o.stdout).into_owned();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "{said}{err}");
        said
    };
    let said = with_models(&fresh.join("e2"), &[]);
    assert!(said.contains("0 of 2 training runs to do"), "{said}");
    assert!(said.contains("restored from the shipped model"), "{said}");
    let restored = fresh.join("jobs/quick/k4");
    assert_eq!(
        std::fs::read_to_string(restored.join("invocations.jsonl")).unwrap(),
        invocations,
        "k4 trained again"
    );
    assert!(!restored.join("checkpoint.safetensors").exists());
    assert_eq!(
        tables(&fresh.join("e2/table.md")),
        tables(&seq.join("e2/table.md"))
    );
    // With --job too, --models restores every shipped job, not only the chosen one: nothing is
    // left to run, and the tables are written.
    let one = root.join("fresh-job");
    let said = with_models(&one.join("e2"), &["--job", "1"]);
    assert!(said.contains("0 of 1 training runs to do"), "{said}");
    assert!(!said.contains("still to run"), "{said}");
    assert_eq!(
        tables(&one.join("e2/table.md")),
        tables(&seq.join("e2/table.md"))
    );
    // Two processes of the whole experiment started at once (the campaign's lanes): none is
    // trained twice, and the tables are the sequential run's. (Which process trains which job
    // depends on how fast each starts; that a process skips a held job is pinned below.)
    let lanes = root.join("lanes");
    let lane = || {
        e2(&lanes.join("e2"), &[])
            .stdout(std::process::Stdio::piped())
            .spawn()
            .unwrap()
    };
    let outs: Vec<String> = [lane(), lane()]
        .into_iter()
        .map(|c| {
            let o = c.wait_with_output().unwrap();
            assert!(o.status.success());
            String::from_utf8(o.stdout).unwrap()
        })
        .collect();
    for m in ["k4", "k6"] {
        let inv = lanes.join("jobs/quick").join(m).join("invocations.jsonl");
        let inv = std::fs::read_to_string(inv).unwrap();
        assert_eq!(inv.lines().count(), 1, "{m} trained twice: {inv}");
        let by = outs
            .iter()
            .filter(|o| o.contains(&format!("job {m}: training")))
            .count();
        assert_eq!(by, 1, "{m}: {outs:?}");
    }
    assert_eq!(
        tables(&lanes.join("e2/table.md")),
        tables(&seq.join("e2/table.md"))
    );
    let json = |out: &std::path::Path| -> serde_json::Value {
        let listed = e2(out, &["--list-jobs", "--json"]).output().unwrap();
        serde_json::from_slice(&listed.stdout).unwrap()
    };
    let listed = json(&lanes.join("e2"));
    let listed = listed.as_array().unwrap();
    assert_eq!(listed.len(), 2, "{listed:?}");
    for (i, (j, name)) in listed.iter().zip(["k4", "k6"]).enumerate() {
        assert_eq!(j["index"], i, "{j}");
        assert_eq!(j["name"], name, "{j}");
        assert_eq!(j["state"], "done", "{j}");
        assert!(j["episodes"].as_u64().unwrap() > 0, "{j}");
    }
    // The jobs restored from the shipped models (which carry metrics.csv, not metrics.jsonl) list
    // the episodes their runs trained, as the runs' own folders do.
    let (restored, trained) = (json(&fresh.join("e2")), json(&seq.join("e2")));
    for (r, t) in restored
        .as_array()
        .unwrap()
        .iter()
        .zip(trained.as_array().unwrap())
    {
        assert_eq!(r["state"], "done", "{r}");
        assert_eq!(r["episodes"], t["episodes"], "{r} against {t}");
    }
    // With --no-wait a job another process holds (here this test, by its lock) is left to it:
    // the rest is trained, no tables are written, and --list-jobs shows the held job as training.
    let nowait = root.join("nowait");
    let held = nowait.join("jobs/quick/k4");
    std::fs::create_dir_all(&held).unwrap();
    let lock = std::fs::File::create(held.join(".lock")).unwrap();
    lock.lock().unwrap();
    let ran = e2(&nowait.join("e2"), &["--no-wait"]).output().unwrap();
    let said = String::from_utf8_lossy(&ran.stdout);
    assert!(ran.status.success(), "{said}");
    assert!(
        said.contains("job k4: left to the process working on it")
            && said.contains("job k6: training"),
        "{said}"
    );
    assert!(!held.join("metrics.jsonl").exists(), "k4 was trained");
    assert!(!nowait.join("e2/table.md").exists());
    let listed = json(&nowait.join("e2"));
    assert_eq!(listed[0]["state"], "training", "{listed}");
    assert_eq!(listed[1]["state"], "done", "{listed}");
    // Without --no-wait the process skips the held job, and once the rest is done waits for it:
    // k4 is trained only after this test lets go of it, and then the tables are written.
    let mut child = e2(&nowait.join("e2"), &[])
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = std::io::BufRead::lines(std::io::BufReader::new(child.stdout.take().unwrap()));
    let mut said = String::new();
    for l in lines.by_ref() {
        let l = l.unwrap();
        said.push_str(&l);
        said.push('\n');
        if l.contains("job k4: another process is working on it; waiting") {
            break;
        }
    }
    assert!(
        said.contains("job k4: another process is working on it; on to the next")
            && said.contains("waiting for it to finish"),
        "{said}"
    );
    assert!(
        !held.join("metrics.jsonl").exists(),
        "k4 was trained while held"
    );
    drop(lock);
    let rest: String = lines.map(|l| l.unwrap() + "\n").collect();
    assert!(child.wait().unwrap().success(), "{said}{rest}");
    assert!(rest.contains("job k4: training"), "{rest}");
    assert_eq!(
        tables(&nowait.join("e2/table.md")),
        tables(&seq.join("e2/table.md"))
    );
    std::fs::remove_dir_all(root).unwrap();
}

#[test]
fn tables_only_tabulates_the_jobs_done_so_far_and_names_the_rest() {
    use uavdc_trainer::experiments::{Options, run_with};
    let root = std::env::temp_dir().join(format!("uavdc-tables-only-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let out = root.join("e4");
    let tables_only = Options {
        tables_only: true,
        ..Options::default()
    };
    let e = run_with(Experiment::E4, Preset::Quick, &out, &[], &tables_only).unwrap_err();
    assert!(
        format!("{e:#}").contains("none of its 5 jobs is done yet"),
        "{e:#}"
    );
    assert!(!out.join("table.md").exists());
    let one = Options {
        job: Some(2),
        ..Options::default()
    };
    // One job of five: no tables yet.
    assert!(
        run_with(Experiment::E4, Preset::Quick, &out, &[], &one)
            .unwrap()
            .is_empty()
    );
    let files = run_with(Experiment::E4, Preset::Quick, &out, &[], &tables_only).unwrap();
    assert!(files.contains(&out.join("table.md")), "{files:?}");
    assert!(out.join("e4.png").exists());
    let table = std::fs::read_to_string(out.join("table.md")).unwrap();
    assert!(
        table.starts_with("> Partial: 1 of 5 jobs done; still to run: k5-all-tricks, k5-no-information-enhancement, k5-no-dimension-spread, k5-no-done-or-terminated."),
        "{table}"
    );
    assert!(table.contains("| no-reward-shaping |"), "{table}");
    assert!(!table.contains("| all-tricks |"), "{table}");
    let e = run_with(
        Experiment::E4,
        Preset::Quick,
        &out,
        &[],
        &Options {
            job: Some(0),
            tables_only: true,
            ..Options::default()
        },
    )
    .unwrap_err();
    assert!(format!("{e:#}").contains("takes no --job"), "{e:#}");
    std::fs::remove_dir_all(root).unwrap();
}

/// `--seeds 2` of a quick experiment: seed 1's job is seed 0's with `seed = 1`, named `-s1`; two
/// processes running one job each at once merge into the sequential run's tables, whose
/// test-missions table aggregates both seeds against the Oracle. `trainer eval --set` of a job
/// flies the named set, pairs it with the Oracle on the same missions and caches the Oracle.
#[test]
fn seeds_run_as_two_processes_at_once_merge_into_the_sequential_table() {
    use uavdc_trainer::experiments::{Options, run_with};
    let root = std::env::temp_dir().join(format!("uavdc-seeds-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let (seq, par) = (root.join("seq"), root.join("par"));
    let two = Options {
        seeds: Some(2),
        ..Options::default()
    };
    run_with(Experiment::E8, Preset::Quick, &seq.join("e8"), &[], &two).unwrap();
    let trainer = env!("CARGO_BIN_EXE_trainer");
    let e8 = |extra: &[&str]| {
        let mut c = std::process::Command::new(trainer);
        c.args([
            "--log",
            "warn",
            "experiment",
            "e8",
            "--preset",
            "quick",
            "--seeds",
            "2",
            "--out",
        ])
        .arg(par.join("e8"))
        .args(extra);
        c
    };
    let listed = String::from_utf8(e8(&["--list-jobs"]).output().unwrap().stdout).unwrap();
    assert!(
        listed.contains("2 jobs") && listed.contains("k8-s1"),
        "{listed}"
    );
    let children: Vec<_> = ["0", "1"]
        .iter()
        .map(|i| {
            e8(&["--job", i])
                .stdout(std::process::Stdio::null())
                .spawn()
                .unwrap()
        })
        .collect();
    for mut c in children {
        assert!(c.wait().unwrap().success());
    }
    let merged = e8(&[]).output().unwrap();
    assert!(
        merged.status.success(),
        "{}",
        String::from_utf8_lossy(&merged.stderr)
    );
    let table = tables(&par.join("e8/table.md"));
    assert_eq!(table, tables(&seq.join("e8/table.md")));
    assert!(
        table.contains("## On the test missions (100 missions"),
        "{table}"
    );
    assert!(table.contains("| 8 | td3 | 2 |"), "{table}");
    let arms: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(par.join("e8/results-test.json")).unwrap())
            .unwrap();
    assert_eq!(arms[0]["runs"], serde_json::json!(["k8", "k8-s1"]));
    assert_eq!(arms[0]["interval_over"], "seeds");
    assert_eq!(arms[0]["ratios"]["runs"], 2);
    assert_eq!(arms[0]["ratios"]["tasks"], 100);
    assert!(par.join("e8/e8-profile.png").exists());
    let jobs = par.join("jobs/quick");
    let s1 = uavdc_trainer::TrainConfig::from_path(&jobs.join("k8-s1/config.toml")).unwrap();
    let s0 = uavdc_trainer::TrainConfig::from_path(&jobs.join("k8/config.toml")).unwrap();
    assert_eq!((s0.seed, s1.seed), (0, 1));
    assert_eq!(
        uavdc_trainer::TrainConfig {
            seed: 0,
            run_dir: s0.run_dir.clone(),
            ..s1.clone()
        },
        s0,
        "seed 1's job differs from seed 0's in its seed only"
    );
    // Two seeds learn apart: their metrics differ.
    assert_ne!(
        std::fs::read_to_string(jobs.join("k8/metrics.csv")).unwrap(),
        std::fs::read_to_string(jobs.join("k8-s1/metrics.csv")).unwrap()
    );
    let bad = e8(&["--seeds", "0", "--list-jobs"]).output().unwrap();
    assert!(!bad.status.success());

    // `trainer eval --set validation` of a job: the set's 50 missions, recorded, paired with the
    // Oracle on the same missions (cached: the second evaluation flies no Oracle and reports
    // the same bits); a named set and --episodes do not go together.
    let cache = root.join("cache");
    let eval = |extra: &[&str]| {
        std::process::Command::new(trainer)
            .args(["--log", "warn", "eval", "--checkpoint"])
            .arg(jobs.join("k8"))
            .arg("--cache")
            .arg(&cache)
            .args(extra)
            .output()
            .unwrap()
    };
    let first = eval(&["--set", "validation"]);
    assert!(
        first.status.success(),
        "{}",
        String::from_utf8_lossy(&first.stderr)
    );
    let text = String::from_utf8_lossy(&first.stdout);
    assert!(
        text.contains("missions: validation (50 from episode seed 2000000)"),
        "{text}"
    );
    assert!(text.contains("time / oracle's      IQM"), "{text}");
    let path = jobs.join("k8/eval-validation.json");
    let report: uavdc_trainer::eval::EvalReport =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let missions = report.missions.clone().unwrap();
    assert_eq!(
        (missions.set.as_str(), missions.first_seed, missions.count),
        ("validation", 2_000_000, 50)
    );
    let seeds: Vec<u64> = report.per_episode.iter().map(|e| e.seed).collect();
    assert_eq!(seeds, (2_000_000..2_000_050).collect::<Vec<_>>());
    let paired = report.versus_oracle.clone().unwrap();
    assert_eq!(
        (paired.reference.as_str(), paired.ratios.len()),
        ("oracle", 50)
    );
    let cached: Vec<_> = std::fs::read_dir(&cache)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(cached.len(), 1, "{cached:?}");
    let name = cached[0]
        .file_name()
        .unwrap()
        .to_string_lossy()
        .into_owned();
    assert!(name.starts_with("oracle-validation-"), "{name}");
    let stamp = std::fs::metadata(&cached[0]).unwrap().modified().unwrap();
    assert!(eval(&["--set", "validation"]).status.success());
    assert_eq!(
        std::fs::metadata(&cached[0]).unwrap().modified().unwrap(),
        stamp
    );
    let again: uavdc_trainer::eval::EvalReport =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    // The same bits, with the Oracle read back from the cache (compared piece by piece: a
    // failing report would print some megabytes).
    assert!(
        again.per_episode == report.per_episode,
        "the policy's episodes changed"
    );
    assert!(
        again.versus_oracle == report.versus_oracle,
        "the pairing changed with the cached Oracle: {:?} against {:?}",
        again.versus_oracle.map(|p| p.ratio_iqm),
        report.versus_oracle.map(|p| p.ratio_iqm)
    );
    let both = eval(&["--set", "test", "--episodes", "3"]);
    assert!(!both.status.success());
    assert!(String::from_utf8_lossy(&both.stderr).contains("--episodes"));
    std::fs::remove_dir_all(root).unwrap();
}
