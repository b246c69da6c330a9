//! The catalogue: which experiments there are, what each trains (its jobs, one run each) and how
//! its results are shown. Nothing here touches a file.

use std::fmt;
use std::str::FromStr;

use anyhow::bail;
use serde::{Deserialize, Serialize};

use crate::baselines;
use crate::config::TrainConfig;
use crate::eval::EvalReport;

/// An experiment (MODEL §7; E9 and E10 are beyond the paper, MODEL §8).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Experiment {
    /// Completion time against the altitude H.
    E1,
    /// Completion time against K.
    E2,
    /// Flight energy against K.
    E3,
    /// The ablation of the four tricks.
    E4,
    /// Learning curves for several K.
    E5,
    /// The LoS service ratio against K.
    E6,
    /// E6 with NLoS links that close (η_NLoS = [`E6_NLOS_ETA_DB`]).
    E6Nlos,
    /// The hyper-parameter grids.
    E7,
    /// One trajectory, 2D and 3D.
    E8,
    /// The fleet size M.
    E9,
    /// Fixed altitude against altitude control.
    E10,
    /// The learner's additions (MODEL §9) against the paper's TD3-TDCTM: all together, each
    /// alone and all but each.
    E11,
}

impl Experiment {
    /// Every experiment, in the order of the docs.
    pub const ALL: [Self; 12] = [
        Self::E1,
        Self::E2,
        Self::E3,
        Self::E4,
        Self::E5,
        Self::E6,
        Self::E6Nlos,
        Self::E7,
        Self::E8,
        Self::E9,
        Self::E10,
        Self::E11,
    ];

    /// Its id on the command line and in file names (`e2`, `e6-nlos`).
    pub fn id(self) -> &'static str {
        match self {
            Self::E1 => "e1",
            Self::E2 => "e2",
            Self::E3 => "e3",
            Self::E4 => "e4",
            Self::E5 => "e5",
            Self::E6 => "e6",
            Self::E6Nlos => "e6-nlos",
            Self::E7 => "e7",
            Self::E8 => "e8",
            Self::E9 => "e9",
            Self::E10 => "e10",
            Self::E11 => "e11",
        }
    }
}

impl fmt::Display for Experiment {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.id())
    }
}

impl FromStr for Experiment {
    type Err = anyhow::Error;

    /// An id, in any case (`e2`, `E6-NLOS`).
    fn from_str(s: &str) -> anyhow::Result<Self> {
        let id = s.to_lowercase();
        match Self::ALL.into_iter().find(|e| e.id() == id) {
            Some(e) => Ok(e),
            None => bail!(
                "unknown experiment {s:?}; expected one of {}",
                Self::ALL.map(Self::id).join(", ")
            ),
        }
    }
}

/// Budget presets.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize, Deserialize)]
pub enum Preset {
    /// Minutes: small K, small networks, few episodes (exercised by the test suite).
    Quick,
    /// The paper's configuration at real budgets: hours per run on a CPU.
    Paper,
}

impl Preset {
    /// Trainer seeds per job when `--seeds` is not given: the paper preset's results rest on
    /// five (the evaluation's standard), the quick preset's on one.
    pub fn default_seeds(self) -> u32 {
        match self {
            Self::Quick => 1,
            Self::Paper => 5,
        }
    }

    /// `quick` or `paper`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Quick => "quick",
            Self::Paper => "paper",
        }
    }
}

/// Training settings of a preset, applied to a base config. The paper preset trains until the
/// convergence rule holds, at most 4000 episodes (the experiments that need other budgets set
/// theirs).
pub(super) fn preset_config(p: Preset) -> TrainConfig {
    let mut c = TrainConfig {
        checkpoint_every: 100,
        ..TrainConfig::default()
    };
    match p {
        Preset::Paper => {
            c.episodes = 4000;
            c.convergence.enabled = true;
        }
        Preset::Quick => {
            c.episodes = 40;
            c.threads = 1;
            c.scenario.area_side = 500.0;
            c.scenario.max_steps = 80;
            c.td3.hidden = 64.into();
            c.td3.batch_size = 64;
            c.td3.learning_starts = 500;
            c.td3.sigma_decay = 0.97;
            c.eval.episodes = 5;
        }
    }
    c
}

