//! What the `kinevo` binary's end-to-end tests share: the binary as a command, the small
//! experiments they run, and the helpers that start, watch and stop real `kinevo master` and
//! `kinevo worker` processes on loopback. A directory module (`tests/support/mod.rs`), so cargo
//! does not build it as a test crate of its own; each test file declares `mod support;`.

// Every test crate compiles this module whole but uses its own subset of it: what one crate
// leaves unused is not dead code.
#![allow(dead_code)]

pub mod certificates;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

/// The experiment of the end-to-end runs: short trials and few generations, so the suite fits
/// in minutes on 2 cores.
pub const SMALL: &str = "name = \"e2e\"\nseed = 7\n[task]\nkind = \"grasp\"\nsteps = 60\ntable_off_steps = 15\n\
                     [evolution]\nmode = \"pure\"\nparents = 3\ngenerations = 6\n\
                     [evolution.trials]\ninitial = 2\nincrement = 1\nthresholds = [0.3]\n\
                     [fitness]\nformula = \"0.1*dist + 0.2*touch + 0.1*open_far*close_near + 0.5*grasp + 0.2*grasp_succ\"\n";

/// A valid experiment for the command-line tests, which mostly spoil it on purpose.
pub const GOOD: &str = "name = \"cli\"\n[task]\nkind = \"grasp\"\n[evolution]\nmode = \"pure\"\nparents = 2\n\
                    generations = 2\n[fitness]\nformula = \"0.5*dist + 0.5*grasp\"\n";

/// The `kinevo` binary under test, with no stdin and logging only warnings.
pub fn kinevo() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_kinevo"));
    c.stdin(Stdio::null()).env("RUST_LOG", "warn");
    c
}

/// The `kinevo` binary as a user runs it from a shell: no stdin, the log level left to the
/// environment, and backtraces switched on.
pub fn kinevo_with_backtraces() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_kinevo"));
    // A user's mistake must read as one line even with backtraces switched on.
    c.env("RUST_BACKTRACE", "1").stdin(Stdio::null());
    c
}

/// The repository's root (the `kinevo` package's manifest directory).
pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Child processes killed (and reaped) when the test lets go of them, passing or failing.
pub struct Processes(pub Vec<Child>);

