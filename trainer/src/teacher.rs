//! A planner as teacher (`[teacher]`, beyond the paper): its demonstrations and its labels of
//! the states the learner visits, in the actor's action space.
//!
//! The teacher is one of the baselines (`uavdc-planners`), built in-process from the training
//! group's Describe reply, so it plans on the map the server describes and reads each state
//! from the observation, as it does when it is evaluated. It only trains: the policy never
//! consults it when it acts.
//!
//! - [`fly_demos`]: the teacher flies whole missions over gRPC, from the episode seeds
//!   `teacher.demo_seed ..`, as an evaluation flies them; every step becomes a transition of
//!   the demonstrations' buffer, its action the teacher's mapped back into `[-1, 1]^A`
//!   ([`normalize`]), labelled with itself when the buffer keeps labels.
//! - [`Teacher::labels`]: the teacher's action from each lane's state as the learner flies it,
//!   the teacher planning along each episode as it does when it flies (it keeps its plan while
//!   the plan still holds); a resumed run rebuilds that state by replaying each lane's episode
//!   so far in-process ([`Teacher::replay`]), so it labels as the uninterrupted run.

use anyhow::Context;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tracing::info;
use uavdc_learner::replay::Replay;
use uavdc_learner::td3::{ActionMap, explore};
use uavdc_learner::{Backend, Learner};
use uavdc_planners::{Planner, Scene};
use uavdc_proto::v1 as pb;

use crate::config::TrainConfig;
use crate::envs::{Envs, LaneState};

/// The actor's outputs in `[-1, 1]^A` whose environment action ([`ActionMap::apply`]) is `env`:
/// per UAV, the heading θ (any angle, taken modulo 2π) as `θ/π − 1`, the speed as `2v/v_max − 1`
/// and, with altitude control, the altitude as `2(h − h_min)/(h_max − h_min) − 1`, each clamped
/// to `[-1, 1]`.
pub fn normalize(map: &ActionMap, env: &[f32]) -> Vec<f32> {
    let per = 2 + usize::from(map.altitude.is_some());
    let mut out = Vec::with_capacity(env.len());
    for u in env.chunks_exact(per) {
        let theta = f64::from(u[0]).rem_euclid(std::f64::consts::TAU);
        out.push((theta / std::f64::consts::PI - 1.0).clamp(-1.0, 1.0) as f32);
        out.push((2.0 * u[1] / map.v_max - 1.0).clamp(-1.0, 1.0));
        if let Some((lo, hi)) = map.altitude {
            out.push((2.0 * (u[2] - lo) / (hi - lo) - 1.0).clamp(-1.0, 1.0));
        }
    }
    out
}

/// A label of the cloning term: `a` (in the actor's `[-1, 1]^A`) pulled `margin` inside the
/// bounds, so that a target the `tanh` output can reach with finite inputs (`[teacher]
/// label_margin`; 0 leaves it as it is).
pub fn inside(a: &[f32], margin: f32) -> Vec<f32> {
    if margin == 0.0 {
        return a.to_vec();
    }
    a.iter()
        .map(|&x| x.clamp(-1.0 + margin, 1.0 - margin))
        .collect()
}

/// The teacher of a run: its planner and how its actions map into the actor's space.
pub struct Teacher {
    planner: Box<dyn Planner>,
    map: ActionMap,
    /// Labels are planned afresh from each state (`[teacher] fresh_labels`).
    fresh: bool,
    /// How far inside `[-1, 1]` every label is pulled (`[teacher] label_margin`).
    margin: f32,
}

impl std::fmt::Debug for Teacher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Teacher").field("map", &self.map).finish()
    }
}

