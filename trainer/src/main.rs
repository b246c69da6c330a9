//! `trainer`: TD3-TDCTM training, evaluation and benchmarks against uavdc env-servers.
//! Thin: parse and validate, set up logging, run, map errors to exit codes (64 bad usage,
//! 1 failure, 130 interrupted).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use clap::{Args, Parser, Subcommand};
use uavdc_cli::LogFormat;
use uavdc_cli::USAGE;
use uavdc_trainer::baselines;
use uavdc_trainer::config::Precision;
use uavdc_trainer::envs::Envs;
use uavdc_trainer::eval::{EvalReport, Policy, Td3Policy, evaluate};
use uavdc_trainer::experiments::Experiment;
use uavdc_trainer::train::{
    checkpoint_config, checkpoint_path, load_actor, resolve_checkpoint, train,
};
use uavdc_trainer::{TrainConfig, bench, experiments, plot};

#[derive(Debug, Parser)]
#[command(
    name = "trainer",
    version,
    about = "TD3-TDCTM for UAV data collection, against uavdc env-servers"
)]
struct Cli {
    /// Log filter (tracing-subscriber syntax); RUST_LOG wins if set.
    #[arg(long, global = true, default_value = "info")]
    log: String,
    /// A file whose first line is the token to send to env-servers started with
    /// --auth-token-file (as `authorization: Bearer <token>`).
    #[arg(long, global = true, env = "UAVDC_TOKEN_FILE", value_name = "FILE")]
    token_file: Option<PathBuf>,
    /// The CA certificate (PEM) to trust for https:// env-servers (default: the system's roots).
    #[arg(long, global = true, env = "UAVDC_CA", value_name = "FILE")]
    ca: Option<PathBuf>,
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// Train a policy (a new run, or --resume one).
    Train(TrainArgs),
    /// Evaluate a checkpoint's deterministic policy (the paper's 25-episode protocol).
    Eval(EvalArgs),
    /// Plot a run's learning curves (and an evaluation's trajectories) as PNG.
    Plot(PlotArgs),
    /// Run one of the experiments (the paper's E1–E8, and E9–E10 beyond it): train, evaluate,
    /// tabulate, plot; resumable.
    Experiment(ExperimentArgs),
    /// Benchmark TD3 updates against PyTorch eager and a large matmul.
    Bench(bench::BenchArgs),
    /// Ship a finished run as a model folder: config, policy-only checkpoint, evaluation, metrics.
    Export(ExportArgs),
    /// The tables' statistics for score matrices of your own (JSON in, JSON out): IQM with
    /// stratified-bootstrap intervals, probability of improvement, performance profiles.
    Aggregate(AggregateArgs),
}

