//! Stop and resume: a run stopped after k generations and resumed to N is byte-identical to an
//! uninterrupted N-generation run; damaged checkpoints are reported, skipped and survived.

#![allow(clippy::unwrap_used)] // a test or an example: a panic is its failure report

mod support;

use std::fs;
use std::path::Path;
use std::time::Duration;

use kinevo_master::run_dir::{BUILDS_FILE, UNKNOWN_BUILD};
use kinevo_master::{Run, RunningMaster};
use support::*;

const PARENTS: usize = 3;
const GENERATIONS: u32 = 8;
const LEASE: Duration = Duration::from_secs(30);

/// Runs to the end with `workers` stand-in workers.
async fn run_to_end(master: RunningMaster, workers: usize) {
    let handles: Vec<_> = (0..workers)
        .map(|i| tokio::spawn(stand_in_worker(master.url(), format!("w{i}"))))
        .collect();
    master.handle.finished().await;
    for h in handles {
        h.await.unwrap();
    }
    master.stop().await.unwrap();
}

/// Runs until `k` generations are finished, then stops the master (workers lose it mid-job).
async fn run_until(master: RunningMaster, k: u32) {
    let mut finished = master.handle.subscribe();
    let worker = tokio::spawn(stand_in_worker(master.url(), "w".into()));
    loop {
        let s = finished.recv().await.unwrap();
        if s.record.generation + 1 == k {
            break;
        }
    }
    master.stop().await.unwrap();
    worker.abort();
}

async fn resume(dir: &Path) -> (RunningMaster, kinevo_master::run::ResumeReport) {
    let (run, report) =
        Run::resume(experiment(PARENTS, GENERATIONS), None, dir, options(LEASE)).unwrap();
    (
        RunningMaster::start(run, "127.0.0.1:0".parse().unwrap())
            .await
            .unwrap(),
        report,
    )
}

/// Byte equality, reported by the first differing line rather than by dumping both files.
fn assert_same(actual: &[u8], expected: &[u8], what: &str) {
    if actual == expected {
        return;
    }
    let (a, e) = (
        String::from_utf8_lossy(actual),
        String::from_utf8_lossy(expected),
    );
    let line = a.lines().zip(e.lines()).position(|(x, y)| x != y);
    panic!(
        "{what} differs: {} vs {} bytes, {} vs {} lines, first differing line {:?}",
        actual.len(),
        expected.len(),
        a.lines().count(),
        e.lines().count(),
        line
    );
}

fn newest_checkpoint(dir: &Path) -> Vec<u8> {
    let mut files: Vec<_> = fs::read_dir(dir.join("checkpoints"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "kvck"))
        .collect();
    files.sort();
    fs::read(files.last().unwrap()).unwrap()
}

async fn uninterrupted() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    run_to_end(
        start(experiment(PARENTS, GENERATIONS), dir.path(), LEASE).await,
        1,
    )
    .await;
    dir
}

#[tokio::test]
async fn stop_and_resume_is_byte_identical_to_an_uninterrupted_run() {
    let reference = uninterrupted().await;
    let history = fs::read(reference.path().join("history.jsonl")).unwrap();
    assert_eq!(
        history.iter().filter(|&&b| b == b'\n').count(),
        GENERATIONS as usize
    );

    let dir = tempfile::tempdir().unwrap();
    run_until(
        start(experiment(PARENTS, GENERATIONS), dir.path(), LEASE).await,
        3,
    )
    .await;
    let (master, report) = resume(dir.path()).await;
    assert_eq!(report.generation, 3);
    assert!(report.skipped.is_empty());
    run_to_end(master, 2).await;

    assert_same(
        &fs::read(dir.path().join("history.jsonl")).unwrap(),
        &history,
        "history",
    );
    assert_same(
        &newest_checkpoint(dir.path()),
        &newest_checkpoint(reference.path()),
        "final population",
    );
}

#[tokio::test]
async fn a_checkpoint_taken_mid_generation_keeps_the_reported_jobs_and_resumes_identically() {
    use kinevo_proto::v1 as pb;
    let reference = uninterrupted().await;
    let dir = tempfile::tempdir().unwrap();
    run_until(
        start(experiment(PARENTS, GENERATIONS), dir.path(), LEASE).await,
        2,
    )
    .await;
    let (master, _) = resume(dir.path()).await;

    // Two jobs of generation 2 reported, a third leased and never reported: then the stop.
    let mut c = client(&master).await;
    let hash = hash(&mut c).await;
    let leaser = c.clone();
    let lease = || {
        let mut c = leaser.clone();
        let hash = hash.clone();
        async move {
            let reply = c
                .lease(pb::LeaseRequest {
                    worker: identity("w"),
                    experiment_hash: hash,
                    max_jobs: 1,
                })
                .await
                .unwrap()
                .into_inner();
            match reply.outcome {
                Some(pb::lease_response::Outcome::Job(job)) => job,
                other => panic!("expected a job, got {other:?}"),
            }
        }
    };
    for _ in 0..2 {
        let job = lease().await;
        c.report(report_for("w", &hash, &job)).await.unwrap();
    }
    let _in_flight = lease().await;
    let written = master.handle.lock().checkpoint_now().unwrap();
    assert_eq!((written.jobs_done, written.jobs), (2, 2 * PARENTS));
    assert!(
        written.path.ends_with("checkpoint-000002.kvck"),
        "{}",
        written.path.display()
    );
    master.stop().await.unwrap();

    let (master, report) = resume(dir.path()).await;
    assert_eq!((report.generation, report.jobs_done), (2, 2));
    let status = master.handle.lock().status(std::time::Instant::now());
    let jobs = status.jobs;
    assert_eq!(
        (jobs.done, jobs.leased, jobs.waiting),
        (2, 0, 2 * PARENTS - 2),
        "the reported jobs are done, the one in flight waits"
    );
    run_to_end(master, 1).await;
    assert_same(
        &fs::read(dir.path().join("history.jsonl")).unwrap(),
        &fs::read(reference.path().join("history.jsonl")).unwrap(),
        "history",
    );
}

