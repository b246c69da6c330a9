//! The non-learning baselines of MODEL §6 and the Oracle, as [`Policy`]s driving the same gRPC
//! environment as TD3 and evaluated by the same protocol.
//!
//! - [`Scan`]: a lawn-mower track from the lower-left to the upper-left corner covering the area,
//!   strips spaced by the LoS coverage radius; flown at v_max after flying to its start.
//! - [`Aco`]: ant-colony optimisation (pheromone matrix, evaporation, elitist deposit, 2-opt on each
//!   iteration's best ant) of the shortest open tour over the nodes from the UAV's start; the UAV
//!   flies to every node in that order at v_max, served or not.
//! - [`Rrt`]: the ACO order, each leg planned by a rapidly-exploring random tree in the flight plane
//!   (buildings at least as tall as the altitude are obstacles), dropping nodes served meanwhile.
//! - [`Greedy`]: towards the nearest unserved node at every step (knows the node positions).
//! - [`Oracle`]: the yardstick; knows the map, the nodes and the mean channel (|h̃|² = 1), plans
//!   a covering tour over candidate points (generalised TSP with dynamic programming for the
//!   points, 2-opt and or-opt for the order, nodes covered on the way dropped) and flies it.
//!
//! With a fleet (MODEL §8) every planner shares the work out between the UAVs, and with one UAV
//! each flies exactly as above:
//! - Scan cuts the area into M horizontal bands, each flown like the whole area's track, a band
//!   to each UAV so that the longest flight to a band's start is shortest.
//! - ACO and RRT split the ACO tour into M parts of balanced flight (route first, split second:
//!   [`split_tour`]) and order each part again by ACO from its UAV's start; each UAV flies its
//!   part, RRT dropping nodes any UAV served.
//! - Greedy sends every UAV to the nearest unserved node no other UAV heads for
//!   ([`distinct_goals`]).
//! - The Oracle splits its node set the same way ([`split_tour`] over a 2-opt tour) and plans one
//!   covering tour per UAV over its part, again at every step.
//!
//! With altitude control they hold the scenario's altitude (where every episode starts). None plans
//! around `min_separation`: a move it cancels is tried again at the next step.
//!
//! All are seeded and deterministic; every parameter comes from [`BaselineConfig`].

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use uavdc_sim::{ScenarioConfig, World};

use crate::eval::Policy;

/// Parameters of the baselines.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BaselineConfig {
    /// Seed of ACO and RRT.
    pub seed: u64,
    /// ACO: ants per iteration.
    pub aco_ants: usize,
    /// ACO: iterations.
    pub aco_iterations: usize,
    /// ACO: pheromone exponent α.
    pub aco_alpha: f64,
    /// ACO: heuristic (1/distance) exponent β.
    pub aco_beta: f64,
    /// ACO: evaporation rate ρ.
    pub aco_evaporation: f64,
    /// RRT: probability of sampling the goal.
    pub rrt_goal_bias: f64,
    /// RRT: most samples per leg.
    pub rrt_max_samples: usize,
    /// Scan: strip spacing as a multiple of the LoS coverage radius (1: every point within r/2
    /// of the track, so nodes whose LoS is cut at longer range are still passed close by).
    pub scan_spacing: f64,
    /// Oracle: spacing of the candidate grid, m.
    pub oracle_grid: f64,
    /// Oracle: mean-channel SNR margin over the threshold a candidate point must have, dB.
    pub oracle_margin_db: f64,
    /// Oracle: most rounds of point choice, order search and dropping per plan.
    pub oracle_rounds: usize,
}

impl Default for BaselineConfig {
    fn default() -> Self {
        Self {
            seed: 0,
            aco_ants: 20,
            aco_iterations: 100,
            aco_alpha: 1.0,
            aco_beta: 3.0,
            aco_evaporation: 0.1,
            rrt_goal_bias: 0.1,
            rrt_max_samples: 5000,
            scan_spacing: 1.0,
            oracle_grid: 10.0,
            oracle_margin_db: 1.0,
            oracle_rounds: 6,
        }
    }
}

type P2 = [f64; 2];

fn dist(a: P2, b: P2) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// What a planner knows about the scenario.
#[derive(Clone, Debug)]
struct Geometry {
    side: f64,
    nodes: Vec<P2>,
    /// Longest move of one step, v_max·δ_ft.
    step: f64,
    v_max: f64,
    flight_time: f64,
    /// M, the UAVs of a lane.
    uavs: usize,
    /// Observation values per UAV: `x/D, y/D`, and `h/h_max` with altitude control.
    stride: usize,
    /// With altitude control, the altitude every UAV asks for: the scenario's `altitude`, where
    /// each episode starts.
    hold: Option<f32>,
}

impl Geometry {
    fn new(cfg: &ScenarioConfig, world: &World) -> Self {
        Self {
            side: cfg.area_side,
            nodes: world.map.nodes.iter().map(|p| [p.x, p.y]).collect(),
            step: cfg.max_speed * cfg.flight_time,
            v_max: cfg.max_speed,
            flight_time: cfg.flight_time,
            uavs: cfg.num_uavs.max(1) as usize,
            stride: cfg.uav_obs_dim(),
            hold: cfg.altitude_control.then_some(cfg.altitude as f32),
        }
    }

    /// Every UAV's position and the served flags of a lane's observation.
    fn read(&self, obs: &[f32]) -> (Vec<P2>, Vec<bool>) {
        let k = self.nodes.len();
        let pos = (0..self.uavs)
            .map(|m| {
                let i = 2 * k + m * self.stride;
                [
                    f64::from(obs[i]) * self.side,
                    f64::from(obs[i + 1]) * self.side,
                ]
            })
            .collect();
        (pos, obs[k..2 * k].iter().map(|&c| c > 0.5).collect())
    }

    /// Where the state of UAV `m` of `lane` is kept in the planners' per-UAV queues.
    fn slot(&self, lane: usize, m: usize) -> usize {
        lane * self.uavs + m
    }

    /// A lane's action from every UAV's `[θ, v]`, each followed by the held altitude with
    /// altitude control.
    fn action(&self, moves: &[[f32; 2]]) -> Vec<f32> {
        let mut a = Vec::with_capacity(moves.len() * 3);
        for &[theta, v] in moves {
            a.extend([theta, v]);
            a.extend(self.hold);
        }
        a
    }

    /// `[θ, v]` towards `to`, landing on it when it is within one move.
    fn towards(&self, from: P2, to: P2) -> [f32; 2] {
        let d = dist(from, to);
        if d < 1e-3 {
            return [0.0, 0.0];
        }
        let theta = (to[1] - from[1])
            .atan2(to[0] - from[0])
            .rem_euclid(std::f64::consts::TAU);
        [theta as f32, (d / self.flight_time).min(self.v_max) as f32]
    }
}

/// Per-UAV waypoint queues (indexed by [`Geometry::slot`]), shared by the planners that fly
/// fixed paths.
#[derive(Clone, Debug, Default)]
struct Waypoints {
    slots: Vec<Vec<P2>>,
}

impl Waypoints {
    fn set(&mut self, slot: usize, path: Vec<P2>) {
        if self.slots.len() <= slot {
            self.slots.resize(slot + 1, Vec::new());
        }
        // Stored reversed: the next waypoint is the last element.
        self.slots[slot] = path.into_iter().rev().collect();
    }

