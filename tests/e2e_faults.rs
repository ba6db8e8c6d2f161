//! End to end, faults: workers and masters killed with SIGKILL or stopped with SIGTERM mid-run
//! change nothing in the history (a killed master resumes, its workers come back by
//! themselves), and a worker with no master says so once and keeps trying.
//!
//! Real `kinevo master` and `kinevo worker` processes on loopback, running a small experiment
//! (short trials, few generations) so the suite fits in minutes on 2 cores.

#![allow(clippy::unwrap_used)] // a test or an example: a panic is its failure report

mod support;

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use support::{
    Processes, assert_same_history, generations_done, kinevo, master_addr, start_master,
    start_worker, wait_exit, wait_until, write_experiment,
};

#[test]
fn a_worker_killed_mid_generation_changes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let file = write_experiment(dir.path());
    let run_dir = dir.path().join("run");
    let mut master = start_master(Some(&file), &run_dir, "127.0.0.1:0", false);
    let addr = master_addr(&run_dir);
    let mut victim = start_worker(&addr);
    let _survivor = Processes(vec![start_worker(&addr)]);
    wait_until(Duration::from_secs(60), || {
        (generations_done(&run_dir) >= 1).then_some(())
    });
    victim.kill().unwrap(); // SIGKILL: its job in hand comes back when the lease expires
    victim.wait().unwrap();
    assert!(wait_exit(&mut master, Duration::from_secs(120)).success());
    assert_same_history(
        &std::fs::read(run_dir.join("history.jsonl")).unwrap(),
        "after kill -9 of a worker",
    );
}

#[test]
fn a_master_killed_mid_run_resumes_and_its_workers_come_back_by_themselves() {
    let dir = tempfile::tempdir().unwrap();
    let file = write_experiment(dir.path());
    let run_dir = dir.path().join("run");
    let mut master = start_master(Some(&file), &run_dir, "127.0.0.1:0", false);
    let addr = master_addr(&run_dir);
    let _workers = Processes(vec![start_worker(&addr), start_worker(&addr)]);
    wait_until(Duration::from_secs(60), || {
        (generations_done(&run_dir) >= 2).then_some(())
    });
    master.kill().unwrap();
    master.wait().unwrap();
    let done_at_kill = generations_done(&run_dir);
    assert!(
        done_at_kill < 6,
        "the master was killed before the end ({done_at_kill} generations)"
    );

    std::fs::remove_file(run_dir.join("master.addr")).unwrap();
    let mut resumed = start_master(None, &run_dir, &addr, true);
    assert_eq!(
        master_addr(&run_dir),
        addr,
        "same address, so the workers find it"
    );
    assert!(wait_exit(&mut resumed, Duration::from_secs(120)).success());
    assert_same_history(
        &std::fs::read(run_dir.join("history.jsonl")).unwrap(),
        "after kill -9 of the master",
    );
}

/// What a finished child with piped stderr wrote there.
fn stderr_of(child: &mut Child) -> String {
    let mut log = String::new();
    std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut log).unwrap();
    log
}

fn sigterm(child: &Child) {
    let sent = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(sent.success());
}

#[test]
fn sigterm_to_the_master_checkpoints_exits_0_and_the_resumed_run_is_identical() {
    let dir = tempfile::tempdir().unwrap();
    let file = write_experiment(dir.path());
    let run_dir = dir.path().join("run");
    let mut master = kinevo()
        .env("RUST_LOG", "info")
        .args([
            "master",
            "--listen",
            "127.0.0.1:0",
            "--lease-secs",
            "1",
            "--linger-secs",
            "2",
            "--experiment",
        ])
        .arg(&file)
        .arg("--run-dir")
        .arg(&run_dir)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let addr = master_addr(&run_dir);
    let _workers = Processes(vec![start_worker(&addr)]);
    wait_until(Duration::from_secs(60), || {
        (generations_done(&run_dir) >= 2).then_some(())
    });
    sigterm(&master);
    let status = wait_exit(&mut master, Duration::from_secs(20));
    let log = stderr_of(&mut master);
    assert!(status.success(), "exit status {status:?}\n{log}");
    assert!(
        log.contains("SIGTERM") && log.contains("checkpoint at generation"),
        "{log}"
    );
    assert!(generations_done(&run_dir) < 6, "stopped before the end");

    std::fs::remove_file(run_dir.join("master.addr")).unwrap();
    let mut resumed = start_master(None, &run_dir, &addr, true);
    assert!(wait_exit(&mut resumed, Duration::from_secs(120)).success());
    assert_same_history(
        &std::fs::read(run_dir.join("history.jsonl")).unwrap(),
        "after SIGTERM to the master",
    );
}

#[test]
fn sigterm_to_a_worker_stops_it_with_exit_0_and_the_run_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    let file = write_experiment(dir.path());
    let run_dir = dir.path().join("run");
    let mut master = start_master(Some(&file), &run_dir, "127.0.0.1:0", false);
    let addr = master_addr(&run_dir);
    let mut leaving = kinevo()
        .env("RUST_LOG", "info")
        .args([
            "worker",
            "--threads",
            "1",
            "--master",
            &format!("http://{addr}"),
        ])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let _staying = Processes(vec![start_worker(&addr)]);
    wait_until(Duration::from_secs(60), || {
        (generations_done(&run_dir) >= 1).then_some(())
    });
    sigterm(&leaving);
    let status = wait_exit(&mut leaving, Duration::from_secs(10));
    let log = stderr_of(&mut leaving);
    assert!(status.success(), "exit status {status:?}\n{log}");
    assert!(log.contains("SIGTERM: stopping"), "{log}");
    assert!(wait_exit(&mut master, Duration::from_secs(120)).success());
    assert_same_history(
        &std::fs::read(run_dir.join("history.jsonl")).unwrap(),
        "after SIGTERM to a worker",
    );
}

#[test]
fn a_worker_pointed_at_nothing_says_so_once_and_keeps_trying() {
    let started = Instant::now();
    let out = kinevo()
        .env("RUST_LOG", "info")
        .args([
            "worker",
            "--master",
            "http://127.0.0.1:9",
            "--give-up-after",
            "3",
        ])
        .output()
        .unwrap();
    assert!(
        started.elapsed() >= Duration::from_secs(3),
        "it kept trying for the whole 3 s"
    );
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        stderr.matches("not reachable").count(),
        1,
        "bounded log noise: {stderr}"
    );
    assert!(stderr.contains("giving up"), "{stderr}");
}
