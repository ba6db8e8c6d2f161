//! End to end: real `kinevo master` and `kinevo worker` processes on loopback, a small
//! experiment (short trials, few generations) so the suite fits in minutes on 2 cores.

#![allow(clippy::unwrap_used)] // a test or an example: a panic is its failure report

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const SMALL: &str = "name = \"e2e\"\nseed = 7\n[task]\nkind = \"grasp\"\nsteps = 60\ntable_off_steps = 15\n\
                     [evolution]\nmode = \"pure\"\nparents = 3\ngenerations = 6\n\
                     [evolution.trials]\ninitial = 2\nincrement = 1\nthresholds = [0.3]\n\
                     [fitness]\nformula = \"0.1*dist + 0.2*touch + 0.1*open_far*close_near + 0.5*grasp + 0.2*grasp_succ\"\n";

/// Jobs long enough (2 trials of 320 steps, about a second) that a worker told apart by its
/// log line "leased job(s)" is still simulating when the test acts on it.
const SLOW_JOBS: &str = "name = \"e2e-slow\"\nseed = 11\n[task]\nkind = \"grasp\"\n\
                         [evolution]\nmode = \"pure\"\nparents = 2\ngenerations = 3\n\
                         [evolution.trials]\ninitial = 2\nthresholds = []\n\
                         [fitness]\nformula = \"0.1*dist + 0.2*touch + 0.5*grasp + 0.2*grasp_succ\"\n";

fn kinevo() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_kinevo"));
    c.stdin(Stdio::null()).env("RUST_LOG", "warn");
    c
}

struct Processes(Vec<Child>);

