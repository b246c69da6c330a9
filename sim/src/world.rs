//! A built scenario: the resolved configuration, the map, the LoS index and every constant the
//! step needs, computed once and shared read-only by all lanes.

use crate::channel::Channel;
use crate::config::ScenarioConfig;
use crate::energy::propulsion_power;
use crate::error::ConfigError;
use crate::los::LosGrid;
use crate::map::{Building, CityMap, Point, lattice_footprints};

/// The LoS grid's cell edge for a validated scenario: the lattice pitch, or for an explicit map
/// about one building per cell on average, never finer than side/1024.
fn grid_cell(cfg: &ScenarioConfig) -> f64 {
    match &cfg.map {
        None => cfg.lattice().pitch,
        Some(m) => {
            (cfg.area_side / (m.buildings.len().max(1) as f64).sqrt()).max(cfg.area_side / 1024.0)
        }
    }
}

/// `what` of UAV `u` (0-based) in a fleet of `m`: `what` alone for one UAV, else `what_{u+1}`.
fn uav_name(what: &str, u: usize, m: usize) -> String {
    if m == 1 {
        what.to_owned()
    } else {
        format!("{what}_{}", u + 1)
    }
}

/// What is wrong with one lane's action.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ActionError {
    /// The offending component's index within the lane's action (`None`: the length is wrong).
    pub index: Option<usize>,
    /// Its name, e.g. `theta`, or `h_2` (UAV 2's altitude) in a fleet.
    pub component: String,
    /// What is wrong with it, including the value received.
    pub problem: String,
}

/// An immutable scenario, ready to be stepped.
#[derive(Clone, Debug)]
pub struct World {
    /// The configuration it was built from (validated).
    pub cfg: ScenarioConfig,
    /// Buildings and nodes.
    pub map: CityMap,
    /// Exact LoS acceleration structure over the buildings.
    pub grid: LosGrid,
    /// Channel constants.
    pub channel: Channel,
    /// K.
    pub(crate) k: usize,
    /// Node x coordinates, contiguous for the sensing loop.
    pub(crate) node_x: Vec<f64>,
    /// Node y coordinates.
    pub(crate) node_y: Vec<f64>,
    /// M, UAVs per lane.
    pub(crate) m: usize,
    /// h_min and h_max with altitude control (both `altitude` without it), m.
    pub(crate) altitude_range: (f64, f64),
    /// Largest altitude change in one step, m: climb rate × δ_ft.
    pub(crate) max_climb: f64,
    /// P(0), W: hover power (MODEL §3).
    pub(crate) hover_power: f64,
    /// P_ob (MODEL §4).
    pub(crate) boundary_penalty: f64,
    /// 1 / (K·κ_cov): normalises ζ for the observation and the reward (MODEL §4).
    pub(crate) zeta_scale: f64,
}

impl World {
    /// Validates `cfg` and builds the scenario.
    ///
    /// ```
    /// let world = uavdc_sim::World::new(uavdc_sim::ScenarioConfig::default()).unwrap();
    /// assert_eq!(world.map.buildings.len(), 144);
    /// assert_eq!(world.map.nodes.len(), 25);
    /// ```
    pub fn new(cfg: ScenarioConfig) -> Result<Self, ConfigError> {
        cfg.validate()?;
        let map = CityMap::generate(&cfg)?;
        let grid = LosGrid::new(&map.buildings, cfg.area_side, grid_cell(&cfg));
        let channel = Channel::new(&cfg);
        let k = map.nodes.len();
        Ok(Self {
            node_x: map.nodes.iter().map(|p| p.x).collect(),
            node_y: map.nodes.iter().map(|p| p.y).collect(),
            m: cfg.num_uavs as usize,
            altitude_range: if cfg.altitude_control {
                (cfg.altitude_min(), cfg.altitude_max)
            } else {
                (cfg.altitude, cfg.altitude)
            },
            max_climb: cfg.climb_rate * cfg.flight_time,
            hover_power: propulsion_power(&cfg.propulsion, 0.0),
            boundary_penalty: cfg.boundary_penalty(),
            zeta_scale: 1.0 / (k as f64 * cfg.kappa_cov),
            k,
            grid,
            channel,
            map,
            cfg,
        })
    }

    /// The bytes a world built from the validated `cfg` will hold, computed from the scenario
    /// without building it: the buildings (the map's and the LoS grid's copies, and the explicit
    /// map kept in the configuration), the grid's offsets (one per cell) and indices (one per
    /// building and cell it touches), the nodes (map, configuration, coordinate arrays) and the
    /// struct itself. Equals [`World::heap_bytes`] of the built world, except that a lattice
    /// building whose drawn height is exactly 0 would be counted in the grid though it is left out
    /// (tested). Temporary buffers of the build are not counted.
    pub fn estimated_bytes(cfg: &ScenarioConfig) -> u64 {
        let b = size_of::<Building>() as u64;
        let p = size_of::<Point>() as u64;
        let k = u64::from(cfg.k());
        let side = cfg.area_side;
        let (buildings, grid) = match &cfg.map {
            Some(m) => (
                // The configuration's copy and the map's.
                2 * (m.buildings.len() as u64 * b + k * p),
                LosGrid::estimated_bytes(m.buildings.iter().copied(), side, grid_cell(cfg)),
            ),
            None => (
                cfg.building_count() * b + k * p,
                LosGrid::estimated_bytes(lattice_footprints(cfg), side, grid_cell(cfg)),
            ),
        };
        size_of::<Self>() as u64 + buildings + grid + 2 * k * size_of::<f64>() as u64
    }