#[tokio::test]
async fn the_worker_count_does_not_change_the_results() {
    let reference = uninterrupted().await;
    let dir = tempfile::tempdir().unwrap();
    run_to_end(
        start(experiment(PARENTS, GENERATIONS), dir.path(), LEASE).await,
        4,
    )
    .await;
    assert_same(
        &fs::read(dir.path().join("history.jsonl")).unwrap(),
        &fs::read(reference.path().join("history.jsonl")).unwrap(),
        "history",
    );
}

#[tokio::test]
async fn a_truncated_or_bit_flipped_checkpoint_is_skipped_for_the_previous_one() {
    let reference = uninterrupted().await;
    let history = fs::read(reference.path().join("history.jsonl")).unwrap();

    for damage in ["truncate", "flip"] {
        let dir = tempfile::tempdir().unwrap();
        run_until(
            start(experiment(PARENTS, GENERATIONS), dir.path(), LEASE).await,
            4,
        )
        .await;
        let newest = dir.path().join("checkpoints/checkpoint-000004.kvck");
        let mut bytes = fs::read(&newest).unwrap();
        match damage {
            "truncate" => bytes.truncate(bytes.len() - 10),
            _ => {
                let mid = bytes.len() / 2;
                bytes[mid] ^= 0x01;
            }
        }
        fs::write(&newest, bytes).unwrap();

        let (master, report) = resume(dir.path()).await;
        assert_eq!(
            report.generation, 3,
            "{damage}: falls back to the previous checkpoint"
        );
        assert_eq!(report.skipped.len(), 1, "{damage}");
        assert!(
            report.skipped[0].contains("checkpoint-000004"),
            "{damage}: {:?}",
            report.skipped
        );
        run_to_end(master, 1).await;
        assert_same(
            &fs::read(dir.path().join("history.jsonl")).unwrap(),
            &history,
            damage,
        );
    }
}

/// `stop` returns only once the run is let go: a resume straight after it never finds the run
/// directory still locked by the master that just stopped (its connection and session tasks
/// used to hold the run a moment longer than the server they belonged to).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stopped_master_leaves_its_run_directory_unlocked_for_an_immediate_resume() {
    for attempt in 0..50 {
        let dir = tempfile::tempdir().unwrap();
        let master = start(experiment(PARENTS, GENERATIONS), dir.path(), LEASE).await;
        let mut finished = master.handle.subscribe();
        let workers: Vec<_> = (0..2)
            .map(|i| tokio::spawn(stand_in_worker(master.url(), format!("w{i}"))))
            .collect();
        finished.recv().await.unwrap();
        // Workers lost mid-call, as in a crash: their connections close while the master stops.
        for w in &workers {
            w.abort();
        }
        master.stop().await.unwrap();
        let resumed = Run::resume(
            experiment(PARENTS, GENERATIONS),
            None,
            dir.path(),
            options(LEASE),
        );
        assert!(
            resumed.is_ok(),
            "attempt {attempt}: {}",
            resumed.err().map(|e| e.to_string()).unwrap_or_default()
        );
    }
}

#[test]
fn a_second_start_in_the_same_directory_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    Run::create(
        experiment(PARENTS, GENERATIONS),
        None,
        dir.path(),
        options(LEASE),
    )
    .unwrap();
    let err = Run::create(
        experiment(PARENTS, GENERATIONS),
        None,
        dir.path(),
        options(LEASE),
    )
    .unwrap_err();
    assert!(err.to_string().contains("--resume"), "{err}");
}

#[test]
fn resume_with_another_experiment_is_refused_naming_both_hashes() {
    let dir = tempfile::tempdir().unwrap();
    Run::create(
        experiment(PARENTS, GENERATIONS),
        None,
        dir.path(),
        options(LEASE),
    )
    .unwrap();
    let err = Run::resume(
        experiment(PARENTS, GENERATIONS + 1),
        None,
        dir.path(),
        options(LEASE),
    )
    .unwrap_err();
    let a = experiment(PARENTS, GENERATIONS).content_hash(&[]);
    let b = experiment(PARENTS, GENERATIONS + 1).content_hash(&[]);
    let msg = err.to_string();
    assert!(msg.contains(&a) && msg.contains(&b), "{msg}");
}

