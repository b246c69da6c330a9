//! One environment of the decision process (MODEL §4, §8): the state of one mission (one UAV, or
//! a fleet of them) and the step that advances it. [`Lane`] holds only the per-episode state and
//! borrows the shared [`World`]; [`Env`] bundles both for single-environment use.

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

/// What a user can read about one UAV after the last step (MODEL §8).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct UavInfo {
    /// Position, m.
    pub x: f64,
    /// Position, m.
    pub y: f64,
    /// Altitude, m.
    pub altitude: f64,
    /// This UAV's own hover time δ_ht,m: the upload of its slowest served node, s.
    pub hover_time: f64,
    /// This UAV's energy in the last step, J.
    pub step_energy: f64,
    /// This UAV's energy so far, J.
    pub energy: f64,
    /// Nodes this UAV served in the last step.
    pub served_now: Vec<u32>,
    /// Its move was cancelled (it would have left the area or come too close to another UAV).
    pub boundary_violation: bool,
    /// Its own pheromone ζ_m: the lane's ζ counting only the nodes this UAV served and its own
    /// cancelled moves (MODEL §8, per-UAV credit); the lane's ζ with one UAV.
    pub pheromone: f64,
    /// Its credit for the last step: the reward of §4 with its own ζ_m (the completion bonus is
    /// the fleet's); the lane's reward, bit for bit, with one UAV. 0 at the reset state.
    pub credit: f64,
}

/// What a user can read about the last step (MODEL §4, per-step info). With a fleet, the
/// position is the first UAV's, the per-node SNR and LoS are those of each node's best link in the
/// fleet, and time, energy and violations are the fleet's; `uavs` holds each UAV's own.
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
    /// δ_ht, s (the fleet's: max over its UAVs).
    pub hover_time: f64,
    /// δ_n, s.
    pub step_time: f64,
    /// Energy of this step, J (the fleet's).
    pub step_energy: f64,
    /// The move left the area and was cancelled (any UAV's).
    pub boundary_violation: bool,
    /// Elapsed mission time, s.
    pub elapsed_time: f64,
    /// Energy so far, J (the fleet's).
    pub energy: f64,
    /// n, steps taken.
    pub steps: u32,
    /// Nodes served so far.
    pub served_total: u32,
    /// Every UAV, in order.
    pub uavs: Vec<UavInfo>,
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
    /// Σ step energy, J (the whole fleet's).
    pub flight_energy: f64,
    /// Distance flown, m (summed over the fleet; 3D with altitude control).
    pub path_length: f64,
    /// Cancelled moves (summed over the fleet).
    pub boundary_violations: u32,
    /// Share of served nodes whose service step had a LoS link (0 when none served).
    pub los_service_ratio: f64,
    /// Σ r_n.
    pub episode_return: f64,
    /// Nodes served.
    pub served: u32,
}

/// One UAV of a lane.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Uav {
    /// Position, m.
    x: f64,
    y: f64,
    /// Altitude, m.
    h: f64,
    /// Energy so far, J.
    energy: f64,
    /// Distance flown so far, m.
    path_length: f64,
    /// The last step's hover time and energy, and whether its move was cancelled.
    last_hover: f64,
    last_energy: f64,
    last_violation: bool,
    /// Its own pheromone ζ_m and the last step's credit (MODEL §8).
    zeta: f64,
    last_credit: f64,
}

/// One UAV's move within a step, before it is applied.
#[derive(Clone, Copy, Debug, Default)]
struct Move {
    /// Where the move ends, m.
    x: f64,
    y: f64,
    h: f64,
    /// Horizontal speed flown (clipped) and horizontal distance, m/s and m.
    v: f64,
    dist: f64,
    /// Altitude change, m.
    dz: f64,
    /// Not cancelled.
    ok: bool,
}