    /// The bytes this world holds: its buffers' capacities and the struct itself (what
    /// [`World::estimated_bytes`] predicts).
    pub fn heap_bytes(&self) -> u64 {
        let b = size_of::<Building>();
        let p = size_of::<Point>();
        let cfg_map = self
            .cfg
            .map
            .as_ref()
            .map_or(0, |m| m.buildings.capacity() * b + m.nodes.capacity() * p);
        let map = self.map.buildings.capacity() * b + self.map.nodes.capacity() * p;
        let nodes = (self.node_x.capacity() + self.node_y.capacity()) * size_of::<f64>();
        (size_of::<Self>() + cfg_map + map + nodes) as u64 + self.grid.heap_bytes()
    }

    /// K, the number of nodes.
    pub fn num_nodes(&self) -> usize {
        self.k
    }

    /// M, the UAVs of one lane.
    pub fn num_uavs(&self) -> usize {
        self.m
    }

    /// Observation length: 2K + 3 in the paper's model (see [`ScenarioConfig::obs_dim`]).
    pub fn obs_dim(&self) -> usize {
        self.cfg.obs_dim()
    }

    /// Action components per lane: `[θ, v]` or `[θ, v, h]` for each UAV, in UAV order.
    pub fn action_dim(&self) -> usize {
        self.cfg.action_dim()
    }

    /// The altitudes an action may ask for, `[h_min, h_max]` (both `altitude` without altitude
    /// control), m.
    pub fn altitude_range(&self) -> (f64, f64) {
        self.altitude_range
    }

    /// Names and bounds of one lane's action components, in order (MODEL §4, §8): the heading
    /// wraps and the speed is clipped, so any finite value is accepted for those two; the
    /// altitude must lie within its bounds.
    pub fn action_layout(&self) -> Vec<(String, f32, f32)> {
        let (lo, hi) = self.altitude_range;
        let mut out = Vec::with_capacity(self.action_dim());
        for u in 0..self.m {
            let name = |what: &str| uav_name(what, u, self.m);
            out.push((name("theta"), 0.0, std::f32::consts::TAU));
            out.push((name("v"), 0.0, self.cfg.max_speed as f32));
            if self.cfg.altitude_control {
                out.push((name("h"), lo as f32, hi as f32));
            }
        }
        out
    }

    /// Checks one lane's action without applying it: its length, every component finite and
    /// each altitude within `[h_min, h_max]` (compared in f32, as the bounds are sent).
    pub fn check_action(&self, action: &[f32]) -> Result<(), ActionError> {
        let per = self.cfg.uav_action_dim();
        if action.len() != self.action_dim() {
            return Err(ActionError {
                index: None,
                component: "action".into(),
                problem: format!(
                    "must hold {} values ({} UAV(s) × {per}), got {}",
                    self.action_dim(),
                    self.m,
                    action.len()
                ),
            });
        }
        let (lo, hi) = self.altitude_range;
        let (lo, hi) = (lo as f32, hi as f32);
        for (i, &a) in action.iter().enumerate() {
            let (u, c) = (i / per, i % per);
            let fail = |problem: String| ActionError {
                index: Some(i),
                component: uav_name(["theta", "v", "h"][c], u, self.m),
                problem,
            };
            if !a.is_finite() {
                return Err(fail(format!("must be finite, got {a}")));
            }
            if c == 2 && !(lo..=hi).contains(&a) {
                return Err(fail(format!(
                    "must lie in [altitude_min, altitude_max] = [{lo}, {hi}], got {a}"
                )));
            }
        }
        Ok(())
    }

    /// Horizontal LoS coverage radius at the scenario's altitude (the start altitude with
    /// altitude control) with unit fading, m.
    pub fn coverage_radius(&self) -> f64 {
        self.channel.los_coverage_radius(self.cfg.altitude)
    }

    /// Names and bounds of the observation, in order (MODEL §4).
    pub fn observation_layout(&self) -> Vec<(String, f32, f32)> {
        let mut out = Vec::with_capacity(self.obs_dim());
        out.extend((0..self.k).map(|i| (format!("b_{}", i + 1), 0.0, 1.0)));
        out.extend((0..self.k).map(|i| (format!("c_{}", i + 1), 0.0, 1.0)));
        for u in 0..self.m {
            out.push((uav_name("x", u, self.m) + "/D", 0.0, 1.0));
            out.push((uav_name("y", u, self.m) + "/D", 0.0, 1.0));
            if self.cfg.altitude_control {
                out.push((uav_name("h", u, self.m) + "/h_max", 0.0, 1.0));
            }
        }
        let (lo, hi) = self.zeta_bounds();
        out.push(("zeta/(K*kappa_cov)".into(), lo as f32, hi as f32));
        out
    }

    /// Bounds of the normalised pheromone: it gains at most K·κ_cov in an episode and loses at most
    /// κ_dis + P_ob per step.
    fn zeta_bounds(&self) -> (f64, f64) {
        let c = &self.cfg;
        let lo = -f64::from(c.max_steps) * (c.kappa_dis + self.boundary_penalty) * self.zeta_scale;
        (lo.min(0.0), 1.0)
    }
}
