//! The shared token and TLS: calls without the token, or with a wrong one, are UNAUTHENTICATED;
//! with the right one they work; health answers without one; a TLS master refuses plaintext and
//! serves a client that trusts its CA (and no other).

#![allow(clippy::unwrap_used)] // a test or an example: a panic is its failure report

mod support;

#[path = "../../tests/support/certificates.rs"]
mod certificates;
use certificates::certificates;

use std::time::Duration;

use kinevo_master::{Run, RunningMaster, ServiceConfig, TlsIdentity};
use kinevo_proto::auth::{ClientSecurity, Token};
use kinevo_proto::v1::{
    self as pb, monitor_client::MonitorClient, work_queue_client::WorkQueueClient,
};
use support::*;
use tonic::Code;
use tonic_health::pb::{
    HealthCheckRequest, health_check_response::ServingStatus, health_client::HealthClient,
};

const LEASE: Duration = Duration::from_secs(30);

async fn start_secured(dir: &std::path::Path, config: ServiceConfig) -> RunningMaster {
    let run = Run::create(experiment(2, 3), None, dir, options(LEASE)).unwrap();
    RunningMaster::start_with(run, "127.0.0.1:0".parse().unwrap(), config)
        .await
        .unwrap()
}

fn security(token: Option<&str>, ca: Option<&[u8]>) -> ClientSecurity {
    ClientSecurity {
        tls_ca: ca.map(<[u8]>::to_vec),
        tls_domain: None,
        token: token.map(|t| Token::from_secret(t).unwrap()),
    }
}

/// GetExperiment (WorkQueue) and GetStatus (Monitor) with `security` against `url`.
async fn calls(
    url: &str,
    security: &ClientSecurity,
) -> (Result<(), tonic::Status>, Result<(), tonic::Status>) {
    let channel = match security.endpoint(url).unwrap().connect().await {
        Ok(c) => c,
        Err(e) => {
            let refused = tonic::Status::unavailable(format!("cannot connect: {e}"));
            return (Err(refused.clone()), Err(refused));
        }
    };
    let mut work = WorkQueueClient::with_interceptor(channel.clone(), security.interceptor());
    let mut monitor = MonitorClient::with_interceptor(channel, security.interceptor());
    let a = work
        .get_experiment(pb::GetExperimentRequest {
            worker: identity("w"),
        })
        .await
        .map(|_| ());
    let b = monitor
        .get_status(pb::GetStatusRequest {})
        .await
        .map(|_| ());
    (a, b)
}

#[tokio::test]
async fn without_the_token_or_with_a_wrong_one_calls_are_unauthenticated_and_health_stays_open() {
    let dir = tempfile::tempdir().unwrap();
    let config = ServiceConfig {
        token: Some(Token::from_secret("s3cret-token").unwrap()),
        ..ServiceConfig::default()
    };
    let master = start_secured(dir.path(), config).await;
    let url = master.url();

    for (token, what) in [
        (None, "no token"),
        (Some("guess"), "a wrong token"),
        (Some("s3cret-tokeN"), "a near miss"),
    ] {
        let (work, monitor) = calls(&url, &security(token, None)).await;
        for (service, result) in [("WorkQueue", work), ("Monitor", monitor)] {
            let status = result.expect_err(&format!("{service} with {what} must be refused"));
            assert_eq!(
                status.code(),
                Code::Unauthenticated,
                "{service} with {what}: {status}"
            );
        }
    }
    let (work, monitor) = calls(&url, &security(Some("s3cret-token"), None)).await;
    work.expect("WorkQueue with the token");
    monitor.expect("Monitor with the token");
    let (missing, _) = calls(&url, &security(None, None)).await;
    assert!(
        missing.unwrap_err().message().contains("--token-file"),
        "the refusal says how to fix it"
    );

    // Kubernetes probes send no token.
    let mut health = HealthClient::new(
        tonic::transport::Channel::from_shared(url.clone())
            .unwrap()
            .connect()
            .await
            .unwrap(),
    );
    let reply = health
        .check(HealthCheckRequest {
            service: "kinevo.v1.WorkQueue".into(),
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(reply.status, ServingStatus::Serving as i32);
    master.stop().await.unwrap();
}

#[tokio::test]
async fn a_tls_master_refuses_plaintext_and_serves_a_client_that_trusts_its_ca() {
    let (ca, cert, key) = certificates();
    let (other_ca, _, _) = certificates();
    let dir = tempfile::tempdir().unwrap();
    let config = ServiceConfig {
        tls: Some(TlsIdentity {
            cert_pem: cert.into_bytes(),
            key_pem: key.into_bytes(),
        }),
        token: Some(Token::from_secret("t").unwrap()),
        ..ServiceConfig::default()
    };
    let master = start_secured(dir.path(), config).await;
    let https = format!("https://{}", master.addr);

    let (plain, _) = calls(&master.url(), &security(Some("t"), None)).await;
    let refused = plain.expect_err("a plaintext client is refused");
    assert!(
        matches!(
            refused.code(),
            Code::Unavailable | Code::Unknown | Code::Internal
        ),
        "{refused}"
    );

    let (untrusted, _) = calls(&https, &security(Some("t"), Some(other_ca.as_bytes()))).await;
    untrusted.expect_err("a client that does not trust the master's CA cannot talk to it");

    let (work, monitor) = calls(&https, &security(Some("t"), Some(ca.as_bytes()))).await;
    work.expect("WorkQueue over TLS");
    monitor.expect("Monitor over TLS");
    let (no_token, _) = calls(&https, &security(None, Some(ca.as_bytes()))).await;
    assert_eq!(
        no_token.unwrap_err().code(),
        Code::Unauthenticated,
        "TLS does not replace the token"
    );

    // A bad key is refused at start-up, not by a server that never comes up.
    let bad = ServiceConfig {
        tls: Some(TlsIdentity {
            cert_pem: b"not a certificate".to_vec(),
            key_pem: b"not a key".to_vec(),
        }),
        ..ServiceConfig::default()
    };
    let other = tempfile::tempdir().unwrap();
    let run = Run::create(experiment(2, 3), None, other.path(), options(LEASE)).unwrap();
    let err = RunningMaster::start_with(run, "127.0.0.1:0".parse().unwrap(), bad)
        .await
        .unwrap_err();
    assert!(err.to_string().contains("TLS certificate or key"), "{err}");
    master.stop().await.unwrap();
}
