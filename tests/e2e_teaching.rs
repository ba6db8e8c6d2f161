//! End to end, teaching in the master: DAgger before the first generation and teaching phases
//! alternating with evolution give the same teaching file and history with one worker or two,
//! and after the master is killed and resumed.
//!
//! Real `kinevo master` and `kinevo worker` processes on loopback, running a small experiment
//! (short trials, few generations) so the suite fits in minutes on 2 cores.

#![allow(clippy::unwrap_used)] // a test or an example: a panic is its failure report

mod support;

use std::path::Path;
use std::time::Duration;

use support::{
    Processes, full_run_of, generations_done, master_addr, start_master, start_worker, wait_exit,
    wait_until,
};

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
    let one_dir = same_teaching_and_history_with_one_worker_or_two_and_after_a_resume(DAGGER);
    let file: serde_json::Value =
        serde_json::from_slice(&std::fs::read(one_dir.path().join("run/teaching.json")).unwrap())
            .unwrap();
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
}

/// DAgger with a wider kinesthetic group fitted by Adam (`[teaching] fitter = "adam"`): the
/// shuffled batches come from the experiment's seed, so the teaching file and the history are
/// the same with one worker or two and after a resume.
const ADAM: &str = "name = \"e2e-adam\"\nseed = 5\n[task]\nkind = \"grasp\"\n\
                    [teaching]\ndemonstrations = 2\nfitter = \"adam\"\n\
                    [teaching.adam]\nepochs = 20\nround_epochs = 5\n\
                    [teaching.dagger]\nrounds = 1\nrollouts = 2\nlabel_every = 40\n\
                    horizon = 30\nfinger_anticipation = 0\n\
                    [network]\nfinger_input = true\nkinesthetic_hidden = 24\n\
                    [evolution]\nmode = \"combined\"\ninit = \"zero\"\nparents = 3\ngenerations = 4\n\
                    [evolution.trials]\ninitial = 2\nthresholds = []\n\
                    [fitness]\nformula = \"0.1*dist + 0.5*grasp + 0.2*grasp_succ\"\n";

#[test]
fn adam_teaching_gives_the_same_teaching_file_and_history_with_one_worker_or_two_and_after_a_resume()
 {
    let one_dir = same_teaching_and_history_with_one_worker_or_two_and_after_a_resume(ADAM);
    let file: serde_json::Value =
        serde_json::from_slice(&std::fs::read(one_dir.path().join("run/teaching.json")).unwrap())
            .unwrap();
    assert_eq!(file["shape"]["kinesthetic_hidden"], 24);
    // The first fit's 20 epochs, each with its error.
    assert_eq!(file["mse_per_iteration"].as_array().unwrap().len(), 21);
    let weights = file["kinesthetic_weights"].as_array().unwrap();
    assert_eq!(weights.len(), 24 * 24 + 24 * 10 + 10);
}

/// Runs `experiment` with one worker and with two, and once more with the master killed after
/// two generations and resumed; asserts that the three give the same history and teaching file,
/// and returns the one-worker run's directory.
fn same_teaching_and_history_with_one_worker_or_two_and_after_a_resume(
    experiment: &str,
) -> tempfile::TempDir {
    let (one_dir, one) = full_run_of(experiment, 1);
    let teaching = |dir: &Path| std::fs::read(dir.join("run/teaching.json")).unwrap();
    let (two_dir, two) = full_run_of(experiment, 2);
    assert!(one == two, "1 and 2 workers gave different histories");
    assert_eq!(teaching(one_dir.path()), teaching(two_dir.path()));

    // The master killed after two generations, resumed: the same history.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("experiment.toml");
    std::fs::write(&path, experiment).unwrap();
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
    one_dir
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

/// The move task taught by DAgger with the clock input (`[network] clock_input`), the best round
/// kept by its score on 3 placements (`score_placements`), the demonstrations relabelled and the
/// grip's labels fitted twice (`grip_weight`): the teacher reads the trial's step, the network
/// its clock; the teaching file and the history are the same with one worker or two and after a
/// resume.
const MOVE: &str = "name = \"e2e-move\"\nseed = 5\n[task]\nkind = \"move\"\n\
                    [teaching]\ndemonstrations = 2\nfitter = \"adam\"\n\
                    [teaching.adam]\nepochs = 20\nround_epochs = 5\n\
                    [teaching.dagger]\nrounds = 1\nrollouts = 2\nlabel_every = 40\n\
                    horizon = 30\nfinger_anticipation = 10\nkeep = \"best\"\nscore_placements = 3\ngrip_weight = 2\nrelabel_demonstrations = true\n\
                    [network]\nfinger_input = true\nclock_input = true\n\
                    [evolution]\nmode = \"combined\"\ninit = \"zero\"\nparents = 3\ngenerations = 4\n\
                    [evolution.trials]\ninitial = 2\nthresholds = []\n\
                    [fitness]\nformula = \"0.1*dist + 0.3*grasp + 0.2*grasp_succ + 0.5*move\"\n";

#[test]
fn move_teaching_with_the_clock_gives_the_same_teaching_file_and_history_with_one_worker_or_two_and_after_a_resume()
 {
    let dir = same_teaching_and_history_with_one_worker_or_two_and_after_a_resume(MOVE);
    let file: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("run/teaching.json")).unwrap())
            .unwrap();
    assert_eq!(file["shape"]["clock_input"], true, "{}", file["shape"]);
}

