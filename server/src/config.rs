//! Server configuration: the flags of `env-server` (each also read from an environment variable),
//! validated as a whole before the server starts.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use clap::Parser;

/// Bounds on what clients may ask of one server. Exceeding one is `RESOURCE_EXHAUSTED`.
#[derive(Clone, Debug, PartialEq)]
pub struct Limits {
    /// Live groups at once.
    pub max_groups: usize,
    /// Lanes in one group.
    pub max_lanes: usize,
    /// Lanes over all groups.
    pub max_total_lanes: usize,
    /// K of one scenario.
    pub max_nodes: usize,
    /// M, UAVs per lane of one scenario.
    pub max_uavs: usize,
    /// Buildings of one scenario.
    pub max_buildings: usize,
    /// N_max of one scenario.
    pub max_steps: u32,
    /// Area side of one scenario, m.
    pub max_area_side: f64,
    /// Largest gRPC message, either direction, bytes.
    pub max_message_bytes: usize,
    /// Memory budget of all live groups together, bytes, as estimated before each is built
    /// (`registry::estimate_group`); None: no budget.
    pub max_memory: Option<u64>,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_groups: 1024,
            max_lanes: 4096,
            max_total_lanes: 65_536,
            max_nodes: 1000,
            max_uavs: 16,
            max_buildings: 250_000,
            max_steps: 100_000,
            max_area_side: 50_000.0,
            max_message_bytes: 64 << 20,
            max_memory: None,
        }
    }
}

/// Everything a running server needs besides its listener.
#[derive(Clone, Debug, PartialEq)]
pub struct ServerConfig {
    /// The limits.
    pub limits: Limits,
    /// A group untouched for this long is closed.
    pub idle_timeout: Duration,
    /// After a shutdown signal, how long open calls may take to finish.
    pub grace_period: Duration,
    /// The tokens every `uavdc.v1.Env` call must carry (None: no authentication).
    pub auth: Option<Arc<crate::auth::Tokens>>,
    /// TLS (None: plaintext).
    pub tls: Option<TlsFiles>,
}

/// The PEM files of the server's TLS: its certificate chain and key, and for mutual TLS the CA
/// that client certificates must chain to.
#[derive(Clone, PartialEq)]
pub struct TlsFiles {
    /// Certificate chain, PEM.
    pub cert: Vec<u8>,
    /// Private key, PEM.
    pub key: Vec<u8>,
    /// CA of client certificates, PEM (None: clients need none).
    pub client_ca: Option<Vec<u8>>,
}

impl std::fmt::Debug for TlsFiles {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // Never the key.
        f.debug_struct("TlsFiles")
            .field("cert_bytes", &self.cert.len())
            .field("mutual", &self.client_ca.is_some())
            .finish()
    }
}

impl Default for ServerConfig {
    fn default() -> Self {
        Self {
            limits: Limits::default(),
            idle_timeout: Duration::from_secs(600),
            grace_period: Duration::from_secs(5),
            auth: None,
            tls: None,
        }
    }
}

/// What `--max-memory` says.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Budget {
    /// A share of the cgroup's memory limit, else of physical memory.
    Auto,
    /// No budget.
    Unlimited,
    /// This many bytes.
    Bytes(u64),
}

/// The share of the available memory that `--max-memory auto` budgets.
pub const AUTO_BUDGET_SHARE: f64 = 0.75;

impl Budget {
    /// The budget in bytes and where it comes from (for the start log); `None` without one.
    pub fn resolve(self) -> Option<(u64, String)> {
        match self {
            Self::Unlimited => None,
            Self::Bytes(b) => Some((b, "--max-memory".into())),
            Self::Auto => {
                let (total, source) = available_memory()?;
                let b = (total as f64 * AUTO_BUDGET_SHARE) as u64;
                Some((
                    b,
                    format!(
                        "auto: {:.0} % of {source}, {:.1} GiB",
                        AUTO_BUDGET_SHARE * 100.0,
                        total as f64 / f64::from(1u32 << 30)
                    ),
                ))
            }
        }
    }
}

