//! The trainer against a server that wants a token: refused without `--token-file` (the error
//! says so), trains and evaluates with it; and over TLS (`https://`, `--ca`) with certificates
//! made here.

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

#[test]
fn the_trainer_trains_over_tls_trusting_the_ca_it_is_given() {
    use rcgen::{BasicConstraints, CertificateParams, IsCa, Issuer, KeyPair};
    let dir = std::env::temp_dir().join(format!("uavdc-trainer-tls-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let mut ca_params = CertificateParams::new(Vec::<String>::new()).unwrap();
    ca_params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    let ca_key = KeyPair::generate().unwrap();
    let ca_pem = ca_params.self_signed(&ca_key).unwrap().pem();
    let issuer = Issuer::new(ca_params, ca_key);
    let key = KeyPair::generate().unwrap();
    let cert = CertificateParams::new(vec!["localhost".to_string()])
        .unwrap()
        .signed_by(&key, &issuer)
        .unwrap();
    let ca_file = dir.join("ca.pem");
    std::fs::write(&ca_file, &ca_pem).unwrap();
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap();
    let config = uavdc_server::ServerConfig {
        tls: Some(uavdc_server::TlsFiles {
            cert: cert.pem().into_bytes(),
            key: key.serialize_pem().into_bytes(),
            client_ca: None,
        }),
        ..Default::default()
    };
    let server = rt
        .block_on(uavdc_server::start("127.0.0.1:0".parse().unwrap(), config))
        .unwrap();
    let url = format!("https://localhost:{}", server.addr().port());
    let trainer = env!("CARGO_BIN_EXE_trainer");
    let eval = |ca: Option<&std::path::Path>| {
        let mut c = Command::new(trainer);
        c.args(["--log", "warn"]);
        if let Some(ca) = ca {
            c.arg("--ca").arg(ca);
        }
        c.args([
            "eval",
            "--policy",
            "greedy",
            "--episodes",
            "2",
            "--env",
            &url,
            "--out",
        ])
        .arg(dir.join("greedy.json"))
        .output()
        .unwrap()
    };
    let ok = eval(Some(&ca_file));
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    assert!(String::from_utf8_lossy(&ok.stdout).contains("completion rate"));
    // Without the CA the system's roots do not trust this server.
    let refused = eval(None);
    assert!(!refused.status.success());
    rt.block_on(server.shutdown()).unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
}