    /// The next waypoint after dropping those already reached (within `tol`).
    fn next(&mut self, slot: usize, pos: P2, tol: f64) -> Option<P2> {
        let q = self.slots.get_mut(slot)?;
        while let Some(&w) = q.last() {
            if dist(w, pos) <= tol {
                q.pop();
            } else {
                return Some(w);
            }
        }
        None
    }
}

/// Per-UAV visiting orders from ACO (indexed by [`Geometry::slot`]), shared by the planners that
/// drop served nodes.
#[derive(Debug)]
struct VisitOrder {
    cfg: BaselineConfig,
    rng: ChaCha8Rng,
    /// Per UAV: the nodes left to visit, next one last.
    slots: Vec<Vec<usize>>,
}

impl VisitOrder {
    fn new(cfg: &BaselineConfig) -> Self {
        Self {
            cfg: cfg.clone(),
            rng: ChaCha8Rng::seed_from_u64(cfg.seed),
            slots: Vec::new(),
        }
    }

    /// Plans the orders of a lane's UAVs, which start at `starts`: one UAV flies the ACO tour
    /// over `nodes`; a fleet splits that tour ([`split_tour`]) and each UAV flies the ACO tour of
    /// its part from its own start. Returns every UAV's order.
    fn plan(&mut self, lane: usize, starts: &[P2], nodes: &[P2]) -> Vec<Vec<usize>> {
        let m = starts.len();
        let tour = aco_tour(starts[0], nodes, &self.cfg, &mut self.rng);
        let parts = if m == 1 {
            vec![tour]
        } else {
            split_tour(starts, nodes, &tour)
                .into_iter()
                .zip(starts)
                .map(|(part, &start)| {
                    let pts: Vec<P2> = part.iter().map(|&i| nodes[i]).collect();
                    aco_tour(start, &pts, &self.cfg, &mut self.rng)
                        .into_iter()
                        .map(|j| part[j])
                        .collect()
                })
                .collect()
        };
        if self.slots.len() < (lane + 1) * m {
            self.slots.resize((lane + 1) * m, Vec::new());
        }
        for (u, order) in parts.iter().enumerate() {
            self.slots[lane * m + u] = order.iter().rev().copied().collect();
        }
        parts
    }

    /// The next node of a UAV's order that is not served yet (served ones are dropped).
    fn next_unserved(&mut self, slot: usize, served: &[bool]) -> Option<usize> {
        let order = self.slots.get_mut(slot)?;
        while order.last().is_some_and(|&k| served[k]) {
            order.pop();
        }
        order.last().copied()
    }

    /// Removes and returns that node.
    fn pop_unserved(&mut self, slot: usize, served: &[bool]) -> Option<usize> {
        let next = self.next_unserved(slot, served)?;
        self.slots[slot].pop();
        Some(next)
    }
}

/// The most UAVs whose every order [`split_tour`] and the band assignment of [`Scan`] try; larger
/// fleets take one order chosen greedily.
const MAX_PERMUTED: usize = 6;

/// Every permutation of `0..m`, in lexicographic order.
fn permutations(m: usize) -> Vec<Vec<usize>> {
    let mut p: Vec<usize> = (0..m).collect();
    let mut out = vec![p.clone()];
    while let Some(i) = (1..m).rev().find(|&i| p[i - 1] < p[i]) {
        let j = (i..m).rev().find(|&j| p[j] > p[i - 1]).unwrap_or(i);
        p.swap(i - 1, j);
        p[i..].reverse();
        out.push(p.clone());
    }
    out
}

/// Splits the open tour `order` over `pts` into one contiguous part per UAV (an mTSP heuristic:
/// route first, split second). A UAV flies from its start in `starts` to the nearer end of its
/// part and along it; the split and the UAVs' order along the tour are those whose longest such
/// flight is shortest (dynamic programming over the cuts, for every order of up to
/// [`MAX_PERMUTED`] UAVs; a larger fleet in the order of the tour position of each UAV's nearest
/// node). Returns each UAV's part, in flying order from the end it reaches first; a part may be
/// empty. With one UAV the part is `order`.
pub fn split_tour(starts: &[P2], pts: &[P2], order: &[usize]) -> Vec<Vec<usize>> {
    let (m, n) = (starts.len(), order.len());
    if m <= 1 {
        return vec![order.to_vec(); m];
    }
    // prefix[i]: the tour's length from order[0] to order[i].
    let mut prefix = vec![0.0; n];
    for i in 1..n {
        prefix[i] = prefix[i - 1] + dist(pts[order[i - 1]], pts[order[i]]);
    }
    // UAV u over order[i..j].
    let flight = |u: usize, i: usize, j: usize| {
        if i == j {
            0.0
        } else {
            prefix[j - 1] - prefix[i]
                + dist(starts[u], pts[order[i]]).min(dist(starts[u], pts[order[j - 1]]))
        }
    };
    let orders = if m <= MAX_PERMUTED {
        permutations(m)
    } else {
        let nearest = |u: usize| {
            (0..n)
                .min_by(|&a, &b| {
                    dist(starts[u], pts[order[a]]).total_cmp(&dist(starts[u], pts[order[b]]))
                })
                .unwrap_or(0)
        };
        let mut by_tour: Vec<usize> = (0..m).collect();
        by_tour.sort_by_key(|&u| nearest(u));
        vec![by_tour]
    };
    let mut best: Option<(f64, Vec<usize>, Vec<usize>)> = None;
    for uavs in orders {
        // f[t][j]: the shortest longest flight of the first t UAVs over order[..j]; cut[t][j]
        // where the t-th one's part starts.
        let mut f = vec![vec![f64::INFINITY; n + 1]; m + 1];
        let mut cut = vec![vec![0; n + 1]; m + 1];
        f[0][0] = 0.0;
        for t in 0..m {
            for j in 0..=n {
                for i in 0..=j {
                    let c = f[t][i].max(flight(uavs[t], i, j));
                    if c < f[t + 1][j] {
                        f[t + 1][j] = c;
                        cut[t + 1][j] = i;
                    }
                }
            }
        }
        if best.as_ref().is_none_or(|b| f[m][n] < b.0) {
            let mut cuts = vec![n; m + 1];
            for t in (1..=m).rev() {
                cuts[t - 1] = cut[t][cuts[t]];
            }
            best = Some((f[m][n], uavs, cuts));
        }
    }
    let mut parts = vec![Vec::new(); m];
    if let Some((_, uavs, cuts)) = best {
        for (t, &u) in uavs.iter().enumerate() {
            let mut part = order[cuts[t]..cuts[t + 1]].to_vec();
            if let (Some(&a), Some(&b)) = (part.first(), part.last())
                && dist(starts[u], pts[b]) < dist(starts[u], pts[a])
            {
                part.reverse();
            }
            parts[u] = part;
        }
    }
    parts
}

