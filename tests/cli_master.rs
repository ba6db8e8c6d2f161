//! A master and its run directory: SIGTERM is a clean stop and `--resume` goes on, a fresh
//! start over a run is refused, a second master on a run in use is refused naming the holder,
//! and a stop whose checkpoint cannot be written still exits 0.
//!
//! The `kinevo` binary as a user meets it: real processes, real files, real ports on loopback.

#![allow(clippy::unwrap_used)] // a test or an example: a panic is its failure report

mod support;

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use support::{GOOD, assert_one_clear_line, wait_for_file};
// Every command here runs as a user runs it, backtraces on: a mistake must still read as one line.
use support::kinevo_with_backtraces as kinevo;

#[test]
fn master_serves_until_sigterm_then_refuses_a_fresh_start_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("e.toml");
    std::fs::write(&file, GOOD).unwrap();
    let run_dir = dir.path().join("run");
    let master = kinevo()
        .args(["master", "--listen", "127.0.0.1:0", "--experiment"])
        .arg(&file)
        .arg("--run-dir")
        .arg(&run_dir)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let addr = wait_for_file(&run_dir.join("master.addr"));
    assert!(addr.starts_with("127.0.0.1:"), "{addr}");
    assert!(run_dir.join("experiment.toml").exists());
    assert!(run_dir.join("checkpoints/checkpoint-000000.kvck").exists());

    let kill = Command::new("kill")
        .args(["-TERM", &master.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let out = master.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "SIGTERM is a clean stop: {}",
        String::from_utf8_lossy(&out.stderr)
    );

    // Starting again over the same run would lose it: refused, with the way out named.
    let again = kinevo()
        .args(["master", "--listen", "127.0.0.1:0", "--experiment"])
        .arg(&file)
        .arg("--run-dir")
        .arg(&run_dir)
        .output()
        .unwrap();
    assert_one_clear_line(&again, "--resume");

    // --resume without --experiment takes the run directory's own copy.
    std::fs::remove_file(run_dir.join("master.addr")).unwrap();
    let mut resumed = kinevo()
        .args(["master", "--listen", "127.0.0.1:0", "--resume", "--run-dir"])
        .arg(&run_dir)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_for_file(&run_dir.join("master.addr"));
    Command::new("kill")
        .args(["-TERM", &resumed.id().to_string()])
        .status()
        .unwrap();
    let status = resumed.wait().unwrap();
    let mut log = String::new();
    std::io::Read::read_to_string(resumed.stderr.as_mut().unwrap(), &mut log).unwrap();
    assert!(status.success(), "{log}");
    assert!(log.contains("resuming at generation 0"), "{log}");
}

/// Two masters on one run directory would both write its history: the second `--resume` is
/// refused with one line naming the first one's pid, and the first goes on untouched.
#[test]
fn a_second_master_on_a_run_directory_in_use_is_refused_naming_the_holder() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("e.toml");
    std::fs::write(&file, GOOD).unwrap();
    let run_dir = dir.path().join("run");
    let master = |resume: bool| {
        let mut c = kinevo();
        c.args(["master", "--listen", "127.0.0.1:0", "--run-dir"])
            .arg(&run_dir);
        if resume {
            c.arg("--resume");
        } else {
            c.arg("--experiment").arg(&file);
        }
        c
    };
    let first = master(false).stderr(Stdio::null()).spawn().unwrap();
    wait_for_file(&run_dir.join("master.addr"));
    Command::new("kill")
        .args(["-TERM", &first.id().to_string()])
        .status()
        .unwrap();
    assert!(first.wait_with_output().unwrap().status.success());
    std::fs::remove_file(run_dir.join("master.addr")).unwrap();

    let mut holder = master(true).stderr(Stdio::null()).spawn().unwrap();
    wait_for_file(&run_dir.join("master.addr"));
    let checkpoints = std::fs::read_dir(run_dir.join("checkpoints"))
        .unwrap()
        .count();
    let mut second = master(true)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(20);
    while second.try_wait().unwrap().is_none() {
        if Instant::now() > deadline {
            let _ = second.kill();
            panic!("a second master started on a run directory in use");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let second = second.wait_with_output().unwrap();
    assert_one_clear_line(
        &second,
        &format!("in use by another master (pid {} on ", holder.id()),
    );
    assert_eq!(
        std::fs::read_dir(run_dir.join("checkpoints"))
            .unwrap()
            .count(),
        checkpoints,
        "the second wrote nothing"
    );
    assert!(
        holder.try_wait().unwrap().is_none(),
        "the holder keeps running"
    );
    Command::new("kill")
        .args(["-TERM", &holder.id().to_string()])
        .status()
        .unwrap();
    assert!(holder.wait().unwrap().success());
}

/// SIGTERM while the disk refuses the stop's checkpoint loses nothing — the last good
/// checkpoint is kept and a resume redoes the jobs since it — so it exits 0, as the README
/// promises for a stop that loses nothing, and says so (it used to exit 1).
#[test]
fn sigterm_when_the_stop_checkpoint_cannot_be_written_exits_0_saying_what_resume_redoes() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("e.toml");
    std::fs::write(&file, GOOD).unwrap();
    let run_dir = dir.path().join("run");
    let master = kinevo()
        .args(["master", "--listen", "127.0.0.1:0", "--experiment"])
        .arg(&file)
        .arg("--run-dir")
        .arg(&run_dir)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_for_file(&run_dir.join("master.addr"));
    // The checkpoint folder becomes a plain file: every checkpoint write fails.
    let kept = dir.path().join("checkpoints.kept");
    std::fs::rename(run_dir.join("checkpoints"), &kept).unwrap();
    std::fs::write(run_dir.join("checkpoints"), b"").unwrap();
    Command::new("kill")
        .args(["-TERM", &master.id().to_string()])
        .status()
        .unwrap();
    let out = master.wait_with_output().unwrap();
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{log}");
    assert!(
        log.contains("cannot write a checkpoint on stop") && log.contains("last good checkpoint"),
        "{log}"
    );
}