/// The move task's levers beyond the thesis for its teaching and evolution: noise in the DAgger
/// rollouts (`rollout_noise`), the fit's outputs weighted by their labels' spread
/// (`output_weights = "spread"`), small mutations that move a tenth of the genes (`[evolution.small]
/// rate`), parents ranked by all their trials (`parent_fitness = "lifetime"`, whose lifetimes
/// the resume must find in the checkpoint) and the best named by its lower bound (`best =
/// "lower_bound"`): the teaching file and the history are the same with one worker or two and
/// after a resume.
const MOVE_BEYOND: &str = "name = \"e2e-move-beyond\"\nseed = 5\n[task]\nkind = \"move\"\n\
                    [teaching]\ndemonstrations = 2\nfitter = \"adam\"\n\
                    [teaching.adam]\nepochs = 20\nround_epochs = 5\noutput_weights = \"spread\"\n\
                    [teaching.dagger]\nrounds = 1\nrollouts = 2\nlabel_every = 40\n\
                    horizon = 30\nfinger_anticipation = 10\nkeep = \"best\"\nscore_placements = 3\ngrip_weight = 2\nrelabel_demonstrations = true\nrollout_noise = 0.02\n\
                    [network]\nfinger_input = true\nclock_input = true\n\
                    [evolution]\nmode = \"combined\"\ninit = \"zero\"\ngene_map = \"centred\"\nmutation = \"small\"\nparent_fitness = \"lifetime\"\nbest = \"lower_bound\"\nparents = 3\ngenerations = 4\n\
                    [evolution.small]\nstep = 1\nrate = 0.1\n\
                    [evolution.trials]\ninitial = 2\nthresholds = []\n\
                    [fitness]\nformula = \"0.1*dist + 0.3*grasp + 0.2*grasp_succ + 0.5*move\"\n";

#[test]
fn rollout_noise_sparse_mutations_lifetime_fitness_and_the_lower_bound_give_the_same_teaching_file_and_history_with_one_worker_or_two_and_after_a_resume()
 {
    // Lifetime fitness with the best picked by its lower bound, then selection by the bound (plain
    // lifetime fitness is covered by the restore unit test of the evolution).
    let by_bound = MOVE_BEYOND.replace(
        "parent_fitness = \"lifetime\"\nbest = \"lower_bound\"\n",
        "parent_fitness = \"lower_bound\"\n",
    );
    assert_ne!(by_bound, MOVE_BEYOND);
    for experiment in [MOVE_BEYOND, by_bound.as_str()] {
        let dir = same_teaching_and_history_with_one_worker_or_two_and_after_a_resume(experiment);
        // The history says what selection ranked each individual by.
        let history = std::fs::read_to_string(dir.path().join("run/history.jsonl")).unwrap();
        let last: serde_json::Value =
            serde_json::from_str(history.lines().last().unwrap()).unwrap();
        assert!(
            last["individuals"]
                .as_array()
                .unwrap()
                .iter()
                .all(|i| i["lifetime_fitness"].is_f64() && i["lower_bound"].is_f64())
        );
    }
}
