//! Kinesthetic demonstrations (docs/algorithm.md#demonstrations, thesis §4.3.1, §4.6.1, §4.7.1): an
//! invisible teacher pushes the palm while the arm and torso motors are off, and every step the 22
//! inputs and the controlled joint positions are recorded.
//!
//! The teacher compensates the robot's weight (gravity off for robot bodies) and the joints keep
//! some viscous damping, so the push alone moves the arm, as a person's hand moves the compliant
//! iCub. The push is `f = k·(t − p)/|t − p|` towards a target point `t` near the ball (within
//! 2 cm it falls off linearly, so the palm settles instead of hammering), optionally plus
//! `[0, 1, 0]·sin(π t / 40)`. The teacher's other hand keeps the palm facing down with the
//! fingers forward — a small aligning torque — as a person holds the robot's hand.

use nalgebra::Vector3;

use crate::components::{Component, FitnessComponents};
use crate::experiment::{Experiment, TaskKind};
use crate::kinematics::{ARM_DOF, ARM_JOINTS, HOME_POSTURE, RIGHT_ARM};
use crate::network::{ARM_OUTPUTS, Network, SENSOR_INPUTS, arm_set_points, clock};
use crate::phase::{Phase, phase_code};
use crate::placement::placement_seed;
use crate::scene::Scene;
use crate::sensors::{Neck, Reading, sense};
use crate::trial::{TaskScore, placement};

/// Joint damping while the arm is free, N·m·s/rad.
const JOINT_DAMPING: f64 = 1.5;
/// The aligning torque's stiffness (N·m per rad) and damping (N·m·s/rad). The damping holds the
/// hand's rotation, which carries the wrist joints' armature: with 0.2 the palm swung past
/// palm-down and 3 of 16 move demonstrations missed the goal; with 0.6 none do.
const ALIGN_STIFFNESS: f64 = 3.0;
const ALIGN_DAMPING: f64 = 0.6;
/// Finger target while grasping. The thesis set 2/3 of the joint range because closing to the
/// limit squeezed its ball out (§4.6.1); here the output range already ends where the grip
/// holds — `finger_closure`, 20–30° past the angle at which the fingers meet the ball — and 2/3
/// of it stops at that contact angle with no grip (the demonstrations then fail to lift).
pub(crate) const GRASP_CLOSURE: f64 = 1.0;

/// Move: the ball is carried this far above where it was grasped (m) — enough to clear the
/// table, low enough to be set down soon after the table comes back.
pub(crate) const CARRY_HEIGHT: f64 = 0.05;
/// Steps the teacher keeps pushing onto the ball while the fingers close (they close in about 10).
pub(crate) const CLOSE_STEPS: u32 = 30;
/// Move: the push while carrying, as a multiple of `teaching.force`.
pub(crate) const CARRY_PUSH: f64 = 2.0;
/// Move: a demonstration succeeded if the ball, held through the table-off window, ends this
/// close to the goal (m).
const SET_DOWN_DISTANCE: f64 = 0.06;
/// A correcting teacher's push, as a multiple of its own demonstrations': it takes over later
/// than it would start its own demonstration, and has the rest of the task in less time.
const CORRECTION_PUSH: f64 = 2.0;
/// A correcting teacher takes over the grasp when the palm comes this near the ball's top (m).
const HAND_OVER_DISTANCE: f64 = 0.15;
/// Move: steps after the table's return before the hand opens over the goal.
const RELEASE_DELAY: u32 = 5;

/// One recorded demonstration.
#[derive(Clone, Debug, PartialEq)]
pub struct Demonstration {
    /// The 22 inputs of every step.
    pub inputs: Vec<[f64; SENSOR_INPUTS]>,
    /// The controlled joints of every step in the network's output space: the 9 arm angles
    /// scaled to [0, 1] by their ranges, then (grasp, move) the finger closure.
    pub postures: Vec<Vec<f64>>,
    /// The demonstration scored as a trial of its task: the same table windows, the same
    /// components.
    pub components: FitnessComponents,
    /// The teacher's phase in every step, as an index into [`Phase::ALL`] (what phase units learn).
    pub phases: Vec<u8>,
    /// Whether the teacher did the task: touched the ball (reach), held it when the table went
    /// away at the end (grasp), or held it through the table-off window and set it down at the
    /// goal (move).
    pub succeeded: bool,
}

/// The teacher's state: its phase, and when it began where the teacher counts steps in it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum TeacherState {
    Approach,
    Close { since: u32 },
    Lift { since: u32 },
    Carry,
    Lower,
    Hold,
    Release,
}

/// A teacher tries at most this many times the demonstrations asked for: one that went wrong
/// is repeated rather than taught.
pub const DEMONSTRATION_ATTEMPTS: u32 = 3;

