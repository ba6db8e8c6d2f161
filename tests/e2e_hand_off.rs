//! End to end, lost and stalled workers under the default 120 s lease: the job of a worker
//! killed with SIGKILL is handed to another within seconds, one stopped with SIGSTOP is hedged,
//! and the history is that of an undisturbed run.
//!
//! Real `kinevo master` and `kinevo worker` processes on loopback, the master's log read at
//! info level, with jobs long enough (about a second) to act on a worker mid-job.

#![allow(clippy::unwrap_used)] // a test or an example: a panic is its failure report

mod support;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use support::{Processes, kinevo, master_addr, start_master, start_worker, wait_exit};

/// Jobs long enough (2 trials of 320 steps, about a second) that a worker told apart by its
/// log line "leased job(s)" is still simulating when the test acts on it.
const SLOW_JOBS: &str = "name = \"e2e-slow\"\nseed = 11\n[task]\nkind = \"grasp\"\n\
                         [evolution]\nmode = \"pure\"\nparents = 2\ngenerations = 3\n\
                         [evolution.trials]\ninitial = 2\nthresholds = []\n\
                         [fitness]\nformula = \"0.1*dist + 0.2*touch + 0.5*grasp + 0.2*grasp_succ\"\n";

/// A master with the default lease (120 s), logging at info into `log`.
fn start_logged_master(experiment: &Path, run_dir: &Path, log: &Path) -> Child {
    kinevo()
        .env("RUST_LOG", "info")
        .args(["master", "--listen", "127.0.0.1:0", "--linger-secs", "2"])
        .arg("--run-dir")
        .arg(run_dir)
        .arg("--experiment")
        .arg(experiment)
        .stderr(std::fs::File::create(log).unwrap())
        .spawn()
        .unwrap()
}

/// A logged master of [`SLOW_JOBS`] in `dir`: its run directory, its log, the process and
/// its address.
fn start_slow_run(dir: &Path) -> (PathBuf, PathBuf, Child, String) {
    let file = dir.join("slow.toml");
    std::fs::write(&file, SLOW_JOBS).unwrap();
    let run_dir = dir.join("run");
    let log = dir.join("master.log");
    let master = start_logged_master(&file, &run_dir, &log);
    let addr = master_addr(&run_dir);
    (run_dir, log, master, addr)
}

/// A one-thread worker named `id` whose debug lines ("leased job(s) …") come through a channel.
fn start_watched_worker(addr: &str, id: &str) -> (Child, std::sync::mpsc::Receiver<String>) {
    let mut child = kinevo()
        .env("RUST_LOG", "warn,kinevo_worker=debug")
        .args([
            "worker",
            "--threads",
            "1",
            "--give-up-after",
            "60",
            "--id",
            id,
        ])
        .args(["--master", &format!("http://{addr}")])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stderr = child.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in std::io::BufRead::lines(std::io::BufReader::new(stderr)) {
            let Ok(line) = line else { return };
            if tx.send(line).is_err() {
                return;
            }
        }
    });
    (child, rx)
}

/// Waits for the worker to say it leased a job: it is mid-job (jobs of [`SLOW_JOBS`] take
/// about a second).
fn wait_mid_job(lines: &std::sync::mpsc::Receiver<String>) {
    loop {
        let line = lines
            .recv_timeout(Duration::from_secs(30))
            .expect("the worker leases jobs");
        if line.contains("leased job(s)") {
            return;
        }
    }
}

/// Seconds since midnight (UTC) now, and of a log line's RFC 3339 timestamp.
fn seconds_of_day_now() -> f64 {
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap();
    now.as_secs_f64() % 86_400.0
}

fn seconds_of_day(line: &str) -> f64 {
    // "2026-12-16T16:40:01.123456Z  INFO …"
    let time = &line[line.find('T').expect("a timestamp") + 1..];
    let hms: Vec<f64> = time[..time.find('Z').unwrap()]
        .split(':')
        .map(|p| p.parse().unwrap())
        .collect();
    hms[0] * 3600.0 + hms[1] * 60.0 + hms[2]
}

fn signal(child: &Child, sig: &str) {
    let sent = Command::new("kill")
        .args([sig, &child.id().to_string()])
        .status()
        .unwrap();
    assert!(sent.success());
}

