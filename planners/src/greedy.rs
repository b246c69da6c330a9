//! Greedy flight.

use crate::geometry::{Geometry, per_lane};
use crate::tour::distinct_goals;
use crate::{Planner, Scene};

/// Greedy flight: at every step, towards the nearest node not yet served, at up to v_max,
/// landing on it; hovers once every node is served. Knows the node positions only. A fleet's UAVs
/// head for distinct nodes ([`distinct_goals`]); one left without a node hovers.
#[derive(Debug)]
pub struct Greedy {
    geo: Geometry,
}

impl Greedy {
    /// Greedy flight over the scenario's nodes.
    pub fn new(scene: &Scene) -> Self {
        Self {
            geo: Geometry::new(scene),
        }
    }
}

impl Planner for Greedy {
    fn name(&self) -> &'static str {
        "greedy"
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
