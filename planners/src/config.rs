//! The planners' parameters.

use serde::{Deserialize, Serialize};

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
    /// Altitude Oracle: spacing of its candidate altitudes above h_min, m.
    pub oracle_altitude_step: f64,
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
            oracle_altitude_step: 10.0,
        }
    }
}
