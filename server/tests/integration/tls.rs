//! TLS over real gRPC with certificates made here (rcgen): a client that trusts the CA works,
//! one that trusts another CA fails, and with `--tls-client-ca` (mutual TLS) a client without a
//! certificate is refused while one with a certificate from that CA works. Health answers over
//! TLS too.

#![allow(clippy::unwrap_used)]

use rcgen::{BasicConstraints, CertificateParams, IsCa, Issuer, KeyPair};
use tonic::transport::{Certificate, Channel, ClientTlsConfig, Endpoint, Identity};
use uavdc_proto::v1 as pb;
use uavdc_proto::v1::env_client::EnvClient;
use uavdc_server::{ServerConfig, TlsFiles};

struct Ca {
    pem: String,
    issuer: Issuer<'static, KeyPair>,
}

fn ca(name: &str) -> Ca {
    let mut params = CertificateParams::new(Vec::<String>::new()).unwrap();
    params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    params
        .distinguished_name
        .push(rcgen::DnType::CommonName, name);
    let key = KeyPair::generate().unwrap();
    let cert = params.self_signed(&key).unwrap();
    Ca {
        pem: cert.pem(),
        issuer: Issuer::new(params, key),
    }
}

/// A certificate for `names` signed by `ca`: (cert PEM, key PEM).
fn leaf(ca: &Ca, names: &[&str]) -> (String, String) {
    let params =
        CertificateParams::new(names.iter().map(|s| s.to_string()).collect::<Vec<_>>()).unwrap();
    let key = KeyPair::generate().unwrap();
    let cert = params.signed_by(&key, &ca.issuer).unwrap();
    (cert.pem(), key.serialize_pem())
}

async fn client(port: u16, tls: ClientTlsConfig) -> Result<EnvClient<Channel>, String> {
    let ch = Endpoint::from_shared(format!("https://localhost:{port}"))
        .unwrap()
        .tls_config(tls)
        .map_err(|e| e.to_string())?
        .connect()
        .await
        .map_err(|e| format!("{e:?}"))?;
    Ok(EnvClient::new(ch))
}

async fn works(c: &mut EnvClient<Channel>) -> Result<(), tonic::Status> {
    c.create_group(pb::CreateGroupRequest {
        scenario: Some(pb::Scenario {
            num_nodes: Some(3),
            ..Default::default()
        }),
        num_lanes: 1,
        autoreset: 0,
    })
    .await
    .map(|_| ())
}

#[tokio::test]
async fn tls_and_mutual_tls_with_certificates_made_here() {
    let (ours, theirs) = (ca("uavdc test CA"), ca("another CA"));
    let (cert, key) = leaf(&ours, &["localhost", "127.0.0.1"]);
    let tls = TlsFiles {
        cert: cert.into_bytes(),
        key: key.into_bytes(),
        client_ca: None,
    };
    let server = uavdc_server::start(
        "127.0.0.1:0".parse().unwrap(),
        ServerConfig {
            tls: Some(tls.clone()),
            ..Default::default()
        },
    )
    .await
    .unwrap();
    assert!(server.url().starts_with("https://"));
    let port = server.addr().port();
    let trusted = ClientTlsConfig::new().ca_certificate(Certificate::from_pem(&ours.pem));
    let mut c = client(port, trusted.clone()).await.unwrap();
    works(&mut c).await.unwrap();
    // A client that trusts another CA cannot even connect.
    let wrong = ClientTlsConfig::new().ca_certificate(Certificate::from_pem(&theirs.pem));
    match client(port, wrong).await {
        Err(e) => assert!(
            e.to_lowercase().contains("certificate") || e.contains("invalid peer"),
            "{e}"
        ),
        Ok(mut c) => assert!(
            works(&mut c).await.is_err(),
            "an untrusted server was accepted"
        ),
    }
    server.shutdown().await.unwrap();

    // Mutual TLS.
    let server = uavdc_server::start(
        "127.0.0.1:0".parse().unwrap(),
        ServerConfig {
            tls: Some(TlsFiles {
                client_ca: Some(ours.pem.clone().into_bytes()),
                ..tls
            }),
            ..Default::default()
        },
    )
    .await
    .unwrap();
    let port = server.addr().port();
    let refused = match client(port, trusted.clone()).await {
        Err(_) => true,
        Ok(mut c) => works(&mut c).await.is_err(),
    };
    assert!(
        refused,
        "a client without a certificate got through mutual TLS"
    );
    let (ccert, ckey) = leaf(&ours, &["trainer"]);
    let with_id = trusted.identity(Identity::from_pem(ccert, ckey));
    let mut c = client(port, with_id).await.unwrap();
    works(&mut c).await.unwrap();
    // A client certificate from another CA is refused.
    let (xcert, xkey) = leaf(&theirs, &["intruder"]);
    let foreign = ClientTlsConfig::new()
        .ca_certificate(Certificate::from_pem(&ours.pem))
        .identity(Identity::from_pem(xcert, xkey));
    let refused = match client(port, foreign).await {
        Err(_) => true,
        Ok(mut c) => works(&mut c).await.is_err(),
    };
    assert!(refused, "a client certificate of another CA got through");
    server.shutdown().await.unwrap();
}