/// Seed of demonstration `index`: placements of their own, apart from every generation's.
pub fn demonstration_seed(seed: u64, index: u32) -> u64 {
    placement_seed(seed, u32::MAX, index)
}

impl TeacherState {
    fn phase(self) -> Phase {
        match self {
            TeacherState::Approach => Phase::Approach,
            TeacherState::Close { .. } => Phase::Close,
            TeacherState::Lift { .. } => Phase::Lift,
            TeacherState::Carry => Phase::Carry,
            TeacherState::Lower => Phase::Lower,
            TeacherState::Hold => Phase::Hold,
            TeacherState::Release => Phase::Release,
        }
    }

    /// The phase's place in [`Phase::ALL`]: what phase units are taught.
    fn index(self) -> usize {
        self.phase().index()
    }
}

/// One step of a demonstration as an observer sees it (for replays of the teacher).
#[derive(Clone, Debug)]
pub struct DemonstrationStep<'a> {
    pub step: u32,
    pub inputs: &'a [f64; SENSOR_INPUTS],
    /// What the teacher is doing in this step: approach, close, lift, carry, lower, hold or
    /// release.
    pub phase: &'static str,
    pub scene: &'a Scene,
}

/// Runs demonstration `index` of `experiment`.
pub fn demonstrate(experiment: &Experiment, index: u32) -> Demonstration {
    demonstrate_observed(experiment, index, |_| {})
}

/// [`demonstrate`], calling `observe` after every step.
pub fn demonstrate_observed(
    experiment: &Experiment,
    index: u32,
    observe: impl FnMut(&DemonstrationStep<'_>),
) -> Demonstration {
    let seed = demonstration_seed(experiment.seed, index);
    guide(experiment, seed, None, observe)
}

/// The network acting and the teacher correcting it (thesis ch. 5, the "intelligent teacher"):
/// on the placement of `placement_seed` the network drives the robot as in a trial, the teacher
/// following the task's phases as it would in its own demonstration; from the first step of phase
/// `from_phase` (of [`Phase::ALL`]) on — the sub-task the network fails — the teacher takes the arm
/// (motors off, weight compensated) and pushes it through the rest of the task. Every step
/// records where the arm went, the network's motion before the takeover and the teacher's
/// after, so a re-fit keeps what the network does right and learns the correction. While the
/// network acts, a palm touching the ball counts for the teacher as having reached it. The grasp
/// is taken over when the palm comes within 6 cm of the ball, and the teacher centres the palm
/// over it before it closes the fingers, as in its own approach; taking over later phases it
/// holds the fingers closed around the ball.
pub fn demonstrate_correcting(
    experiment: &Experiment,
    placement_seed: u64,
    network: &mut Network,
    from_phase: usize,
) -> Demonstration {
    guide(
        experiment,
        placement_seed,
        Some(Correction {
            network,
            from_phase,
        }),
        |_| {},
    )
}

/// The network a correcting teacher lets act until `from_phase`.
struct Correction<'a> {
    network: &'a mut Network,
    from_phase: usize,
}