/// A run is resumed by the build that ran it last: another build is refused in one line naming
/// both, before any file changes, unless the user allows it; then it is recorded, and the next
/// resume by it needs nothing more. A run directory that recorded no build takes the resuming one.
#[test]
fn a_run_is_resumed_only_by_the_build_that_ran_it_last() {
    let dir = tempfile::tempdir().unwrap();
    let by = |build: &str, allow: bool| kinevo_master::RunOptions {
        build: Some(build.to_owned()),
        allow_mixed_builds: allow,
        ..options(LEASE)
    };
    let builds = || fs::read_to_string(dir.path().join(BUILDS_FILE)).unwrap();
    let e = || experiment(PARENTS, GENERATIONS);
    drop(
        Run::create(
            e(),
            None,
            dir.path(),
            by("0.1.0+aaaa x86_64 release", false),
        )
        .unwrap(),
    );
    assert_eq!(builds(), "0.1.0+aaaa x86_64 release\n");
    let checkpoints = newest_checkpoint(dir.path());

    let err = Run::resume(
        e(),
        None,
        dir.path(),
        by("0.1.0+bbbb x86_64 release", false),
    )
    .map(|_| ())
    .unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("kinevo 0.1.0+aaaa x86_64 release")
            && msg.contains("kinevo 0.1.0+bbbb x86_64 release")
            && msg.contains("--allow-mixed-builds")
            && !msg.contains('\n'),
        "{msg}"
    );
    assert_eq!(builds(), "0.1.0+aaaa x86_64 release\n");
    assert_eq!(newest_checkpoint(dir.path()), checkpoints);

    drop(Run::resume(e(), None, dir.path(), by("0.1.0+bbbb x86_64 release", true)).unwrap());
    assert_eq!(
        builds(),
        "0.1.0+aaaa x86_64 release\n0.1.0+bbbb x86_64 release\n"
    );
    drop(
        Run::resume(
            e(),
            None,
            dir.path(),
            by("0.1.0+bbbb x86_64 release", false),
        )
        .unwrap(),
    );
    assert_eq!(
        builds(),
        "0.1.0+aaaa x86_64 release\n0.1.0+bbbb x86_64 release\n"
    );

    fs::remove_file(dir.path().join(BUILDS_FILE)).unwrap();
    drop(
        Run::resume(
            e(),
            None,
            dir.path(),
            by("0.1.0+cccc x86_64 release", false),
        )
        .unwrap(),
    );
    assert_eq!(
        builds(),
        format!("{UNKNOWN_BUILD}\n0.1.0+cccc x86_64 release\n")
    );
}

/// A finished run simulates nothing more, so any build opens it, and nothing is recorded: a
/// sweep repeated after a rebuild walks past its finished seeds.
#[tokio::test]
async fn a_finished_run_is_opened_by_any_build() {
    let dir = uninterrupted().await;
    let builds = dir.path().join(BUILDS_FILE);
    fs::write(&builds, "0.1.0+aaaa x86_64 release\n").unwrap();
    let options = kinevo_master::RunOptions {
        build: Some("0.1.0+bbbb x86_64 release".to_owned()),
        ..options(LEASE)
    };
    let (run, _) =
        Run::resume(experiment(PARENTS, GENERATIONS), None, dir.path(), options).unwrap();
    assert!(run.is_finished());
    assert_eq!(
        fs::read_to_string(&builds).unwrap(),
        "0.1.0+aaaa x86_64 release\n"
    );
}

/// A history cut mid-line (its last generation half written) is resumed from the newest
/// checkpoint it holds whole, and the run ends byte-identical to an uninterrupted one; it used
/// to be refused although that checkpoint was there.
#[tokio::test]
async fn a_history_cut_mid_line_resumes_from_the_checkpoint_it_still_holds() {
    let reference = uninterrupted().await;
    let history = fs::read(reference.path().join("history.jsonl")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    run_until(
        start(experiment(PARENTS, GENERATIONS), dir.path(), LEASE).await,
        4,
    )
    .await;
    let path = dir.path().join("history.jsonl");
    let text = fs::read(&path).unwrap();
    let last_line = text[..text.len() - 1]
        .iter()
        .rposition(|&b| b == b'\n')
        .unwrap()
        + 1;
    let cut = last_line + (text.len() - last_line) / 2;
    fs::write(&path, &text[..cut]).unwrap();

    let (master, report) = resume(dir.path()).await;
    assert_eq!(report.generation, 3);
    assert_eq!(report.skipped.len(), 1, "{:?}", report.skipped);
    assert!(
        report.skipped[0].contains("the history holds only 3 complete ones"),
        "{:?}",
        report.skipped
    );
    run_to_end(master, 1).await;
    assert_same(&fs::read(&path).unwrap(), &history, "history");
}