impl Drop for Processes {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Writes [`SMALL`] to `dir/e2e.toml` and returns its path.
pub fn write_experiment(dir: &Path) -> PathBuf {
    let file = dir.join("e2e.toml");
    std::fs::write(&file, SMALL).unwrap();
    file
}

/// A `kinevo master` with a 1 s lease and a 2 s linger, its stderr discarded: a new run of
/// `experiment`, or (`resume`) the run in `run_dir` resumed.
pub fn start_master(
    experiment: Option<&Path>,
    run_dir: &Path,
    listen: &str,
    resume: bool,
) -> Child {
    let mut c = kinevo();
    c.args([
        "master",
        "--listen",
        listen,
        "--lease-secs",
        "1",
        "--linger-secs",
        "2",
        "--run-dir",
    ])
    .arg(run_dir);
    if let Some(e) = experiment {
        c.arg("--experiment").arg(e);
    }
    if resume {
        c.arg("--resume");
    }
    c.stderr(Stdio::null()).spawn().unwrap()
}

/// A one-thread `kinevo worker` of the master at `addr` that gives up after 60 s without it,
/// its stderr discarded.
pub fn start_worker(addr: &str) -> Child {
    kinevo()
        .args([
            "worker",
            "--threads",
            "1",
            "--give-up-after",
            "60",
            "--master",
            &format!("http://{addr}"),
        ])
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

/// Waits for `run_dir/master.addr` (removing a stale one first is the caller's business).
pub fn master_addr(run_dir: &Path) -> String {
    wait_until(Duration::from_secs(30), || {
        std::fs::read_to_string(run_dir.join("master.addr"))
            .ok()
            .filter(|t| t.ends_with('\n'))
    })
    .trim()
    .to_owned()
}

/// The generations stored so far: the lines of `run_dir/history.jsonl`, 0 without one.
pub fn generations_done(run_dir: &Path) -> usize {
    std::fs::read_to_string(run_dir.join("history.jsonl")).map_or(0, |t| t.lines().count())
}

/// Polls `f` every 20 ms until it gives a value; fails with "timed out" after `limit`.
pub fn wait_until<T>(limit: Duration, mut f: impl FnMut() -> Option<T>) -> T {
    let deadline = Instant::now() + limit;
    loop {
        if let Some(v) = f() {
            return v;
        }
        assert!(Instant::now() < deadline, "timed out");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Waits at most `limit` for `child` to exit; its exit status.
pub fn wait_exit(child: &mut Child, limit: Duration) -> std::process::ExitStatus {
    wait_until(limit, || child.try_wait().unwrap())
}

/// A whole run with `workers` worker processes; returns its history.
pub fn full_run(workers: usize) -> (tempfile::TempDir, Vec<u8>) {
    full_run_of(SMALL, workers)
}

/// A whole run of the experiment `toml` with `workers` worker processes.
pub fn full_run_of(toml: &str, workers: usize) -> (tempfile::TempDir, Vec<u8>) {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("e2e.toml");
    std::fs::write(&file, toml).unwrap();
    let run_dir = dir.path().join("run");
    let mut master = start_master(Some(&file), &run_dir, "127.0.0.1:0", false);
    let addr = master_addr(&run_dir);
    let _workers = Processes((0..workers).map(|_| start_worker(&addr)).collect());
    assert!(wait_exit(&mut master, Duration::from_secs(120)).success());
    let history = std::fs::read(run_dir.join("history.jsonl")).unwrap();
    (dir, history)
}

/// The history of [`SMALL`] run by one worker, undisturbed (run once per test crate).
pub fn reference() -> &'static [u8] {
    static REFERENCE: std::sync::OnceLock<Vec<u8>> = std::sync::OnceLock::new();
    REFERENCE.get_or_init(|| full_run(1).1)
}

/// Fails, saying `what` was done to the run, unless `actual` is the [`reference`] history.
pub fn assert_same_history(actual: &[u8], what: &str) {
    let expected = reference();
    assert!(
        actual == expected,
        "{what}: history differs from the 1-worker run ({} vs {} bytes, {} vs {} generations)",
        actual.len(),
        expected.len(),
        actual.iter().filter(|&&b| b == b'\n').count(),
        expected.iter().filter(|&&b| b == b'\n').count()
    );
}

/// Each line of a command's `--json` output, parsed; fails on a line that is not JSON.
pub fn json_lines(stdout: &[u8]) -> Vec<serde_json::Value> {
    String::from_utf8_lossy(stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("not JSON: {l:?}: {e}")))
        .collect()
}

/// Fails unless the command failed with exactly one line on stderr, `error: …` mentioning
/// `mentions`, and no panic or backtrace.
pub fn assert_one_clear_line(out: &Output, mentions: &str) {
    assert!(!out.status.success(), "must fail");
    let stderr = String::from_utf8_lossy(&out.stderr);
    let lines: Vec<&str> = stderr.lines().collect();
    assert_eq!(lines.len(), 1, "one line, got: {stderr}");
    assert!(lines[0].starts_with("error: "), "{stderr}");
    assert!(
        lines[0].contains(mentions),
        "should mention {mentions:?}: {stderr}"
    );
    assert!(
        !stderr.contains("panicked") && !stderr.contains("backtrace"),
        "{stderr}"
    );
}

/// Waits (30 s at most) for `path` to hold a whole line, such as `master.addr`; its text,
/// trimmed.
pub fn wait_for_file(path: &Path) -> String {
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        if let Ok(text) = std::fs::read_to_string(path)
            && text.ends_with('\n')
        {
            return text.trim().to_owned();
        }
        assert!(
            Instant::now() < deadline,
            "{} never appeared",
            path.display()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Whether `program` runs (`program --version`). Missing, a test says it was skipped, but under
/// `KINEVO_CI=1` (set by `.ci/run`, which installs `package`) a missing program is a failure.
pub fn installed(program: &str, package: &str) -> bool {
    if Command::new(program).arg("--version").output().is_ok() {
        return true;
    }
    assert!(
        !std::env::var("KINEVO_CI").is_ok_and(|v| v == "1"),
        "CI must have {package} (.ci/run installs it)"
    );
    eprintln!("skipped: {program} is not installed");
    false
}
