//! Bad input refused before anything starts: a spoilt or missing experiment file, a formula or
//! a task that cannot run, neither an experiment nor `--resume`, zero threads, workers or jobs,
//! a worker address that is not a URL, a port in use: one clear line, and nothing written.
//!
//! The `kinevo` binary as a user meets it: real processes, real files, real ports on loopback.

#![allow(clippy::unwrap_used)] // a test or an example: a panic is its failure report

mod support;

use std::path::Path;
use std::process::Output;

use support::{GOOD, assert_one_clear_line};
// Every command here runs as a user runs it, backtraces on: a mistake must still read as one line.
use support::kinevo_with_backtraces as kinevo;

fn master_with(experiment: &str) -> (Output, tempfile::TempDir) {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("e.toml");
    std::fs::write(&file, experiment).unwrap();
    let out = kinevo()
        .args(["master", "--listen", "127.0.0.1:0", "--experiment"])
        .arg(&file)
        .arg("--run-dir")
        .arg(dir.path().join("run"))
        .output()
        .unwrap();
    (out, dir)
}

#[test]
fn a_bad_experiment_file_stops_the_master_with_one_clear_line() {
    let unknown_field = GOOD.replace("parents = 2", "parents = 2\npopulation = 40");
    let (out, dir) = master_with(&unknown_field);
    assert_one_clear_line(&out, "population");
    assert!(
        !dir.path().join("run/checkpoints").exists(),
        "nothing written for a bad file"
    );

    let bad_formula = GOOD.replace("0.5*grasp", "0.5*grsap");
    assert_one_clear_line(&master_with(&bad_formula).0, "grsap");

    let negative = GOOD.replace("[fitness]", "[evolution.trials]\ninitial = -4\n[fitness]");
    assert_one_clear_line(&master_with(&negative).0, "initial = -4");

    let zero = GOOD.replace("[fitness]", "[evolution.trials]\ninitial = 0\n[fitness]");
    assert_one_clear_line(&master_with(&zero).0, "evolution.trials.initial");
}

/// Neither a new run nor a resume: one line that names both ways, and a started run directory
/// is left as it is (it used to be resumed silently).
#[test]
fn a_master_given_no_experiment_and_no_resume_says_what_to_give() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("e.toml");
    std::fs::write(&file, GOOD).unwrap();
    let started = kinevo()
        .args(["run", "--workers", "1", "--experiment"])
        .arg(&file)
        .arg("--run-dir")
        .arg(dir.path().join("run"))
        .output()
        .unwrap();
    assert!(started.status.success(), "{started:?}");
    let history = std::fs::read(dir.path().join("run/history.jsonl")).unwrap();
    for run_dir in [dir.path().join("empty"), dir.path().join("run")] {
        let out = kinevo()
            .args(["master", "--listen", "127.0.0.1:0", "--run-dir"])
            .arg(&run_dir)
            .output()
            .unwrap();
        assert_one_clear_line(
            &out,
            "give --experiment NAME|FILE for a new run, or --resume",
        );
    }
    assert_eq!(
        std::fs::read(dir.path().join("run/history.jsonl")).unwrap(),
        history
    );
}

/// A formula that is infinite or NaN where its components are 0 or 1 would put a non-finite
/// fitness in the history, which JSON cannot hold: refused before anything is written.
#[test]
fn a_formula_that_is_not_a_finite_number_is_refused_at_start() {
    for (formula, at) in [
        ("dist/(touch-touch)", "dist = 0, touch = 0"),
        ("1/0", "any components"),
        ("1e308*1e308*dist", "dist = 0"),
    ] {
        let (out, dir) = master_with(&GOOD.replace("0.5*dist + 0.5*grasp", formula));
        assert_one_clear_line(&out, at);
        assert!(
            !dir.path().join("run/history.jsonl").exists(),
            "{formula}: nothing written"
        );
    }
}

/// Task lengths are checked with the task's defaults filled in (its table window), so what the
/// master accepts every worker accepts too.
#[test]
fn a_task_too_short_for_its_table_window_is_refused_at_start() {
    let short_grasp = GOOD.replace("kind = \"grasp\"", "kind = \"grasp\"\nsteps = 5");
    assert_one_clear_line(&master_with(&short_grasp).0, "task.steps");
    let short_move = GOOD.replace("kind = \"grasp\"", "kind = \"move\"\nsteps = 100");
    assert_one_clear_line(&master_with(&short_move).0, "task.steps");
}