/// Every UAV's goal for greedy flight: the pair of UAV and unserved node closest together is taken
/// first (ties: lower node, then lower UAV), then the closest of the rest, until every UAV has a
/// node or none is left (a UAV without one gets `None`). With one UAV: its nearest unserved node.
pub fn distinct_goals(pos: &[P2], nodes: &[P2], served: &[bool]) -> Vec<Option<usize>> {
    let mut goals = vec![None; pos.len()];
    let mut taken = served.to_vec();
    for _ in 0..pos.len() {
        let mut best: Option<(f64, usize, usize)> = None;
        for (k, q) in nodes.iter().enumerate().filter(|(k, _)| !taken[*k]) {
            for (u, p) in pos.iter().enumerate().filter(|(u, _)| goals[*u].is_none()) {
                let d = dist(*p, *q);
                if best.is_none_or(|b| d < b.0) {
                    best = Some((d, u, k));
                }
            }
        }
        let Some((_, u, k)) = best else { break };
        goals[u] = Some(k);
        taken[k] = true;
    }
    goals
}

/// Arrival tolerance: the observation carries positions as f32 fractions of the side.
const ARRIVED: f64 = 0.05;

/// How far inside the border the scan track turns, m.
const EDGE: f64 = 0.5;

/// The lawn-mower scan (MODEL §6); a fleet flies one band of the area per UAV.
#[derive(Debug)]
pub struct Scan {
    geo: Geometry,
    /// Per band (M of them, bottom to top): its track.
    bands: Vec<Vec<P2>>,
    /// Per UAV ([`Geometry::slot`]): the band it flies.
    band_of: Vec<usize>,
    paths: Waypoints,
}

impl Scan {
    /// The tracks for `cfg`: the area cut into `num_uavs` horizontal bands of equal height, each
    /// with an even number of strips at most `scan_spacing · r` apart, r the LoS coverage radius
    /// at the altitude (one band: the whole area).
    pub fn new(cfg: &ScenarioConfig, world: &World, b: &BaselineConfig) -> Self {
        let geo = Geometry::new(cfg, world);
        let spacing = b.scan_spacing * world.coverage_radius();
        let (side, m) = (cfg.area_side, geo.uavs);
        let bands = (0..m)
            .map(|i| {
                let edge = |i: usize| {
                    if i == m {
                        side
                    } else {
                        i as f64 * side / m as f64
                    }
                };
                scan_band(side, edge(i), edge(i + 1), spacing)
            })
            .collect();
        Self {
            geo,
            bands,
            band_of: Vec::new(),
            paths: Waypoints::default(),
        }
    }

    /// The track of the first band: the whole area's with one UAV.
    pub fn track(&self) -> &[P2] {
        &self.bands[0]
    }

    /// Every band's track, bottom to top.
    pub fn bands(&self) -> &[Vec<P2>] {
        &self.bands
    }

    /// Which band each UAV flies from `starts`: the assignment whose longest flight from a start
    /// to its band's first corner is shortest (every assignment for up to [`MAX_PERMUTED`] UAVs;
    /// a larger fleet takes the bands in the order of its UAVs' starts from the bottom).
    pub fn assign(&self, starts: &[P2]) -> Vec<usize> {
        let m = starts.len();
        let approach = |u: usize, band: usize| dist(starts[u], self.bands[band][0]);
        if m > MAX_PERMUTED {
            let mut by_y: Vec<usize> = (0..m).collect();
            by_y.sort_by(|&a, &b| starts[a][1].total_cmp(&starts[b][1]));
            let mut band_of = vec![0; m];
            for (band, u) in by_y.into_iter().enumerate() {
                band_of[u] = band;
            }
            return band_of;
        }
        let longest = |p: &[usize]| {
            p.iter()
                .enumerate()
                .map(|(u, &band)| approach(u, band))
                .fold(0.0, f64::max)
        };
        let mut best = (0..m).collect::<Vec<_>>();
        let mut best_len = longest(&best);
        for p in permutations(m) {
            let len = longest(&p);
            if len < best_len {
                (best, best_len) = (p, len);
            }
        }
        best
    }
}

/// Corners of a boustrophedon over `[0, side]²` with strips at most `spacing` apart (every point
/// within `spacing / 2` of the track), starting at the lower-left corner and ending at the
/// upper-left one.
pub fn scan_track(side: f64, spacing: f64) -> Vec<P2> {
    scan_band(side, 0.0, side, spacing)
}

/// The boustrophedon of [`scan_track`] over the band `[0, side] × [y0, y1]`.
pub fn scan_band(side: f64, y0: f64, y1: f64, spacing: f64) -> Vec<P2> {
    let mut n = ((y1 - y0) / spacing.max(1e-6)).ceil().max(1.0) as usize;
    if n % 2 == 1 {
        n += 1;
    }
    // Ends inset by EDGE: a move aimed exactly at the border can overshoot it by rounding, and a
    // move that leaves the area is cancelled.
    let (lo, hi) = (EDGE.min(side / 2.0), (side - EDGE).max(side / 2.0));
    let mut pts = Vec::with_capacity(2 * n);
    for i in 0..n {
        let y = y0 + (i as f64 + 0.5) * (y1 - y0) / n as f64;
        if i % 2 == 0 {
            pts.push([lo, y]);
            pts.push([hi, y]);
        } else {
            pts.push([hi, y]);
            pts.push([lo, y]);
        }
    }
    pts
}

impl Policy for Scan {
    fn name(&self) -> String {
        "scan".into()
    }

    fn start_episode(&mut self, lane: usize, obs: &[f32]) {
        let (starts, _) = self.geo.read(obs);
        let m = self.geo.uavs;
        if self.band_of.len() < (lane + 1) * m {
            self.band_of.resize((lane + 1) * m, 0);
        }
        for (u, band) in self.assign(&starts).into_iter().enumerate() {
            let slot = self.geo.slot(lane, u);
            self.band_of[slot] = band;
            self.paths.set(slot, self.bands[band].clone());
        }
    }

    fn actions(&mut self, lanes: &[usize], obs: &[f32]) -> Vec<Vec<f32>> {
        per_lane(lanes, obs, |lane, o| {
            let (pos, _) = self.geo.read(o);
            let mut moves = Vec::with_capacity(pos.len());
            for (u, &p) in pos.iter().enumerate() {
                let slot = self.geo.slot(lane, u);
                let target = match self.paths.next(slot, p, ARRIVED) {
                    Some(w) => w,
                    None => {
                        // Track done but nodes left (a fading miss): fly it again, backwards.
                        let mut back = self.bands[self.band_of[slot]].clone();
                        back.reverse();
                        self.paths.set(slot, back);
                        self.paths.next(slot, p, ARRIVED).unwrap_or(p)
                    }
                };
                moves.push(self.geo.towards(p, target));
            }
            self.geo.action(&moves)
        })
    }
}

/// Length of the open tour `start → order[0] → order[1] → …`.
pub fn tour_length(start: P2, pts: &[P2], order: &[usize]) -> f64 {
    let mut len = 0.0;
    let mut at = start;
    for &i in order {
        len += dist(at, pts[i]);
        at = pts[i];
    }
    len
}

/// The nearest-neighbour open tour from `start`.
pub fn nearest_neighbour_tour(start: P2, pts: &[P2]) -> Vec<usize> {
    let mut left: Vec<usize> = (0..pts.len()).collect();
    let mut at = start;
    let mut order = Vec::with_capacity(pts.len());
    while !left.is_empty() {
        let (j, _) = left
            .iter()
            .enumerate()
            .min_by(|a, b| dist(at, pts[*a.1]).total_cmp(&dist(at, pts[*b.1])))
            .unwrap_or((0, &0));
        let i = left.swap_remove(j);
        at = pts[i];
        order.push(i);
    }
    order
}

