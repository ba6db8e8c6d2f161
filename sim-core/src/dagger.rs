//! Teacher labels on the network's own states (`[teaching.dagger]`; DAgger, Ross, Gordon &
//! Bagnell, AISTATS 2011; not in the thesis).
//!
//! Demonstrations show the network only the states the teacher passes through. In closed loop
//! the taught network is a few millimetres off, reaches states it never saw a label for, and its
//! errors compound until the palm lands beside the ball with the fingers already closed. DAgger
//! asks the teacher about exactly those states: the taught network drives the robot on fresh
//! placements ([`label_rollouts`]); every few steps the world is copied as it is, the teacher
//! takes the arm in the copy — motors off, weight compensated, as in its own demonstrations — and
//! pushes it for τ steps from where it is ([`teacher_label`]); the posture the copy reaches is the
//! label of the network's inputs in that state. The network's own motion is never a target.
//!
//! A teacher asked in the middle of a task cannot rely on its own history (when it closed, where
//! it grasped), so it reads its phase from the state, from cues the network senses too: fingers
//! commanded closed with two fingertips on the ball — lift; commanded closed with the palm on the
//! ball — go on closing; anything else — open the hand and approach, over the ball first, then
//! down onto it, as [`crate::demonstration`]'s teacher does.
//!
//! Moving, the teacher that holds the ball carries it to the goal instead of lifting it in
//! place ([`carry_target`]): up first, then across, every target a smooth function of where the
//! ball is, as the approach's funnel is. It holds the ball over the goal until the table has
//! come back — a ball set down early rests in a loose grip and falls when the table goes — and
//! then sets it down there and keeps holding it: letting go, as the demonstrations do, rolled
//! the ball out of 3 cm of the goal (the teacher as a controller, `dagger_oracle`: 10 of 20
//! balls set down within 3 cm with a release, 18 of 20 without). When to set down is a matter
//! of time, which the teacher knows from the trial's step and a network only from a clock input
//! (`[network] clock_input`).

use nalgebra::Vector3;

use crate::demonstration::{
    CARRY_HEIGHT, CLOSE_STEPS, GRASP_CLOSURE, aligning_torque, palm_faces_down, posture, take_over,
    teacher_push,
};
use crate::experiment::{DaggerConfig, Experiment, TaskKind};
use crate::kinematics::{ARM_JOINTS, RIGHT_ARM};
use crate::network::{ARM_OUTPUTS, Network, arm_output_target, clock};
use crate::placement::placement_seed;
use crate::scene::Scene;
use crate::training::Dataset;
use crate::trial::run_trial_perturbed;

/// The lift: the teacher raises the ball this far above where it rests (m), as its
/// demonstrations raise the palm 10 cm from where it grasped.
const LIFT_HEIGHT: f64 = 0.10;
/// Fingers commanded at least this closed count as closing or holding.
const CLOSED: f64 = 0.5;
/// Fingertips on the ball that make a grip the teacher lifts.
const GRIP_FINGERTIPS: usize = 2;
/// Move: once the table is back, within this horizontal distance of the goal the ball is set
/// down (m).
const OVER_GOAL: f64 = 0.02;
/// Move: the carry height falls to the table over this much more distance from the goal (m).
const SET_DOWN_FUNNEL: f64 = 0.025;

/// Move: where the teacher that holds the ball takes the palm. The ball goes up to the carry
/// height and across to the goal, the horizontal move scaled by how far the ball is up, so that
/// a ball resting far from the goal is lifted straight up first rather than dragged across the
/// table. With `set_down` (the table is back) the height aimed at falls from the carry height to
/// resting over the last [`SET_DOWN_FUNNEL`] before the goal. `rest_palm` is the palm's height
/// when the ball it holds rests on the table.
fn carry_target(
    palm: &Vector3<f64>,
    ball: &Vector3<f64>,
    goal: &Vector3<f64>,
    rest_palm: f64,
    set_down: bool,
) -> Vector3<f64> {
    let to_goal = Vector3::new(goal.x - ball.x, goal.y - ball.y, 0.0);
    let d = to_goal.norm();
    let up = (ball.z - goal.z).max(0.0);
    let height = if set_down {
        CARRY_HEIGHT * ((d - OVER_GOAL) / SET_DOWN_FUNNEL).clamp(0.0, 1.0)
    } else {
        CARRY_HEIGHT
    };
    let across = if set_down && d < OVER_GOAL + SET_DOWN_FUNNEL {
        1.0
    } else {
        (up / (0.5 * CARRY_HEIGHT)).clamp(0.0, 1.0)
    };
    Vector3::new(
        palm.x + across * to_goal.x,
        palm.y + across * to_goal.y,
        rest_palm + height,
    )
}

