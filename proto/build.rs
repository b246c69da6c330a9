//! Compiles `uavdc/v1/env.proto` with `protox` (pure Rust, no `protoc` binary) and generates the
//! prost messages and tonic stubs from the resulting descriptor set.

use std::path::PathBuf;

use prost::Message;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let proto = "uavdc/v1/env.proto";
    println!("cargo:rerun-if-changed={proto}");
    let fds = protox::compile([proto], ["."])?;
    let out = PathBuf::from(std::env::var("OUT_DIR")?);
    std::fs::write(out.join("uavdc_descriptor.bin"), fds.encode_to_vec())?;
    tonic_prost_build::configure()
        .bytes(".uavdc.v1")
        .compile_fds(fds)?;
    Ok(())
}
