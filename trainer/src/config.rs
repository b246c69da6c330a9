//! The training configuration: every MODEL §5 hyper-parameter, the scenario, the four trick
//! switches, seeds and the run directory; TOML, validated as a whole before anything runs.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};
use uavdc_learner::nets::Shape;
use uavdc_learner::td3::ActionMap;
use uavdc_sim::ScenarioConfig;

pub use uavdc_learner::config::{BackendKind, Hidden, Precision, Td3Config, Tricks};

/// Evaluation protocol.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EvalConfig {
    /// Episodes (the paper's protocol: 25).
    pub episodes: u32,
    /// Seed of the first evaluation episode; episode i uses `seed + i`.
    pub seed: u64,
}

impl Default for EvalConfig {
    fn default() -> Self {
        Self {
            episodes: 25,
            seed: 1_000_000,
        }
    }
}

/// When a run stops before its `episodes` budget: once it has converged. Off by default (the
/// paper trains a fixed number of episodes).
///
/// With `window = w`, after episode `e ≥ 2w` the run has converged when the completion rate over
/// episodes `e−w+1 … e` is at least `completion`, and the mean completion time of the completed
/// episodes among them is not more than `improvement` (a fraction) below the mean over the `w`
/// episodes before them. The rule is checked after every episode.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ConvergenceConfig {
    /// Stop once converged (false: train every episode of the budget).
    pub enabled: bool,
    /// Episodes per window.
    pub window: u64,
    /// Least completion rate over the last window.
    pub completion: f64,
    /// Largest relative improvement of the mean completion time that still counts as converged.
    pub improvement: f64,
}

impl Default for ConvergenceConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            window: 200,
            completion: 0.95,
            improvement: 0.01,
        }
    }
}

/// A planner as teacher (beyond the paper; every field off by default, and then the run is the
/// paper's algorithm, bit for bit). The teacher only trains: the policy acts alone, from its
/// observation, as without it.
///
/// - `demos`: missions the teacher flies before training (episode seeds `demo_seed ..`), kept in
///   a replay buffer of their own; once there, every minibatch draws `demo_fraction` of its rows
///   from them and the rest from the learner's own transitions (RLPD's symmetric sampling: Ball et
///   al., ICML 2023).
/// - `label`: the teacher labels every state the learner visits with its own action from there
///   (DAgger: Ross et al., AISTATS 2011), flying along each of the learner's episodes; with
///   `td3.bc_weight` > 0 the actor is pulled towards the labels (and towards the demonstrations'
///   actions) by a behaviour-cloning term, whose weight falls linearly to 0
///   over `bc_decay_episodes` episodes (0: it stays).
/// - `pretrain_steps`: before the first environment step, that many steps of the actor alone
///   towards the demonstrations' actions (a clone to start from; the critics learn online).
/// - `dagger_rounds`: after that, rounds of DAgger proper (Ross et al., AISTATS 2011): the actor
///   flies `dagger_episodes` missions (the seeds after the demonstrations'), the teacher labels
///   every state it visits, the transitions join the demonstrations, and the actor alone takes
///   `dagger_steps` cloning steps on them all; then training goes on online.
/// - `fresh_labels`: the learner's states are labelled by plans made afresh from each of them
///   (a function of the state alone) rather than by the teacher flying along.
/// - `label_margin`: labels pulled that far inside `[-1, 1]` (the teacher flies at `v_max`, a
///   label the actor's `tanh` reaches only by saturating).
/// - `dagger_select`: each DAgger round's actor flies the validation missions; online training
///   starts from the best of them.
/// - `demo_noise`: the teacher flies its demonstrations with that much Gaussian noise on its
///   actions (in the actor's `[-1, 1]^A`, as exploration adds it), and each state is labelled
///   with the teacher's clean action from there, so the demonstrations show how to recover from
///   the drift a clone makes (DART: Laskey et al., CoRL 2017).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TeacherConfig {
    /// The planner (one of the baselines, e.g. `oracle`; its parameters are `[baselines]`');
    /// empty: no teacher.
    pub planner: String,
    /// Missions the teacher flies before training, as demonstrations.
    pub demos: u32,
    /// Episode seed of the first demonstration (disjoint from the named mission sets).
    pub demo_seed: u64,
    /// The share of each minibatch drawn from the demonstrations.
    pub demo_fraction: f64,
    /// Label the learner's own states with the teacher's actions (for `td3.bc_weight`).
    pub label: bool,
    /// The labels of the learner's states (online and in DAgger rounds) are planned afresh from
    /// each state, so that they are a function of the state alone, instead of by a teacher that
    /// flies along the episode and keeps its plan while it holds.
    pub fresh_labels: bool,
    /// Every label (and a demonstration's label) is pulled this far inside `[-1, 1]`, so that the
    /// actor's `tanh` can reach it without saturating (0: labels as the teacher's actions map).
    pub label_margin: f64,
    /// Episodes over which the behaviour-cloning weight falls linearly to 0 (0: constant).
    pub bc_decay_episodes: u64,
    /// Steps of the actor alone towards the demonstrations' actions before the first
    /// environment step (behaviour cloning without the critic, with `td3.bc_weight` > 0): a
    /// clone of the teacher to start from.
    pub pretrain_steps: u64,
    /// Rounds of DAgger before the first environment step (after `pretrain_steps`): the actor
    /// flies, the teacher labels, the actor clones everything labelled so far.
    pub dagger_rounds: u32,
    /// Missions the actor flies per DAgger round.
    pub dagger_episodes: u32,
    /// Cloning steps of the actor alone per DAgger round.
    pub dagger_steps: u64,
    /// Each DAgger round draws the actor afresh (its optimiser cleared) before it clones
    /// everything labelled so far, instead of going on from the last round's weights.
    pub dagger_reset: bool,
    /// Model selection among the DAgger rounds' actors (with `[selection]`): each round's actor
    /// flies the validation missions after its cloning, the best is kept (as any selected
    /// policy, `best-policy.safetensors`), and online training starts from it rather than from
    /// the last round's. Left out of a written config while off.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub dagger_select: bool,
    /// The standard deviation of the Gaussian noise on the teacher's actions while it flies its
    /// demonstrations (in the actor's space, clipped to `[-1, 1]`); each transition keeps the
    /// action flown and, as its label, the teacher's clean action. 0: the teacher flies as it
    /// plans. Left out of a written config while 0.
    #[serde(skip_serializing_if = "is_zero")]
    pub demo_noise: f64,
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

