//! Storage faults on a real file system: the run directory on a small tmpfs that is remounted
//! read-only, or filled up, in mid-run. The master says so, keeps its last good checkpoint
//! intact, and carries on (or resumes) once the fault is fixed, with the same history as an
//! undisturbed run.
//!
//! Mounting needs root (CI runs as root); elsewhere these tests say they were skipped, and
//! under `KINEVO_CI=1` (set by `.ci/run`) they fail instead.

#![allow(clippy::unwrap_used)] // a test or an example: a panic is its failure report

mod support;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use kinevo_master::checkpoint::{Checkpoint, CheckpointStore};
use kinevo_master::{Run, RunningMaster};
use support::*;

const PARENTS: usize = 3;
const GENERATIONS: u32 = 60;
const LEASE: Duration = Duration::from_secs(30);

/// A tmpfs mounted on a temporary folder, unmounted on drop.
struct Tmpfs {
    dir: tempfile::TempDir,
}

impl Tmpfs {
    /// `None` when this process may not mount (not root).
    fn mount(size: &str) -> Option<Tmpfs> {
        let uid = Command::new("id").arg("-u").output().ok()?;
        if String::from_utf8_lossy(&uid.stdout).trim() != "0" {
            assert!(
                std::env::var("KINEVO_CI").as_deref() != Ok("1"),
                "the storage-fault tests need root"
            );
            eprintln!("skipped: mounting a tmpfs for storage faults needs root");
            return None;
        }
        let dir = tempfile::tempdir().unwrap();
        mount(
            &["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"],
            dir.path(),
        );
        Some(Tmpfs { dir })
    }

    fn path(&self) -> &Path {
        self.dir.path()
    }

    fn remount(&self, mode: &str) {
        mount(&["-o", &format!("remount,{mode}")], self.path());
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(self.path()).status();
    }
}

fn mount(args: &[&str], at: &Path) {
    let out = Command::new("mount")
        .args(args)
        .arg(at)
        .output()
        .expect("mount runs");
    assert!(
        out.status.success(),
        "mount {args:?} {} failed: {}",
        at.display(),
        String::from_utf8_lossy(&out.stderr)
    );
}

fn history(dir: &Path) -> Vec<u8> {
    std::fs::read(dir.join("history.jsonl")).unwrap()
}

async fn reference() -> Vec<u8> {
    let dir = tempfile::tempdir().unwrap();
    let master = start(experiment(PARENTS, GENERATIONS), dir.path(), LEASE).await;
    let worker = tokio::spawn(stand_in_worker(master.url(), "w".into()));
    master.handle.finished().await;
    worker.await.unwrap();
    master.stop().await.unwrap();
    history(dir.path())
}

