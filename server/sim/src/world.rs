//! A built scenario: the resolved configuration, the map, the LoS index and every constant the
//! step needs, computed once and shared read-only by all lanes.

use crate::channel::Channel;
use crate::config::ScenarioConfig;
use crate::energy::propulsion_power;
use crate::error::ConfigError;
use crate::los::LosGrid;
use crate::map::CityMap;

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
    /// H².
    pub(crate) altitude2: f64,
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
        let cell = match &cfg.map {
            None => cfg.lattice().pitch,
            // About one building per cell on average, never finer than side/1024.
            Some(m) => (cfg.area_side / (m.buildings.len().max(1) as f64).sqrt())
                .max(cfg.area_side / 1024.0),
        };
        let grid = LosGrid::new(&map.buildings, cfg.area_side, cell);
        let channel = Channel::new(&cfg);
        let k = map.nodes.len();
        Ok(Self {
            node_x: map.nodes.iter().map(|p| p.x).collect(),
            node_y: map.nodes.iter().map(|p| p.y).collect(),
            altitude2: cfg.altitude * cfg.altitude,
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

    /// K, the number of nodes.
    pub fn num_nodes(&self) -> usize {
        self.k
    }

    /// Observation length 2K + 3.
    pub fn obs_dim(&self) -> usize {
        2 * self.k + 3
    }

    /// Horizontal LoS coverage radius at the altitude with unit fading, m.
    pub fn coverage_radius(&self) -> f64 {
        self.channel.los_coverage_radius(self.cfg.altitude)
    }

    /// Names and bounds of the observation, in order (MODEL §4).
    pub fn observation_layout(&self) -> Vec<(String, f32, f32)> {
        let mut out = Vec::with_capacity(self.obs_dim());
        out.extend((0..self.k).map(|i| (format!("b_{}", i + 1), 0.0, 1.0)));
        out.extend((0..self.k).map(|i| (format!("c_{}", i + 1), 0.0, 1.0)));
        out.push(("x/D".into(), 0.0, 1.0));
        out.push(("y/D".into(), 0.0, 1.0));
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