#[derive(Debug, Args)]
struct AggregateArgs {
    /// A JSON file (`-`: standard input) `{"arms": {"name": [[run 0's score per task], ...]},
    /// "taus": [...]}`; lower scores are better (a ratio to the Oracle).
    #[arg(long, value_name = "FILE")]
    scores: PathBuf,
    /// Bootstrap resamples.
    #[arg(long, default_value_t = 10_000)]
    reps: usize,
    /// The resampling's seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

#[derive(Debug, Args)]
struct ExperimentArgs {
    /// e1 … e8 (the paper's experiments), e6-nlos (E6 with NLoS links that close), e9 (fleet
    /// size M), e10 (fixed altitude against altitude control) or e11 (the learner's additions
    /// beyond the paper).
    id: String,
    /// Budget: quick (minutes) or paper (the paper's budgets).
    #[arg(long, value_enum, default_value_t = experiments::Preset::Quick)]
    preset: experiments::Preset,
    /// Results folder (default results/<id>-<preset>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Environment server URL (repeatable); none: an embedded server.
    #[arg(long = "env")]
    envs: Vec<String>,
    /// List the experiment's jobs (one training run each) with their index and state, and stop;
    /// with --models, a job that a run restores from a shipped model is `shipped`.
    #[arg(long, conflicts_with = "job")]
    list_jobs: bool,
    /// With --list-jobs: print the jobs as a JSON array (index, name, dir, state, episodes,
    /// budget, stop, shipped) for scripts, instead of the table.
    #[arg(long, requires = "list_jobs")]
    json: bool,
    /// Run only the job with this index (see --list-jobs): one process per job on a cluster,
    /// over a shared results folder; the tables are written once every job is done.
    #[arg(long)]
    job: Option<usize>,
    /// Train nothing: write the tables and figures of the jobs done so far (with --models, after
    /// restoring the shipped ones); the table names the jobs still to run.
    #[arg(long, conflicts_with_all = ["job", "list_jobs"])]
    tables_only: bool,
    /// Running the whole experiment beside other processes: leave a job another one is working
    /// on to it, instead of waiting for it once the rest are done (the tables are written by a
    /// process that finds every job of the experiment done).
    #[arg(long, conflicts_with_all = ["job", "list_jobs", "tables_only"])]
    no_wait: bool,
    /// Copy every finished run's model files (config, policy-only checkpoint, evaluation,
    /// metrics) into DIR/<job name>/.
    #[arg(long, value_name = "DIR")]
    models: Option<PathBuf>,
    /// Threads of each training run's updates (0: all cores; default: the preset's). A run
    /// resumed with another count continues correctly but not bit for bit.
    #[arg(long)]
    threads: Option<i32>,
    /// Precision of each training run's products (f32 or bf16; default: the preset's, f32). A
    /// job that started in one precision is not continued in the other.
    #[arg(long)]
    precision: Option<Precision>,
    /// Trainer seeds per job: each job runs at seeds 0..N, seed s > 0 as `<job>-s<s>` (seed 0 is
    /// the job as shipped); the tables aggregate over them. Default: the preset's (paper 5,
    /// quick 1).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..))]
    seeds: Option<u32>,
}

#[derive(Debug, Args)]
struct ExportArgs {
    /// A finished run directory.
    #[arg(long)]
    run_dir: PathBuf,
    /// The model folder to write (e.g. models/k25).
    #[arg(long)]
    out: PathBuf,
}

#[derive(Debug, Args)]
struct TrainArgs {
    /// TOML config; flags below override it. Default: the model's defaults.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Run directory (config, checkpoint, metrics).
    #[arg(long)]
    run_dir: Option<PathBuf>,
    /// Episodes to train in total.
    #[arg(long)]
    episodes: Option<u64>,
    /// Lanes stepped in parallel.
    #[arg(long)]
    lanes: Option<u32>,
    /// Environment server URL (repeatable); none: an embedded server.
    #[arg(long = "env")]
    envs: Vec<String>,
    /// Trainer seed.
    #[arg(long)]
    seed: Option<u64>,
    /// libtorch threads (0: all cores).
    #[arg(long)]
    threads: Option<i32>,
    /// Checkpoint every N episodes.
    #[arg(long)]
    checkpoint_every: Option<u64>,
    /// Continue the run in --run-dir from its checkpoint (its config is used; --episodes,
    /// --env, --threads, --flush-denormals, --checkpoint-every and --no-tensorboard may change).
    #[arg(long)]
    resume: bool,
    /// No progress bar.
    #[arg(long)]
    no_progress: bool,
    /// No TensorBoard event files in the run directory.
    #[arg(long)]
    no_tensorboard: bool,
    /// Precision of the networks' matrix products: f32, or bf16 (bf16 operands, f32
    /// accumulation; needs avx512_bf16 or amx_bf16). Sets [td3] precision; recorded in the
    /// run, which keeps it when resumed.
    #[arg(long)]
    precision: Option<Precision>,
    /// Whether the update flushes subnormal floats to zero: true (the default, faster) or false
    /// (the arithmetic of trainers before this switch, bit for bit). Sets [td3]
    /// flush_denormals; may change on --resume.
    #[arg(long, value_name = "BOOL")]
    flush_denormals: Option<bool>,
}

#[derive(Debug, Args)]
struct EvalArgs {
    /// A checkpoint file, a run directory holding checkpoint.safetensors, or a model folder
    /// holding policy.safetensors (models/k25): the TD3 policy.
    #[arg(long, conflicts_with = "policy")]
    checkpoint: Option<PathBuf>,
    /// scan, aco, rrt, greedy, oracle or oracle-alt (on the scenario of --config), or a
    /// checkpoint path (the same as --checkpoint).
    #[arg(long)]
    policy: Option<String>,
    /// TOML config whose [scenario] (and [eval]) a baseline runs on; default: the model's defaults.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Environment server URL (repeatable); none: an embedded server.
    #[arg(long = "env")]
    envs: Vec<String>,
    /// A named set of missions: paper (25, the paper's protocol), validation (50) or test (100,
    /// never used for any choice). Default: the run's [eval] missions (for the paper's configs,
    /// the paper set). A set other than the run's own writes eval-<set>.json.
    #[arg(long, value_enum, conflicts_with_all = ["episodes", "seed"])]
    set: Option<uavdc_trainer::missions::SetName>,
    /// Episodes (default: the run's eval.episodes, 25).
    #[arg(long)]
    episodes: Option<u32>,
    /// Seed of the first episode (default: the run's eval.seed).
    #[arg(long)]
    seed: Option<u64>,
    /// Do not fly the Oracle on the same missions (the paired ratio of completion times is then
    /// left out of the report).
    #[arg(long)]
    no_oracle: bool,
    /// Where the planners' evaluations are cached (the Oracle's paired one, and --baselines'),
    /// keyed by scenario, missions, parameters and the simulator's and planners' revisions.
    /// Default: $XDG_CACHE_HOME/uavdc,
    /// else ~/.cache/uavdc; a cache that cannot be written is skipped with a warning.
    #[arg(long, value_name = "DIR", env = "UAVDC_CACHE")]
    cache: Option<PathBuf>,
    /// Also evaluate every baseline (Scan, ACO, RRT, Greedy, Oracle) on the same scenario and
    /// episodes, print them in one table with the policy, and write them beside its report
    /// (eval-baselines.json).
    #[arg(long)]
    baselines: bool,
    /// Where to write the JSON report (default: eval.json beside the checkpoint; for a baseline,
    /// runs/baselines/eval-<name>.json).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Precision of the policy's products while it acts (default: the run's [td3] precision).
    #[arg(long)]
    precision: Option<Precision>,
}

#[derive(Debug, Args)]
struct PlotArgs {
    /// The run directory; repeated, the runs' learning curves in one figure (needs --out).
    #[arg(long, required = true)]
    run_dir: Vec<PathBuf>,
    /// The figure comparing several runs (PNG); each run is labelled by its folder's name.
    #[arg(long)]
    out: Option<PathBuf>,
}

fn train_config(a: &TrainArgs) -> anyhow::Result<TrainConfig> {
    let mut cfg = if a.resume {
        let dir = a.run_dir.as_ref().context("--resume needs --run-dir")?;
        checkpoint_config(dir)?
    } else {
        match &a.config {
            Some(p) => TrainConfig::from_path(p)?,
            None => TrainConfig::default(),
        }
    };
    if a.resume
        && (a.config.is_some() || a.lanes.is_some() || a.seed.is_some() || a.precision.is_some())
    {
        anyhow::bail!(
            "--resume continues the run as configured: --config, --lanes, --seed and --precision cannot change"
        );
    }
    if let Some(p) = a.precision {
        cfg.td3.precision = p;
    }
    if let Some(v) = &a.run_dir {
        cfg.run_dir = v.clone();
    }
    if let Some(v) = a.episodes {
        cfg.episodes = v;
    }
    if let Some(v) = a.lanes {
        cfg.lanes = v;
    }
    if !a.envs.is_empty() {
        cfg.envs = a.envs.clone();
    }
    if let Some(v) = a.seed {
        cfg.seed = v;
    }
    if let Some(v) = a.threads {
        cfg.threads = v;
    }
    if let Some(v) = a.checkpoint_every {
        cfg.checkpoint_every = v;
    }
    if let Some(v) = a.flush_denormals {
        cfg.td3.flush_denormals = v;
    }
    if a.no_tensorboard {
        cfg.tensorboard = false;
    }
    Ok(cfg)
}

/// A mistake on the command line: printed as `trainer: …`, exit code 64 (`USAGE`).
#[derive(Debug)]
struct Usage(String);

impl std::fmt::Display for Usage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for Usage {}

/// Fails with a [`Usage`] error.
fn usage<T>(msg: impl Into<String>) -> anyhow::Result<T> {
    Err(Usage(msg.into()).into())
}

fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    if let Some(p) = &cli.token_file {
        uavdc_trainer::envs::use_token_file(p)?;
    }
    if let Some(p) = &cli.ca {
        uavdc_trainer::envs::use_ca_file(p)?;
    }
    // The commands that run networks need libtorch's BLAS: say so at once if it is not there.
    if !matches!(cli.cmd, Cmd::Plot(_) | Cmd::Export(_) | Cmd::Aggregate(_)) {
        uavdc_trainer::blas::check(false).map_err(|e| anyhow::anyhow!(e))?;
    }
    match cli.cmd {
        Cmd::Train(a) => train_cmd(&a),
        Cmd::Eval(a) => eval_cmd(a),
        Cmd::Plot(a) => plot_cmd(&a),
        Cmd::Experiment(a) => experiment_cmd(a),
        Cmd::Bench(a) => {
            bench::run(&a)?;
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Aggregate(a) => aggregate_cmd(&a),
        Cmd::Export(a) => {
            experiments::export_model(&a.run_dir, &a.out)?;
            println!("model: {}", a.out.display());
            Ok(ExitCode::SUCCESS)
        }
    }
}

/// `trainer train`: exit code 130 when interrupted (the run then resumes).
fn train_cmd(a: &TrainArgs) -> anyhow::Result<ExitCode> {
    let cfg = train_config(a)?;
    if let Err(e) = cfg.validate() {
        return usage(format!("invalid config: {e}"));
    }
    let s = train(cfg.clone(), a.resume, !a.no_progress)?;
    println!(
        "trained {} episodes ({} env steps, {} updates) in {:.1} s, {:.1}% of it in updates; completion over the last {} episodes: {:.0}%",
        s.episodes,
        s.env_steps,
        s.updates,
        s.wall_s,
        100.0 * s.update_s / s.wall_s.max(1e-9),
        s.recent_episodes,
        100.0 * s.recent_completion
    );
    if let Some(why) = &s.stop_detail {
        println!("stopped early, {why}");
    }
    println!("checkpoint: {}", checkpoint_path(&cfg.run_dir).display());
    if s.interrupted {
        println!(
            "interrupted: continue with `trainer train --resume --run-dir {}`",
            cfg.run_dir.display()
        );
        return Ok(ExitCode::from(130));
    }
    Ok(ExitCode::SUCCESS)
}

/// The policy `trainer eval` flies, its config, and where its report goes by default.
fn eval_policy(a: &EvalArgs) -> anyhow::Result<(Box<dyn Policy>, TrainConfig, PathBuf)> {
    // --policy names a baseline, or else a checkpoint (like --checkpoint).
    let baseline_names = baselines::PLANNERS;
    let checkpoint = a.checkpoint.clone().or_else(|| {
        a.policy
            .as_ref()
            .filter(|p| !baseline_names.contains(&p.as_str()))
            .map(PathBuf::from)
    });
    if let (None, Some(p)) = (&a.checkpoint, &checkpoint)
        && !p.exists()
    {
        return usage(format!(
            "--policy {}: neither a baseline ({}) nor a checkpoint",
            p.display(),
            baseline_names.join(", ")
        ));
    }
    if a.precision.is_some() && checkpoint.is_none() {
        return usage("--precision goes with a checkpoint (a TD3 policy)");
    }
    if a.config.is_some() && checkpoint.is_some() {
        return usage("--config goes with a baseline; a checkpoint carries its own config");
    }
    match (&checkpoint, &a.policy) {
        (Some(c), _) => {
            let ckpt = resolve_checkpoint(c);
            let (mut agent, cfg) = load_actor(&ckpt)?;
            let p = a.precision.unwrap_or(cfg.td3.precision);
            if let Err(e) = p.check_supported() {
                let flag = if a.precision.is_some() {
                    "--precision"
                } else {
                    "the run's [td3] precision (--precision f32 evaluates it in f32)"
                };
                return usage(format!("{flag}: {e}"));
            }
            if let Err(e) = agent.set_precision(p) {
                return usage(format!("--precision: {e}"));
            }
            let map = cfg.action_map();
            Ok((
                Box::new(Td3Policy { agent, map }),
                cfg,
                ckpt.with_file_name("eval.json"),
            ))
        }
        (None, Some(name)) => {
            let cfg = match &a.config {
                Some(p) => TrainConfig::from_path(p)?,
                None => TrainConfig::default(),
            };
            if let Err(e) = cfg.validate() {
                return usage(format!("invalid config: {e}"));
            }
            let policy = baselines::by_name(name, &cfg.baselines)?;
            Ok((
                policy,
                cfg,
                PathBuf::from(format!("runs/baselines/eval-{name}.json")),
            ))
        }
        (None, None) => usage(format!(
            "eval needs --checkpoint PATH or --policy {}",
            baseline_names.join("|")
        )),
    }
}

/// `trainer eval`: flies the policy on the missions, pairs it with the Oracle on the same ones
/// (and, with --baselines, every baseline), prints the tables and writes the reports.
fn eval_cmd(a: EvalArgs) -> anyhow::Result<ExitCode> {
    let baseline_names = baselines::NAMES;
    let (mut policy, cfg, out_default) = eval_policy(&a)?;
    let (first_seed, episodes) = match a.set {
        Some(set) => (set.set().first_seed, set.set().count),
        None => (
            a.seed.unwrap_or(cfg.eval.seed),
            a.episodes.unwrap_or(cfg.eval.episodes),
        ),
    };
    if episodes == 0 {
        return usage("--episodes must be >= 1");
    }
    // A named set other than the run's own [eval] missions gets its own report files.
    let own_set = a.set.filter(|set| {
        (set.set().first_seed, set.set().count) != (cfg.eval.seed, cfg.eval.episodes)
    });
    let out_default = match own_set {
        Some(set) => {
            let stem = out_default
                .file_stem()
                .map_or_else(|| "eval".into(), |s| s.to_string_lossy().into_owned());
            out_default.with_file_name(format!("{stem}-{}.json", set.set().name))
        }
        None => out_default,
    };
    let missions = uavdc_trainer::missions::Missions::of(first_seed, episodes);
    println!(
        "missions: {} ({} from episode seed {})",
        missions.set, episodes, first_seed
    );
    let envs = Envs::start(&a.envs)?;
    let scenario = uavdc_proto::convert::scenario_to_proto(&cfg.env_scenario(), true);
    let mut report = evaluate(&envs, scenario, policy.as_mut(), episodes, first_seed, true)?;
    let cache = a
        .cache
        .clone()
        .unwrap_or_else(uavdc_trainer::baseline_cache::default_cache_dir);
    let yardstick = |name: &str| {
        uavdc_trainer::baseline_cache::cached_eval(&cache, &envs, &cfg, name, first_seed, episodes)
    };
    let oracle = if a.no_oracle && !a.baselines {
        None
    } else if report.policy == "oracle" {
        Some(report.clone())
    } else {
        Some(yardstick("oracle")?)
    };
    let mut others = Vec::new();
    if a.baselines {
        for name in baseline_names.iter().filter(|n| **n != report.policy) {
            others.push(yardstick(name)?);
        }
    }
    envs.stop();
    if let Some(o) = &oracle {
        if report.policy != "oracle" && !a.no_oracle {
            report.versus_oracle = Some(uavdc_trainer::eval::Paired::of(&report, o)?);
        }
        for r in &mut others {
            if r.policy != "oracle" {
                r.versus_oracle = Some(uavdc_trainer::eval::Paired::of(r, o)?);
            }
        }
    }
    print!("{}", report.table());
    if let Some(p) = &report.versus_oracle {
        print!("{}", p.table());
    }
    let out = a.out.unwrap_or(out_default);
    uavdc_trainer::checkpoint::write_atomic(
        &out,
        serde_json::to_string_pretty(&report)?.as_bytes(),
    )?;
    println!("report: {}", out.display());
    if a.baselines {
        let all: Vec<&EvalReport> = std::iter::once(&report).chain(&others).collect();
        print!("\n{}", uavdc_trainer::eval::comparison(&all));
        let path = out.with_file_name(match own_set {
            Some(set) => format!("eval-baselines-{}.json", set.set().name),
            None => "eval-baselines.json".to_owned(),
        });
        uavdc_trainer::checkpoint::write_atomic(
            &path,
            serde_json::to_string_pretty(&others)?.as_bytes(),
        )?;
        println!("baselines: {}", path.display());
    }
    Ok(ExitCode::SUCCESS)
}

/// `trainer plot`: a run's figures, or several runs' learning curves in one.
fn plot_cmd(a: &PlotArgs) -> anyhow::Result<ExitCode> {
    if let ([dir], None) = (&a.run_dir[..], &a.out) {
        for p in plot::run_plots(dir)? {
            println!("wrote {}", p.display());
        }
        return Ok(ExitCode::SUCCESS);
    }
    let Some(out) = &a.out else {
        return usage("plot with several --run-dir needs --out FILE.png");
    };
    let mut runs = Vec::new();
    for dir in &a.run_dir {
        let recs = uavdc_trainer::metrics::read(dir)
            .with_context(|| format!("{}: metrics", dir.display()))?;
        let name = dir
            .file_name()
            .map_or_else(|| dir.display().to_string(), |n| n.to_string_lossy().into());
        runs.push((name, recs));
    }
    plot::curves(&runs, "learning curves", out)?;
    println!("wrote {}", out.display());
    Ok(ExitCode::SUCCESS)
}

/// `trainer experiment`: runs (or lists the jobs of) an experiment.
fn experiment_cmd(a: ExperimentArgs) -> anyhow::Result<ExitCode> {
    let id: Experiment = match a.id.parse() {
        Ok(id) => id,
        Err(e) => return usage(format!("{e}")),
    };
    let preset = a.preset.name();
    let out = a
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("results/{id}-{preset}")));
    let opts = experiments::Options {
        job: a.job,
        tables_only: a.tables_only,
        models: a.models.clone(),
        threads: a.threads,
        precision: a.precision,
        no_wait: a.no_wait,
        seeds: a.seeds,
    };
    if a.list_jobs {
        return list_jobs_cmd(id, &a, &out, &opts);
    }
    let started = std::time::Instant::now();
    if let Some(Err(e)) = a.precision.map(Precision::check_supported) {
        return usage(format!("--precision: {e}"));
    }
    for p in experiments::run_with(id, a.preset, &out, &a.envs, &opts)? {
        println!("wrote {}", p.display());
    }
    println!(
        "{id} ({preset}) finished in {:.1} s",
        started.elapsed().as_secs_f64()
    );
    Ok(ExitCode::SUCCESS)
}