/// 2-opt on an open tour with a fixed start: reverses sub-sequences while that shortens it.
fn two_opt(start: P2, pts: &[P2], order: &mut [usize]) {
    let n = order.len();
    let at = |order: &[usize], i: usize| if i == 0 { start } else { pts[order[i - 1]] };
    let mut improved = true;
    while improved {
        improved = false;
        for i in 0..n {
            for j in i + 1..n {
                // Reverse order[i..=j]: edges (i-1, i) and (j, j+1) become (i-1, j) and (i, j+1).
                let a = at(order, i);
                let (b, c) = (pts[order[i]], pts[order[j]]);
                let before = dist(a, b)
                    + if j + 1 < n {
                        dist(c, pts[order[j + 1]])
                    } else {
                        0.0
                    };
                let after = dist(a, c)
                    + if j + 1 < n {
                        dist(b, pts[order[j + 1]])
                    } else {
                        0.0
                    };
                if after + 1e-9 < before {
                    order[i..=j].reverse();
                    improved = true;
                }
            }
        }
    }
}

/// Ant-colony optimisation of the open tour over `pts` from `start` (Ant System with an elitist
/// best-so-far deposit and 2-opt on each iteration's best ant). Never longer than the
/// nearest-neighbour tour, which seeds the best-so-far.
pub fn aco_tour(start: P2, pts: &[P2], cfg: &BaselineConfig, rng: &mut ChaCha8Rng) -> Vec<usize> {
    let n = pts.len();
    if n <= 1 {
        return (0..n).collect();
    }
    // Index n is the start; pheromone on every directed edge (i → j), i ∈ 0..=n, j ∈ 0..n.
    let p = |i: usize| if i == n { start } else { pts[i] };
    let mut best = nearest_neighbour_tour(start, pts);
    two_opt(start, pts, &mut best);
    let mut best_len = tour_length(start, pts, &best);
    let tau0 = 1.0 / (n as f64 * best_len.max(1e-9));
    let mut tau = vec![vec![tau0; n]; n + 1];
    let eta: Vec<Vec<f64>> = (0..=n)
        .map(|i| (0..n).map(|j| 1.0 / dist(p(i), pts[j]).max(1e-6)).collect())
        .collect();
    let mut weights = vec![0.0; n];
    for _ in 0..cfg.aco_iterations {
        let mut iter_best: Option<(f64, Vec<usize>)> = None;
        for _ in 0..cfg.aco_ants {
            let mut visited = vec![false; n];
            let mut order = Vec::with_capacity(n);
            let mut at = n;
            for _ in 0..n {
                let mut total = 0.0;
                for j in 0..n {
                    weights[j] = if visited[j] {
                        0.0
                    } else {
                        tau[at][j].powf(cfg.aco_alpha) * eta[at][j].powf(cfg.aco_beta)
                    };
                    total += weights[j];
                }
                let mut pick = rng.random::<f64>() * total;
                let mut next = (0..n).find(|&j| !visited[j]).unwrap_or(0);
                for (j, &w) in weights.iter().enumerate() {
                    if w > 0.0 {
                        next = j;
                        if pick < w {
                            break;
                        }
                        pick -= w;
                    }
                }
                visited[next] = true;
                order.push(next);
                at = next;
            }
            let len = tour_length(start, pts, &order);
            if iter_best.as_ref().is_none_or(|b| len < b.0) {
                iter_best = Some((len, order));
            }
        }
        if let Some((_, mut order)) = iter_best {
            two_opt(start, pts, &mut order);
            let len = tour_length(start, pts, &order);
            if len < best_len {
                best_len = len;
                best = order;
            }
        }
        for row in &mut tau {
            for t in row.iter_mut() {
                *t *= 1.0 - cfg.aco_evaporation;
            }
        }
        let mut at = n;
        for &j in &best {
            tau[at][j] += 1.0 / best_len.max(1e-9);
            at = j;
        }
    }
    best
}

/// ACO order, flown node to node (MODEL §6).
#[derive(Debug)]
pub struct Aco {
    geo: Geometry,
    order: VisitOrder,
    paths: Waypoints,
}

impl Aco {
    /// The planner for a scenario.
    pub fn new(cfg: &ScenarioConfig, world: &World, b: &BaselineConfig) -> Self {
        Self {
            geo: Geometry::new(cfg, world),
            order: VisitOrder::new(b),
            paths: Waypoints::default(),
        }
    }
}

impl Policy for Aco {
    fn name(&self) -> String {
        "aco".into()
    }

    fn start_episode(&mut self, lane: usize, obs: &[f32]) {
        let (starts, _) = self.geo.read(obs);
        let orders = self.order.plan(lane, &starts, &self.geo.nodes);
        for (u, order) in orders.iter().enumerate() {
            let path = order.iter().map(|&i| self.geo.nodes[i]).collect();
            self.paths.set(self.geo.slot(lane, u), path);
        }
    }

    fn actions(&mut self, lanes: &[usize], obs: &[f32]) -> Vec<Vec<f32>> {
        per_lane(lanes, obs, |lane, o| {
            let (pos, _) = self.geo.read(o);
            let mut moves = Vec::with_capacity(pos.len());
            for (u, &p) in pos.iter().enumerate() {
                let target = self
                    .paths
                    .next(self.geo.slot(lane, u), p, ARRIVED)
                    .unwrap_or(p);
                moves.push(self.geo.towards(p, target));
            }
            self.geo.action(&moves)
        })
    }
}

/// An RRT in the flight plane from `from` to `to` inside `[0, side]²`, avoiding the footprints in
/// `blocked` (buildings reaching the altitude); returns the waypoints after `from`.
pub fn rrt_path(
    from: P2,
    to: P2,
    side: f64,
    step: f64,
    blocked: &[[f64; 4]],
    cfg: &BaselineConfig,
    rng: &mut ChaCha8Rng,
) -> Vec<P2> {
    let free = |a: P2, b: P2| {
        !blocked.iter().any(|r| {
            // Segment vs rectangle by sampling at 1 m: obstacles are building-sized.
            let n = (dist(a, b).ceil() as usize).max(1);
            (0..=n).any(|s| {
                let t = s as f64 / n as f64;
                let (x, y) = (a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t);
                x >= r[0] && x <= r[2] && y >= r[1] && y <= r[3]
            })
        })
    };
    let mut nodes: Vec<(P2, usize)> = vec![(from, 0)];
    for _ in 0..cfg.rrt_max_samples {
        let sample = if rng.random::<f64>() < cfg.rrt_goal_bias {
            to
        } else {
            [rng.random::<f64>() * side, rng.random::<f64>() * side]
        };
        let (ni, near) = nodes
            .iter()
            .enumerate()
            .min_by(|a, b| dist(a.1.0, sample).total_cmp(&dist(b.1.0, sample)))
            .map(|(i, n)| (i, n.0))
            .unwrap_or((0, from));
        let d = dist(near, sample);
        let new = if d <= step {
            sample
        } else {
            [
                near[0] + (sample[0] - near[0]) * step / d,
                near[1] + (sample[1] - near[1]) * step / d,
            ]
        };
        if !free(near, new) {
            continue;
        }
        nodes.push((new, ni));
        if dist(new, to) <= step && free(new, to) {
            let mut path = vec![to];
            let mut i = nodes.len() - 1;
            while i != 0 {
                path.push(nodes[i].0);
                i = nodes[i].1;
            }
            path.reverse();
            return path;
        }
    }
    // No path found within the budget: head straight for the goal.
    vec![to]
}

