//! The paper's experiments (SPEC §7) as resumable job lists: `trainer experiment eN --preset
//! quick|paper` trains and evaluates what experiment N needs and writes, into its results folder,
//! `results.json` (every number), `table.md` and PNG figures.
//!
//! Every training run and evaluation is a job with a key derived from everything that determines
//! it; its outputs live in `<results>/jobs/<key>/` and a finished job (its `done.json` exists) is
//! never redone, so an interrupted experiment resumes where it stopped and experiments that need
//! the same runs (E2, E3, E5, E6 share their K sweep) share them.

use std::collections::hash_map::DefaultHasher;
use std::hash::{Hash, Hasher};
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};
use serde::{Deserialize, Serialize};
use tracing::info;

use crate::baselines;
use crate::checkpoint::write_atomic;
use crate::config::TrainConfig;
use crate::eval::{EvalReport, Td3Policy, evaluate};
use crate::metrics::{self, EpisodeRecord};
use crate::plot;
use crate::train::{Envs, checkpoint_path, load_actor, train};

/// Budget presets.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize, Deserialize)]
pub enum Preset {
    /// Minutes: small K, small networks, few episodes (exercised by the test suite).
    Quick,
    /// The paper's budgets (SPEC §5, §7): hours to days on a CPU.
    Paper,
}

/// One policy evaluated at one sweep point.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Row {
    /// The sweep variable's name and value (e.g. "K", 25).
    pub x_name: String,
    /// Its value.
    pub x: f64,
    /// The policy (td3, scan, aco, rrt, oracle, or a TD3 variant name).
    pub policy: String,
    /// The evaluation.
    pub eval: EvalReport,
    /// The training run directory, for TD3 rows.
    pub run_dir: Option<PathBuf>,
}

/// Training settings of a preset, applied to a base config.
fn preset_config(p: Preset) -> TrainConfig {
    let mut c = TrainConfig {
        checkpoint_every: 100,
        ..TrainConfig::default()
    };
    if p == Preset::Quick {
        c.episodes = 40;
        c.threads = 1;
        c.scenario.area_side = 500.0;
        c.scenario.max_steps = 80;
        c.td3.hidden = 64;
        c.td3.batch_size = 64;
        c.td3.learning_starts = 500;
        c.td3.sigma_decay = 0.97;
        c.eval.episodes = 5;
    }
    c
}

fn key(v: &impl Serialize) -> anyhow::Result<String> {
    let mut h = DefaultHasher::new();
    serde_json::to_string(v)?.hash(&mut h);
    Ok(format!("{:016x}", h.finish()))
}

/// An upper bound on the training wall-clock of `cfgs`: every episode at N_max steps, one
/// update per step at the update cost measured now for each network size.
fn expected_seconds(cfgs: &[&TrainConfig]) -> f64 {
    let mut memo: Vec<((usize, i64, usize), f64)> = Vec::new();
    cfgs.iter()
        .map(|c| {
            let id = (c.scenario.k() as usize, c.td3.hidden, c.td3.batch_size);
            let per = match memo.iter().find(|m| m.0 == id) {
                Some(m) => m.1,
                None => {
                    tch::set_num_threads(c.threads.max(1));
                    let ups = crate::bench::updates_per_second(
                        id.0,
                        &c.td3,
                        c.tricks,
                        c.threads.max(1) as usize,
                        0.3,
                    );
                    memo.push((id, 1.0 / ups));
                    1.0 / ups
                }
            };
            c.episodes as f64 * f64::from(c.scenario.max_steps) * c.lanes.max(1) as f64 * per
        })
        .sum()
}

fn announce(what: &str, cfgs: &[&TrainConfig]) {
    println!(
        "{what}\nexpected: at most {:.0} s of TD3 updates (every episode at N_max steps, update cost measured now), plus environment steps and evaluations; finished runs are skipped",
        expected_seconds(cfgs)
    );
}

/// Where the jobs of the experiments writing into `out` live: beside it, so that experiments
/// in the same results folder share their runs.
fn jobs_root(out: &Path) -> PathBuf {
    out.parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."))
        .to_path_buf()
}

