//! Why the master cannot be reached, on one line: an error and its causes ("transport error"
//! alone names no cause), with the fix for the mistakes a TLS set-up invites.
//!
//! Most of the fixes are read from the causes' text, because the typed errors behind them are
//! out of reach: rustls' `Error` comes inside an `io::Error` whose kind (`InvalidData`) is the
//! same for every TLS failure, and neither it nor hyper's or h2's `Error` is re-exported by
//! tonic, so naming them would take new dependencies. Only I/O errors are read by their kind.
//! Each text matched is pinned by a test here, with the text as the locked library writes it
//! and, where a connection can provoke it, with the error itself.

use std::io::ErrorKind;

use tonic::Status;

/// The master's certificate is for other names. rustls 0.23: `CertificateError::
/// NotValidForNameContext` writes "certificate not valid for name …" (webpki's verifier makes
/// this one), `CertificateError::NotValidForName` its variant name.
const WRONG_NAME: [&str; 2] = ["NotValidForName", "not valid for name"];
const WRONG_NAME_FIX: &str = "the master's certificate is not issued for this name: pass --tls-domain with a name it is issued for";

/// The master's certificate is not signed by the CA given. rustls 0.23 writes these
/// `CertificateError`s as their variant names: `UnknownIssuer` (no CA of that name),
/// `BadSignature` (a CA of that name, but another key). No locked library writes "unknown
/// issuer"; it stays for the other spelling.
const OTHER_CA: [&str; 3] = ["UnknownIssuer", "unknown issuer", "BadSignature"];
const OTHER_CA_FIX: &str =
    "the master's certificate is not signed by the --tls-ca given: pass the CA that signed it";

/// TLS spoken to a plaintext master: its first bytes are no TLS record. rustls 0.23:
/// `Error::InvalidMessage(InvalidMessage::InvalidContentType)` writes "received corrupt message
/// of type InvalidContentType".
const NOT_TLS: [&str; 2] = ["InvalidContentType", "corrupt message"];
const NOT_TLS_FIX: &str = "the master does not serve TLS: use an http:// address without --tls-ca";

/// Plaintext spoken to a TLS master, which drops the connection (lower case, matched on the
/// chain in lower case):
/// - "connection closed": hyper 1's `Error::new_canceled().with("connection closed")` when the
///   HTTP/2 connection ends before an answer;
/// - "connection was not ready": hyper 1's canceled error when the connection ends before its
///   HTTP/2 handshake is done — a TLS server's alert can end it that early (seen once, in the
///   live test below, during a `.ci/run` on a 2-core machine);
/// - "h2 protocol error": tonic's `Status` message for an h2 error;
/// - "frame with invalid size": h2's `Reason::FRAME_SIZE_ERROR` (a TLS record read as an HTTP/2
///   frame);
/// - "connection reset", "broken pipe", "end of file": std's text for an [`std::io::Error`] of
///   a kind in [`PLAINTEXT_TO_TLS_IO`] (for a reset connection h2 makes one of kind
///   `BrokenPipe`, "stream closed because of a broken pipe"). Read as kinds where the chain
///   holds the `io::Error` (hyper's `Error` gives it as its `source()`); as text where h2's
///   `Error` holds it, which writes it but gives no `source()`.
const PLAINTEXT_TO_TLS: [&str; 7] = [
    "connection reset",
    "broken pipe",
    "connection closed",
    "connection was not ready",
    "h2 protocol error",
    "frame with invalid size",
    "end of file",
];
/// The kinds of I/O error a plaintext client gets from a TLS master that drops it.
const PLAINTEXT_TO_TLS_IO: [ErrorKind; 3] = [
    ErrorKind::ConnectionReset,
    ErrorKind::BrokenPipe,
    ErrorKind::UnexpectedEof,
];
const PLAINTEXT_TO_TLS_FIX: &str = "if the master serves TLS, use an https:// address and --tls-ca";

