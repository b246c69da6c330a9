//! The full-information yardstick.

use crate::geometry::{Geometry, P2, dist, per_lane};
use crate::tour::{nearest_neighbour_tour, split_tour, two_opt};
use crate::{BaselineConfig, Planner, Scene};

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
///   then every node a move stopped covering (it was dropped, below, and the moved leg no longer
///   passes over it) put back at its cheapest point and position,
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
    pub(crate) geo: Geometry,
    /// Grid spacing (m) and points per side.
    spacing: f64,
    n: usize,
    /// The altitude it plans at, m.
    pub(crate) altitude: f64,
    /// Per grid point (row-major, `i·n + j` at `[i·g, j·g]`): the nodes it covers.
    covers: Vec<Vec<u16>>,
    /// Per grid point: each covered node's upload time there with the mean channel, s (beside
    /// `covers`; [`crate::AltitudeOracle`] predicts hover times with it).
    uploads: Vec<Vec<f32>>,
    /// Per node: the candidate points the planner chooses from (a coarser subset of its region).
    candidates: Vec<Vec<usize>>,
    rounds: usize,
    /// Per UAV ([`Geometry::slot`]): the nodes it is to serve (every node with one UAV).
    pub(crate) parts: Vec<Vec<usize>>,
    /// Per UAV: the tour being flown, (node, point) pairs.
    pub(crate) plans: Vec<Vec<(usize, P2)>>,
}

/// Stride (in grid points) of the planner's candidate subset of each region.
const CANDIDATE_STRIDE: usize = 2;

impl Oracle {
    /// Precomputes the coverage of every grid point with the scenario's exact LoS, at the
    /// scenario's altitude.
    pub fn new(scene: &Scene, b: &BaselineConfig) -> Self {
        Self::at_altitude(scene, b, scene.world.cfg.altitude)
    }

    /// The same, planning at altitude `h` (m).
    pub(crate) fn at_altitude(scene: &Scene, b: &BaselineConfig, h: f64) -> Self {
        let (cfg, world) = (&scene.world.cfg, &scene.world);
        let geo = Geometry::new(scene);
        let g = b.oracle_grid.max(1.0);
        let n = (cfg.area_side / g).floor() as usize + 1;
        let ch = &world.channel;
        let need = ch.threshold * 10f64.powf(b.oracle_margin_db / 10.0);
        let mut covers = vec![Vec::new(); n * n];
        let mut uploads = vec![Vec::new(); n * n];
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
                    let snr = ch.snr(d2, los, 1.0);
                    if snr >= need {
                        covers[i * n + j].push(k as u16);
                        uploads[i * n + j].push(cfg.upload_time(snr) as f32);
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
            altitude: h,
            covers,
            uploads,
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
        let [first, rest @ ..] = self.corners(p);
        'node: for &k in &self.covers[first] {
            for &c in &rest {
                if !self.covers[c].contains(&k) {
                    continue 'node;
                }
            }
            out[k as usize] = true;
        }
    }

    /// The grid points at the corners of the cell holding `p` (row-major indices; one point
    /// four times when `p` is one).
    fn corners(&self, p: P2) -> [usize; 4] {
        let lo = |x: f64| ((x / self.spacing).floor().max(0.0) as usize).min(self.n - 1);
        let hi = |x: f64| ((x / self.spacing).ceil().max(0.0) as usize).min(self.n - 1);
        let (i0, i1, j0, j1) = (lo(p[0]), hi(p[0]), lo(p[1]), hi(p[1]));
        [(i0, j0), (i0, j1), (i1, j0), (i1, j1)].map(|(i, j)| i * self.n + j)
    }

    /// The slowest mean-channel upload of node `k` at the grid points around `p` that cover it
    /// (0 where none does), s.
    fn upload_at(&self, p: P2, k: usize) -> f64 {
        let mut t = 0.0f64;
        for idx in self.corners(p) {
            if let Some(at) = self.covers[idx].iter().position(|&c| c as usize == k) {
                t = t.max(f64::from(self.uploads[idx][at]));
            }
        }
        t
    }

