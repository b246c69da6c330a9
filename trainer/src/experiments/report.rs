//! Reporting: an experiment's tables (`table.md`), its numbers (`results.json`,
//! `results-test.json`) and its figures, from its finished jobs.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use serde::{Deserialize, Serialize};

use super::catalogue::{Arm, Experiment, Job, Metric, Plan, Show, baselines_at};
use super::evals::{eval_baseline, test_eval};
use super::jobs::{job_dir, read_json};
use crate::baseline_cache;
use crate::checkpoint::write_atomic;
use crate::envs::Envs;
use crate::eval::{EvalReport, Paired};
use crate::metrics::{self, EpisodeRecord};
use crate::missions::TEST;
use crate::plot;
use crate::stats::{self, Bootstrap, Estimate, Scores};
use crate::train::stop_path;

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

/// Reads every job's evaluation (and the baselines') and writes the experiment's results;
/// `table.md` opens with `note`.
pub(super) fn tabulate(
    id: Experiment,
    plan: &Plan,
    root: &Path,
    envs: &Envs,
    out: &Path,
    note: &str,
) -> anyhow::Result<Vec<PathBuf>> {
    let mut rows = Vec::new();
    let mut runs: Vec<(&Job, PathBuf)> = Vec::new();
    let mut baselines_done: Vec<f64> = Vec::new();
    for job in &plan.jobs {
        let dir = job_dir(root, job);
        if !runs.iter().any(|r| r.0.name == job.name) {
            runs.push((job, dir.clone()));
        }
        // The paper-missions tables are seed 0's, as before the seeds (one trainer seed on the
        // paper's 25 missions); every seed is in the test-missions table.
        if job.seed != 0 {
            continue;
        }
        let eval: EvalReport = serde_json::from_str(
            &std::fs::read_to_string(dir.join("eval.json"))
                .with_context(|| format!("{}: no eval.json", dir.display()))?,
        )?;
        rows.push(Row {
            x_name: plan.x_name.into(),
            x: job.x,
            policy: job.arm.label(),
            eval,
            run_dir: Some(dir.clone()),
        });
        // The baselines once per sweep point, however many arms it has.
        if plan.baselines && !baselines_done.contains(&job.x) {
            baselines_done.push(job.x);
            for b in baselines_at(&job.cfg) {
                rows.push(Row {
                    x_name: plan.x_name.into(),
                    x: job.x,
                    policy: b.into(),
                    eval: eval_baseline(root, envs, &job.cfg, b)?,
                    run_dir: None,
                });
            }
        }
    }
    let mut written = Vec::new();
    let json = out.join("results.json");
    write_atomic(&json, serde_json::to_string_pretty(&rows)?.as_bytes())?;
    written.push(json);
    let mut md = note.to_owned();
    md.push_str(&match plan.show {
        Show::Sweep(m) => markdown(plan, m, &rows),
        Show::Curves => markdown(plan, Metric::Time, &rows),
        Show::Ablation | Show::Grid | Show::Trajectory => run_table(&plan.title, &rows),
    });
    let arms = test_arms(plan, root, envs)?;
    let (test_md, panels) = test_table(plan, &arms);
    md.push_str(&test_md);
    md.push_str(&runs_table(&runs));
    let test_json = out.join("results-test.json");
    write_atomic(&test_json, serde_json::to_string_pretty(&arms)?.as_bytes())?;
    written.push(test_json);
    let profile_fig = out.join(format!("{id}-profile.png"));
    plot::profiles(
        &panels,
        &format!(
            "{}: performance profiles on the {} test missions (bands: 95 % intervals)",
            plan.title, TEST.count
        ),
        &profile_fig,
    )?;
    written.push(profile_fig);
    let table = out.join("table.md");
    write_atomic(&table, md.as_bytes())?;
    written.push(table);
    let fig = out.join(format!("{id}.png"));
    // Seed 0's curves, as the paper-missions tables (every seed's curves would repeat the
    // palette's colours).
    let curves = || -> anyhow::Result<Vec<(String, Vec<EpisodeRecord>)>> {
        runs.iter()
            .filter(|(j, _)| j.seed == 0)
            .map(|(j, d)| {
                let label = if plan.show == Show::Ablation {
                    j.arm.label()
                } else {
                    format!("{} = {}", plan.x_name, j.x)
                };
                Ok((label, metrics::read(d)?))
            })
            .collect()
    };
    match plan.show {
        Show::Sweep(m) => {
            plot::sweep(&series(&rows, m), plan.x_name, m.name(), &plan.title, &fig)?;
        }
        Show::Curves => plot::curves(
            &curves()?,
            &format!("{} (mean of 10 episodes)", plan.title),
            &fig,
        )?,
        Show::Ablation => plot::curves(&curves()?, &plan.title, &fig)?,
        Show::Grid => {
            // Completion time against the replay size, a line per γ and one per width; a line
            // whose runs are all another's (the default γ is the default width) is drawn once,
            // named for both.
            struct Line<'a> {
                name: String,
                runs: Vec<&'a str>,
                pts: Vec<(f64, f64)>,
            }
            let mut lines: Vec<Line> = Vec::new();
            for r in &rows {
                let Some((job, cell)) = plan.jobs.iter().find_map(|j| match &j.arm {
                    Arm::Cell(c) if c.label() == r.policy => Some((j, c)),
                    _ => None,
                }) else {
                    continue;
                };
                let (name, p) = (
                    cell.line(),
                    (cell.buffer as f64, r.eval.completion_time.mean),
                );
                match lines.iter_mut().find(|l| l.name == name) {
                    Some(l) => {
                        l.runs.push(&job.name);
                        l.pts.push(p);
                    }
                    None => lines.push(Line {
                        name,
                        runs: vec![&job.name],
                        pts: vec![p],
                    }),
                }
            }
            let mut series: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
            let mut seen: Vec<Vec<&str>> = Vec::new();
            for l in lines {
                match seen.iter().position(|r| *r == l.runs) {
                    Some(i) => series[i].0 = format!("{} = {}", series[i].0, l.name),
                    None => {
                        seen.push(l.runs);
                        series.push((l.name, l.pts));
                    }
                }
            }
            plot::sweep(
                &series,
                "replay size",
                "completion time [s]",
                "E7: completion time per cell",
                &fig,
            )?;
        }
        Show::Trajectory => {
            // Seed 0's run, the one the paper-missions rows are of.
            let Some((job, dir)) = runs.iter().find(|(j, _)| j.seed == 0) else {
                bail!("{id}: seed 0's run is not done yet: its trajectory is the figure");
            };
            let map: plot::MapInfo =
                serde_json::from_str(&std::fs::read_to_string(dir.join("map.json"))?)
                    .context("map.json")?;
            let eval = &rows.first().context("no seed-0 evaluation")?.eval;
            let ep = eval
                .per_episode
                .iter()
                .find(|e| e.completed)
                .or(eval.per_episode.first())
                .context("no evaluation episode")?;
            let title = format!(
                "E8: TD3, K = {}, seed {}: {} steps, {:.1} s, {}",
                job.x,
                ep.seed,
                ep.steps,
                ep.completion_time,
                if ep.completed {
                    "every node served"
                } else {
                    "incomplete"
                }
            );
            plot::trajectory(&map, &ep.trajectory, &title, &fig)?;
            let fig3d = out.join(format!("{id}-3d.png"));
            plot::trajectory_3d(
                &map,
                &ep.trajectory,
                job.cfg.scenario.altitude,
                &title,
                &fig3d,
            )?;
            written.push(fig3d);
        }
    }
    written.push(fig);
    Ok(written)
}

