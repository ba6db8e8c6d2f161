//! `kinevo teach`: the thesis's Jacobian shapes and a teaching file, a report of the
//! demonstrations and of the taught network on fresh placements, `--seed`, every DAgger round
//! and the taught network's replay pages.
//!
//! The `kinevo` binary as a user meets it: real processes, real files, real ports on loopback.

#![allow(clippy::unwrap_used)] // a test or an example: a panic is its failure report

mod support;

// Every command here runs as a user runs it, backtraces on: a mistake must still read as one line.
use support::kinevo_with_backtraces as kinevo;

#[test]
fn teach_prints_the_thesis_jacobian_shapes_and_writes_a_teaching_file() {
    let dir = tempfile::tempdir().unwrap();
    for (preset, shape) in [
        ("reach-taught", "10800 × 265"),
        ("grasp-combined-small", "32000 × 274"),
    ] {
        let out_file = dir.path().join(format!("{preset}.json"));
        let out = kinevo()
            .args(["teach", "--evaluate", "0", "--experiment", preset, "--out"])
            .arg(&out_file)
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "{preset}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(
            stdout.contains(&format!("Jacobian {shape}")),
            "{preset}: {stdout}"
        );
        let file: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&out_file).unwrap()).unwrap();
        let weights = file["kinesthetic_weights"].as_array().unwrap().len();
        assert_eq!(format!("{} × {weights}", file["jacobian_shape"][0]), shape);
        let mse: Vec<f64> = file["mse_per_iteration"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        assert!(
            mse.last().unwrap() < &(mse[0] / 10.0),
            "{preset}: LM lowered the error tenfold: {mse:?}"
        );
    }
}

/// `kinevo teach` says how the teacher fared and how the taught network does alone: one line
/// each with every component a trial measures, how many touched and how many held the ball.
#[test]
fn teach_reports_the_demonstrations_and_the_taught_network_on_fresh_placements() {
    let dir = tempfile::tempdir().unwrap();
    let out = kinevo()
        .args([
            "teach",
            "--evaluate",
            "3",
            "--experiment",
            "grasp-combined-small",
            "--out",
        ])
        .arg(dir.path().join("grasp.json"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let line = |start: &str| {
        stdout
            .lines()
            .find(|l| l.starts_with(start))
            .unwrap_or_else(|| panic!("no {start:?} line: {stdout}"))
    };
    let demonstrations = line("demonstrations (10 fitted; ");
    assert!(
        demonstrations.ends_with("held 10/10"),
        "only demonstrations that held the ball are fitted: {demonstrations}"
    );
    for l in [
        demonstrations,
        line("taught network, 3 fresh placements: "),
        line("zero-weight network, 3 fresh placements: "),
    ] {
        for name in kinevo_sim::Component::ALL
            .into_iter()
            .filter(|c| c.measured_in_trial())
            .map(|c| c.name())
            .chain(["touched", "held"])
        {
            assert!(l.contains(&format!("{name} ")), "{name} in {l}");
        }
    }
}

/// `--seed` replaces the experiment's seed; DAgger teaching prints one closed-loop line per
/// round; `--replay-html` pages the taught network's fresh placements beside the demonstrations.
#[test]
fn teach_takes_a_seed_reports_every_dagger_round_and_pages_the_taught_network() {
    let dir = tempfile::tempdir().unwrap();
    let experiment = dir.path().join("dagger.toml");
    std::fs::write(
        &experiment,
        "name = \"cli-dagger\"\nseed = 4\n[task]\nkind = \"grasp\"\n\
         [teaching]\ndemonstrations = 2\nmax_iterations = 3\n\
         [teaching.dagger]\nrounds = 2\nrollouts = 2\nlabel_every = 40\niterations = 2\n\
         [network]\nfinger_input = true\n\
         [evolution]\nmode = \"combined\"\ninit = \"zero\"\n\
         [fitness]\nformula = \"grasp\"\n",
    )
    .unwrap();
    let teach = |seed: Option<&str>, out: &str, pages: bool| {
        let mut cmd = kinevo();
        cmd.args(["teach", "--evaluate", "2", "-e"])
            .arg(&experiment)
            .arg("-o")
            .arg(dir.path().join(out));
        if let Some(seed) = seed {
            cmd.args(["--seed", seed]);
        }
        if pages {
            cmd.arg("--replay-html").arg(dir.path().join("pages"));
        }
        let out = cmd.output().unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8(out.stdout).unwrap()
    };
    let stdout = teach(None, "own.json", true);
    for round in ["DAgger round 1/2: ", "DAgger round 2/2: "] {
        let line = stdout
            .lines()
            .find(|l| l.starts_with(round))
            .unwrap_or_else(|| panic!("no {round:?} line: {stdout}"));
        assert!(
            line.contains("states labelled by the teacher")
                && line.contains("the network alone on 20 fresh placements: touched ")
                && line.contains(", held "),
            "{line}"
        );
    }
    let page = dir.path().join("pages/cli-dagger-taught.html");
    assert!(
        std::fs::metadata(&page).unwrap().len() > 100_000,
        "a page with its renderer"
    );
    let read = |f: &str| std::fs::read(dir.path().join(f)).unwrap();
    teach(Some("4"), "same.json", false);
    assert_eq!(
        read("own.json"),
        read("same.json"),
        "--seed 4 is the file's own seed"
    );
    teach(Some("5"), "other.json", false);
    assert_ne!(
        read("own.json"),
        read("other.json"),
        "another seed, other demonstrations"
    );
}
