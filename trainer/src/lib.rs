//! The uavdc trainer: TD3-TDCTM (MODEL §5) on tch (libtorch, CPU), talking to environment servers
//! only over gRPC.
//!
//! Layout, in the order data flows:
//! - [`config`]: [`TrainConfig`] (every MODEL §5 hyper-parameter, scenario, tricks, seeds); TOML.
//! - [`nets`]: actor and fused twin critics with the dimension-spread layer, PyTorch-like init.
//! - [`adam`]: Adam with saveable state, PyTorch's update rule.
//! - [`kernels`]: the fused Adam pass, with the Polyak step, over flat tensors, and tensor memory
//!   lent as slices (`unsafe`, as are [`blas`] and [`shards`]).
//! - [`blas`]: MKL's `sgemm` on slices, and its per-thread thread count.
//! - [`passes`]: the update's forward and backward passes on plain buffers.
//! - [`shards`]: the update's threads (the caller's and a spinning pool), one shard of work each.
//! - [`replay`]: the replay ring, terminated and truncated kept apart.
//! - [`td3`]: the agent: target, update (sharded over threads), policy delay, Polyak.
//! - [`envs`]: lanes over one or many env-servers, with exact failover and restore.
//! - [`train`]: the training loop, checkpoints, resume.
//! - [`convergence`]: the early-stop rule, a function of the episode history.
//! - [`checkpoint`]: atomic safetensors checkpoints with JSON state.
//! - [`metrics`]: per-episode JSONL/CSV.
//! - [`tensorboard`]: the same, and the config, as TensorBoard event files.
//! - [`eval`]: the 25-episode evaluation protocol and the [`eval::Policy`] trait.
//! - [`baselines`]: Scan, ACO, RRT and the Oracle as policies.
//! - [`experiments`]: the paper's experiments E1–E8 as resumable job lists.
//! - [`plot`]: learning curves and trajectories as PNG.
//! - [`bench`]: update throughput against PyTorch eager and a matmul.
pub mod adam;
pub mod baselines;
pub mod bench;
pub mod bf16;
pub mod blas;
pub mod checkpoint;
pub mod config;
pub mod convergence;
pub mod envs;
pub mod eval;
pub mod experiments;
pub mod kernels;
pub mod metrics;
pub mod nets;
pub mod passes;
pub mod plot;
pub mod replay;
pub mod shards;
pub mod td3;
pub mod tensorboard;
pub mod train;

pub use config::TrainConfig;

/// The commit this trainer was built from (`-dirty` if tracked files differed; `unknown`
/// outside a git checkout), recorded in every run.
pub const COMMIT: &str = env!("UAVDC_COMMIT");
