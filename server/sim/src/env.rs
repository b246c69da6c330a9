//! One environment of the decision process (MODEL §4): the state of one UAV mission and the step
//! that advances it. [`Lane`] holds only the per-episode state and borrows the shared [`World`];
//! [`Env`] bundles both for single-environment use.

use std::sync::Arc;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::channel::lin_to_db;
use crate::energy::propulsion_power;
use crate::error::SimError;
use crate::world::World;

/// Where a lane is in its life cycle.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LaneStatus {
    /// Never reset: it cannot be stepped.
    Fresh,
    /// In an episode.
    Running,
    /// Its episode ended (terminated or truncated) and it was not restarted.
    Done,
}

/// What one step returned.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepOutcome {
    /// r_n (MODEL §4).
    pub reward: f64,
    /// All nodes served.
    pub terminated: bool,
    /// N_max steps without completion.
    pub truncated: bool,
}

/// What a user can read about the last step (MODEL §4, per-step info).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StepInfo {
    /// Raw position, m.
    pub x: f64,
    /// Raw position, m.
    pub y: f64,
    /// Raw pheromone ζ.
    pub pheromone: f64,
    /// Per-node SNR, dB.
    pub snr_db: Vec<f32>,
    /// Per-node LoS flag.
    pub los: Vec<bool>,
    /// Nodes served in this step.
    pub served_now: Vec<u32>,
    /// δ_ht, s.
    pub hover_time: f64,
    /// δ_n, s.
    pub step_time: f64,
    /// Energy of this step, J.
    pub step_energy: f64,
    /// The move left the area and was cancelled.
    pub boundary_violation: bool,
    /// Elapsed mission time, s.
    pub elapsed_time: f64,
    /// Energy so far, J.
    pub energy: f64,
    /// n, steps taken.
    pub steps: u32,
    /// Nodes served so far.
    pub served_total: u32,
}

/// Metrics of one episode (MODEL §4).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EpisodeMetrics {
    /// All nodes served.
    pub completed: bool,
    /// Steps taken.
    pub steps: u32,
    /// Elapsed mission time at the end, s (the completion time when `completed`).
    pub completion_time: f64,
    /// Σ step energy, J.
    pub flight_energy: f64,
    /// Distance flown, m.
    pub path_length: f64,
    /// Cancelled moves.
    pub boundary_violations: u32,
    /// Share of served nodes whose service step had a LoS link (0 when none served).
    pub los_service_ratio: f64,
    /// Σ r_n.
    pub episode_return: f64,
    /// Nodes served.
    pub served: u32,
}

/// The state of one UAV mission.
#[derive(Clone, Debug)]
pub struct Lane {
    /// Fading and start-position generator, reseeded by every reset.
    rng: ChaCha8Rng,
    /// The seed of the current episode.
    seed: u64,
    status: LaneStatus,
    /// UAV position, m.
    x: f64,
    y: f64,
    /// ζ_n.
    zeta: f64,
    /// n.
    steps: u32,
    elapsed: f64,
    energy: f64,
    path_length: f64,
    violations: u32,
    served_count: u32,
    los_served: u32,
    episode_return: f64,
    /// c_k.
    served: Vec<bool>,
    /// b_k at the current position.
    covered: Vec<bool>,
    /// LoS flag per node at the current position.
    los: Vec<bool>,
    /// Linear SNR per node at the current position.
    snr: Vec<f64>,
    /// Nodes served by the last step (scratch, reused).
    served_now: Vec<u32>,
    /// Candidates of the serving step (scratch, reused).
    candidates: Vec<u32>,
    /// The last step's hover time, step time, step energy and boundary flag.
    last_hover: f64,
    last_step_time: f64,
    last_step_energy: f64,
    last_violation: bool,
}

