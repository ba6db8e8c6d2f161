//! Teacher labels on the network's own states (`[teaching.dagger]`) and the finger input.

#![allow(clippy::unwrap_used)] // a test or an example: a panic is its failure report

use kinevo_sim::dagger::{label_rollouts, teacher_label};
use kinevo_sim::kinematics::HOME_POSTURE;
use kinevo_sim::network::{Network, SENSOR_INPUTS};
use kinevo_sim::scene::Scene;
use kinevo_sim::teaching::{demonstration_set, teach};
use kinevo_sim::trial::placement;
use kinevo_sim::{Experiment, NetworkShape};

/// Grasping with few, short demonstrations and rollouts, so that the test is quick.
const GRASP: &str = "name = \"dagger\"\nseed = 5\n[task]\nkind = \"grasp\"\n\
                     [teaching]\ndemonstrations = 2\nmax_iterations = 4\n\
                     [teaching.dagger]\nrounds = 2\nrollouts = 2\nlabel_every = 40\n\
                     iterations = 3\nhorizon = 30\nfinger_anticipation = 0\n\
                     [network]\nfinger_input = true\n\
                     [evolution]\nmode = \"combined\"\ninit = \"zero\"\n\
                     [fitness]\nformula = \"grasp\"\n";

#[test]
fn a_copy_of_the_scene_runs_on_exactly_as_the_original_would() {
    let e = Experiment::from_toml_str(GRASP).unwrap();
    let mut scene = Scene::new(&e.scene, &HOME_POSTURE, placement(&e.scene, 11));
    let mut q = HOME_POSTURE;
    q[3] += 0.3;
    for _ in 0..30 {
        scene.set_arm_targets(&q);
        scene.step();
    }
    let mut copy = scene.clone();
    for _ in 0..40 {
        scene.set_arm_targets(&q);
        scene.step();
        copy.set_arm_targets(&q);
        copy.step();
    }
    assert_eq!(scene.arm_angles(), copy.arm_angles());
    assert_eq!(scene.ball_position(), copy.ball_position());
}

#[test]
fn the_teacher_asked_at_home_takes_the_arm_towards_the_ball_with_open_fingers() {
    let e = Experiment::from_toml_str(GRASP).unwrap();
    let xy = placement(&e.scene, 11);
    let scene = Scene::new(&e.scene, &HOME_POSTURE, xy);
    let before = (scene.palm_position() - scene.ball_position()).norm();
    let angles = scene.arm_angles();
    let label = teacher_label(&e, &scene, 0, 30, 0, 1.0).expect("the copy ran");
    assert_eq!(label.len(), 10);
    assert_eq!(label[9], 0.0, "the hand stays open far from the ball");
    // Asking does not move the robot: the teacher acts in a copy of the world.
    assert_eq!(scene.arm_angles(), angles);
    // The arm sent to the label comes nearer the ball.
    let mut driven = Scene::new(&e.scene, &HOME_POSTURE, xy);
    let mut q = [0.0; kinevo_sim::kinematics::ARM_DOF];
    let targets = kinevo_sim::network::arm_set_points(None, &label, &q);
    q.copy_from_slice(&targets);
    for _ in 0..60 {
        driven.set_arm_targets(&q);
        driven.step();
    }
    let after = (driven.palm_position() - driven.ball_position()).norm();
    assert!(after < before - 0.03, "{before} → {after}");
}

#[test]
fn rollout_labels_carry_the_finger_input_and_do_not_depend_on_the_thread_count_noise_or_none() {
    let e = Experiment::from_toml_str(GRASP).unwrap();
    let shape = NetworkShape::of(&e);
    assert_eq!(shape.inputs, SENSOR_INPUTS + 1);
    let taught = teach(
        &Experiment::from_toml_str(&GRASP.replace("rounds = 2", "rounds = 1")).unwrap(),
        |_| {},
    )
    .unwrap();
    let net = Network::new(
        shape,
        taught.file.kinesthetic_weights,
        vec![0.0; shape.genetic_weights()],
    )
    .unwrap();
    let dagger = e.teaching.dagger.as_ref().unwrap();
    let one = label_rollouts(&e, &net, 0, dagger, 1);
    // The label of the state after step t pairs with what the network sensed in that state, at
    // step t + 1, and its finger input is the command it gave at step t.
    let mut sensed = Vec::new();
    let mut commands = Vec::new();
    kinevo_sim::trial::run_trial_observed(
        &e,
        &mut net.clone(),
        kinevo_sim::dagger::rollout_seed(e.seed, 0, 0),
        |v| {
            sensed.push(v.network_inputs.to_vec());
            commands.push(v.outputs[9]);
        },
    );
    for (k, step) in (40..320).step_by(40).enumerate() {
        assert_eq!(
            one.inputs[k], sensed[step],
            "label {k} pairs with step {step}"
        );
        assert_eq!(one.inputs[k][SENSOR_INPUTS], commands[step - 1]);
    }
    let two = label_rollouts(&e, &net, 0, dagger, 2);
    assert_eq!(one, two);
    // 320 steps, a label every 40: states 40, 80, …, 280 of each rollout.
    assert_eq!(one.len(), 2 * 7);
    assert!(one.inputs.iter().all(|x| x.len() == shape.inputs));
    assert!(one.targets.iter().all(|y| y.len() == shape.outputs));
    // Another round labels other placements.
    assert_ne!(label_rollouts(&e, &net, 1, dagger, 2), one);

    // Noise in the rollouts moves the arm off the network's path, so other states are labelled;
    // the noise is the rollout's own, so the labels still do not depend on the thread count.
    let mut noisy = dagger.clone();
    noisy.rollout_noise = Some(0.02);
    let shaken = label_rollouts(&e, &net, 0, &noisy, 1);
    assert_eq!(shaken, label_rollouts(&e, &net, 0, &noisy, 2));
    assert_eq!(shaken.len(), one.len());
    // The arm's inputs (proprioception, indices 4–12) of the first labelled state, 40 steps in.
    assert_ne!(shaken.inputs[0][4..13], one.inputs[0][4..13]);
}

