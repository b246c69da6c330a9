//! The uavdc wire contract, compiled from `proto/uavdc/v1/env.proto` (the single source of truth).
//!
//! Layout:
//! - [`v1`]: the generated messages, the `Env` client and the `Env` server trait.
//! - [`FILE_DESCRIPTOR_SET`]: the encoded descriptors, for server reflection.
//! - [`PROTOCOL_VERSION`]: bumped on every incompatible change of the `.proto` file.
//! - [`convert`]: observation packing, and with the `sim` feature the conversions between the
//!   messages and the simulation core's types.
//! - [`auth`]: the token-file format that the server and the clients share.
//! - [`layout`]: where each field of a lane's observation lies, read from the spec.

pub mod auth;
pub mod convert;
pub mod layout;

/// The generated code of package `uavdc.v1`.
#[allow(
    missing_debug_implementations,
    clippy::all,
    clippy::pedantic,
    clippy::unwrap_used
)]
pub mod v1 {
    tonic::include_proto!("uavdc.v1");
}

/// The encoded `FileDescriptorSet` of `uavdc.v1`, for `tonic-reflection`.
pub const FILE_DESCRIPTOR_SET: &[u8] = tonic::include_file_descriptor_set!("uavdc_descriptor");

/// The protocol version a server reports in `EnvSpec.protocol_version`.
pub const PROTOCOL_VERSION: u32 = 1;