/// ACO order, each leg planned by an RRT, served nodes dropped (MODEL §6).
#[derive(Debug)]
pub struct Rrt {
    geo: Geometry,
    cfg: BaselineConfig,
    /// Tree sampling.
    rng: ChaCha8Rng,
    blocked: Vec<[f64; 4]>,
    order: VisitOrder,
    /// Per UAV ([`Geometry::slot`]): the current leg's target node.
    target: Vec<Option<usize>>,
    paths: Waypoints,
}

impl Rrt {
    /// The planner for a scenario.
    pub fn new(cfg: &ScenarioConfig, world: &World, b: &BaselineConfig) -> Self {
        Self {
            geo: Geometry::new(cfg, world),
            cfg: b.clone(),
            rng: ChaCha8Rng::seed_from_u64(b.seed.wrapping_add(1)),
            blocked: world
                .map
                .buildings
                .iter()
                .filter(|bd| bd.height >= cfg.altitude)
                .map(|bd| [bd.x0, bd.y0, bd.x1, bd.y1])
                .collect(),
            order: VisitOrder::new(b),
            target: Vec::new(),
            paths: Waypoints::default(),
        }
    }
}

impl Policy for Rrt {
    fn name(&self) -> String {
        "rrt".into()
    }

    fn start_episode(&mut self, lane: usize, obs: &[f32]) {
        let (starts, _) = self.geo.read(obs);
        let m = self.geo.uavs;
        if self.target.len() < (lane + 1) * m {
            self.target.resize((lane + 1) * m, None);
        }
        self.order.plan(lane, &starts, &self.geo.nodes);
        for u in 0..m {
            self.target[self.geo.slot(lane, u)] = None;
        }
    }

    fn actions(&mut self, lanes: &[usize], obs: &[f32]) -> Vec<Vec<f32>> {
        per_lane(lanes, obs, |lane, o| {
            let (pos, served) = self.geo.read(o);
            let mut moves = Vec::with_capacity(pos.len());
            for (u, &p) in pos.iter().enumerate() {
                let slot = self.geo.slot(lane, u);
                // A target served meanwhile (by any UAV, or reached) ends its leg; served nodes
                // leave the order.
                if self.target[slot].is_some_and(|t| served[t]) {
                    self.target[slot] = None;
                }
                if self.target[slot].is_none()
                    && let Some(next) = self.order.pop_unserved(slot, &served)
                {
                    let goal = self.geo.nodes[next];
                    let (side, step) = (self.geo.side, self.geo.step);
                    let path =
                        rrt_path(p, goal, side, step, &self.blocked, &self.cfg, &mut self.rng);
                    self.paths.set(slot, path);
                    self.target[slot] = Some(next);
                }
                // At the node but not yet served (fading): wait there.
                let target = self.paths.next(slot, p, ARRIVED).unwrap_or(p);
                moves.push(self.geo.towards(p, target));
            }
            self.geo.action(&moves)
        })
    }
}

/// The full-information yardstick: a planned covering tour flown step by step.
///
/// It knows the map, the nodes and the mean channel (|h̃|² = 1). On a candidate grid it finds,
/// with the scenario's exact LoS, the points that cover each node with a margin over the SNR
/// threshold (so fading rarely breaks them). For every episode it plans from the UAV's start a
/// generalised travelling-salesman tour, measured in steps of at most `v_max·δ_ft` (every leg
/// costs its whole steps): a visiting order of the nodes and one candidate point per node,
/// improved in rounds of
/// - dynamic programming over the order for the points (the best point of every node's region
///   given its neighbours),
/// - local search over the order with the points fixed (2-opt, or-opt moves of 1–3 nodes),
/// - dropping every node that the tour's step endpoints already cover on the way (flown as
///   planned: straight legs at v_max, landing on each point).
///
/// It flies the tour and plans again at every step, from where the UAV is, over the nodes still
/// unserved (a service refused by fading, or one that came early, re-shapes the rest).
///
/// A fleet shares the nodes out at the start of an episode: the 2-opt tour from UAV 1's start,
/// split by [`split_tour`]; each UAV then plans and flies its own part as above (a node another
/// UAV served on its way leaves every plan).
#[derive(Debug)]
pub struct Oracle {
    geo: Geometry,
    /// Grid spacing (m) and points per side.
    spacing: f64,
    n: usize,
    /// Per grid point (row-major, `i·n + j` at `[i·g, j·g]`): the nodes it covers.
    covers: Vec<Vec<u16>>,
    /// Per node: the candidate points the planner chooses from (a coarser subset of its region).
    candidates: Vec<Vec<usize>>,
    rounds: usize,
    /// Per UAV ([`Geometry::slot`]): the nodes it is to serve (every node with one UAV).
    parts: Vec<Vec<usize>>,
    /// Per UAV: the tour being flown, (node, point) pairs.
    plans: Vec<Vec<(usize, P2)>>,
}

/// Stride (in grid points) of the planner's candidate subset of each region.
const CANDIDATE_STRIDE: usize = 2;

impl Oracle {
    /// Precomputes the coverage of every grid point with the scenario's exact LoS.
    pub fn new(cfg: &ScenarioConfig, world: &World, b: &BaselineConfig) -> Self {
        let geo = Geometry::new(cfg, world);
        let g = b.oracle_grid.max(1.0);
        let n = (cfg.area_side / g).floor() as usize + 1;
        let h = cfg.altitude;
        let ch = &world.channel;
        let need = ch.threshold * 10f64.powf(b.oracle_margin_db / 10.0);
        let mut covers = vec![Vec::new(); n * n];
        let mut regions = vec![Vec::new(); geo.nodes.len()];
        let mut candidates = vec![Vec::new(); geo.nodes.len()];
        for i in 0..n {
            for j in 0..n {
                let p = [i as f64 * g, j as f64 * g];
                for (k, q) in geo.nodes.iter().enumerate() {
                    let d2 = (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + h * h;
                    // Out of reach even in LoS: no LoS query needed.
                    if ch.snr(d2, true, 1.0) < need {
                        continue;
                    }
                    let los = world.grid.los(q[0], q[1], p[0], p[1], h);
                    if ch.snr(d2, los, 1.0) >= need {
                        covers[i * n + j].push(k as u16);
                        regions[k].push(i * n + j);
                        if i % CANDIDATE_STRIDE == 0 && j % CANDIDATE_STRIDE == 0 {
                            candidates[k].push(i * n + j);
                        }
                    }
                }
            }
        }
        for k in 0..geo.nodes.len() {
            if candidates[k].is_empty() {
                candidates[k] = regions[k].clone();
            }
        }
        Self {
            geo,
            spacing: g,
            n,
            covers,
            candidates,
            rounds: b.oracle_rounds,
            parts: Vec::new(),
            plans: Vec::new(),
        }
    }

    fn point(&self, idx: usize) -> P2 {
        [
            (idx / self.n) as f64 * self.spacing,
            (idx % self.n) as f64 * self.spacing,
        ]
    }

    /// The nodes a UAV at `p` is taken to cover: those every grid point around `p` covers (the
    /// grid point itself when `p` is one). A coverage region is a disk cut by building shadows,
    /// so a node covered at the four corners of a 10 m cell is nearly always covered inside it
    /// (a shadow edge could still cut a corner; the margin and the re-planning absorb that).
    fn covered_at(&self, p: P2, out: &mut [bool]) {
        let lo = |x: f64| ((x / self.spacing).floor().max(0.0) as usize).min(self.n - 1);
        let hi = |x: f64| ((x / self.spacing).ceil().max(0.0) as usize).min(self.n - 1);
        let (i0, i1, j0, j1) = (lo(p[0]), hi(p[0]), lo(p[1]), hi(p[1]));
        'node: for &k in &self.covers[i0 * self.n + j0] {
            for (i, j) in [(i0, j1), (i1, j0), (i1, j1)] {
                if !self.covers[i * self.n + j].contains(&k) {
                    continue 'node;
                }
            }
            out[k as usize] = true;
        }
    }

