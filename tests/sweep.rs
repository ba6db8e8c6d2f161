//! `kinevo sweep`, `kinevo evaluate` and `kinevo report` as a researcher uses them: real
//! processes on a small experiment (short trials, few generations).

#![allow(clippy::unwrap_used)] // a test or an example: a panic is its failure report

mod support;

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use support::kinevo;

const SMALL: &str = "name = \"sweep\"\nseed = 7\n[task]\nkind = \"grasp\"\nsteps = 60\ntable_off_steps = 15\n\
                     [evolution]\nmode = \"pure\"\nparents = 3\ngenerations = 3\n\
                     [evolution.trials]\ninitial = 2\nincrement = 1\nthresholds = [0.3]\n\
                     [fitness]\nformula = \"0.1*dist + 0.2*touch + 0.1*open_far*close_near + 0.5*grasp + 0.2*grasp_succ\"\n";

fn write_experiment(dir: &Path) -> PathBuf {
    let file = dir.join("sweep.toml");
    std::fs::write(&file, SMALL).unwrap();
    file
}

fn sweep(experiment: &Path, run_dir: &Path) -> Command {
    let mut c = kinevo();
    c.args(["sweep", "--seeds", "1..2", "--workers", "1", "--experiment"])
        .arg(experiment)
        .arg("--run-dir")
        .arg(run_dir);
    c
}