/// Runs (or reuses) the training of `cfg` under `root/jobs`; returns its run directory.
fn train_job(root: &Path, name: &str, mut cfg: TrainConfig) -> anyhow::Result<PathBuf> {
    // The key is what determines the run: not where it is written or which servers run it.
    let keyed = TrainConfig {
        run_dir: PathBuf::new(),
        envs: Vec::new(),
        ..cfg.clone()
    };
    let dir = root
        .join("jobs")
        .join(format!("train-{name}-{}", key(&keyed)?));
    cfg.run_dir = dir.clone();
    if dir.join("done.json").exists() {
        info!(job = %dir.display(), "training done already: skipped");
        return Ok(dir);
    }
    let resume = checkpoint_path(&dir).exists();
    let started = Instant::now();
    let s = train(cfg, resume, true)?;
    if s.interrupted {
        bail!("interrupted: run the same command again to resume");
    }
    let done = serde_json::json!({ "episodes": s.episodes, "wall_s": s.wall_s, "this_invocation_s": started.elapsed().as_secs_f64() });
    write_atomic(&dir.join("done.json"), done.to_string().as_bytes())?;
    Ok(dir)
}

/// Evaluates a TD3 run or a baseline on `cfg`'s scenario (or reuses the stored report).
fn eval_job(
    root: &Path,
    envs: &Envs,
    cfg: &TrainConfig,
    policy: &str,
    run: Option<&Path>,
) -> anyhow::Result<EvalReport> {
    let k = key(&(cfg.env_scenario(), &cfg.eval, policy, run))?;
    let path = root.join("jobs").join(format!("eval-{policy}-{k}.json"));
    if path.exists() {
        return Ok(serde_json::from_str(&std::fs::read_to_string(&path)?)?);
    }
    let scenario = uavdc_server::convert::scenario_to_proto(&cfg.env_scenario(), true);
    let report = match run {
        Some(dir) => {
            let (agent, c) = load_actor(&checkpoint_path(dir))?;
            let mut p = Td3Policy {
                agent,
                v_max: c.scenario.max_speed as f32,
            };
            evaluate(
                envs,
                scenario,
                &mut p,
                cfg.eval.episodes,
                cfg.eval.seed,
                true,
            )?
        }
        None => {
            let mut p = baselines::by_name(policy, &cfg.env_scenario(), &cfg.baselines)?;
            evaluate(
                envs,
                scenario,
                p.as_mut(),
                cfg.eval.episodes,
                cfg.eval.seed,
                true,
            )?
        }
    };
    write_atomic(&path, serde_json::to_string(&report)?.as_bytes())?;
    Ok(report)
}

/// The experiments, by id.
pub const ALL: [&str; 8] = ["e1", "e2", "e3", "e4", "e5", "e6", "e7", "e8"];

/// What one experiment sweeps.
struct Plan {
    title: &'static str,
    x_name: &'static str,
    points: Vec<(f64, TrainConfig)>,
    baselines: bool,
    /// The metric of the table and the figure.
    metric: Metric,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Metric {
    Time,
    Energy,
    Los,
    Return,
}

impl Metric {
    fn name(self) -> &'static str {
        match self {
            Self::Time => "completion time [s]",
            Self::Energy => "flight energy [kJ]",
            Self::Los => "LoS service ratio",
            Self::Return => "return",
        }
    }

    fn of(self, r: &EvalReport) -> (f64, f64) {
        match self {
            Self::Time => (r.completion_time.mean, r.completion_time.std),
            Self::Energy => (r.energy.mean / 1e3, r.energy.std / 1e3),
            Self::Los => (r.los_ratio.mean, r.los_ratio.std),
            Self::Return => (r.episode_return.mean, r.episode_return.std),
        }
    }
}

fn ks(p: Preset) -> Vec<u32> {
    match p {
        Preset::Quick => vec![4, 6],
        Preset::Paper => vec![10, 15, 20, 25, 30, 35, 40],
    }
}

fn with_k(base: &TrainConfig, k: u32) -> TrainConfig {
    let mut c = base.clone();
    c.scenario.num_nodes = Some(k);
    c
}

fn plan(id: &str, p: Preset) -> anyhow::Result<Plan> {
    let base = preset_config(p);
    let k_sweep = |metric| Plan {
        title: "",
        x_name: "K",
        points: ks(p)
            .into_iter()
            .map(|k| (f64::from(k), with_k(&base, k)))
            .collect(),
        baselines: true,
        metric,
    };
    Ok(match id {
        "e1" => {
            let hs: Vec<f64> = match p {
                Preset::Quick => vec![70.0, 95.0],
                Preset::Paper => vec![50.0, 65.0, 80.0, 95.0, 110.0, 125.0, 140.0],
            };
            let k = if p == Preset::Quick { 5 } else { 25 };
            Plan {
                title: "E1: completion time vs altitude H",
                x_name: "H [m]",
                points: hs
                    .into_iter()
                    .map(|h| {
                        let mut c = with_k(&base, k);
                        c.scenario.altitude = h;
                        (h, c)
                    })
                    .collect(),
                baselines: false,
                metric: Metric::Time,
            }
        }
        "e2" => Plan {
            title: "E2: completion time vs K",
            ..k_sweep(Metric::Time)
        },
        "e3" => Plan {
            title: "E3: flight energy vs K",
            ..k_sweep(Metric::Energy)
        },
        "e5" => Plan {
            title: "E5: accumulated reward vs episode for several K",
            baselines: false,
            ..k_sweep(Metric::Return)
        },
        "e6" => Plan {
            title: "E6: LoS service ratio vs K",
            ..k_sweep(Metric::Los)
        },
        other => bail!("experiment {other:?} has no sweep plan (see `trainer experiment --help`)"),
    })
}

