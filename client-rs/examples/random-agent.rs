//! docs/RUST-CLIENT.md's Rust agent (kept equal to it by a test, and as short as it is shown there):
//! scripted headings at full speed on 8 lanes of one server.
//! Run: `cargo run -p uavdc-client --example random-agent` against a server on 50051.

use uavdc_client::{Client, ConnectOptions, pb};

#[rustfmt::skip]
#[tokio::main]
async fn main() -> Result<(), uavdc_client::Error> {
    let client = Client::connect("http://127.0.0.1:50051", &ConnectOptions::default()).await?;
    let scenario = pb::Scenario { num_nodes: Some(25), ..Default::default() };
    let group = client.create_group(scenario, 8, pb::AutoresetMode::AutoresetSameStep).await?;
    let _obs = group.reset(&[0, 1, 2, 3, 4, 5, 6, 7]).await?; // [8][obs_dim], f32
    for t in 0..1000 {
        let actions: Vec<f32> = (0..8).flat_map(|l| [((t + l) % 628) as f32 / 100.0, 20.0]).collect();
        for end in group.step(&actions).await?.finished {
            println!("lane {} ended: {:?}", end.lane, end.metrics);
        }
    }
    group.close().await
}