fn ok(out: Output) -> String {
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

fn history(run_dir: &Path) -> Vec<u8> {
    std::fs::read(run_dir.join("history.jsonl")).unwrap_or_default()
}

fn lines(run_dir: &Path) -> usize {
    history(run_dir).iter().filter(|&&b| b == b'\n').count()
}

#[test]
fn a_sweep_killed_mid_seed_is_finished_by_the_same_command_with_the_histories_of_an_unbroken_one() {
    let work = tempfile::tempdir().unwrap();
    let experiment = write_experiment(work.path());

    let unbroken = work.path().join("unbroken");
    let out = ok(sweep(&experiment, &unbroken).output().unwrap());
    assert!(
        out.contains("seed 1 (1/2): starting") && out.contains("sweep finished: 2 seeds"),
        "{out}"
    );

    // Killed without warning once the first seed has finished a generation.
    let broken = work.path().join("broken");
    let mut child = sweep(&experiment, &broken)
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(120);
    while lines(&broken.join("seed-1")) < 1 {
        assert!(
            Instant::now() < deadline,
            "the first generation never finished"
        );
        assert!(
            child.try_wait().unwrap().is_none(),
            "the sweep ended before it could be killed"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(
        lines(&broken.join("seed-2")) < 3,
        "the kill came after the whole sweep"
    );
    let seed_1_at_kill = lines(&broken.join("seed-1"));

    let out = ok(sweep(&experiment, &broken).output().unwrap());
    if seed_1_at_kill < 3 {
        assert!(out.contains("seed 1 (1/2): resuming"), "{out}");
    } else {
        assert!(out.contains("seed 1 (1/2): finished earlier"), "{out}");
    }
    for seed in ["seed-1", "seed-2"] {
        assert_eq!(lines(&unbroken.join(seed)), 3);
        assert!(
            history(&broken.join(seed)) == history(&unbroken.join(seed)),
            "{seed}: the resumed sweep's history differs"
        );
    }
    assert_ne!(
        history(&unbroken.join("seed-1")),
        history(&unbroken.join("seed-2")),
        "the seeds ran the same run"
    );

    // Once finished, the same command does nothing but say so.
    let out = ok(sweep(&experiment, &broken).output().unwrap());
    assert!(
        out.contains("seed 1 (1/2): finished earlier")
            && out.contains("seed 2 (2/2): finished earlier"),
        "{out}"
    );

    // The sweep's seed is the run's seed: `kinevo run --seed 2` makes seed-2's history.
    let single = work.path().join("single");
    ok(kinevo()
        .args(["run", "--workers", "1", "--seed", "2", "--experiment"])
        .arg(&experiment)
        .arg("--run-dir")
        .arg(&single)
        .output()
        .unwrap());
    assert!(history(&single) == history(&unbroken.join("seed-2")));

    // Another experiment in the same folder is refused, naming what differs.
    let out = sweep(&experiment, &broken)
        .args(["--generations", "4"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("generations = 3") && err.contains("own --run-dir"),
        "{err}"
    );

    // The held-out evaluation is the same on one thread or two, and on other placements than
    // evolution's (the fitness recorded on those is not what it scores here).
    let evaluate = |threads: &str| {
        ok(kinevo()
            .args([
                "evaluate",
                "--placements",
                "6",
                "--json",
                "--threads",
                threads,
                "--run-dir",
            ])
            .arg(unbroken.join("seed-1"))
            .output()
            .unwrap())
    };
    let one = evaluate("1");
    assert_eq!(one, evaluate("2"));
    let e: serde_json::Value = serde_json::from_str(&one).unwrap();
    assert_eq!(e["placements"], 6);
    assert!(
        e["components"]["dist"]["mean"].as_f64().unwrap() > 0.0,
        "{e}"
    );
    assert!(e["held"].as_u64().unwrap() <= 6);
    assert!(e["placed"].is_null(), "a grasp task has no goal: {e}");
    let recorded: serde_json::Value = serde_json::from_slice(
        history(&unbroken.join("seed-1"))
            .split(|&b| b == b'\n')
            .nth(2)
            .unwrap(),
    )
    .unwrap();
    assert_ne!(
        e["fitness"]["mean"].as_f64().unwrap().to_bits(),
        recorded["best_fitness"].as_f64().unwrap().to_bits(),
        "{e}"
    );
    let text = ok(kinevo()
        .args(["evaluate", "--placements", "6", "--run-dir"])
        .arg(unbroken.join("seed-1"))
        .output()
        .unwrap());
    assert!(
        text.contains("6 held-out placements")
            && text.contains("fitness")
            && text.contains("trials ended with the ball held"),
        "{text}"
    );

    // And the report reads the sweep, drawing its figure.
    let figure = work.path().join("report.png");
    let report = ok(kinevo()
        .args(["report", "--placements", "2", "--out"])
        .arg(&figure)
        .arg(&unbroken)
        .output()
        .unwrap());
    assert!(
        report.contains("unbroken (sweep): 2 seeds, 3 of 3 generations"),
        "{report}"
    );
    assert!(std::fs::metadata(&figure).unwrap().len() > 10_000);
}

/// A generation of the history file with the given best fitness (and the rest made up).
fn generation_line(g: u32, best: f64, trials: u32) -> String {
    serde_json::json!({
        "generation": g,
        "trials_per_individual": trials,
        "placement_seeds": vec![g as u64; trials as usize],
        "mutation_rate": 0.5,
        "best_fitness": best,
        "mean_fitness": best / 2.0,
        "worst_fitness": 0.0,
        "component_names": ["dist"],
        "component_means": [0.5],
        "failed_trials": 0,
        "individuals": [],
    })
    .to_string()
        + "\n"
}

#[test]
fn the_report_gives_the_generations_at_which_hand_made_histories_pass_each_threshold() {
    let work = tempfile::tempdir().unwrap();
    let experiment = write_experiment(work.path());
    let sweep_dir = work.path().join("hand-made");
    let bests: [&[f64]; 3] = [
        &[0.1, 0.55, 0.52, 0.61, 0.65, 0.72],
        &[0.3, 0.4, 0.45, 0.5, 0.58, 0.66],
        &[0.2, 0.2, 0.62, 0.3, 0.3, 0.3],
    ];
    for (k, best) in bests.iter().enumerate() {
        let dir = sweep_dir.join(format!("seed-{}", k + 1));
        std::fs::create_dir_all(&dir).unwrap();
        let text = std::fs::read_to_string(&experiment)
            .unwrap()
            .replace("generations = 3", "generations = 6");
        std::fs::write(dir.join("experiment.toml"), text).unwrap();
        let history: String = best
            .iter()
            .enumerate()
            .map(|(g, &b)| generation_line(g as u32, b, if g < 3 { 2 } else { 3 }))
            .collect();
        std::fs::write(dir.join("history.jsonl"), history).unwrap();
    }
    // As while the sweep runs: a seed whose line is half written, a seed not begun.
    let mut first = std::fs::OpenOptions::new()
        .append(true)
        .open(sweep_dir.join("seed-1/history.jsonl"))
        .unwrap();
    std::io::Write::write_all(&mut first, br#"{"generation":6,"trials_per_"#).unwrap();
    std::fs::create_dir(sweep_dir.join("seed-4")).unwrap();
    let csv = work.path().join("summary.csv");
    let out = ok(kinevo()
        .args(["report", "--json", "--placements", "0", "--csv"])
        .arg(&csv)
        .arg(&sweep_dir)
        .output()
        .unwrap());
    let csv = std::fs::read_to_string(&csv).unwrap();
    assert_eq!(csv.lines().count(), 1 + 3 * 6, "{csv}");
    assert!(
        csv.starts_with("sweep,experiment,seed,generation,trials,best,mean,worst,dist\n"),
        "{csv}"
    );
    assert!(
        csv.contains("\nhand-made,sweep,2,5,3,0.66,0.33,0,0.5\n"),
        "{csv}"
    );
    let report: serde_json::Value = serde_json::from_str(&out).unwrap();
    let s = &report["sweeps"][0];
    assert_eq!(s["label"], "hand-made");
    let t = &s["thresholds"];
    assert_eq!(t[0]["threshold"], 0.5);
    assert_eq!(t[0]["generations"], serde_json::json!([2, 4, 3]));
    assert_eq!(t[0]["median"], 3.0);
    assert_eq!(t[1]["generations"], serde_json::json!([4, 6, 3]));
    assert_eq!(t[1]["median"], 4.0);
    assert_eq!(t[2]["generations"], serde_json::json!([6, null, null]));
    assert_eq!(t[2]["median"], serde_json::Value::Null);
    let final_best = s["final_best"]["mean"].as_f64().unwrap();
    assert!((final_best - (0.72 + 0.66 + 0.3) / 3.0).abs() < 1e-12);
    assert_eq!(s["seeds"][0]["trial_rises"], serde_json::json!([3]));

    let saved = work.path().join("report.json");
    let table = ok(kinevo()
        .args(["report", "--placements", "0", "--json-file"])
        .arg(&saved)
        .arg(&sweep_dir)
        .output()
        .unwrap());
    assert_eq!(
        std::fs::read_to_string(&saved).unwrap().trim_end(),
        out.trim_end(),
        "--json-file saves what --json prints"
    );
    assert!(table.contains("best ≥ 0.5: 3 (2–4)"), "{table}");
    assert!(table.contains("best ≥ 0.6: 4 (3–6)"), "{table}");
    assert!(
        table.contains("best ≥ 0.7: not reached (1/3 seeds did, at 6)\n"),
        "{table}"
    );
}

/// One metrics endpoint for the whole sweep: the second seed used to fail installing its own.
#[test]
fn a_sweep_serving_metrics_runs_every_seed() {
    let work = tempfile::tempdir().unwrap();
    let experiment = write_experiment(work.path());
    let run_dir = work.path().join("metrics");
    let out = ok(sweep(&experiment, &run_dir)
        .args(["--metrics", "127.0.0.1:0", "--generations", "1"])
        .output()
        .unwrap());
    assert!(out.contains("sweep finished: 2 seeds"), "{out}");
    for seed in ["seed-1", "seed-2"] {
        assert_eq!(lines(&run_dir.join(seed)), 1, "{seed}");
    }
}

#[test]
fn evaluating_a_move_run_counts_the_balls_set_down_at_the_goal_and_the_report_carries_it() {
    let work = tempfile::tempdir().unwrap();
    let experiment = work.path().join("move.toml");
    std::fs::write(
        &experiment,
        "name = \"move-sweep\"\nseed = 3\n[task]\nkind = \"move\"\nsteps = 60\ntable_off_at = 20\ntable_on_at = 50\n\
         [evolution]\nmode = \"pure\"\nparents = 2\ngenerations = 1\n\
         [evolution.trials]\ninitial = 1\nincrement = 1\nthresholds = [0.5]\n\
         [fitness]\nformula = \"0.2*dist + 0.8*move\"\n",
    )
    .unwrap();
    let sweeps = work.path().join("sweeps");
    ok(sweep(&experiment, &sweeps).output().unwrap());
    let json = ok(kinevo()
        .args(["evaluate", "--placements", "3", "--json", "--run-dir"])
        .arg(sweeps.join("seed-1"))
        .output()
        .unwrap());
    let e: serde_json::Value = serde_json::from_str(&json).unwrap();
    // An untaught network never lifts the ball: it falls when the table goes, and is not placed.
    assert_eq!(e["placed"], 0, "{e}");
    let per_trial = ok(kinevo()
        .args([
            "evaluate",
            "--placements",
            "3",
            "--json",
            "--per-trial",
            "--run-dir",
        ])
        .arg(sweeps.join("seed-1"))
        .output()
        .unwrap());
    let trials = serde_json::from_str::<serde_json::Value>(&per_trial).unwrap()["trials"].clone();
    for t in trials.as_array().unwrap() {
        assert_eq!(t["placed"], false, "{t}");
        let z = t["ball_end"][2].as_f64().unwrap();
        assert!(z < -0.0826, "the ball ended below the table top: {t}");
    }
    let text = ok(kinevo()
        .args(["evaluate", "--placements", "3", "--run-dir"])
        .arg(sweeps.join("seed-1"))
        .output()
        .unwrap());
    assert!(
        text.contains("placed       0/3 trials ended with the ball resting on the table within 3 cm of the goal"),
        "{text}"
    );
    let report = ok(kinevo()
        .args(["report", "--placements", "2", "--json"])
        .arg(&sweeps)
        .output()
        .unwrap());
    let r: serde_json::Value = serde_json::from_str(&report).unwrap();
    assert_eq!(
        r["sweeps"][0]["held_out"]["placed_fraction"]["mean"], 0.0,
        "{r}"
    );
}
