//! The `env-server` binary and library over real gRPC, grouped by purpose. One test binary for
//! the crate, not one per file: each binary compiled tonic's client and server stacks again and
//! linked them again (docs/DEVELOPMENT.md).

mod auth;
mod binary;
mod churn;
mod common;
mod memory;
mod metrics;
mod tls;