/// An error and its causes on one line, with the fix when a TLS set-up looks wrong.
pub(crate) fn explain(error: &(dyn std::error::Error + 'static), master: &str) -> String {
    explain_chain(error.to_string(), error.source(), master)
}

/// [`explain`] for a call's status: its message, then its transport error's causes.
pub(crate) fn explain_status(status: &Status, master: &str) -> String {
    explain_chain(
        status.message().to_owned(),
        std::error::Error::source(status),
        master,
    )
}

fn explain_chain(
    head: String,
    mut source: Option<&(dyn std::error::Error + 'static)>,
    master: &str,
) -> String {
    let mut chain = head;
    let mut io_kinds = Vec::new();
    while let Some(cause) = source {
        if let Some(io) = cause.downcast_ref::<std::io::Error>() {
            io_kinds.push(io.kind());
        }
        let text = cause.to_string();
        if !chain.contains(&text) {
            chain = format!("{chain}: {text}");
        }
        source = cause.source();
    }
    match hint(&chain, &io_kinds, master.starts_with("http://")) {
        Some(hint) => format!("{chain}; {hint}"),
        None => chain,
    }
}

/// The fix for a failure whose causes read `chain` and include I/O errors of `io_kinds`, when
/// the worker speaks `plaintext` (or TLS) to the master.
fn hint(chain: &str, io_kinds: &[ErrorKind], plaintext: bool) -> Option<&'static str> {
    let says = |texts: &[&str]| texts.iter().any(|s| chain.contains(s));
    if says(&WRONG_NAME) {
        Some(WRONG_NAME_FIX)
    } else if says(&OTHER_CA) {
        Some(OTHER_CA_FIX)
    } else if !plaintext && says(&NOT_TLS) {
        Some(NOT_TLS_FIX)
    } else if plaintext
        && (io_kinds.iter().any(|k| PLAINTEXT_TO_TLS_IO.contains(k)) || {
            let lower = chain.to_ascii_lowercase();
            PLAINTEXT_TO_TLS.iter().any(|s| lower.contains(s))
        })
    {
        Some(PLAINTEXT_TO_TLS_FIX)
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const HTTP: &str = "http://head:50051";
    const HTTPS: &str = "https://head:50051";

    /// An error with a message and a cause, as transport errors nest.
    #[derive(Debug)]
    struct Layer(String, Option<Box<dyn std::error::Error + 'static>>);

    impl std::fmt::Display for Layer {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.write_str(&self.0)
        }
    }

    impl std::error::Error for Layer {
        fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
            self.1.as_deref()
        }
    }

    /// "transport error", caused by an error that reads `text`.
    fn transport(text: &str) -> Layer {
        Layer(
            "transport error".into(),
            Some(Box::new(Layer(text.into(), None))),
        )
    }

    #[test]
    fn the_chain_is_one_line_of_distinct_causes() {
        // As tonic, hyper-util and std nest a refused connection; it has no fix to suggest.
        let refused = std::io::Error::from(ErrorKind::ConnectionRefused);
        let refused_text = refused.to_string();
        let error = Layer(
            "transport error".into(),
            Some(Box::new(Layer(
                "tcp connect error".into(),
                Some(Box::new(Layer(
                    "tcp connect error".into(),
                    Some(Box::new(refused)),
                ))),
            ))),
        );
        assert_eq!(
            explain(&error, HTTP),
            format!("transport error: tcp connect error: {refused_text}")
        );
    }

    /// The texts the locked rustls (0.23) writes, and the fix each gets.
    #[test]
    fn rustls_texts_get_their_fix() {
        for (text, fix) in [
            (
                "invalid peer certificate: certificate not valid for name \"wrong.example\"; \
                 certificate is only valid for DnsName(\"localhost\") or IpAddress(127.0.0.1)",
                WRONG_NAME_FIX,
            ),
            ("invalid peer certificate: NotValidForName", WRONG_NAME_FIX),
            ("invalid peer certificate: UnknownIssuer", OTHER_CA_FIX),
            ("invalid peer certificate: BadSignature", OTHER_CA_FIX),
            ("unknown issuer", OTHER_CA_FIX),
            (
                "received corrupt message of type InvalidContentType",
                NOT_TLS_FIX,
            ),
        ] {
            let explained = explain(&transport(text), HTTPS);
            assert_eq!(explained, format!("transport error: {text}; {fix}"));
        }
    }

    #[test]
    fn a_plaintext_master_is_named_only_to_a_tls_worker() {
        let text = "received corrupt message of type InvalidContentType";
        assert!(explain(&transport(text), HTTP).ends_with(text));
    }

    /// The texts hyper 1, h2 0.4, tonic 0.14 and std write when a plaintext worker reaches a TLS
    /// master, and the fix they get from a plaintext worker only.
    #[test]
    fn a_tls_master_dropping_a_plaintext_worker_gets_the_tls_fix() {
        let mut texts = vec![
            "operation was canceled: connection closed".to_owned(),
            "operation was canceled: transport error: connection was not ready".to_owned(),
            "connection closed before message completed".to_owned(),
            "h2 protocol error: http2 error".to_owned(),
            "connection error detected: frame with invalid size".to_owned(),
            "stream closed because of a broken pipe".to_owned(),
            // Linux's, through std.
            "Connection reset by peer (os error 104)".to_owned(),
            "Broken pipe (os error 32)".to_owned(),
        ];
        // std's, for an io::Error of a kind alone, which h2 writes without giving it as a
        // source.
        texts.extend(PLAINTEXT_TO_TLS_IO.map(|kind| std::io::Error::from(kind).to_string()));
        for text in &texts {
            assert!(
                explain(&transport(text), HTTP).ends_with(PLAINTEXT_TO_TLS_FIX),
                "{text}"
            );
            assert!(
                explain(&transport(text), HTTPS).ends_with(text),
                "a TLS worker gets no such fix: {text}"
            );
        }
    }

    #[test]
    fn io_errors_in_the_chain_are_read_by_kind_not_text() {
        for kind in PLAINTEXT_TO_TLS_IO {
            let error = Layer(
                "transport error".into(),
                Some(Box::new(std::io::Error::new(kind, "dropped"))),
            );
            assert_eq!(
                explain(&error, HTTP),
                format!("transport error: dropped; {PLAINTEXT_TO_TLS_FIX}"),
                "{kind:?}"
            );
        }
        let error = Layer(
            "transport error".into(),
            Some(Box::new(std::io::Error::new(
                ErrorKind::TimedOut,
                "dropped",
            ))),
        );
        assert_eq!(explain(&error, HTTP), "transport error: dropped");
    }

    #[test]
    fn a_status_is_explained_by_its_message_and_its_causes() {
        let status = Status::from_error(Box::new(std::io::Error::from(ErrorKind::ConnectionReset)));
        assert!(
            explain_status(&status, HTTP).ends_with(PLAINTEXT_TO_TLS_FIX),
            "{}",
            explain_status(&status, HTTP)
        );
        let status = Status::unavailable("the master restarts");
        assert_eq!(explain_status(&status, HTTP), "the master restarts");
    }

    #[test]
    fn the_certificate_fixes_come_before_the_others() {
        let text = "invalid peer certificate: BadSignature: connection closed";
        assert!(explain(&transport(text), HTTP).ends_with(OTHER_CA_FIX));
        let text = "NotValidForName UnknownIssuer";
        assert!(explain(&transport(text), HTTPS).ends_with(WRONG_NAME_FIX));
    }

    /// The errors themselves, from the locked tonic, hyper, h2 and rustls: a master with a
    /// test certificate (CA `ca.pem`, for localhost and 127.0.0.1, until 2126), a plaintext
    /// one, and sockets that drop the worker the ways a TLS server does. An upgrade that
    /// changes what they write fails here.
    mod live {
        use std::time::Duration;

        use kinevo_master::{Run, RunOptions, RunningMaster, ServiceConfig, TlsIdentity};
        use kinevo_proto::auth::ClientSecurity;
        use kinevo_proto::v1::{self as pb, work_queue_client::WorkQueueClient};
        use tokio::io::{AsyncReadExt, AsyncWriteExt};

        use super::super::*;

        const CA: &str = include_str!("../testdata/tls/ca.pem");
        /// Another CA of the same name as `CA`: the signature does not check.
        const SAME_NAME_CA: &str = include_str!("../testdata/tls/same-name-ca.pem");
        /// A CA of another name.
        const OTHER_CA: &str = include_str!("../testdata/tls/other-ca.pem");
        const CERT: &str = include_str!("../testdata/tls/cert.pem");
        const KEY: &str = include_str!("../testdata/tls/key.pem");

        async fn master(tls: bool, dir: &std::path::Path) -> RunningMaster {
            let experiment = kinevo_sim::Experiment::from_toml_str(
                &crate::definition::tests::reply("tls", "").experiment_toml,
            )
            .unwrap();
            let run = Run::create(experiment, None, dir, RunOptions::default()).unwrap();
            let config = ServiceConfig {
                tls: tls.then(|| TlsIdentity {
                    cert_pem: CERT.into(),
                    key_pem: KEY.into(),
                }),
                ..ServiceConfig::default()
            };
            RunningMaster::start_with(run, "127.0.0.1:0".parse().unwrap(), config)
                .await
                .unwrap()
        }

        /// What the worker says when it connects to `url` and asks for the experiment, as
        /// the session explains it: the connection's error, or the call's.
        async fn explained(url: &str, ca: Option<&str>, domain: Option<&str>) -> String {
            let security = ClientSecurity {
                tls_ca: ca.map(|pem| pem.as_bytes().to_vec()),
                tls_domain: domain.map(str::to_owned),
                token: None,
            };
            let endpoint = security
                .endpoint(url)
                .unwrap()
                .connect_timeout(Duration::from_secs(5));
            let channel = match endpoint.connect().await {
                Ok(channel) => channel,
                Err(e) => return explain(&e, url),
            };
            let mut client = WorkQueueClient::with_interceptor(channel, security.interceptor());
            match client
                .get_experiment(pb::GetExperimentRequest { worker: None })
                .await
            {
                Ok(_) => "answered".into(),
                Err(status) => {
                    assert!(crate::decisions::is_transient(&status), "{status:?}");
                    explain_status(&status, url)
                }
            }
        }

        #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
        async fn tls_mistakes_against_a_real_master_get_their_fix() {
            let (tls_dir, plain_dir) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
            let tls = master(true, tls_dir.path()).await;
            let plain = master(false, plain_dir.path()).await;
            let (at, plain_at) = (tls.addr, plain.addr);

            let said = explained(&format!("https://{at}"), Some(CA), None).await;
            assert_eq!(said, "answered", "the certificate is good");

            let said = explained(&format!("https://{at}"), Some(CA), Some("wrong.example")).await;
            assert!(said.contains("not valid for name"), "{said}");
            assert!(said.ends_with(WRONG_NAME_FIX), "{said}");

            let said = explained(&format!("https://{at}"), Some(SAME_NAME_CA), None).await;
            assert!(said.contains("BadSignature"), "{said}");
            assert!(said.ends_with(OTHER_CA_FIX), "{said}");

            let said = explained(&format!("https://{at}"), Some(OTHER_CA), None).await;
            assert!(said.contains("UnknownIssuer"), "{said}");
            assert!(said.ends_with(OTHER_CA_FIX), "{said}");

            let said = explained(&format!("https://{plain_at}"), Some(CA), None).await;
            assert!(
                said.contains("corrupt message of type InvalidContentType"),
                "{said}"
            );
            assert!(said.ends_with(NOT_TLS_FIX), "{said}");

            // The master drops the connection, or answers with a TLS alert that h2 reads as a
            // frame: which one the worker sees first is a race, so it tries a few times.
            for _ in 0..5 {
                let said = explained(&format!("http://{at}"), None, None).await;
                assert!(said.ends_with(PLAINTEXT_TO_TLS_FIX), "{said}");
            }

            tls.stop().await.unwrap();
            plain.stop().await.unwrap();
        }

        /// How a socket treats the worker's first bytes.
        #[derive(Clone, Copy, Debug)]
        enum Dropping {
            /// Answers with a TLS alert record, as a TLS server does to what is not TLS.
            Alert,
            /// Resets the connection (hyper: "connection closed", or an `io::Error` of kind
            /// `BrokenPipe`).
            Reset,
        }

        async fn dropping(how: Dropping) -> std::net::SocketAddr {
            let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
            let at = listener.local_addr().unwrap();
            tokio::spawn(async move {
                while let Ok((mut socket, _)) = listener.accept().await {
                    tokio::spawn(async move {
                        let _ = socket.read(&mut [0; 1024]).await;
                        match how {
                            Dropping::Alert => {
                                // Alert, TLS 1.2, 2 bytes: fatal, decode_error.
                                let _ = socket.write_all(&[0x15, 3, 3, 0, 2, 2, 50]).await;
                                tokio::time::sleep(Duration::from_secs(5)).await;
                            }
                            Dropping::Reset => {
                                let _ = socket.set_zero_linger();
                            }
                        }
                    });
                }
            });
            at
        }

        /// Each way, a few times: what the worker sees first (the connection's end, the bytes
        /// read, the write that fails) is a race.
        #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
        async fn a_tls_server_dropping_plaintext_gets_the_tls_fix() {
            for how in [Dropping::Alert, Dropping::Reset] {
                let at = dropping(how).await;
                for _ in 0..5 {
                    let said = explained(&format!("http://{at}"), None, None).await;
                    assert!(said.ends_with(PLAINTEXT_TO_TLS_FIX), "{how:?}: {said}");
                }
            }
        }
    }
}