/// Runs experiment `id` with `preset`, writing into `out`; returns the files written.
pub fn run(
    id: &str,
    preset: Preset,
    out: &Path,
    envs_urls: &[String],
) -> anyhow::Result<Vec<PathBuf>> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    match id {
        "e4" => return ablation(preset, out, envs_urls),
        "e7" => return grids(preset, out, envs_urls),
        "e8" => return trajectory(preset, out, envs_urls),
        _ => {}
    }
    let plan = plan(id, preset)?;
    let episodes: u64 = plan.points.iter().map(|(_, c)| c.episodes).sum();
    announce(
        &format!(
            "{}: {} training runs ({} episodes in all){}, preset {:?}",
            plan.title,
            plan.points.len(),
            episodes,
            if plan.baselines {
                " and the baselines"
            } else {
                ""
            },
            preset
        ),
        &plan.points.iter().map(|p| &p.1).collect::<Vec<_>>(),
    );
    let envs = Envs::start(envs_urls)?;
    let mut rows = Vec::new();
    let mut curves: Vec<(String, Vec<EpisodeRecord>)> = Vec::new();
    for (x, cfg) in &plan.points {
        let mut cfg = cfg.clone();
        cfg.envs = envs.urls.clone();
        let name = format!(
            "{}{}",
            plan.x_name.split(' ').next().unwrap_or("x").to_lowercase(),
            x
        );
        let dir = train_job(&jobs_root(out), &name, cfg.clone())?;
        curves.push((format!("{} = {x}", plan.x_name), metrics::read(&dir)?));
        let r = eval_job(&jobs_root(out), &envs, &cfg, "td3", Some(&dir))?;
        rows.push(Row {
            x_name: plan.x_name.into(),
            x: *x,
            policy: "td3".into(),
            eval: r,
            run_dir: Some(dir),
        });
        if plan.baselines {
            for b in ["scan", "aco", "rrt", "oracle"] {
                let r = eval_job(&jobs_root(out), &envs, &cfg, b, None)?;
                rows.push(Row {
                    x_name: plan.x_name.into(),
                    x: *x,
                    policy: b.into(),
                    eval: r,
                    run_dir: None,
                });
            }
        }
    }
    envs.stop();
    let mut written = Vec::new();
    let json = out.join("results.json");
    write_atomic(&json, serde_json::to_string_pretty(&rows)?.as_bytes())?;
    written.push(json);
    let table = out.join("table.md");
    write_atomic(&table, markdown(&plan, &rows).as_bytes())?;
    written.push(table);
    let fig = out.join(format!("{id}.png"));
    if plan.metric == Metric::Return {
        plot::curves(
            &curves,
            &format!("{} (mean of 10 episodes)", plan.title),
            &fig,
        )?;
    } else {
        let series = series(&rows, plan.metric);
        plot::sweep(&series, plan.x_name, plan.metric.name(), plan.title, &fig)?;
    }
    written.push(fig);
    Ok(written)
}

fn series(rows: &[Row], m: Metric) -> Vec<(String, Vec<(f64, f64)>)> {
    let mut out: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
    for r in rows {
        let v = (r.x, m.of(&r.eval).0);
        match out.iter_mut().find(|s| s.0 == r.policy) {
            Some(s) => s.1.push(v),
            None => out.push((r.policy.clone(), vec![v])),
        }
    }
    out
}