/// Waits until the master reports a storage error; returns it.
async fn storage_error(master: &RunningMaster) -> String {
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        if let Some(e) = master.handle.lock().status(Instant::now()).storage_error {
            return e;
        }
        assert!(Instant::now() < deadline, "no storage error reported");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

/// The newest checkpoint file and its bytes; it must decode.
fn newest_checkpoint(run_dir: &Path) -> (PathBuf, Vec<u8>) {
    let store = CheckpointStore::new(run_dir.join("checkpoints"), 3);
    let path = store.list().unwrap().pop().expect("a checkpoint");
    let bytes = std::fs::read(&path).unwrap();
    Checkpoint::decode(&bytes, &path).expect("the last good checkpoint decodes");
    (path, bytes)
}

/// Leftover temporary files of interrupted writes.
fn temporaries(run_dir: &Path) -> Vec<String> {
    std::fs::read_dir(run_dir.join("checkpoints"))
        .unwrap()
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter(|n| n.ends_with(".tmp"))
        .collect()
}

/// A run in `run_dir` with a stand-in worker, five generations in (still running).
async fn five_generations_in(run_dir: &Path) -> (RunningMaster, tokio::task::JoinHandle<usize>) {
    let master = start(experiment(PARENTS, GENERATIONS), run_dir, LEASE).await;
    let mut finished = master.handle.subscribe();
    let worker = tokio::spawn(stand_in_worker(master.url(), "w".into()));
    while finished.recv().await.unwrap().record.generation < 5 {}
    (master, worker)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_run_directory_turned_read_only_mid_run_stalls_the_run_and_it_goes_on_once_writable() {
    let Some(fs) = Tmpfs::mount("8m") else { return };
    let expected = reference().await;
    let run_dir = fs.path().join("run");
    let (master, worker) = five_generations_in(&run_dir).await;
    fs.remount("ro");

    let error = storage_error(&master).await;
    assert!(
        error.contains("Read-only file system") && error.contains("retries"),
        "{error}"
    );
    let stuck = master.handle.lock().generation();
    let (path, bytes) = newest_checkpoint(&run_dir);
    tokio::time::sleep(Duration::from_millis(1500)).await;
    assert_eq!(
        master.handle.lock().generation(),
        stuck,
        "the run waits while it cannot store"
    );
    assert_eq!(
        newest_checkpoint(&run_dir),
        (path, bytes),
        "the last good checkpoint is untouched"
    );

    fs.remount("rw");
    master.handle.finished().await;
    assert_eq!(
        master.handle.lock().status(Instant::now()).storage_error,
        None
    );
    worker.await.unwrap();
    master.stop().await.unwrap();
    assert!(
        history(&run_dir) == expected,
        "the history differs from an undisturbed run"
    );
    assert!(
        temporaries(&run_dir).is_empty(),
        "{:?}",
        temporaries(&run_dir)
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_full_disk_mid_run_keeps_the_last_good_checkpoint_and_the_run_resumes_once_space_is_freed()
 {
    let Some(fs) = Tmpfs::mount("8m") else { return };
    let expected = reference().await;
    let run_dir = fs.path().join("run");
    let (master, worker) = five_generations_in(&run_dir).await;

    // Fill the file system to the last block.
    let filler = fs.path().join("filler");
    {
        use std::io::Write;
        let mut f = std::fs::File::create(&filler).unwrap();
        let block = vec![0u8; 64 * 1024];
        while f.write_all(&block).is_ok() {}
        while f.write_all(&block[..512]).is_ok() {}
        while f.write_all(&[0]).is_ok() {}
        let _ = f.sync_all();
    }
    let error = storage_error(&master).await;
    assert!(error.contains("No space left on device"), "{error}");
    let (path, bytes) = newest_checkpoint(&run_dir);

    // Stop while the disk is full (as an operator would), free the space, resume.
    worker.abort();
    let refused = master.handle.lock().checkpoint_now();
    assert!(
        refused.is_err(),
        "a checkpoint cannot be written on a full disk"
    );
    master.stop().await.unwrap();
    assert_eq!(
        newest_checkpoint(&run_dir),
        (path, bytes),
        "the last good checkpoint is untouched"
    );
    assert!(
        temporaries(&run_dir).is_empty(),
        "{:?}",
        temporaries(&run_dir)
    );

    std::fs::remove_file(&filler).unwrap();
    let (run, report) = Run::resume(
        experiment(PARENTS, GENERATIONS),
        None,
        &run_dir,
        options(LEASE),
    )
    .unwrap();
    assert!(report.skipped.is_empty(), "{:?}", report.skipped);
    let master = RunningMaster::start(run, "127.0.0.1:0".parse().unwrap())
        .await
        .unwrap();
    let worker = tokio::spawn(stand_in_worker(master.url(), "w".into()));
    master.handle.finished().await;
    worker.await.unwrap();
    master.stop().await.unwrap();
    assert!(
        history(&run_dir) == expected,
        "the history differs from an undisturbed run"
    );
}

/// A history deleted under a running master is not recreated (it used to come back as
/// hundreds of kilobytes of NUL bytes): the master reports a storage error and stops saving.
/// Needs no root.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_history_deleted_mid_run_is_a_storage_error_and_never_rewritten() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("run");
    let (master, worker) = five_generations_in(&run_dir).await;
    std::fs::remove_file(run_dir.join("history.jsonl")).unwrap();

    let error = storage_error(&master).await;
    assert!(error.contains("history.jsonl was deleted"), "{error}");
    let stuck = master.handle.lock().generation();
    tokio::time::sleep(Duration::from_millis(500)).await;
    assert_eq!(
        master.handle.lock().generation(),
        stuck,
        "no generation is saved without its history"
    );
    assert!(
        !run_dir.join("history.jsonl").exists(),
        "the master wrote no new history"
    );
    master.stop().await.unwrap();
    worker.abort();
}

/// The storage error's advice can be followed: a history deleted under the run and put back as
/// a byte-identical copy (a new file) is taken, and the run ends with the history of an
/// undisturbed run. A copy with other content is still refused. Needs no root.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_history_put_back_as_an_identical_copy_lets_the_run_go_on_to_the_same_history() {
    let expected = reference().await;
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("run");
    let (master, worker) = five_generations_in(&run_dir).await;
    // Renamed away: what the run wrote stays in the renamed file, and the path is gone.
    let history_path = run_dir.join("history.jsonl");
    let aside = dir.path().join("history.aside");
    std::fs::rename(&history_path, &aside).unwrap();
    let error = storage_error(&master).await;
    assert!(error.contains("history.jsonl was deleted"), "{error}");
    assert!(
        error.contains("copy of what it wrote is put back"),
        "{error}"
    );

    // Other content first: refused, and the file is left as it is.
    let mut other = std::fs::read(&aside).unwrap();
    other[0] = b' ';
    std::fs::write(&history_path, &other).unwrap();
    let refused = loop {
        let e = storage_error(&master).await;
        if e.contains("replaced") {
            break e;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    assert!(
        refused.contains("not the committed generations"),
        "{refused}"
    );
    assert_eq!(std::fs::read(&history_path).unwrap(), other);

    // The identical copy: the run goes on to its end.
    std::fs::copy(&aside, &history_path).unwrap();
    master.handle.finished().await;
    worker.await.unwrap();
    master.stop().await.unwrap();
    assert!(
        history(&run_dir) == expected,
        "the history differs from an undisturbed run"
    );
}