    /// Steps of a straight leg of length `d` (whole steps; a hair of length to break ties).
    fn leg(&self, a: P2, b: P2) -> f64 {
        let d = dist(a, b) / self.geo.step;
        (d - 1e-9).ceil().max(0.0) + 1e-3 * d
    }

    /// Steps of flying `pts` from `start`; a tour that starts where the UAV is waits one step
    /// there.
    fn tour_cost(&self, start: P2, pts: &[P2]) -> f64 {
        let mut at = start;
        let mut c = 0.0;
        for &p in pts {
            c += self.leg(at, p);
            at = p;
        }
        if pts.first().is_some_and(|&p| dist(start, p) <= 1e-9) {
            c += 1.0;
        }
        c
    }

    /// The step endpoints of flying `pts` in order from `start`, landing on each point (a first
    /// point where the UAV is: one step of waiting there).
    fn endpoints(&self, start: P2, pts: &[P2]) -> Vec<P2> {
        let mut out = Vec::new();
        if pts.first().is_some_and(|&p| dist(start, p) <= 1e-9) {
            out.push(start);
        }
        let mut at = start;
        for &p in pts {
            loop {
                let d = dist(at, p);
                if d <= 1e-9 {
                    break;
                }
                at = if d <= self.geo.step {
                    p
                } else {
                    let f = self.geo.step / d;
                    [at[0] + (p[0] - at[0]) * f, at[1] + (p[1] - at[1]) * f]
                };
                out.push(at);
            }
        }
        out
    }

    /// Whether flying `plan` from `start` covers every node of `todo`.
    fn covers_all(&self, start: P2, plan: &[(usize, P2)], todo: &[usize]) -> bool {
        let pts: Vec<P2> = plan.iter().map(|e| e.1).collect();
        let mut seen = vec![false; self.geo.nodes.len()];
        for e in self.endpoints(start, &pts) {
            self.covered_at(e, &mut seen);
        }
        // A node no grid point covers (out of reach with the margin) cannot be planned for: it is
        // left to the end of the flight, and must not stop the plan of the others.
        todo.iter()
            .all(|&k| seen[k] || self.candidates[k].is_empty())
    }

    /// The best candidate point of every node for a fixed order (dynamic programming).
    fn best_points(&self, start: P2, order: &[usize]) -> Vec<P2> {
        if order.is_empty() {
            return Vec::new();
        }
        let cand = |k: usize| -> Vec<P2> {
            if self.candidates[k].is_empty() {
                vec![self.geo.nodes[k]]
            } else {
                self.candidates[k].iter().map(|&i| self.point(i)).collect()
            }
        };
        let mut layers: Vec<Vec<P2>> = Vec::with_capacity(order.len());
        let mut back: Vec<Vec<usize>> = Vec::with_capacity(order.len());
        let first = cand(order[0]);
        let mut cost: Vec<f64> = first.iter().map(|&p| self.leg(start, p)).collect();
        back.push(vec![0; first.len()]);
        layers.push(first);
        for &k in &order[1..] {
            let pts = cand(k);
            let prev = layers.last().map_or(&[][..], |v| v.as_slice());
            let mut next = Vec::with_capacity(pts.len());
            let mut from = Vec::with_capacity(pts.len());
            for &p in &pts {
                let (arg, c) = prev
                    .iter()
                    .enumerate()
                    .map(|(i, &q)| (i, cost[i] + self.leg(q, p)))
                    .min_by(|a, b| a.1.total_cmp(&b.1))
                    .unwrap_or((0, 0.0));
                next.push(c);
                from.push(arg);
            }
            cost = next;
            back.push(from);
            layers.push(pts);
        }
        let mut i = cost
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(b.1))
            .map_or(0, |m| m.0);
        let mut out = vec![[0.0; 2]; order.len()];
        for l in (0..order.len()).rev() {
            out[l] = layers[l][i];
            i = back[l][i];
        }
        out
    }

    /// 2-opt and or-opt over the order with the points fixed, until neither improves.
    fn improve_order(&self, start: P2, plan: &mut Vec<(usize, P2)>) {
        let cost =
            |pl: &[(usize, P2)]| self.tour_cost(start, &pl.iter().map(|e| e.1).collect::<Vec<_>>());
        let mut best = cost(plan);
        let mut improved = true;
        while improved {
            improved = false;
            let n = plan.len();
            for i in 0..n {
                for j in i + 1..n {
                    plan[i..=j].reverse();
                    let c = cost(plan);
                    if c + 1e-9 < best {
                        best = c;
                        improved = true;
                    } else {
                        plan[i..=j].reverse();
                    }
                }
            }
            for len in 1..=3.min(n) {
                for i in 0..=n - len {
                    for to in 0..=n - len {
                        if to == i {
                            continue;
                        }
                        let mut cand = plan.clone();
                        let seg: Vec<(usize, P2)> = cand.drain(i..i + len).collect();
                        for (o, e) in seg.into_iter().enumerate() {
                            cand.insert(to + o, e);
                        }
                        let c = cost(&cand);
                        if c + 1e-9 < best {
                            best = c;
                            *plan = cand;
                            improved = true;
                        }
                    }
                }
            }
        }
    }

    /// The move of the UAV in `slot` at `pos`: it plans its tour again over its part's unserved
    /// nodes and takes the new plan when the rest of the current one no longer covers them
    /// (fading refused a service) or costs more steps (a service came early); otherwise it keeps
    /// the current plan, so two plans of equal cost cannot take turns.
    fn fly(&mut self, slot: usize, pos: P2, served: &[bool]) -> [f32; 2] {
        let todo: Vec<usize> = self.parts[slot]
            .iter()
            .copied()
            .filter(|&k| !served[k])
            .collect();
        let mut current = std::mem::take(&mut self.plans[slot]);
        current.retain(|e| !served[e.0]);
        // A point reached whose node fading refused stays the first point: wait there.
        let fresh = self.plan(pos, &todo);
        let cost =
            |pl: &[(usize, P2)]| self.tour_cost(pos, &pl.iter().map(|e| e.1).collect::<Vec<_>>());
        let keep = !current.is_empty()
            && self.covers_all(pos, &current, &todo)
            && cost(&current) <= cost(&fresh) + 1e-9;
        let plan = if keep { current } else { fresh };
        let goal = plan.first().map_or(pos, |e| e.1);
        self.plans[slot] = plan;
        self.geo.towards(pos, goal)
    }

    /// Plans the tour from `start` over the nodes `todo`.
    fn plan(&self, start: P2, todo: &[usize]) -> Vec<(usize, P2)> {
        let k = todo.len();
        let pts: Vec<P2> = todo.iter().map(|&i| self.geo.nodes[i]).collect();
        let mut order: Vec<usize> = nearest_neighbour_tour(start, &pts)
            .into_iter()
            .map(|i| todo[i])
            .collect();
        let mut plan: Vec<(usize, P2)> = order
            .iter()
            .zip(self.best_points(start, &order))
            .map(|(&n, p)| (n, p))
            .collect();
        let mut best = self.tour_cost(start, &plan.iter().map(|e| e.1).collect::<Vec<_>>());
        for _ in 0..self.rounds.max(1) {
            self.improve_order(start, &mut plan);
            // Drop the nodes the tour covers on its way anyway, the costliest detour first.
            let mut i = plan.len();
            while i > 0 {
                i -= 1;
                let mut without = plan.clone();
                without.remove(i);
                if self.covers_all(start, &without, todo) {
                    plan = without;
                }
            }
            order = plan.iter().map(|e| e.0).collect();
            let pts = self.best_points(start, &order);
            let mut next: Vec<(usize, P2)> = order.iter().copied().zip(pts).collect();
            if !self.covers_all(start, &next, todo) {
                // The moved points lost an incidental service: keep the covering plan.
                next = plan.clone();
            }
            let c = self.tour_cost(start, &next.iter().map(|e| e.1).collect::<Vec<_>>());
            // A round that no longer shortens the tour ends the search.
            if c + 1e-9 >= best {
                plan = next;
                break;
            }
            best = best.min(c);
            plan = next;
        }
        debug_assert!(plan.len() <= k);
        plan
    }
}

