//! The uavdc simulation core: a UAV collecting data from IoT ground nodes in a 3D city, exactly as
//! `docs/MODEL.md` §1–4 state it. A plain library: no async, no I/O, no clock, so a test,
//! a benchmark and the gRPC service step the very same code. Same scenario seed, episode seeds and
//! actions give bit-identical results.
//!
//! Layout, in the order data flows:
//! - [`config`]: [`ScenarioConfig`], every model parameter with its default; TOML/JSON; validation.
//! - [`map`]: the ITU-R P.1410 lattice or an explicit map, and the ground nodes.
//! - [`los`]: exact segment/box line-of-sight with a uniform-grid index that stays exact.
//! - [`channel`]: path loss, Rician/Rayleigh fading, SNR, coverage radius.
//! - [`energy`]: rotary-wing propulsion power.
//! - [`world`]: [`World`], a built scenario shared read-only by every lane.
//! - [`env`]: [`Lane`], one mission's state and its step; [`Env`], a lane with its own world.
//! - [`vec_env`]: [`VecEnv`], N lanes stepped by one call, with the autoreset rule.
//! - [`error`]: typed errors naming the offending field.
//!
//! ```
//! use std::sync::Arc;
//! use uavdc_sim::{Autoreset, ScenarioConfig, StepBatch, VecEnv, World};
//!
//! let world = Arc::new(World::new(ScenarioConfig::default()).unwrap());
//! let mut env = VecEnv::new(world, 4, Autoreset::SameStep);
//! let mut obs = Vec::new();
//! env.reset(None, &[1, 2, 3, 4], &mut obs, None).unwrap();
//! let mut out = StepBatch::default();
//! env.step(&[0.0, 20.0, 1.0, 20.0, 2.0, 20.0, 3.0, 20.0], &mut out, false).unwrap();
//! assert_eq!(out.rewards.len(), 4);
//! assert_eq!(out.obs.len(), 4 * 53);
//! ```

pub mod channel;
pub mod config;
pub mod energy;
pub mod env;
pub mod error;
pub mod geometry;
pub mod los;
pub mod map;
pub mod vec_env;
pub mod world;

pub use config::{Propulsion, ScenarioConfig};
pub use env::{Env, EpisodeMetrics, Lane, LaneStatus, StepInfo, StepOutcome, UavInfo};
pub use error::{ConfigError, FieldError, SimError};
pub use map::{Building, CityMap, ExplicitMap, Point};
pub use vec_env::{Autoreset, Finished, StepBatch, VecEnv, next_episode_seed};
pub use world::{ActionError, World};

/// The simulator's revision: raised whenever a change alters what it computes for the same
/// scenario, seeds and actions (the digests of `the_paper_model_is_bit_identical_to_the_single_uav_simulator`
/// change with it for the paper's model), so that a stored evaluation (the trainer's caches of the
/// planners' evaluations) is not reused across it.
pub const REVISION: u32 = 1;

#[cfg(test)]
mod tests;
