//! The `env-server` binary as users run it: flags, the stdout address line, health over the real

#![allow(clippy::unwrap_used)]
//! port, and a clean exit on SIGTERM; bad flags exit 64.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::common::{self, BIN};

#[test]
fn bad_flags_exit_64_with_a_message() {
    for args in [
        vec!["--max-lanes", "0"],
        vec!["--idle-timeout", "nan"],
        vec!["--addr", "not-an-address"],
        vec!["--no-such-flag"],
        vec!["--log", "warn,x=["],
    ] {
        let out = Command::new(BIN)
            .args(&args)
            .env_remove("RUST_LOG")
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(64), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        let flag = args[0];
        assert!(
            err.contains(flag) || err.contains(args.get(1).unwrap_or(&"")),
            "{args:?}: {err}"
        );
    }
}

#[test]
fn serves_on_port_0_and_exits_cleanly_on_sigterm() {
    let (mut child, addr) = common::spawn(
        [
            "--addr",
            "127.0.0.1:0",
            "--log-format",
            "json",
            "--grace-period",
            "2",
        ],
        Stdio::piped(),
    );
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let mut c = uavdc_proto::v1::env_client::EnvClient::connect(format!("http://{addr}"))
            .await
            .unwrap();
        let r = c
            .create_group(uavdc_proto::v1::CreateGroupRequest {
                scenario: None,
                num_lanes: 2,
                autoreset: 0,
            })
            .await
            .unwrap()
            .into_inner();
        assert_eq!(r.spec.unwrap().num_nodes, 25);
    });
    let pid = child.id().to_string();
    assert!(
        Command::new("kill")
            .args(["-TERM", &pid])
            .status()
            .unwrap()
            .success()
    );
    let started = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(
            started.elapsed() < Duration::from_secs(10),
            "no exit after SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    assert_eq!(status.code(), Some(0));
    let mut logs = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut logs).unwrap();
    assert!(logs.contains("\"signal\":\"SIGTERM\""), "{logs}");
    assert!(logs.contains("group created"), "{logs}");
    assert!(
        logs.lines().all(|l| l.starts_with('{')),
        "json logs: {logs}"
    );
}
