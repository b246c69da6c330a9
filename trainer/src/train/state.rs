//! A run's state: what a checkpoint holds (the learner's and the replay's tensors, the
//! generators' positions, the counters and the lanes), a run started fresh or from its
//! checkpoint, and one step of it.

use std::time::{Duration, Instant};

use anyhow::Context;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use tracing::info;

use super::{STREAM_EXPLORE, STREAM_INIT, STREAM_UPDATE, checkpoint_path, rng};
use crate::checkpoint::{self, Tensors};
use crate::config::TrainConfig;
use crate::envs::{EnvPool, Envs, LaneState};
use crate::metrics::EpisodeRecord;
use uavdc_learner::replay::{Batch, Replay};
use uavdc_learner::td3::explore;
use uavdc_learner::{Backend, Learner};

/// Losses accumulated since the last episode ended.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub(super) struct LossAcc {
    critic_sum: f64,
    critic_n: u64,
    actor_sum: f64,
    actor_n: u64,
}

impl LossAcc {
    fn take(&mut self) -> (Option<f64>, Option<f64>) {
        let c = (self.critic_n > 0).then(|| self.critic_sum / self.critic_n as f64);
        let a = (self.actor_n > 0).then(|| self.actor_sum / self.actor_n as f64);
        *self = Self::default();
        (c, a)
    }
}

/// Everything of a run that is not a tensor, as saved in the checkpoint.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub(super) struct State {
    format: u32,
    pub(super) config: TrainConfig,
    pub(super) episodes: u64,
    env_steps: u64,
    sigma: f64,
    pub(super) updates: u64,
    actor_adam_step: u64,
    critic_adam_step: u64,
    /// ChaCha word positions, as decimal strings (u128).
    explore_pos: String,
    update_pos: String,
    replay_len: usize,
    replay_pos: usize,
    lanes: Vec<LaneState>,
    losses: LossAcc,
    metrics_rows: u64,
    wall_s: f64,
    update_s: f64,
    /// The demonstrations' buffer (`[teacher] demos`; 0 without).
    #[serde(default)]
    demos_len: usize,
    #[serde(default)]
    demos_pos: usize,
    /// Model selection's state (`[selection]`).
    #[serde(default)]
    pub(super) selection: super::select::SelectionState,
    /// The lanes' n-step windows (`[td3] n_step` > 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    nstep: Option<crate::nstep::NStep>,
}

/// The learner's part of a checkpoint: its tensors (everything but the replay's) and counters.
pub(super) fn learner_state(t: &Tensors, s: &State) -> uavdc_learner::backend::State {
    uavdc_learner::backend::State {
        tensors: t
            .iter()
            .filter(|(k, _)| !k.starts_with("replay.") && !k.starts_with("demos."))
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect(),
        updates: s.updates,
        actor_step: s.actor_adam_step,
        critic_step: s.critic_adam_step,
    }
}

/// A training run in progress: the learner, its replay buffer and generators, and the counters
/// a checkpoint saves.
pub(super) struct Run {
    pub(super) cfg: TrainConfig,
    pub(super) agent: Learner,
    replay: Replay,
    /// The teacher's demonstrations (`[teacher] demos`), flown before the first step.
    pub(super) demos: Option<Replay>,
    /// The teacher, labelling the states the learner visits (`[teacher] label`).
    pub(super) teacher: Option<crate::teacher::Teacher>,
    /// Model selection's state (`[selection]`).
    pub(super) selection: super::select::SelectionState,
    /// The Oracle's flights of the validation missions, once selection has read them.
    pub(super) validation_oracle: Option<crate::eval::EvalReport>,
    /// The lanes' n-step windows (`[td3] n_step` > 1).
    nstep: Option<crate::nstep::NStep>,
    /// The minibatch each update samples into (reused: no allocation per update).
    batch: Batch,
    explore: ChaCha8Rng,
    update: ChaCha8Rng,
    pub(super) episodes: u64,
    pub(super) env_steps: u64,
    sigma: f64,
    losses: LossAcc,
    /// The lanes to connect with (their seeds and, resumed, their histories); taken by
    /// [`Run::take_lanes`].
    lanes: Vec<LaneState>,
    /// Rows of the metrics files before this invocation.
    pub(super) metrics_rows: u64,
    /// Whether it continues a checkpoint.
    pub(super) resumed: bool,
    pub(super) wall_before: f64,
    update_before: f64,
    started: Instant,
    update_time: Duration,
}

