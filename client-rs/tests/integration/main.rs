//! The client against real env-servers on 127.0.0.1:0 over real gRPC, grouped by purpose. One
//! test binary for the crate, not one per file (docs/DEVELOPMENT.md).

mod client;
mod common;
mod discovery;