/// One arm of the test-missions table at one sweep point: every seed's ratios to the Oracle.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TestArm {
    /// The sweep variable's value.
    pub x: f64,
    /// `td3` (or the arm's label) or a baseline's name.
    pub arm: String,
    /// The jobs (one per trainer seed) of a learned arm; empty for a planner.
    pub runs: Vec<String>,
    /// Missions completed, per run.
    pub completed: Vec<usize>,
    /// Missions per run.
    pub missions: usize,
    /// Completed over all runs' missions, with its Wilson 95 % interval.
    pub completion: Estimate,
    /// The time over the Oracle's, per run and mission (runs × missions).
    pub ratios: Scores,
    /// The ratios' IQM with its 95 % interval (over `interval_over`).
    pub ratio_iqm: Estimate,
    /// `seeds` (rliable's stratified bootstrap, the missions as tasks) or `missions` (one run).
    pub interval_over: String,
    /// The ratios' median and mean.
    pub ratio_median: f64,
    /// The ratios' mean.
    pub ratio_mean: f64,
    /// Each run's IQM (the seeds' spread).
    pub run_iqm: Vec<f64>,
    /// For a planner: the probability that the learned arm at this point improves on it (has the
    /// lower ratio on a mission), with its interval.
    pub learned_improves: Option<Estimate>,
}

