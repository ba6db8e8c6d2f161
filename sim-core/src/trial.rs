//! One trial: the ball placed from its seed, the robot at home with open fingers, the network
//! driving the joints for T control steps, the table switched off and on as the task says, and
//! every fitness component measured (docs/fitness.md#trial).
//!
//! ```no_run
//! use kinevo_sim::{Experiment, NetworkShape, network::Network, trial::run_trial};
//! let e = Experiment::load("experiments/grasp-pure.toml".as_ref()).unwrap();
//! let shape = NetworkShape::of(&e);
//! let mut net = Network::from_genes(shape, vec![], &vec![128; shape.genetic_weights()]).unwrap();
//! let outcome = run_trial(&e, &mut net, 42);
//! println!("{:?}", outcome.components);
//! ```

use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::components::FitnessComponents;
use crate::experiment::{Experiment, MoveStart, SceneConfig, TaskKind};
use crate::fitness::{ComponentMeter, StepObservation, grasp_success};
use crate::kinematics::HOME_POSTURE;
use crate::network::{ARM_OUTPUTS, Network, SENSOR_INPUTS, arm_set_points, clock};
use crate::phase::phase_code;
use crate::scene::{Contacts, FINGERS, Scene};
use crate::sensors::{Neck, sense};

/// What a trial measured.
#[derive(Clone, Debug, PartialEq)]
pub struct TrialOutcome {
    pub components: FitnessComponents,
    /// Why the simulation was abandoned (NaN, runaway velocities); such a trial scores 0.
    pub failure: Option<String>,
}

impl TrialOutcome {
    /// Whether two outcomes are the same bit for bit (`==` would call NaN unequal and −0 = +0):
    /// what two simulations of one trial must give.
    pub fn same_bits(&self, other: &TrialOutcome) -> bool {
        self.failure == other.failure
            && self.components.as_slice().len() == other.components.as_slice().len()
            && self
                .components
                .as_slice()
                .iter()
                .zip(other.components.as_slice())
                .all(|(a, b)| a.to_bits() == b.to_bits())
    }
}

/// Where the ball starts: one of the 4 areas chosen uniformly, then a uniform point inside it.
pub fn placement(config: &SceneConfig, seed: u64) -> [f64; 2] {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let area = &config.areas[rng.random_range(0..config.areas.len())];
    let x = area[0] + (area[1] - area[0]) * rng.random::<f64>();
    let y = area[2] + (area[3] - area[2]) * rng.random::<f64>();
    [x, y]
}

/// One step of a trial as an observer sees it (for replays and demonstrations).
#[derive(Clone, Debug)]
pub struct StepView<'a> {
    pub step: u32,
    /// The sensor inputs the network acted on.
    pub inputs: &'a [f64; SENSOR_INPUTS],
    /// The phase units' values fed back into the network at this step (empty without them).
    pub fed_back: &'a [f64],
    /// Everything the network acted on at this step: the sensors, the finger input, the phase
    /// units.
    pub network_inputs: &'a [f64],
    /// Every output: the joint set-points, then the phase units.
    pub outputs: &'a [f64],
    pub scene: &'a Scene,
}

/// Move: the ball is *placed* when it ends resting on the table this near the goal (m,
/// horizontally).
pub const PLACED_DISTANCE: f64 = 0.03;
/// ... resting: at most this far from its height on the table (m), ...
const RESTING_HEIGHT: f64 = 0.005;
/// ... and borne by the table with at least this share of its weight: a ball held just above the
/// table is carried, not set down (a hand may still hold one that rests on the table).
const RESTING_SUPPORT: f64 = 0.5;

/// Whether the ball of `scene` is set down at the goal: resting on the table within
/// [`PLACED_DISTANCE`] of it. `move` only rewards nearness; this is the task done.
pub fn ball_placed(scene: &Scene) -> bool {
    let (ball, goal) = (scene.ball_position(), scene.move_goal());
    let horizontal = ((ball.x - goal.x).powi(2) + (ball.y - goal.y).powi(2)).sqrt();
    horizontal < PLACED_DISTANCE
        && (ball.z - goal.z).abs() < RESTING_HEIGHT
        && scene.ball_support_force() >= RESTING_SUPPORT * scene.config().ball_mass * 9.81
}

/// How a trial ended, beyond its components: what `kinevo evaluate` counts.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrialEnd {
    /// The ball after the last step the trial ran.
    pub ball: Vector3<f64>,
    /// Whether the trial ran to its end with the ball set down at the goal ([`ball_placed`]).
    pub placed: bool,
}