/// `[teaching.dagger] rollout_noise`: the offsets added to a rollout's 9 arm outputs, each
/// uniform in [−amplitude, amplitude] of its joint's range and held for `hold` steps, drawn from
/// a generator of the rollout's own seed — so a rollout's noise does not depend on the thread
/// that runs it.
struct RolloutNoise {
    amplitude: f64,
    hold: u32,
    rng: rand_chacha::ChaCha8Rng,
    offsets: [f64; ARM_OUTPUTS],
}

impl RolloutNoise {
    fn new(amplitude: f64, hold: u32, rollout_seed: u64) -> Self {
        use rand::SeedableRng;
        RolloutNoise {
            amplitude,
            hold: hold.max(1),
            // XOR a constant: the noise is a stream apart from the placement drawn from the same
            // seed.
            rng: rand_chacha::ChaCha8Rng::seed_from_u64(rollout_seed ^ 0x6e6f_6973_6520_6461),
            offsets: [0.0; ARM_OUTPUTS],
        }
    }

    /// Adds step `step`'s offsets to the arm outputs, which stay in [0, 1].
    fn apply(&mut self, step: u32, outputs: &mut [f64]) {
        use rand::RngExt;
        if step.is_multiple_of(self.hold) {
            let a = self.amplitude;
            for o in &mut self.offsets {
                *o = self.rng.random_range(-a..=a);
            }
        }
        for (y, o) in outputs.iter_mut().zip(&self.offsets) {
            *y = (*y + o).clamp(0.0, 1.0);
        }
    }
}

/// Seed of rollout `index` of DAgger round `round`: placements of their own, apart from every
/// generation's, the demonstrations', the fresh evaluations' and the teaching phases'.
pub fn rollout_seed(seed: u64, round: u32, index: u32) -> u64 {
    placement_seed(placement_seed(seed, u32::MAX - 3, round), 0, index)
}

/// The labelling teacher's state in the copy of the world (its phases are
/// [`crate::phase::Phase`]'s first three).
#[derive(Clone, Copy, Debug, PartialEq)]
enum TeacherState {
    Approach,
    Close { since: u32 },
    Lift { from: f64 },
}