fn markdown(plan: &Plan, rows: &[Row]) -> String {
    let mut policies: Vec<&str> = Vec::new();
    for r in rows {
        if !policies.contains(&r.policy.as_str()) {
            policies.push(&r.policy);
        }
    }
    let mut xs: Vec<f64> = rows.iter().map(|r| r.x).collect();
    xs.dedup();
    let mut s = format!(
        "# {}\n\n{} (mean ± std over the evaluation episodes; completed/episodes in brackets)\n\n| {} |",
        plan.title,
        plan.metric.name(),
        plan.x_name
    );
    for p in &policies {
        s.push_str(&format!(" {p} |"));
    }
    s.push_str("\n|---|");
    s.push_str(&"---|".repeat(policies.len()));
    s.push('\n');
    for x in xs {
        s.push_str(&format!("| {x} |"));
        for p in &policies {
            match rows.iter().find(|r| r.x == x && r.policy == *p) {
                Some(r) => {
                    let (m, d) = plan.metric.of(&r.eval);
                    let done = (r.eval.completion_rate * r.eval.episodes as f64).round();
                    s.push_str(&format!(" {m:.2} ± {d:.2} ({done}/{}) |", r.eval.episodes));
                }
                None => s.push_str(" – |"),
            }
        }
        s.push('\n');
    }
    s
}

/// E4: the ablation of the four tricks at K = 40 (quick: K = 5): learning curves and critic loss
/// of the full method and of each trick switched off, and their evaluations.
fn ablation(preset: Preset, out: &Path, envs_urls: &[String]) -> anyhow::Result<Vec<PathBuf>> {
    let k = if preset == Preset::Quick { 5 } else { 40 };
    let base = with_k(&preset_config(preset), k);
    let variants: Vec<(&str, TrainConfig)> = vec![
        ("full", base.clone()),
        ("no-information-enhancement", {
            let mut c = base.clone();
            c.tricks.information_enhancement = false;
            c
        }),
        ("no-reward-shaping", {
            let mut c = base.clone();
            c.tricks.reward_shaping = false;
            c
        }),
        ("no-dimension-spread", {
            let mut c = base.clone();
            c.tricks.dimension_spread = false;
            c
        }),
        ("no-done-or-terminated", {
            let mut c = base.clone();
            c.tricks.done_or_terminated = false;
            c
        }),
    ];
    announce(
        &format!(
            "E4: ablation of the four tricks at K = {k}: {} training runs of {} episodes, preset {preset:?}",
            variants.len(),
            base.episodes
        ),
        &variants.iter().map(|v| &v.1).collect::<Vec<_>>(),
    );
    let envs = Envs::start(envs_urls)?;
    let mut rows = Vec::new();
    let mut curves = Vec::new();
    for (i, (name, cfg)) in variants.iter().enumerate() {
        let mut cfg = cfg.clone();
        cfg.envs = envs.urls.clone();
        let dir = train_job(&jobs_root(out), name, cfg.clone())?;
        curves.push((name.to_string(), metrics::read(&dir)?));
        let eval = eval_job(&jobs_root(out), &envs, &cfg, name, Some(&dir))?;
        rows.push(Row {
            x_name: "variant".into(),
            x: i as f64,
            policy: name.to_string(),
            eval,
            run_dir: Some(dir),
        });
    }
    envs.stop();
    finish(out, "e4", &rows, "E4: ablation of the tricks", |fig| {
        plot::curves(&curves, &format!("E4 (K = {k})"), fig)
    })
}

/// E7: hyper-parameter grids at K = 25 (quick: K = 5): γ × replay size and hidden units ×
/// replay size, TD3 completion time in each cell.
fn grids(preset: Preset, out: &Path, envs_urls: &[String]) -> anyhow::Result<Vec<PathBuf>> {
    let k = if preset == Preset::Quick { 5 } else { 25 };
    let base = with_k(&preset_config(preset), k);
    let (gammas, buffers, hidden): (Vec<f64>, Vec<usize>, Vec<i64>) = match preset {
        Preset::Quick => (vec![0.8, 0.99], vec![5_000], vec![32]),
        Preset::Paper => (
            vec![0.8, 0.9, 0.99],
            vec![10_000, 50_000, 100_000],
            vec![100, 200, 400],
        ),
    };
    let mut cells: Vec<(String, TrainConfig)> = Vec::new();
    for &b in &buffers {
        for &g in &gammas {
            let mut c = base.clone();
            c.td3.gamma = g;
            c.td3.replay_capacity = b;
            cells.push((format!("gamma={g} buffer={b}"), c));
        }
        for &h in &hidden {
            let mut c = base.clone();
            c.td3.hidden = h;
            c.td3.replay_capacity = b;
            cells.push((format!("hidden={h} buffer={b}"), c));
        }
    }
    announce(
        &format!(
            "E7: hyper-parameter grids at K = {k}: {} training runs of {} episodes, preset {preset:?}",
            cells.len(),
            base.episodes
        ),
        &cells.iter().map(|c| &c.1).collect::<Vec<_>>(),
    );
    let envs = Envs::start(envs_urls)?;
    let mut rows = Vec::new();
    for (i, (name, cfg)) in cells.iter().enumerate() {
        let mut cfg = cfg.clone();
        cfg.envs = envs.urls.clone();
        let dir = train_job(&jobs_root(out), &name.replace(['=', ' '], "-"), cfg.clone())?;
        let eval = eval_job(&jobs_root(out), &envs, &cfg, "td3", Some(&dir))?;
        rows.push(Row {
            x_name: "cell".into(),
            x: i as f64,
            policy: name.clone(),
            eval,
            run_dir: Some(dir),
        });
    }
    envs.stop();
    let series: Vec<(String, Vec<(f64, f64)>)> = rows
        .iter()
        .map(|r| (r.policy.clone(), vec![(r.x, r.eval.completion_time.mean)]))
        .collect();
    finish(out, "e7", &rows, "E7: hyper-parameter grids", |fig| {
        plot::sweep(
            &series,
            "cell",
            "completion time [s]",
            "E7: completion time per cell",
            fig,
        )
    })
}