impl Run {
    /// A fresh run of `cfg` on `threads` update threads, or, with `loaded` (a checkpoint's tensors
    /// and state), the run that checkpoint holds.
    pub(super) fn start(
        cfg: &TrainConfig,
        threads: i32,
        loaded: Option<(Tensors, State)>,
    ) -> anyhow::Result<Self> {
        tch::set_num_threads(threads);
        tch::manual_seed(cfg.seed as i64);
        let shape = cfg.shape();
        let (k, dim) = (shape.k, shape.obs_dim());
        cfg.td3
            .precision
            .check_supported()
            .map_err(|e| anyhow::anyhow!("td3.precision: {e}"))?;
        let mut agent = Learner::new(shape, &cfg.td3, cfg.tricks, &mut rng(cfg.seed, STREAM_INIT))
            .map_err(|e| anyhow::anyhow!("invalid config: {e}"))?;
        agent.set_threads(threads as usize);
        info!(
            threads,
            precision = %cfg.td3.precision,
            backend = ?cfg.td3.backend,
            flush_denormals = cfg.td3.flush_denormals,
            k,
            uavs = shape.uavs,
            altitude_control = shape.altitude,
            hidden = %cfg.td3.hidden,
            "training"
        );
        if threads > 1 && agent.kind() == uavdc_learner::BackendKind::Fused {
            // The update runs on its own threads; what is left on this one (acting on one
            // observation, sampling) is too small to split, and an idle libtorch thread team
            // would spin on the cores the update needs. (The reference backend's update is
            // libtorch's.)
            tch::set_num_threads(1);
        }
        let na = shape.action_dim();
        // Behaviour cloning needs a teacher's action beside each transition.
        let labels = cfg.td3.bc_weight > 0.0;
        let nstep = cfg.td3.n_step > 1;
        // A shared fleet actor learns from one transition per UAV (its own view, its credit):
        // one n-step window each.
        let windows = cfg.lanes as usize * if cfg.shared_fleet() { shape.uavs } else { 1 };
        // A buffer of `capacity` transitions, keeping what the switches need beside each.
        let buffer = |capacity: usize| {
            let r = Replay::with_action_dim(capacity, dim, na);
            let r = if labels { r.with_labels() } else { r };
            if nstep { r.with_discounts() } else { r }
        };
        let replay = buffer(cfg.td3.replay_capacity);
        // Room for every step of every demonstration and every DAgger round.
        let flown = cfg.teacher.seeds_flown() as usize;
        let rows_per_step = if cfg.shared_fleet() { shape.uavs } else { 1 };
        let demos =
            (flown > 0).then(|| buffer(flown * cfg.scenario.max_steps as usize * rows_per_step));
        let batch = Batch::zeros_for(cfg.td3.batch_size, dim, na);
        let batch = if labels { batch.with_labels() } else { batch };
        let mut run = Self {
            cfg: cfg.clone(),
            agent,
            batch: if nstep { batch.with_discounts() } else { batch },
            nstep: nstep.then(|| crate::nstep::NStep::new(cfg.td3.n_step, cfg.td3.gamma, windows)),
            replay,
            demos,
            teacher: None,
            selection: Default::default(),
            validation_oracle: None,
            explore: rng(cfg.seed, STREAM_EXPLORE),
            update: rng(cfg.seed, STREAM_UPDATE),
            episodes: 0,
            env_steps: 0,
            sigma: cfg.td3.sigma_start,
            losses: LossAcc::default(),
            lanes: (0..cfg.lanes)
                .map(|i| LaneState {
                    seed: cfg.episode_seed.wrapping_add(u64::from(i)),
                    history: Vec::new(),
                })
                .collect(),
            metrics_rows: 0,
            resumed: false,
            wall_before: 0.0,
            update_before: 0.0,
            started: Instant::now(),
            update_time: Duration::ZERO,
        };
        if let Some((t, s)) = loaded {
            run.restore(&t, s)?;
        }
        Ok(run)
    }