/// The posture (output space) the teacher takes the arm to in `tau` steps from the state of
/// `scene`, pushing `push` times as firmly as in its demonstrations, and its finger command
/// `finger_tau` steps on, run in a copy of the world; `None` when the copy's simulation blew up
/// (such a state gets no label). `step` is the trial's step the state is at (the move teacher
/// sets the ball down only once the table is back).
pub fn teacher_label(
    experiment: &Experiment,
    scene: &Scene,
    step: u32,
    tau: u32,
    finger_tau: u32,
    push: f64,
) -> Option<Vec<f64>> {
    let config = &experiment.scene;
    let moving = experiment.task.kind == TaskKind::Move;
    let r = config.ball_diameter / 2.0;
    let rest = scene.table_top() + r;
    let goal = scene.move_goal();
    let table_back = experiment.task.table_window(experiment.task.steps()).1;
    let mut s = scene.clone();
    take_over(&mut s);
    s.stop_robot();
    let contacts = s.contacts();
    let on_ball = contacts.fingertips_on_ball.iter().filter(|&&c| c).count();
    let closed = s.commanded_closure() >= CLOSED;
    let mut phase = if closed && on_ball >= GRIP_FINGERTIPS {
        s.set_finger_closure(GRASP_CLOSURE);
        TeacherState::Lift {
            from: s.palm_position().z - (s.ball_position().z - rest).max(0.0),
        }
    } else if closed && contacts.palm_on_ball {
        s.set_finger_closure(GRASP_CLOSURE);
        TeacherState::Close { since: 0 }
    } else {
        s.set_finger_closure(0.0);
        TeacherState::Approach
    };
    let mut lift_xy = [0.0; 2];
    if let TeacherState::Lift { .. } = phase {
        let p = s.palm_position();
        lift_xy = [p.x, p.y];
    }
    let mut finger = s.commanded_closure();
    let mut contacts = contacts;
    for t in 0..tau {
        let palm = s.palm_position();
        let top = s.ball_position() + Vector3::new(0.0, 0.0, r);
        let horizontal = ((palm.x - top.x).powi(2) + (palm.y - top.y).powi(2)).sqrt();
        let onto = top - Vector3::new(0.0, 0.0, 0.004);
        let target = match phase {
            TeacherState::Approach => {
                let over = horizontal < 0.015 && palm_faces_down(&s);
                if over && (contacts.palm_on_ball || palm.z - top.z < 0.003) {
                    s.set_finger_closure(GRASP_CLOSURE);
                    phase = TeacherState::Close { since: t };
                }
                // A funnel over the ball rather than the demonstrations' two steps (3 cm above
                // it, then down once centred): the height to aim at grows smoothly with the
                // palm's distance off the ball's axis, so the label is a smooth function of the
                // state, one a small network can fit.
                let lift = (2.0 * (horizontal - 0.01)).clamp(0.0, 0.03);
                onto + Vector3::new(0.0, 0.0, lift)
            }
            TeacherState::Close { since } => {
                if t - since > CLOSE_STEPS {
                    phase = TeacherState::Lift { from: palm.z };
                    lift_xy = [palm.x, palm.y];
                }
                onto
            }
            TeacherState::Lift { from } if moving => {
                let set_down = step + t >= table_back;
                carry_target(&palm, &s.ball_position(), &goal, from, set_down)
            }
            TeacherState::Lift { from } => Vector3::new(lift_xy[0], lift_xy[1], from + LIFT_HEIGHT),
        };
        if t == finger_tau {
            finger = s.commanded_closure();
        }
        // Not firmer while carrying, as the move demonstrations are: pushed twice as hard, a
        // hovering ball slips out of the grip (the teacher as a controller held 3 of 10 balls
        // through the table-off window, against 9 of 10 at the grasp's push).
        let mut force = teacher_push(&target, &palm, push * experiment.teaching.force);
        if let TeacherState::Lift { .. } = phase {
            // As in the demonstrations: the teacher carries the ball's weight with the arm's.
            force.z += config.ball_mass * 9.81;
        }
        let torque = aligning_torque(&s);
        s.push_palm(&force, &torque);
        s.step();
        if s.explosion().is_some() {
            return None;
        }
        contacts = s.contacts();
    }
    if finger_tau >= tau {
        finger = s.commanded_closure();
    }
    Some(posture(&s.arm_angles(), finger, experiment.task.kind))
}

/// Whether the state `scene` is in at trial step `step` is one of the grip's (`grip_weight`):
/// before the table goes, the ball no more than [`GRIP_BALL_RISE`] above its resting height and
/// the palm within [`GRIP_PALM_REACH`] of its surface.
fn is_grip_state(experiment: &Experiment, scene: &Scene, step: u32) -> bool {
    let r = experiment.scene.ball_diameter / 2.0;
    let ball = scene.ball_position();
    let table_off = experiment.task.table_window(experiment.task.steps()).0;
    step < table_off
        && ball.z - (scene.table_top() + r) < GRIP_BALL_RISE
        && (scene.palm_position() - ball).norm() < r + GRIP_PALM_REACH
}

/// Grip states: the ball no more than this above where it rests (m).
const GRIP_BALL_RISE: f64 = 0.01;
/// Grip states: the palm no farther than this from the ball's surface (m).
const GRIP_PALM_REACH: f64 = 0.03;

/// Times the label of the state `scene` is in at `step` enters the fit: `grip_weight` for a grip
/// state, else once.
fn label_copies(experiment: &Experiment, scene: &Scene, step: u32, dagger: &DaggerConfig) -> u32 {
    let weight = dagger.grip_weight();
    if weight > 1 && is_grip_state(experiment, scene, step) {
        weight
    } else {
        1
    }
}

/// The teacher's label of the state `scene` is in at trial step `step`, in the network's output
/// space (offsets from the encoder angles with `[network] arm_offset`).
fn label_state(
    experiment: &Experiment,
    scene: &Scene,
    step: u32,
    tau: u32,
    finger_tau: u32,
    dagger: &DaggerConfig,
) -> Option<Vec<f64>> {
    let mut label = teacher_label(experiment, scene, step, tau, finger_tau, dagger.push)?;
    relative_to_encoders(experiment.network.arm_offset, scene, &mut label);
    Some(label)
}

