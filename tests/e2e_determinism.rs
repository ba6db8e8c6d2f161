//! End to end, determinism: a run's history is the same with one worker or two, for a
//! feed-forward and a recurrent network, and two processes simulating the same job agree to the
//! last bit.
//!
//! Real `kinevo master` and `kinevo worker` processes on loopback, running a small experiment
//! (short trials, few generations) so the suite fits in minutes on 2 cores.

#![allow(clippy::unwrap_used)] // a test or an example: a panic is its failure report

mod support;

use support::{SMALL, assert_same_history, full_run, full_run_of, kinevo, reference};

#[test]
fn two_workers_give_the_same_history_as_one() {
    assert_eq!(reference().iter().filter(|&&b| b == b'\n').count(), 6);
    let (_dir, history) = full_run(2);
    assert_same_history(&history, "2 workers");
}

/// Recurrent phase units travel to the workers with the experiment, and a network that feeds
/// its own outputs back is as deterministic as a feed-forward one: one worker or two, the same
/// history, and not the feed-forward run's.
#[test]
fn a_recurrent_network_gives_the_same_history_with_one_worker_or_two() {
    let recurrent = format!("{SMALL}[network]\nphase_units = 2\n");
    let (_, one) = full_run_of(&recurrent, 1);
    let (_, two) = full_run_of(&recurrent, 2);
    assert!(one == two, "1 and 2 workers gave different histories");
    assert!(one != reference(), "the phase units change the network");
}

/// A cluster's workers share one binary, and then the machine that simulates a job does not
/// matter: two separate processes replaying the same job write the same components and the same
/// per-step trajectory, to the last bit, and both equal what the worker process reported.
#[test]
fn two_processes_simulating_the_same_job_agree_bit_for_bit() {
    let (dir, _) = full_run(1);
    let run_dir = dir.path().join("run");
    let replay = |out: &str| {
        let out_dir = dir.path().join(out);
        let o = kinevo()
            .args([
                "replay",
                "--generation",
                "1",
                "--individual",
                "0",
                "--trial",
                "1",
                "--run-dir",
            ])
            .arg(&run_dir)
            .arg("--out-dir")
            .arg(&out_dir)
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
        assert!(
            o.status.success(),
            "{stdout}{}",
            String::from_utf8_lossy(&o.stderr)
        );
        let csv = std::fs::read(out_dir.join("g1-c0-t1.csv")).unwrap();
        (stdout, csv)
    };
    let (first, first_csv) = replay("first");
    let (second, second_csv) = replay("second");
    assert!(
        first.contains("bit for bit"),
        "the replay equals the worker's report: {first}"
    );
    let components = |s: &str| {
        s.lines()
            .filter(|l| l.starts_with("trial "))
            .map(str::to_owned)
            .collect::<Vec<_>>()
    };
    assert_eq!(components(&first), components(&second));
    assert!(first_csv == second_csv, "the two trajectories differ");
}