/// The memory this process may use: the cgroup's limit where one is set (v2 `memory.max`, v1
/// `memory.limit_in_bytes`), else the machine's `MemTotal`; with what it is.
fn available_memory() -> Option<(u64, &'static str)> {
    let read = |p: &str| std::fs::read_to_string(p).ok();
    let physical = read("/proc/meminfo").and_then(|t| {
        t.lines()
            .find_map(|l| l.strip_prefix("MemTotal:"))
            .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
            .map(|kib| kib * 1024)
    });
    let cgroup = read("/sys/fs/cgroup/memory.max")
        .or_else(|| read("/sys/fs/cgroup/memory/memory.limit_in_bytes"))
        .and_then(|t| t.trim().parse::<u64>().ok())
        // "max" (v2) does not parse; v1 says "no limit" with a huge number.
        .filter(|&b| physical.is_none_or(|p| b < p));
    match (cgroup, physical) {
        (Some(c), _) => Some((c, "the cgroup memory limit")),
        (None, Some(p)) => Some((p, "physical memory")),
        (None, None) => None,
    }
}

/// Parses `--max-memory`: `auto`, `none`, or a size ([`parse_size`]).
pub fn parse_budget(text: &str) -> Result<Budget, String> {
    match text.trim() {
        "auto" => Ok(Budget::Auto),
        "none" => Ok(Budget::Unlimited),
        t => parse_size(t)
            .map(Budget::Bytes)
            .map_err(|e| format!("{e}; or auto, or none")),
    }
}

/// Parses a size: a whole number of bytes, optionally followed by a binary unit (`KiB`, `MiB`,
/// `GiB`, `TiB`; 1 KiB = 1024 bytes), e.g. `2147483648`, `2GiB` or `512 MiB`. Anything else (a
/// decimal unit such as `GB`, a fraction, 0, more than 2^64 − 1 bytes) is refused, saying why;
/// clap puts the flag's name in front.
pub fn parse_size(text: &str) -> Result<u64, String> {
    const UNITS: [(&str, u32); 5] = [("", 0), ("KiB", 10), ("MiB", 20), ("GiB", 30), ("TiB", 40)];
    let form = "expected bytes or a whole number with a binary unit (KiB, MiB, GiB, TiB), e.g. 2147483648 or 2GiB";
    let t = text.trim();
    let digits = t.find(|c: char| !c.is_ascii_digit()).unwrap_or(t.len());
    let (number, unit) = (&t[..digits], t[digits..].trim_start());
    if number.is_empty() {
        return Err(format!("{form}, got {text:?}"));
    }
    if unit.starts_with(['.', ',']) {
        return Err(format!(
            "{form}, got the fraction {text:?}: use a smaller unit (e.g. 1536MiB for 1.5GiB)"
        ));
    }
    let Some(&(_, shift)) = UNITS.iter().find(|(u, _)| *u == unit) else {
        return Err(format!(
            "unknown unit {unit:?} in {text:?}: {form} (binary units only: 1 GiB = 2^30 bytes)"
        ));
    };
    let n: u64 = number
        .parse()
        .map_err(|_| format!("{text:?} exceeds 2^64 - 1 bytes"))?;
    let bytes = n
        .checked_mul(1u64 << shift)
        .ok_or_else(|| format!("{text:?} exceeds 2^64 - 1 bytes"))?;
    if bytes == 0 {
        return Err(format!(
            "must be at least 1 byte, got {text:?} (a budget of 0 would refuse every group; use none for no budget)"
        ));
    }
    Ok(bytes)
}