impl Policy for Oracle {
    fn name(&self) -> String {
        "oracle".into()
    }

    fn start_episode(&mut self, lane: usize, obs: &[f32]) {
        let (starts, _) = self.geo.read(obs);
        let m = self.geo.uavs;
        if self.plans.len() < (lane + 1) * m {
            self.plans.resize((lane + 1) * m, Vec::new());
            self.parts.resize((lane + 1) * m, Vec::new());
        }
        let nodes = &self.geo.nodes;
        let parts = if m == 1 {
            vec![(0..nodes.len()).collect()]
        } else {
            let mut tour = nearest_neighbour_tour(starts[0], nodes);
            two_opt(starts[0], nodes, &mut tour);
            split_tour(&starts, nodes, &tour)
        };
        for (u, part) in parts.into_iter().enumerate() {
            let slot = self.geo.slot(lane, u);
            self.plans[slot].clear();
            self.parts[slot] = part;
        }
    }

    /// Every step each UAV plans again ([`Oracle::fly`]).
    fn actions(&mut self, lanes: &[usize], obs: &[f32]) -> Vec<Vec<f32>> {
        per_lane(lanes, obs, |lane, o| {
            let (pos, served) = self.geo.read(o);
            let mut moves = Vec::with_capacity(pos.len());
            for (u, &p) in pos.iter().enumerate() {
                let slot = self.geo.slot(lane, u);
                if self.plans.len() <= slot {
                    // A lane that started no episode: every node is the UAV's.
                    self.plans.resize(slot + 1, Vec::new());
                    self.parts.resize(slot + 1, (0..served.len()).collect());
                }
                moves.push(self.fly(slot, p, &served));
            }
            self.geo.action(&moves)
        })
    }
}

/// Greedy flight: at every step, towards the nearest node not yet served, at up to v_max,
/// landing on it; hovers once every node is served. Knows the node positions only. A fleet's UAVs
/// head for distinct nodes ([`distinct_goals`]); one left without a node hovers.
#[derive(Debug)]
pub struct Greedy {
    geo: Geometry,
}

impl Greedy {
    /// Greedy flight over the scenario's nodes.
    pub fn new(cfg: &ScenarioConfig, world: &World) -> Self {
        Self {
            geo: Geometry::new(cfg, world),
        }
    }
}

impl Policy for Greedy {
    fn name(&self) -> String {
        "greedy".into()
    }

    fn actions(&mut self, lanes: &[usize], obs: &[f32]) -> Vec<Vec<f32>> {
        per_lane(lanes, obs, |_, o| {
            let (pos, served) = self.geo.read(o);
            let moves: Vec<[f32; 2]> = distinct_goals(&pos, &self.geo.nodes, &served)
                .into_iter()
                .zip(&pos)
                .map(|(goal, &p)| match goal {
                    Some(k) => self.geo.towards(p, self.geo.nodes[k]),
                    None => [0.0, 0.0],
                })
                .collect();
            self.geo.action(&moves)
        })
    }
}

/// Every lane's action from `f(lane, its observation)`, in order, as [`Policy::actions`]
/// returns them.
fn per_lane(
    lanes: &[usize],
    obs: &[f32],
    mut f: impl FnMut(usize, &[f32]) -> Vec<f32>,
) -> Vec<Vec<f32>> {
    let dim = obs.len() / lanes.len().max(1);
    lanes
        .iter()
        .zip(obs.chunks_exact(dim))
        .map(|(&lane, o)| f(lane, o))
        .collect()
}

/// The baselines by name, in the order the tables show them.
pub const NAMES: [&str; 5] = ["scan", "aco", "rrt", "greedy", "oracle"];