/// Round `round`'s labels: `network` drives the robot on `rollouts` fresh placements as in a
/// trial, and every `label_every` steps the state it reached is labelled by the teacher. The
/// rollouts run on up to `threads` threads; the pairs come in rollout order, so the result does
/// not depend on the thread count.
pub fn label_rollouts(
    experiment: &Experiment,
    network: &Network,
    round: u32,
    dagger: &DaggerConfig,
    threads: usize,
) -> Dataset {
    let tau = dagger.horizon(&experiment.teaching, experiment.task.kind);
    let finger_tau = dagger.finger_anticipation(tau);
    let every = dagger.label_every.max(1);
    let rollout = |index: u32| {
        let mut data = Dataset::default();
        let mut net = network.clone();
        let steps = experiment.task.steps();
        // The label of the state after step t pairs with the inputs sensed from that state, which
        // the observer sees with step t + 1.
        let mut pending: Option<(Vec<f64>, u32)> = None;
        let seed = rollout_seed(experiment.seed, round, index);
        let mut noise = dagger
            .rollout_noise
            .map(|amplitude| RolloutNoise::new(amplitude, tau, seed));
        run_trial_perturbed(
            experiment,
            &mut net,
            seed,
            |step, outputs| {
                if let Some(noise) = &mut noise {
                    noise.apply(step, outputs);
                }
            },
            |view| {
                if let Some((label, copies)) = pending.take() {
                    for _ in 1..copies {
                        data.inputs.push(view.network_inputs.to_vec());
                        data.targets.push(label.clone());
                    }
                    data.inputs.push(view.network_inputs.to_vec());
                    data.targets.push(label);
                }
                if (view.step + 1) % every == 0 && view.step + 1 < steps {
                    let step = view.step + 1;
                    pending = label_state(experiment, view.scene, step, tau, finger_tau, dagger)
                        .map(|label| (label, label_copies(experiment, view.scene, step, dagger)));
                }
            },
        );
        data
    };
    let n = dagger.rollouts;
    let threads = threads.clamp(1, n.max(1) as usize);
    let mut parts: Vec<(u32, Dataset)> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..threads)
            .map(|k| {
                let rollout = &rollout;
                s.spawn(move || {
                    (k as u32..n)
                        .step_by(threads)
                        .map(|i| (i, rollout(i)))
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().expect("a rollout thread panicked"))
            .collect()
    });
    parts.sort_by_key(|(i, _)| *i);
    let mut data = Dataset::default();
    for (_, part) in parts {
        data.inputs.extend(part.inputs);
        data.targets.extend(part.targets);
    }
    data
}

/// The demonstrations' own states labelled by the same teacher as the rollouts
/// (`relabel_demonstrations`): the states of every demonstration that did the task, every
/// `label_every` steps, paired as the rollouts' are. The demonstrations' labels — where the
/// teacher's arm was τ steps on, moving with the momentum of its own push — then no longer
/// disagree with the rollouts' labels, which start from an arm held still, at nearly the same
/// inputs.
pub fn label_demonstrations(experiment: &Experiment, dagger: &DaggerConfig) -> Dataset {
    use crate::demonstration::DEMONSTRATION_ATTEMPTS;
    use crate::demonstration::demonstrate_observed;
    let shape = crate::NetworkShape::of(experiment);
    let tau = dagger.horizon(&experiment.teaching, experiment.task.kind);
    let finger_tau = dagger.finger_anticipation(tau);
    let every = dagger.label_every.max(1);
    let wanted = experiment.teaching.demonstrations(experiment.task.kind);
    let mut data = Dataset::default();
    let (mut fitted, mut index) = (0, 0);
    while fitted < wanted && index < wanted.saturating_mul(DEMONSTRATION_ATTEMPTS) {
        let mut part = Dataset::default();
        let mut pending: Option<(Vec<f64>, f64, u32)> = None;
        let demo = demonstrate_observed(experiment, index, |view| {
            if let Some((label, closure, copies)) = pending.take() {
                let mut input = vec![0.0; shape.inputs];
                // The inputs of the step the label's state is sensed at.
                let now = clock(view.step, experiment.task.steps());
                shape.set_robot_inputs(view.inputs, closure, now, &mut input);
                for _ in 1..copies {
                    part.inputs.push(input.clone());
                    part.targets.push(label.clone());
                }
                part.inputs.push(input);
                part.targets.push(label);
            }
            if (view.step + 1) % every == 0 {
                let step = view.step + 1;
                pending = label_state(experiment, view.scene, step, tau, finger_tau, dagger).map(
                    |label| {
                        let copies = label_copies(experiment, view.scene, step, dagger);
                        (label, view.scene.commanded_closure(), copies)
                    },
                );
            }
        });
        if demo.succeeded {
            data.inputs.extend(part.inputs);
            data.targets.extend(part.targets);
            fitted += 1;
        }
        index += 1;
    }
    data
}

