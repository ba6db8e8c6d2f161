//! Whole trials: determinism, robustness against random networks, the input vector, forces.

#![allow(clippy::unwrap_used)] // a test or an example: a panic is its failure report

use kinevo_sim::components::Component;
use kinevo_sim::experiment::SceneConfig;
use kinevo_sim::kinematics::HOME_POSTURE;
use kinevo_sim::network::{Network, SENSOR_INPUTS};
use kinevo_sim::scene::Scene;
use kinevo_sim::trial::{run_trial, run_trial_observed, run_trial_to_end};
use kinevo_sim::{Experiment, NetworkShape};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn experiment(kind: &str, steps: u32) -> Experiment {
    let timing = match kind {
        "grasp" => format!("steps = {steps}\ntable_off_steps = {}\n", steps / 4),
        "move" => format!(
            "steps = {steps}\ntable_off_at = {}\ntable_on_at = {}\n",
            steps / 2,
            steps / 2 + steps / 10
        ),
        _ => format!("steps = {steps}\n"),
    };
    Experiment::from_toml_str(&format!(
        "name = \"t\"\n[task]\nkind = \"{kind}\"\n{timing}[evolution]\nmode = \"pure\"\n[fitness]\nformula = \"dist\"\n"
    ))
    .unwrap()
}

fn random_network(e: &Experiment, rng: &mut ChaCha8Rng) -> Network {
    let shape = NetworkShape::of(e);
    let genes: Vec<u8> = (0..shape.genetic_weights()).map(|_| rng.random()).collect();
    Network::from_genes(shape, vec![], &genes).unwrap()
}

fn bits(o: &kinevo_sim::trial::TrialOutcome) -> Vec<u64> {
    o.components
        .as_slice()
        .iter()
        .map(|v| v.to_bits())
        .collect()
}

#[test]
fn the_same_trial_gives_identical_bits_twice_and_on_two_threads() {
    let e = experiment("grasp", 120);
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let net = random_network(&e, &mut rng);
    let first = run_trial(&e, &mut net.clone(), 77);
    let second = run_trial(&e, &mut net.clone(), 77);
    assert_eq!(bits(&first), bits(&second));
    let threads: Vec<_> = (0..2)
        .map(|_| {
            let (e, mut net) = (e.clone(), net.clone());
            std::thread::spawn(move || run_trial(&e, &mut net, 77))
        })
        .collect();
    for t in threads {
        assert_eq!(bits(&t.join().unwrap()), bits(&first));
    }
    assert_ne!(
        bits(&run_trial(&e, &mut net.clone(), 78)),
        bits(&first),
        "another placement differs"
    );
}

#[test]
fn a_thousand_random_networks_never_panic_or_leak_nan() {
    let mut rng = ChaCha8Rng::seed_from_u64(2024);
    let kinds = ["reach", "grasp", "move"];
    let mut failed = 0;
    for i in 0..1000 {
        let e = experiment(kinds[i % 3], 30);
        let mut net = random_network(&e, &mut rng);
        let outcome = run_trial(&e, &mut net, rng.random());
        assert!(
            outcome.components.as_slice().iter().all(|v| v.is_finite()),
            "trial {i}: {outcome:?}"
        );
        for c in Component::ALL {
            let v = outcome.components.get(c);
            assert!((0.0..=1.0).contains(&v), "trial {i}: {c} = {v}");
        }
        failed += usize::from(outcome.failure.is_some());
    }
    // Failures are flagged, not hidden; they must stay rare for random networks.
    assert!(failed < 50, "{failed} of 1000 random trials exploded");
}