/// E8: the trajectory of a trained policy at K = 40 (quick: K = 8) on the map, 2D and 3D.
fn trajectory(preset: Preset, out: &Path, envs_urls: &[String]) -> anyhow::Result<Vec<PathBuf>> {
    let k = if preset == Preset::Quick { 8 } else { 40 };
    let mut cfg = with_k(&preset_config(preset), k);
    announce(
        &format!(
            "E8: trajectory of TD3 at K = {k}: 1 training run of {} episodes, preset {preset:?}",
            cfg.episodes
        ),
        &[&cfg],
    );
    let envs = Envs::start(envs_urls)?;
    cfg.envs = envs.urls.clone();
    let dir = train_job(&jobs_root(out), "k", cfg.clone())?;
    let eval = eval_job(&jobs_root(out), &envs, &cfg, "td3", Some(&dir))?;
    envs.stop();
    let map: plot::MapInfo = serde_json::from_str(&std::fs::read_to_string(dir.join("map.json"))?)
        .context("map.json")?;
    let ep = eval
        .per_episode
        .iter()
        .find(|e| e.completed)
        .or(eval.per_episode.first())
        .context("no evaluation episode")?
        .clone();
    let title = format!(
        "E8: TD3, K = {k}, seed {}: {} steps, {:.1} s, {}",
        ep.seed,
        ep.steps,
        ep.completion_time,
        if ep.completed {
            "every node served"
        } else {
            "incomplete"
        }
    );
    let rows = vec![Row {
        x_name: "K".into(),
        x: f64::from(k),
        policy: "td3".into(),
        eval,
        run_dir: Some(dir),
    }];
    let fig3d = out.join("e8-3d.png");
    plot::trajectory_3d(&map, &ep.trajectory, cfg.scenario.altitude, &title, &fig3d)?;
    let mut written = finish(out, "e8", &rows, "E8: trajectory", |fig| {
        plot::trajectory(&map, &ep.trajectory, &title, fig)
    })?;
    written.push(fig3d);
    Ok(written)
}

/// Writes `results.json`, `table.md` (completion time, energy, LoS per row) and `<id>.png`.
fn finish(
    out: &Path,
    id: &str,
    rows: &[Row],
    title: &str,
    figure: impl FnOnce(&Path) -> anyhow::Result<()>,
) -> anyhow::Result<Vec<PathBuf>> {
    let json = out.join("results.json");
    write_atomic(&json, serde_json::to_string_pretty(rows)?.as_bytes())?;
    let mut md = format!(
        "# {title}\n\n| run | completed | completion time [s] | flight energy [kJ] | LoS service ratio |\n|---|---|---|---|---|\n"
    );
    for r in rows {
        let e = &r.eval;
        md.push_str(&format!(
            "| {} | {}/{} | {:.2} ± {:.2} | {:.2} ± {:.2} | {:.3} |\n",
            r.policy,
            (e.completion_rate * e.episodes as f64).round(),
            e.episodes,
            e.completion_time.mean,
            e.completion_time.std,
            e.energy.mean / 1e3,
            e.energy.std / 1e3,
            e.los_ratio.mean
        ));
    }
    let table = out.join("table.md");
    write_atomic(&table, md.as_bytes())?;
    let fig = out.join(format!("{id}.png"));
    figure(&fig)?;
    Ok(vec![json, table, fig])
}