#[test]
fn dagger_teaching_adds_the_rounds_labels_and_gives_the_same_file_twice() {
    let e = Experiment::from_toml_str(GRASP).unwrap();
    let base = demonstration_set(&e, |_| {}).unwrap().data.len();
    let mut rounds = Vec::new();
    let taught = teach(&e, |p| {
        if let kinevo_sim::teaching::TeachingProgress::Round {
            round, closed_loop, ..
        } = p
        {
            rounds.push((round, closed_loop.trials));
        }
    })
    .unwrap();
    assert_eq!(
        rounds,
        vec![(1, 20), (2, 20)],
        "a closed-loop score after every round"
    );
    let file = &taught.file;
    assert_eq!(file.dagger_rounds.len(), 2);
    assert_eq!(file.dagger_rounds[0].pairs, base + 14);
    assert_eq!(file.dagger_rounds[1].pairs, base + 28);
    assert_eq!(file.dataset_pairs, base + 28);
    assert_eq!(
        file.jacobian_shape,
        [(base + 28) * 10, file.kinesthetic_weights.len()]
    );
    let again = teach(&e, |_| {}).unwrap().file;
    assert_eq!(
        serde_json::to_string(file).unwrap(),
        serde_json::to_string(&again).unwrap(),
        "same experiment, same teaching file bytes"
    );
}

#[test]
fn keep_best_ends_with_the_round_that_did_best_in_closed_loop() {
    // Scored on 6 placements a round (`score_placements`) rather than the default 20.
    let text = GRASP.replace(
        "finger_anticipation = 0\n",
        "finger_anticipation = 0\nkeep = \"best\"\nscore_placements = 6\n",
    );
    let e = Experiment::from_toml_str(&text).unwrap();
    let mut scores = Vec::new();
    let taught = teach(&e, |p| {
        if let kinevo_sim::teaching::TeachingProgress::Round {
            round, closed_loop, ..
        } = p
        {
            assert_eq!(
                closed_loop.trials, 6,
                "round {round} scored on 6 placements"
            );
            let grasp = closed_loop.means().get(kinevo_sim::Component::Grasp);
            scores.push((round, closed_loop.held, grasp));
        }
    })
    .unwrap();
    // The best by held, then mean grasp, ties to the later round.
    let expected = scores
        .iter()
        .fold(None::<(u32, u32, f64)>, |best, &(r, h, g)| match best {
            Some((_, bh, bg)) if h < bh || (h == bh && g < bg) => best,
            _ => Some((r, h, g)),
        })
        .unwrap();
    assert_eq!(taught.file.kept_round, Some(expected.0));
    // The weights kept are that round's network: it scores as that round did.
    let placements = e.teaching.dagger.as_ref().unwrap().score_placements();
    assert_eq!(placements, 6);
    // On one thread, where teaching scored on every core: the same summary.
    let again =
        kinevo_sim::teaching::evaluate_network(&e, &taught.file.kinesthetic_weights, placements, 1);
    assert_eq!(again.held, expected.1);
    assert_eq!(again.means().get(kinevo_sim::Component::Grasp), expected.2);
    // Without the option, no round is named and the file is the last round's.
    let last = teach(&Experiment::from_toml_str(GRASP).unwrap(), |_| {}).unwrap();
    assert_eq!(last.file.kept_round, None);
}

