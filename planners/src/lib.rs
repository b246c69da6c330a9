//! The non-learning planners of MODEL §6, for one UAV or a fleet (§8), each driving a group of
//! lanes from their observations the way TD3 does.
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
//!   points, 2-opt and or-opt for the order, a node a move stopped covering put back by cheapest
//!   insertion, nodes covered on the way dropped) and flies it.
//! - [`AltitudeOracle`] (`oracle-alt`, not among the tables' [`NAMES`]): with altitude control,
//!   the Oracle at the altitude each UAV's planned tour is predicted fastest at; without it, the
//!   Oracle.
//!
//! With a fleet every planner shares the work out between the UAVs, and with one UAV each flies
//! exactly as above:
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
//! With altitude control they hold the scenario's altitude (where every episode starts), but for
//! the altitude Oracle, which chooses one per UAV and mission. None plans
//! around `min_separation`: a move it cancels is tried again at the next step.
//!
//! A planner knows the scenario through a [`Scene`]: a group's Describe reply (its parameters, its
//! map and the spec's observation layout), so it reads each UAV's position and the served flags
//! by the fields' names. All are seeded and deterministic; every parameter comes from
//! [`BaselineConfig`].
//!
//! ```
//! use uavdc_planners::{BaselineConfig, Scene};
//! use uavdc_sim::ScenarioConfig;
//!
//! let scene = Scene::from_config(ScenarioConfig { num_nodes: Some(5), ..Default::default() })?;
//! let mut greedy = uavdc_planners::by_name("greedy", &scene, &BaselineConfig::default())?;
//! let world = &scene.world;
//! let obs = vec![0.0; world.obs_dim()];
//! greedy.start_episode(0, &obs);
//! let actions = greedy.actions(&[0], &obs);
//! assert_eq!(actions[0].len(), 2); // [θ, v] towards the nearest node
//! # Ok::<(), uavdc_planners::PlannerError>(())
//! ```

mod aco;
mod config;
mod geometry;
mod greedy;
mod oracle;
mod oracle_alt;
mod rrt;
mod scan;
mod tour;

pub use aco::Aco;
pub use config::BaselineConfig;
pub use greedy::Greedy;
pub use oracle::Oracle;
pub use oracle_alt::AltitudeOracle;
pub use rrt::{Rrt, rrt_path};
pub use scan::{Scan, scan_band, scan_track};
pub use tour::{
    aco_tour, distinct_goals, nearest_neighbour_tour, split_tour, tour_length, two_opt,
};

use uavdc_proto::layout::{LayoutError, ObsLayout};
use uavdc_proto::v1 as pb;
use uavdc_sim::{ConfigError, ScenarioConfig, World};

/// A planner driving lanes: the same contract as the trainer's evaluation policies.
pub trait Planner: std::fmt::Debug {
    /// Its name in [`PLANNERS`].
    fn name(&self) -> &'static str;
    /// A lane starts an episode from `obs` (a planner plans from the UAVs' starts; Greedy
    /// flight needs no plan).
    fn start_episode(&mut self, _lane: usize, _obs: &[f32]) {}
    /// One action per lane of `lanes` (global indices), from their observations `obs`, one
    /// after the other: every UAV's `[θ, v]` (and `h` with altitude control), in order.
    fn actions(&mut self, lanes: &[usize], obs: &[f32]) -> Vec<Vec<f32>>;
}