/// A baseline by name: one of [`NAMES`].
pub fn by_name(
    name: &str,
    cfg: &ScenarioConfig,
    b: &BaselineConfig,
) -> anyhow::Result<Box<dyn Policy>> {
    let world = World::new(cfg.clone()).map_err(|e| anyhow::anyhow!("scenario: {e}"))?;
    Ok(match name {
        "scan" => Box::new(Scan::new(cfg, &world, b)),
        "aco" => Box::new(Aco::new(cfg, &world, b)),
        "rrt" => Box::new(Rrt::new(cfg, &world, b)),
        "greedy" => Box::new(Greedy::new(cfg, &world)),
        "oracle" => Box::new(Oracle::new(cfg, &world, b)),
        other => anyhow::bail!(
            "unknown policy {other:?}: expected {} or a checkpoint",
            NAMES.join(", ")
        ),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn aco_is_never_longer_than_nearest_neighbour() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let cfg = BaselineConfig {
            aco_iterations: 30,
            ..BaselineConfig::default()
        };
        for _ in 0..20 {
            let pts: Vec<P2> = (0..15)
                .map(|_| [rng.random::<f64>() * 1000.0, rng.random::<f64>() * 1000.0])
                .collect();
            let start = [rng.random::<f64>() * 1000.0, rng.random::<f64>() * 1000.0];
            let nn = tour_length(start, &pts, &nearest_neighbour_tour(start, &pts));
            let tour = aco_tour(start, &pts, &cfg, &mut rng);
            let mut sorted = tour.clone();
            sorted.sort_unstable();
            assert_eq!(sorted, (0..15).collect::<Vec<_>>(), "a permutation");
            assert!(tour_length(start, &pts, &tour) <= nn + 1e-9);
        }
    }

    #[test]
    fn scan_track_covers_the_whole_area() {
        let cfg = ScenarioConfig::default();
        let world = World::new(cfg.clone()).unwrap();
        let r = world.coverage_radius();
        let track = scan_track(cfg.area_side, 2.0 * r);
        assert_eq!(track.first().unwrap()[0], EDGE, "starts on the left");
        assert_eq!(track.last().unwrap()[0], EDGE, "ends on the left");
        assert!(
            track.first().unwrap()[1] < track.last().unwrap()[1],
            "from bottom to top"
        );
        let seg_dist = |p: P2, a: P2, b: P2| {
            let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
            let t = (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / (dx * dx + dy * dy).max(1e-12))
                .clamp(0.0, 1.0);
            dist(p, [a[0] + t * dx, a[1] + t * dy])
        };
        for i in 0..=100 {
            for j in 0..=100 {
                let p = [i as f64 * 10.0, j as f64 * 10.0];
                let d = track
                    .windows(2)
                    .map(|w| seg_dist(p, w[0], w[1]))
                    .fold(f64::INFINITY, f64::min);
                assert!(d <= r + 1e-9, "{p:?} is {d} m from the track");
            }
        }
    }

    #[test]
    fn permutations_are_every_order_once() {
        assert_eq!(permutations(1), vec![vec![0]]);
        let p = permutations(3);
        assert_eq!(
            p,
            vec![
                vec![0, 1, 2],
                vec![0, 2, 1],
                vec![1, 0, 2],
                vec![1, 2, 0],
                vec![2, 0, 1],
                vec![2, 1, 0]
            ]
        );
        assert_eq!(permutations(5).len(), 120);
    }

    /// A UAV's flight over its part: to the part's first node, then along it.
    fn flight(start: P2, pts: &[P2], part: &[usize]) -> f64 {
        tour_length(start, pts, part)
    }

    #[test]
    fn split_tour_gives_every_node_to_one_uav_and_shortens_the_longest_flight() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for m in [1, 2, 3, 7] {
            for _ in 0..10 {
                let pts: Vec<P2> = (0..30)
                    .map(|_| [rng.random::<f64>() * 1000.0, rng.random::<f64>() * 1000.0])
                    .collect();
                let starts: Vec<P2> = (0..m)
                    .map(|_| [rng.random::<f64>() * 1000.0, rng.random::<f64>() * 1000.0])
                    .collect();
                let mut order = nearest_neighbour_tour(starts[0], &pts);
                two_opt(starts[0], &pts, &mut order);
                let parts = split_tour(&starts, &pts, &order);
                assert_eq!(parts.len(), m);
                if m == 1 {
                    assert_eq!(parts[0], order);
                    continue;
                }
                let mut all: Vec<usize> = parts.iter().flatten().copied().collect();
                all.sort_unstable();
                assert_eq!(all, (0..30).collect::<Vec<_>>(), "a partition");
                let longest = (0..m)
                    .map(|u| flight(starts[u], &pts, &parts[u]))
                    .fold(0.0, f64::max);
                // Any one UAV flying the whole tour (from its nearer end) is a split too.
                let alone = (0..m)
                    .map(|u| {
                        let mut back = order.clone();
                        back.reverse();
                        flight(starts[u], &pts, &order).min(flight(starts[u], &pts, &back))
                    })
                    .fold(f64::INFINITY, f64::min);
                assert!(longest < alone, "{longest} vs {alone}");
            }
        }
    }

    #[test]
    fn split_tour_sends_each_uav_to_the_cluster_beside_it() {
        // Two clusters of three nodes in opposite corners; UAV 0 starts by the upper-right one.
        let pts = vec![
            [10.0, 10.0],
            [20.0, 10.0],
            [10.0, 20.0],
            [990.0, 990.0],
            [980.0, 990.0],
            [990.0, 980.0],
        ];
        let starts = [[1000.0, 1000.0], [0.0, 0.0]];
        let order = nearest_neighbour_tour(starts[0], &pts);
        let mut parts = split_tour(&starts, &pts, &order);
        for p in &mut parts {
            p.sort_unstable();
        }
        assert_eq!(parts, vec![vec![3, 4, 5], vec![0, 1, 2]]);
    }

    #[test]
    fn distinct_goals_send_the_uavs_to_different_nodes() {
        let nodes = [[0.0, 0.0], [100.0, 0.0], [500.0, 0.0]];
        // Both UAVs are nearest to node 0; UAV 1 is nearer, so UAV 0 takes node 1.
        let pos = [[40.0, 0.0], [10.0, 0.0]];
        assert_eq!(
            distinct_goals(&pos, &nodes, &[false; 3]),
            vec![Some(1), Some(0)]
        );
        assert_eq!(
            distinct_goals(&pos, &nodes, &[true, false, true]),
            vec![Some(1), None],
            "one node left: the UAV nearer to it goes, the other hovers"
        );
        assert_eq!(
            distinct_goals(&pos[..1], &nodes, &[true, false, false]),
            vec![Some(1)]
        );
    }

    #[test]
    fn a_fleet_scan_covers_the_whole_area_in_bands() {
        let cfg = ScenarioConfig {
            num_uavs: 3,
            ..ScenarioConfig::default()
        };
        let world = World::new(cfg.clone()).unwrap();
        let r = world.coverage_radius();
        let scan = Scan::new(&cfg, &world, &BaselineConfig::default());
        assert_eq!(scan.bands().len(), 3);
        for (i, band) in scan.bands().iter().enumerate() {
            let (y0, y1) = (i as f64 * 1000.0 / 3.0, (i + 1) as f64 * 1000.0 / 3.0);
            assert!(band.iter().all(|p| p[1] > y0 && p[1] < y1), "band {i}");
            assert_eq!(band.first().unwrap()[0], EDGE, "starts on the left");
            assert_eq!(band.last().unwrap()[0], EDGE, "ends on the left");
        }
        let seg_dist = |p: P2, a: P2, b: P2| {
            let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
            let t = (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / (dx * dx + dy * dy).max(1e-12))
                .clamp(0.0, 1.0);
            dist(p, [a[0] + t * dx, a[1] + t * dy])
        };
        for i in 0..=100 {
            for j in 0..=100 {
                let p = [i as f64 * 10.0, j as f64 * 10.0];
                let d = scan
                    .bands()
                    .iter()
                    .flat_map(|b| b.windows(2).map(|w| seg_dist(p, w[0], w[1])))
                    .fold(f64::INFINITY, f64::min);
                assert!(d <= r / 2.0 + EDGE, "{p:?} is {d} m from every band");
            }
        }
        // The UAV at the top takes the top band, the one at the bottom the bottom band.
        let starts = [[500.0, 990.0], [500.0, 10.0], [500.0, 500.0]];
        assert_eq!(scan.assign(&starts), vec![2, 0, 1]);
        assert_eq!(
            scan_band(1000.0, 0.0, 1000.0, 77.0),
            scan_track(1000.0, 77.0),
            "one band is the whole area's track"
        );
    }

    #[test]
    fn rrt_avoids_tall_buildings() {
        let cfg = BaselineConfig::default();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let wall = [[450.0, 0.0, 550.0, 900.0]];
        let path = rrt_path(
            [100.0, 100.0],
            [900.0, 100.0],
            1000.0,
            50.0,
            &wall,
            &cfg,
            &mut rng,
        );
        assert_eq!(*path.last().unwrap(), [900.0, 100.0]);
        let mut at = [100.0, 100.0];
        for &p in &path {
            assert!(dist(at, p) <= 50.0 + 1e-9);
            at = p;
        }
        assert!(
            path.iter().any(|p| p[1] > 900.0),
            "goes around the wall: {path:?}"
        );
    }
}
