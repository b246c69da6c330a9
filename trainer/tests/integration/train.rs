//! End-to-end tests of the trainer against real env-servers over gRPC: exact resume, the reward
//! switch, and a run that loses one of its two servers mid-run.

#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use uavdc_client::ServerProcess;
use uavdc_learner::Backend;
use uavdc_trainer::TrainConfig;
use uavdc_trainer::checkpoint;
use uavdc_trainer::train::{checkpoint_path, train};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("uavdc-trainer-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// A configuration small enough for debug builds: K = 4 on 400 m, 25-step episodes, 32 units.
fn tiny(dir: &Path, episodes: u64) -> TrainConfig {
    let mut c = TrainConfig {
        run_dir: dir.to_path_buf(),
        episodes,
        lanes: 2,
        threads: 1,
        checkpoint_every: 0,
        ..TrainConfig::default()
    };
    c.scenario.area_side = 400.0;
    c.scenario.num_nodes = Some(4);
    c.scenario.max_steps = 25;
    c.td3.hidden = 32.into();
    c.td3.batch_size = 32;
    c.td3.learning_starts = 40;
    c.td3.replay_capacity = 5000;
    c
}

/// Metrics lines without the wall-clock column.
fn metrics_without_time(dir: &Path) -> Vec<String> {
    uavdc_trainer::metrics::read(dir)
        .unwrap()
        .into_iter()
        .map(|mut r| {
            r.wall_s = 0.0;
            serde_json::to_string(&r).unwrap()
        })
        .collect()
}

fn tensors(dir: &Path) -> checkpoint::Tensors {
    checkpoint::read(&checkpoint_path(dir)).unwrap().0
}

/// The runs in `a` (uninterrupted) and `b` (resumed) hold the same checkpoint, bit for bit, and
/// the same metrics.
fn assert_resumed_exactly(a: &Path, b: &Path) {
    let (ta, tb) = (tensors(a), tensors(b));
    assert_eq!(ta.keys().collect::<Vec<_>>(), tb.keys().collect::<Vec<_>>());
    for (k, v) in &ta {
        assert!(
            v.0.iter()
                .zip(&tb[k].0)
                .all(|(x, y)| x.to_bits() == y.to_bits()),
            "{k} differs after resume"
        );
    }
    assert_eq!(metrics_without_time(a), metrics_without_time(b));
}

#[test]
fn resume_equals_an_uninterrupted_run() {
    let (a, b) = (tmp("full"), tmp("split"));
    train(tiny(&a, 10), false, false).unwrap();
    train(tiny(&b, 4), false, false).unwrap();
    // Episodes end mid-step for the other lane: the checkpoint holds its partial episode.
    let s = train(tiny(&b, 10), true, false).unwrap();
    assert!(s.episodes >= 10);
    assert!(s.updates > 0);
    assert_resumed_exactly(&a, &b);
    // A fresh run refuses to overwrite a run directory.
    let e = train(tiny(&a, 10), false, false).unwrap_err();
    assert!(e.to_string().contains("--resume"), "{e}");
    let _ = (std::fs::remove_dir_all(a), std::fs::remove_dir_all(b));
}

/// A checkpoint whose replay tensors are cut short, or whose replay position does not fit, is
/// refused on resume with an error naming what is wrong (it panicked in `copy_from_slice`), and
/// the run directory is left as it was.
#[test]
fn a_corrupt_checkpoint_is_refused_on_resume_naming_what_is_wrong() {
    let dir = tmp("corrupt");
    train(tiny(&dir, 4), false, false).unwrap();
    let path = checkpoint_path(&dir);
    let (tensors, state) = checkpoint::read(&path).unwrap();
    let mut cut = tensors.clone();
    let obs = cut.get_mut("replay.act").unwrap();
    obs.0.truncate(obs.0.len() - 3);
    obs.1 = vec![obs.0.len()];
    checkpoint::write(&path, &cut, &state).unwrap();
    let before = std::fs::read(&path).unwrap();
    let e = format!("{:#}", train(tiny(&dir, 8), true, false).unwrap_err());
    assert!(
        e.contains("checkpoint: replay.act holds") && e.contains("truncated or corrupt"),
        "{e}"
    );
    assert_eq!(
        std::fs::read(&path).unwrap(),
        before,
        "the checkpoint changed"
    );
    let mut s: serde_json::Value = serde_json::from_str(&state).unwrap();
    let len = s["replay_len"].as_u64().unwrap();
    s["replay_pos"] = serde_json::json!(len + 7);
    checkpoint::write(&path, &tensors, &s.to_string()).unwrap();
    let e = format!("{:#}", train(tiny(&dir, 8), true, false).unwrap_err());
    assert!(
        e.contains(&format!("replay position {} does not fit", len + 7)),
        "{e}"
    );
    // The intact checkpoint resumes.
    checkpoint::write(&path, &tensors, &state).unwrap();
    train(tiny(&dir, 8), true, false).unwrap();
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn flushing_subnormals_is_recorded_resumes_exactly_and_may_change_on_resume() {
    let (a, b, c) = (tmp("plain-full"), tmp("plain-split"), tmp("switched"));
    let plain = |dir: &Path, episodes| {
        let mut cfg = tiny(dir, episodes);
        cfg.td3.flush_denormals = false;
        cfg
    };
    train(plain(&a, 10), false, false).unwrap();
    let recorded = std::fs::read_to_string(a.join("config.toml")).unwrap();
    assert!(recorded.contains("flush_denormals = false"), "{recorded}");
    train(plain(&b, 4), false, false).unwrap();
    train(plain(&b, 10), true, false).unwrap();
    assert_resumed_exactly(&a, &b);
    // Like the thread count, the switch may change when a run resumes; the run records it.
    train(plain(&c, 4), false, false).unwrap();
    let s = train(tiny(&c, 10), true, false).unwrap();
    assert!(s.episodes >= 10);
    let recorded = std::fs::read_to_string(c.join("config.toml")).unwrap();
    assert!(recorded.contains("flush_denormals = true"), "{recorded}");
    // Each invocation says how it computed.
    let lines = std::fs::read_to_string(c.join("invocations.jsonl")).unwrap();
    let flushed: Vec<bool> = lines
        .lines()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()["flush_denormals"]
                .as_bool()
                .unwrap()
        })
        .collect();
    assert_eq!(flushed, [false, true]);
    for d in [a, b, c] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn the_reference_backend_trains_resumes_exactly_and_tracks_the_fused_one() {
    use uavdc_trainer::config::BackendKind;
    let reference = |dir: &Path, episodes| {
        let mut c = tiny(dir, episodes);
        c.td3.backend = BackendKind::Reference;
        c
    };
    let (a, b, f) = (tmp("ref-full"), tmp("ref-split"), tmp("ref-fused"));
    train(reference(&a, 10), false, false).unwrap();
    train(reference(&b, 4), false, false).unwrap();
    let s = train(reference(&b, 10), true, false).unwrap();
    assert!(s.updates > 0);
    // An exact resume, from the reference backend's own checkpoint entries.
    assert_resumed_exactly(&a, &b);
    let ta = tensors(&a);
    assert!(ta.contains_key("q2_target.out.b") && !ta.contains_key("critic"));
    // The same run on the fused backend starts from the same weights and, for the first
    // episodes, follows the same trajectory up to rounding: its networks stay close.
    train(tiny(&f, 10), false, false).unwrap();
    let tf = tensors(&f);
    let names = ["l1.w", "l1.b", "l2.w", "l2.b", "out.w", "out.b"];
    let spread = ["spread.w", "spread.b"];
    let params: Vec<&str> = spread.iter().chain(&names).copied().collect();
    let of = |prefix: &str| -> Vec<f32> {
        params
            .iter()
            .flat_map(|p| ta[&format!("{prefix}.{p}")].0.clone())
            .collect()
    };
    // The fused critics are stacked per parameter: Q1's block, then Q2's.
    let stacked = |q1: &str, q2: &str| -> Vec<f32> {
        params
            .iter()
            .flat_map(|p| {
                let mut v = ta[&format!("{q1}.{p}")].0.clone();
                v.extend_from_slice(&ta[&format!("{q2}.{p}")].0);
                v
            })
            .collect()
    };
    for (k, x) in [
        ("actor", of("actor")),
        ("actor_target", of("actor_target")),
        ("critic", stacked("q1", "q2")),
        ("critic_target", stacked("q1_target", "q2_target")),
    ] {
        let y = &tf[k].0;
        assert_eq!(x.len(), y.len(), "{k}");
        let dot: f64 = x
            .iter()
            .zip(y)
            .map(|(p, q)| f64::from(*p) * f64::from(*q))
            .sum();
        let n = |v: &[f32]| v.iter().map(|p| f64::from(*p).powi(2)).sum::<f64>().sqrt();
        let cos = dot / (n(&x) * n(y));
        assert!(
            cos > 0.99,
            "{k}: cosine {cos} between the backends' networks"
        );
    }
    // bf16 is the fused backend's only.
    let mut bad = reference(&tmp("ref-bf16"), 2);
    bad.td3.precision = uavdc_trainer::config::Precision::Bf16;
    let e = train(bad, false, false).unwrap_err().to_string();
    assert!(
        e.contains("td3.precision") && e.contains("reference"),
        "{e}"
    );
    let _ = (
        std::fs::remove_dir_all(a),
        std::fs::remove_dir_all(b),
        std::fs::remove_dir_all(f),
    );
}

/// A network only the reference backend has (LayerNorm in the critics) trains, resumes bit for
/// bit and ships its policy, which acts as the run's own actor; the fused backend refuses it,
/// naming the field.
#[test]
fn layer_norm_critics_and_fourier_features_train_on_the_reference_backend_resume_exactly_and_ship()
{
    use uavdc_trainer::config::BackendKind;
    use uavdc_trainer::train::{load_actor, write_policy};
    let normed = |dir: &Path, episodes| {
        let mut c = tiny(dir, episodes);
        c.td3.backend = BackendKind::Reference;
        c.td3.critic_layer_norm = true;
        c.td3.fourier = Some(uavdc_learner::config::Fourier {
            features: 8,
            scale: 3.0,
        });
        c
    };
    let (a, b) = (tmp("ln-full"), tmp("ln-split"));
    train(normed(&a, 8), false, false).unwrap();
    train(normed(&b, 3), false, false).unwrap();
    assert!(train(normed(&b, 8), true, false).unwrap().updates > 0);
    assert_resumed_exactly(&a, &b);
    // The LayerNorms are in the checkpoint, with their Adam moments, and they learned.
    let t = tensors(&a);
    for q in ["q1", "q2", "q1_target", "q2_target"] {
        for p in ["ln1.g", "ln1.b", "ln2.g", "ln2.b"] {
            assert_eq!(t[&format!("{q}.{p}")].1, [32], "{q}.{p}");
        }
    }
    assert!(t.contains_key("adam.critic.v.q2.ln2.g"));
    assert!(
        t["q1.ln1.g"].0.iter().any(|g| (g - 1.0).abs() > 1e-4),
        "the gain never moved from 1"
    );
    assert!(!t.contains_key("actor.ln1.g"), "the actor has no LayerNorm");
    // The actor's Fourier matrix is in the checkpoint, its target's the same, without Adam
    // moments; the actor's first layer reads 2 × 8 more inputs, the critics' none.
    let w = &t["actor.fourier.w"];
    assert_eq!(w.1, [2, 8]);
    assert_eq!(&t["actor_target.fourier.w"], w);
    assert!(w.0.iter().all(|v| v.is_finite()) && w.0.iter().any(|v| v.abs() > 1.0));
    assert!(
        !t.keys()
            .any(|k| k.starts_with("adam.") && k.contains("fourier"))
    );
    assert_eq!(t["actor.l1.w"].1[0], t["q1.l1.w"].1[0] - 2 + 16);
    // The config records the switches; the paper's config does not mention them.
    let recorded = std::fs::read_to_string(a.join("config.toml")).unwrap();
    assert!(recorded.contains("critic_layer_norm = true"), "{recorded}");
    assert!(
        recorded.contains("[td3.fourier]") || recorded.contains("fourier = {"),
        "{recorded}"
    );
    let plain = toml::to_string(&tiny(&a, 8)).unwrap();
    assert!(
        !plain.contains("critic_layer_norm") && !plain.contains("fourier"),
        "{plain}"
    );
    // The policy flies alone, as the run's actor does.
    let policy = a.join("policy-only.safetensors");
    write_policy(&checkpoint_path(&a), &policy).unwrap();
    let (shipped, cfg) = load_actor(&policy).unwrap();
    let (full, _) = load_actor(&checkpoint_path(&a)).unwrap();
    let names: Vec<String> = shipped.actor_named().into_iter().map(|p| p.name).collect();
    assert!(names.contains(&"fourier.w".to_owned()), "{names:?}");
    let dim = cfg.shape().obs_dim();
    let obs: Vec<f32> = (0..3 * dim)
        .map(|i| (i as f32 * 0.37).sin().abs())
        .collect();
    assert_eq!(shipped.act(&obs, 3), full.act(&obs, 3));
    // The fused backend has neither: refused before anything runs, each named.
    let mut bad = normed(&tmp("ln-fused"), 2);
    bad.td3.backend = BackendKind::Fused;
    let e = format!("{:#}", train(bad.clone(), false, false).unwrap_err());
    assert!(e.contains("td3.fourier: only the reference backend"), "{e}");
    bad.td3.fourier = None;
    let e = format!("{:#}", train(bad, false, false).unwrap_err());
    assert!(
        e.contains("td3.critic_layer_norm") && e.contains("reference"),
        "{e}"
    );
    let _ = (std::fs::remove_dir_all(a), std::fs::remove_dir_all(b));
}

/// A planner as teacher and model selection on the validation missions (beyond the paper):
/// the Oracle's demonstrations fill a buffer of their own and half of each minibatch (and the
/// actor alone clones them for 20 steps before the first environment step), its labels
/// of the learner's states feed the behaviour-cloning term, and every few episodes the policy
/// flies the validation set, the best one kept and shipped; the targets are 3-step returns
/// (reference backend). Such a run resumes bit for bit (the demonstrations, the labels, the
/// n-step windows and the selection's state with it), the demonstrations sit in the
/// checkpoint, the shipped policy is the selected one, and with every switch off the config and
/// the bits are the paper's. On the fused backend the cloning term (with a DAgger round drawing
/// its actor afresh) trains and resumes exactly too; it refuses n-step returns, naming the
/// field; the teacher's fields are checked.
#[test]
fn a_teacher_and_validation_selection_train_resume_exactly_and_ship_the_selected_policy() {
    use uavdc_trainer::config::BackendKind;
    use uavdc_trainer::train::{best_policy_path, load_actor, resolve_checkpoint, ship_policy};
    let taught = |dir: &Path, episodes| {
        let mut c = tiny(dir, episodes);
        c.td3.backend = BackendKind::Reference;
        c.td3.bc_weight = 1.0;
        c.td3.bc_q_filter = true;
        c.teacher.planner = "oracle".into();
        c.teacher.demos = 3;
        c.teacher.label = true;
        c.teacher.bc_decay_episodes = 6;
        c.selection.every = 2;
        c.td3.n_step = 3;
        c.teacher.pretrain_steps = 20;
        c
    };
    let (a, b) = (tmp("teacher-full"), tmp("teacher-split"));
    train(taught(&a, 8), false, false).unwrap();
    train(taught(&b, 3), false, false).unwrap();
    assert!(train(taught(&b, 8), true, false).unwrap().updates > 0);
    assert_resumed_exactly(&a, &b);
    let t = tensors(&a);
    let demos = t["demos.obs"].1[0];
    // Three missions of at most 25 steps each, every step a labelled transition.
    assert!((3..=75).contains(&demos), "{demos} demonstration steps");
    assert!(t["demos.labelled"].0.iter().all(|&h| h == 1.0));
    // The learner's own states have the teacher's labels while its weight lasts (episodes
    // 0..6 of 8).
    let own = &t["replay.labelled"].0;
    assert!(own.contains(&1.0) && own.contains(&0.0));
    // Four validation evaluations (episodes 2, 4, 6, 8), the same in both runs; the best one is
    // what the run ships and evaluates.
    let log = |d: &Path| -> Vec<serde_json::Value> {
        std::fs::read_to_string(d.join("selection.jsonl"))
            .unwrap()
            .lines()
            .map(|l| {
                let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
                v.as_object_mut().unwrap().remove("wall_s").unwrap();
                v
            })
            .collect()
    };
    let evals = log(&a);
    assert_eq!(evals.len(), 4, "{evals:?}");
    assert_eq!(evals, log(&b));
    assert_eq!(evals[0]["missions"], 50);
    assert_eq!(
        evals
            .iter()
            .map(|e| e["episode"].as_u64().unwrap())
            .collect::<Vec<_>>(),
        [2, 4, 6, 8]
    );
    assert!(evals.iter().all(|e| e["ratio_iqm"].as_f64().unwrap() > 0.5));
    assert!(a.join("validation-oracle.json").exists());
    assert_eq!(resolve_checkpoint(&a), best_policy_path(&a));
    ship_policy(&a).unwrap();
    assert_eq!(
        std::fs::read(a.join("policy.safetensors")).unwrap(),
        std::fs::read(best_policy_path(&a)).unwrap()
    );
    // The same policy was selected (its metadata names each run's folder).
    assert_eq!(
        checkpoint::read(&best_policy_path(&a)).unwrap().0,
        checkpoint::read(&best_policy_path(&b)).unwrap().0
    );
    let (policy, _) = load_actor(&a.join("policy.safetensors")).unwrap();
    assert_eq!(policy.layout().k, 4);
    // The config records every switch; a config with them off reads as the paper's.
    let recorded = std::fs::read_to_string(a.join("config.toml")).unwrap();
    for f in [
        "[teacher]",
        "planner = \"oracle\"",
        "bc_weight = 1.0",
        "n_step = 3",
        "[selection]",
    ] {
        assert!(recorded.contains(f), "{f}: {recorded}");
    }
    let plain = toml::to_string(&tiny(&a, 8)).unwrap();
    for f in [
        "[teacher]",
        "[selection]",
        "bc_weight",
        "bc_q_filter",
        "bc_distance",
        "demo_noise",
        "n_step",
    ] {
        assert!(!plain.contains(f), "{f}: {plain}");
    }
    // Demonstrations alone need nothing of the learner: the fused backend trains with them and
    // resumes exactly too.
    let demos_only = |dir: &Path, episodes| {
        let mut c = tiny(dir, episodes);
        c.teacher.planner = "greedy".into();
        c.teacher.demos = 2;
        c.teacher.demo_fraction = 0.25;
        c
    };
    let (c, d) = (tmp("demos-full"), tmp("demos-split"));
    train(demos_only(&c, 6), false, false).unwrap();
    train(demos_only(&d, 2), false, false).unwrap();
    train(demos_only(&d, 6), true, false).unwrap();
    assert_resumed_exactly(&c, &d);
    assert!(!tensors(&c).contains_key("demos.labelled"));
    let _ = (std::fs::remove_dir_all(c), std::fs::remove_dir_all(d));
    // The cloning term trains on the fused backend too (the labels, the Q filter, the clone of
    // the demonstrations and a DAgger round whose actor is drawn afresh) and resumes exactly;
    // only the n-step returns need the reference, and the fused backend refuses them by name.
    let fused = |dir: &Path, episodes| {
        let mut c = taught(dir, episodes);
        c.td3.backend = BackendKind::Fused;
        c.td3.n_step = 1;
        c.teacher.dagger_rounds = 1;
        c.teacher.dagger_episodes = 2;
        c.teacher.dagger_steps = 10;
        c.teacher.dagger_reset = true;
        // Noisy demonstrations (DART) and the gap of the moves.
        c.teacher.demo_noise = 0.3;
        c.td3.bc_distance = uavdc_learner::BcDistance::Move;
        c
    };
    let (c, d) = (tmp("teacher-fused-full"), tmp("teacher-fused-split"));
    train(fused(&c, 8), false, false).unwrap();
    train(fused(&d, 3), false, false).unwrap();
    assert!(train(fused(&d, 8), true, false).unwrap().updates > 0);
    assert_resumed_exactly(&c, &d);
    let own = &tensors(&c)["replay.labelled"].0;
    assert!(own.contains(&1.0) && own.contains(&0.0));
    // The demonstrations flew noisy actions and are labelled with the teacher's clean ones: the
    // first demonstrations' rows (before the DAgger round's, whose actions are the actor's)
    // differ from their labels, and by about the noise's size.
    let (flown, labels) = (&tensors(&c)["demos.act"].0, &tensors(&c)["demos.teacher"].0);
    // (N(0, 0.3) has a mean |x| of 0.24; the clip at v_max, where the teacher mostly flies,
    // zeroes about half the speeds' gaps.)
    let n = flown.len().min(40);
    let gaps: Vec<f32> = flown[..n]
        .iter()
        .zip(&labels[..n])
        .map(|(x, y)| (x - y).abs())
        .collect();
    assert!(
        gaps.iter().filter(|&&g| g > 1e-3).count() >= n / 2,
        "{gaps:?}"
    );
    let mean = gaps.iter().sum::<f32>() / n as f32;
    assert!((0.05..0.45).contains(&mean), "mean gap {mean}: {gaps:?}");
    let recorded = std::fs::read_to_string(c.join("config.toml")).unwrap();
    for f in ["demo_noise = 0.3", "bc_distance = \"move\""] {
        assert!(recorded.contains(f), "{f}: {recorded}");
    }
    assert!(tensors(&c).contains_key("actor"), "a fused checkpoint");
    let _ = (std::fs::remove_dir_all(c), std::fs::remove_dir_all(d));
    let mut n_step = taught(&tmp("teacher-fused"), 2);
    n_step.td3.backend = BackendKind::Fused;
    let e = train(n_step, false, false).unwrap_err().to_string();
    assert!(
        e.contains("td3.n_step") && e.contains("reference") && !e.contains("td3.bc_weight"),
        "{e}"
    );
    // The teacher's fields are checked.
    // n-step transitions: γᵏ beside each, k ≤ 3.
    let g = &t["replay.discount"].0;
    let gamma = 0.99_f32;
    let within = |d: f32, k: i32| (d - gamma.powi(k)).abs() < 1e-6;
    assert!(g.iter().all(|&d| (1..=3).any(|k| within(d, k))), "{g:?}");
    assert!(g.iter().any(|&d| within(d, 3)), "{g:?}");
    let mut bad = taught(&tmp("teacher-bad"), 2);
    bad.teacher.planner = "sage".into();
    bad.teacher.demo_seed = 2_000_010;
    bad.teacher.demo_fraction = 1.0;
    bad.teacher.demo_noise = f64::NAN;
    let e = bad.validate().unwrap_err();
    for f in [
        "teacher.planner",
        "teacher.demo_seed",
        "validation",
        "teacher.demo_fraction",
        "teacher.demo_noise",
    ] {
        assert!(e.contains(f), "{f}: {e}");
    }
    let mut no_teacher = tiny(&tmp("teacher-none"), 2);
    no_teacher.teacher.demos = 5;
    let e = no_teacher.validate().unwrap_err();
    assert!(e.contains("teacher.planner"), "{e}");
    let mut no_cloning = tiny(&tmp("teacher-no-cloning"), 2);
    no_cloning.td3.bc_distance = uavdc_learner::BcDistance::Move;
    let e = no_cloning.validate().unwrap_err();
    assert!(
        e.contains("td3.bc_distance") && e.contains("td3.bc_weight"),
        "{e}"
    );
    let _ = (std::fs::remove_dir_all(a), std::fs::remove_dir_all(b));
}

/// DAgger rounds before training (beyond the paper): in each, the actor flies its missions (the
/// seeds after the demonstrations'), the Oracle labels every state it visits, those steps join
/// the demonstrations' buffer with the actor's own actions and the teacher's labels, and the actor
/// alone clones them; `dagger.jsonl` has a line per round. The run resumes bit for bit after the
/// rounds (which are not flown again), and the fields are checked by name.
#[test]
fn dagger_rounds_label_the_actors_own_states_and_the_run_resumes_exactly() {
    use uavdc_trainer::config::BackendKind;
    let dagger = |dir: &Path, episodes| {
        let mut c = tiny(dir, episodes);
        c.td3.backend = BackendKind::Reference;
        c.td3.bc_weight = 1.0;
        c.teacher.planner = "oracle".into();
        c.teacher.demos = 2;
        c.teacher.pretrain_steps = 10;
        c.teacher.dagger_rounds = 2;
        c.teacher.dagger_episodes = 3;
        c.teacher.dagger_steps = 15;
        c
    };
    let (a, b) = (tmp("dagger-full"), tmp("dagger-split"));
    train(dagger(&a, 6), false, false).unwrap();
    train(dagger(&b, 2), false, false).unwrap();
    assert!(train(dagger(&b, 6), true, false).unwrap().updates > 0);
    assert_resumed_exactly(&a, &b);
    let rounds = |d: &Path| -> Vec<serde_json::Value> {
        std::fs::read_to_string(d.join("dagger.jsonl"))
            .unwrap()
            .lines()
            .map(|l| {
                let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
                let o = v.as_object_mut().unwrap();
                o.remove("wall_s").unwrap();
                o.remove("seconds").unwrap();
                v
            })
            .collect()
    };
    let log = rounds(&a);
    assert_eq!(log, rounds(&b), "the resumed run flew no round again");
    assert_eq!(log.len(), 2, "{log:?}");
    let first_seeds: Vec<u64> = log
        .iter()
        .map(|r| r["first_seed"].as_u64().unwrap())
        .collect();
    assert_eq!(first_seeds, [5_000_002, 5_000_005]);
    let t = tensors(&a);
    let stored = t["demos.obs"].1[0] as u64;
    let labelled: Vec<u64> = log
        .iter()
        .map(|r| r["labelled"].as_u64().unwrap())
        .collect();
    assert_eq!(labelled[1], stored);
    let steps = |r: &serde_json::Value| r["transitions"].as_u64().unwrap();
    assert_eq!(labelled[1] - labelled[0], steps(&log[1]));
    assert!(
        log.iter()
            .all(|r| (3..=75).contains(&steps(r)) && r["missions"] == 3)
    );
    assert!(t["demos.labelled"].0.iter().all(|&h| h == 1.0));
    // The rounds store the actor's own actions beside the teacher's labels; a demonstration's
    // action is its label.
    let (act, teacher) = (&t["demos.act"].0, &t["demos.teacher"].0);
    let demo_values = 2 * (labelled[0] - steps(&log[0])) as usize;
    assert_eq!(act[..demo_values], teacher[..demo_values]);
    assert_ne!(act[demo_values..], teacher[demo_values..]);
    // With fresh labels every label of the actor's states is the plan a teacher started at that
    // state makes: a function of the state alone...
    let f = tmp("dagger-fresh");
    let mut fresh = dagger(&f, 2);
    fresh.teacher.fresh_labels = true;
    // ... and with a margin every label lies that far inside [-1, 1].
    fresh.teacher.label_margin = 0.01;
    // (and each round starts from a freshly drawn actor, which changes no label).
    fresh.teacher.dagger_reset = true;
    train(fresh.clone(), false, false).unwrap();
    let t = tensors(&f);
    let (obs, teacher) = (&t["demos.obs"], &t["demos.teacher"].0);
    let dim = obs.1[1];
    let scene = uavdc_planners::Scene::from_config(fresh.env_scenario()).unwrap();
    let mut oracle = uavdc_planners::by_name("oracle", &scene, &fresh.baselines).unwrap();
    let map = fresh.action_map();
    let rows = obs.1[0];
    for r in (demo_values / 2..rows).step_by(7) {
        let o = &obs.0[r * dim..(r + 1) * dim];
        oracle.start_episode(0, o);
        let a = uavdc_trainer::teacher::normalize(&map, &oracle.actions(&[0], o)[0]);
        let a = uavdc_trainer::teacher::inside(&a, 0.01);
        assert_eq!(a, teacher[2 * r..2 * r + 2], "row {r}");
    }
    assert!(
        teacher.iter().all(|x| x.abs() <= 0.99),
        "a label outside the margin"
    );
    // The demonstrations' own actions are as flown (the Oracle flies at v_max: a₁ = 1).
    assert!(t["demos.act"].0[..demo_values].contains(&1.0));
    let _ = std::fs::remove_dir_all(f);
    // With dagger_select each round's actor flies the validation missions (a line of
    // selection.jsonl each, before any episode's), the best is the selected policy, and online
    // training starts from it.
    let sel = tmp("dagger-select");
    let mut c = dagger(&sel, 2);
    c.selection.every = 2;
    c.teacher.dagger_select = true;
    train(c.clone(), false, false).unwrap();
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(sel.join("selection.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 3, "{lines:?}");
    assert_eq!(
        lines
            .iter()
            .map(|l| l["dagger_round"].as_u64())
            .collect::<Vec<_>>(),
        [Some(1), Some(2), None]
    );
    assert!(lines[0]["best"].as_bool().unwrap() && lines[0]["episode"] == 0);
    assert!(sel.join("best-policy.safetensors").exists());
    let mut off = c.clone();
    off.selection.every = 0;
    let e = off.validate().unwrap_err();
    assert!(e.contains("teacher.dagger_select"), "{e}");
    let _ = std::fs::remove_dir_all(sel);
    // The fields are checked by name.
    let mut bad = dagger(&tmp("dagger-bad"), 2);
    bad.td3.bc_weight = 0.0;
    bad.teacher.dagger_episodes = 0;
    bad.teacher.pretrain_steps = 0;
    let e = bad.validate().unwrap_err();
    for f in ["teacher.dagger_rounds", "teacher.dagger_episodes"] {
        assert!(e.contains(f), "{f}: {e}");
    }
    let mut bad = tiny(&tmp("fresh-bad"), 2);
    bad.teacher.planner = "oracle".into();
    bad.teacher.fresh_labels = true;
    let e = bad.validate().unwrap_err();
    assert!(e.contains("teacher.fresh_labels"), "{e}");
    let mut bad = tiny(&tmp("reset-bad"), 2);
    bad.teacher.dagger_reset = true;
    let e = bad.validate().unwrap_err();
    assert!(e.contains("teacher.dagger_reset"), "{e}");
    // A patience without evaluations would mean nothing.
    let mut bad = tiny(&tmp("patience-bad"), 2);
    bad.selection.patience = 3;
    let e = bad.validate().unwrap_err();
    assert!(e.contains("selection.patience"), "{e}");
    let mut seeds = dagger(&tmp("dagger-seeds"), 2);
    seeds.teacher.demo_seed = 1_999_995;
    let e = seeds.validate().unwrap_err();
    assert!(
        e.contains("teacher.demo_seed") && e.contains("DAgger"),
        "{e}"
    );
    let _ = (std::fs::remove_dir_all(a), std::fs::remove_dir_all(b));
}

#[test]
fn a_network_of_any_hidden_layers_trains_resumes_exactly_and_ships_its_policy() {
    use uavdc_trainer::config::Hidden;
    use uavdc_trainer::train::{load_actor, write_policy};
    let deep = |dir: &Path, episodes| {
        let mut c = tiny(dir, episodes);
        c.td3.hidden = Hidden::Layers(vec![24, 12, 16]);
        c
    };
    let (a, b) = (tmp("deep-full"), tmp("deep-split"));
    train(deep(&a, 8), false, false).unwrap();
    train(deep(&b, 3), false, false).unwrap();
    assert!(train(deep(&b, 8), true, false).unwrap().updates > 0);
    assert_resumed_exactly(&a, &b);
    // The run records its layers as they were written.
    let recorded = std::fs::read_to_string(a.join("config.toml")).unwrap();
    assert!(recorded.contains("hidden = [24, 12, 16]"), "{recorded}");
    // Its policy file holds the three layers and acts as the run's own actor does.
    let policy = a.join("policy-only.safetensors");
    write_policy(&checkpoint_path(&a), &policy).unwrap();
    let (shipped, cfg) = load_actor(&policy).unwrap();
    let (full, _) = load_actor(&checkpoint_path(&a)).unwrap();
    assert_eq!(
        shipped
            .actor_named()
            .into_iter()
            .map(|p| p.name)
            .collect::<Vec<_>>(),
        [
            "spread.w", "spread.b", "l1.w", "l1.b", "l2.w", "l2.b", "l3.w", "l3.b", "out.w",
            "out.b"
        ]
    );
    let dim = cfg.shape().obs_dim();
    let obs: Vec<f32> = (0..3 * dim)
        .map(|i| (i as f32 * 0.37).sin().abs())
        .collect();
    assert_eq!(shipped.act(&obs, 3), full.act(&obs, 3));
    // A list the networks cannot have is refused before anything runs, naming the field.
    let mut bad = deep(&tmp("deep-bad"), 2);
    bad.td3.hidden = Hidden::Layers(vec![]);
    let e = train(bad, false, false).unwrap_err().to_string();
    assert!(e.contains("td3.hidden"), "{e}");
    let _ = (std::fs::remove_dir_all(a), std::fs::remove_dir_all(b));
}

#[test]
fn bad_flags_and_log_filters_exit_64_naming_them() {
    let trainer = env!("CARGO_BIN_EXE_trainer");
    for (args, says) in [
        (
            vec!["bench", "--log", "warn,x=["],
            "trainer: invalid --log filter \"warn,x=[\"",
        ),
        (vec!["train", "--no-such-flag"], "--no-such-flag"),
    ] {
        let out = Command::new(trainer)
            .args(&args)
            .env_remove("RUST_LOG")
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(64), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(says), "{args:?}: {err}");
    }
    let help = Command::new(trainer).arg("--help").output().unwrap();
    assert!(help.status.success() && !help.stdout.is_empty());
}

#[test]
fn without_reward_shaping_only_completion_pays() {
    let d = tmp("sparse");
    let mut c = tiny(&d, 4);
    c.tricks.reward_shaping = false;
    train(c, false, false).unwrap();
    let recs = uavdc_trainer::metrics::read(&d).unwrap();
    assert_eq!(recs.len(), 4);
    for r in recs {
        if r.completed {
            assert_eq!(r.episode_return, f64::from(25 - r.steps));
        } else {
            assert_eq!(r.episode_return, 0.0, "{r:?}");
        }
    }
    // With shaping the returns of incomplete episodes are not zero.
    let d2 = tmp("dense");
    train(tiny(&d2, 2), false, false).unwrap();
    assert!(
        uavdc_trainer::metrics::read(&d2)
            .unwrap()
            .iter()
            .any(|r| !r.completed && r.episode_return != 0.0)
    );
    let _ = (std::fs::remove_dir_all(d), std::fs::remove_dir_all(d2));
}

/// The env-server binary of this build (built by `cargo test --workspace` for the server's tests).
fn env_server_bin() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let profile_dir = exe.parent().and_then(Path::parent).unwrap().to_path_buf();
    for dir in [
        profile_dir.clone(),
        profile_dir.with_file_name("release"),
        profile_dir.with_file_name("debug"),
    ] {
        let p = dir.join("env-server");
        if p.exists() {
            return p;
        }
    }
    panic!("env-server not built: run `cargo build -p uavdc-server --bins` first");
}

fn spawn_server() -> (ServerProcess, String) {
    let server = ServerProcess::local(&env_server_bin(), &["--log", "warn"]).unwrap();
    let url = server.url();
    (server, url)
}

#[test]
fn a_run_over_two_servers_survives_losing_one_and_matches_a_run_without_failure() {
    let (a, url_a) = spawn_server();
    let (mut b, url_b) = spawn_server();
    let dir = tmp("failover");
    let mut cfg = tiny(&dir, 12);
    cfg.lanes = 4;
    cfg.envs = vec![url_a.clone(), url_b.clone()];
    let run = std::thread::spawn({
        let cfg = cfg.clone();
        move || train(cfg, false, false)
    });
    // Kill server B (SIGKILL: no goodbye) once a few episodes are done.
    let started = Instant::now();
    while uavdc_trainer::metrics::read(&dir).map_or(0, |m| m.len()) < 3 {
        assert!(
            started.elapsed() < Duration::from_secs(120),
            "training made no progress"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    b.child_mut().kill().unwrap();
    b.child_mut().wait().unwrap();
    let s = run.join().unwrap().unwrap();
    assert!(s.episodes >= 12, "{s:?}");

    // The lanes were rebuilt exactly on server A: the same run without a failure gives the same bits.
    let reference = tmp("failover-ref");
    let mut rc = cfg.clone();
    rc.run_dir = reference.clone();
    rc.envs = vec![url_a.clone()];
    train(rc, false, false).unwrap();
    let (t1, t2) = (tensors(&dir), tensors(&reference));
    for (k, v) in &t1 {
        assert!(
            v.0.iter()
                .zip(&t2[k].0)
                .all(|(x, y)| x.to_bits() == y.to_bits()),
            "{k} differs"
        );
    }
    assert_eq!(metrics_without_time(&dir), metrics_without_time(&reference));

    // The final checkpoint evaluates against the surviving server.
    let trainer = env!("CARGO_BIN_EXE_trainer");
    let out = Command::new(trainer)
        .args([
            "eval",
            "--checkpoint",
            dir.to_str().unwrap(),
            "--env",
            &url_a,
            "--episodes",
            "3",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("over 3 episodes"), "{text}");
    assert!(dir.join("eval.json").exists());
    drop(a);
    let _ = (
        std::fs::remove_dir_all(dir),
        std::fs::remove_dir_all(reference),
    );
}

/// The shared fleet learner (`td3.fleet = "shared"`, MODEL §8): one transition per UAV per step,
/// each its own view (its position first, then the next UAV's, …) with the joint action as it
/// sees it and its credit as the reward; it resumes bit for bit, evaluates, and ships a policy
/// file whose actor is one UAV's and acts on every UAV's view. The fused backend trains it too,
/// and resumes it bit for bit.
#[test]
fn a_shared_fleet_actor_learns_from_each_uavs_view_resumes_exactly_and_acts_per_view() {
    let fleet = |dir: &Path, episodes| {
        let mut c = tiny(dir, episodes);
        c.scenario.num_uavs = 3;
        c.td3.backend = uavdc_learner::BackendKind::Reference;
        c.td3.fleet = uavdc_learner::FleetLearner::Shared;
        c
    };
    let fused = |dir: &Path, episodes| {
        let mut c = fleet(dir, episodes);
        c.td3.backend = uavdc_learner::BackendKind::Fused;
        c
    };
    let (f, g) = (tmp("shared-fused-full"), tmp("shared-fused-split"));
    train(fused(&f, 6), false, false).unwrap();
    train(fused(&g, 2), false, false).unwrap();
    train(fused(&g, 6), true, false).unwrap();
    assert_resumed_exactly(&f, &g);
    let (agent, _) = uavdc_trainer::train::load_actor(&checkpoint_path(&f)).unwrap();
    assert_eq!(agent.layout().actor_outputs(), 2);
    let _ = std::fs::remove_dir_all(f);
    let _ = std::fs::remove_dir_all(g);
    let (a, b) = (tmp("shared-full"), tmp("shared-split"));
    train(fleet(&a, 6), false, false).unwrap();
    train(fleet(&b, 2), false, false).unwrap();
    train(fleet(&b, 6), true, false).unwrap();
    assert_resumed_exactly(&a, &b);
    let (t, state) = checkpoint::read(&checkpoint_path(&a)).unwrap();
    let s: serde_json::Value = serde_json::from_str(&state).unwrap();
    // Three rows per lane step (the buffer has not wrapped), each with the joint action.
    let (len, steps) = (
        s["replay_len"].as_u64().unwrap(),
        s["env_steps"].as_u64().unwrap(),
    );
    assert_eq!(len, 3 * steps);
    assert_eq!(t["replay.act"].1[1], 6);
    let (obs, dim) = (&t["replay.obs"].0, t["replay.obs"].1[1]);
    let (act, k2) = (&t["replay.act"].0, 8);
    // A step's rows are its UAVs' views: UAV m's positions are UAV 0's rotated by m.
    for m in 0..3 {
        let row = &obs[m * dim..(m + 1) * dim];
        let first = &obs[..dim];
        assert_eq!(row[..k2], first[..k2]);
        for r in 0..3 {
            let from = k2 + 2 * ((m + r) % 3);
            assert_eq!(
                row[k2 + 2 * r..k2 + 2 * r + 2],
                first[from..from + 2],
                "UAV {m}"
            );
            let a = &act[m * 6..(m + 1) * 6];
            assert_eq!(
                a[2 * r..2 * r + 2],
                act[from - k2..from - k2 + 2],
                "UAV {m}"
            );
        }
    }
    let (agent, _) = uavdc_trainer::train::load_actor(&checkpoint_path(&a)).unwrap();
    assert!(agent.layout().shared_actor);
    assert_eq!(
        (agent.layout().actor_outputs(), agent.layout().action_dim()),
        (2, 6)
    );
    let trainer = env!("CARGO_BIN_EXE_trainer");
    let out = Command::new(trainer)
        .args([
            "eval",
            "--checkpoint",
            a.to_str().unwrap(),
            "--episodes",
            "2",
        ])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success() && text.contains("over 2 episodes"),
        "{text}"
    );
    // The policy file says its actor is shared, and its probe is the checkpoint's actor's joint
    // action.
    let policy = a.join("policy.safetensors");
    uavdc_trainer::train::write_policy(&checkpoint_path(&a), &policy).unwrap();
    let (pt, meta) = checkpoint::read(&policy).unwrap();
    let meta: serde_json::Value = serde_json::from_str(&meta).unwrap();
    assert_eq!(meta["shared_actor"], true);
    assert_eq!(pt["actor.out.w"].1[1], 2);
    let (p, _) = uavdc_trainer::train::load_actor(&policy).unwrap();
    let probe = &pt["probe.obs"].0;
    assert_eq!(p.act(probe, 16), pt["probe.actions"].0);
    assert_eq!(agent.act(probe, 16), pt["probe.actions"].0);
    let _ = std::fs::remove_dir_all(a);
    let _ = std::fs::remove_dir_all(b);
    // The fleet Oracle teaches it: its demonstrations and DAgger rounds are stored per UAV too,
    // each label the teacher's joint action as the UAV sees it; the run resumes exactly.
    let taught = |dir: &Path, episodes| {
        let mut c = fleet(dir, episodes);
        c.td3.bc_weight = 1.0;
        c.teacher.planner = "oracle".into();
        c.teacher.demos = 2;
        c.teacher.label = true;
        c.teacher.pretrain_steps = 5;
        c.teacher.dagger_rounds = 1;
        c.teacher.dagger_episodes = 2;
        c.teacher.dagger_steps = 5;
        c
    };
    let (a, b) = (tmp("shared-taught-full"), tmp("shared-taught-split"));
    train(taught(&a, 4), false, false).unwrap();
    train(taught(&b, 2), false, false).unwrap();
    train(taught(&b, 4), true, false).unwrap();
    assert_resumed_exactly(&a, &b);
    let t = tensors(&a);
    let (labels, rows) = (&t["demos.teacher"].0, t["demos.teacher"].1[0]);
    assert!(rows >= 3 && rows % 3 == 0, "{rows} rows");
    for m in 1..3 {
        for r in 0..3 {
            let from = 2 * ((m + r) % 3);
            assert_eq!(
                labels[m * 6 + 2 * r..m * 6 + 2 * r + 2],
                labels[from..from + 2]
            );
        }
    }
    let _ = std::fs::remove_dir_all(a);
    let _ = std::fs::remove_dir_all(b);
}

/// A fleet of two UAVs with altitude control (MODEL §8): the joint action trains, resumes bit
/// for bit, evaluates with every UAV's trajectory, ships as a policy file that names the fleet,
/// and plots one path per UAV; the baselines refuse it by name.
#[test]
fn a_fleet_with_altitude_control_trains_resumes_exactly_evaluates_and_plots() {
    let fleet = |dir: &Path, episodes| {
        let mut c = tiny(dir, episodes);
        c.scenario.num_uavs = 2;
        c.scenario.altitude_control = true;
        c.scenario.min_separation = Some(20.0);
        c
    };
    let (a, b) = (tmp("fleet-full"), tmp("fleet-split"));
    train(fleet(&a, 8), false, false).unwrap();
    train(fleet(&b, 3), false, false).unwrap();
    train(fleet(&b, 8), true, false).unwrap();
    assert_resumed_exactly(&a, &b);
    // The replay holds the joint action: 2 UAVs × [θ, v, h].
    let t = tensors(&a);
    assert_eq!(t["replay.act"].1[1], 6);
    // The actor's output layer has one unit per component.
    let (agent, cfg) = uavdc_trainer::train::load_actor(&checkpoint_path(&a)).unwrap();
    assert_eq!(agent.layout().action_dim(), 6);
    assert_eq!(cfg.scenario.num_uavs, 2);

    let trainer = env!("CARGO_BIN_EXE_trainer");
    let run = |args: &[&str]| {
        let out = Command::new(trainer).args(args).output().unwrap();
        assert!(
            out.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    let text = run(&[
        "eval",
        "--checkpoint",
        a.to_str().unwrap(),
        "--episodes",
        "2",
    ]);
    assert!(text.contains("over 2 episodes"), "{text}");
    let report: uavdc_trainer::eval::EvalReport =
        serde_json::from_str(&std::fs::read_to_string(a.join("eval.json")).unwrap()).unwrap();
    for e in &report.per_episode {
        assert_eq!(e.uav_trajectories.len(), 2);
        for path in &e.uav_trajectories {
            assert_eq!(path.len(), e.steps as usize + 1);
            // Every altitude within [h_min, h_max] = [60, 200]; the start at 95 m (read back from
            // the observation's h/h_max, a float32).
            assert!((path[0][2] - 95.0).abs() < 1e-4, "{:?}", path[0]);
            assert!(
                path.iter()
                    .all(|p| (60.0 - 1e-3..=200.0 + 1e-3).contains(&p[2]))
            );
        }
        assert_eq!(
            e.trajectory,
            e.uav_trajectories[0]
                .iter()
                .map(|p| [p[0], p[1]])
                .collect::<Vec<_>>()
        );
    }
    let plotted = run(&["plot", "--run-dir", a.to_str().unwrap()]);
    assert!(
        a.join("trajectory.png").exists() && a.join("trajectory-3d.png").exists(),
        "{plotted}"
    );
    // The policy-only file records the fleet and evaluates alike.
    let policy = a.join("policy.safetensors");
    uavdc_trainer::train::write_policy(&checkpoint_path(&a), &policy).unwrap();
    let (_, meta) = checkpoint::read(&policy).unwrap();
    let meta: serde_json::Value = serde_json::from_str(&meta).unwrap();
    assert_eq!(meta["num_uavs"], 2);
    assert_eq!(meta["altitude_range"], serde_json::json!([60.0, 200.0]));
    let (p, _) = uavdc_trainer::train::load_actor(&policy).unwrap();
    assert_eq!(p.layout().action_dim(), 6);
    // Every baseline flies the fleet too, on the same episode: the server takes each one's
    // actions, two UAVs' [θ, v, h] per lane with h held at the start altitude.
    let out = Command::new(trainer)
        .args([
            "eval",
            "--checkpoint",
            a.to_str().unwrap(),
            "--baselines",
            "--episodes",
            "1",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let others: Vec<uavdc_trainer::eval::EvalReport> =
        serde_json::from_str(&std::fs::read_to_string(a.join("eval-baselines.json")).unwrap())
            .unwrap();
    let names: Vec<&str> = others.iter().map(|r| r.policy.as_str()).collect();
    assert_eq!(names, uavdc_trainer::baselines::NAMES);
    assert!(
        others
            .iter()
            .all(|r| r.episodes == 1 && r.per_episode[0].steps > 0)
    );
    let _ = (std::fs::remove_dir_all(a), std::fs::remove_dir_all(b));
}