    /// Continues the checkpoint `t`, `s`: the learner and the replay are checked whole before
    /// either is written, so a corrupt checkpoint changes nothing.
    fn restore(&mut self, t: &Tensors, s: State) -> anyhow::Result<()> {
        self.agent
            .load_state(&learner_state(t, &s))
            .map_err(|e| anyhow::anyhow!("checkpoint: {e}"))?;
        self.replay
            .load_tensors(t, s.replay_len, s.replay_pos)
            .map_err(|e| anyhow::anyhow!("checkpoint: {e}"))?;
        if let Some(d) = &mut self.demos {
            d.load_tensors_as("demos", t, s.demos_len, s.demos_pos)
                .map_err(|e| anyhow::anyhow!("checkpoint: {e}"))?;
        }
        self.selection = s.selection.clone();
        if self.nstep.is_some() {
            self.nstep = Some(s.nstep.clone().context(
                "checkpoint: the run has n-step returns, but the checkpoint has no n-step windows",
            )?);
        }
        self.explore
            .set_word_pos(s.explore_pos.parse().context("explore_pos")?);
        self.update
            .set_word_pos(s.update_pos.parse().context("update_pos")?);
        self.lanes = s.lanes;
        self.episodes = s.episodes;
        self.env_steps = s.env_steps;
        self.sigma = s.sigma;
        self.losses = s.losses;
        self.metrics_rows = s.metrics_rows;
        self.wall_before = s.wall_s;
        self.update_before = s.update_s;
        self.resumed = true;
        info!(
            episodes = self.episodes,
            env_steps = self.env_steps,
            "resuming"
        );
        Ok(())
    }

    /// `[teacher] pretrain_steps` steps of the actor alone towards the demonstrations, on
    /// minibatches drawn from them with the update generator (a fresh run, before its first
    /// step).
    pub(super) fn pretrain(&mut self) -> anyhow::Result<()> {
        let steps = self.cfg.teacher.pretrain_steps;
        let Some(demos) = self.demos.as_ref().filter(|d| d.len > 0 && steps > 0) else {
            return Ok(());
        };
        let started = Instant::now();
        let (first, last) = clone_steps(
            &mut self.agent,
            demos,
            &mut self.batch,
            &mut self.update,
            steps,
            "teacher.pretrain_steps",
        )?;
        self.update_time += started.elapsed();
        info!(
            steps,
            first_loss = first,
            last_loss = last,
            seconds = started.elapsed().as_secs_f64(),
            "teacher: the actor cloned the demonstrations"
        );
        Ok(())
    }

    /// `[teacher] dagger_rounds` rounds of DAgger (a fresh run, after [`Run::pretrain`]): in
    /// each the actor flies `dagger_episodes` missions with the teacher labelling along, their
    /// steps join the demonstrations' buffer, and the actor alone takes `dagger_steps` cloning
    /// steps on minibatches of everything there. Each round is a line of `dagger.jsonl`.
    pub(super) fn dagger(&mut self, envs: &Envs) -> anyhow::Result<()> {
        let t = self.cfg.teacher.clone();
        if self.demos.is_none() {
            return Ok(());
        }
        // With `dagger_select`: the best round's actor on the validation missions.
        let mut best: Option<(u32, Vec<uavdc_learner::backend::Named>)> = None;
        for round in 0..t.dagger_rounds {
            let demos = self.demos.as_mut().context("the demonstrations' buffer")?;
            let started = Instant::now();
            let flown = crate::teacher::fly_dagger(envs, &self.cfg, round, &self.agent, demos)?;
            // A fresh actor fits everything labelled so far (from the update generator).
            if t.dagger_reset {
                self.agent.reset_actor(&mut self.update);
            }
            let (first, last) = clone_steps(
                &mut self.agent,
                demos,
                &mut self.batch,
                &mut self.update,
                t.dagger_steps,
                "teacher.dagger_rounds",
            )?;
            let seconds = started.elapsed().as_secs_f64();
            self.update_time += started.elapsed();
            let wall_s = self.wall_before + self.started.elapsed().as_secs_f64();
            info!(
                round = round + 1,
                of = t.dagger_rounds,
                completed = flown.completed,
                missions = flown.missions,
                mean_time = flown.mean_time,
                labelled = demos.len,
                first_loss = first,
                last_loss = last,
                seconds,
                "teacher: DAgger round"
            );
            let line = serde_json::json!({
                "round": round + 1,
                "first_seed": t.dagger_seed(round),
                "missions": flown.missions,
                "completed": flown.completed,
                "mean_time": flown.mean_time,
                "transitions": flown.transitions,
                "labelled": demos.len,
                "first_loss": first,
                "last_loss": last,
                "seconds": seconds,
                "wall_s": wall_s,
            });
            crate::checkpoint::append_line(
                &self.cfg.run_dir.join("dagger.jsonl"),
                &line.to_string(),
            )?;
            if t.dagger_select {
                let (_, _, better) = super::select::validate(self, envs, 0, Some(round + 1))?;
                if better {
                    best = Some((round + 1, self.agent.networks().actor));
                }
            }
        }
        // Online training goes on from the best round's actor (its target the same; the
        // optimisers' moments as the last round left them).
        if let Some((round, actor)) = best.filter(|(r, _)| *r != t.dagger_rounds) {
            let mut n = self.agent.networks();
            n.actor_target = actor.clone();
            n.actor = actor;
            self.agent
                .load_networks(&n)
                .map_err(|e| anyhow::anyhow!("teacher.dagger_select: {e}"))?;
            info!(
                round,
                "teacher: online training starts from this DAgger round's actor"
            );
        }
        Ok(())
    }

