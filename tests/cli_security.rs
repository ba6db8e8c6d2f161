//! Tokens and TLS: `/metrics` is served without the workers' token and shows none of it, a
//! missing token file or TLS key is one clear line, and a worker's TLS mistakes are one line
//! naming the fix.
//!
//! The `kinevo` binary as a user meets it: real processes, real files, real ports on loopback.

#![allow(clippy::unwrap_used)] // a test or an example: a panic is its failure report

mod support;
use support::certificates::certificates;

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use support::{GOOD, assert_one_clear_line, wait_for_file};
// Every command here runs as a user runs it, backtraces on: a mistake must still read as one line.
use support::kinevo_with_backtraces as kinevo;

/// `/metrics` asks for no token even when the master does (README, "Metrics"): a scraper gets
/// the counters, and nothing else is served there.
#[test]
fn metrics_are_served_without_the_token_a_master_asks_workers_for() {
    use std::io::{Read, Write};
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("e.toml");
    std::fs::write(&file, GOOD).unwrap();
    let token = dir.path().join("token");
    std::fs::write(&token, "a-long-shared-secret-of-the-cluster\n").unwrap();
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let mut master = kinevo()
        .args([
            "master",
            "--listen",
            "127.0.0.1:0",
            "--metrics",
            &format!("127.0.0.1:{port}"),
            "--token-file",
        ])
        .arg(&token)
        .arg("--experiment")
        .arg(&file)
        .arg("--run-dir")
        .arg(dir.path().join("run"))
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    wait_for_file(&dir.path().join("run/master.addr"));
    let get = |path: &str| {
        let deadline = Instant::now() + Duration::from_secs(20);
        loop {
            if let Ok(mut s) = std::net::TcpStream::connect(("127.0.0.1", port)) {
                write!(
                    s,
                    "GET {path} HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n\r\n"
                )
                .unwrap();
                let mut reply = String::new();
                let _ = s.read_to_string(&mut reply);
                // The endpoint may answer before the run's first figures are recorded.
                if reply.contains("kinevo_") || Instant::now() >= deadline {
                    return reply;
                }
            }
            assert!(
                Instant::now() < deadline,
                "no metrics endpoint on port {port}"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    };
    let reply = get("/metrics");
    let _ = master.kill();
    let _ = master.wait();
    assert!(reply.starts_with("HTTP/1.1 200"), "{reply}");
    assert!(reply.contains("kinevo_generation"), "{reply}");
    assert!(!reply.contains("a-long-shared-secret"), "{reply}");
}

#[test]
fn a_missing_token_file_or_tls_key_is_one_clear_line_and_leaves_no_run_directory() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("e.toml");
    std::fs::write(&file, GOOD).unwrap();
    let run_dir = dir.path().join("run");
    let master = |extra: &[&str]| {
        kinevo()
            .args(["master", "--listen", "127.0.0.1:0", "--experiment"])
            .arg(&file)
            .arg("--run-dir")
            .arg(&run_dir)
            .args(extra)
            .output()
            .unwrap()
    };
    let out = master(&["--token-file", "/nonexistent/token"]);
    assert_one_clear_line(&out, "cannot read the token file /nonexistent/token");
    let out = master(&[
        "--tls-cert",
        "/nonexistent/cert.pem",
        "--tls-key",
        "/nonexistent/key.pem",
    ]);
    assert_one_clear_line(
        &out,
        "cannot read the TLS certificate /nonexistent/cert.pem",
    );
    assert!(!run_dir.exists(), "nothing was started");

    let worker = kinevo()
        .args([
            "worker",
            "--master",
            "https://127.0.0.1:1",
            "--give-up-after",
            "1",
        ])
        .output()
        .unwrap();
    assert_one_clear_line(&worker, "--tls-ca");
}

/// A worker set up wrongly for a TLS master gives up with one line that says what to change,
/// where it used to say "reached the master" and then only "transport error".
#[test]
fn tls_mistakes_of_a_worker_are_one_line_naming_the_fix() {
    let dir = tempfile::tempdir().unwrap();
    let (ca, cert, key) = certificates();
    let (other_ca, _, _) = certificates();
    for (name, pem) in [
        ("ca.pem", &ca),
        ("cert.pem", &cert),
        ("key.pem", &key),
        ("other-ca.pem", &other_ca),
    ] {
        std::fs::write(dir.path().join(name), pem).unwrap();
    }
    let file = dir.path().join("e.toml");
    std::fs::write(&file, GOOD).unwrap();
    let run_dir = dir.path().join("run");
    let mut master = kinevo()
        .args(["master", "--listen", "127.0.0.1:0", "--experiment"])
        .arg(&file)
        .arg("--run-dir")
        .arg(&run_dir)
        .arg("--tls-cert")
        .arg(dir.path().join("cert.pem"))
        .arg("--tls-key")
        .arg(dir.path().join("key.pem"))
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let addr = wait_for_file(&run_dir.join("master.addr"));
    let ca_file = dir.path().join("ca.pem").display().to_string();
    let other_ca_file = dir.path().join("other-ca.pem").display().to_string();
    let cases: [(Vec<String>, &str); 3] = [
        (
            vec!["--master".into(), format!("http://{addr}")],
            "use an https:// address and --tls-ca",
        ),
        (
            vec![
                "--master".into(),
                format!("https://{addr}"),
                "--tls-ca".into(),
                ca_file,
                "--tls-domain".into(),
                "wrong.example".into(),
            ],
            "pass --tls-domain with a name it is issued for",
        ),
        (
            vec![
                "--master".into(),
                format!("https://{addr}"),
                "--tls-ca".into(),
                other_ca_file,
            ],
            "not signed by the --tls-ca given",
        ),
    ];
    for (args, fix) in cases {
        let out = kinevo()
            .env("RUST_LOG", "error")
            .args(["worker", "--threads", "1", "--give-up-after", "2"])
            .args(&args)
            .output()
            .unwrap();
        assert_one_clear_line(&out, fix);
    }
    Command::new("kill")
        .args(["-TERM", &master.id().to_string()])
        .status()
        .unwrap();
    assert!(master.wait().unwrap().success());
}
