//! A master under `ulimit -n 64`: idle connections beyond the descriptor limit, to the gRPC port
//! or to the metrics port, neither make it spin nor stop it serving workers and monitors.
//!
//! The `kinevo` binary as a user meets it: real processes, real files, real ports on loopback.

#![allow(clippy::unwrap_used)] // a test or an example: a panic is its failure report

mod support;

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use support::{GOOD, wait_for_file};
// Every command here runs as a user runs it, backtraces on: a mistake must still read as one line.
use support::kinevo_with_backtraces as kinevo;

/// CPU seconds a process has used (Linux: /proc/PID/stat, in clock ticks of 1/100 s).
fn cpu_seconds(pid: u32) -> f64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap();
    let fields: Vec<&str> = stat
        .rsplit_once(") ")
        .unwrap()
        .1
        .split_whitespace()
        .collect();
    (fields[11].parse::<f64>().unwrap() + fields[12].parse::<f64>().unwrap()) / 100.0
}

/// `kinevo master` under `ulimit -n 64`, closing silent connections after 1 s, with `extra`
/// flags.
fn master_under_64_descriptors(file: &Path, run_dir: &Path, extra: &str) -> std::process::Child {
    let command = format!(
        "ulimit -n 64 && exec {} master --listen 127.0.0.1:0 {extra} --handshake-timeout-secs 1 \
         --experiment {} --run-dir {}",
        env!("CARGO_BIN_EXE_kinevo"),
        file.display(),
        run_dir.display()
    );
    Command::new("sh")
        .args(["-c", &command])
        .stdin(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

/// Idle TCP connections cannot exhaust a master: with `ulimit -n 64` and 100 connections that
/// never speak, it neither spins (it used to burn a full core on EMFILE) nor stops answering,
/// because silent connections are closed and accept errors back off.
#[test]
fn idle_connections_beyond_the_descriptor_limit_neither_spin_nor_block_the_master() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("e.toml");
    std::fs::write(&file, GOOD).unwrap();
    let run_dir = dir.path().join("run");
    let mut master = master_under_64_descriptors(&file, &run_dir, "");
    let addr = wait_for_file(&run_dir.join("master.addr"));
    let idle: Vec<std::net::TcpStream> = (0..100)
        .filter_map(|_| std::net::TcpStream::connect(&addr).ok())
        .collect();
    assert!(
        idle.len() >= 64,
        "the backlog takes the connections: {}",
        idle.len()
    );

    let before = cpu_seconds(master.id());
    std::thread::sleep(Duration::from_secs(2));
    let used = cpu_seconds(master.id()) - before;
    assert!(
        used < 0.5,
        "the master used {used:.2} s of CPU in 2 s with idle connections"
    );

    let stats = kinevo()
        .args(["stats", "--master", &format!("http://{addr}")])
        .output()
        .unwrap();
    assert!(
        stats.status.success(),
        "{}",
        String::from_utf8_lossy(&stats.stderr)
    );
    drop(idle);
    Command::new("kill")
        .args(["-TERM", &master.id().to_string()])
        .status()
        .unwrap();
    assert!(master.wait().unwrap().success());
}

/// The metrics port holds the gRPC port's limits, from a share of the same descriptors: 100
/// idle connections to it under `ulimit -n 64` used to take every descriptor (gRPC clients then
/// timed out and the master spun); now they wait or are closed, the master stays idle, workers
/// and monitors are still served, and a scrape is answered once they are gone.
#[test]
fn idle_connections_to_the_metrics_port_leave_the_grpc_port_served() {
    use std::io::{Read, Write};
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("e.toml");
    std::fs::write(&file, GOOD).unwrap();
    let run_dir = dir.path().join("run");
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let mut master =
        master_under_64_descriptors(&file, &run_dir, &format!("--metrics 127.0.0.1:{port}"));
    let addr = wait_for_file(&run_dir.join("master.addr"));
    let idle: Vec<std::net::TcpStream> = (0..100)
        .filter_map(|_| std::net::TcpStream::connect(("127.0.0.1", port)).ok())
        .collect();
    assert!(idle.len() >= 64, "{} connections", idle.len());

    let before = cpu_seconds(master.id());
    std::thread::sleep(Duration::from_secs(2));
    let used = cpu_seconds(master.id()) - before;
    assert!(used < 0.5, "the master used {used:.2} s of CPU in 2 s");
    let stats = kinevo()
        .args(["stats", "--master", &format!("http://{addr}")])
        .output()
        .unwrap();
    assert!(
        stats.status.success(),
        "{}",
        String::from_utf8_lossy(&stats.stderr)
    );

    drop(idle);
    let deadline = Instant::now() + Duration::from_secs(30);
    let reply = loop {
        let mut reply = String::new();
        if let Ok(mut s) = std::net::TcpStream::connect(("127.0.0.1", port)) {
            let _ = write!(s, "GET /metrics HTTP/1.1\r\nHost: localhost\r\n\r\n");
            let _ = s.read_to_string(&mut reply);
        }
        if reply.contains("kinevo_generation") || Instant::now() >= deadline {
            break reply;
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    Command::new("kill")
        .args(["-TERM", &master.id().to_string()])
        .status()
        .unwrap();
    assert!(master.wait().unwrap().success());
    assert!(reply.starts_with("HTTP/1.1 200 OK"), "{reply}");
}
