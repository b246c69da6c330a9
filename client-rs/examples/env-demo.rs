//! `env-demo`: a scripted session over gRPC that prints episode metrics.
//!
//! Starts an embedded `env-server` on `127.0.0.1:0` (or uses `--addr`), creates a group on the
//! default scenario, reads the map through `Describe`, and flies a greedy policy (head for the
//! nearest node not yet served, at full speed) on every lane until each lane has finished
//! `--episodes` episodes. Prints one line per episode and the mean ± std over all of them.
//!
//! Run: `cargo run --release -p uavdc-client --features embedded --example env-demo`.

use anyhow::{Context, bail};
use clap::Parser;
use uavdc_client::embedded::LocalServer;
use uavdc_client::{Client, ConnectOptions, pb};

#[derive(Debug, Parser)]
#[command(
    name = "env-demo",
    about = "A greedy scripted session against env-server"
)]
struct Args {
    /// Server URL; default: an embedded server on 127.0.0.1:0.
    #[arg(long)]
    addr: Option<String>,
    /// K, nodes of the scenario.
    #[arg(long, default_value_t = 25)]
    k: u32,
    /// Scenario seed.
    #[arg(long, default_value_t = 0)]
    scenario_seed: u64,
    /// Lanes stepped together.
    #[arg(long, default_value_t = 5)]
    lanes: u32,
    /// Episodes per lane.
    #[arg(long, default_value_t = 5)]
    episodes: u32,
    /// Token file, for a server started with `--auth-token-file`.
    #[arg(long)]
    token_file: Option<std::path::PathBuf>,
    /// CA certificate (PEM) for an `https://` server; default: the system's roots.
    #[arg(long)]
    ca: Option<std::path::PathBuf>,
}

/// Heading and speed towards the nearest unserved node, from the observation and the node map.
fn greedy(obs: &[f32], k: usize, nodes: &[(f64, f64)], side: f64, v_max: f32) -> [f32; 2] {
    let (x, y) = (
        f64::from(obs[2 * k]) * side,
        f64::from(obs[2 * k + 1]) * side,
    );
    let target = (0..k)
        .filter(|&i| obs[k + i] == 0.0)
        .map(|i| nodes[i])
        .min_by(|a, b| {
            let da = (a.0 - x).hypot(a.1 - y);
            let db = (b.0 - x).hypot(b.1 - y);
            da.total_cmp(&db)
        });
    match target {
        Some((tx, ty)) => {
            let theta = (ty - y).atan2(tx - x).rem_euclid(std::f64::consts::TAU) as f32;
            // Do not overshoot: the last move lands on the node.
            let dist = (tx - x).hypot(ty - y) as f32;
            [theta, (dist / 2.5).min(v_max)]
        }
        None => [0.0, 0.0],
    }
}

fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    (m, var.sqrt())
}

async fn demo(args: Args) -> anyhow::Result<()> {
    let embedded = match &args.addr {
        Some(_) => None,
        None => Some(LocalServer::start().await?),
    };
    let url = match (&args.addr, &embedded) {
        (Some(a), _) => a.clone(),
        (None, Some(s)) => s.url(),
        (None, None) => unreachable!("an embedded server exists when no address is given"),
    };
    println!(
        "env-demo: server {url}{}",
        if embedded.is_some() {
            " (embedded)"
        } else {
            ""
        }
    );
    let mut opts = ConnectOptions::default();
    if let Some(p) = &args.token_file {
        opts = opts.with_token_file(p)?;
    }
    if let Some(p) = &args.ca {
        opts = opts.with_ca_file(p)?;
    }
    let client = Client::connect(&url, &opts).await?;
    let scenario = pb::Scenario {
        num_nodes: Some(args.k),
        scenario_seed: Some(args.scenario_seed),
        ..Default::default()
    };
    let group = client
        .create_group(scenario, args.lanes, pb::AutoresetMode::AutoresetSameStep)
        .await?;
    let spec = group.spec().clone();
    let d = group.describe().await?;
    let side = d
        .scenario
        .as_ref()
        .and_then(|s| s.area_side)
        .context("no area side")?;
    let nodes: Vec<(f64, f64)> = d.nodes.iter().map(|p| (p.x, p.y)).collect();
    println!(
        "scenario: K = {}, {} buildings, coverage radius {:.1} m, {} lanes × {} episodes",
        spec.num_nodes,
        d.buildings.len(),
        d.coverage_radius,
        args.lanes,
        args.episodes
    );
    let (k, dim, lanes) = (
        spec.num_nodes as usize,
        spec.obs_dim as usize,
        args.lanes as usize,
    );
    let v_max = spec.action_high[1];
    let seeds: Vec<u64> = (1..=u64::from(args.lanes)).collect();
    let mut obs = group.reset(&seeds).await?;
    let mut left = vec![args.episodes; lanes];
    let mut done: Vec<pb::EpisodeMetrics> = Vec::new();
    println!(
        "{:>4} {:>4} {:>9} {:>6} {:>10} {:>11} {:>9} {:>9}",
        "lane", "ep", "completed", "steps", "time [s]", "energy [kJ]", "LoS [%]", "return"
    );
    while left.iter().any(|&l| l > 0) {
        let actions: Vec<f32> = obs
            .chunks_exact(dim)
            .flat_map(|o| greedy(o, k, &nodes, side, v_max))
            .collect();
        let s = group.step(&actions).await?;
        obs = s.obs;
        for f in s.finished {
            let lane = f.lane as usize;
            if left[lane] == 0 {
                continue;
            }
            left[lane] -= 1;
            let m = f.metrics.context("no metrics")?;
            println!(
                "{:>4} {:>4} {:>9} {:>6} {:>10.1} {:>11.2} {:>9.1} {:>9.2}",
                lane,
                args.episodes - left[lane],
                m.completed,
                m.steps,
                m.completion_time,
                m.flight_energy / 1e3,
                100.0 * m.los_service_ratio,
                m.episode_return
            );
            done.push(m);
        }
    }
    group.close().await?;
    let col = |f: fn(&pb::EpisodeMetrics) -> f64| mean_std(&done.iter().map(f).collect::<Vec<_>>());
    let completed = done.iter().filter(|m| m.completed).count();
    println!("over {} episodes (mean ± std):", done.len());
    println!("  completion rate     {completed}/{}", done.len());
    for (name, (m, s)) in [
        ("completion time [s]", col(|m| m.completion_time)),
        ("flight energy [kJ]", col(|m| m.flight_energy / 1e3)),
        ("steps", col(|m| f64::from(m.steps))),
        ("LoS service [%]", col(|m| 100.0 * m.los_service_ratio)),
        ("return", col(|m| m.episode_return)),
    ] {
        println!("  {name:<19} {m:.2} ± {s:.2}");
    }
    if let Some(s) = embedded {
        s.shutdown().await?;
    }
    if completed == 0 {
        bail!("no episode completed");
    }
    Ok(())
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    if args.lanes == 0 || args.episodes == 0 || args.k == 0 {
        bail!("--lanes, --episodes and --k must be >= 1");
    }
    tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?
        .block_on(demo(args))
}