/// One demonstration: the teacher alone (`correction` `None`), or correcting a network.
fn guide(
    experiment: &Experiment,
    placement_seed: u64,
    mut correction: Option<Correction<'_>>,
    mut observe: impl FnMut(&DemonstrationStep<'_>),
) -> Demonstration {
    let kind = experiment.task.kind;
    let teaching = &experiment.teaching;
    let steps = teaching.steps(&experiment.task);
    let config = &experiment.scene;
    let xy = placement(config, placement_seed);
    let mut scene = Scene::new(config, &HOME_POSTURE, xy);
    // Whether the network still drives the robot (a correcting teacher before its phase).
    let mut network_acts = correction.as_ref().is_some_and(|c| c.from_phase > 0);
    if !network_acts {
        take_over(&mut scene);
    }
    let (mut input, mut y) = match &correction {
        Some(c) => {
            let shape = c.network.shape();
            let mut input = vec![0.0; shape.inputs];
            phase_code(shape.phase_units, 0, &mut input[shape.robot_inputs()..]);
            (input, vec![0.0; shape.outputs])
        }
        None => (Vec::new(), Vec::new()),
    };
    let r = config.ball_diameter / 2.0;
    let goal = scene.move_goal();
    // The teacher knows the test: the ball set down at the goal stays in the hand until the
    // table, switched off for the grasp test, is back.
    let release_at = experiment.task.table_window(steps).1 + RELEASE_DELAY;
    let mut neck = Neck::default();
    let mut demo = Demonstration {
        inputs: Vec::with_capacity(steps as usize),
        postures: Vec::with_capacity(steps as usize),
        phases: Vec::with_capacity(steps as usize),
        components: FitnessComponents::default(),
        succeeded: false,
    };
    let mut score = TaskScore::new(experiment, &scene, steps);
    let mut exploded = false;
    let mut phase = TeacherState::Approach;
    let mut grasp_point = Vector3::zeros();
    let mut x = [0.0; SENSOR_INPUTS];
    let mut contacts = scene.contacts();
    for t in 0..steps {
        let Reading { arm, palm, ball } = sense(&scene, &mut neck, &contacts, &mut x);
        demo.inputs.push(x);
        // The fingers are recorded as the teacher commanded them, not as their encoders read: a
        // PD finger grips by the error it is left with at contact, so a network taught the
        // encoder's contact angle would command a grip with no force (see GRASP_CLOSURE).
        // The finger input is this too: the command of the step before, read before the
        // teacher's decisions of this step change it.
        let closure_before = scene.commanded_closure();
        demo.postures.push(posture(&arm, closure_before, kind));

        let top = ball + Vector3::new(0.0, 0.0, r);
        let above = top + Vector3::new(0.0, 0.0, 0.03);
        let horizontal = ((palm.x - top.x).powi(2) + (palm.y - top.y).powi(2)).sqrt();
        let target = match phase {
            TeacherState::Approach => {
                // Close only over the ball's centre: a palm that brushed the ball's side would
                // squeeze it out of the hand.
                let over = horizontal < 0.015 && palm_faces_down(&scene);
                let centred = over && (contacts.palm_on_ball || palm.z - top.z < 0.003)
                    || network_acts && contacts.palm_on_ball;
                if kind != TaskKind::Reach && centred {
                    scene.set_finger_closure(GRASP_CLOSURE);
                    grasp_point = palm;
                    phase = TeacherState::Close { since: t };
                }
                // Reach: straight at the ball (eq. 4.1). Grasp and move: over the ball first, the
                // palm turned down, then down onto it, so the fingers can close around it.
                if over || kind == TaskKind::Reach {
                    top - Vector3::new(0.0, 0.0, 0.004)
                } else {
                    above
                }
            }
            TeacherState::Close { since } => {
                if t - since > CLOSE_STEPS {
                    grasp_point = palm;
                    phase = TeacherState::Lift { since: t };
                }
                top - Vector3::new(0.0, 0.0, 0.004)
            }
            TeacherState::Lift { since } => {
                if kind == TaskKind::Move {
                    if t - since > 20 {
                        phase = TeacherState::Carry;
                    }
                    grasp_point + Vector3::new(0.0, 0.0, CARRY_HEIGHT)
                } else {
                    grasp_point + Vector3::new(0.0, 0.0, 0.10)
                }
            }
            TeacherState::Carry => {
                let carry = Vector3::new(goal.x, goal.y, grasp_point.z + CARRY_HEIGHT);
                if (palm - carry).norm() < 0.02 {
                    phase = TeacherState::Lower;
                }
                carry
            }
            TeacherState::Lower | TeacherState::Hold => {
                let down = Vector3::new(goal.x, goal.y, grasp_point.z);
                if phase == TeacherState::Lower && (palm - down).norm() < 0.015 {
                    phase = TeacherState::Hold;
                }
                if phase == TeacherState::Hold && t >= release_at {
                    scene.set_finger_closure(0.0);
                    phase = TeacherState::Release;
                }
                down
            }
            TeacherState::Release => Vector3::new(goal.x, goal.y, grasp_point.z + 0.05),
        };
        demo.phases.push(phase.index() as u8);
        if let Some(c) = correction.as_mut().filter(|_| network_acts) {
            // The grasp is taken over as the palm nears the ball, so that the teacher has room
            // to centre it; later sub-tasks where their phase begins.
            let hand_over = if c.from_phase == Phase::Close.index() {
                (palm - top).norm() < HAND_OVER_DISTANCE || phase.index() >= c.from_phase
            } else {
                phase.index() >= c.from_phase
            };
            if hand_over {
                network_acts = false;
                take_over(&mut scene);
                match phase {
                    // The network touched the ball, but need not be over it: the teacher's own
                    // approach centres the palm before it closes the fingers.
                    TeacherState::Close { .. } => {
                        phase = TeacherState::Approach;
                        scene.set_finger_closure(0.0);
                    }
                    TeacherState::Approach | TeacherState::Release => {}
                    // Past the grasp the teacher's hand holds the fingers around the ball.
                    _ => scene.set_finger_closure(GRASP_CLOSURE),
                }
            } else {
                let now = clock(t, experiment.task.steps());
                let shape = *c.network.shape();
                shape.set_robot_inputs(&x, closure_before, now, &mut input);
                act(
                    c.network,
                    experiment.network.arm_offset,
                    &mut input,
                    &mut y,
                    &mut scene,
                );
            }
        }
        if !network_acts {
            // Move: the carry must bring the ball over the goal by the time the table comes back
            // (by default step 220 of 370), so the teacher's hand is firmer while carrying.
            let k = if phase == TeacherState::Carry {
                CARRY_PUSH * teaching.force
            } else {
                teaching.force
            } * if correction.is_some() {
                CORRECTION_PUSH
            } else {
                1.0
            };
            let mut force = teacher_push(&target, &palm, k);
            if matches!(
                phase,
                TeacherState::Lift { .. }
                    | TeacherState::Carry
                    | TeacherState::Lower
                    | TeacherState::Hold
            ) {
                // The teacher carries the ball's weight too, as the robot's own weight is
                // compensated: the push then moves the arm as fast with the ball as without it.
                force.z += config.ball_mass * 9.81;
            }
            if teaching.wave {
                force.y += crate::float::sin(std::f64::consts::PI * f64::from(t) / 40.0);
            }
            let torque = aligning_torque(&scene);
            scene.push_palm(&force, &torque);
        }
        if !score.before_step(t, &mut scene) {
            break;
        }
        scene.step();
        contacts = scene.contacts();
        if scene.explosion().is_some() {
            exploded = true;
            break;
        }
        score.after_step(t, &scene, &contacts);
        observe(&DemonstrationStep {
            step: t,
            inputs: &x,
            phase: phase.phase().name(),
            scene: &scene,
        });
    }
    demo.components = if exploded {
        score.abandon()
    } else {
        score.finish(&scene)
    };
    let held = demo.components.get(Component::GraspSucc) > 0.0;
    demo.succeeded = !exploded
        && match kind {
            TaskKind::Reach => demo.components.get(Component::Touch) > 0.0,
            TaskKind::Grasp => held,
            TaskKind::Move => held && (scene.ball_position() - goal).norm() < SET_DOWN_DISTANCE,
        };
    demo
}

/// The teacher takes the arm: motors off, the robot's weight carried.
pub(crate) fn take_over(scene: &mut Scene) {
    scene.compensate_gravity(JOINT_DAMPING);
    scene.set_arm_free(true);
}

/// One control step of the network, as a trial makes it: the robot's inputs
/// ([`crate::NetworkShape::set_robot_inputs`]) and the phase units fed back in `input`, the
/// joint set-points and the finger closure to the motors.
fn act(
    network: &mut Network,
    arm_offset: Option<f64>,
    input: &mut [f64],
    y: &mut [f64],
    scene: &mut Scene,
) {
    let shape = *network.shape();
    network.forward(input, y);
    let targets = arm_set_points(arm_offset, y, &scene.arm_angles());
    scene.set_arm_targets(&targets);
    let control = shape.control_outputs();
    if control > ARM_OUTPUTS {
        scene.set_finger_closure(y[ARM_OUTPUTS]);
    }
    input[shape.robot_inputs()..].copy_from_slice(&y[control..]);
}

/// `k·(t − p)/|t − p|`, falling off linearly inside 2 cm.
pub(crate) fn teacher_push(target: &Vector3<f64>, palm: &Vector3<f64>, k: f64) -> Vector3<f64> {
    let d = target - palm;
    k * d / d.norm().max(0.02)
}

/// Whether the palm faces the table, within about 20°.
pub(crate) fn palm_faces_down(scene: &Scene) -> bool {
    (scene.palm_pose().rotation * Vector3::z()).z < -0.94
}

/// Keeps the palm facing down (palm frame z → −z) with the fingers forward (x → −x).
pub(crate) fn aligning_torque(scene: &Scene) -> Vector3<f64> {
    let r = scene.palm_pose().rotation;
    let x = r * Vector3::x();
    let z = r * Vector3::z();
    let error = x.cross(&Vector3::new(-1.0, 0.0, 0.0)) + z.cross(&Vector3::new(0.0, 0.0, -1.0));
    ALIGN_STIFFNESS * error - ALIGN_DAMPING * scene.palm_angular_velocity()
}

/// The controlled joints in output space.
pub(crate) fn posture(arm: &[f64; ARM_DOF], closure: f64, kind: TaskKind) -> Vec<f64> {
    let mut p: Vec<f64> = arm
        .iter()
        .enumerate()
        .map(|(i, &q)| {
            let l = &RIGHT_ARM[ARM_JOINTS[i]];
            ((q - l.min) / (l.max - l.min)).clamp(0.0, 1.0)
        })
        .collect();
    debug_assert_eq!(p.len(), ARM_OUTPUTS);
    if kind != TaskKind::Reach {
        p.push(closure.clamp(0.0, 1.0));
    }
    p
}