    /// The lanes to connect the pool with (the run's from then on are the pool's).
    pub(super) fn take_lanes(&mut self) -> Vec<LaneState> {
        std::mem::take(&mut self.lanes)
    }

    /// Starts this invocation's clock: the run's seconds count from its first step (not its
    /// server's start or its connection).
    pub(super) fn start_clock(&mut self) {
        self.started = Instant::now();
    }

    /// The learner's tensors (in its backend's own names) and the replay's.
    fn tensors(&self) -> (Tensors, uavdc_learner::backend::State) {
        let learner = self.agent.state();
        let mut t = learner.tensors.clone();
        t.extend(self.replay.tensors());
        if let Some(d) = &self.demos {
            t.extend(d.tensors_as("demos"));
        }
        (t, learner)
    }

    fn state(
        &self,
        c: &uavdc_learner::backend::State,
        lanes: &[LaneState],
        metrics_rows: u64,
    ) -> State {
        State {
            format: 1,
            config: self.cfg.clone(),
            episodes: self.episodes,
            env_steps: self.env_steps,
            sigma: self.sigma,
            updates: c.updates,
            actor_adam_step: c.actor_step,
            critic_adam_step: c.critic_step,
            explore_pos: self.explore.get_word_pos().to_string(),
            update_pos: self.update.get_word_pos().to_string(),
            replay_len: self.replay.len,
            replay_pos: self.replay.pos,
            lanes: lanes.to_vec(),
            losses: self.losses,
            metrics_rows,
            wall_s: self.wall_s(),
            update_s: self.update_s(),
            demos_len: self.demos.as_ref().map_or(0, |d| d.len),
            demos_pos: self.demos.as_ref().map_or(0, |d| d.pos),
            selection: self.selection.clone(),
            nstep: self.nstep.clone(),
        }
    }

    /// Training seconds in total, resumes included.
    pub(super) fn wall_s(&self) -> f64 {
        self.wall_before + self.started.elapsed().as_secs_f64()
    }

    /// Seconds spent in updates in total.
    pub(super) fn update_s(&self) -> f64 {
        self.update_before + self.update_time.as_secs_f64()
    }

    /// Seconds this invocation has run.
    pub(super) fn this_invocation_s(&self) -> f64 {
        self.started.elapsed().as_secs_f64()
    }

    /// Writes the checkpoint (atomically): the pool's `lanes` and the metrics files'
    /// `metrics_rows` with the run's own state.
    pub(super) fn checkpoint(&self, lanes: &[LaneState], metrics_rows: u64) -> anyhow::Result<()> {
        let (tensors, learner) = self.tensors();
        let state = serde_json::to_string(&self.state(&learner, lanes, metrics_rows))?;
        checkpoint::write(&checkpoint_path(&self.cfg.run_dir), &tensors, &state)
    }