/// One clear line naming `flag`, and `run_dir` never made: the start stopped before the teaching.
fn assert_stopped_before_teaching(out: &Output, flag: &str, run_dir: &Path, what: &str) {
    assert_one_clear_line(out, flag);
    assert!(
        !run_dir.exists(),
        "{what}: the run directory was made, so the teaching began"
    );
}

/// A metrics port already in use stops the start before the teaching (which takes minutes for
/// a DAgger preset): one clear line, and the run directory not even made.
#[test]
fn a_metrics_port_in_use_stops_the_start_before_any_teaching() {
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = taken.local_addr().unwrap().to_string();
    let dir = tempfile::tempdir().unwrap();
    for command in [
        &["master", "--listen", "127.0.0.1:0"][..],
        &["run", "--workers", "1"][..],
    ] {
        let run_dir = dir.path().join(command[0]);
        let out = kinevo()
            .args(command)
            .args([
                "--metrics",
                &addr,
                "--experiment",
                "reach-taught",
                "--run-dir",
            ])
            .arg(&run_dir)
            .output()
            .unwrap();
        assert_stopped_before_teaching(
            &out,
            "--metrics",
            &run_dir,
            &format!("kinevo {}", command[0]),
        );
    }
}

/// So does a `--listen` port in use, or one the metrics took: `kinevo master` used to find out
/// only when the run was open, after the teaching.
#[test]
fn a_listen_port_in_use_stops_the_master_before_any_teaching() {
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let taken = taken.local_addr().unwrap().to_string();
    let free = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let metrics = free.local_addr().unwrap().to_string();
    drop(free);
    let dir = tempfile::tempdir().unwrap();
    for (name, extra) in [
        ("in-use", vec![]),
        ("same-as-metrics", vec!["--metrics", metrics.as_str()]),
    ] {
        let listen = if extra.is_empty() { &taken } else { &metrics };
        let run_dir = dir.path().join(name);
        let out = kinevo()
            .args(["master", "--listen", listen])
            .args(&extra)
            .args(["--experiment", "reach-taught", "--run-dir"])
            .arg(&run_dir)
            .output()
            .unwrap();
        assert_stopped_before_teaching(&out, "--listen", &run_dir, name);
    }
}

#[test]
fn a_missing_experiment_file_is_named() {
    let out = kinevo()
        .args([
            "master",
            "--experiment",
            "/nonexistent/e.toml",
            "--run-dir",
            "/tmp/kinevo-none",
        ])
        .output()
        .unwrap();
    assert_one_clear_line(&out, "/nonexistent/e.toml");
}

#[test]
fn zero_threads_workers_or_jobs_a_lease_are_refused_before_anything_starts() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("run");
    let at = run_dir.to_str().unwrap();
    for args in [
        vec!["run", "--run-dir", at, "--workers", "0"],
        vec![
            "sweep",
            "-e",
            "grasp-pure",
            "--seeds",
            "1",
            "--run-dir",
            at,
            "--workers",
            "0",
        ],
        vec!["worker", "--master", "http://127.0.0.1:1", "--threads", "0"],
        vec!["worker", "--master", "http://127.0.0.1:1", "--batch", "0"],
        vec!["evaluate", "--run-dir", at, "--threads", "0"],
    ] {
        let out = kinevo().args(&args).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {stderr}");
        let first = stderr.lines().next().unwrap_or_default();
        assert!(
            first.starts_with("error: invalid value '0'") && first.contains("at least 1"),
            "{args:?}: {stderr}"
        );
        assert!(!run_dir.exists(), "{args:?} made a run directory");
    }
}

#[test]
fn a_worker_given_an_address_that_is_not_a_url_stops_with_one_line() {
    for master in ["notaurl", "head-node:50051"] {
        let out = kinevo()
            .args(["worker", "--master", master, "--give-up-after", "5"])
            .output()
            .unwrap();
        assert_one_clear_line(&out, "invalid master address");
    }
}