/// `trainer experiment --list-jobs`: the jobs and where each stands, as a table or JSON.
fn list_jobs_cmd(
    id: Experiment,
    a: &ExperimentArgs,
    out: &Path,
    opts: &experiments::Options,
) -> anyhow::Result<ExitCode> {
    let jobs = experiments::list_jobs(id, a.preset, out, opts)?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&jobs)?);
        return Ok(ExitCode::SUCCESS);
    }
    println!("{id} ({}): {} jobs", a.preset.name(), jobs.len());
    for j in jobs {
        println!(
            "{:>3}  {:<40} {:<8} {:>5}/{:<5} episodes  {}",
            j.index,
            j.name,
            j.state,
            j.episodes,
            j.budget,
            j.stop.unwrap_or_default()
        );
        if let Some(m) = j.shipped {
            println!("     a run restores it from {}", m.display());
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// `trainer aggregate`: rliable's aggregates of a score file.
fn aggregate_cmd(a: &AggregateArgs) -> anyhow::Result<ExitCode> {
    let text = if a.scores.as_os_str() == "-" {
        std::io::read_to_string(std::io::stdin()).context("reading standard input")?
    } else {
        std::fs::read_to_string(&a.scores)
            .with_context(|| format!("cannot read {}", a.scores.display()))?
    };
    let input: uavdc_trainer::stats::AggregateInput = match serde_json::from_str(&text) {
        Ok(i) => i,
        Err(e) => return usage(format!("--scores {}: {e}", a.scores.display())),
    };
    if a.reps == 0 {
        return usage("--reps must be >= 1");
    }
    let b = uavdc_trainer::stats::Bootstrap {
        reps: a.reps,
        seed: a.seed,
        ..Default::default()
    };
    match uavdc_trainer::stats::aggregate(&input, b) {
        Ok(out) => {
            println!("{}", serde_json::to_string_pretty(&out)?);
            Ok(ExitCode::SUCCESS)
        }
        Err(e) => usage(format!("--scores {}: {e}", a.scores.display())),
    }
}

fn main() -> ExitCode {
    let cli: Cli = match uavdc_cli::parse() {
        Ok(c) => c,
        Err(code) => return code,
    };
    if let Err(code) = uavdc_cli::init_logs("trainer", &cli.log, LogFormat::Text) {
        return code;
    }
    match run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("trainer: {e:#}");
            if e.downcast_ref::<Usage>().is_some() {
                ExitCode::from(USAGE)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}
