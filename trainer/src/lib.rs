//! The uavdc trainer: TD3-TDCTM (SPEC §5) on tch (libtorch, CPU), talking to environment servers
//! only over gRPC.
//!
//! Layout, in the order data flows:
//! - [`config`]: [`TrainConfig`] (every SPEC §5 hyper-parameter, scenario, tricks, seeds); TOML.
//! - [`nets`]: actor and fused twin critics with the dimension-spread layer, PyTorch-like init.
//! - [`adam`]: Adam with saveable state, PyTorch's update rule.
//! - [`replay`]: the replay ring, terminated and truncated kept apart.
//! - [`td3`]: the agent: target, update, policy delay, Polyak.
pub mod adam;
pub mod config;
pub mod nets;
pub mod replay;
pub mod td3;

pub use config::TrainConfig;