impl Default for TeacherConfig {
    fn default() -> Self {
        Self {
            planner: String::new(),
            demos: 0,
            demo_seed: 5_000_000,
            demo_fraction: 0.5,
            label: false,
            fresh_labels: false,
            label_margin: 0.0,
            bc_decay_episodes: 0,
            pretrain_steps: 0,
            dagger_rounds: 0,
            dagger_episodes: 20,
            dagger_steps: 2000,
            dagger_reset: false,
            dagger_select: false,
            demo_noise: 0.0,
        }
    }
}

impl TeacherConfig {
    /// Whether the run has a teacher at all.
    pub fn is_on(&self) -> bool {
        !self.planner.is_empty()
    }

    fn is_off(&self) -> bool {
        *self == Self::default()
    }

    /// The episode seeds the teacher's phase before training flies, from `demo_seed`: the
    /// demonstrations', then every DAgger round's.
    pub fn seeds_flown(&self) -> u64 {
        u64::from(self.demos) + u64::from(self.dagger_rounds) * u64::from(self.dagger_episodes)
    }

    /// The first episode seed of DAgger round `round` (from 0).
    pub fn dagger_seed(&self, round: u32) -> u64 {
        self.demo_seed + u64::from(self.demos) + u64::from(round) * u64::from(self.dagger_episodes)
    }

    /// The behaviour-cloning weight for the updates after `episodes` episodes, from the
    /// configured `w0`.
    pub fn bc_weight(&self, w0: f64, episodes: u64) -> f64 {
        if self.bc_decay_episodes == 0 {
            w0
        } else {
            w0 * (1.0 - episodes as f64 / self.bc_decay_episodes as f64).max(0.0)
        }
    }
}

/// Model selection on the validation missions (beyond the paper; off by default): every
/// `every` episodes the run's deterministic policy flies the validation set (MODEL §6), and the
/// best so far (fewest missed missions, then the lowest mean completion time, a missed mission
/// at its step cap) is kept as the run's policy; with `patience` > 0 the run stops after that
/// many evaluations without a better one (instead of the training-episode convergence rule).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SelectionConfig {
    /// Episodes between evaluations (0: no selection).
    pub every: u64,
    /// Evaluations without improvement before the run stops (0: never).
    pub patience: u32,
}