impl Teacher {
    /// `cfg`'s `teacher.planner` on the scenario a group's Describe reply describes.
    pub fn new(cfg: &TrainConfig, described: &pb::DescribeResponse) -> anyhow::Result<Self> {
        let scene = Scene::from_describe(described).context("teacher")?;
        let planner = uavdc_planners::by_name(&cfg.teacher.planner, &scene, &cfg.baselines)
            .context("teacher.planner")?;
        Ok(Self {
            planner,
            map: cfg.action_map(),
            fresh: cfg.teacher.fresh_labels,
            margin: cfg.teacher.label_margin as f32,
        })
    }

    /// Lane `lane` starts an episode at `obs`: the teacher plans it from there.
    pub fn start(&mut self, lane: usize, obs: &[f32]) {
        self.planner.start_episode(lane, obs);
    }

    /// The teacher's actions from the current observations `obs` of lanes `0..lanes`
    /// (row-major), in the actor's `[-1, 1]^A`: what it would do there, as it flies, keeping its
    /// plan from step to step where the plan still holds (as in an evaluation).
    pub fn labels(&mut self, obs: &[f32], lanes: usize) -> Vec<Vec<f32>> {
        let all: Vec<usize> = (0..lanes).collect();
        self.plan(&all, obs)
            .iter()
            .map(|a| inside(&normalize(&self.map, a), self.margin))
            .collect()
    }

    /// The teacher's actions at the observations `obs` of `lanes` (global indices), in the
    /// environment's units: flying along (its plans kept from step to step while they hold), or
    /// with `fresh_labels` each planned from its state alone as at an episode's start.
    fn plan(&mut self, lanes: &[usize], obs: &[f32]) -> Vec<Vec<f32>> {
        if self.fresh {
            let dim = obs.len() / lanes.len().max(1);
            for (&lane, o) in lanes.iter().zip(obs.chunks_exact(dim)) {
                self.planner.start_episode(lane, o);
            }
        }
        self.planner.actions(lanes, obs)
    }

    /// Rebuilds the teacher's state for lanes resumed in mid-episode: each lane's episode so far
    /// (its seed and actions, as the checkpoint holds them) is replayed in an in-process
    /// simulator of `cfg`'s scenario, the teacher planning along at every step as it did, so a
    /// resumed run labels as the uninterrupted one.
    pub fn replay(&mut self, cfg: &TrainConfig, lanes: &[LaneState]) -> anyhow::Result<()> {
        let mut env = uavdc_sim::Env::new(cfg.env_scenario())
            .map_err(|e| anyhow::anyhow!("teacher: the scenario: {e}"))?;
        for (lane, state) in lanes.iter().enumerate() {
            let mut obs = env.reset(state.seed);
            self.start(lane, &obs);
            for a in &state.history {
                self.planner.actions(&[lane], &obs);
                env.step(a)
                    .map_err(|e| anyhow::anyhow!("teacher: replaying lane {lane}: {e}"))?;
                obs = env.obs();
            }
        }
        Ok(())
    }
}

/// What the demonstrations were.
#[derive(Clone, Debug, PartialEq)]
pub struct Demos {
    /// Missions flown.
    pub missions: u32,
    /// Missions in which every node was served.
    pub completed: u32,
    /// Mean completion time over the missions, s (a missed one at its step cap).
    pub mean_time: f64,
    /// Transitions stored.
    pub transitions: usize,
}

/// The generator stream of the demonstrations' noise (`[teacher] demo_noise`), from the trainer
/// seed beside the training's own streams 0–2 (`crate::train`).
const STREAM_DEMO_NOISE: u64 = 3;