/// One training run of an experiment.
#[derive(Clone, Debug)]
pub struct Job {
    /// Its name: the run's folder under `jobs/<preset>/` and its name under `models/`; a job of
    /// trainer seed s > 0 carries `-s<s>` after the name of its seed-0 job (`k25-s3`).
    pub name: String,
    /// The trainer seed (the run's `seed`: initialisation, exploration noise, replay sampling).
    pub seed: u64,
    /// At most this many trainer seeds of the job run (`None`: all of `--seeds`): E11's single
    /// additions run at 3 where its two main arms run at 5.
    pub seeds: Option<u32>,
    /// The sweep variable's value (for the tables and figures).
    pub x: f64,
    /// What sets it apart (its row name in the tables: [`Arm::label`]).
    pub arm: Arm,
    /// The run.
    pub cfg: TrainConfig,
}

impl Job {
    /// Trainer seed 0's job `name` at sweep point `x`, its row `arm`, training `cfg`, at every
    /// seed of `--seeds`.
    fn new(name: String, x: f64, arm: Arm, cfg: TrainConfig) -> Self {
        Self {
            name,
            seed: 0,
            seeds: None,
            x,
            arm,
            cfg,
        }
    }
}

/// What sets a job's run apart within its experiment: the row it is named by in the tables.
#[derive(Clone, Debug, PartialEq)]
pub enum Arm {
    /// TD3-TDCTM at a sweep point (`td3`).
    Td3,
    /// A named arm of an ablation or a comparison (E4's `no-reward-shaping`, E10's
    /// `altitude-control`).
    Named(String),
    /// A cell of E7's grids.
    Cell(GridCell),
}

impl Arm {
    /// Its row name in the tables (`td3`, `no-reward-shaping`, `gamma=0.8 buffer=50000`).
    pub fn label(&self) -> String {
        match self {
            Self::Td3 => "td3".to_owned(),
            Self::Named(n) => n.clone(),
            Self::Cell(c) => c.label(),
        }
    }
}

/// A cell of E7's grids: one hyper-parameter varied, at one replay size.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GridCell {
    /// The varied hyper-parameter and its value.
    pub varied: Varied,
    /// The replay buffer's capacity.
    pub buffer: usize,
}

/// The hyper-parameter a grid cell varies (the other keeps its default).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Varied {
    /// The discount γ.
    Gamma(f64),
    /// The hidden layers' width.
    Hidden(i64),
}

impl GridCell {
    /// The line of E7's figure the cell lies on: `gamma=0.8`, `hidden=200`.
    pub fn line(&self) -> String {
        match self.varied {
            Varied::Gamma(g) => format!("gamma={g}"),
            Varied::Hidden(h) => format!("hidden={h}"),
        }
    }

    /// Its row name: `gamma=0.8 buffer=50000`.
    pub fn label(&self) -> String {
        format!("{} buffer={}", self.line(), self.buffer)
    }

    /// Its part of a job name: `gamma0.8-buffer50000`.
    pub fn slug(&self) -> String {
        self.label().replace('=', "").replace(' ', "-")
    }
}

/// η_NLoS of the E6 variant in which NLoS links close: at the default altitude and power, the
/// NLoS coverage radius is then about half the LoS one (≈ 93 m against 187 m); at the paper's
/// 21 dB it is below the altitude, so no NLoS link ever closes and E6 measures nothing.
pub const E6_NLOS_ETA_DB: f64 = 4.0;

/// The baselines every sweep with baselines evaluates.
pub const BASELINES: [&str; 5] = baselines::NAMES;

/// The baselines evaluated at a job's scenario: [`BASELINES`], and with altitude control the
/// altitude Oracle too (`oracle-alt`, the strongest planner there).
pub fn baselines_at(cfg: &TrainConfig) -> Vec<&'static str> {
    let mut v = BASELINES.to_vec();
    if cfg.scenario.altitude_control {
        v.push(baselines::ORACLE_ALT);
    }
    v
}

