//! What the uavdc binaries (`env-server`, `trainer`) do alike before their own work: parse the
//! command line and install the log subscriber, with the same exit codes and messages. Its own
//! crate, so that the trainer shares it without depending on the server crate.

use std::process::ExitCode;

/// Log output format.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum LogFormat {
    /// Human-readable lines.
    Text,
    /// One JSON object per line.
    Json,
}

/// The exit code of a usage error (`EX_USAGE`): a bad flag, value or log filter.
pub const USAGE: u8 = 64;

/// Parses this process's command line as `T`. `--help` and `--version` print and end the
/// process with success (`Err(ExitCode::SUCCESS)`); a usage error prints clap's message and is
/// [`USAGE`].
pub fn parse<T: clap::Parser>() -> Result<T, ExitCode> {
    T::try_parse().map_err(|e| {
        let _ = e.print();
        if e.use_stderr() {
            ExitCode::from(USAGE)
        } else {
            ExitCode::SUCCESS
        }
    })
}

/// Logs to stderr (colours on a terminal) in `format`, filtered by `RUST_LOG` when it is set and
/// valid, else by `filter` (tracing-subscriber syntax). A `filter` that does not parse, where it
/// is the one used, is a usage error naming `program` and the filter.
pub fn init_logs(program: &str, filter: &str, format: LogFormat) -> Result<(), ExitCode> {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .or_else(|_| tracing_subscriber::EnvFilter::try_new(filter))
        .map_err(|e| {
            eprintln!("{program}: invalid --log filter {filter:?}: {e}");
            ExitCode::from(USAGE)
        })?;
    let logs = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()));
    match format {
        LogFormat::Text => logs.init(),
        LogFormat::Json => logs.json().init(),
    }
    Ok(())
}
