//! The uavdc trainer: TD3-TDCTM (MODEL §5) on tch (libtorch, CPU), talking to environment servers
//! only over gRPC.
//!
//! The learner itself (networks, the fused update passes, Adam, replay, the reference backend)
//! is the `uavdc-learner` crate, re-exported here under its old module paths; the lanes over the
//! servers are the `uavdc-client` crate's. This crate runs them:
//! - [`config`]: [`TrainConfig`] (the learner's hyper-parameters and tricks, the scenario, seeds,
//!   evaluation, convergence, baselines); TOML.
//! - [`envs`]: the servers a command uses (given, or an embedded one) and the CA and token of
//!   its connections.
//! - [`train`]: the training loop, checkpoints, resume.
//! - [`convergence`]: the early-stop rule, a function of the episode history.
//! - [`checkpoint`]: atomic safetensors checkpoints with JSON state.
//! - [`metrics`]: per-episode JSONL/CSV.
//! - [`tensorboard`]: the same, and the config, as TensorBoard event files.
//! - [`eval`]: the 25-episode evaluation protocol and the [`eval::Policy`] trait.
//! - [`missions`]: the named mission sets (`paper`, `validation`, `test`).
//! - [`stats`]: Wilson intervals, IQM, stratified bootstrap, probability of improvement,
//!   performance profiles (rliable's aggregates).
//! - [`baselines`]: Scan, ACO, RRT, Greedy flight and the planner as policies.
//! - [`baseline_cache`]: their evaluations, cached by scenario, missions and revisions.
//! - [`experiments`]: the paper's experiments E1–E8 as resumable job lists.
//! - [`nstep`]: n-step returns' per-lane windows (`[td3] n_step`, beyond the paper).
//! - [`fleet`]: the shared fleet learner's per-UAV transitions (`[td3] fleet`, beyond the paper).
//! - [`teacher`]: a planner as teacher (`[teacher]`, beyond the paper): demonstrations and
//!   labels of the learner's states.
//! - [`plot`]: learning curves and trajectories as PNG.
//! - [`bench`]: update throughput against PyTorch eager and a matmul.
pub mod baseline_cache;
pub mod baselines;
pub mod bench;
pub mod checkpoint;
pub mod config;
pub mod convergence;
pub mod envs;
pub mod eval;
pub mod experiments;
pub mod fleet;
pub mod metrics;
pub mod missions;
pub mod nstep;
pub mod plot;
pub mod stats;
pub mod teacher;
pub mod tensorboard;
pub mod train;

pub use config::TrainConfig;
/// The learner's modules, under their old paths (`uavdc_trainer::td3` and the rest).
pub use uavdc_learner::{adam, bf16, blas, kernels, nets, passes, replay, shards, td3};

/// The commit this trainer was built from (`-dirty` if tracked files differed; `unknown`
/// outside a git checkout), recorded in every run.
pub const COMMIT: &str = env!("UAVDC_COMMIT");