/// What one experiment trains and how it is shown.
pub(super) struct Plan {
    /// The figures' and tables' title.
    pub(super) title: String,
    /// The sweep variable's name (`K`, `H [m]`, `arm`).
    pub(super) x_name: &'static str,
    /// Its jobs, seed by seed ([`seeded_plan`]).
    pub(super) jobs: Vec<Job>,
    /// The baselines are evaluated at every job's scenario.
    pub(super) baselines: bool,
    /// How its results are shown.
    pub(super) show: Show,
}

/// How an experiment's results are shown.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Show {
    /// A table and a figure of `metric` over the sweep.
    Sweep(Metric),
    /// Learning curves (E5).
    Curves,
    /// Learning curves and the table of every arm (E4).
    Ablation,
    /// The table of every cell and a figure of each cell's completion time against the replay
    /// size, a line per γ and per width (E7).
    Grid,
    /// The trajectory of the one run, 2D and 3D (E8).
    Trajectory,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Metric {
    Time,
    Energy,
    Los,
}

impl Metric {
    pub(super) fn name(self) -> &'static str {
        match self {
            Self::Time => "completion time [s]",
            Self::Energy => "flight energy [kJ]",
            Self::Los => "LoS service ratio",
        }
    }

    pub(super) fn of(self, r: &EvalReport) -> (f64, f64) {
        match self {
            Self::Time => (r.completion_time.mean, r.completion_time.std),
            Self::Energy => (r.energy.mean / 1e3, r.energy.std / 1e3),
            Self::Los => (r.los_ratio.mean, r.los_ratio.std),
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

fn k_sweep(p: Preset) -> Vec<Job> {
    let base = preset_config(p);
    ks(p)
        .into_iter()
        .map(|k| Job::new(format!("k{k}"), f64::from(k), Arm::Td3, with_k(&base, k)))
        .collect()
}

/// Experiment `id`'s plan with every job run at trainer seeds 0..`seeds`: seed 0 is the job as
/// [`plan`] has it (so the shipped models are restored, not retrained), seed s > 0 the same run
/// with `seed = s`, named `<job>-s<s>`. The jobs are listed seed by seed (every seed-0 job first,
/// in [`plan`]'s order, then every seed-1 job, ...), so a job's `--job` index does not change with
/// `--seeds`.
pub(super) fn seeded_plan(id: Experiment, p: Preset, seeds: u32) -> anyhow::Result<Plan> {
    if seeds == 0 {
        bail!("--seeds must be at least 1 (seed 0 is the job as shipped)");
    }
    let mut plan = plan(id, p);
    let base = std::mem::take(&mut plan.jobs);
    for s in 0..u64::from(seeds) {
        let kept = base
            .iter()
            .filter(|j| j.seeds.is_none_or(|m| s < u64::from(m)));
        plan.jobs.extend(kept.map(|j| {
            let mut job = j.clone();
            if s > 0 {
                job.seed = s;
                job.cfg.seed = s;
                job.name = format!("{}-s{s}", j.name);
            }
            job
        }));
    }
    Ok(plan)
}

/// What experiment `id` trains at `p`, and how its results are shown.
fn plan(id: Experiment, p: Preset) -> Plan {
    let base = preset_config(p);
    let sweep = |title: &str, show| Plan {
        title: title.into(),
        x_name: "K",
        jobs: k_sweep(p),
        baselines: show != Show::Curves,
        show,
    };
    match id {
        Experiment::E1 => {
            let hs: Vec<f64> = match p {
                Preset::Quick => vec![70.0, 95.0],
                Preset::Paper => vec![50.0, 65.0, 80.0, 95.0, 110.0, 125.0, 140.0],
            };
            let k = if p == Preset::Quick { 5 } else { 25 };
            let default_h = TrainConfig::default().scenario.altitude;
            Plan {
                title: "E1: completion time vs altitude H".into(),
                x_name: "H [m]",
                jobs: hs
                    .into_iter()
                    .map(|h| {
                        let mut c = with_k(&base, k);
                        c.scenario.altitude = h;
                        Job::new(
                            // At the default altitude it is the K sweep's run.
                            if h == default_h {
                                format!("k{k}")
                            } else {
                                format!("k{k}-h{h}")
                            },
                            h,
                            Arm::Td3,
                            c,
                        )
                    })
                    .collect(),
                // The planners at each altitude say whether the channel favours one.
                baselines: true,
                show: Show::Sweep(Metric::Time),
            }
        }
        Experiment::E2 => sweep("E2: completion time vs K", Show::Sweep(Metric::Time)),
        Experiment::E3 => sweep("E3: flight energy vs K", Show::Sweep(Metric::Energy)),
        Experiment::E5 => sweep(
            "E5: accumulated reward vs episode for several K",
            Show::Curves,
        ),
        Experiment::E6 => sweep("E6: LoS service ratio vs K", Show::Sweep(Metric::Los)),
        Experiment::E6Nlos => {
            let ks: Vec<u32> = match p {
                Preset::Quick => vec![4, 6],
                Preset::Paper => vec![10, 25, 40],
            };
            Plan {
                title: format!(
                    "E6 with NLoS links that close (η_NLoS = {E6_NLOS_ETA_DB} dB): LoS service ratio vs K"
                ),
                x_name: "K",
                jobs: ks
                    .into_iter()
                    .map(|k| {
                        let mut c = with_k(&base, k);
                        c.scenario.eta_nlos = E6_NLOS_ETA_DB;
                        Job::new(
                            format!("k{k}-nlos{E6_NLOS_ETA_DB}"),
                            f64::from(k),
                            Arm::Td3,
                            c,
                        )
                    })
                    .collect(),
                baselines: true,
                show: Show::Sweep(Metric::Los),
            }
        }
        Experiment::E4 => {
            // The same fixed budget for every arm, no early stop, so that the curves compare.
            let k = if p == Preset::Quick { 5 } else { 40 };
            let mut base = with_k(&base, k);
            if p == Preset::Paper {
                base.episodes = 3000;
            }
            base.convergence.enabled = false;
            let arm = |name: &str, off: fn(&mut crate::config::Tricks)| {
                let mut c = base.clone();
                off(&mut c.tricks);
                (name.to_owned(), c)
            };
            let arms = vec![
                arm("all-tricks", |_| {}),
                arm("no-information-enhancement", |t| {
                    t.information_enhancement = false
                }),
                arm("no-reward-shaping", |t| t.reward_shaping = false),
                arm("no-dimension-spread", |t| t.dimension_spread = false),
                arm("no-done-or-terminated", |t| t.done_or_terminated = false),
            ];
            Plan {
                title: format!("E4: ablation of the tricks at K = {k}"),
                x_name: "arm",
                jobs: arms
                    .into_iter()
                    .enumerate()
                    .map(|(i, (name, cfg))| {
                        Job::new(format!("k{k}-{name}"), i as f64, Arm::Named(name), cfg)
                    })
                    .collect(),
                baselines: false,
                show: Show::Ablation,
            }
        }
        Experiment::E7 => {
            let k = if p == Preset::Quick { 5 } else { 25 };
            let mut base = with_k(&base, k);
            if p == Preset::Paper {
                base.episodes = 3000;
            }
            let (gammas, buffers, hidden): (Vec<f64>, Vec<usize>, Vec<i64>) = match p {
                Preset::Quick => (vec![0.8, 0.99], vec![5_000], vec![32]),
                Preset::Paper => (
                    vec![0.8, 0.9, 0.99],
                    vec![50_000, 100_000, 150_000],
                    vec![200, 400, 600],
                ),
            };
            let mut cells: Vec<(GridCell, TrainConfig)> = Vec::new();
            for &b in &buffers {
                for &g in &gammas {
                    let mut c = base.clone();
                    c.td3.gamma = g;
                    c.td3.replay_capacity = b;
                    cells.push((
                        GridCell {
                            varied: Varied::Gamma(g),
                            buffer: b,
                        },
                        c,
                    ));
                }
                for &h in &hidden {
                    let mut c = base.clone();
                    c.td3.hidden = h.into();
                    c.td3.replay_capacity = b;
                    cells.push((
                        GridCell {
                            varied: Varied::Hidden(h),
                            buffer: b,
                        },
                        c,
                    ));
                }
            }
            // A cell equal to an earlier one (the default γ and the default width) shares its run.
            let mut jobs: Vec<Job> = Vec::new();
            for (i, (cell, cfg)) in cells.into_iter().enumerate() {
                let name = jobs
                    .iter()
                    .find(|j| j.cfg == cfg)
                    .map(|j| j.name.clone())
                    .unwrap_or_else(|| format!("k{k}-grid-{}", cell.slug()));
                jobs.push(Job::new(name, i as f64, Arm::Cell(cell), cfg));
            }
            Plan {
                title: format!("E7: hyper-parameter grids at K = {k}"),
                x_name: "cell",
                jobs,
                baselines: false,
                show: Show::Grid,
            }
        }
        Experiment::E8 => {
            let k = if p == Preset::Quick { 8 } else { 40 };
            Plan {
                title: format!("E8: trajectory of TD3 at K = {k}"),
                x_name: "K",
                jobs: vec![Job::new(
                    format!("k{k}"),
                    f64::from(k),
                    Arm::Td3,
                    with_k(&base, k),
                )],
                baselines: false,
                show: Show::Trajectory,
            }
        }
        Experiment::E9 => {
            // Beyond the paper (MODEL §8): the fleet size. M = 1 is the K sweep's run.
            let k = if p == Preset::Quick { 5 } else { 40 };
            let ms: Vec<u32> = match p {
                Preset::Quick => vec![1, 2],
                Preset::Paper => vec![1, 2, 3],
            };
            let fleet = |m: u32| {
                let mut c = with_k(&base, k);
                c.scenario.num_uavs = m;
                c
            };
            // The paper's joint-action learner at every M, then the shared fleet learner (MODEL
            // §8) at every M > 1.
            let joint = ms.iter().map(|&m| {
                let name = if m == 1 {
                    format!("k{k}")
                } else {
                    format!("k{k}-m{m}")
                };
                Job::new(name, f64::from(m), Arm::Td3, fleet(m))
            });
            let shared = ms.iter().filter(|&&m| m > 1).map(|&m| {
                let mut c = fleet(m);
                c.td3.fleet = uavdc_learner::FleetLearner::Shared;
                Job::new(
                    format!("k{k}-m{m}-shared"),
                    f64::from(m),
                    Arm::Named("td3-shared".into()),
                    c,
                )
            });
            Plan {
                title: format!("E9: completion time vs fleet size M at K = {k}"),
                x_name: "M",
                jobs: joint.chain(shared).collect(),
                // The fleet baselines share the nodes out between the UAVs (MODEL §6).
                baselines: true,
                show: Show::Sweep(Metric::Time),
            }
        }
        Experiment::E10 => {
            // Beyond the paper (MODEL §8): the fixed altitude against altitude control, which
            // starts at the same altitude. The fixed arm is the K sweep's run.
            let k = if p == Preset::Quick { 5 } else { 25 };
            let fixed = with_k(&base, k);
            let mut control = fixed.clone();
            control.scenario.altitude_control = true;
            Plan {
                title: format!("E10: fixed altitude against altitude control at K = {k}"),
                x_name: "arm",
                jobs: vec![
                    Job::new(
                        format!("k{k}"),
                        0.0,
                        Arm::Named("fixed-altitude".into()),
                        fixed,
                    ),
                    Job::new(
                        format!("k{k}-altitude-control"),
                        1.0,
                        Arm::Named("altitude-control".into()),
                        control,
                    ),
                ],
                // Every baseline at both arms, and the altitude Oracle with altitude control.
                baselines: true,
                show: Show::Ablation,
            }
        }
        Experiment::E11 => e11(&base, p),
    }
}

/// How an addition changes a config at a preset.
type Addition = fn(&mut TrainConfig, Preset);

/// The learner's additions of MODEL §9 (beyond the paper), each a change of the paper's config.
const ADDITIONS: [(&str, Addition); 5] = [
    ("demos", |c, p| {
        // The Oracle's missions, half of every minibatch (RLPD).
        c.teacher.planner = "oracle".into();
        c.teacher.demos = if p == Preset::Quick { 5 } else { 100 };
    }),
    ("dagger", |c, p| {
        // The Oracle labels the learner's states; the actor clones them (weight 100: the
        // cloning term leads), after a clone of the demonstrations when there are some.
        c.teacher.planner = "oracle".into();
        c.teacher.label = true;
        c.td3.bc_weight = 100.0;
        if c.teacher.demos > 0 {
            c.teacher.pretrain_steps = if p == Preset::Quick { 50 } else { 5000 };
        }
    }),
    ("n-step", |c, _| {
        c.td3.backend = crate::config::BackendKind::Reference;
        c.td3.n_step = 3;
    }),
    ("layer-norm", |c, _| {
        c.td3.backend = crate::config::BackendKind::Reference;
        c.td3.critic_layer_norm = true;
    }),
    ("selection", |c, p| {
        c.selection.every = if p == Preset::Quick { 10 } else { 50 };
    }),
];

/// E11: at K = 25 (quick: 5), the paper's TD3-TDCTM (the K sweep's run) and all additions
/// together at every trainer seed, each addition alone and all but each at three at most; one
/// budget for all (the preset's, with its convergence rule).
fn e11(base: &TrainConfig, p: Preset) -> Plan {
    let k = if p == Preset::Quick { 5 } else { 25 };
    let paper = with_k(base, k);
    let with = |names: &[&str]| {
        let mut c = paper.clone();
        // In ADDITIONS' order: the demonstrations before the labels that clone them first.
        for (name, add) in ADDITIONS {
            if names.contains(&name) {
                add(&mut c, p);
            }
        }
        c
    };
    let all: Vec<&str> = ADDITIONS.iter().map(|a| a.0).collect();
    let mut arms: Vec<(String, String, TrainConfig, Option<u32>)> = vec![
        ("td3".into(), format!("k{k}"), paper.clone(), None),
        ("all".into(), format!("k{k}-all"), with(&all), None),
    ];
    for name in &all {
        arms.push((
            (*name).to_owned(),
            format!("k{k}-{name}"),
            with(&[name]),
            Some(3),
        ));
    }
    for name in &all {
        let rest: Vec<&str> = all.iter().copied().filter(|n| n != name).collect();
        arms.push((
            format!("all-but-{name}"),
            format!("k{k}-all-but-{name}"),
            with(&rest),
            Some(3),
        ));
    }
    Plan {
        title: format!("E11: the learner's additions at K = {k}"),
        x_name: "arm",
        jobs: arms
            .into_iter()
            .enumerate()
            .map(|(i, (label, name, cfg, seeds))| {
                let arm = if label == "td3" {
                    Arm::Td3
                } else {
                    Arm::Named(label)
                };
                Job {
                    seeds,
                    ..Job::new(name, i as f64, arm, cfg)
                }
            })
            .collect(),
        baselines: false,
        show: Show::Ablation,
    }
}

/// The distinct runs of a plan, in order (a grid's repeated cell is one job).
pub(super) fn distinct(jobs: &[Job]) -> Vec<&Job> {
    let mut out: Vec<&Job> = Vec::new();
    for j in jobs {
        if !out.iter().any(|o| o.name == j.name) {
            out.push(j);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    /// Every id parses back to its experiment, in any case; an unknown one is refused naming
    /// them all.
    #[test]
    fn experiment_ids_parse_in_any_case_and_an_unknown_one_names_the_rest() {
        for e in Experiment::ALL {
            assert_eq!(e.id().parse::<Experiment>().unwrap(), e);
            assert_eq!(e.id().to_uppercase().parse::<Experiment>().unwrap(), e);
            assert_eq!(e.to_string(), e.id());
        }
        let err = "e12".parse::<Experiment>().unwrap_err().to_string();
        assert!(
            err.contains("unknown experiment \"e12\"") && err.contains("e6-nlos, e7"),
            "{err}"
        );
    }

    /// E7's cells are typed, and their job names are the shipped models' folder names: a cell
    /// equal to another shares its run (the default γ is the default width), and every other
    /// cell is named for its hyper-parameter and replay size.
    #[test]
    fn grid_cells_name_their_jobs_as_the_shipped_models() {
        let plan = plan(Experiment::E7, Preset::Paper);
        let names: Vec<&str> = plan.jobs.iter().map(|j| j.name.as_str()).collect();
        for shipped in [
            "k25-grid-gamma0.8-buffer100000",
            "k25-grid-gamma0.99-buffer150000",
            "k25-grid-hidden200-buffer50000",
        ] {
            assert!(names.contains(&shipped), "{names:?}");
        }
        assert_eq!(plan.jobs.len(), 18);
        assert_eq!(distinct(&plan.jobs).len(), 15);
        let cell = |j: &Job| match &j.arm {
            Arm::Cell(c) => *c,
            other => panic!("{other:?}"),
        };
        let first = cell(&plan.jobs[0]);
        assert_eq!(first.label(), "gamma=0.8 buffer=50000");
        assert_eq!(first.line(), "gamma=0.8");
        assert_eq!(plan.jobs[0].cfg.td3.gamma, 0.8);
        assert_eq!(plan.jobs[0].cfg.td3.replay_capacity, 50_000);
        // γ = 0.99 and width 400 are the defaults: one run, under the first cell's name.
        let shared: Vec<&Job> = plan
            .jobs
            .iter()
            .filter(|j| j.name == "k25-grid-gamma0.99-buffer50000")
            .collect();
        assert_eq!(
            shared.iter().map(|j| cell(j).label()).collect::<Vec<_>>(),
            ["gamma=0.99 buffer=50000", "hidden=400 buffer=50000"]
        );
    }

    /// E11: the paper's arm (the K sweep's run, so the shipped seeds are restored) and all
    /// additions at every seed, each addition alone and all but each at three; every arm's
    /// config is valid and differs from the paper's in its additions only.
    #[test]
    fn e11_runs_the_paper_and_all_additions_at_five_seeds_and_the_rest_at_three() {
        let plan = seeded_plan(Experiment::E11, Preset::Paper, 5).unwrap();
        assert_eq!(plan.jobs.len(), 2 * 5 + 10 * 3);
        let names: Vec<&str> = plan.jobs.iter().map(|j| j.name.as_str()).collect();
        for n in [
            "k25",
            "k25-s4",
            "k25-all-s4",
            "k25-demos-s2",
            "k25-all-but-n-step-s2",
        ] {
            assert!(names.contains(&n), "{n}: {names:?}");
        }
        assert!(!names.contains(&"k25-demos-s3"), "{names:?}");
        let sweep = seeded_plan(Experiment::E2, Preset::Paper, 1).unwrap();
        let k25 = sweep.jobs.iter().find(|j| j.name == "k25").unwrap();
        assert_eq!(plan.jobs[0].cfg, k25.cfg);
        for j in &plan.jobs {
            j.cfg
                .validate()
                .unwrap_or_else(|e| panic!("{}: {e}", j.name));
        }
        let all = &plan.jobs[1].cfg;
        assert_eq!(
            (
                all.teacher.demos,
                all.teacher.label,
                all.teacher.pretrain_steps,
                all.td3.n_step,
                all.td3.critic_layer_norm,
                all.selection.every
            ),
            (100, true, 5000, 3, true, 50)
        );
        let alone = |n: &str| &plan.jobs.iter().find(|j| j.name == n).unwrap().cfg;
        assert_eq!(
            alone("k25-demos").td3.backend,
            crate::config::BackendKind::Fused
        );
        assert_eq!(alone("k25-dagger").teacher.pretrain_steps, 0);
        // The cloning term runs on the fused backend; n-step returns need the reference.
        assert_eq!(
            alone("k25-dagger").td3.backend,
            crate::config::BackendKind::Fused
        );
        assert_eq!(
            alone("k25-all").td3.backend,
            crate::config::BackendKind::Reference
        );
        assert!(!alone("k25-all-but-layer-norm").td3.critic_layer_norm);
    }
}