impl SelectionConfig {
    /// Whether selection is on.
    pub fn is_on(&self) -> bool {
        self.every > 0
    }

    fn is_off(&self) -> bool {
        *self == Self::default()
    }
}

/// Everything one training run needs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// Where the config, checkpoints and metrics go.
    pub run_dir: PathBuf,
    /// Episodes to train, M.
    pub episodes: u64,
    /// Environments stepped in parallel (one update per environment step either way).
    pub lanes: u32,
    /// Seed of initialisation, exploration noise and replay sampling.
    pub seed: u64,
    /// Seed of lane 0's first episode; lane i starts with `episode_seed + i`.
    pub episode_seed: u64,
    /// Checkpoint every this many episodes (0: only at the end and on a signal).
    pub checkpoint_every: u64,
    /// libtorch intra-op threads (0: all cores).
    pub threads: i32,
    /// Environment servers; empty: an embedded server on 127.0.0.1:0.
    pub envs: Vec<String>,
    /// Write TensorBoard event files into the run directory (`--no-tensorboard`: off).
    pub tensorboard: bool,
    /// The scenario (MODEL §1–4).
    pub scenario: ScenarioConfig,
    /// TD3 hyper-parameters.
    pub td3: Td3Config,
    /// Trick switches.
    pub tricks: Tricks,
    /// Evaluation protocol.
    pub eval: EvalConfig,
    /// The early stop once converged (off: the fixed budget).
    pub convergence: ConvergenceConfig,
    /// Parameters of the baselines (Scan, ACO, RRT, Oracle).
    pub baselines: crate::baselines::BaselineConfig,
    /// A planner as teacher (off by default; left out of a written config while off).
    #[serde(skip_serializing_if = "TeacherConfig::is_off")]
    pub teacher: TeacherConfig,
    /// Model selection on the validation missions (off by default; left out while off).
    #[serde(skip_serializing_if = "SelectionConfig::is_off")]
    pub selection: SelectionConfig,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            run_dir: PathBuf::from("runs/default"),
            episodes: 8000,
            lanes: 1,
            seed: 0,
            episode_seed: 1,
            checkpoint_every: 100,
            threads: 0,
            envs: Vec::new(),
            tensorboard: true,
            scenario: ScenarioConfig::default(),
            td3: Td3Config::default(),
            tricks: Tricks::default(),
            eval: EvalConfig::default(),
            convergence: ConvergenceConfig::default(),
            baselines: crate::baselines::BaselineConfig::default(),
            teacher: TeacherConfig::default(),
            selection: SelectionConfig::default(),
        }
    }
}

impl TrainConfig {
    /// The config with what only says how a run executes, not what it trains, cleared: where it
    /// is written, which servers and how many threads run it, whether its update flushes
    /// subnormals, how often it checkpoints, TensorBoard files and the baselines' parameters.
    /// The thread count and the flushing change the order and the rounding of floating-point
    /// sums, not the experiment. Two runs whose configs agree here train the same thing (what an
    /// experiment's job and a resumed run compare).
    pub fn execution_cleared(&self) -> Self {
        Self {
            run_dir: PathBuf::new(),
            envs: Vec::new(),
            threads: 0,
            checkpoint_every: 0,
            baselines: Default::default(),
            tensorboard: true,
            td3: uavdc_learner::Td3Config {
                flush_denormals: true,
                ..self.td3.clone()
            },
            ..self.clone()
        }
    }