impl Lane {
    /// A fresh lane for `world`; it must be reset before it is stepped.
    pub fn new(world: &World) -> Self {
        let k = world.num_nodes();
        Self {
            rng: ChaCha8Rng::seed_from_u64(0),
            seed: 0,
            status: LaneStatus::Fresh,
            x: 0.0,
            y: 0.0,
            zeta: 0.0,
            steps: 0,
            elapsed: 0.0,
            energy: 0.0,
            path_length: 0.0,
            violations: 0,
            served_count: 0,
            los_served: 0,
            episode_return: 0.0,
            served: vec![false; k],
            covered: vec![false; k],
            los: vec![false; k],
            snr: vec![0.0; k],
            served_now: Vec::with_capacity(k),
            candidates: Vec::with_capacity(k),
            last_hover: 0.0,
            last_step_time: 0.0,
            last_step_energy: 0.0,
            last_violation: false,
        }
    }

    /// The bytes one lane of a world with `k` nodes holds, the struct included: three flags and
    /// one SNR per node, and two scratch lists of node indices with room for every node. Equals
    /// [`Lane::heap_bytes`] of a lane before and after any number of steps (tested).
    pub fn estimated_bytes(k: usize) -> u64 {
        let per_node = 3 * size_of::<bool>() + size_of::<f64>() + 2 * size_of::<u32>();
        (size_of::<Self>() + k * per_node) as u64
    }

    /// The bytes this lane holds: the struct and its buffers' capacities.
    pub fn heap_bytes(&self) -> u64 {
        let flags = (self.served.capacity() + self.covered.capacity() + self.los.capacity())
            * size_of::<bool>();
        let lists = (self.served_now.capacity() + self.candidates.capacity()) * size_of::<u32>();
        (size_of::<Self>() + flags + self.snr.capacity() * size_of::<f64>() + lists) as u64
    }

    /// The life-cycle state.
    pub fn status(&self) -> LaneStatus {
        self.status
    }

    /// The seed of the current (or last) episode.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// UAV position, m.
    pub fn position(&self) -> (f64, f64) {
        (self.x, self.y)
    }

    /// Steps taken in this episode.
    pub fn steps(&self) -> u32 {
        self.steps
    }

    /// Starts an episode: a uniformly random start drawn from `seed`, one fading draw, c = 0, ζ = 0.
    pub fn reset(&mut self, world: &World, seed: u64) {
        self.rng = ChaCha8Rng::seed_from_u64(seed);
        self.seed = seed;
        self.status = LaneStatus::Running;
        let d = world.cfg.area_side;
        self.x = self.rng.random::<f64>() * d;
        self.y = self.rng.random::<f64>() * d;
        self.zeta = 0.0;
        self.steps = 0;
        self.elapsed = 0.0;
        self.energy = 0.0;
        self.path_length = 0.0;
        self.violations = 0;
        self.served_count = 0;
        self.los_served = 0;
        self.episode_return = 0.0;
        self.served.fill(false);
        self.served_now.clear();
        self.last_hover = 0.0;
        self.last_step_time = 0.0;
        self.last_step_energy = 0.0;
        self.last_violation = false;
        self.sense(world);
    }

    /// Draws fading and computes every node's LoS, SNR and coverage at the current position
    /// (MODEL §2; step order (2)).
    fn sense(&mut self, w: &World) {
        let h = w.cfg.altitude;
        let ch = &w.channel;
        for k in 0..w.k {
            let (nx, ny) = (w.node_x[k], w.node_y[k]);
            let (dx, dy) = (self.x - nx, self.y - ny);
            let d2 = dx * dx + dy * dy + w.altitude2;
            let los = w.grid.los(nx, ny, self.x, self.y, h);
            let h2 = ch.fading_power(&mut self.rng, los);
            let snr = ch.snr(d2, los, h2);
            self.los[k] = los;
            self.snr[k] = snr;
            self.covered[k] = snr >= ch.threshold;
        }
    }