    /// The mission time, s, that flying `plan` from `start` is predicted to take with the mean
    /// channel until it has served every node of `todo`: each step's flight time, and at each
    /// step the slowest upload of the nodes first covered there (one service per node, no
    /// per-step cap). A node the plan never covers adds a day, so that a plan covering more
    /// nodes is always the faster.
    pub(crate) fn predicted_time(&self, start: P2, plan: &[(usize, P2)], todo: &[usize]) -> f64 {
        let k = self.geo.nodes.len();
        let pts: Vec<P2> = plan.iter().map(|e| e.1).collect();
        let mut open = vec![false; k];
        for &n in todo {
            open[n] = true;
        }
        let mut left = todo.len();
        let mut t = 0.0;
        let mut now = vec![false; k];
        for e in self.endpoints(start, &pts) {
            if left == 0 {
                break;
            }
            now.fill(false);
            self.covered_at(e, &mut now);
            let mut hover = 0.0f64;
            for n in 0..k {
                if now[n] && open[n] {
                    open[n] = false;
                    left -= 1;
                    hover = hover.max(self.upload_at(e, n));
                }
            }
            t += self.geo.flight_time + hover;
        }
        t + left as f64 * 86_400.0
    }

    /// Steps of a straight leg of length `d` (whole steps; a hair of length to break ties).
    fn leg(&self, a: P2, b: P2) -> f64 {
        let d = dist(a, b) / self.geo.step;
        (d - 1e-9).ceil().max(0.0) + 1e-3 * d
    }

