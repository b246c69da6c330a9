//! The trainer end to end against real env-servers over gRPC, grouped by purpose. One test binary
//! for the crate, not one per file (docs/DEVELOPMENT.md).

mod auth;
mod baselines;
mod experiments;
mod learning;
mod tensorboard;
mod train;