    /// Checks an action without applying it: both components must be finite.
    pub fn check_action(theta: f32, v: f32) -> Result<(), &'static str> {
        if !theta.is_finite() {
            return Err("theta");
        }
        if !v.is_finite() {
            return Err("v");
        }
        Ok(())
    }

    /// Advances one step with heading `theta` (wrapped to [0, 2π)) and speed `v` (clipped to
    /// [0, v_max]). The lane must be running and the action finite (see [`Lane::check_action`]).
    pub fn step(&mut self, w: &World, theta: f32, v: f32) -> StepOutcome {
        debug_assert_eq!(self.status, LaneStatus::Running);
        let c = &w.cfg;
        // (1) Move; leaving the area cancels the move (MODEL §4).
        let theta = f64::from(theta).rem_euclid(std::f64::consts::TAU);
        let v = f64::from(v).clamp(0.0, c.max_speed);
        let m = c.flight_time * v;
        let (s, co) = theta.sin_cos();
        let (nx, ny) = (self.x + m * co, self.y + m * s);
        let inside = (0.0..=c.area_side).contains(&nx) && (0.0..=c.area_side).contains(&ny);
        let flown = if inside {
            self.x = nx;
            self.y = ny;
            self.path_length += m;
            v
        } else {
            self.violations += 1;
            0.0
        };
        // (2) Channel at the new position.
        self.sense(w);
        // (3) Serve at most K_up covered, unserved nodes, largest SNR first (MODEL §3).
        self.candidates.clear();
        self.candidates.extend(
            (0..w.k as u32).filter(|&k| self.covered[k as usize] && !self.served[k as usize]),
        );
        let cap = c.max_served_per_step as usize;
        if self.candidates.len() > cap {
            let snr = &self.snr;
            self.candidates.sort_unstable_by(|&a, &b| {
                snr[b as usize].total_cmp(&snr[a as usize]).then(a.cmp(&b))
            });
            self.candidates.truncate(cap);
        }
        // (4) Hover until the slowest served node has uploaded its file.
        let mut hover: f64 = 0.0;
        self.served_now.clear();
        for &k in &self.candidates {
            let ku = k as usize;
            self.served[ku] = true;
            self.los_served += u32::from(self.los[ku]);
            let rate = c.bandwidth * (1.0 + self.snr[ku]).log2();
            hover = hover.max(c.file_size_bits / (rate + c.rate_guard));
            self.served_now.push(k);
        }
        let newly = self.candidates.len() as u32;
        self.served_count += newly;
        // (5) Pheromone, time, energy, step count.
        let penalty = if inside { 0.0 } else { w.boundary_penalty };
        self.zeta += f64::from(newly) * c.kappa_cov - c.kappa_dis - penalty;
        let step_time = c.flight_time + hover;
        let step_energy =
            propulsion_power(&c.propulsion, flown) * c.flight_time + w.hover_power * hover;
        self.elapsed += step_time;
        self.energy += step_energy;
        self.steps += 1;
        self.last_hover = hover;
        self.last_step_time = step_time;
        self.last_step_energy = step_energy;
        self.last_violation = !inside;
        // (6) The end, and the reward.
        let terminated = self.served_count as usize == w.k;
        let truncated = !terminated && self.steps >= c.max_steps;
        let bonus = if terminated {
            f64::from(c.max_steps.saturating_sub(self.steps))
        } else {
            0.0
        };
        let reward = if c.reward_shaping {
            2.0 / (1.0 + (-self.zeta * w.zeta_scale).exp()) - 1.0 + bonus
        } else {
            bonus
        };
        self.episode_return += reward;
        if terminated || truncated {
            self.status = LaneStatus::Done;
        }
        StepOutcome {
            reward,
            terminated,
            truncated,
        }
    }

    /// Writes the observation `[b, c, x/D, y/D, ζ/(K κ_cov)]` into `out` (length 2K + 3).
    pub fn write_obs(&self, w: &World, out: &mut [f32]) {
        let k = w.k;
        debug_assert_eq!(out.len(), 2 * k + 3);
        let (b, rest) = out.split_at_mut(k);
        let (cc, tail) = rest.split_at_mut(k);
        for (o, &v) in b.iter_mut().zip(&self.covered) {
            *o = f32::from(u8::from(v));
        }
        for (o, &v) in cc.iter_mut().zip(&self.served) {
            *o = f32::from(u8::from(v));
        }
        let inv_d = 1.0 / w.cfg.area_side;
        tail[0] = (self.x * inv_d) as f32;
        tail[1] = (self.y * inv_d) as f32;
        tail[2] = (self.zeta * w.zeta_scale) as f32;
    }

    /// The observation as a new vector.
    pub fn obs(&self, w: &World) -> Vec<f32> {
        let mut out = vec![0.0; w.obs_dim()];
        self.write_obs(w, &mut out);
        out
    }

    /// The per-step info of the last step (or of the reset state).
    pub fn info(&self) -> StepInfo {
        StepInfo {
            x: self.x,
            y: self.y,
            pheromone: self.zeta,
            snr_db: self.snr.iter().map(|&s| lin_to_db(s) as f32).collect(),
            los: self.los.clone(),
            served_now: self.served_now.clone(),
            hover_time: self.last_hover,
            step_time: self.last_step_time,
            step_energy: self.last_step_energy,
            boundary_violation: self.last_violation,
            elapsed_time: self.elapsed,
            energy: self.energy,
            steps: self.steps,
            served_total: self.served_count,
        }
    }

    /// The metrics of the current episode so far (final once the lane is done).
    pub fn metrics(&self, w: &World) -> EpisodeMetrics {
        EpisodeMetrics {
            completed: self.served_count as usize == w.k,
            steps: self.steps,
            completion_time: self.elapsed,
            flight_energy: self.energy,
            path_length: self.path_length,
            boundary_violations: self.violations,
            los_service_ratio: if self.served_count == 0 {
                0.0
            } else {
                f64::from(self.los_served) / f64::from(self.served_count)
            },
            episode_return: self.episode_return,
            served: self.served_count,
        }
    }
}