impl Drop for Processes {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn write_experiment(dir: &Path) -> PathBuf {
    let file = dir.join("e2e.toml");
    std::fs::write(&file, SMALL).unwrap();
    file
}

fn start_master(experiment: Option<&Path>, run_dir: &Path, listen: &str, resume: bool) -> Child {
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

fn start_worker(addr: &str) -> Child {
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
fn master_addr(run_dir: &Path) -> String {
    wait_until(Duration::from_secs(30), || {
        std::fs::read_to_string(run_dir.join("master.addr"))
            .ok()
            .filter(|t| t.ends_with('\n'))
    })
    .trim()
    .to_owned()
}

fn generations_done(run_dir: &Path) -> usize {
    std::fs::read_to_string(run_dir.join("history.jsonl")).map_or(0, |t| t.lines().count())
}

fn wait_until<T>(limit: Duration, mut f: impl FnMut() -> Option<T>) -> T {
    let deadline = Instant::now() + limit;
    loop {
        if let Some(v) = f() {
            return v;
        }
        assert!(Instant::now() < deadline, "timed out");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn wait_exit(child: &mut Child, limit: Duration) -> std::process::ExitStatus {
    wait_until(limit, || child.try_wait().unwrap())
}

/// A whole run with `workers` worker processes; returns its history.
fn full_run(workers: usize) -> (tempfile::TempDir, Vec<u8>) {
    full_run_of(SMALL, workers)
}

/// A whole run of the experiment `toml` with `workers` worker processes.
fn full_run_of(toml: &str, workers: usize) -> (tempfile::TempDir, Vec<u8>) {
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

fn reference() -> &'static [u8] {
    static REFERENCE: std::sync::OnceLock<Vec<u8>> = std::sync::OnceLock::new();
    REFERENCE.get_or_init(|| full_run(1).1)
}

fn assert_same_history(actual: &[u8], what: &str) {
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

/// DAgger teaching with the finger input, the demonstrated joint scale and the image gain
/// (`[teaching.dagger]`; `[network] finger_input`, `joint_scale`, `image_gain`): the master
/// teaches with rollouts on its own threads before the first generation; the workers feed the
/// network the finger command it gave the step before, and read the joint scale from the taught
/// weights they are sent.
const DAGGER: &str = "name = \"e2e-dagger\"\nseed = 5\n[task]\nkind = \"grasp\"\n\
                      [teaching]\ndemonstrations = 2\nmax_iterations = 3\n\
                      [teaching.dagger]\nrounds = 1\nrollouts = 2\nlabel_every = 40\niterations = 2\n\
                      horizon = 30\nfinger_anticipation = 0\n\
                      [network]\nfinger_input = true\njoint_scale = \"demonstrated\"\nimage_gain = 10\n\
                      [evolution]\nmode = \"combined\"\ninit = \"zero\"\nparents = 3\ngenerations = 4\n\
                      [evolution.trials]\ninitial = 2\nthresholds = []\n\
                      [fitness]\nformula = \"0.1*dist + 0.5*grasp + 0.2*grasp_succ\"\n";

#[test]
fn dagger_teaching_gives_the_same_teaching_file_and_history_with_one_worker_or_two_and_after_a_resume()
 {
    let (one_dir, one) = full_run_of(DAGGER, 1);
    let teaching = |dir: &Path| std::fs::read(dir.join("run/teaching.json")).unwrap();
    let file: serde_json::Value = serde_json::from_slice(&teaching(one_dir.path())).unwrap();
    assert_eq!(file["dagger_rounds"].as_array().unwrap().len(), 1);
    assert_eq!(
        file["shape"]["inputs"], 23,
        "22 sensors and the finger input"
    );
    // 8 kinesthetic units over 23 inputs and 10 outputs, their biases, then the joint scale.
    let weights = file["kinesthetic_weights"].as_array().unwrap();
    assert_eq!(weights.len(), 24 * 8 + 8 * 10 + 10 + 18);
    let scale: Vec<f64> = weights[weights.len() - 18..]
        .iter()
        .map(|w| w.as_f64().unwrap())
        .collect();
    assert!(
        scale
            .chunks(2)
            .all(|p| 0.0 <= p[0] && p[0] < p[1] && p[1] <= 1.0),
        "an interval within each joint's range: {scale:?}"
    );
    let (two_dir, two) = full_run_of(DAGGER, 2);
    assert!(one == two, "1 and 2 workers gave different histories");
    assert_eq!(teaching(one_dir.path()), teaching(two_dir.path()));

    // The master killed after two generations, resumed: the same history.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("dagger.toml");
    std::fs::write(&path, DAGGER).unwrap();
    let run_dir = dir.path().join("run");
    let mut master = start_master(Some(&path), &run_dir, "127.0.0.1:0", false);
    let addr = master_addr(&run_dir);
    let _workers = Processes(vec![start_worker(&addr)]);
    wait_until(Duration::from_secs(120), || {
        (generations_done(&run_dir) >= 2).then_some(())
    });
    master.kill().unwrap();
    master.wait().unwrap();
    std::fs::remove_file(run_dir.join("master.addr")).unwrap();
    let mut resumed = start_master(None, &run_dir, &addr, true);
    assert!(wait_exit(&mut resumed, Duration::from_secs(180)).success());
    let history = std::fs::read(run_dir.join("history.jsonl")).unwrap();
    assert!(
        history == one,
        "the resumed run differs from the uninterrupted one"
    );
    assert_eq!(
        std::fs::read(run_dir.join("teaching.json")).unwrap(),
        teaching(one_dir.path())
    );
}

/// Alternating teaching and evolution (phases before generations 2 and 4) with `demo_dist` in
/// the formula: teaching in the master, corrections on the grasp, workers that fetch the
/// re-taught experiment and rebuild the demonstrations.
const ALTERNATING: &str = "name = \"e2e-alternating\"\nseed = 5\n[task]\nkind = \"grasp\"\n\
                           [teaching]\ndemonstrations = 2\nmax_iterations = 3\n\
                           [evolution]\nmode = \"combined\"\ninit = \"zero\"\nparents = 3\ngenerations = 5\n\
                           alternate = { every = 2, watch = 2, demonstrations = 1, iterations = 2 }\n\
                           [evolution.trials]\ninitial = 2\nthresholds = []\n\
                           [fitness]\nformula = \"0.1*dist + 0.5*grasp + 0.2*grasp_succ + 0.1*demo_dist\"\n";

/// The generations a teaching phase came before, and every trial's demo_dist.
fn teaching_and_demo_dist(history: &[u8]) -> (Vec<u64>, Vec<f64>) {
    let mut taught = Vec::new();
    let mut demo_dist = Vec::new();
    for line in std::str::from_utf8(history).unwrap().lines() {
        let r: serde_json::Value = serde_json::from_str(line).unwrap();
        if r.get("teaching").is_some() {
            taught.push(r["generation"].as_u64().unwrap());
        }
        let at = r["component_names"]
            .as_array()
            .unwrap()
            .iter()
            .position(|n| n == "demo_dist")
            .unwrap();
        for i in r["individuals"].as_array().unwrap() {
            for t in i["trials"].as_array().unwrap() {
                demo_dist.push(t["components"][at].as_f64().unwrap());
            }
        }
    }
    (taught, demo_dist)
}

#[test]
fn alternating_teaching_gives_the_same_history_with_one_worker_or_two_and_after_a_resume_in_a_phase()
 {
    let (_one_dir, one) = full_run_of(ALTERNATING, 1);
    let (taught, demo_dist) = teaching_and_demo_dist(&one);
    assert_eq!(
        taught,
        vec![2, 4],
        "a teaching phase before generations 2 and 4"
    );
    assert!(
        demo_dist.iter().all(|d| (0.0..=1.0).contains(d)) && demo_dist.iter().any(|&d| d < 0.999),
        "demo_dist measured, in [0, 1], below 1 for mutated individuals"
    );
    let (_two_dir, two) = full_run_of(ALTERNATING, 2);
    assert!(one == two, "1 and 2 workers gave different histories");

    // The master killed as the first phase begins (generations 0 and 1 stored), resumed.
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("alternating.toml");
    std::fs::write(&file, ALTERNATING).unwrap();
    let run_dir = dir.path().join("run");
    let mut master = start_master(Some(&file), &run_dir, "127.0.0.1:0", false);
    let addr = master_addr(&run_dir);
    let _workers = Processes(vec![start_worker(&addr)]);
    wait_until(Duration::from_secs(120), || {
        (generations_done(&run_dir) >= 2).then_some(())
    });
    master.kill().unwrap();
    master.wait().unwrap();
    assert!(generations_done(&run_dir) < 5, "killed before the end");
    std::fs::remove_file(run_dir.join("master.addr")).unwrap();
    let mut resumed = start_master(None, &run_dir, &addr, true);
    assert!(wait_exit(&mut resumed, Duration::from_secs(180)).success());
    let history = std::fs::read(run_dir.join("history.jsonl")).unwrap();
    assert!(
        history == one,
        "the resumed run differs from the uninterrupted one"
    );
    let phases = std::fs::read_to_string(run_dir.join("teaching-phases.jsonl")).unwrap();
    assert_eq!(phases.lines().count(), 2, "each phase stored once");
}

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
fn kinevo_run_leaves_checkpoints_history_and_the_resolved_experiment() {
    let dir = tempfile::tempdir().unwrap();
    let file = write_experiment(dir.path());
    let run_dir = dir.path().join("run");
    let out = kinevo()
        .args([
            "run",
            "--generations",
            "2",
            "--workers",
            "2",
            "--experiment",
        ])
        .arg(&file)
        .arg("--run-dir")
        .arg(&run_dir)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("2 generations, best fitness"), "{stdout}");
    assert!(
        stdout.contains(&run_dir.display().to_string()),
        "says where the run is: {stdout}"
    );
    assert_eq!(generations_done(&run_dir), 2);
    assert!(run_dir.join("checkpoints/checkpoint-000002.kvck").exists());
    assert!(
        stdout.contains("best individual: generation 1, candidate"),
        "{stdout}"
    );
    assert!(
        std::fs::read_to_string(run_dir.join("fitness.svg"))
            .unwrap()
            .starts_with("<svg"),
        "the fitness plot"
    );
    let resolved = std::fs::read_to_string(run_dir.join("experiment.toml")).unwrap();
    assert!(
        resolved.contains("generations = 2") && resolved.contains("solver_iterations"),
        "{resolved}"
    );
}

/// Every component of every trial lies in [0, 1] (thesis §4.6.1), the force too, in the preset
/// whose fitness subtracts it.
#[test]
fn every_component_of_a_grasp_combined_force_run_is_in_the_unit_interval() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("run");
    let out = kinevo()
        .args([
            "run",
            "--experiment",
            "grasp-combined-force",
            "--generations",
            "2",
            "--workers",
            "2",
            "--run-dir",
        ])
        .arg(&run_dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let history = std::fs::read_to_string(run_dir.join("history.jsonl")).unwrap();
    let records: Vec<serde_json::Value> = history
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(records.len(), 2);
    let force = records[0]["component_names"]
        .as_array()
        .unwrap()
        .iter()
        .position(|n| n == "force")
        .unwrap();
    let (mut values, mut pressed) = (0, 0);
    for record in &records {
        for individual in record["individuals"].as_array().unwrap() {
            for trial in individual["trials"].as_array().unwrap() {
                for (k, c) in trial["components"].as_array().unwrap().iter().enumerate() {
                    let v = c.as_f64().unwrap();
                    assert!((0.0..=1.0).contains(&v), "component {k} = {v}");
                    values += 1;
                    pressed += usize::from(k == force && v > 0.0);
                }
            }
        }
    }
    let candidates = records[0]["individuals"].as_array().unwrap().len();
    assert_eq!(candidates, 40, "20 parents and their offspring");
    assert_eq!(
        values,
        2 * candidates * 4 * kinevo_sim::Component::COUNT,
        "2 generations × 4 trials × every component"
    );
    assert!(
        pressed > 0,
        "some trials touched something: the force was measured"
    );
}

#[test]
fn an_unknown_preset_lists_the_known_ones() {
    let out = kinevo()
        .args(["run", "--experiment", "grasp-impure"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("grasp-impure")
            && stderr.contains("grasp-combined-small")
            && stderr.contains("move-combined-mixed"),
        "{stderr}"
    );
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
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

const SMALL_FORMULA: &str =
    "0.1*dist + 0.2*touch + 0.1*open_far*close_near + 0.5*grasp + 0.2*grasp_succ";

fn json_lines(stdout: &[u8]) -> Vec<serde_json::Value> {
    String::from_utf8_lossy(stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("not JSON: {l:?}: {e}")))
        .collect()
}

#[test]
fn rescore_reproduces_the_recorded_fitness_and_applies_another_formula() {
    let (dir, history) = full_run(1);
    let run_dir = dir.path().join("run");
    let records: Vec<serde_json::Value> = json_lines(&history);

    let own = kinevo()
        .args(["rescore", "--json", "--formula", SMALL_FORMULA, "--run-dir"])
        .arg(&run_dir)
        .output()
        .unwrap();
    assert!(
        own.status.success(),
        "{}",
        String::from_utf8_lossy(&own.stderr)
    );
    let rescored = json_lines(&own.stdout);
    assert_eq!(rescored.len(), records.len());
    for (r, g) in rescored.iter().zip(&records) {
        assert_eq!(r["best"], g["best_fitness"], "best reproduced exactly");
        let recorded: Vec<&serde_json::Value> = g["individuals"]
            .as_array()
            .unwrap()
            .iter()
            .map(|i| &i["fitness"])
            .collect();
        let again: Vec<&serde_json::Value> = r["fitness"].as_array().unwrap().iter().collect();
        assert_eq!(
            again, recorded,
            "every candidate's fitness reproduced exactly"
        );
    }

    // Another formula, by hand for generation 0: the mean over trials of 2·touch − grasp.
    let other = kinevo()
        .args([
            "rescore",
            "--json",
            "--formula",
            "2*touch - grasp",
            "--run-dir",
        ])
        .arg(&run_dir)
        .output()
        .unwrap();
    assert!(other.status.success());
    let first = &json_lines(&other.stdout)[0];
    let names: Vec<&str> = records[0]["component_names"]
        .as_array()
        .unwrap()
        .iter()
        .map(|n| n.as_str().unwrap())
        .collect();
    let (touch, grasp) = (
        names.iter().position(|&n| n == "touch").unwrap(),
        names.iter().position(|&n| n == "grasp").unwrap(),
    );
    for (k, ind) in records[0]["individuals"]
        .as_array()
        .unwrap()
        .iter()
        .enumerate()
    {
        let trials = ind["trials"].as_array().unwrap();
        let by_hand: f64 = trials
            .iter()
            .map(|t| {
                let c = t["components"].as_array().unwrap();
                if t.get("failure").is_some() {
                    0.0
                } else {
                    2.0 * c[touch].as_f64().unwrap() - c[grasp].as_f64().unwrap()
                }
            })
            .sum::<f64>()
            / trials.len() as f64;
        let got = first["fitness"][k].as_f64().unwrap();
        assert!(
            (got - by_hand).abs() < 1e-12,
            "candidate {k}: {got} vs {by_hand}"
        );
    }

    let bad = kinevo()
        .args(["rescore", "--formula", "2*tuch", "--run-dir"])
        .arg(&run_dir)
        .output()
        .unwrap();
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("tuch"));
}

#[test]
fn stats_json_follows_a_running_master_with_the_generation_advancing() {
    let dir = tempfile::tempdir().unwrap();
    let file = write_experiment(dir.path());
    let run_dir = dir.path().join("run");
    let mut master = start_master(Some(&file), &run_dir, "127.0.0.1:0", false);
    let addr = master_addr(&run_dir);
    let once = kinevo()
        .args(["stats", "--json", "--master", &format!("http://{addr}")])
        .output()
        .unwrap();
    assert!(
        once.status.success(),
        "{}",
        String::from_utf8_lossy(&once.stderr)
    );
    let status = &json_lines(&once.stdout)[0];
    assert_eq!(status["run"], "e2e");
    assert_eq!(status["state"], "running");

    let watcher = kinevo()
        .args([
            "stats",
            "--json",
            "--watch",
            "--master",
            &format!("http://{addr}"),
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let _workers = Processes(vec![start_worker(&addr)]);
    let out = watcher.wait_with_output().unwrap();
    assert!(out.status.success(), "the watch ends with the run");
    let generations: Vec<u64> = json_lines(&out.stdout)
        .iter()
        .map(|l| l["generation"].as_u64().unwrap())
        .collect();
    assert_eq!(generations, (0..6).collect::<Vec<_>>());
    assert!(wait_exit(&mut master, Duration::from_secs(60)).success());
}

#[test]
fn replay_of_the_best_individual_reproduces_its_recorded_components_bit_for_bit() {
    let (dir, _) = full_run(1);
    let run_dir = dir.path().join("run");
    let out = kinevo()
        .args([
            "replay",
            "--generation",
            "2",
            "--individual",
            "best",
            "--run-dir",
        ])
        .arg(&run_dir)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let trials = stdout.lines().filter(|l| l.starts_with("trial ")).count();
    assert!(trials >= 2, "{stdout}");
    assert_eq!(stdout.matches("bit for bit").count(), trials, "{stdout}");
    let replay = run_dir.join("replay");
    let best = stdout
        .split("candidate ")
        .nth(1)
        .unwrap()
        .split(' ')
        .next()
        .unwrap();
    let csv = std::fs::read_to_string(replay.join(format!("g2-c{best}-t0.csv"))).unwrap();
    assert_eq!(csv.lines().count(), 1 + 60, "a header and one row per step");
    assert!(csv.starts_with("step,palm_x,palm_y,palm_z,ball_x,ball_y,ball_z,elbow_x,elbow_y,elbow_z,wrist_x,wrist_y,wrist_z,"), "the arm is in the trajectory");
    // The 3-D plot: the palm's and the ball's paths, one point per step.
    let svg = std::fs::read_to_string(replay.join(format!("g2-c{best}-t0-palm.svg"))).unwrap();
    assert!(
        svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"),
        "an SVG document"
    );
    let paths = svg
        .split("<polyline")
        .skip(1)
        .filter_map(|p| p.split("points=\"").nth(1)?.split('"').next())
        .filter(|points| points.split_whitespace().count() == 60)
        .count();
    assert_eq!(paths, 2, "palm and ball paths of 60 steps");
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

#[test]
fn the_plot_of_a_finished_run_has_one_point_per_generation_in_every_series() {
    let (dir, _) = full_run(1);
    let run_dir = dir.path().join("run");
    let out = kinevo()
        .args(["plot", "--run-dir"])
        .arg(&run_dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let svg = std::fs::read_to_string(run_dir.join("fitness.svg")).unwrap();
    assert!(
        svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"),
        "an SVG document"
    );
    // Every data series is a polyline; 3 fitness series + 8 component means, 6 points each.
    let series: Vec<usize> = svg
        .split("<polyline")
        .skip(1)
        .filter_map(|p| p.split("points=\"").nth(1)?.split('"').next())
        .map(|points| points.split_whitespace().count())
        .filter(|&n| n == 6)
        .collect();
    assert!(
        series.len() >= 11,
        "{} series with one point per generation",
        series.len()
    );

    let png = run_dir.join("fitness.png");
    let out = kinevo()
        .args(["plot", "--out"])
        .arg(&png)
        .arg("--run-dir")
        .arg(&run_dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&png).unwrap()));
    let mut reader = decoder.read_info().unwrap();
    let mut pixels = vec![0; reader.output_buffer_size()];
    let frame = reader.next_frame(&mut pixels).unwrap();
    assert_eq!((frame.width, frame.height), (900, 800));
    assert_eq!(frame.color_type, png::ColorType::Rgb);
    // The best, mean and worst lines (green, blue, red) each run across the fitness panel.
    // Lines are anti-aliased: a line pixel is the colour blended over the white background.
    fn blend_of(p: &[u8], rgb: [u8; 3]) -> bool {
        let alpha: Vec<f64> = (0..3)
            .map(|c| (255.0 - f64::from(p[c])) / (255.0 - f64::from(rgb[c])))
            .collect();
        alpha
            .iter()
            .all(|&a| a > 0.3 && (a - alpha[0]).abs() < 0.15)
    }
    for (name, rgb) in [
        ("best", [44, 160, 44]),
        ("mean", [31, 119, 180]),
        ("worst", [214, 39, 40]),
    ] {
        let columns: std::collections::BTreeSet<usize> = pixels[..frame.buffer_size()]
            .chunks(3)
            .enumerate()
            .filter(|(i, p)| i / 900 < 420 && blend_of(p, rgb))
            .map(|(i, _)| i % 900)
            .collect();
        assert!(
            columns.len() > 600,
            "the {name} line spans {} columns of the PNG",
            columns.len()
        );
    }

    let bad = kinevo()
        .args(["plot", "--out", "x.jpg", "--run-dir"])
        .arg(&run_dir)
        .output()
        .unwrap();
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("SVG or PNG"));
}

/// `GET /metrics` over a plain socket: the exporter speaks HTTP/1.1 and closes on request.
fn scrape(addr: &str) -> Option<String> {
    use std::io::{Read, Write};
    let mut s = std::net::TcpStream::connect(addr).ok()?;
    s.set_read_timeout(Some(Duration::from_secs(5))).ok()?;
    write!(
        s,
        "GET /metrics HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n"
    )
    .ok()?;
    let mut response = String::new();
    s.read_to_string(&mut response).ok()?;
    let (head, body) = response.split_once("\r\n\r\n")?;
    head.starts_with("HTTP/1.1 200").then(|| body.to_owned())
}

/// The value of an unlabelled series (or the first sample whose name and labels start so).
fn sample(text: &str, series: &str) -> Option<f64> {
    text.lines()
        .filter(|l| !l.starts_with('#'))
        .find(|l| {
            l.split(' ')
                .next()
                .is_some_and(|name| name == series || name.starts_with(&format!("{series}{{")))
        })?
        .rsplit(' ')
        .next()?
        .parse()
        .ok()
}

#[test]
fn the_metrics_endpoint_scraped_during_a_run_carries_every_series_with_plausible_values() {
    let dir = tempfile::tempdir().unwrap();
    let file = write_experiment(dir.path());
    let run_dir = dir.path().join("run");
    let metrics = {
        let probe = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        probe.local_addr().unwrap().to_string()
    };
    let mut master = kinevo()
        .args([
            "master",
            "--listen",
            "127.0.0.1:0",
            "--linger-secs",
            "5",
            "--metrics",
            &metrics,
            "--experiment",
        ])
        .arg(&file)
        .arg("--run-dir")
        .arg(&run_dir)
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let addr = master_addr(&run_dir);
    let _workers = Processes(vec![start_worker(&addr)]);
    // Mid-run: a few generations in, not yet finished.
    let text = wait_until(Duration::from_secs(120), || {
        scrape(&metrics).filter(|t| sample(t, "kinevo_generation").is_some_and(|g| g >= 2.0))
    });
    for series in [
        "kinevo_evaluations_total",
        "kinevo_trials_total",
        "kinevo_jobs_leased_total",
        "kinevo_reports_total",
        "kinevo_generation",
        "kinevo_generations",
        "kinevo_connected_workers",
        "kinevo_best_fitness",
        "kinevo_mean_fitness",
        "kinevo_evaluation_seconds_bucket",
        "kinevo_evaluation_seconds_count",
    ] {
        assert!(sample(&text, series).is_some(), "no {series} in\n{text}");
    }
    let value = |s| sample(&text, s).unwrap();
    // 6 candidates a generation (3 parents + 3 children), at least 2 generations done.
    assert!(value("kinevo_evaluations_total") >= 12.0, "{text}");
    assert!(value("kinevo_jobs_leased_total") >= value("kinevo_evaluations_total"));
    assert!(value("kinevo_trials_total") >= 2.0 * value("kinevo_evaluations_total"));
    assert_eq!(value("kinevo_generations"), 6.0);
    assert_eq!(value("kinevo_connected_workers"), 1.0);
    let (best, mean) = (value("kinevo_best_fitness"), value("kinevo_mean_fitness"));
    assert!(
        (0.0..=1.0).contains(&mean) && mean <= best && best <= 1.0,
        "best {best}, mean {mean}"
    );
    assert!(value("kinevo_evaluation_seconds_count") >= 12.0);
    assert!(
        text.contains("kinevo_reports_total{outcome=\"accepted\"}"),
        "{text}"
    );
    assert!(
        text.contains("# TYPE kinevo_evaluation_seconds histogram"),
        "{text}"
    );
    assert!(wait_exit(&mut master, Duration::from_secs(120)).success());
}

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
