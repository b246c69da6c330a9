//! RRT legs along the ACO order.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::aco::VisitOrder;
use crate::geometry::{ARRIVED, Geometry, P2, Waypoints, dist, per_lane};
use crate::{BaselineConfig, Planner, Scene};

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
    pub fn new(scene: &Scene, b: &BaselineConfig) -> Self {
        let (cfg, world) = (&scene.world.cfg, &scene.world);
        Self {
            geo: Geometry::new(scene),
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

impl Planner for Rrt {
    fn name(&self) -> &'static str {
        "rrt"
    }

    fn start_episode(&mut self, lane: usize, obs: &[f32]) {
        let (starts, _) = self.geo.read(obs);
        self.geo.cover(&mut self.target, lane, || None);
        self.order.plan(lane, &starts, &self.geo.nodes);
        for u in 0..self.geo.uavs {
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

#[cfg(test)]
mod tests {
    use rand::SeedableRng;

    use super::*;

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