/// With `[network] arm_offset`, a posture label made the offset from the arm's encoder angles in
/// `scene` — the posture the demonstrations' targets are measured from too (`Dataset::add`), and
/// the one the network senses; a free arm's motors hold no set-point to measure from.
fn relative_to_encoders(offset: Option<f64>, scene: &Scene, label: &mut [f64]) {
    if offset.is_none() {
        return;
    }
    let now_angles = scene.arm_angles();
    for (i, v) in label.iter_mut().take(ARM_OUTPUTS).enumerate() {
        let l = &RIGHT_ARM[ARM_JOINTS[i]];
        let now = ((now_angles[i] - l.min) / (l.max - l.min)).clamp(0.0, 1.0);
        *v = arm_output_target(offset, now, *v);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::demonstration::demonstrate_observed;

    #[test]
    fn rollout_noise_holds_each_arm_offset_for_its_steps_within_the_amplitude() {
        let (a, hold) = (0.02, 30);
        let mut noise = RolloutNoise::new(a, hold, 7);
        let mut offsets = Vec::new();
        for step in 0..90 {
            // Outputs at the ends of their range stay in it; the finger output is left alone.
            let mut y = vec![0.5; ARM_OUTPUTS + 1];
            y[0] = 0.0;
            y[1] = 1.0;
            y[ARM_OUTPUTS] = 0.7;
            noise.apply(step, &mut y);
            assert!(y.iter().all(|v| (0.0..=1.0).contains(v)));
            assert_eq!(y[ARM_OUTPUTS], 0.7);
            let moved: Vec<f64> = y[2..ARM_OUTPUTS].iter().map(|v| v - 0.5).collect();
            assert!(moved.iter().all(|m| m.abs() <= a && *m != 0.0), "{moved:?}");
            offsets.push(moved);
        }
        for step in 1..90 {
            let same = offsets[step] == offsets[step - 1];
            assert_eq!(same, step % 30 != 0, "step {step}");
        }
        // Another rollout's seed, other offsets.
        let mut other = RolloutNoise::new(a, hold, 8);
        let mut y = vec![0.5; ARM_OUTPUTS];
        other.apply(0, &mut y);
        assert_ne!(
            y[2..].iter().map(|v| v - 0.5).collect::<Vec<_>>(),
            offsets[0]
        );
    }

    /// Along a grasp demonstration: no grip state at the start (the palm is far from the ball)
    /// or once the table has gone; every state with the palm on a resting ball before that is
    /// one; a lifted ball's is not.
    #[test]
    fn grip_states_are_those_with_the_palm_at_a_resting_ball_before_the_table_goes() {
        let e = Experiment::from_toml_str(
            "name = \"t\"\n[task]\nkind = \"grasp\"\n[evolution]\nmode = \"combined\"\n\
             [fitness]\nformula = \"grasp\"\n",
        )
        .unwrap();
        let off = e.task.table_window(e.task.steps()).0;
        let rest = e.scene.table_top + e.scene.ball_diameter / 2.0;
        let (mut on_ball, mut lifted) = (0, 0);
        demonstrate_observed(&e, 0, |v| {
            let grip = is_grip_state(&e, v.scene, v.step);
            let ball = v.scene.ball_position();
            if v.step == 0 || v.step >= off {
                assert!(!grip, "step {}", v.step);
            } else if v.scene.contacts().palm_on_ball && ball.z - rest < 0.005 {
                assert!(grip, "step {}: palm on a resting ball", v.step);
                on_ball += 1;
            } else if ball.z - rest > 0.02 {
                assert!(!grip, "step {}: ball {:.3} m up", v.step, ball.z - rest);
                lifted += 1;
            }
        });
        assert!(
            on_ball > 0 && lifted > 0,
            "on the ball {on_ball}, lifted {lifted}"
        );
    }
}
