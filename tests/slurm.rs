//! `deploy/slurm/kinevo.sbatch` on a real single-node SLURM (Debian's slurmctld, slurmd and
//! munge, started by `tests/slurm/local-slurm.sh` on loopback). Needs root; on other machines the
//! tests say they were skipped, and under `KINEVO_CI=1` (set by `.ci/run`) they fail instead.

#![allow(clippy::unwrap_used)] // a test or an example: a panic is its failure report

mod support;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use support::repo;

const EXPERIMENT: &str = "name = \"slurm\"\nseed = 7\n[task]\nkind = \"grasp\"\nsteps = 60\ntable_off_steps = 15\n\
                          [evolution]\nmode = \"pure\"\nparents = 3\ngenerations = GENERATIONS\n\
                          [evolution.trials]\ninitial = 2\nincrement = 1\nthresholds = [0.3]\n\
                          [fitness]\nformula = \"0.1*dist + 0.2*touch + 0.1*open_far*close_near + 0.5*grasp + 0.2*grasp_succ\"\n";

/// A running single-node SLURM; stopped on drop.
struct Slurm {
    dir: tempfile::TempDir,
    env: Vec<(String, String)>,
    /// One local SLURM at a time: two on one host number their jobs alike (each has a job 1)
    /// and share the host's process tracking, so one's cleanup can fail the other's requeued job.
    _alone: std::sync::MutexGuard<'static, ()>,
}

static ONE_SLURM: std::sync::Mutex<()> = std::sync::Mutex::new(());

impl Slurm {
    fn start() -> Option<Slurm> {
        let required = std::env::var("KINEVO_CI").is_ok_and(|v| v == "1");
        let uid = Command::new("id").arg("-u").output().unwrap();
        if String::from_utf8_lossy(&uid.stdout).trim() != "0" {
            assert!(!required, "the SLURM tests need root");
            eprintln!("skipped: a local SLURM needs root");
            return None;
        }
        // A test that failed while holding it leaves it poisoned; the next may still run.
        let alone = ONE_SLURM.lock().unwrap_or_else(|e| e.into_inner());
        let dir = tempfile::tempdir().unwrap();
        let out = Command::new(script())
            .arg("start")
            .arg(dir.path())
            .output()
            .unwrap();
        if !out.status.success() {
            let why = String::from_utf8_lossy(&out.stderr).into_owned();
            assert!(!required, "cannot start a local SLURM: {why}");
            eprintln!("skipped: cannot start a local SLURM: {why}");
            return None;
        }
        let env = String::from_utf8_lossy(&out.stdout)
            .lines()
            .filter_map(|l| l.strip_prefix("export ")?.split_once('='))
            .map(|(k, v)| {
                let v = v.replace("$PATH", &std::env::var("PATH").unwrap_or_default());
                (k.to_owned(), v)
            })
            .collect();
        Some(Slurm {
            dir,
            env,
            _alone: alone,
        })
    }

    fn command(&self, program: &str) -> Command {
        let mut c = Command::new(program);
        c.envs(self.env.iter().map(|(k, v)| (k, v)))
            .stdin(Stdio::null());
        c
    }

    /// `scontrol show job ID` as key=value pairs.
    fn job(&self, id: &str) -> Vec<(String, String)> {
        let out = self
            .command("scontrol")
            .args(["show", "job", id])
            .output()
            .unwrap();
        String::from_utf8_lossy(&out.stdout)
            .split_whitespace()
            .filter_map(|kv| kv.split_once('='))
            .map(|(k, v)| (k.to_owned(), v.to_owned()))
            .collect()
    }

    fn job_field(&self, id: &str, field: &str) -> String {
        self.job(id)
            .into_iter()
            .find(|(k, _)| k == field)
            .map(|(_, v)| v)
            .unwrap_or_default()
    }

    /// Submits the batch script; returns the job id.
    fn submit(&self, work: &Path, experiment: &Path, run_dir: &Path, wait: bool) -> String {
        let mut c = self.command("sbatch");
        if wait {
            c.arg("--wait");
        }
        // Each test cluster numbers its jobs from 1: the default port (from the job id) would
        // collide between tests running at once.
        c.env("KINEVO_PORT", free_port().to_string());
        self.submit_with(c, work, "deploy/slurm/kinevo.sbatch", experiment, run_dir)
    }

