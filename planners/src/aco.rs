//! ACO's visiting orders, shared with RRT, and the ACO planner.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::geometry::{ARRIVED, Geometry, P2, Waypoints, per_lane};
use crate::tour::{aco_tour, split_tour};
use crate::{BaselineConfig, Planner, Scene};

/// Per-UAV visiting orders from ACO (indexed by [`Geometry::slot`]), shared by the planners that
/// drop served nodes.
#[derive(Debug)]
pub(crate) struct VisitOrder {
    cfg: BaselineConfig,
    rng: ChaCha8Rng,
    /// Per UAV: the nodes left to visit, next one last.
    slots: Vec<Vec<usize>>,
}

impl VisitOrder {
    pub(crate) fn new(cfg: &BaselineConfig) -> Self {
        Self {
            cfg: cfg.clone(),
            rng: ChaCha8Rng::seed_from_u64(cfg.seed),
            slots: Vec::new(),
        }
    }

    /// Plans the orders of a lane's UAVs, which start at `starts`: one UAV flies the ACO tour
    /// over `nodes`; a fleet splits that tour ([`split_tour`]) and each UAV flies the ACO tour of
    /// its part from its own start. Returns every UAV's order.
    pub(crate) fn plan(&mut self, lane: usize, starts: &[P2], nodes: &[P2]) -> Vec<Vec<usize>> {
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
    pub(crate) fn next_unserved(&mut self, slot: usize, served: &[bool]) -> Option<usize> {
        let order = self.slots.get_mut(slot)?;
        while order.last().is_some_and(|&k| served[k]) {
            order.pop();
        }
        order.last().copied()
    }

    /// Removes and returns that node.
    pub(crate) fn pop_unserved(&mut self, slot: usize, served: &[bool]) -> Option<usize> {
        let next = self.next_unserved(slot, served)?;
        self.slots[slot].pop();
        Some(next)
    }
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
    pub fn new(scene: &Scene, b: &BaselineConfig) -> Self {
        Self {
            geo: Geometry::new(scene),
            order: VisitOrder::new(b),
            paths: Waypoints::default(),
        }
    }
}

impl Planner for Aco {
    fn name(&self) -> &'static str {
        "aco"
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