/// [`run_trial`], and where its ball ended.
pub fn run_trial_to_end(
    experiment: &Experiment,
    network: &mut Network,
    placement_seed: u64,
) -> (TrialOutcome, TrialEnd) {
    let steps = experiment.task.steps();
    let (mut ball, mut placed) = (None, false);
    let outcome = run_trial_observed(experiment, network, placement_seed, |view| {
        ball = Some(view.scene.ball_position());
        // A trial that stopped early (its ball fell) never sees its last step.
        placed = view.step + 1 == steps && ball_placed(view.scene);
    });
    // A trial that stopped before its first step ended where the ball was placed.
    let ball = ball.unwrap_or_else(|| {
        let at = placement(&experiment.scene, placement_seed);
        let r = experiment.scene.ball_diameter / 2.0;
        Vector3::new(at[0], at[1], experiment.scene.table_top + r)
    });
    let placed = placed && outcome.failure.is_none();
    (outcome, TrialEnd { ball, placed })
}

/// Runs one trial of `experiment` with `network` on the placement of `placement_seed`.
pub fn run_trial(
    experiment: &Experiment,
    network: &mut Network,
    placement_seed: u64,
) -> TrialOutcome {
    run_trial_observed(experiment, network, placement_seed, |_| {})
}

/// [`run_trial`], calling `observe` after every step.
pub fn run_trial_observed(
    experiment: &Experiment,
    network: &mut Network,
    placement_seed: u64,
    observe: impl FnMut(&StepView<'_>),
) -> TrialOutcome {
    run_trial_perturbed(experiment, network, placement_seed, |_, _| {}, observe)
}

/// [`run_trial_observed`] with the network's outputs of each step changed by `perturb(step,
/// outputs)` before they become the robot's commands (DAgger's noisy rollouts,
/// `[teaching.dagger] rollout_noise`); the observer sees the changed outputs.
pub fn run_trial_perturbed(
    experiment: &Experiment,
    network: &mut Network,
    placement_seed: u64,
    mut perturb: impl FnMut(u32, &mut [f64]),
    mut observe: impl FnMut(&StepView<'_>),
) -> TrialOutcome {
    let steps = experiment.task.steps();
    let config = &experiment.scene;
    let mut scene = Scene::new(config, &HOME_POSTURE, placement(config, placement_seed));
    let mut score = TaskScore::new(experiment, &scene, steps);
    let mut neck = Neck::default();
    let shape = *network.shape();
    let mut x = [0.0; SENSOR_INPUTS];
    // The network's inputs: the sensors, then the phase units' outputs of the step before
    // (at the first step, phase 0's code, as teaching starts every demonstration).
    let mut input = vec![0.0; shape.inputs];
    let fed_back = shape.robot_inputs();
    phase_code(shape.phase_units, 0, &mut input[fed_back..]);
    let mut y = vec![0.0; shape.outputs];
    let control = shape.control_outputs();
    let arm_offset = experiment.network.arm_offset;
    let mut contacts = scene.contacts();
    let mut failure = None;

    for t in 0..steps {
        // The encoders sensed are those the set points are offsets from: nothing moves between.
        let reading = sense(&scene, &mut neck, &contacts, &mut x);
        shape.set_robot_inputs(&x, scene.commanded_closure(), clock(t, steps), &mut input);
        network.forward(&input, &mut y);
        perturb(t, &mut y);
        let targets = arm_set_points(arm_offset, &y, &reading.arm);
        scene.set_arm_targets(&targets);
        scene.set_finger_closure(if control > ARM_OUTPUTS {
            y[ARM_OUTPUTS]
        } else {
            0.0
        });
        if !score.before_step(t, &mut scene) {
            break;
        }
        scene.step();
        if let Some(why) = scene.explosion() {
            failure = Some(format!("step {t}: {why}"));
            break;
        }
        contacts = scene.contacts();
        score.after_step(t, &scene, &contacts);
        observe(&StepView {
            step: t,
            inputs: &x,
            fed_back: &input[fed_back..],
            network_inputs: &input,
            outputs: &y,
            scene: &scene,
        });
        input[fed_back..].copy_from_slice(&y[control..]);
    }
    let components = if failure.is_none() {
        score.finish(&scene)
    } else {
        score.abandon()
    };
    TrialOutcome {
        components,
        failure,
    }
}

/// A task's clock and score: it switches the table off and on as the task says, stops a move
/// trial whose ball fell, and measures every fitness component, whoever drives the robot — the
/// network in a trial, the teacher in a demonstration — so both are scored alike.
#[derive(Debug)]
pub struct TaskScore {
    kind: TaskKind,
    steps: u32,
    meter: ComponentMeter,
    /// The table goes off before step `off_at` and back on before step `on_at`.
    off_at: u32,
    on_at: u32,
    goal: Vector3<f64>,
    table_top: f64,
    grasp_distance: f64,
    /// Eq. 4.13: grasp stops and move starts at the first step the ball centre rises above this.
    lift_switch: Option<f64>,
    lifted: bool,
    tips_on_ball: Vec<Vector3<f64>>,
}

impl TaskScore {
    /// The score of a run of `steps` control steps of `experiment`'s task starting in `scene`
    /// (the ball at rest): a trial runs `task.steps`, a demonstration `teaching.steps`.
    pub fn new(experiment: &Experiment, scene: &Scene, steps: u32) -> Self {
        let task = &experiment.task;
        let mut meter = ComponentMeter::new(steps);
        let lift_switch = (task.kind == TaskKind::Move && task.move_starts == MoveStart::Lift)
            .then(|| scene.ball_position().z + task.lift_height);
        if lift_switch.is_some() {
            // The switch moves with the lift, so move is averaged over the whole trial, as grasp
            // is (eq. 4.7's 1/T): lifting sooner and reaching the goal sooner both score more.
            meter.average_move_over_trial();
        }
        let (off_at, on_at) = task.table_window(steps);
        TaskScore {
            kind: task.kind,
            steps,
            meter,
            off_at,
            on_at,
            goal: scene.move_goal(),
            table_top: scene.table_top(),
            grasp_distance: task.grasp_success_distance,
            lift_switch,
            lifted: false,
            tips_on_ball: Vec::with_capacity(FINGERS),
        }
    }

    /// Before physics step `t`: the table windows. Returns false when the trial stops here (a
    /// move trial whose ball is below the table top when the table comes back).
    pub fn before_step(&mut self, t: u32, scene: &mut Scene) -> bool {
        if t != self.off_at && t != self.on_at {
            return true;
        }
        let (palm, ball) = (scene.palm_position(), scene.ball_position());
        if t == self.off_at && self.off_at < self.steps {
            if self.kind == TaskKind::Move {
                // Thesis §4.7.3: dist is judged just before the table goes.
                self.meter.record_dist(&ball, &palm);
            }
            scene.set_table(false);
        }
        if t == self.on_at && self.kind == TaskKind::Move {
            self.meter.record_grasp_success(grasp_success(
                &ball,
                &palm,
                self.table_top,
                self.grasp_distance,
            ));
            if ball.z < self.table_top {
                // The ball fell while the table was away: the trial has failed; stop early.
                self.meter.skip_move_steps(self.steps.saturating_sub(t));
                return false;
            }
            scene.set_table(true);
        }
        true
    }

    /// After physics step `t`, with the contacts it left.
    pub fn after_step(&mut self, t: u32, scene: &Scene, contacts: &Contacts) {
        let (palm, ball) = (scene.palm_position(), scene.ball_position());
        self.tips_on_ball.clear();
        for (f, p) in scene.fingertip_positions().iter().enumerate() {
            if contacts.fingertips_on_ball[f] {
                self.tips_on_ball.push(*p);
            }
        }
        if let Some(height) = self.lift_switch {
            self.lifted |= ball.z > height;
        }
        let (grasp_window, moving) = match (self.kind, self.lift_switch) {
            (TaskKind::Move, Some(_)) => (!self.lifted, self.lifted),
            (TaskKind::Move, None) => (t < self.off_at, t >= self.on_at),
            (TaskKind::Reach | TaskKind::Grasp, _) => (true, false),
        };
        self.meter.observe(&StepObservation {
            ball,
            palm,
            palm_on_ball: contacts.palm_on_ball,
            tips_on_ball: &self.tips_on_ball,
            extension: scene.finger_extension(),
            robot_force: contacts.robot_force,
            grasp_window,
        });
        if moving {
            self.meter.observe_move(&self.goal, &ball);
        }
    }

    /// Whether the ball has been lifted (`move_starts = "lift"` tasks only).
    pub fn lifted(&self) -> bool {
        self.lifted
    }

    /// The components of a trial that ran to its end (or stopped early) in `scene`.
    pub fn finish(mut self, scene: &Scene) -> FitnessComponents {
        let (palm, ball) = (scene.palm_position(), scene.ball_position());
        match self.kind {
            TaskKind::Reach => {
                self.meter.record_dist(&ball, &palm);
                self.meter.record_final_move(&self.goal, &ball);
            }
            TaskKind::Grasp => {
                self.meter.record_dist(&ball, &palm);
                self.meter.record_grasp_success(grasp_success(
                    &ball,
                    &palm,
                    self.table_top,
                    self.grasp_distance,
                ));
                self.meter.record_final_move(&self.goal, &ball);
            }
            TaskKind::Move => {}
        }
        self.meter.finish()
    }

    /// The components of a trial whose simulation was abandoned: what was measured until then,
    /// with no end-of-trial judgement.
    pub fn abandon(self) -> FitnessComponents {
        self.meter.finish()
    }
}
