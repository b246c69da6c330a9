//! End-to-end tests against a real `env-server` on `127.0.0.1:0` over real gRPC, grouped by purpose.

#![allow(clippy::unwrap_used)]

mod bad_input;
mod fleet;
mod services;
mod session;
mod unary;