/// τ of the performance profiles: 0.8 to 2.0 in steps of 0.01.
fn profile_taus() -> Vec<f64> {
    (0..=120).map(|i| 0.8 + 0.01 * f64::from(i)).collect()
}

/// The arms of the test-missions table: per sweep point, each learned arm over its seeds (from
/// its jobs' `eval-test.json`, flown now where missing) and, with baselines, each planner, all
/// against the Oracle on the same missions.
fn test_arms(plan: &Plan, root: &Path, envs: &Envs) -> anyhow::Result<Vec<TestArm>> {
    let b = Bootstrap::default();
    let mut arms: Vec<TestArm> = Vec::new();
    // (x, label) in plan order, each with its seeds' jobs.
    let mut groups: Vec<(f64, String, Vec<&Job>)> = Vec::new();
    for job in &plan.jobs {
        match groups
            .iter_mut()
            .find(|g| g.0 == job.x && g.1 == job.arm.label())
        {
            Some(g) => {
                if !g.2.iter().any(|j| j.name == job.name) {
                    g.2.push(job);
                }
            }
            None => groups.push((job.x, job.arm.label(), vec![job])),
        }
    }
    let arm = |x: f64, name: String, runs: Vec<String>, reports: Vec<EvalReport>| {
        let paired: Vec<&Paired> = reports
            .iter()
            .filter_map(|r| r.versus_oracle.as_ref())
            .collect();
        let rows: Vec<Vec<f64>> = paired.iter().map(|p| p.ratios.clone()).collect();
        let ratios = Scores::from_rows(&rows).map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
        let completed: Vec<usize> = paired.iter().map(|p| p.completed).collect();
        let missions = ratios.tasks;
        Ok::<_, anyhow::Error>(TestArm {
            x,
            arm: name,
            runs,
            completion: stats::wilson(completed.iter().sum(), missions * completed.len(), 1.96),
            completed,
            missions,
            ratio_iqm: stats::ratio_iqm(&ratios, b),
            interval_over: stats::interval_over(ratios.runs).to_owned(),
            ratio_median: stats::median(&ratios.values),
            ratio_mean: stats::mean(&ratios.values),
            run_iqm: rows.iter().map(|r| stats::iqm(r)).collect(),
            ratios,
            learned_improves: None,
        })
    };
    let mut xs_done: Vec<f64> = Vec::new();
    for (x, label, jobs) in &groups {
        let mut reports = Vec::new();
        for j in jobs {
            reports.push(test_eval(root, envs, j, &job_dir(root, j))?);
        }
        let runs = jobs.iter().map(|j| j.name.clone()).collect();
        let learned = arm(*x, label.clone(), runs, reports)?;
        let learned_ratios = learned.ratios.clone();
        arms.push(learned);
        if plan.baselines && !xs_done.contains(x) {
            xs_done.push(*x);
            let cfg = &jobs[0].cfg;
            let oracle = baseline_cache::cached_eval(
                root,
                envs,
                cfg,
                "oracle",
                TEST.first_seed,
                TEST.count,
            )?;
            for name in baselines_at(cfg) {
                let mut r = if name == "oracle" {
                    oracle.clone()
                } else {
                    baseline_cache::cached_eval(root, envs, cfg, name, TEST.first_seed, TEST.count)?
                };
                r.versus_oracle = Some(Paired::of(&r, &oracle)?);
                let mut a = arm(*x, name.to_owned(), Vec::new(), vec![r])?;
                if name != "oracle" {
                    a.learned_improves = Some(stats::improvement(&learned_ratios, &a.ratios, b));
                }
                arms.push(a);
            }
        }
    }
    Ok(arms)
}