    /// Submits `script` of the repository with sbatch command `c`; returns the job id.
    fn submit_with(
        &self,
        mut c: Command,
        work: &Path,
        script: &str,
        experiment: &Path,
        run_dir: &Path,
    ) -> String {
        let out = c
            .arg("--parsable")
            .arg(format!("--chdir={}", work.display()))
            .arg(repo().join(script))
            .arg(experiment)
            .arg(run_dir)
            .env("KINEVO", env!("CARGO_BIN_EXE_kinevo"))
            .env("RUST_LOG", "info")
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "sbatch failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout)
            .trim()
            .split(';')
            .next()
            .unwrap()
            .to_owned()
    }
}

impl Drop for Slurm {
    fn drop(&mut self) {
        let _ = Command::new(script())
            .arg("stop")
            .arg(self.dir.path())
            .status();
    }
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn script() -> PathBuf {
    repo().join("tests/slurm/local-slurm.sh")
}

fn write_experiment(dir: &Path, generations: u32) -> PathBuf {
    let file = dir.join("slurm.toml");
    std::fs::write(
        &file,
        EXPERIMENT.replace("GENERATIONS", &generations.to_string()),
    )
    .unwrap();
    file
}

/// The same experiment run by `kinevo run` outside SLURM: the history a SLURM run must equal.
fn reference_history(dir: &Path, experiment: &Path) -> Vec<u8> {
    let run_dir = dir.join("reference");
    let out = Command::new(env!("CARGO_BIN_EXE_kinevo"))
        .args(["run", "--workers", "1", "--experiment"])
        .arg(experiment)
        .arg("--run-dir")
        .arg(&run_dir)
        .env("RUST_LOG", "warn")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    std::fs::read(run_dir.join("history.jsonl")).unwrap()
}

fn history_lines(run_dir: &Path) -> usize {
    std::fs::read_to_string(run_dir.join("history.jsonl")).map_or(0, |t| t.lines().count())
}

fn job_log(work: &Path, id: &str) -> String {
    std::fs::read_to_string(work.join(format!("kinevo-{id}.log"))).unwrap_or_default()
}

/// Polls `f` until it gives a value; on time-out, fails with `what` and the job's state and log.
fn wait_until<T>(
    limit: Duration,
    what: &str,
    slurm: &Slurm,
    work: &Path,
    id: &str,
    mut f: impl FnMut() -> Option<T>,
) -> T {
    let deadline = Instant::now() + limit;
    loop {
        if let Some(v) = f() {
            return v;
        }
        if Instant::now() > deadline {
            let state: Vec<String> = slurm
                .job(id)
                .into_iter()
                .map(|(k, v)| format!("{k}={v}"))
                .collect();
            panic!(
                "timed out waiting for {what}\njob: {}\nlog:\n{}",
                state.join(" "),
                job_log(work, id)
            );
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

#[test]
fn the_batch_script_runs_an_experiment_to_the_end_on_slurm() {
    let Some(slurm) = Slurm::start() else { return };
    let work = tempfile::tempdir().unwrap();
    let experiment = write_experiment(work.path(), 6);
    let run_dir = work.path().join("shared/run");
    let id = slurm.submit(work.path(), &experiment, &run_dir, true);
    let log = job_log(work.path(), &id);
    assert_eq!(slurm.job_field(&id, "JobState"), "COMPLETED", "{log}");
    assert_eq!(history_lines(&run_dir), 6, "{log}");
    assert!(log.contains("run finished: 6 generations"), "{log}");
    let history = std::fs::read(run_dir.join("history.jsonl")).unwrap();
    assert!(
        history == reference_history(work.path(), &experiment),
        "the SLURM run's history differs from kinevo run's"
    );
}

#[test]
fn a_job_sent_sigterm_checkpoints_requeues_itself_and_resumes_from_the_checkpoint() {
    let Some(slurm) = Slurm::start() else { return };
    let work = tempfile::tempdir().unwrap();
    let generations = 60;
    let experiment = write_experiment(work.path(), generations);
    let run_dir = work.path().join("shared/run");
    let id = slurm.submit(work.path(), &experiment, &run_dir, false);
    wait_until(
        Duration::from_secs(120),
        "5 generations",
        &slurm,
        work.path(),
        &id,
        || (history_lines(&run_dir) >= 5).then_some(()),
    );

    // What SLURM does before the time limit (--signal=B:TERM@…): SIGTERM to the batch shell.
    let sent = slurm
        .command("scancel")
        .args(["--signal=TERM", "--batch", &id])
        .status()
        .unwrap();
    assert!(sent.success());
    let mut released = false;
    wait_until(
        Duration::from_secs(240),
        "the requeued job to complete",
        &slurm,
        work.path(),
        &id,
        || {
            let job = slurm.job(&id);
            let field = |f: &str| {
                job.iter()
                    .find(|(k, _)| k == f)
                    .map(|(_, v)| v.as_str())
                    .unwrap_or("")
            };
            // SLURM holds a requeued job back for about two minutes; release it now.
            if field("JobState") == "PENDING" && field("Restarts") == "1" && !released {
                released = slurm
                    .command("scontrol")
                    .args(["update", &format!("JobId={id}"), "StartTime=now"])
                    .status()
                    .unwrap()
                    .success();
            }
            (field("JobState") == "COMPLETED").then_some(())
        },
    );
    let log = job_log(work.path(), &id);
    assert_eq!(slurm.job_field(&id, "Restarts"), "1", "{log}");
    assert!(
        log.contains("SIGTERM: stopping") && log.contains("checkpoint at generation"),
        "{log}"
    );
    assert!(log.contains("(restart 1): resuming"), "{log}");
    assert!(log.contains("resuming at generation"), "{log}");
    assert_eq!(history_lines(&run_dir), generations as usize, "{log}");
    let history = std::fs::read(run_dir.join("history.jsonl")).unwrap();
    assert!(
        history == reference_history(work.path(), &experiment),
        "the requeued run's history differs from an uninterrupted kinevo run"
    );
}

#[test]
fn the_sweep_script_runs_one_seed_per_array_task_as_kinevo_sweep_does() {
    let Some(slurm) = Slurm::start() else { return };
    let work = tempfile::tempdir().unwrap();
    let experiment = write_experiment(work.path(), 3);
    let sweep_dir = work.path().join("shared/sweep");
    // The array tasks run one after another on the single node (--exclusive); each takes the
    // default port of its own job id, so none is set here. Submitted from the repository root,
    // where the task finds kinevo.sbatch.
    let mut c = slurm.command("sbatch");
    c.args(["--wait", "--array=1-2"]).current_dir(repo());
    let id = slurm.submit_with(
        c,
        work.path(),
        "deploy/slurm/sweep.sbatch",
        &experiment,
        &sweep_dir,
    );
    let logs: String = (1..=2)
        .map(|k| {
            std::fs::read_to_string(work.path().join(format!("kinevo-sweep-{id}_{k}.log")))
                .unwrap_or_default()
        })
        .collect();
    for seed in 1..=2 {
        assert_eq!(
            history_lines(&sweep_dir.join(format!("seed-{seed}"))),
            3,
            "{logs}"
        );
        let started = format!(
            "starting {}/seed-{seed} from {} with seed {seed}",
            sweep_dir.display(),
            experiment.display()
        );
        assert!(logs.contains(&started), "{logs}");
    }
    // `kinevo sweep` over the same seeds finds both runs finished (the same experiments)...
    let sweep = |dir: &Path| {
        Command::new(env!("CARGO_BIN_EXE_kinevo"))
            .args(["sweep", "--seeds", "1..2", "--workers", "1", "--experiment"])
            .arg(&experiment)
            .arg("--run-dir")
            .arg(dir)
            .env("RUST_LOG", "warn")
            .output()
            .unwrap()
    };
    let out = sweep(&sweep_dir);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success() && text.matches("finished earlier").count() == 2,
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // ...and makes the same histories.
    let reference = work.path().join("reference");
    assert!(sweep(&reference).status.success());
    for seed in ["seed-1", "seed-2"] {
        let a = std::fs::read(sweep_dir.join(seed).join("history.jsonl")).unwrap();
        let b = std::fs::read(reference.join(seed).join("history.jsonl")).unwrap();
        assert!(
            a == b,
            "{seed}: the array task's history differs from kinevo sweep's"
        );
    }
}