/// The teacher of `cfg` flies `teacher.demos` missions from `teacher.demo_seed` on `envs`, as an
/// evaluation flies them (the planner keeps its plan from step to step), and stores every step in
/// `into`, with the teacher's own action as its label when the buffer keeps labels. With
/// `teacher.demo_noise` > 0 the actions flown carry that noise (its own generator stream of the
/// trainer seed), and the labels are the teacher's clean actions from the states it reached,
/// planned as `teacher.fresh_labels` says.
pub fn fly_demos(envs: &Envs, cfg: &TrainConfig, into: &mut Replay) -> anyhow::Result<Demos> {
    let t = &cfg.teacher;
    let noise = (t.demo_noise > 0.0).then(|| {
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        rng.set_stream(STREAM_DEMO_NOISE);
        (t.demo_noise, rng)
    });
    let d = fly(envs, cfg, t.demo_seed, t.demos, None, noise, into)?;
    info!(
        planner = %t.planner,
        noise = t.demo_noise,
        missions = d.missions,
        completed = d.completed,
        mean_time = d.mean_time,
        transitions = d.transitions,
        "teacher: demonstrations flown"
    );
    Ok(d)
}

/// DAgger round `round` (from 0): `actor` flies `teacher.dagger_episodes` missions from
/// [`crate::config::TeacherConfig::dagger_seed`], acting on its mean action (no exploration
/// noise), while the teacher flies along each of them as it flies along the learner's episodes
/// and labels every state; each step is stored in `into` with the actor's action and the
/// teacher's label.
pub fn fly_dagger(
    envs: &Envs,
    cfg: &TrainConfig,
    round: u32,
    actor: &Learner,
    into: &mut Replay,
) -> anyhow::Result<Demos> {
    let t = &cfg.teacher;
    fly(
        envs,
        cfg,
        t.dagger_seed(round),
        t.dagger_episodes,
        Some(actor),
        None,
        into,
    )
}