/// `bytes` for people: `23612345 bytes (22.5 MiB)`.
pub fn show_bytes(bytes: u64) -> String {
    const UNITS: [&str; 5] = ["KiB", "MiB", "GiB", "TiB", "PiB"];
    let mut v = bytes as f64;
    let mut unit = "";
    for u in UNITS {
        if v < 1024.0 {
            break;
        }
        v /= 1024.0;
        unit = u;
    }
    if unit.is_empty() {
        format!("{bytes} bytes")
    } else {
        format!("{bytes} bytes ({v:.1} {unit})")
    }
}

pub use uavdc_cli::LogFormat;

/// `env-server`: the uavdc environment server.
#[derive(Clone, Debug, Parser)]
#[command(
    name = "env-server",
    version,
    about = "The uavdc environment server (gRPC)."
)]
pub struct ServerArgs {
    /// Address to listen on; port 0 picks a free port (printed on stdout).
    #[arg(long, env = "UAVDC_ADDR", default_value = "127.0.0.1:50051")]
    pub addr: SocketAddr,
    /// Most live groups.
    #[arg(long, env = "UAVDC_MAX_GROUPS", default_value_t = Limits::default().max_groups)]
    pub max_groups: usize,
    /// Most lanes per group.
    #[arg(long, env = "UAVDC_MAX_LANES", default_value_t = Limits::default().max_lanes)]
    pub max_lanes: usize,
    /// Most lanes over all groups.
    #[arg(long, env = "UAVDC_MAX_TOTAL_LANES", default_value_t = Limits::default().max_total_lanes)]
    pub max_total_lanes: usize,
    /// Most nodes (K) per scenario.
    #[arg(long, env = "UAVDC_MAX_NODES", default_value_t = Limits::default().max_nodes)]
    pub max_nodes: usize,
    /// Most UAVs per lane (a scenario's num_uavs).
    #[arg(long, env = "UAVDC_MAX_UAVS", default_value_t = Limits::default().max_uavs)]
    pub max_uavs: usize,
    /// Most buildings per scenario.
    #[arg(long, env = "UAVDC_MAX_BUILDINGS", default_value_t = Limits::default().max_buildings)]
    pub max_buildings: usize,
    /// Most steps per episode (N_max).
    #[arg(long, env = "UAVDC_MAX_STEPS", default_value_t = Limits::default().max_steps)]
    pub max_steps: u32,
    /// Largest area side, m.
    #[arg(long, env = "UAVDC_MAX_AREA_SIDE", default_value_t = Limits::default().max_area_side)]
    pub max_area_side: f64,
    /// Largest gRPC message, bytes.
    #[arg(long, env = "UAVDC_MAX_MESSAGE_BYTES", default_value_t = Limits::default().max_message_bytes)]
    pub max_message_bytes: usize,
    /// Memory budget of all live groups, estimated before each is built: bytes or a binary
    /// suffix (KiB, MiB, GiB, TiB), e.g. 2147483648 or 2GiB; `auto`: 75 % of the cgroup's memory
    /// limit where the server runs under one (a container's), else 75 % of physical memory (the
    /// start log says which and how much); `none`: no budget. A group whose estimate would take
    /// the live total over it is refused (RESOURCE_EXHAUSTED).
    #[arg(long, env = "UAVDC_MAX_MEMORY", value_name = "SIZE|auto|none", default_value = "auto", value_parser = parse_budget)]
    pub max_memory: Budget,
    /// Seconds after which an untouched group is closed.
    #[arg(long, env = "UAVDC_IDLE_TIMEOUT", default_value_t = 600.0)]
    pub idle_timeout: f64,
    /// Seconds open calls get to finish after SIGINT/SIGTERM.
    #[arg(long, env = "UAVDC_GRACE_PERIOD", default_value_t = 5.0)]
    pub grace_period: f64,
    /// A file of tokens, one a line: every uavdc.v1.Env call must then carry
    /// `authorization: Bearer <token>` with one of them (health checks stay open). SIGHUP reads
    /// the file again.
    #[arg(long, env = "UAVDC_AUTH_TOKEN_FILE", value_name = "FILE")]
    pub auth_token_file: Option<PathBuf>,
    /// TLS: the server's certificate chain (PEM); with --tls-key.
    #[arg(long, env = "UAVDC_TLS_CERT", value_name = "FILE")]
    pub tls_cert: Option<PathBuf>,
    /// TLS: the server's private key (PEM); with --tls-cert.
    #[arg(long, env = "UAVDC_TLS_KEY", value_name = "FILE")]
    pub tls_key: Option<PathBuf>,
    /// Mutual TLS: clients must present a certificate that chains to this CA (PEM).
    #[arg(long, env = "UAVDC_TLS_CLIENT_CA", value_name = "FILE")]
    pub tls_client_ca: Option<PathBuf>,
    /// Serve Prometheus metrics (OpenMetrics text) at http://ADDR/metrics: plain HTTP on its own
    /// port, no token (like health). Port 0 picks a free port (printed on stdout after the
    /// listening line). Default: off.
    #[arg(long, env = "UAVDC_METRICS_ADDR", value_name = "ADDR")]
    pub metrics_addr: Option<SocketAddr>,
    /// Log format.
    #[arg(long, env = "UAVDC_LOG_FORMAT", value_enum, default_value_t = LogFormat::Text)]
    pub log_format: LogFormat,
    /// Log filter (tracing-subscriber syntax, e.g. `info,uavdc_server=debug`); RUST_LOG wins if set.
    #[arg(long, env = "UAVDC_LOG", default_value = "info")]
    pub log: String,
}