/// The state of one mission: a lane of M UAVs (one in the paper's model).
#[derive(Clone, Debug)]
pub struct Lane {
    /// Fading and start-position generator, reseeded by every reset.
    rng: ChaCha8Rng,
    /// The seed of the current episode.
    seed: u64,
    status: LaneStatus,
    /// The fleet.
    uavs: Vec<Uav>,
    /// ζ_n.
    zeta: f64,
    /// n.
    steps: u32,
    elapsed: f64,
    energy: f64,
    violations: u32,
    served_count: u32,
    los_served: u32,
    episode_return: f64,
    /// c_k.
    served: Vec<bool>,
    /// b_k at the current positions: covered by any UAV.
    covered: Vec<bool>,
    /// LoS flag per link, `[uav][node]`.
    los: Vec<bool>,
    /// Linear SNR per link, `[uav][node]`.
    snr: Vec<f64>,
    /// Nodes served by the last step and the UAV that served each (scratch, reused).
    served_now: Vec<u32>,
    served_by: Vec<u32>,
    /// Candidate links `uav·K + node` of the serving step (scratch, reused).
    candidates: Vec<u32>,
    /// Nodes taken per UAV in the serving step (scratch, reused).
    load: Vec<u32>,
    /// The fleet's moves of the current step (scratch, reused).
    moves: Vec<Move>,
    /// The last step's duration, δ_ft plus the fleet's hover time.
    last_step_time: f64,
}

impl Lane {
    /// A fresh lane for `world`; it must be reset before it is stepped.
    pub fn new(world: &World) -> Self {
        let (k, m) = (world.num_nodes(), world.num_uavs());
        Self {
            rng: ChaCha8Rng::seed_from_u64(0),
            seed: 0,
            status: LaneStatus::Fresh,
            uavs: vec![Uav::default(); m],
            zeta: 0.0,
            steps: 0,
            elapsed: 0.0,
            energy: 0.0,
            violations: 0,
            served_count: 0,
            los_served: 0,
            episode_return: 0.0,
            served: vec![false; k],
            covered: vec![false; k],
            los: vec![false; m * k],
            snr: vec![0.0; m * k],
            served_now: Vec::with_capacity(k),
            served_by: Vec::with_capacity(k),
            candidates: Vec::with_capacity(m * k),
            load: vec![0; m],
            moves: Vec::with_capacity(m),
            last_step_time: 0.0,
        }
    }

    /// The bytes one lane of a world with `k` nodes and `m` UAVs holds, the struct included: two
    /// flags per node, a LoS flag, an SNR and a candidate slot per link, two lists of node indices
    /// with room for every node, and each UAV's state, move and load. Equals
    /// [`Lane::heap_bytes`] of a lane before and after any number of steps (tested).
    pub fn estimated_bytes(k: usize, m: usize) -> u64 {
        let per_node = 2 * size_of::<bool>() + 2 * size_of::<u32>();
        let per_link = size_of::<bool>() + size_of::<f64>() + size_of::<u32>();
        let per_uav = size_of::<Uav>() + size_of::<Move>() + size_of::<u32>();
        (size_of::<Self>() + k * per_node + m * k * per_link + m * per_uav) as u64
    }

    /// The bytes this lane holds: the struct and its buffers' capacities.
    pub fn heap_bytes(&self) -> u64 {
        let flags = (self.served.capacity() + self.covered.capacity() + self.los.capacity())
            * size_of::<bool>();
        let lists = (self.served_now.capacity()
            + self.served_by.capacity()
            + self.candidates.capacity()
            + self.load.capacity())
            * size_of::<u32>();
        let fleet =
            self.uavs.capacity() * size_of::<Uav>() + self.moves.capacity() * size_of::<Move>();
        (size_of::<Self>() + flags + self.snr.capacity() * size_of::<f64>() + lists + fleet) as u64
    }

    /// The life-cycle state.
    pub fn status(&self) -> LaneStatus {
        self.status
    }

    /// The seed of the current (or last) episode.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// The (first) UAV's position, m.
    pub fn position(&self) -> (f64, f64) {
        (self.uavs[0].x, self.uavs[0].y)
    }