#[test]
fn inputs_are_in_the_unit_interval_and_touch_inputs_follow_contacts() {
    let e = experiment("grasp", 150);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    // Random networks until one touches something: the touch inputs must be seen switching on.
    let mut touched = 0;
    for placement in 0..20 {
        let mut net = random_network(&e, &mut rng);
        let mut steps = 0;
        let mut previous: Option<kinevo_sim::scene::Contacts> = None;
        run_trial_observed(&e, &mut net, placement, |view| {
            steps += 1;
            assert_eq!(view.inputs.len(), SENSOR_INPUTS);
            assert!(
                view.inputs.iter().all(|x| (0.0..=1.0).contains(x)),
                "step {}: {:?}",
                view.step,
                view.inputs
            );
            // The inputs of a step are what the hand felt after the step before.
            if let Some(c) = previous {
                for k in 0..4 {
                    assert_eq!(view.inputs[13 + k], f64::from(u8::from(c.palm_patches[k])));
                }
                for k in 0..5 {
                    assert_eq!(view.inputs[17 + k], f64::from(u8::from(c.fingertips[k])));
                }
                touched += usize::from(c.palm_patches.iter().chain(&c.fingertips).any(|&t| t));
            }
            previous = Some(view.scene.contacts());
            assert!(view.outputs.iter().all(|y| (0.0..=1.0).contains(y)));
        });
        assert_eq!(steps, 150);
        if touched > 0 {
            break;
        }
    }
    assert!(
        touched > 0,
        "no random network touched anything in 20 trials"
    );
}

#[test]
fn a_resting_ball_presses_on_the_table_with_its_weight() {
    let config = SceneConfig::default();
    let mut scene = Scene::new(&config, &HOME_POSTURE, [-0.35, 0.1]);
    for _ in 0..100 {
        scene.step();
    }
    let f = scene.ball_support_force();
    let weight = config.ball_mass * 9.81;
    assert!(
        (f - weight).abs() < 0.05 * weight,
        "support {f} N vs weight {weight} N"
    );
    let b = scene.ball_position();
    assert!(
        (b.z - (config.table_top + 0.035)).abs() < 0.005,
        "the ball rests on the table: {b:?}"
    );
}

#[test]
fn with_the_table_off_an_untouched_ball_falls_to_the_floor() {
    let config = SceneConfig::default();
    let mut scene = Scene::new(&config, &HOME_POSTURE, [-0.35, 0.1]);
    scene.set_table(false);
    for _ in 0..150 {
        scene.step();
    }
    assert!(scene.ball_position().z < config.table_top - 0.3);
}

#[test]
fn a_move_ball_resting_at_the_goal_is_placed_and_one_elsewhere_or_fallen_is_not() {
    // A ball placed at (dx, dy) from the goal, a trial of `steps` steps, the table away from
    // step `off` on: where does the ball end, and does it count as set down?
    let end = |dx: f64, dy: f64, steps: u32, off: u32| {
        let mut e = experiment("move", steps);
        e.task.table_off_at = Some(off);
        e.task.table_on_at = Some(steps);
        let [gx, gy] = e.scene.move_goal;
        let (x, y) = (gx + dx, gy + dy);
        e.scene.areas = [[x - 1e-4, x + 1e-4, y - 1e-4, y + 1e-4]; 4];
        let shape = NetworkShape::of(&e);
        let mut net =
            Network::from_genes(shape, vec![], &vec![128; shape.genetic_weights()]).unwrap();
        run_trial_to_end(&e, &mut net, 5).1
    };
    let at_goal = end(0.0, 0.0, 10, 10);
    assert!(at_goal.placed, "{at_goal:?}");
    assert!(end(0.02, 0.0, 10, 10).placed, "2 cm off is within 3 cm");
    let off = end(0.0, 0.05, 10, 10);
    assert!(!off.placed, "5 cm from the goal: {off:?}");
    let fallen = end(0.0, 0.0, 60, 5);
    assert!(
        !fallen.placed && fallen.ball.z < SceneConfig::default().table_top,
        "{fallen:?}"
    );
}