#[test]
fn move_labels_carry_the_clock_and_the_teacher_holds_the_ball_up_until_the_table_is_back() {
    let e = Experiment::from_toml_str(
        &GRASP
            .replace("kind = \"grasp\"", "kind = \"move\"")
            .replace(
                "finger_input = true\n",
                "finger_input = true\nclock_input = true\n",
            ),
    )
    .unwrap();
    let shape = NetworkShape::of(&e);
    assert_eq!(shape.inputs, SENSOR_INPUTS + 2);
    let net = Network::new(
        shape,
        vec![0.0; shape.kinesthetic_weights()],
        vec![0.0; shape.genetic_weights()],
    )
    .unwrap();
    let dagger = e.teaching.dagger.as_ref().unwrap();
    let one = label_rollouts(&e, &net, 0, dagger, 1);
    assert_eq!(one, label_rollouts(&e, &net, 0, dagger, 2));
    // A label every 40 steps, each paired with the inputs sensed there, whose clock is the step
    // over the task's length (370); an untaught network's ball falls when the table goes at 200,
    // and the trial stops at 220: states 40, 80, …, 200 of each rollout.
    assert_eq!(one.len(), 2 * 5);
    for (k, x) in one.inputs.iter().take(5).enumerate() {
        let step = 40 * (k as u32 + 1);
        assert_eq!(x[SENSOR_INPUTS + 1], kinevo_sim::network::clock(step, 370));
    }

    // The teacher as a controller (asked every 4 steps, the arm sent to its label) takes the
    // ball up and over the goal by step 200; asked there, it holds the ball up if the table is
    // not back yet, and sets it down once it is.
    let mut scene = Scene::new(&e.scene, &HOME_POSTURE, placement(&e.scene, 11));
    let mut label = vec![0.0; 10];
    for t in 0..200 {
        if t % 4 == 0 {
            label = teacher_label(&e, &scene, t, 30, 10, 1.0).unwrap_or(label);
        }
        let q = kinevo_sim::network::arm_set_points(None, &label, &scene.arm_angles());
        scene.set_arm_targets(&q);
        scene.set_finger_closure(label[9]);
        scene.step();
    }
    let (ball, goal) = (scene.ball_position(), scene.move_goal());
    assert!(
        ball.z - goal.z > 0.02 && (ball.xy() - goal.xy()).norm() < 0.02,
        "carried over the goal: {:?}",
        ball - goal
    );
    let lifted = scene;
    let height_after = |step: u32| {
        let label = teacher_label(&e, &lifted, step, 30, 10, 1.0).unwrap();
        let mut s = lifted.clone();
        let q = kinevo_sim::network::arm_set_points(None, &label, &s.arm_angles());
        for _ in 0..40 {
            s.set_arm_targets(&q);
            s.set_finger_closure(label[9]);
            s.step();
        }
        (label[9], s.ball_position().z - s.move_goal().z)
    };
    let (closed_before, up_before) = height_after(100);
    let (closed_after, up_after) = height_after(240);
    assert!(
        closed_before > 0.5 && closed_after > 0.5,
        "the hand keeps holding the ball"
    );
    assert!(
        up_before > 0.02,
        "held up before the table is back: {up_before}"
    );
    assert!(
        up_after < up_before - 0.01,
        "set down after: {up_after} against {up_before}"
    );
}

/// `grip_weight = 3`: the labels of the grip's states (ball resting, palm within 3 cm of it,
/// before the table goes) enter the fit three times, every other label once — the same labels
/// as without it, in the same order.
#[test]
fn grip_weight_repeats_the_grip_labels_and_only_those() {
    let text = GRASP.replace("label_every = 40\n", "label_every = 8\n");
    let once = Experiment::from_toml_str(&text).unwrap();
    let thrice =
        Experiment::from_toml_str(&text.replace("rounds = 2\n", "rounds = 2\ngrip_weight = 3\n"))
            .unwrap();
    let a = kinevo_sim::dagger::label_demonstrations(&once, once.teaching.dagger.as_ref().unwrap());
    let b =
        kinevo_sim::dagger::label_demonstrations(&thrice, thrice.teaching.dagger.as_ref().unwrap());
    let repeated = b.len() - a.len();
    assert!(
        repeated > 0,
        "the demonstrations grip the ball: some labels repeat"
    );
    assert_eq!(repeated % 2, 0, "a grip label enters 3 times: 2 more each");
    assert!(repeated / 2 < a.len() / 2, "most labels are not the grip's");
    // Without the repeats, the same pairs in the same order.
    let mut collapsed = Vec::new();
    for (x, y) in b.inputs.iter().zip(&b.targets) {
        if collapsed.last() != Some(&(x, y)) {
            collapsed.push((x, y));
        }
    }
    let plain: Vec<_> = a.inputs.iter().zip(&a.targets).collect();
    assert_eq!(collapsed, plain);
    // None is from the start: the palm starts far from the ball.
    let first_repeat = (1..b.len())
        .find(|&i| b.inputs[i] == b.inputs[i - 1])
        .unwrap();
    assert!(
        first_repeat > 1,
        "first repeat at pair {first_repeat} of {}, {} repeated",
        a.len(),
        repeated / 2
    );
}