    /// Reads a TOML config.
    pub fn from_path(path: &std::path::Path) -> anyhow::Result<Self> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
    }

    /// What the observations and actions hold: K nodes, the fleet, altitude control.
    pub fn shape(&self) -> Shape {
        Shape {
            k: self.scenario.k() as usize,
            uavs: self.scenario.num_uavs as usize,
            altitude: self.scenario.altitude_control,
        }
    }

    /// Whether one actor is shared by a fleet of more than one UAV (`td3.fleet = "shared"`;
    /// with one UAV the shared learner is the paper's).
    pub fn shared_fleet(&self) -> bool {
        self.td3.fleet == uavdc_learner::FleetLearner::Shared && self.scenario.num_uavs > 1
    }

    /// How the actor's outputs become the scenario's actions (MODEL §5, §8).
    pub fn action_map(&self) -> ActionMap {
        let s = &self.scenario;
        ActionMap {
            v_max: s.max_speed as f32,
            uavs: s.num_uavs as usize,
            altitude: s
                .altitude_control
                .then(|| (s.altitude_min() as f32, s.altitude_max as f32)),
        }
    }

    /// The scenario the servers run: the configured one with reward shaping set by trick 2.
    pub fn env_scenario(&self) -> ScenarioConfig {
        ScenarioConfig {
            reward_shaping: self.tricks.reward_shaping,
            ..self.scenario.clone()
        }
    }

    /// Checks every field; all problems are reported together, each naming its field.
    pub fn validate(&self) -> Result<(), String> {
        let mut errs: Vec<String> = Vec::new();
        let mut need = |ok: bool, field: &str, what: &str| {
            if !ok {
                errs.push(format!("{field}: {what}"));
            }
        };
        let t = &self.td3;
        need(self.episodes >= 1, "episodes", "must be >= 1");
        need(
            (1..=4096).contains(&self.lanes),
            "lanes",
            "must be in 1..=4096",
        );
        need(self.threads >= 0, "threads", "must be >= 0");
        // The named mission sets are never flown in training (MODEL §6).
        if let Err(why) =
            crate::missions::check_training_seeds(self.episode_seed, self.lanes, self.episodes)
        {
            need(false, "episode_seed", &why);
        }
        need(
            !self.run_dir.as_os_str().is_empty(),
            "run_dir",
            "must not be empty",
        );
        for (i, e) in self.envs.iter().enumerate() {
            if uavdc_client::DnsTarget::is_dns(e) {
                if let Err(why) = uavdc_client::DnsTarget::parse(e) {
                    need(false, &format!("envs[{i}]"), &why.to_string());
                }
                continue;
            }
            need(
                e.starts_with("http://") || e.starts_with("https://"),
                &format!("envs[{i}]"),
                &format!("{e:?} must be an http:// or https:// URL, or a dns:///NAME:PORT target"),
            );
        }
        if let Some(problem) = t.hidden.problem() {
            need(false, "td3.hidden", &problem);
        }
        for (f, v) in [("td3.actor_lr", t.actor_lr), ("td3.critic_lr", t.critic_lr)] {
            need(v.is_finite() && v > 0.0, f, "must be a finite number > 0");
        }
        need(t.batch_size >= 1, "td3.batch_size", "must be >= 1");
        need(
            t.replay_capacity >= t.batch_size,
            "td3.replay_capacity",
            "must be >= td3.batch_size",
        );
        need(
            t.replay_capacity <= 50_000_000,
            "td3.replay_capacity",
            "must be <= 50000000",
        );
        need(
            (0.0..=1.0).contains(&t.gamma),
            "td3.gamma",
            "must be in [0, 1]",
        );
        need(t.tau > 0.0 && t.tau <= 1.0, "td3.tau", "must be in (0, 1]");
        need(
            t.sigma_start.is_finite() && t.sigma_start >= 0.0,
            "td3.sigma_start",
            "must be >= 0",
        );
        need(
            t.sigma_decay > 0.0 && t.sigma_decay <= 1.0,
            "td3.sigma_decay",
            "must be in (0, 1]",
        );
        need(
            t.target_noise.is_finite() && t.target_noise >= 0.0,
            "td3.target_noise",
            "must be >= 0",
        );
        need(
            t.target_noise_clip.is_finite() && t.target_noise_clip >= 0.0,
            "td3.target_noise_clip",
            "must be >= 0",
        );
        need(t.policy_delay >= 1, "td3.policy_delay", "must be >= 1");
        if let Err(e) = t.precision.check_supported() {
            need(false, "td3.precision", &e);
        }
        need(
            t.backend == BackendKind::Fused || t.precision == Precision::F32,
            "td3.precision",
            "the reference backend (td3.backend = \"reference\") computes in f32 only",
        );
        need(self.eval.episodes >= 1, "eval.episodes", "must be >= 1");
        need(
            self.selection.patience == 0 || self.selection.every > 0,
            "selection.patience",
            "stops on the validation evaluations: needs selection.every > 0",
        );
        let tc = &self.teacher;
        if tc.is_on() {
            if let Err(e) = uavdc_planners::check_name(&tc.planner) {
                need(false, "teacher.planner", &e.to_string());
            }
        } else {
            need(
                tc.demos == 0 && !tc.label && tc.dagger_rounds == 0,
                "teacher.planner",
                "teacher.demos, teacher.label and teacher.dagger_rounds need a planner (e.g. \"oracle\")",
            );
        }
        need(
            (0.0..1.0).contains(&tc.demo_fraction),
            "teacher.demo_fraction",
            "must be in [0, 1): the learner's own transitions fill the rest of each minibatch",
        );
        need(tc.demos <= 100_000, "teacher.demos", "must be <= 100000");
        if let Some(set) = crate::missions::SETS.iter().find(|s| {
            tc.demo_seed < s.first_seed + u64::from(s.count)
                && s.first_seed < tc.demo_seed.saturating_add(tc.seeds_flown())
        }) {
            need(
                tc.seeds_flown() == 0,
                "teacher.demo_seed",
                &format!(
                    "the demonstrations' and DAgger rounds' seeds {}..{} meet the {} missions ({}..{}): choose another",
                    tc.demo_seed,
                    tc.demo_seed.saturating_add(tc.seeds_flown()),
                    set.name,
                    set.first_seed,
                    set.first_seed + u64::from(set.count)
                ),
            );
        }
        need(
            t.bc_weight == 0.0 || tc.label || tc.demos > 0,
            "td3.bc_weight",
            "clones a teacher's actions: needs teacher.label or teacher.demos",
        );
        need(
            tc.pretrain_steps == 0 || (tc.demos > 0 && t.bc_weight > 0.0),
            "teacher.pretrain_steps",
            "clones the demonstrations: needs teacher.demos and td3.bc_weight > 0",
        );
        need(
            tc.pretrain_steps <= 10_000_000,
            "teacher.pretrain_steps",
            "must be <= 10000000",
        );
        need(
            tc.dagger_rounds == 0 || t.bc_weight > 0.0,
            "teacher.dagger_rounds",
            "clones the teacher's labels: set td3.bc_weight > 0 (teacher.bc_decay_episodes fades it online)",
        );
        need(
            !tc.fresh_labels || tc.label || tc.dagger_rounds > 0,
            "teacher.fresh_labels",
            "is how the learner's states are labelled: needs teacher.label or teacher.dagger_rounds",
        );
        need(
            (0.0..0.5).contains(&tc.label_margin),
            "teacher.label_margin",
            "must be in [0, 0.5)",
        );
        need(
            !tc.dagger_select || (tc.dagger_rounds > 0 && self.selection.is_on()),
            "teacher.dagger_select",
            "selects among the DAgger rounds' actors on the validation missions: needs teacher.dagger_rounds > 0 and [selection] every > 0",
        );
        need(
            (0.0..=2.0).contains(&tc.demo_noise),
            "teacher.demo_noise",
            "must be in [0, 2] (a standard deviation in the actor's [-1, 1] space)",
        );
        need(
            tc.demo_noise == 0.0 || tc.demos > 0,
            "teacher.demo_noise",
            "perturbs the demonstrations' flights: needs teacher.demos > 0",
        );
        need(
            !tc.dagger_reset || tc.dagger_rounds > 0,
            "teacher.dagger_reset",
            "resets the actor in DAgger rounds: needs teacher.dagger_rounds > 0",
        );
        need(
            tc.dagger_rounds <= 1000,
            "teacher.dagger_rounds",
            "must be <= 1000",
        );
        need(
            (1..=10_000).contains(&tc.dagger_episodes),
            "teacher.dagger_episodes",
            "must be in 1..=10000",
        );
        need(
            (1..=10_000_000).contains(&tc.dagger_steps),
            "teacher.dagger_steps",
            "must be in 1..=10000000",
        );
        need(
            !tc.label || t.bc_weight > 0.0,
            "teacher.label",
            "labels are for the behaviour-cloning term: set td3.bc_weight > 0",
        );
        need(
            t.bc_weight.is_finite() && t.bc_weight >= 0.0,
            "td3.bc_weight",
            "must be a finite number >= 0",
        );
        need(
            !t.bc_q_filter || t.bc_weight > 0.0,
            "td3.bc_q_filter",
            "filters the behaviour-cloning term, which is off (td3.bc_weight = 0)",
        );
        need(
            t.bc_distance == uavdc_learner::BcDistance::Action || t.bc_weight > 0.0,
            "td3.bc_distance",
            "measures the behaviour-cloning term, which is off (td3.bc_weight = 0)",
        );
        need(
            (1..=1000).contains(&t.n_step),
            "td3.n_step",
            "must be in 1..=1000",
        );
        need(
            t.n_step == 1 || t.backend == BackendKind::Reference,
            "td3.n_step",
            "only the reference backend (td3.backend = \"reference\") has n-step returns",
        );
        let fourier = t.fourier.and_then(|f| f.problem());
        need(
            fourier.is_none(),
            "td3.fourier",
            fourier.as_deref().unwrap_or_default(),
        );
        need(
            t.fourier.is_none() || t.backend == BackendKind::Reference,
            "td3.fourier",
            "only the reference backend (td3.backend = \"reference\") has the actor's Fourier features",
        );
        let cv = &self.convergence;
        need(cv.window >= 1, "convergence.window", "must be >= 1");
        need(
            (0.0..=1.0).contains(&cv.completion),
            "convergence.completion",
            "must be in [0, 1]",
        );
        need(
            cv.improvement.is_finite() && cv.improvement >= 0.0,
            "convergence.improvement",
            "must be a finite number >= 0",
        );
        let b = &self.baselines;
        need(b.aco_ants >= 1, "baselines.aco_ants", "must be >= 1");
        need(
            (0.0..=1.0).contains(&b.aco_evaporation),
            "baselines.aco_evaporation",
            "must be in [0, 1]",
        );
        for (f, v) in [
            ("baselines.aco_alpha", b.aco_alpha),
            ("baselines.aco_beta", b.aco_beta),
        ] {
            need(v.is_finite() && v >= 0.0, f, "must be a finite number >= 0");
        }
        need(
            (0.0..=1.0).contains(&b.rrt_goal_bias),
            "baselines.rrt_goal_bias",
            "must be in [0, 1]",
        );
        need(
            b.rrt_max_samples >= 1,
            "baselines.rrt_max_samples",
            "must be >= 1",
        );
        need(
            b.scan_spacing.is_finite() && b.scan_spacing > 0.0,
            "baselines.scan_spacing",
            "must be > 0",
        );
        need(
            b.oracle_grid.is_finite() && b.oracle_grid >= 1.0,
            "baselines.oracle_grid",
            "must be >= 1 m",
        );
        need(
            b.oracle_rounds >= 1,
            "baselines.oracle_rounds",
            "must be >= 1",
        );
        need(
            b.oracle_margin_db.is_finite(),
            "baselines.oracle_margin_db",
            "must be finite",
        );
        need(
            b.oracle_altitude_step.is_finite() && b.oracle_altitude_step >= 1.0,
            "baselines.oracle_altitude_step",
            "must be >= 1 m",
        );
        if let Err(e) = self.scenario.validate() {
            errs.push(
                e.to_string()
                    .replace("invalid scenario: ", "")
                    .split("; ")
                    .map(|f| format!("scenario.{f}"))
                    .collect::<Vec<_>>()
                    .join("; "),
            );
        }
        if errs.is_empty() {
            Ok(())
        } else {
            Err(errs.join("; "))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The named mission sets (src/missions.rs): the default [eval] is the paper set, and a
    /// config whose training would fly a set's mission is invalid.
    #[test]
    fn the_default_eval_is_the_paper_set_and_training_never_flies_a_set() {
        use crate::missions::{PAPER, VALIDATION};
        let eval = EvalConfig::default();
        assert_eq!((eval.seed, eval.episodes), (PAPER.first_seed, PAPER.count));
        let cfg = TrainConfig {
            episode_seed: VALIDATION.first_seed + 10,
            ..TrainConfig::default()
        };
        let e = cfg.validate().unwrap_err();
        assert!(
            e.contains("episode_seed:") && e.contains("validation set"),
            "{e}"
        );
        TrainConfig::default().validate().unwrap();
    }

    /// Every config the repository ships (`configs/*.toml`) reads and validates.
    #[test]
    fn every_shipped_config_reads_and_validates() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs");
        let mut n = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                let c = TrainConfig::from_path(&path).unwrap_or_else(|e| panic!("{e}"));
                c.validate()
                    .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
                n += 1;
            }
        }
        assert!(n >= 5, "{n} configs in {}", dir.display());
    }

    #[test]
    fn defaults_are_the_paper_and_validate() {
        let c = TrainConfig::default();
        c.validate().unwrap();
        assert_eq!(
            (
                c.td3.hidden.layers(),
                c.td3.batch_size,
                c.td3.replay_capacity
            ),
            (vec![400, 400], 256, 100_000)
        );
        assert_eq!(
            (c.td3.gamma, c.td3.tau, c.td3.learning_starts),
            (0.99, 0.005, 2000)
        );
        assert_eq!(
            (c.td3.sigma_start, c.td3.sigma_decay, c.episodes),
            (0.6, 0.999, 8000)
        );
        let back: TrainConfig = toml::from_str(&toml::to_string(&c).unwrap()).unwrap();
        assert_eq!(back, c);
    }

    #[test]
    fn every_bad_field_is_named() {
        let mut c = TrainConfig::default();
        c.td3.gamma = 2.0;
        c.lanes = 0;
        c.scenario.altitude = -1.0;
        c.envs = vec!["localhost:1".into()];
        let e = c.validate().unwrap_err();
        for f in ["td3.gamma", "lanes", "scenario.altitude", "envs[0]"] {
            assert!(e.contains(f), "{e}");
        }
        assert!(toml::from_str::<TrainConfig>("[td3]\nhiden = 3").is_err());
    }

    #[test]
    fn hidden_is_a_width_or_a_list_of_layers_and_is_written_back_as_read() {
        let parse = |t: &str| toml::from_str::<TrainConfig>(&format!("[td3]\nhidden = {t}"));
        for (text, layers) in [("400", vec![400, 400]), ("[64, 32, 16]", vec![64, 32, 16])] {
            let c = parse(text).unwrap();
            c.validate().unwrap();
            assert_eq!(c.td3.hidden.layers(), layers, "{text}");
            let written = toml::to_string(&c).unwrap();
            assert!(written.contains(&format!("hidden = {text}")), "{written}");
            assert_eq!(toml::from_str::<TrainConfig>(&written).unwrap(), c);
        }
        let e = parse("\"wide\"").unwrap_err().to_string();
        assert!(e.contains("a width") && e.contains("list of widths"), "{e}");
        for (text, want) in [
            ("[]", "td3.hidden: must list 1 to 16 layers, not 0"),
            ("[64, 0]", "td3.hidden: layer 2 has 0 units"),
            ("70000", "td3.hidden: layer 1 has 70000 units"),
        ] {
            let e = parse(text).unwrap().validate().unwrap_err();
            assert!(e.contains(want), "{text}: {e}");
        }
    }

    /// `[td3] fourier`: read as a table, left out of a written config while off, and checked
    /// (the reference backend only, a count and a scale in range), each error naming the field.
    #[test]
    fn fourier_features_read_write_and_are_checked() {
        let parse = |t: &str| toml::from_str::<TrainConfig>(&format!("[td3]\n{t}"));
        let written = toml::to_string(&TrainConfig::default()).unwrap();
        assert!(!written.contains("fourier"), "{written}");
        let c = parse("backend = \"reference\"\nfourier = { features = 64, scale = 5.0 }").unwrap();
        c.validate().unwrap();
        assert_eq!(
            c.td3.fourier,
            Some(uavdc_learner::config::Fourier {
                features: 64,
                scale: 5.0
            })
        );
        let written = toml::to_string(&c).unwrap();
        assert_eq!(toml::from_str::<TrainConfig>(&written).unwrap(), c);
        assert!(parse("fourier = { features = 64 }").is_err());
        assert!(parse("fourier = { features = 64, scale = 5.0, seed = 1 }").is_err());
        for (text, want) in [
            (
                "fourier = { features = 64, scale = 5.0 }",
                "td3.fourier: only the reference backend",
            ),
            (
                "backend = \"reference\"\nfourier = { features = 0, scale = 5.0 }",
                "td3.fourier: features must be 1 to 4096, not 0",
            ),
            (
                "backend = \"reference\"\nfourier = { features = 8, scale = -1.0 }",
                "td3.fourier: scale must be finite and > 0, not -1",
            ),
        ] {
            let e = parse(text).unwrap().validate().unwrap_err();
            assert!(e.contains(want), "{text}: {e}");
        }
    }
}