#[test]
fn a_freed_arm_yields_to_gravity_and_its_motors_hold_it_again() {
    let config = SceneConfig::default();
    let mut scene = Scene::new(&config, &HOME_POSTURE, [-0.35, 0.1]);
    for _ in 0..50 {
        scene.step();
    }
    let held = scene.palm_position();
    for _ in 0..50 {
        scene.step();
    }
    assert!(
        (scene.palm_position() - held).norm() < 0.01,
        "motors hold the home pose"
    );
    scene.set_arm_free(true);
    for _ in 0..30 {
        scene.step();
    }
    let fallen = scene.palm_position();
    assert!(
        held.z - fallen.z > 0.02,
        "a free arm falls: {held:?} -> {fallen:?}"
    );
    scene.set_arm_free(false);
    for _ in 0..20 {
        scene.step();
    }
    let caught = scene.palm_position();
    for _ in 0..50 {
        scene.step();
    }
    assert!(
        (scene.palm_position() - caught).norm() < 0.01,
        "motors hold where the arm was caught"
    );
}

/// Not a test of behaviour: the physics step alone, without sensors or network.
#[test]
#[ignore]
fn physics_floor() {
    let config = SceneConfig::default();
    let mut scene = Scene::new(&config, &HOME_POSTURE, [-0.35, 0.1]);
    let t = std::time::Instant::now();
    for i in 0..2000 {
        let mut q = HOME_POSTURE;
        q[2] += 0.3 * (i as f64 * 0.01).sin();
        scene.set_arm_targets(&q);
        scene.set_finger_closure(0.5 + 0.5 * (i as f64 * 0.02).sin());
        scene.step();
    }
    let step = t.elapsed().as_secs_f64() / 2000.0 * 1e6;
    let t = std::time::Instant::now();
    for _ in 0..2000 {
        std::hint::black_box(scene.contacts());
        std::hint::black_box(scene.finger_extension());
        std::hint::black_box(scene.arm_angles());
    }
    let reads = t.elapsed().as_secs_f64() / 2000.0 * 1e6;
    println!("physics {step:.1} us/step, contact+extension+angles {reads:.1} us");
}

/// Not a test of behaviour: what building a scene costs, against a trial.
#[test]
#[ignore]
fn scene_build_cost() {
    let config = SceneConfig::default();
    let t = std::time::Instant::now();
    for i in 0..200 {
        std::hint::black_box(Scene::new(
            &config,
            &HOME_POSTURE,
            [-0.35, 0.1 + f64::from(i) * 1e-4],
        ));
    }
    println!(
        "Scene::new {:.0} us",
        t.elapsed().as_secs_f64() / 200.0 * 1e6
    );
}

/// Recurrent phase units (`network.phase_units`): the network's phase outputs of step t are its
/// extra inputs at step t + 1; at the first step it is given phase 0's code (approach).
#[test]
fn phase_outputs_are_fed_back_as_inputs_one_step_later() {
    use kinevo_sim::phase::{PHASE_OFF, phase_code};
    let mut e = experiment("grasp", 40);
    e.network.phase_units = 3;
    let shape = NetworkShape::of(&e);
    assert_eq!(
        (shape.inputs, shape.outputs, shape.control_outputs()),
        (SENSOR_INPUTS + 3, 13, 10)
    );
    let mut net = random_network(&e, &mut ChaCha8Rng::seed_from_u64(4));
    let mut steps: Vec<(Vec<f64>, Vec<f64>)> = Vec::new();
    run_trial_observed(&e, &mut net, 1, |v| {
        steps.push((v.fed_back.to_vec(), v.outputs.to_vec()));
    });
    assert_eq!(steps.len(), 40);
    let mut start = vec![0.0; 3];
    phase_code(3, 0, &mut start);
    assert_eq!(start, vec![PHASE_OFF; 3], "approach: every unit off");
    assert_eq!(steps[0].0, start);
    for t in 1..steps.len() {
        assert_eq!(steps[t].0, steps[t - 1].1[10..], "step {t}");
    }
    // The phase inputs matter: the same network given a constant phase input acts otherwise.
    let distinct = steps.windows(2).any(|w| w[0].0 != w[1].0);
    assert!(distinct, "the phase outputs change over the trial");
}