/// The history of [`SLOW_JOBS`] run by one worker, undisturbed.
fn slow_reference() -> &'static [u8] {
    static REFERENCE: std::sync::OnceLock<Vec<u8>> = std::sync::OnceLock::new();
    REFERENCE.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("slow.toml");
        std::fs::write(&file, SLOW_JOBS).unwrap();
        let run_dir = dir.path().join("run");
        let mut master = start_master(Some(&file), &run_dir, "127.0.0.1:0", false);
        let addr = master_addr(&run_dir);
        let _worker = Processes(vec![start_worker(&addr)]);
        assert!(wait_exit(&mut master, Duration::from_secs(120)).success());
        std::fs::read(run_dir.join("history.jsonl")).unwrap()
    })
}

/// Waits for the master to exit; on a timeout, fails with its log.
fn wait_logged_exit(master: &mut Child, log: &Path) {
    let deadline = Instant::now() + Duration::from_secs(100);
    while Instant::now() < deadline {
        if let Some(status) = master.try_wait().unwrap() {
            assert!(status.success());
            return;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = master.kill();
    panic!(
        "the run did not end within 100 s:\n{}",
        std::fs::read_to_string(log).unwrap_or_default()
    );
}

#[test]
fn a_worker_killed_with_sigkill_has_its_job_handed_to_the_other_within_5_s() {
    let dir = tempfile::tempdir().unwrap();
    let (run_dir, log, mut master, addr) = start_slow_run(dir.path());
    let (mut victim, lines) = start_watched_worker(&addr, "victim");
    let (survivor, _survivor_lines) = start_watched_worker(&addr, "survivor");
    let _survivor = Processes(vec![survivor]);
    wait_mid_job(&lines);
    victim.kill().unwrap(); // SIGKILL: no goodbye, no report; its lease would last 120 s
    let killed_at = seconds_of_day_now();
    victim.wait().unwrap();
    wait_logged_exit(&mut master, &log);

    let log = std::fs::read_to_string(&log).unwrap();
    let lost = log
        .lines()
        .find(|l| l.contains("worker victim lost"))
        .unwrap_or_else(|| panic!("the master did not notice the kill:\n{log}"));
    let ids: Vec<&str> = lost[lost.find('[').unwrap() + 1..lost.find(']').unwrap()]
        .split(", ")
        .filter(|s| !s.is_empty())
        .collect();
    assert!(!ids.is_empty(), "the victim was mid-job: {lost}");
    let handed = log
        .lines()
        .find(|l| {
            ids.iter().any(|id| {
                l.contains(&format!("job {id} (")) && l.contains("handed out again, to survivor")
            })
        })
        .unwrap_or_else(|| panic!("the victim's job was not handed to the survivor:\n{log}"));
    let after = (seconds_of_day(handed) - killed_at).rem_euclid(86_400.0);
    assert!(
        after < 5.0,
        "handed out {after:.2} s after the kill: {handed}"
    );
    assert!(
        std::fs::read(run_dir.join("history.jsonl")).unwrap() == slow_reference(),
        "after kill -9 of a worker, found by its session: the history differs from an undisturbed run"
    );
}

#[test]
fn a_worker_stopped_with_sigstop_is_hedged_and_the_history_is_the_same() {
    let dir = tempfile::tempdir().unwrap();
    let (run_dir, log, mut master, addr) = start_slow_run(dir.path());
    let (slow, lines) = start_watched_worker(&addr, "slow");
    let (fast, _fast_lines) = start_watched_worker(&addr, "fast");
    let mut workers = Processes(vec![slow, fast]);
    wait_mid_job(&lines);
    signal(&workers.0[0], "-STOP");
    // Its job's lease lasts 120 s: only a hedged copy lets the run end well before.
    wait_logged_exit(&mut master, &log);
    signal(&workers.0[0], "-CONT");
    let log = std::fs::read_to_string(&log).unwrap();
    assert!(
        log.lines()
            .any(|l| l.contains("hedged") && l.contains("second copy goes to fast")),
        "no job was hedged:\n{log}"
    );
    assert!(
        !log.contains("differs bit for bit"),
        "a hedged copy disagreed:\n{log}"
    );
    assert!(
        std::fs::read(run_dir.join("history.jsonl")).unwrap() == slow_reference(),
        "with a worker stopped by SIGSTOP: the history differs from an undisturbed run"
    );
    for c in &mut workers.0 {
        let _ = c.kill();
    }
}