    /// One batched step of every lane, the transitions, and one update per environment step.
    pub(super) fn step(
        &mut self,
        envs: &Envs,
        pool: &mut EnvPool,
        obs: &mut Vec<f32>,
    ) -> anyhow::Result<Vec<EpisodeRecord>> {
        let lanes = pool.num_lanes();
        let dim = pool.obs_dim();
        let map = self.cfg.action_map();
        let na = map.dim();
        let mean = self.agent.act(obs, lanes);
        let norm: Vec<Vec<f32>> = mean
            .chunks_exact(na)
            .map(|m| explore(m, self.sigma, &mut self.explore))
            .collect();
        let env_actions: Vec<Vec<f32>> = norm.iter().map(|a| map.apply(a)).collect();
        // The teacher's labels of the states acted from, while the cloning term has a weight.
        let bc_weight = self
            .cfg
            .teacher
            .bc_weight(self.cfg.td3.bc_weight, self.episodes);
        let labelling = self.cfg.teacher.label && bc_weight > 0.0;
        let labels: Option<Vec<Vec<f32>>> = match &mut self.teacher {
            Some(t) if labelling => Some(t.labels(obs, lanes)),
            _ => None,
        };
        let all: Vec<usize> = (0..lanes).collect();
        let shared = self.cfg.shared_fleet();
        let out = envs.rt.block_on(pool.step(&all, &env_actions))?;
        for i in 0..lanes {
            let next = match out.finished.iter().find(|f| f.lane == i) {
                Some(f) => &f.final_obs[..],
                None => &out.obs[i * dim..(i + 1) * dim],
            };
            let label = labels.as_ref().map(|l| &l[i][..]);
            if shared {
                let step = crate::fleet::LaneStep {
                    obs: &obs[i * dim..(i + 1) * dim],
                    next,
                    act: &norm[i],
                    label,
                    credits: &out.credits[i],
                    terminated: out.terminated[i],
                    truncated: out.truncated[i],
                };
                let shape = self.cfg.shape();
                crate::fleet::push_per_uav(shape, i, &step, self.nstep.as_mut(), &mut self.replay)?;
                continue;
            }
            let step = crate::nstep::Step {
                obs: &obs[i * dim..(i + 1) * dim],
                act: &norm[i],
                rew: out.rewards[i] as f32,
                label,
                next,
                terminated: out.terminated[i],
                truncated: out.truncated[i],
            };
            crate::nstep::store(self.nstep.as_mut(), i, &step, &mut self.replay);
        }
        if self.cfg.td3.bc_weight > 0.0 {
            self.agent.set_bc_weight(bc_weight);
        }
        // The demonstrations' share of each minibatch's rows, once there are some.
        let demo_rows = match &self.demos {
            Some(d) if d.len > 0 => {
                (self.cfg.teacher.demo_fraction * self.cfg.td3.batch_size as f64).round() as usize
            }
            _ => 0,
        };
        self.env_steps += lanes as u64;
        let t = &self.cfg.td3;
        for _ in 0..lanes {
            if self.replay.len <= t.learning_starts {
                break;
            }
            let started = Instant::now();
            match &self.demos {
                Some(d) if demo_rows > 0 => self.replay.sample_mixed_into(
                    d,
                    self.cfg.td3.batch_size - demo_rows,
                    &mut self.batch,
                    &mut self.update,
                ),
                _ => self.replay.sample_into(&mut self.batch, &mut self.update),
            }
            // The learner draws its target-policy noise from the same generator, after the
            // minibatch.
            let s = self.agent.update(&self.batch, &mut self.update);
            self.update_time += started.elapsed();
            tracing::trace!(
                update = self.agent.updates(),
                critic_loss = s.critic_loss,
                replay = self.replay.len,
                "update"
            );
            self.losses.critic_sum += s.critic_loss;
            self.losses.critic_n += 1;
            if let Some(a) = s.actor_loss {
                self.losses.actor_sum += a;
                self.losses.actor_n += 1;
            }
        }
        *obs = out.obs;
        // A lane whose episode ended starts its next one in the same step: the teacher plans it.
        if let Some(t) = self.teacher.as_mut().filter(|_| labelling) {
            for f in &out.finished {
                t.start(f.lane, &obs[f.lane * dim..(f.lane + 1) * dim]);
            }
        }
        let mut records = Vec::new();
        for f in out.finished {
            self.episodes += 1;
            let (critic_loss, actor_loss) = self.losses.take();
            let m = f.metrics;
            records.push(EpisodeRecord {
                episode: self.episodes,
                lane: f.lane as u32,
                episode_return: m.episode_return,
                steps: m.steps,
                completed: m.completed,
                completion_time: m.completion_time,
                energy: m.flight_energy,
                served: m.served,
                los_ratio: m.los_service_ratio,
                path_length: m.path_length,
                boundary_violations: m.boundary_violations,
                critic_loss,
                actor_loss,
                sigma: self.sigma,
                env_steps: self.env_steps,
                updates: self.agent.updates(),
                wall_s: self.wall_s(),
            });
            self.sigma *= t.sigma_decay;
        }
        Ok(records)
    }
}

