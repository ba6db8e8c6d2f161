//! End to end, the commands around a run: `kinevo run` and its presets, then `rescore`,
//! `replay` and `plot` of the finished run.
//!
//! Real `kinevo master` and `kinevo worker` processes on loopback, running a small experiment
//! (short trials, few generations) so the suite fits in minutes on 2 cores.

#![allow(clippy::unwrap_used)] // a test or an example: a panic is its failure report

mod support;

use support::{full_run, generations_done, json_lines, kinevo, write_experiment};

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

const SMALL_FORMULA: &str =
    "0.1*dist + 0.2*touch + 0.1*open_far*close_near + 0.5*grasp + 0.2*grasp_succ";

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