/// The test-missions table of `arms` (markdown) and, per sweep point, its performance profiles.
fn test_table(plan: &Plan, arms: &[TestArm]) -> (String, Vec<(String, Vec<plot::Profile>)>) {
    // The sweep point of each row: its value, or where the arms are the sweep (an ablation's,
    // E10's), the name of the learned arm there (`at`), so that a baseline's row says which.
    let ablation = plan.show == Show::Ablation;
    let x_head = if ablation { "at" } else { plan.x_name };
    let at = |x: f64| -> String {
        match plan.jobs.iter().find(|j| j.x == x) {
            Some(j) if ablation => j.arm.label(),
            _ => x.to_string(),
        }
    };
    let mut md = format!(
        "\n## On the test missions ({} missions, episode seeds {}–{}), every trainer seed\n\n\
         Completed: over all runs' missions, with the Wilson 95 % interval; `worst` is the seed that completed fewest. \
         Time over the Oracle's on the same mission: IQM with its 95 % interval (over the trainer seeds, rliable's stratified \
         bootstrap with the missions as tasks, where an arm has two seeds or more; over the missions where it has one: a planner, or a \
         single seed, which then says nothing of other seeds), median and mean; {}. `P(learned better)`: the probability \
         that the learned arm's ratio is below the planner's on a mission (rliable's probability of improvement), with its interval.\n\n\
         | {} | arm | seeds | completed | 95 % interval | worst seed | time / Oracle's: IQM [95 %] | over | median | mean | P(learned better) [95 %] |\n\
         |---|---|---|---|---|---|---|---|---|---|---|\n",
        TEST.count,
        TEST.first_seed,
        TEST.first_seed + u64::from(TEST.count) - 1,
        crate::eval::MISSED_MISSION_RULE,
        x_head,
    );
    let taus = profile_taus();
    let profile_b = Bootstrap {
        reps: 2000,
        ..Bootstrap::default()
    };
    let mut panels: Vec<(String, Vec<plot::Profile>)> = Vec::new();
    for a in arms {
        let seeds = if a.runs.is_empty() {
            "–".to_owned()
        } else {
            a.runs.len().to_string()
        };
        let total: usize = a.completed.iter().sum();
        let worst = if a.runs.len() > 1 {
            format!(
                "{}/{}",
                a.completed.iter().min().copied().unwrap_or(0),
                a.missions
            )
        } else {
            "–".to_owned()
        };
        md.push_str(&format!(
            "| {} | {} | {} | {}/{} | {:.1}–{:.1} % | {} | {} | {} | {:.3} | {:.3} | {} |\n",
            at(a.x),
            a.arm,
            seeds,
            total,
            a.missions * a.completed.len(),
            100.0 * a.completion.lo,
            100.0 * a.completion.hi,
            worst,
            a.ratio_iqm.show(3),
            a.interval_over,
            a.ratio_median,
            a.ratio_mean,
            a.learned_improves
                .map_or_else(|| "–".to_owned(), |e| e.show(2)),
        ));
        if a.arm == "oracle" {
            continue;
        }
        let name = format!("{} = {}", plan.x_name, a.x);
        let curve = plot::Profile {
            name: if a.runs.is_empty() {
                a.arm.clone()
            } else {
                format!(
                    "{} ({} seed{})",
                    a.arm,
                    a.runs.len(),
                    if a.runs.len() == 1 { "" } else { "s" }
                )
            },
            values: stats::ratio_profile(&a.ratios, &taus, profile_b),
            taus: taus.clone(),
        };
        match panels.iter_mut().find(|p| p.0 == name) {
            Some(p) => p.1.push(curve),
            None => panels.push((name, vec![curve])),
        }
    }
    (md, panels)
}

