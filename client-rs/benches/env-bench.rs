//! `env-bench`: gRPC figures of `env-server`, client and server on the same machine.
//!
//! On one `Session` stream it measures, in the same run:
//! - the round trip of an empty `Ping` (the floor any call pays),
//! - the round trip of a single-lane `Step` (per-step info off), and its ratio to the ping,
//! - batched stepping, 64 lanes per request, in environment steps per second, one request in
//!   flight and with two pipelined;
//! - and, for reference, the unary `Step` round trip.
//!
//! Without `--addr` it starts the `env-server` binary of the same build (`target/release/env-server`
//! for `cargo bench`, or `UAVDC_ENV_SERVER`) on `127.0.0.1:0` as a separate process, so the
//! figures include both processes sharing the machine's cores.
//!
//! Run: `cargo build --release -p uavdc-server && cargo bench -p uavdc-client --bench env-bench`
//! (options after `--`, e.g. `-- --k 40 --seconds 10`).

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use clap::Parser;
use uavdc_client::pb::session_request::Kind as Rq;
use uavdc_client::{ConnectOptions, Connection, ServerProcess, Session, pb};

#[derive(Debug, Parser)]
#[command(
    name = "env-bench",
    about = "gRPC latency and throughput of env-server"
)]
struct Args {
    /// Server URL (e.g. http://127.0.0.1:50051); default: start ./env-server on port 0.
    #[arg(long)]
    addr: Option<String>,
    /// K, nodes per scenario.
    #[arg(long, default_value_t = 25)]
    k: u32,
    /// Lanes per batched request.
    #[arg(long, default_value_t = 64)]
    lanes: u32,
    /// Round trips per latency figure.
    #[arg(long, default_value_t = 20_000)]
    iters: usize,
    /// Seconds per throughput figure.
    #[arg(long, default_value_t = 5.0)]
    seconds: f64,
    /// Passed by `cargo bench`; ignored.
    #[arg(long, hide = true)]
    bench: bool,
}

/// Median and 90th percentile, µs.
fn quantiles(mut v: Vec<f64>) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    (v[v.len() / 2], v[v.len() * 9 / 10])
}

fn actions(lanes: u32, t: usize) -> Vec<f32> {
    (0..lanes as usize)
        .flat_map(|l| [((t * 7 + l * 13) % 628) as f32 / 100.0, 20.0])
        .collect()
}

async fn create(st: &mut Session, k: u32, lanes: u32) -> anyhow::Result<u64> {
    let scenario = pb::Scenario {
        num_nodes: Some(k),
        ..Default::default()
    };
    let g = st
        .create_group(scenario, lanes, pb::AutoresetMode::AutoresetSameStep)
        .await?;
    st.reset(&g, &(0..u64::from(lanes)).collect::<Vec<_>>())
        .await?;
    Ok(g.id)
}

fn step(id: u64, lanes: u32, t: usize) -> Rq {
    Rq::Step(pb::StepRequest {
        lanes: vec![],
        group_id: id,
        actions: actions(lanes, t),
        want_info: false,
    })
}

/// `UAVDC_ENV_SERVER`, or the `env-server` of this build: beside this binary (a copy run by hand)
/// or one folder up (`target/<profile>/deps/` under `cargo bench`).
fn server_binary() -> anyhow::Result<PathBuf> {
    if let Some(p) = std::env::var_os("UAVDC_ENV_SERVER") {
        return Ok(p.into());
    }
    let exe = std::env::current_exe()?;
    let dir = exe.parent().context("no folder")?;
    [dir.join("env-server"), dir.join("../env-server")]
        .into_iter()
        .find(|p| p.is_file())
        .with_context(|| {
            format!(
                "no env-server next to {} (cargo build --release -p uavdc-server, or set UAVDC_ENV_SERVER)",
                exe.display()
            )
        })
}

fn spawn_server() -> anyhow::Result<ServerProcess> {
    let server = server_binary()?;
    ServerProcess::local(&server, &["--log", "warn"])
        .with_context(|| format!("{} (build it with the same profile)", server.display()))
}

async fn bench(args: &Args, url: String) -> anyhow::Result<()> {
    let conn = Connection::connect(&url, &ConnectOptions::default()).await?;
    let mut st = Session::open(&conn).await?;
    let single = create(&mut st, args.k, 1).await?;
    let batched = create(&mut st, args.k, args.lanes).await?;
    let warm = args.iters / 10 + 1;

    // Interleave ping and step samples so both see the same machine state.
    let (mut ping, mut stepl) = (
        Vec::with_capacity(args.iters),
        Vec::with_capacity(args.iters),
    );
    for t in 0..args.iters + warm {
        let a = Instant::now();
        st.call(Rq::Ping(pb::Ping::default())).await?;
        let b = Instant::now();
        st.call(step(single, 1, t)).await?;
        let c = Instant::now();
        if t >= warm {
            ping.push((b - a).as_secs_f64() * 1e6);
            stepl.push((c - b).as_secs_f64() * 1e6);
        }
    }
    let (ping_med, ping_p90) = quantiles(ping);
    let (step_med, step_p90) = quantiles(stepl);

    let mut unary = Vec::with_capacity(args.iters / 4);
    for t in 0..args.iters / 4 {
        let a = Instant::now();
        conn.raw()
            .step(conn.request(pb::StepRequest {
                lanes: vec![],
                group_id: single,
                actions: actions(1, t),
                want_info: false,
            }))
            .await?;
        unary.push(a.elapsed().as_secs_f64() * 1e6);
    }
    let (unary_med, unary_p90) = quantiles(unary);

    let window = Duration::from_secs_f64(args.seconds);
    let mut rates = Vec::new();
    for depth in [1usize, 2] {
        let start = Instant::now();
        let mut t = 0;
        let mut done = 0u64;
        for _ in 0..depth {
            st.send(step(batched, args.lanes, t)).await?;
            t += 1;
        }
        while start.elapsed() < window {
            st.recv().await?;
            done += 1;
            st.send(step(batched, args.lanes, t)).await?;
            t += 1;
        }
        for _ in 0..depth {
            st.recv().await?;
            done += 1;
        }
        rates.push(done as f64 * f64::from(args.lanes) / start.elapsed().as_secs_f64());
    }

    println!("env-bench: K = {}, server {url}", args.k);
    println!("  stream ping round trip      median {ping_med:8.1} µs   p90 {ping_p90:8.1} µs");
    println!("  stream step round trip (1)  median {step_med:8.1} µs   p90 {step_p90:8.1} µs");
    println!("  step / ping (medians)       {:.2}x", step_med / ping_med);
    println!("  unary step round trip (1)   median {unary_med:8.1} µs   p90 {unary_p90:8.1} µs");
    println!(
        "  batched stream, {} lanes     {:>10.0} env steps/s (1 in flight)",
        args.lanes, rates[0]
    );
    println!(
        "  batched stream, {} lanes     {:>10.0} env steps/s (2 in flight)",
        args.lanes, rates[1]
    );
    Ok(())
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    if args.iters < 10 || args.seconds.is_nan() || args.seconds <= 0.0 || args.lanes == 0 {
        bail!("--iters must be >= 10, --seconds > 0, --lanes >= 1");
    }
    // A server of its own is stopped when this returns (dropped).
    let (_own, url) = match &args.addr {
        Some(a) => (None, a.clone()),
        None => {
            let s = spawn_server()?;
            let url = s.url();
            (Some(s), url)
        }
    };
    // The client gets one thread; the server process has the rest.
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    rt.block_on(bench(&args, url))
}