impl ServerArgs {
    /// Checks every value and builds the configuration; all problems are reported together.
    pub fn to_config(&self) -> Result<ServerConfig, String> {
        let mut errs = Vec::new();
        for (flag, v) in [
            ("--max-groups", self.max_groups),
            ("--max-lanes", self.max_lanes),
            ("--max-total-lanes", self.max_total_lanes),
            ("--max-nodes", self.max_nodes),
            ("--max-uavs", self.max_uavs),
            ("--max-buildings", self.max_buildings),
            ("--max-steps", self.max_steps as usize),
        ] {
            if v == 0 {
                errs.push(format!("{flag} must be >= 1"));
            }
        }
        if self.max_message_bytes < 1024 {
            errs.push(format!(
                "--max-message-bytes must be >= 1024, got {}",
                self.max_message_bytes
            ));
        }
        if !(self.max_area_side.is_finite() && self.max_area_side > 0.0) {
            errs.push(format!(
                "--max-area-side must be a finite number > 0, got {}",
                self.max_area_side
            ));
        }
        let secs = |flag: &str, v: f64, errs: &mut Vec<String>| {
            if v.is_finite() && v > 0.0 && v < 1e9 {
                Duration::from_secs_f64(v)
            } else {
                errs.push(format!("{flag} must be a number of seconds > 0, got {v}"));
                Duration::ZERO
            }
        };
        let idle_timeout = secs("--idle-timeout", self.idle_timeout, &mut errs);
        let grace_period = secs("--grace-period", self.grace_period, &mut errs);
        let auth = match &self.auth_token_file {
            None => None,
            Some(p) => match crate::auth::Tokens::load(p) {
                Ok(t) => Some(t),
                Err(e) => {
                    errs.push(e);
                    None
                }
            },
        };
        let read = |flag: &str, p: &PathBuf, errs: &mut Vec<String>| match std::fs::read(p) {
            Ok(b) => b,
            Err(e) => {
                errs.push(format!("{flag} {}: {e}", p.display()));
                Vec::new()
            }
        };
        let tls = match (&self.tls_cert, &self.tls_key) {
            (Some(c), Some(k)) => Some(TlsFiles {
                cert: read("--tls-cert", c, &mut errs),
                key: read("--tls-key", k, &mut errs),
                client_ca: self
                    .tls_client_ca
                    .as_ref()
                    .map(|p| read("--tls-client-ca", p, &mut errs)),
            }),
            (None, None) => {
                if self.tls_client_ca.is_some() {
                    errs.push("--tls-client-ca needs --tls-cert and --tls-key".into());
                }
                None
            }
            _ => {
                errs.push("--tls-cert and --tls-key go together".into());
                None
            }
        };
        if !errs.is_empty() {
            return Err(errs.join("; "));
        }
        Ok(ServerConfig {
            limits: Limits {
                max_groups: self.max_groups,
                max_lanes: self.max_lanes,
                max_total_lanes: self.max_total_lanes,
                max_nodes: self.max_nodes,
                max_uavs: self.max_uavs,
                max_buildings: self.max_buildings,
                max_steps: self.max_steps,
                max_area_side: self.max_area_side,
                max_message_bytes: self.max_message_bytes,
                max_memory: self.max_memory.resolve().map(|(bytes, _)| bytes),
            },
            idle_timeout,
            grace_period,
            auth,
            tls,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_parse_and_bad_values_are_all_reported() {
        let a = ServerArgs::try_parse_from(["env-server"]).unwrap();
        let c = a.to_config().unwrap();
        // The binary's defaults are the library's, but for the memory budget (`auto` there,
        // none for an embedded server).
        assert!(c.limits.max_memory.is_some());
        let c = ServerConfig {
            limits: Limits {
                max_memory: None,
                ..c.limits
            },
            ..c
        };
        assert_eq!(c, ServerConfig::default());
        let a = ServerArgs::try_parse_from(["env-server", "--max-lanes", "0", "--idle-timeout=-1"])
            .unwrap();
        let e = a.to_config().unwrap_err();
        assert!(
            e.contains("--max-lanes") && e.contains("--idle-timeout"),
            "{e}"
        );
    }

    #[test]
    fn sizes_take_bytes_and_binary_units_only() {
        for (text, bytes) in [
            ("2147483648", 2_147_483_648),
            ("2GiB", 2 << 30),
            ("512 MiB", 512 << 20),
            ("1KiB", 1024),
            ("3TiB", 3 << 40),
            ("1", 1),
            ("16777215TiB", 16_777_215 << 40),
        ] {
            assert_eq!(parse_size(text), Ok(bytes), "{text}");
        }
        for (text, why) in [
            ("2GB", "unknown unit \"GB\""),
            ("2 gib", "unknown unit \"gib\""),
            ("2K", "unknown unit \"K\""),
            ("1.5GiB", "fraction"),
            ("0", "at least 1 byte"),
            ("0GiB", "at least 1 byte"),
            ("", "expected bytes"),
            ("GiB", "expected bytes"),
            ("-1", "expected bytes"),
            ("16777216TiB", "exceeds 2^64 - 1"),
            ("99999999999999999999", "exceeds 2^64 - 1"),
        ] {
            let e = parse_size(text).unwrap_err();
            assert!(e.contains(why), "{text}: {e}");
        }
        let a = ServerArgs::try_parse_from(["env-server", "--max-memory", "2GiB"]).unwrap();
        assert_eq!(a.to_config().unwrap().limits.max_memory, Some(2 << 30));
        let none = ServerArgs::try_parse_from(["env-server", "--max-memory", "none"]).unwrap();
        assert_eq!(none.to_config().unwrap().limits.max_memory, None);
        // The default is a share of what the machine (or the container) has.
        let auto = ServerArgs::try_parse_from(["env-server"]).unwrap();
        let (b, source) = Budget::Auto.resolve().unwrap();
        assert_eq!(auto.to_config().unwrap().limits.max_memory, Some(b));
        assert!(b > 0 && source.starts_with("auto: 75 %"), "{source}");
        let e = ServerArgs::try_parse_from(["env-server", "--max-memory", "2GB"]).unwrap_err();
        assert!(e.to_string().contains("--max-memory"), "{e}");
        assert_eq!(show_bytes(1000), "1000 bytes");
        assert_eq!(show_bytes(3 << 29), "1610612736 bytes (1.5 GiB)");
    }
}