    /// Every UAV's position and altitude `(x, y, h)`, m, in order.
    pub fn uav_positions(&self) -> impl ExactSizeIterator<Item = (f64, f64, f64)> + '_ {
        self.uavs.iter().map(|u| (u.x, u.y, u.h))
    }

    /// Puts UAV `u` at `(x, y, h)` and senses again there (tests only).
    #[cfg(test)]
    pub(crate) fn place(&mut self, w: &World, u: usize, (x, y, h): (f64, f64, f64)) {
        let uav = &mut self.uavs[u];
        (uav.x, uav.y, uav.h) = (x, y, h);
        self.sense(w);
    }

    /// Steps taken in this episode.
    pub fn steps(&self) -> u32 {
        self.steps
    }

    /// Starts an episode: uniformly random starts drawn from `seed` (x then y, UAV by UAV) at the
    /// scenario's altitude, one fading draw, c = 0, ζ = 0.
    pub fn reset(&mut self, world: &World, seed: u64) {
        self.rng = ChaCha8Rng::seed_from_u64(seed);
        self.seed = seed;
        self.status = LaneStatus::Running;
        let d = world.cfg.area_side;
        for u in &mut self.uavs {
            let x = self.rng.random::<f64>() * d;
            let y = self.rng.random::<f64>() * d;
            *u = Uav {
                x,
                y,
                h: world.cfg.altitude,
                ..Uav::default()
            };
        }
        self.zeta = 0.0;
        self.steps = 0;
        self.elapsed = 0.0;
        self.energy = 0.0;
        self.violations = 0;
        self.served_count = 0;
        self.los_served = 0;
        self.episode_return = 0.0;
        self.served.fill(false);
        self.served_now.clear();
        self.served_by.clear();
        self.last_step_time = 0.0;
        self.sense(world);
    }

    /// Draws fading and computes every link's LoS and SNR and every node's coverage at the
    /// current positions, UAV by UAV and node by node (MODEL §2; step order (2)).
    fn sense(&mut self, w: &World) {
        let ch = &w.channel;
        for (u, uav) in self.uavs.iter().enumerate() {
            let h = uav.h;
            let h2 = h * h;
            for k in 0..w.k {
                let (nx, ny) = (w.node_x[k], w.node_y[k]);
                let (dx, dy) = (uav.x - nx, uav.y - ny);
                let d2 = dx * dx + dy * dy + h2;
                let los = w.grid.los(nx, ny, uav.x, uav.y, h);
                let fading = ch.fading_power(&mut self.rng, los);
                let snr = ch.snr(d2, los, fading);
                let i = u * w.k + k;
                self.los[i] = los;
                self.snr[i] = snr;
                // The first UAV sets b_k, the others add theirs.
                let covered = snr >= ch.threshold;
                self.covered[k] = covered || (u > 0 && self.covered[k]);
            }
        }
    }

    /// Proposes every UAV's move of `action` (headings wrapped to [0, 2π), speeds clipped to
    /// [0, v_max], altitudes clipped to [h_min, h_max] and reached at the climb rate) and cancels
    /// those that leave the area or break the separation (MODEL §4, §8).
    fn plan_moves(&mut self, w: &World, action: &[f32]) {
        let c = &w.cfg;
        let per = c.uav_action_dim();
        let (lo, hi) = w.altitude_range;
        self.moves.clear();
        for (u, a) in self.uavs.iter().zip(action.chunks_exact(per)) {
            let theta = f64::from(a[0]).rem_euclid(std::f64::consts::TAU);
            let v = f64::from(a[1]).clamp(0.0, c.max_speed);
            let dist = c.flight_time * v;
            let (s, co) = theta.sin_cos();
            let (x, y) = (u.x + dist * co, u.y + dist * s);
            let dz = if c.altitude_control {
                (f64::from(a[2]).clamp(lo, hi) - u.h).clamp(-w.max_climb, w.max_climb)
            } else {
                0.0
            };
            let ok = (0.0..=c.area_side).contains(&x) && (0.0..=c.area_side).contains(&y);
            self.moves.push(Move {
                x,
                y,
                h: u.h + dz,
                v,
                dist,
                dz,
                ok,
            });
        }
        if let Some(sep) = c.min_separation {
            separate(&self.uavs, &mut self.moves, sep * sep);
        }
    }

    /// Advances one step with `action`: `[θ, v]` (or `[θ, v, h]` with altitude control) per UAV,
    /// in UAV order (see [`World::action_layout`]). The lane must be running and the action valid
    /// (see [`World::check_action`]).
    pub fn step(&mut self, w: &World, action: &[f32]) -> StepOutcome {
        debug_assert_eq!(self.status, LaneStatus::Running);
        debug_assert!(w.check_action(action).is_ok());
        let c = &w.cfg;
        // (1) Move; leaving the area (or the separation) cancels a UAV's move (MODEL §4, §8).
        self.plan_moves(w, action);
        let mut violations = 0u32;
        for (u, mv) in self.uavs.iter_mut().zip(&self.moves) {
            u.last_violation = !mv.ok;
            if mv.ok {
                u.x = mv.x;
                u.y = mv.y;
                u.h = mv.h;
                u.path_length += if mv.dz == 0.0 {
                    mv.dist
                } else {
                    mv.dist.hypot(mv.dz)
                };
            } else {
                violations += 1;
            }
        }
        self.violations += violations;
        // (2) Channel at the new positions.
        self.sense(w);
        // (3) Serve (MODEL §3, §8).
        self.serve(w);
        // (4) Hover until the slowest served node of the fleet has uploaded its file.
        let hover = self.fleet_hover();
        let newly = self.served_now.len() as u32;
        self.served_count += newly;
        // (5) Pheromone, time, energy, step count.
        let penalty = w.boundary_penalty * f64::from(violations);
        self.zeta += f64::from(newly) * c.kappa_cov - c.kappa_dis - penalty;
        // Each UAV's own ζ_m: its nodes, its cancelled move (with one UAV the lane's sum, term
        // for term).
        for (u, uav) in self.uavs.iter_mut().enumerate() {
            let own = self
                .served_by
                .iter()
                .filter(|&&by| by as usize == u)
                .count() as u32;
            let penalty = w.boundary_penalty * f64::from(u32::from(uav.last_violation));
            uav.zeta += f64::from(own) * c.kappa_cov - c.kappa_dis - penalty;
        }
        let step_time = c.flight_time + hover;
        let mut step_energy = 0.0;
        for (u, mv) in self.uavs.iter_mut().zip(&self.moves) {
            let (v, dz) = if mv.ok { (mv.v, mv.dz) } else { (0.0, 0.0) };
            let mut flight = propulsion_power(&c.propulsion, v) * c.flight_time;
            if c.altitude_control {
                flight += c.propulsion.weight * dz.max(0.0);
            }
            let e = flight + w.hover_power * hover;
            u.last_energy = e;
            u.energy += e;
            step_energy += e;
        }
        self.elapsed += step_time;
        self.energy += step_energy;
        self.steps += 1;
        self.last_step_time = step_time;
        // (6) The end, and the reward.
        let terminated = self.served_count as usize == w.k;
        let truncated = !terminated && self.steps >= c.max_steps;
        let bonus = if terminated {
            f64::from(c.max_steps.saturating_sub(self.steps))
        } else {
            0.0
        };
        let shaped = |zeta: f64| {
            if c.reward_shaping {
                2.0 / (1.0 + (-zeta * w.zeta_scale).exp()) - 1.0 + bonus
            } else {
                bonus
            }
        };
        let reward = shaped(self.zeta);
        for u in &mut self.uavs {
            u.last_credit = shaped(u.zeta);
        }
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

    /// The fleet's hover time of the last step: its slowest UAV's (0 before the first step).
    fn fleet_hover(&self) -> f64 {
        self.uavs.iter().fold(0.0, |h: f64, u| h.max(u.last_hover))
    }

    /// Assigns covered, unserved nodes to UAVs: each node to at most one UAV, each UAV at most
    /// K_up nodes. When every candidate link can be served it is, in node order; otherwise the
    /// links are taken largest SNR first across the fleet (ties: lower node, then lower UAV) while
    /// both ends are free (MODEL §3, §8). Sets each UAV's hover time: the upload of its slowest
    /// node.
    fn serve(&mut self, w: &World) {
        let (k, thr) = (w.k, w.channel.threshold);
        let cap = w.cfg.max_served_per_step;
        self.candidates.clear();
        self.load.fill(0);
        for node in 0..k {
            if self.served[node] {
                continue;
            }
            for u in 0..self.uavs.len() {
                let i = u * k + node;
                if self.snr[i] >= thr {
                    self.candidates.push(i as u32);
                    self.load[u] += 1;
                }
            }
        }
        // A node listed twice (only possible with several UAVs) is in adjacent slots.
        let must_choose = self.load.iter().any(|&l| l > cap)
            || (self.uavs.len() > 1
                && self
                    .candidates
                    .windows(2)
                    .any(|p| p[0] as usize % k == p[1] as usize % k));
        if must_choose {
            let snr = &self.snr;
            self.candidates.sort_unstable_by(|&a, &b| {
                let (a, b) = (a as usize, b as usize);
                snr[b]
                    .total_cmp(&snr[a])
                    .then((a % k).cmp(&(b % k)))
                    .then(a.cmp(&b))
            });
        }
        self.load.fill(0);
        self.served_now.clear();
        self.served_by.clear();
        for u in &mut self.uavs {
            u.last_hover = 0.0;
        }
        let c = &w.cfg;
        for &i in &self.candidates {
            let (u, node) = (i as usize / k, i as usize % k);
            if self.served[node] || self.load[u] >= cap {
                continue;
            }
            self.served[node] = true;
            self.load[u] += 1;
            self.los_served += u32::from(self.los[i as usize]);
            let uav = &mut self.uavs[u];
            uav.last_hover = uav.last_hover.max(c.upload_time(self.snr[i as usize]));
            self.served_now.push(node as u32);
            self.served_by.push(u as u32);
        }
    }

    /// Writes the observation `[b, c, (x/D, y/D[, h/h_max]) per UAV, ζ/(K κ_cov)]` into `out`
    /// (length [`World::obs_dim`]; `[b, c, x/D, y/D, ζ/(K κ_cov)]` in the paper's model).
    pub fn write_obs(&self, w: &World, out: &mut [f32]) {
        let k = w.k;
        debug_assert_eq!(out.len(), w.obs_dim());
        let (b, rest) = out.split_at_mut(k);
        let (cc, tail) = rest.split_at_mut(k);
        for (o, &v) in b.iter_mut().zip(&self.covered) {
            *o = f32::from(u8::from(v));
        }
        for (o, &v) in cc.iter_mut().zip(&self.served) {
            *o = f32::from(u8::from(v));
        }
        let inv_d = 1.0 / w.cfg.area_side;
        let per = w.cfg.uav_obs_dim();
        for (o, u) in tail.chunks_exact_mut(per).zip(&self.uavs) {
            o[0] = (u.x * inv_d) as f32;
            o[1] = (u.y * inv_d) as f32;
            if w.cfg.altitude_control {
                o[2] = (u.h / w.altitude_range.1) as f32;
            }
        }
        tail[tail.len() - 1] = (self.zeta * w.zeta_scale) as f32;
    }

    /// The observation as a new vector.
    pub fn obs(&self, w: &World) -> Vec<f32> {
        let mut out = vec![0.0; w.obs_dim()];
        self.write_obs(w, &mut out);
        out
    }

    /// The per-step info of the last step (or of the reset state).
    pub fn info(&self) -> StepInfo {
        let m = self.uavs.len();
        let k = self.served.len();
        // Each node's best link in the fleet (the first UAV's on ties).
        let best = |node: usize| {
            (1..m).fold(node, |b, u| {
                let i = u * k + node;
                if self.snr[i] > self.snr[b] { i } else { b }
            })
        };
        let uavs = self
            .uavs
            .iter()
            .enumerate()
            .map(|(u, s)| UavInfo {
                x: s.x,
                y: s.y,
                altitude: s.h,
                hover_time: s.last_hover,
                step_energy: s.last_energy,
                energy: s.energy,
                served_now: self
                    .served_now
                    .iter()
                    .zip(&self.served_by)
                    .filter(|&(_, &by)| by as usize == u)
                    .map(|(&n, _)| n)
                    .collect(),
                boundary_violation: s.last_violation,
                pheromone: s.zeta,
                credit: s.last_credit,
            })
            .collect();
        StepInfo {
            x: self.uavs[0].x,
            y: self.uavs[0].y,
            pheromone: self.zeta,
            snr_db: (0..k)
                .map(|n| lin_to_db(self.snr[best(n)]) as f32)
                .collect(),
            los: (0..k).map(|n| self.los[best(n)]).collect(),
            served_now: self.served_now.clone(),
            hover_time: self.fleet_hover(),
            step_time: self.last_step_time,
            step_energy: self.uavs.iter().map(|u| u.last_energy).sum(),
            boundary_violation: self.uavs.iter().any(|u| u.last_violation),
            elapsed_time: self.elapsed,
            energy: self.energy,
            steps: self.steps,
            served_total: self.served_count,
            uavs,
        }
    }

    /// The metrics of the current episode so far (final once the lane is done).
    pub fn metrics(&self, w: &World) -> EpisodeMetrics {
        EpisodeMetrics {
            completed: self.served_count as usize == w.k,
            steps: self.steps,
            completion_time: self.elapsed,
            flight_energy: self.energy,
            path_length: self.uavs.iter().map(|u| u.path_length).sum(),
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

/// Cancels moves until no two UAVs end closer than the separation (`sep2`, squared, m²) and
/// closer than they were: in each such pair, the moves of the UAVs that moved are cancelled (one
/// that stays where it was is not at fault), pair by pair in UAV order, and the check repeats
/// with the cancelled UAVs where they were (MODEL §8). It ends because every pass but the last
/// cancels a move, and two UAVs that both stay never conflict.
fn separate(uavs: &[Uav], moves: &mut [Move], sep2: f64) {
    let was = |u: &Uav| (u.x, u.y, u.h);
    let at = |u: &Uav, mv: &Move| if mv.ok { (mv.x, mv.y, mv.h) } else { was(u) };
    let d2 = |a: (f64, f64, f64), b: (f64, f64, f64)| {
        let (dx, dy, dz) = (a.0 - b.0, a.1 - b.1, a.2 - b.2);
        dx * dx + dy * dy + dz * dz
    };
    loop {
        let mut changed = false;
        for i in 0..uavs.len() {
            for j in i + 1..uavs.len() {
                let (a, b) = (at(&uavs[i], &moves[i]), at(&uavs[j], &moves[j]));
                let now = d2(a, b);
                if now < sep2 && now < d2(was(&uavs[i]), was(&uavs[j])) {
                    for (u, p) in [(i, a), (j, b)] {
                        if p != was(&uavs[u]) {
                            moves[u].ok = false;
                        }
                    }
                    changed = true;
                }
            }
        }
        if !changed {
            return;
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
/// let out = env.step(&[0.5, 20.0]).unwrap();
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

    /// One step with `action` (see [`Lane::step`]); errors (and changes nothing) on an invalid
    /// action (the field names the component, e.g. `action[1]`) or a lane not running.
    pub fn step(&mut self, action: &[f32]) -> Result<StepOutcome, SimError> {
        self.world.check_action(action).map_err(|e| {
            let field = e.index.map_or("action".into(), |i| format!("action[{i}]"));
            SimError::invalid(field, format!("{} {}", e.component, e.problem))
        })?;
        match self.lane.status {
            LaneStatus::Running => Ok(self.lane.step(&self.world, action)),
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
