//! The learner of TD3-TDCTM (MODEL §5) on tch (libtorch, CPU): what turns minibatches into
//! better networks. No environment, no I/O: the trainer crate runs it against env-servers.
//!
//! Layout, lower modules first (none uses one listed after it):
//! - [`bf16`]: bf16 rounding as libtorch does it, and the check for native bf16 products.
//! - [`aligned`]: 64-byte aligned buffers.
//! - [`fpenv`]: the threads' floating-point mode (subnormals flushed to zero, or not).
//! - [`blas`]: MKL's `sgemm` and `cblas_gemm_bf16bf16f32` on slices, per-thread thread counts.
//! - [`shards`]: the update's threads (the caller's and a spinning pool), one shard each.
//! - [`kernels`]: the fused Adam pass with the Polyak step over flat tensors, and tensor memory
//!   lent as slices (`unsafe`, as are [`blas`], [`fpenv`] and [`shards`]).
//! - [`nets`]: the fused backend's storage of the actor and the twin critics (names, shapes,
//!   PyTorch-like initial weights, one flat tensor per network and its bf16 copy).
//! - [`adam`]: Adam with saveable state, PyTorch's update rule.
//! - [`replay`]: the replay ring, terminated and truncated kept apart, and its checkpoint tensors.
//! - [`passes`]: the update's forward and backward passes on plain buffers, f32 or bf16 products.
//! - [`config`]: the hyper-parameters and the trick switches.
//! - [`td3`]: the agent: target, update (sharded over threads), policy delay, Polyak — the
//!   *fused* backend.
//! - [`reference`]: the same algorithm written with tch's modules and autograd, as a reader of
//!   CleanRL's `td3_continuous_action.py` would write it, for any list of hidden layers — the
//!   *reference* backend and the networks' one definition, which the fused passes are tested
//!   against.
//! - [`backend`]: what both backends offer (act, target, update, parameters in and out, the
//!   learner's whole state for a checkpoint).
//! - [`select`]: [`Learner`], the backend a config names.
//!
//! Examples: `prof` (the fused update's phase profile) and `backends` (both backends' updates
//! per second, side by side).
pub mod adam;
pub mod aligned;
pub mod backend;
pub mod bf16;
pub mod blas;
pub mod config;
pub mod fpenv;
pub mod kernels;
pub mod nets;
pub mod passes;
pub mod reference;
pub mod replay;
pub mod select;
pub mod shards;
pub mod td3;

pub use backend::Backend;
pub use config::{BackendKind, BcDistance, FleetLearner, Hidden, Precision, Td3Config, Tricks};
pub use select::Learner;