/// One environment with its own world: the simplest way to drive the model.
///
/// ```
/// use uavdc_sim::{Env, ScenarioConfig};
/// let mut env = Env::new(ScenarioConfig::default()).unwrap();
/// let obs = env.reset(7);
/// assert_eq!(obs.len(), 53);
/// let out = env.step(0.5, 20.0).unwrap();
/// assert!(!out.terminated && !out.truncated);
/// assert_eq!(env.lane().steps(), 1);
/// ```
#[derive(Clone, Debug)]
pub struct Env {
    world: Arc<World>,
    lane: Lane,
}

impl Env {
    /// Builds the world of `cfg` and one fresh lane.
    pub fn new(cfg: crate::ScenarioConfig) -> Result<Self, crate::ConfigError> {
        Ok(Self::from_world(Arc::new(World::new(cfg)?)))
    }

    /// One fresh lane on a shared world.
    pub fn from_world(world: Arc<World>) -> Self {
        let lane = Lane::new(&world);
        Self { world, lane }
    }

    /// The world.
    pub fn world(&self) -> &World {
        &self.world
    }

    /// The lane state.
    pub fn lane(&self) -> &Lane {
        &self.lane
    }

    /// Starts an episode and returns its first observation.
    pub fn reset(&mut self, seed: u64) -> Vec<f32> {
        self.lane.reset(&self.world, seed);
        self.lane.obs(&self.world)
    }

    /// One step; errors (and changes nothing) on a non-finite action or a lane not running.
    pub fn step(&mut self, theta: f32, v: f32) -> Result<StepOutcome, SimError> {
        Lane::check_action(theta, v).map_err(|f| {
            SimError::invalid(
                f,
                format!(
                    "must be finite, got {}",
                    if f == "theta" { theta } else { v }
                ),
            )
        })?;
        match self.lane.status {
            LaneStatus::Running => Ok(self.lane.step(&self.world, theta, v)),
            LaneStatus::Fresh => Err(SimError::FailedPrecondition(
                "the environment has not been reset".into(),
            )),
            LaneStatus::Done => Err(SimError::FailedPrecondition(
                "the episode has ended; reset first".into(),
            )),
        }
    }

    /// The current observation.
    pub fn obs(&self) -> Vec<f32> {
        self.lane.obs(&self.world)
    }
}
