//! What the planners share: the scenario's geometry, reading an observation, per-UAV waypoint
//! queues and the per-lane loop.

use uavdc_proto::layout::ObsLayout;

use crate::Scene;

/// A point of the flight plane, m.
pub type P2 = [f64; 2];

/// The distance between two points.
pub fn dist(a: P2, b: P2) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// What a planner knows about the scenario.
#[derive(Clone, Debug)]
pub(crate) struct Geometry {
    pub(crate) side: f64,
    pub(crate) nodes: Vec<P2>,
    /// Longest move of one step, v_max·δ_ft.
    pub(crate) step: f64,
    pub(crate) v_max: f64,
    pub(crate) flight_time: f64,
    /// M, the UAVs of a lane.
    pub(crate) uavs: usize,
    /// Where the observation holds each UAV's position and the served flags.
    layout: ObsLayout,
    /// With altitude control, the altitude every UAV asks for: the scenario's `altitude`, where
    /// each episode starts.
    hold: Option<f32>,
}

impl Geometry {
    pub(crate) fn new(scene: &Scene) -> Self {
        let (world, cfg) = (&scene.world, &scene.world.cfg);
        Self {
            side: cfg.area_side,
            nodes: world.map.nodes.iter().map(|p| [p.x, p.y]).collect(),
            step: cfg.max_speed * cfg.flight_time,
            v_max: cfg.max_speed,
            flight_time: cfg.flight_time,
            uavs: scene.layout.uavs.len(),
            layout: scene.layout.clone(),
            hold: cfg.altitude_control.then_some(cfg.altitude as f32),
        }
    }

    /// Every UAV's position and the served flags of a lane's observation.
    pub(crate) fn read(&self, obs: &[f32]) -> (Vec<P2>, Vec<bool>) {
        let pos = (0..self.uavs)
            .map(|m| self.layout.position(obs, m, self.side))
            .collect();
        (pos, self.layout.served(obs))
    }

    /// Where the state of UAV `m` of `lane` is kept in the planners' per-UAV queues.
    pub(crate) fn slot(&self, lane: usize, m: usize) -> usize {
        lane * self.uavs + m
    }

    /// Makes the per-UAV vector `v` long enough for every UAV of `lane`, new slots made by `fill`
    /// (called only for them).
    pub(crate) fn cover<T>(&self, v: &mut Vec<T>, lane: usize, fill: impl FnMut() -> T) {
        let n = (lane + 1) * self.uavs;
        if v.len() < n {
            v.resize_with(n, fill);
        }
    }

    /// A lane's action from every UAV's `[θ, v]`, each followed by the held altitude with
    /// altitude control.
    pub(crate) fn action(&self, moves: &[[f32; 2]]) -> Vec<f32> {
        let mut a = Vec::with_capacity(moves.len() * 3);
        for &[theta, v] in moves {
            a.extend([theta, v]);
            a.extend(self.hold);
        }
        a
    }

    /// A lane's action from every UAV's `[θ, v]` and the altitude it asks for (altitude
    /// control only).
    pub(crate) fn action_at(&self, moves: &[[f32; 2]], altitudes: &[f32]) -> Vec<f32> {
        debug_assert!(self.hold.is_some() && moves.len() == altitudes.len());
        let mut a = Vec::with_capacity(moves.len() * 3);
        for (&[theta, v], &h) in moves.iter().zip(altitudes) {
            a.extend([theta, v, h]);
        }
        a
    }

    /// `[θ, v]` towards `to`, landing on it when it is within one move.
    pub(crate) fn towards(&self, from: P2, to: P2) -> [f32; 2] {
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
pub(crate) struct Waypoints {
    slots: Vec<Vec<P2>>,
}

impl Waypoints {
    pub(crate) fn set(&mut self, slot: usize, path: Vec<P2>) {
        if self.slots.len() <= slot {
            self.slots.resize(slot + 1, Vec::new());
        }
        // Stored reversed: the next waypoint is the last element.
        self.slots[slot] = path.into_iter().rev().collect();
    }

    /// The next waypoint after dropping those already reached (within `tol`).
    pub(crate) fn next(&mut self, slot: usize, pos: P2, tol: f64) -> Option<P2> {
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

/// Arrival tolerance: the observation carries positions as f32 fractions of the side.
pub(crate) const ARRIVED: f64 = 0.05;

/// How far inside the border the scan track turns, m.
pub(crate) const EDGE: f64 = 0.5;

/// Every lane's action from `f(lane, its observation)`, in order, as [`crate::Planner::actions`]
/// returns them.
pub(crate) fn per_lane(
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
