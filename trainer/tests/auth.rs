//! The trainer against a server that wants a token: refused without `--token-file` (the error
//! says so), trains and evaluates with it.

#![allow(clippy::unwrap_used)]

use std::process::Command;

#[test]
fn the_trainer_sends_its_token_file_to_the_servers() {
    let dir = std::env::temp_dir().join(format!("uavdc-trainer-auth-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let (tokens, mine) = (dir.join("tokens"), dir.join("my-token"));
    std::fs::write(&tokens, "lab-token-1\nlab-token-2\n").unwrap();
    std::fs::write(&mine, "# the lab's\nlab-token-2\n").unwrap();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap();
    let config = uavdc_server::ServerConfig {
        auth: Some(uavdc_server::auth::Tokens::load(&tokens).unwrap()),
        ..Default::default()
    };
    let server = rt
        .block_on(uavdc_server::start("127.0.0.1:0".parse().unwrap(), config))
        .unwrap();
    let trainer = env!("CARGO_BIN_EXE_trainer");
    let quickstart = concat!(env!("CARGO_MANIFEST_DIR"), "/../configs/quickstart.toml");
    let train = |extra: &[&str], run: &str| {
        Command::new(trainer)
            .args(["--log", "warn"])
            .args(extra)
            .args([
                "train",
                "--config",
                quickstart,
                "--episodes",
                "3",
                "--no-progress",
            ])
            .args(["--env", &server.url(), "--run-dir"])
            .arg(dir.join(run))
            .output()
            .unwrap()
    };
    let refused = train(&[], "a");
    assert!(!refused.status.success());
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(err.contains("missing token"), "{err}");
    let ok = train(&["--token-file", mine.to_str().unwrap()], "b");
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    assert!(String::from_utf8_lossy(&ok.stdout).contains("trained 3 episodes"));
    let eval = Command::new(trainer)
        .args(["--log", "warn", "eval", "--episodes", "2", "--checkpoint"])
        .arg(dir.join("b"))
        .args(["--env", &server.url()])
        .env("UAVDC_TOKEN_FILE", &mine)
        .output()
        .unwrap();
    assert!(
        eval.status.success(),
        "{}",
        String::from_utf8_lossy(&eval.stderr)
    );
    rt.block_on(server.shutdown()).unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
}
