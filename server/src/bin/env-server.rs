//! `env-server`: parse and validate the flags, set up logging, serve until SIGINT/SIGTERM.
//! Exit codes: 0 clean shutdown, 64 bad usage, 1 runtime failure.

use std::process::ExitCode;

use tracing::{info, warn};
use uavdc_cli as cli;
use uavdc_server::ServerArgs;

/// jemalloc instead of glibc's malloc, with its background thread purging freed pages (dirty
/// pages within jemalloc's default 10 s decay, allocations over 8 MiB at once): the RSS returns
/// near its idle level after large groups close, where glibc kept most of it (docs/SERVER.md, "Memory
/// given back"; `tests/integration/memory.rs`, `tests/integration/churn.rs`).
#[global_allocator]
static GLOBAL: tikv_jemallocator::Jemalloc = tikv_jemallocator::Jemalloc;

fn main() -> ExitCode {
    let args: ServerArgs = match cli::parse() {
        Ok(a) => a,
        Err(code) => return code,
    };
    let config = match args.to_config() {
        Ok(c) => c,
        Err(e) => {
            eprintln!("env-server: invalid configuration: {e}");
            return ExitCode::from(cli::USAGE);
        }
    };
    if let Err(code) = cli::init_logs("env-server", &args.log, args.log_format) {
        return code;
    }
    let runtime = match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
    {
        Ok(r) => r,
        Err(e) => {
            eprintln!("env-server: cannot start the runtime: {e}");
            return ExitCode::FAILURE;
        }
    };
    match runtime.block_on(serve(args, config)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("env-server: {e:#}");
            ExitCode::FAILURE
        }
    }
}

async fn serve(args: ServerArgs, config: uavdc_server::ServerConfig) -> anyhow::Result<()> {
    let listener = tokio::net::TcpListener::bind(args.addr)
        .await
        .map_err(|e| anyhow::anyhow!("cannot listen on {}: {e}", args.addr))?;
    let addr = listener.local_addr()?;
    info!(%addr, limits = ?config.limits, idle_timeout_s = config.idle_timeout.as_secs_f64(), auth = config.auth.is_some(), tls = config.tls.is_some(), "listening");
    match args.max_memory.resolve() {
        Some((bytes, source)) => info!(bytes, source = %source, "memory budget"),
        None => info!("no memory budget (--max-memory none)"),
    }
    if !addr.ip().is_loopback() && config.auth.is_none() && config.tls.is_none() {
        warn!(%addr, "listening beyond loopback without --auth-token-file or TLS: anyone who reaches this port can create, step and close groups, in plaintext");
    }
    let metrics = match args.metrics_addr {
        None => None,
        Some(a) => {
            let l = uavdc_server::metrics::bind(a)
                .await
                .map_err(|e| anyhow::anyhow!(e))?;
            let metrics_addr = l.local_addr()?;
            info!(%metrics_addr, path = "/metrics", "serving Prometheus metrics (plain HTTP, no token)");
            Some((l, metrics_addr))
        }
    };
    #[cfg(unix)]
    if let Some(tokens) = config.auth.clone() {
        let mut hup = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::hangup())?;
        tokio::spawn(async move {
            while hup.recv().await.is_some() {
                match tokens.reload() {
                    Ok(n) => {
                        info!(file = %tokens.path().display(), tokens = n, "SIGHUP: tokens read again")
                    }
                    Err(e) => warn!(cause = %e, "SIGHUP: tokens not read again; the old ones stay"),
                }
            }
        });
    }
    let shutdown = shutdown_signal()?;
    // The first line on stdout: scripts and tests read the real port from it; with
    // --metrics-addr a second one says where the metrics are.
    let mut lines = format!("env-server listening on {addr}\n");
    if let Some((_, a)) = &metrics {
        lines += &format!("env-server metrics on http://{a}/metrics\n");
    }
    // One write: a reader that stops after the first line must not break the second.
    {
        use std::io::Write;
        let mut out = std::io::stdout().lock();
        let _ = out.write_all(lines.as_bytes()).and_then(|()| out.flush());
    }
    let metrics = metrics.map(|(l, _)| l);
    uavdc_server::serve(listener, metrics, config, shutdown).await?;
    Ok(())
}

/// Installs the SIGINT and SIGTERM handlers now, and resolves on either. Installed before the
/// port is announced: a signal sent as soon as the server answers (a test's, a supervisor's)
/// then always shuts it down gracefully, never by the signal's default action.
fn shutdown_signal() -> anyhow::Result<impl std::future::Future<Output = ()>> {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{SignalKind, signal};
        let mut int = signal(SignalKind::interrupt())?;
        let mut term = signal(SignalKind::terminate())?;
        Ok(async move {
            tokio::select! {
                _ = int.recv() => info!(signal = "SIGINT", "signal received"),
                _ = term.recv() => info!(signal = "SIGTERM", "signal received"),
            }
        })
    }
    #[cfg(not(unix))]
    Ok(async {
        let _ = tokio::signal::ctrl_c().await;
        info!(signal = "SIGINT", "signal received");
    })
}