/// A commit hash cut to 12 digits, its `-dirty` mark kept.
fn short_commit(c: &str) -> String {
    let (hash, dirty) = c.split_once('-').unwrap_or((c, ""));
    let short: String = hash.chars().take(12).collect();
    if dirty.is_empty() {
        short
    } else {
        format!("{short}-{dirty}")
    }
}

/// Where each run stopped and why, and what trained it.
fn runs_table(runs: &[(&Job, PathBuf)]) -> String {
    let mut s = String::from(
        "\n## Runs\n\n| run | stopped at episode | why | training wall-clock [s] | trainer commit |\n|---|---|---|---|---|\n",
    );
    for (job, dir) in runs {
        let stop = read_json(&stop_path(dir)).unwrap_or_default();
        let commits: Vec<String> = std::fs::read_to_string(dir.join("invocations.jsonl"))
            .unwrap_or_default()
            .lines()
            .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
            .filter_map(|v| v.get("commit").and_then(|c| c.as_str()).map(short_commit))
            .fold(Vec::new(), |mut acc: Vec<String>, c: String| {
                if !acc.contains(&c) {
                    acc.push(c);
                }
                acc
            });
        s.push_str(&format!(
            "| {} | {} | {} | {:.0} | {} |\n",
            job.name,
            stop.get("episode")
                .map(|v| v.to_string())
                .unwrap_or_default(),
            stop.get("detail").and_then(|v| v.as_str()).unwrap_or(""),
            stop.get("wall_s").and_then(|v| v.as_f64()).unwrap_or(0.0),
            commits.join(", ")
        ));
    }
    s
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

fn markdown(plan: &Plan, metric: Metric, rows: &[Row]) -> String {
    let mut policies: Vec<&str> = Vec::new();
    for r in rows {
        if !policies.contains(&r.policy.as_str()) {
            policies.push(&r.policy);
        }
    }
    let mut xs: Vec<f64> = rows.iter().map(|r| r.x).collect();
    xs.dedup();
    let mut s = format!(
        "# {}\n\n{} (mean ± std over the evaluation episodes; completed/episodes in brackets). One trainer seed (seed 0) on the paper's 25 missions: the seeds and their intervals are in the test-missions table below.\n\n| {} |",
        plan.title,
        metric.name(),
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
                    let (m, d) = metric.of(&r.eval);
                    let done = (r.eval.completion_rate * r.eval.episodes as f64).round();
                    s.push_str(&format!(" {m:.2} ± {d:.2} ({done}/{}) |", r.eval.episodes));
                }
                None => s.push_str(" – |"),
            }
        }
        s.push('\n');
    }
    // How good the learned policy is: its gap to the Oracle, the full-information planner.
    let at = |x: f64, p: &str| rows.iter().find(|r| r.x == x && r.policy == p);
    if metric != Metric::Los && policies.contains(&"td3") && policies.contains(&"oracle") {
        s.push_str(&format!(
            "\nTD3-TDCTM against the Oracle ({}):\n\n| {} | td3 | oracle | gap |\n|---|---|---|---|\n",
            metric.name(),
            plan.x_name
        ));
        let mut seen: Vec<f64> = Vec::new();
        for r in rows {
            if seen.contains(&r.x) {
                continue;
            }
            seen.push(r.x);
            if let (Some(t), Some(o)) = (at(r.x, "td3"), at(r.x, "oracle")) {
                let (t, o) = (metric.of(&t.eval).0, metric.of(&o.eval).0);
                s.push_str(&format!(
                    "| {} | {t:.2} | {o:.2} | {:+.1} % |\n",
                    r.x,
                    100.0 * (t / o - 1.0)
                ));
            }
        }
    }
    s
}

/// The table of every run: completion, time, energy, LoS (E4, E7, E8).
fn run_table(title: &str, rows: &[Row]) -> String {
    let mut md = format!(
        "# {title}\n\nOne trainer seed (seed 0) on the paper's 25 missions: the seeds and their intervals are in the test-missions table below.\n\n| run | completed | completion time [s] | flight energy [kJ] | LoS service ratio |\n|---|---|---|---|---|\n"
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
    md
}