    /// Steps of flying `pts` from `start`; a tour that starts where the UAV is waits one step
    /// there.
    pub(crate) fn tour_cost(&self, start: P2, pts: &[P2]) -> f64 {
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
    pub(crate) fn endpoints(&self, start: P2, pts: &[P2]) -> Vec<P2> {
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

    /// The nodes of `todo` that flying `plan` from `start` leaves uncovered, in `todo`'s order.
    fn uncovered(&self, start: P2, plan: &[(usize, P2)], todo: &[usize]) -> Vec<usize> {
        let pts: Vec<P2> = plan.iter().map(|e| e.1).collect();
        let mut seen = vec![false; self.geo.nodes.len()];
        for e in self.endpoints(start, &pts) {
            self.covered_at(e, &mut seen);
        }
        // A node no grid point covers (out of reach with the margin) cannot be planned for: it is
        // left to the end of the flight, and must not stop the plan of the others.
        todo.iter()
            .copied()
            .filter(|&k| !seen[k] && !self.candidates[k].is_empty())
            .collect()
    }

    /// Whether flying `plan` from `start` covers every node of `todo`.
    fn covers_all(&self, start: P2, plan: &[(usize, P2)], todo: &[usize]) -> bool {
        self.uncovered(start, plan, todo).is_empty()
    }

    /// Puts back into `plan` every node of `todo` it no longer covers, one at a time, each at the
    /// candidate point and tour position that add the fewest steps (cheapest insertion).
    ///
    /// A reordering that shortens the tour can move the leg that passed over a dropped node; the
    /// move is kept and the node landed on instead. A node put back is landed on, so it stays
    /// covered whatever is inserted later: at most one insertion per node.
    fn repair(&self, start: P2, plan: &mut Vec<(usize, P2)>, todo: &[usize]) {
        for _ in 0..todo.len() {
            let Some(&k) = self.uncovered(start, plan, todo).first() else {
                return;
            };
            let mut best = (f64::INFINITY, 0, self.geo.nodes[k]);
            for &c in &self.candidates[k] {
                let p = self.point(c);
                for at in 0..=plan.len() {
                    let a = if at == 0 { start } else { plan[at - 1].1 };
                    // The steps the detour a → p → b adds (a first point where the UAV is: one
                    // step of waiting).
                    let mut add = self.leg(a, p);
                    if at == 0 && dist(start, p) <= 1e-9 {
                        add += 1.0;
                    }
                    if let Some(&(_, b)) = plan.get(at) {
                        add += self.leg(p, b) - self.leg(a, b);
                    }
                    if add < best.0 {
                        best = (add, at, p);
                    }
                }
            }
            plan.insert(best.1, (k, best.2));
        }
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
    pub(crate) fn fly(&mut self, slot: usize, pos: P2, served: &[bool]) -> [f32; 2] {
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

    /// The nodes each UAV of a lane is to serve, from the UAVs' positions in `obs`: every node
    /// with one UAV; with a fleet the 2-opt tour of the nodes not yet served from UAV 1's
    /// position, split by [`split_tour`]. At an episode's start no node is served, so this is
    /// the split of every node; from a later state (a teacher's fresh labels) it shares out what
    /// is left.
    pub(crate) fn split(&self, obs: &[f32]) -> Vec<Vec<usize>> {
        let (starts, served) = self.geo.read(obs);
        let nodes = &self.geo.nodes;
        if self.geo.uavs == 1 {
            return vec![(0..nodes.len()).collect()];
        }
        let todo: Vec<usize> = (0..nodes.len()).filter(|&k| !served[k]).collect();
        let pts: Vec<P2> = todo.iter().map(|&k| nodes[k]).collect();
        let mut tour = nearest_neighbour_tour(starts[0], &pts);
        two_opt(starts[0], &pts, &mut tour);
        split_tour(&starts, &pts, &tour)
            .into_iter()
            .map(|part| part.into_iter().map(|i| todo[i]).collect())
            .collect()
    }

    /// Lane `lane` starts an episode with `parts` ([`Oracle::split`]): each UAV's share, no plan.
    pub(crate) fn assign(&mut self, lane: usize, parts: Vec<Vec<usize>>) {
        self.geo.cover(&mut self.plans, lane, Vec::new);
        self.geo.cover(&mut self.parts, lane, Vec::new);
        for (u, part) in parts.into_iter().enumerate() {
            let slot = self.geo.slot(lane, u);
            self.plans[slot].clear();
            self.parts[slot] = part;
        }
    }

    /// Plans the tour from `start` over the nodes `todo`.
    pub(crate) fn plan(&self, start: P2, todo: &[usize]) -> Vec<(usize, P2)> {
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
            // Every round starts from a covering plan of cost `best`.
            let before = plan.clone();
            self.improve_order(start, &mut plan);
            self.repair(start, &mut plan, todo);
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
            // A round that no longer shortens the tour ends the search (one whose repairs made it
            // longer leaves the round's start).
            if c + 1e-9 >= best {
                plan = if c > best + 1e-9 { before } else { next };
                break;
            }
            best = best.min(c);
            plan = next;
        }
        debug_assert!(plan.len() <= k);
        plan
    }
}

impl Planner for Oracle {
    fn name(&self) -> &'static str {
        "oracle"
    }

    fn start_episode(&mut self, lane: usize, obs: &[f32]) {
        let parts = self.split(obs);
        self.assign(lane, parts);
    }

    /// Every step each UAV plans again ([`Oracle::fly`]).
    fn actions(&mut self, lanes: &[usize], obs: &[f32]) -> Vec<Vec<f32>> {
        per_lane(lanes, obs, |lane, o| {
            let (pos, served) = self.geo.read(o);
            // A lane that started no episode: every node is each UAV's.
            self.geo.cover(&mut self.plans, lane, Vec::new);
            let k = served.len();
            self.geo.cover(&mut self.parts, lane, || (0..k).collect());
            let mut moves = Vec::with_capacity(pos.len());
            for (u, &p) in pos.iter().enumerate() {
                moves.push(self.fly(self.geo.slot(lane, u), p, &served));
            }
            self.geo.action(&moves)
        })
    }
}

#[cfg(test)]
mod tests {
    use uavdc_sim::{Env, ScenarioConfig};

    use super::*;

    /// The default city with K = 25 at `altitude`.
    fn config(altitude: f64) -> ScenarioConfig {
        ScenarioConfig {
            num_nodes: Some(25),
            altitude,
            ..ScenarioConfig::default()
        }
    }

    /// From 25 starts over the area, over every node and over every other one, the plan covers
    /// each node it is given: at 50 m (narrow coverage regions, where a reordered leg easily
    /// stops passing over a dropped node) and at the default 95 m.
    #[test]
    fn every_plan_covers_the_nodes_it_is_given() {
        for altitude in [50.0, 95.0] {
            let scene = Scene::from_config(config(altitude)).unwrap();
            let oracle = Oracle::new(&scene, &BaselineConfig::default());
            let all: Vec<usize> = (0..scene.world.num_nodes()).collect();
            let half: Vec<usize> = all.iter().copied().step_by(2).collect();
            for i in 0..5 {
                for j in 0..5 {
                    let start = [100.0 + 200.0 * i as f64, 100.0 + 200.0 * j as f64];
                    for todo in [&all, &half] {
                        let plan = oracle.plan(start, todo);
                        assert!(
                            plan.len() <= todo.len(),
                            "{} points for {} nodes",
                            plan.len(),
                            todo.len()
                        );
                        assert_eq!(
                            oracle.uncovered(start, &plan, todo),
                            Vec::<usize>::new(),
                            "at {altitude} m from {start:?} over {} nodes",
                            todo.len()
                        );
                    }
                }
            }
        }
    }

    /// A fleet's split shares out only the nodes not yet served: at an episode's start every
    /// node once (the tour of them all, split), and from a later state each unserved node once
    /// and no served one, so a teacher planning afresh from any state shares out what is left.
    #[test]
    fn a_fleets_split_shares_out_the_nodes_left() {
        let cfg = ScenarioConfig {
            num_uavs: 2,
            ..config(95.0)
        };
        let scene = Scene::from_config(cfg.clone()).unwrap();
        let mut oracle = Oracle::new(&scene, &BaselineConfig::default());
        let mut env = Env::new(cfg).unwrap();
        let mut obs = env.reset(1_000_003);
        let k = scene.world.num_nodes();
        let sorted = |parts: &[Vec<usize>]| {
            let mut all: Vec<usize> = parts.iter().flatten().copied().collect();
            all.sort_unstable();
            all
        };
        let parts = oracle.split(&obs);
        assert_eq!(sorted(&parts), (0..k).collect::<Vec<_>>());
        let (starts, _) = oracle.geo.read(&obs);
        let mut tour = nearest_neighbour_tour(starts[0], &oracle.geo.nodes);
        two_opt(starts[0], &oracle.geo.nodes, &mut tour);
        assert_eq!(parts, split_tour(&starts, &oracle.geo.nodes, &tour));
        oracle.start_episode(0, &obs);
        let mut checked = 0;
        for _ in 0..40 {
            let action = oracle.actions(&[0], &obs).remove(0);
            let out = env.step(&action).unwrap();
            obs = env.obs();
            if out.terminated || out.truncated {
                break;
            }
            let (_, served) = oracle.geo.read(&obs);
            let left: Vec<usize> = (0..k).filter(|&n| !served[n]).collect();
            if left.len() < k {
                assert_eq!(sorted(&oracle.split(&obs)), left);
                checked += 1;
            }
        }
        assert!(checked > 5, "only {checked} states with nodes served");
    }

    /// The two evaluation missions at 50 m in which the Oracle once served no node, flying back
    /// and forth between two plans that each left a node uncovered: it now completes both.
    #[test]
    fn the_oracle_completes_the_missions_it_once_lost_at_50_m() {
        let cfg = config(50.0);
        let scene = Scene::from_config(cfg.clone()).unwrap();
        let mut oracle = Oracle::new(&scene, &BaselineConfig::default());
        let mut env = Env::new(cfg).unwrap();
        for seed in [1_000_010, 1_000_018] {
            let mut obs = env.reset(seed);
            oracle.start_episode(0, &obs);
            let mut steps = 0;
            let out = loop {
                let action = oracle.actions(&[0], &obs).remove(0);
                let out = env.step(&action).unwrap();
                steps += 1;
                obs = env.obs();
                if out.terminated || out.truncated {
                    break out;
                }
            };
            assert!(out.terminated, "seed {seed}: truncated after {steps} steps");
            assert!(steps < 100, "seed {seed}: {steps} steps");
        }
    }
}