/// `steps` steps of the actor alone towards the labels of `from` (behaviour cloning, no critic),
/// each on a minibatch drawn with `rng`: the first and the last step's loss. `field` names the
/// switch in the error when `from` holds no teacher's labels (which the trainer's buffers of
/// demonstrations always do).
fn clone_steps(
    agent: &mut Learner,
    from: &Replay,
    batch: &mut Batch,
    rng: &mut ChaCha8Rng,
    steps: u64,
    field: &str,
) -> anyhow::Result<(f64, f64)> {
    let (mut first, mut last) = (None, 0.0);
    for _ in 0..steps {
        from.sample_into(batch, rng);
        last = agent
            .imitation_step(batch)
            .with_context(|| format!("{field}: the minibatch has no teacher's labels to clone"))?;
        first.get_or_insert(last);
    }
    Ok((first.unwrap_or(last), last))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Td3Config, Tricks};
    use rand::RngExt;
    use tch::Tensor;
    use uavdc_learner::BackendKind;

    fn batch(seed: u64) -> (uavdc_learner::replay::Batch, Tensor) {
        let mut r = Replay::new(64, 11);
        let mut g = rng(seed, 9);
        for _ in 0..64 {
            let o: Vec<f32> = (0..11).map(|_| g.random::<f32>()).collect();
            r.push(
                &o,
                [g.random::<f32>() - 0.5, 0.3],
                g.random::<f32>(),
                &o,
                false,
                g.random::<f32>() < 0.1,
            );
        }
        let b = r.sample(16, &mut g);
        let noise: Vec<f32> = (0..32).map(|_| g.random::<f32>() * 0.4 - 0.2).collect();
        (b, Tensor::from_slice(&noise).view([16, 2]))
    }

    #[test]
    fn save_then_load_gives_identical_outputs_and_updates() {
        for backend in [BackendKind::Fused, BackendKind::Reference] {
            let cfg = Td3Config {
                hidden: 24.into(),
                backend,
                ..Td3Config::default()
            };
            let fresh =
                |seed| Learner::new(4, &cfg, Tricks::default(), &mut rng(seed, STREAM_INIT));
            let mut a = fresh(1).unwrap();
            // An even count: the last update before the save also updated the actor and the
            // targets.
            for i in 0..6 {
                let (b, n) = batch(i);
                a.update_with_noise(&b, &n);
            }
            let dir = std::env::temp_dir()
                .join(format!("uavdc-agent-{}-{backend:?}", std::process::id()));
            let path = dir.join("a.safetensors");
            let saved = a.state();
            checkpoint::write(&path, &saved.tensors, "{}").unwrap();
            let (t, _) = checkpoint::read(&path).unwrap();
            let mut b = fresh(2).unwrap();
            assert_ne!(a.networks(), b.networks());
            b.load_state(&uavdc_learner::backend::State {
                tensors: t,
                ..saved.clone()
            })
            .unwrap();
            assert_eq!(a.networks(), b.networks(), "{backend:?}");
            let (probe, _) = batch(99);
            let obs = probe.obs_values();
            let bits = |x: Vec<f32>| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(a.act(&obs, 16)), bits(b.act(&obs, 16)), "{backend:?}");
            // The optimiser state came along: the next updates are identical too.
            for i in 10..14 {
                let (bt, n) = batch(i);
                let (sa, sb) = (a.update_with_noise(&bt, &n), b.update_with_noise(&bt, &n));
                assert_eq!(
                    sa.critic_loss.to_bits(),
                    sb.critic_loss.to_bits(),
                    "{backend:?} update {i}"
                );
            }
            assert_eq!(a.state(), b.state(), "{backend:?}");
            std::fs::remove_dir_all(dir).unwrap();
        }
    }
}

#[cfg(test)]
mod rng_tests {
    use super::*;
    use rand::RngExt;
    use rand_distr::StandardNormal;

    #[test]
    fn generator_positions_round_trip() {
        let mut a = rng(7, STREAM_EXPLORE);
        for _ in 0..13 {
            let _: f64 = a.sample(StandardNormal);
        }
        let _ = a.random_range(0..1000usize);
        let mut b = rng(7, STREAM_EXPLORE);
        b.set_word_pos(a.get_word_pos().to_string().parse().unwrap());
        for _ in 0..100 {
            let (x, y): (f64, f64) = (a.sample(StandardNormal), b.sample(StandardNormal));
            assert_eq!(x.to_bits(), y.to_bits());
            assert_eq!(a.random_range(0..1000usize), b.random_range(0..1000usize));
        }
    }
}
