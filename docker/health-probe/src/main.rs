//! `health-probe`: asks a gRPC server's `grpc.health.v1.Health/Check` and exits 0 only when the
//! answer is SERVING. Used as the env-server image's Docker HEALTHCHECK (Kubernetes has native
//! gRPC probes and needs no binary).
//!
//! Usage: `health-probe [--service NAME] [--timeout SECS] [ADDR]`
//!
//! ADDR is a URI such as `http://127.0.0.1:50051`. Without one, the probe derives it from
//! `UAVDC_ADDR` (the env-server's listen address; a wildcard host becomes 127.0.0.1), falling back
//! to `http://127.0.0.1:50051`. NAME defaults to "" (the whole server); the env-server also reports
//! `uavdc.v1.Env`.
//!
//! Exit codes: 0 SERVING; 1 not serving, unreachable or timed out; 2 usage error.

use std::process::ExitCode;
use std::time::Duration;

use tonic::transport::Endpoint;
use tonic_health::pb::HealthCheckRequest;
use tonic_health::pb::health_check_response::ServingStatus;
use tonic_health::pb::health_client::HealthClient;

const USAGE: &str = "usage: health-probe [--service NAME] [--timeout SECS] [ADDR]";

#[derive(Debug)]
struct Args {
    addr: String,
    service: String,
    timeout: Duration,
}

fn parse_args() -> Result<Args, String> {
    let mut addr = None;
    let mut service = String::new();
    let mut timeout = Duration::from_secs(2);
    let mut it = std::env::args().skip(1);
    while let Some(arg) = it.next() {
        match arg.as_str() {
            "-h" | "--help" => return Err(String::new()),
            "--service" => service = it.next().ok_or("--service needs a value")?,
            "--timeout" => {
                let v = it.next().ok_or("--timeout needs a value")?;
                let secs: f64 = v.parse().map_err(|_| format!("bad --timeout {v:?}"))?;
                if !(secs.is_finite() && secs > 0.0) {
                    return Err(format!("bad --timeout {v:?}"));
                }
                timeout = Duration::from_secs_f64(secs);
            }
            s if s.starts_with('-') => return Err(format!("unknown option {s:?}")),
            s if addr.is_none() => addr = Some(s.to_owned()),
            s => return Err(format!("unexpected argument {s:?}")),
        }
    }
    let addr = addr.unwrap_or_else(default_addr);
    Ok(Args {
        addr,
        service,
        timeout,
    })
}

/// `http://` + the env-server's own listen address with a wildcard host made loopback.
fn default_addr() -> String {
    let listen = std::env::var("UAVDC_ADDR").unwrap_or_default();
    let port = listen
        .rsplit_once(':')
        .map(|(_, p)| p)
        .filter(|p| !p.is_empty() && *p != "0");
    let host = listen.rsplit_once(':').map(|(h, _)| h).unwrap_or("");
    let host = match host {
        "" | "0.0.0.0" | "[::]" | "::" => "127.0.0.1",
        h => h,
    };
    format!("http://{host}:{}", port.unwrap_or("50051"))
}

async fn check(args: &Args) -> Result<ServingStatus, String> {
    let endpoint = Endpoint::from_shared(args.addr.clone())
        .map_err(|e| format!("bad address {:?}: {e}", args.addr))?
        .connect_timeout(args.timeout)
        .timeout(args.timeout);
    let channel = endpoint
        .connect()
        .await
        .map_err(|e| format!("connect {}: {e}", args.addr))?;
    let mut client = HealthClient::new(channel);
    let request = HealthCheckRequest {
        service: args.service.clone(),
    };
    let response = client
        .check(request)
        .await
        .map_err(|s| format!("Check: {s}"))?;
    Ok(ServingStatus::try_from(response.into_inner().status).unwrap_or(ServingStatus::Unknown))
}

fn main() -> ExitCode {
    let args = match parse_args() {
        Ok(a) => a,
        Err(msg) => {
            if !msg.is_empty() {
                eprintln!("health-probe: {msg}");
            }
            eprintln!("{USAGE}");
            return ExitCode::from(2);
        }
    };
    let runtime = match tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("health-probe: runtime: {e}");
            return ExitCode::from(1);
        }
    };
    // The whole probe, connect included, is bounded by one timeout (plus a little slack).
    let deadline = args.timeout + Duration::from_millis(500);
    let result = runtime.block_on(async {
        tokio::time::timeout(deadline, check(&args))
            .await
            .unwrap_or_else(|_| Err(format!("timed out after {deadline:?}")))
    });
    match result {
        Ok(ServingStatus::Serving) => {
            println!("{} {:?}: SERVING", args.addr, args.service);
            ExitCode::SUCCESS
        }
        Ok(status) => {
            println!("{} {:?}: {}", args.addr, args.service, status.as_str_name());
            ExitCode::from(1)
        }
        Err(msg) => {
            eprintln!("health-probe: {msg}");
            ExitCode::from(1)
        }
    }
}