/// What cannot become a planner.
#[derive(Debug, thiserror::Error)]
pub enum PlannerError {
    /// Not one of [`PLANNERS`].
    #[error("unknown planner {0:?}: expected one of {names}", names = PLANNERS.join(", "))]
    Unknown(String),
    /// A Describe reply without a part the planners need.
    #[error("the Describe reply carries no {0}")]
    Describe(&'static str),
    /// The described scenario does not rebuild.
    #[error("the described scenario: {0}")]
    Scenario(#[from] ConfigError),
    /// The spec's observation lacks a field.
    #[error(transparent)]
    Layout(#[from] LayoutError),
    /// The spec and the map disagree.
    #[error("the spec has {spec} nodes and the map {map}")]
    Nodes {
        /// K in the spec.
        spec: usize,
        /// Nodes of the described map.
        map: usize,
    },
}

/// What a planner knows of a scenario: its world (the map, its exact LoS and the channel) and
/// where a lane's observation holds each field.
#[derive(Debug)]
pub struct Scene {
    /// The scenario's world.
    pub world: World,
    /// The observation's fields.
    pub layout: ObsLayout,
}

impl Scene {
    /// The scene of a group from its Describe reply: the scenario's parameters with the described
    /// buildings and nodes as an explicit map, and the spec's observation layout.
    pub fn from_describe(d: &pb::DescribeResponse) -> Result<Self, PlannerError> {
        let spec = d.spec.as_ref().ok_or(PlannerError::Describe("spec"))?;
        let scenario = d
            .scenario
            .as_ref()
            .ok_or(PlannerError::Describe("scenario"))?;
        let mut cfg = uavdc_proto::convert::scenario_from_proto(Some(scenario));
        cfg.num_nodes = None;
        cfg.map = Some(uavdc_proto::convert::map_from_proto(&d.buildings, &d.nodes));
        let world = World::new(cfg)?;
        let layout = ObsLayout::from_spec(spec)?;
        if layout.served.len() != world.num_nodes() {
            return Err(PlannerError::Nodes {
                spec: layout.served.len(),
                map: world.num_nodes(),
            });
        }
        Ok(Self { world, layout })
    }

    /// The scene of a scenario built here (no server): its world and the observation layout the
    /// simulator names.
    pub fn from_config(cfg: ScenarioConfig) -> Result<Self, PlannerError> {
        let world = World::new(cfg)?;
        let fields = world.observation_layout();
        let names: Vec<&str> = fields.iter().map(|f| f.0.as_str()).collect();
        let layout = ObsLayout::from_names(
            &names,
            world.num_nodes(),
            world.num_uavs(),
            world.cfg.altitude_control,
        )?;
        Ok(Self { world, layout })
    }
}

/// The planners' revision: raised whenever a change alters what any planner flies, so that a
/// stored evaluation of a planner (the experiments keep one per scenario) is not reused across
/// it. 2: the Oracle puts back every node a reordering of its tour stopped covering.
pub const REVISION: u32 = 2;

/// The baselines by name, in the order the tables show them (every experiment's).
pub const NAMES: [&str; 5] = ["scan", "aco", "rrt", "greedy", "oracle"];

/// The altitude Oracle's name ([`AltitudeOracle`]): the experiments with altitude control add it
/// to their baselines.
pub const ORACLE_ALT: &str = "oracle-alt";

/// Every planner by name: [`NAMES`] and [`ORACLE_ALT`].
pub const PLANNERS: [&str; 6] = ["scan", "aco", "rrt", "greedy", "oracle", ORACLE_ALT];

/// Whether `name` is one of [`PLANNERS`] (an error naming them otherwise).
pub fn check_name(name: &str) -> Result<&'static str, PlannerError> {
    PLANNERS
        .into_iter()
        .find(|n| *n == name)
        .ok_or_else(|| PlannerError::Unknown(name.to_owned()))
}

/// A planner by name (one of [`PLANNERS`]) for `scene`.
pub fn by_name(
    name: &str,
    scene: &Scene,
    cfg: &BaselineConfig,
) -> Result<Box<dyn Planner>, PlannerError> {
    Ok(match check_name(name)? {
        "scan" => Box::new(Scan::new(scene, cfg)),
        "aco" => Box::new(Aco::new(scene, cfg)),
        "rrt" => Box::new(Rrt::new(scene, cfg)),
        "greedy" => Box::new(Greedy::new(scene)),
        "oracle" => Box::new(Oracle::new(scene, cfg)),
        // ORACLE_ALT, the last of PLANNERS.
        _ => Box::new(AltitudeOracle::new(scene, cfg)),
    })
}