/// `n` missions from `first_seed`, flown by `actor` (or by the teacher when `None`, with
/// `noise`'s standard deviation and generator on its actions when given), the teacher planning
/// along every one of them; every step is stored in `into` (as n-step transitions with
/// `td3.n_step` > 1) with the action flown and the teacher's clean action as its label.
fn fly(
    envs: &Envs,
    cfg: &TrainConfig,
    first_seed: u64,
    n: u32,
    actor: Option<&Learner>,
    mut noise: Option<(f64, ChaCha8Rng)>,
    into: &mut Replay,
) -> anyhow::Result<Demos> {
    let lanes = n as usize;
    let scenario = uavdc_proto::convert::scenario_to_proto(&cfg.env_scenario(), true);
    let (mut pool, obs) = envs.connect(
        scenario,
        crate::envs::fresh_lanes(first_seed, u64::from(n)),
        pb::AutoresetMode::AutoresetDisabled,
    )?;
    let dim = pool.obs_dim();
    let described = envs.rt.block_on(pool.describe())?;
    let mut teacher = Teacher::new(cfg, &described)?;
    let map = teacher.map;
    let labelled = into.labels.is_some();
    // A shared fleet learner stores one transition per UAV, rewarded with its credit.
    let shared = cfg.shared_fleet();
    pool.want_credits(shared);
    let windows = lanes * if shared { cfg.shape().uavs } else { 1 };
    // With n-step returns the stored transitions are n-step ones too.
    let mut nstep = (cfg.td3.n_step > 1)
        .then(|| crate::nstep::NStep::new(cfg.td3.n_step, cfg.td3.gamma, windows));
    let mut current = obs;
    let mut active: Vec<usize> = (0..lanes).collect();
    for (i, o) in current.chunks_exact(dim).enumerate() {
        teacher.start(i, o);
    }
    let (mut completed, mut time_sum, mut transitions) = (0u32, 0.0, 0usize);
    while !active.is_empty() {
        // The teacher's own flight keeps its plans. The states it is taken to by the actor, or
        // by the noise on its own actions (`demo_noise`), are labelled as `fresh_labels` says:
        // by the plan it keeps while that still holds, or by a plan made afresh there.
        let taught = match (actor, &noise) {
            (None, None) => teacher.planner.actions(&active, &current),
            _ => teacher.plan(&active, &current),
        };
        // What flies, in the actor's space (`norm`) and in the environment's (`acts`): the
        // actor's mean action, or the teacher's own.
        let (norm, acts): (Vec<Vec<f32>>, Vec<Vec<f32>>) = match actor {
            Some(a) => {
                let norm: Vec<Vec<f32>> = a
                    .act(&current, active.len())
                    .chunks_exact(map.dim())
                    .map(<[f32]>::to_vec)
                    .collect();
                let acts = norm.iter().map(|a| map.apply(a)).collect();
                (norm, acts)
            }
            None => match &mut noise {
                None => (
                    taught.iter().map(|a| normalize(&map, a)).collect(),
                    taught.clone(),
                ),
                // DART: the teacher's action with exploration's noise, clipped as exploration
                // clips it; the label below stays the clean action.
                Some((sigma, rng)) => {
                    let norm: Vec<Vec<f32>> = taught
                        .iter()
                        .map(|a| explore(&normalize(&map, a), *sigma, rng))
                        .collect();
                    let acts = norm.iter().map(|a| map.apply(a)).collect();
                    (norm, acts)
                }
            },
        };
        let out = envs.rt.block_on(pool.step(&active, &acts))?;
        let mut ended = vec![false; active.len()];
        for (j, &lane) in active.iter().enumerate() {
            let finished = out.finished.iter().find(|f| f.lane == lane);
            let next = match finished {
                Some(f) => &f.final_obs[..],
                None => &out.obs[j * dim..(j + 1) * dim],
            };
            let a = &norm[j];
            let label = inside(&normalize(&map, &taught[j]), teacher.margin);
            let o = &current[j * dim..(j + 1) * dim];
            let (rew, term, trunc) = (out.rewards[j] as f32, out.terminated[j], out.truncated[j]);
            let label = labelled.then_some(&label[..]);
            if shared {
                let step = crate::fleet::LaneStep {
                    obs: o,
                    next,
                    act: a,
                    label,
                    credits: &out.credits[j],
                    terminated: term,
                    truncated: trunc,
                };
                crate::fleet::push_per_uav(cfg.shape(), lane, &step, nstep.as_mut(), into)?;
            } else {
                let step = crate::nstep::Step {
                    obs: o,
                    act: a,
                    rew,
                    label,
                    next,
                    terminated: term,
                    truncated: trunc,
                };
                crate::nstep::store(nstep.as_mut(), lane, &step, into);
            }
            transitions += if shared { cfg.shape().uavs } else { 1 };
            if let Some(f) = finished {
                ended[j] = true;
                completed += u32::from(f.metrics.completed);
                time_sum += f.metrics.completion_time;
            }
        }
        (active, current) = crate::eval::still_flying(&active, &out.obs, dim, |j| !ended[j]);
    }
    envs.rt.block_on(pool.close());
    Ok(Demos {
        missions: n,
        completed,
        mean_time: time_sum / f64::from(n.max(1)),
        transitions,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Mapping a planner's action into the actor's space and back gives the action again (the
    /// heading modulo 2π), with altitude control too.
    #[test]
    fn normalize_inverts_the_action_map() {
        let map = ActionMap {
            v_max: 20.0,
            uavs: 2,
            altitude: Some((60.0, 140.0)),
        };
        let env = [
            -0.5_f32, 12.0, 100.0, // a heading below 0
            3.0, 0.0, 140.0,
        ];
        let a = normalize(&map, &env);
        assert!(a.iter().all(|v| (-1.0..=1.0).contains(v)), "{a:?}");
        let back = map.apply(&a);
        let tau = std::f32::consts::TAU;
        assert!(((back[0] - (env[0] + tau)).abs()) < 1e-4, "{back:?}");
        for i in [1, 2, 3, 4, 5] {
            assert!((back[i] - env[i]).abs() < 1e-3, "{i}: {back:?}");
        }
        // Out of range: clamped.
        let a = normalize(&ActionMap::paper(20.0), &[1.0, 50.0]);
        assert_eq!(a[1], 1.0);
    }
}
