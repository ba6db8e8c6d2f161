//! The experiment schema: one serde type per concern, loaded from TOML with unknown fields
//! rejected. Every number of an experiment lives here, with its default documented, so that a
//! preset file says everything that differs from the thesis and nothing else.
//!
//! ```
//! let e = kinevo_sim::Experiment::from_toml_str(r#"
//!     name = "doc"
//!     [task]
//!     kind = "grasp"
//!     [fitness]
//!     formula = "0.1*dist + 0.2*touch + 0.5*grasp + 0.2*grasp_succ"
//! "#).unwrap();
//! assert_eq!(e.task.steps(), 320);
//! assert_eq!(e.evolution.parents, 20);
//! ```

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

/// What can be wrong with an experiment file.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    #[error("cannot read experiment file {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("experiment file {path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("experiment {name:?}: {message}")]
    Invalid { name: String, message: String },
}

/// A whole experiment: which task, which network, how it evolves and how it is scored.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Experiment {
    /// Short name, shown in logs and status (e.g. `grasp-combined-small`).
    pub name: String,
    /// One line for people; not used by the program.
    #[serde(default)]
    pub description: String,
    /// Seeds the master's RNG (initial genes, mutations) and every trial placement. Default 1.
    #[serde(default = "defaults::seed")]
    pub seed: u64,
    pub task: TaskConfig,
    #[serde(default)]
    pub scene: SceneConfig,
    #[serde(default)]
    pub network: NetworkConfig,
    #[serde(default)]
    pub evolution: EvolutionConfig,
    pub fitness: FitnessConfig,
    #[serde(default)]
    pub teaching: TeachingConfig,
}

/// Which of the thesis' tasks a trial runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TaskKind {
    /// Bring the palm to the ball (thesis §4.5).
    Reach,
    /// Reach, close the fingers and hold the ball when the table vanishes (§4.6).
    Grasp,
    /// Grasp, carry the ball to the move goal (`scene.move_goal`) and lay it down (§4.7).
    Move,
}

/// Trial timing; every `None` takes the default of its task, filled in by [`Experiment::resolve`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskConfig {
    pub kind: TaskKind,
    /// Control steps (0.01 s each) per trial. Default: reach 300, grasp 320, move 370.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub steps: Option<u32>,
    /// Grasp: the table is off for this many final steps to test the hold. Default 20.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub table_off_steps: Option<u32>,
    /// Move: the step at which the table goes off. Default 200.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub table_off_at: Option<u32>,
    /// Move: the step at which the table comes back. Default 220.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub table_on_at: Option<u32>,
    /// `grasp_succ` needs the ball within this distance of the palm, in metres. Default 0.08.
    #[serde(default = "defaults::grasp_success_distance")]
    pub grasp_success_distance: f64,
    /// Move: when `grasp` stops accumulating and `move` starts integrating. `table_on` (default,
    /// eq. 4.12 as revised in §4.7.3): `grasp` until the table goes off, `move` from its return;
    /// `lift` (eq. 4.13, §4.7.4): both switch at the first step the ball is lifted.
    #[serde(default = "defaults::move_starts")]
    pub move_starts: MoveStart,
    /// `move_starts = "lift"`: the ball counts as lifted once its centre is this far above its
    /// resting height, in metres (the thesis' "certain – very small – amount"). Default 0.01.
    #[serde(default = "defaults::lift_height")]
    pub lift_height: f64,
}

/// When the move task stops rewarding the grasp and starts rewarding the ball's way to the goal.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MoveStart {
    /// At the table windows: `grasp` until the table goes off, `move` from its return.
    TableOn,
    /// At the first step the ball is lifted above its resting height (eq. 4.13).
    Lift,
}

/// What a task brings where an experiment leaves it unsaid (thesis §4.4–§4.7): the one table
/// of task defaults, read by the trial, by [`Experiment::resolve`] and by teaching.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TaskDefaults {
    /// Control steps per trial (and per demonstration).
    pub steps: u32,
    /// Grasp: the table is off for this many final steps to test the hold.
    pub table_off_steps: Option<u32>,
    /// Move: the step at which the table goes off, and the one at which it comes back.
    pub table_off_between: Option<(u32, u32)>,
    /// Demonstrations of kinesthetic teaching.
    pub demonstrations: u32,
    /// Anticipation τ of teaching.
    pub anticipation: u32,
}

impl TaskKind {
    /// This task's defaults.
    pub const fn defaults(self) -> TaskDefaults {
        match self {
            TaskKind::Reach => TaskDefaults {
                steps: 300,
                table_off_steps: None,
                table_off_between: None,
                demonstrations: 4,
                anticipation: 50,
            },
            TaskKind::Grasp => TaskDefaults {
                steps: 320,
                table_off_steps: Some(20),
                table_off_between: None,
                demonstrations: 10,
                anticipation: 50,
            },
            TaskKind::Move => TaskDefaults {
                steps: 370,
                table_off_steps: None,
                table_off_between: Some((200, 220)),
                demonstrations: 16,
                anticipation: 40,
            },
        }
    }
}

impl TaskConfig {
    /// Control steps per trial.
    pub fn steps(&self) -> u32 {
        self.steps.unwrap_or(self.kind.defaults().steps)
    }

    /// The table-off window of a run of `steps` control steps, `(off_at, on_at)`: the table goes
    /// off before step `off_at` and comes back before step `on_at`. Reach: never off. Grasp: off
    /// for the last `table_off_steps`, never back. Move: `table_off_at` and `table_on_at`.
    pub fn table_window(&self, steps: u32) -> (u32, u32) {
        match self.kind {
            TaskKind::Reach => (steps, steps),
            TaskKind::Grasp => (
                steps
                    - self
                        .table_off_steps
                        .or(self.kind.defaults().table_off_steps)
                        .unwrap_or(0)
                        .min(steps),
                steps,
            ),
            TaskKind::Move => {
                let (off, on) = self
                    .kind
                    .defaults()
                    .table_off_between
                    .unwrap_or((steps, steps));
                (
                    self.table_off_at.unwrap_or(off),
                    self.table_on_at.unwrap_or(on),
                )
            }
        }
    }
}

/// The physical scene (docs/robot.md, docs/physics.md#scene-settings). Lengths in metres, masses in
/// kg, angles in degrees, gains in N·m/rad and N·m·s/rad. Defaults are the settings measured
/// (docs/physics.md#sub-steps-and-pgs-iterations) to hold the ball.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SceneConfig {
    /// Physics sub-steps per 0.01 s control step (rapier's `num_solver_iterations`). Default 2.
    /// Sub-steps are what a step costs (rapier rebuilds every joint's constraint rows in each);
    /// PGS iterations are cheaper. The grasp proof's 20 placements held: 2 sub-steps × 3 PGS
    /// iterations 20 (also at friction 0.9), 2 × 2 17, 3 × 2 20 at 1.25× the cost, 1 × 6 none.
    pub solver_iterations: usize,
    /// rapier's `num_internal_pgs_iterations` per sub-step. Default 3.
    pub pgs_iterations: usize,
    /// Friction of every contact (iCub_SIM used 1). Default 1.0.
    pub friction: f64,
    /// Ball diameter 0.07 m, mass 0.25 kg.
    pub ball_diameter: f64,
    pub ball_mass: f64,
    /// Table top height in the robot's root frame (iCub_SIM: −0.0826).
    pub table_top: f64,
    /// Table extent in the root frame: x from `table_x[0]` to `table_x[1]` (x points behind the
    /// robot), y likewise.
    pub table_x: [f64; 2],
    pub table_y: [f64; 2],
    /// The four placement areas, each `[x_min, x_max, y_min, y_max]`: four strips side by side
    /// from the robot's left of centre to its right (Fig. 4.2: central areas in front of the
    /// torso, left and right ones), together covering the patch where the palm-down arm grasps
    /// and lifts the ball (mapped by the scripted grasp of `sim-core/tests/grasp_proof.rs` on a
    /// 2 cm grid: it narrows to the right, where the far corner is out of reach; the table's near
    /// edge at x = −0.276 keeps ball centres at x ≤ −0.29).
    pub areas: [[f64; 4]; 4],
    /// The move task's goal `c` (eq. 4.11) on the table, `[x, y]`; its height is that of a resting
    /// ball's centre. Default `[-0.43, 0.0]`: on the table's centre line, 4.6 cm short of the
    /// iCub simulator's table centre (x = −0.476), where the scripted grasp still lifts the ball
    /// 4 cm farther out and 5 cm to either side.
    pub move_goal: [f64; 2],
    /// Fastest an arm set-point moves, in degrees per second: the low-level controller slews
    /// towards the network's target as iCub's position control does, rather than snapping a
    /// 1000 N·m/rad motor across the range in one step. Default 90.
    pub arm_max_speed: f64,
    /// Torque limit of every arm motor, N·m. Default 100: above the ≈ 25 N·m the torso needs to
    /// hold the chest, below what would fling a light wrist link.
    pub arm_max_torque: f64,
    /// Arm PD gains (every one of the 9 joints; the torso carries ≈ 12 kg).
    pub arm_stiffness: f64,
    pub arm_damping: f64,
    /// Armature of every arm joint, kg·m²: the rotor inertia a geared joint reflects onto its
    /// link (MuJoCo's joint `armature`), added to each arm link's rotational inertia. Default
    /// 0.05. The arm's joints are impulse joints, solved link by link: without armature its
    /// lightest links (the 36 g wrist, the shoulder's zero-length links) twist off their axes and
    /// the palm lands 1–2 cm from where the encoders say.
    pub arm_armature: f64,
    /// Finger PD gains of the impulse-joint phalanges. Default k = 40, d = 0.5: an impulse
    /// motor's grip grows with the solver's effort, and at 2 sub-steps × 3 PGS iterations k = 20
    /// held none of the grasp proof's placements, 30 and 60 held all.
    pub finger_stiffness: f64,
    pub finger_damping: f64,
    /// Angle of each finger joint at full closure. Default 75°: the fingers meet the ball near
    /// 50°, and the grip comes from aiming past it.
    pub finger_closure: f64,
}

impl Default for SceneConfig {
    fn default() -> Self {
        SceneConfig {
            solver_iterations: 2,
            pgs_iterations: 3,
            friction: 1.0,
            ball_diameter: 0.07,
            ball_mass: 0.25,
            table_top: -0.0826,
            table_x: [-0.676, -0.276],
            table_y: [-0.35, 0.35],
            areas: [
                [-0.40, -0.33, -0.06, 0.0],
                [-0.40, -0.32, 0.0, 0.075],
                [-0.36, -0.30, 0.075, 0.15],
                [-0.33, -0.29, 0.15, 0.225],
            ],
            move_goal: [-0.43, 0.0],
            arm_max_speed: 90.0,
            arm_max_torque: 100.0,
            arm_stiffness: 1000.0,
            arm_damping: 40.0,
            arm_armature: 0.05,
            finger_stiffness: 40.0,
            finger_damping: 0.5,
            finger_closure: 75.0,
        }
    }
}

/// Hidden-layer sizes; the inputs and outputs follow from the task ([`crate::NetworkShape`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetworkConfig {
    /// Hidden units fitted by kinesthetic teaching. Default 8 (thesis Fig. 4.4); unused in pure
    /// mode.
    #[serde(default = "defaults::kinesthetic_hidden")]
    pub kinesthetic_hidden: usize,
    /// Hidden units whose weights evolve. Default 8 (the pure experiment uses 14).
    #[serde(default = "defaults::genetic_hidden")]
    pub genetic_hidden: usize,
    /// Recurrent phase units (thesis ch. 5, Elman-style after Ito et al. 2006): this many extra
    /// outputs whose values at step t are fed back as extra inputs at t + 1, so the network can
    /// tell "before the grasp" from "after". Teaching supplies the demonstration's own phases as
    /// their targets and fed-back inputs (teacher forcing; [`crate::phase::phase_code`]).
    /// Default 0: the thesis' feed-forward network. Left out of the canonical text when 0, so
    /// the content hash of every experiment without them is what it was before they existed.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub phase_units: usize,
    /// Arm outputs as offsets (not in the thesis): absent, each arm output is the set-point as a
    /// posture in its joint's range (the thesis); with `r`, the set-point is the joint's encoder
    /// angle now plus `(y − 0.5)·2r` of the joint's range, and teaching's targets become the
    /// demonstrated change over τ steps. A posture output must reproduce the current posture
    /// from its 11 proprioceptive inputs to within millimetres of palm position before it can
    /// say where to go; an offset is 0.5 where the arm should stay, so the network's error is
    /// a share of the move instead of a share of the joint's range, and it cannot drift by
    /// copying the posture it reads (the "copycat" shortcut, Wen et al. 2020). Range (0, 1].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub arm_offset: Option<f64>,
    /// An efference copy of the finger command as a 23rd input (not in the thesis): the closure
    /// the network (or the teacher) commanded in the step before. Without it, the end of closing
    /// and the start of lifting give nearly the same 22 inputs (no finger sensor; the same touch
    /// pattern), and the teacher's decisions that depend on whether the hand is closing — go on
    /// closing, or open it and centre the palm first — cannot be told apart from the inputs
    /// (thesis §4.7: "the discrimination of similar sensory inputs"). Default false.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub finger_input: bool,
    /// How the 9 arm joints are scaled in the network's inputs and outputs (not in the thesis
    /// when `"demonstrated"`; see [`JointScale`]). Default `"range"`, the thesis' scaling.
    #[serde(default, skip_serializing_if = "JointScale::is_range")]
    pub joint_scale: JointScale,
    /// The gain on the two image inputs, the palm's offset from the ball in the image (not in
    /// the thesis when above 1): the network reads `0.5 + g·(x − 0.5)`, clamped to [0, 1]. At
    /// the thesis' scale a centimetre of palm offset at arm's length moves these inputs by about
    /// 0.01, the same as the 1–2 % error a fitted network makes on its outputs, so the one
    /// input that measures the grasp's error directly says almost nothing to the hidden units;
    /// with `g = 10` a centimetre is 0.1 and the inputs saturate beyond about 5 cm, where the
    /// direction is what matters. Default 1; 1 to 100.
    #[serde(
        default = "defaults::image_gain",
        skip_serializing_if = "defaults::is_image_gain"
    )]
    pub image_gain: u32,
}

/// `[network] joint_scale`: the interval of each arm joint that the network's proprioceptive
/// input and posture output span from 0 to 1.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum JointScale {
    /// The thesis: the joint's whole range.
    #[default]
    Range,
    /// Not in the thesis: the interval the teacher's demonstrations span, widened by a quarter
    /// of itself on each side (within the joint's range), set by teaching and kept with the
    /// taught weights ([`crate::network::demonstrated_joint_scale`]). A grasp uses 13–39 % of
    /// most joints' ranges, and a fitted network's error is a share of the interval its output
    /// spans: the taught networks miss their labels by 1.4–2.3 % of the joints' ranges, while
    /// the teacher used as a controller needs ≤ 0.5 % to hold the ball on 19 of 20 placements
    /// (EXPERIMENTS.md). Demonstration-range normalisation of observations and actions is what
    /// robomimic does for behaviour cloning (Mandlekar et al. 2021).
    Demonstrated,
}

impl JointScale {
    fn is_range(&self) -> bool {
        *self == JointScale::Range
    }
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

impl Default for NetworkConfig {
    fn default() -> Self {
        NetworkConfig {
            kinesthetic_hidden: defaults::kinesthetic_hidden(),
            genetic_hidden: defaults::genetic_hidden(),
            phase_units: 0,
            arm_offset: None,
            finger_input: false,
            joint_scale: JointScale::Range,
            image_gain: defaults::image_gain(),
        }
    }
}

/// Which weights a run evolves.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Every weight evolved from random genes; no kinesthetic group.
    Pure,
    /// Kinesthetic weights fixed from the teaching file; only the genetic group evolves.
    Combined,
    /// Teaching only: nothing evolves (the reaching experiment).
    Taught,
}

/// Initial genes of the genetic group in combined mode.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Init {
    /// Uniform in [0, 255].
    Random,
    /// The gene closest to weight 0, so the network starts as taught (used with small mutations).
    Zero,
}

/// `[evolution] gene_map`: the weight each of a gene's 256 values stands for
/// ([`GeneMap::weight`](crate::network) is the map itself).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum GeneMap {
    /// The thesis' `w = −5 + 10·g/255`: ±5 at the ends, and no gene whose weight is 0 — the
    /// `zero` genes (127) give −0.0196, which moves a taught network's outputs by about 1.7 %
    /// of a joint's range (EXPERIMENTS.md, "the 'zero' genes").
    #[default]
    Thesis,
    /// Not in the thesis: `w = 10·(g − 128)/256`, from −5 to +4.96 in steps of 1/25.6, and gene
    /// 128 is exactly 0 — so `init = "zero"` starts evolution from the taught network itself.
    Centred,
}

impl GeneMap {
    fn is_thesis(&self) -> bool {
        *self == GeneMap::Thesis
    }
}

/// Which mutation operator makes offspring.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MutationKind {
    /// Each bit of each gene flips with a decaying probability.
    Bitflip,
    /// Each gene moves by a uniform integer in [-step, step].
    Small,
    /// Each offspring is made by `bitflip` or `small`, chosen with probability 0.5.
    Mixed,
}

/// The genetic algorithm (docs/algorithm.md#genetic-algorithm).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvolutionConfig {
    /// Default `combined`.
    #[serde(default = "defaults::mode")]
    pub mode: Mode,
    /// Default `random`.
    #[serde(default = "defaults::init")]
    pub init: Init,
    /// μ: parents kept each generation; each makes one offspring. Default 20.
    #[serde(default = "defaults::parents")]
    pub parents: usize,
    /// Generations a run lasts. Default 100.
    #[serde(default = "defaults::generations")]
    pub generations: u32,
    /// How a gene becomes a weight. Default `thesis`.
    #[serde(default, skip_serializing_if = "GeneMap::is_thesis")]
    pub gene_map: GeneMap,
    /// Default `bitflip`.
    #[serde(default = "defaults::mutation")]
    pub mutation: MutationKind,
    #[serde(default)]
    pub bitflip: BitflipConfig,
    #[serde(default)]
    pub small: SmallConfig,
    /// `mixed`: probability that an offspring is made by `bitflip`. Default 0.5.
    #[serde(default = "defaults::mixed_bitflip_probability")]
    pub mixed_bitflip_probability: f64,
    #[serde(default)]
    pub trials: TrialScheduleConfig,
    /// Alternating teaching and evolution (thesis ch. 5); absent: evolution only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub alternate: Option<AlternateConfig>,
}

/// `[evolution] alternate = { every = N, ... }`: every N generations the best individual is
/// watched on fresh placements, the teacher corrects it on the sub-task it fails first, and the
/// kinesthetic weights are re-fitted on the old and the new demonstrations (the thesis' chapter-5
/// "intelligent teacher"; `kinevo_sim::teaching::reteach`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AlternateConfig {
    /// Generations between two teaching phases: one comes before generations N, 2N, ...
    pub every: u32,
    /// Fresh placements the best individual is watched on. Default 8.
    #[serde(default = "defaults::alternate_watch")]
    pub watch: u32,
    /// Corrected demonstrations added per teaching phase. Default 4.
    #[serde(default = "defaults::alternate_demonstrations")]
    pub demonstrations: u32,
    /// Levenberg–Marquardt iterations of each re-fit, from the weights in force. Default 20.
    #[serde(default = "defaults::alternate_iterations")]
    pub iterations: usize,
}

impl Default for EvolutionConfig {
    fn default() -> Self {
        EvolutionConfig {
            mode: defaults::mode(),
            init: defaults::init(),
            parents: defaults::parents(),
            generations: defaults::generations(),
            gene_map: GeneMap::Thesis,
            mutation: defaults::mutation(),
            bitflip: BitflipConfig::default(),
            small: SmallConfig::default(),
            mixed_bitflip_probability: defaults::mixed_bitflip_probability(),
            trials: TrialScheduleConfig::default(),
            alternate: None,
        }
    }
}

/// `p_g = max(floor, initial · decay^g)`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BitflipConfig {
    /// Default 0.5.
    #[serde(default = "defaults::bitflip_initial")]
    pub initial: f64,
    /// Default 0.99 per generation.
    #[serde(default = "defaults::bitflip_decay")]
    pub decay: f64,
    /// Default 0.025.
    #[serde(default = "defaults::bitflip_floor")]
    pub floor: f64,
}

impl Default for BitflipConfig {
    fn default() -> Self {
        BitflipConfig {
            initial: defaults::bitflip_initial(),
            decay: defaults::bitflip_decay(),
            floor: defaults::bitflip_floor(),
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SmallConfig {
    /// Largest change of one gene. Default 10.
    #[serde(default = "defaults::small_step")]
    pub step: u8,
}

impl Default for SmallConfig {
    fn default() -> Self {
        SmallConfig {
            step: defaults::small_step(),
        }
    }
}

/// Trials per individual: start at `initial`; each time a generation's best fitness passes the
/// next threshold, every later generation uses `increment` more. Never lowered.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrialScheduleConfig {
    /// Default 4.
    #[serde(default = "defaults::trials_initial")]
    pub initial: u32,
    /// Default 4.
    #[serde(default = "defaults::trials_increment")]
    pub increment: u32,
    /// Increasing best-fitness thresholds. Default [0.5, 0.6, 0.7] (so 4 → 8 → 12 → 16).
    #[serde(default = "defaults::trials_thresholds")]
    pub thresholds: Vec<f64>,
}

impl Default for TrialScheduleConfig {
    fn default() -> Self {
        TrialScheduleConfig {
            initial: defaults::trials_initial(),
            increment: defaults::trials_increment(),
            thresholds: defaults::trials_thresholds(),
        }
    }
}

/// How the master scores a trial from its components.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FitnessConfig {
    /// An arithmetic expression over component names, as written in the thesis, e.g.
    /// `0.1*dist + 0.2*touch + 0.1*open_far*close_near + 0.5*grasp + 0.2*grasp_succ`.
    pub formula: String,
}

/// Kinesthetic teaching (docs/algorithm.md#kinesthetic-teaching): the demonstrations and the
/// Levenberg–Marquardt fit. Every `None` takes its task's default (reach 4 × 300 steps, τ 50; grasp
/// 10 × 320, τ 50; move 16 × 370, τ 40).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TeachingConfig {
    /// The teaching file written by `kinevo teach`, relative to the experiment file. A combined
    /// run without one is taught first and keeps the result in its run directory.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub file: Option<PathBuf>,
    /// Demonstration trials.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub demonstrations: Option<u32>,
    /// Steps per demonstration. Default: the task's `steps`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub steps: Option<u32>,
    /// Anticipation τ: inputs at t are mapped to the posture at t + τ.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub anticipation: Option<u32>,
    /// The teacher's push on the palm, newtons (`k` of `f = k·(b − p)/|b − p|`). Default 4.
    #[serde(default = "defaults::teacher_force")]
    pub force: f64,
    /// Add `[0, 1, 0]·sin(π t / 40)` to the push (thesis eq. 4.1), for varied trajectories.
    #[serde(default)]
    pub wave: bool,
    /// Levenberg–Marquardt stops after this many iterations ... Default 100: a cap, not the
    /// usual stop — the grasp fit reaches the tolerance in 40–80 (the thesis' Fig. 4.9 runs its
    /// fit to convergence too).
    #[serde(default = "defaults::lm_iterations")]
    pub max_iterations: usize,
    /// ... or once the mean squared error is below this. Default 1e-4.
    #[serde(default = "defaults::lm_tolerance")]
    pub tolerance: f64,
    /// Rounds of teacher labels on the network's own states after the first fit (DAgger; not in
    /// the thesis): see [`DaggerConfig`]. Absent: the thesis' teaching, demonstrations only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dagger: Option<DaggerConfig>,
}

/// `[teaching.dagger]`: the taught network drives the robot on fresh placements, and at the
/// states it reaches the teacher is asked what it would do — a copy of the world is taken there,
/// the teacher takes the arm in the copy and pushes it for τ steps from where it is, and the
/// posture it reaches is the label of the network's inputs in that state (Ross, Gordon & Bagnell
/// 2011, "DAgger"). The labels of every round join the demonstrations and Levenberg–Marquardt
/// re-fits the kinesthetic weights from those in force. The demonstrations show the teacher's
/// states only; the network, a few millimetres off, leaves them in closed loop and has never seen
/// a label where it goes (covariate shift): DAgger labels exactly those states, with the
/// teacher's answer, never the network's own motion.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DaggerConfig {
    /// Rounds of rollouts, labels and re-fit (1 to 20).
    pub rounds: u32,
    /// Rollouts of the network per round, each on a fresh placement of its own seed stream.
    #[serde(default = "defaults::dagger_rollouts")]
    pub rollouts: u32,
    /// A state is labelled every this many steps of a rollout (the teacher runs τ steps for each).
    #[serde(default = "defaults::dagger_label_every")]
    pub label_every: u32,
    /// Levenberg–Marquardt iterations per round's re-fit.
    #[serde(default = "defaults::dagger_iterations")]
    pub iterations: usize,
    /// Steps the teacher pushes the arm in the copy of the world before its posture is read as
    /// the label. Default: the teaching's anticipation τ, the thesis' label.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub horizon: Option<u32>,
    /// Label the demonstrations' own states with this teacher too, in place of the thesis'
    /// pairs (the posture τ steps on), so that the fit hears one teacher. Default false.
    #[serde(default)]
    pub relabel_demonstrations: bool,
    /// The teacher's push while labelling, as a multiple of `teaching.force`. Default 1.
    #[serde(default = "defaults::dagger_push")]
    pub push: f64,
    /// Steps ahead of the labelled state at which the teacher's finger command is read (0: the
    /// command it gives at once; at most τ, which is the thesis' label). The fingers close in
    /// about 10 steps, so a finger label τ = 50 steps ahead closes the hand before the palm is on
    /// the ball.
    /// Default: 10, or the horizon when it is shorter.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub finger_anticipation: Option<u32>,
}

impl Default for TeachingConfig {
    fn default() -> Self {
        TeachingConfig {
            file: None,
            demonstrations: None,
            steps: None,
            anticipation: None,
            force: defaults::teacher_force(),
            wave: false,
            max_iterations: defaults::lm_iterations(),
            tolerance: defaults::lm_tolerance(),
            dagger: None,
        }
    }
}

impl DaggerConfig {
    /// Steps the teacher runs in the copy: `horizon`, by default the teaching's anticipation τ.
    pub fn horizon(&self, teaching: &TeachingConfig, kind: TaskKind) -> u32 {
        self.horizon.unwrap_or_else(|| teaching.anticipation(kind))
    }

    /// Steps on at which the teacher's finger command is read: by default 10, at most the horizon.
    pub fn finger_anticipation(&self, horizon: u32) -> u32 {
        self.finger_anticipation.unwrap_or(10).min(horizon)
    }
}

impl TeachingConfig {
    pub fn demonstrations(&self, kind: TaskKind) -> u32 {
        self.demonstrations
            .unwrap_or(kind.defaults().demonstrations)
    }

    /// Steps per demonstration: by default those of a trial of the task.
    pub fn steps(&self, task: &TaskConfig) -> u32 {
        self.steps.unwrap_or_else(|| task.steps())
    }

    pub fn anticipation(&self, kind: TaskKind) -> u32 {
        self.anticipation.unwrap_or(kind.defaults().anticipation)
    }
}

pub(crate) mod defaults {
    use super::{Init, Mode, MutationKind};
    pub fn dagger_rollouts() -> u32 {
        20
    }
    pub fn dagger_label_every() -> u32 {
        4
    }
    pub fn dagger_iterations() -> usize {
        30
    }
    pub fn dagger_push() -> f64 {
        1.0
    }
    pub fn seed() -> u64 {
        1
    }
    pub fn grasp_success_distance() -> f64 {
        0.08
    }
    pub fn move_starts() -> super::MoveStart {
        super::MoveStart::TableOn
    }
    pub fn lift_height() -> f64 {
        0.01
    }
    pub fn kinesthetic_hidden() -> usize {
        8
    }
    pub fn genetic_hidden() -> usize {
        8
    }
    pub fn mode() -> Mode {
        Mode::Combined
    }
    pub fn init() -> Init {
        Init::Random
    }
    pub fn parents() -> usize {
        20
    }
    pub fn generations() -> u32 {
        100
    }
    pub fn mutation() -> MutationKind {
        MutationKind::Bitflip
    }
    pub fn mixed_bitflip_probability() -> f64 {
        0.5
    }
    pub fn bitflip_initial() -> f64 {
        0.5
    }
    pub fn bitflip_decay() -> f64 {
        0.99
    }
    pub fn bitflip_floor() -> f64 {
        0.025
    }
    pub fn teacher_force() -> f64 {
        4.0
    }
    pub fn image_gain() -> u32 {
        1
    }
    pub fn is_image_gain(gain: &u32) -> bool {
        *gain == image_gain()
    }
    pub fn alternate_watch() -> u32 {
        8
    }
    pub fn alternate_demonstrations() -> u32 {
        4
    }
    pub fn alternate_iterations() -> usize {
        20
    }
    pub fn lm_iterations() -> usize {
        100
    }
    pub fn lm_tolerance() -> f64 {
        1e-4
    }
    pub fn small_step() -> u8 {
        10
    }
    pub fn trials_initial() -> u32 {
        4
    }
    pub fn trials_increment() -> u32 {
        4
    }
    pub fn trials_thresholds() -> Vec<f64> {
        vec![0.5, 0.6, 0.7]
    }
}

impl Experiment {
    /// Parses and validates an experiment; `origin` names the source in error messages.
    pub fn from_toml(text: &str, origin: &Path) -> Result<Self, ExperimentError> {
        let experiment: Experiment = toml::from_str(text).map_err(|e| ExperimentError::Parse {
            path: origin.to_owned(),
            // toml's messages span several lines with a source excerpt; keep the first, which
            // names the field and the position.
            message: one_line(&e.to_string()),
        })?;
        // Checked with every default filled in, so that a window is checked against the
        // defaults it is combined with.
        let experiment = experiment.resolve();
        experiment.validate()?;
        Ok(experiment)
    }

    /// [`Experiment::from_toml`] for text without a file name.
    pub fn from_toml_str(text: &str) -> Result<Self, ExperimentError> {
        Self::from_toml(text, Path::new("<text>"))
    }

    /// Reads, parses and validates an experiment file.
    pub fn load(path: &Path) -> Result<Self, ExperimentError> {
        let text = std::fs::read_to_string(path).map_err(|source| ExperimentError::Read {
            path: path.to_owned(),
            source,
        })?;
        Self::from_toml(&text, path)
    }

    /// The same experiment with every task default written out, as stored in a run directory.
    pub fn resolve(mut self) -> Self {
        let t = &mut self.task;
        let d = t.kind.defaults();
        t.steps = Some(t.steps());
        if let Some(off) = d.table_off_steps {
            t.table_off_steps.get_or_insert(off);
        }
        if let Some((off, on)) = d.table_off_between {
            t.table_off_at.get_or_insert(off);
            t.table_on_at.get_or_insert(on);
        }
        self
    }

    /// The canonical TOML text of the resolved experiment.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("an experiment always serialises to TOML")
    }

    /// Hex SHA-256 over the canonical TOML and the fixed kinesthetic weights: what a worker must
    /// hold to be given jobs.
    pub fn content_hash(&self, kinesthetic_weights: &[f64]) -> String {
        let mut h = Sha256::new();
        h.update(self.to_toml().as_bytes());
        for w in kinesthetic_weights {
            h.update(w.to_bits().to_le_bytes());
        }
        hex::encode(h.finalize())
    }

    fn invalid(&self, message: impl Into<String>) -> ExperimentError {
        ExperimentError::Invalid {
            name: self.name.clone(),
            message: message.into(),
        }
    }

    /// `[teaching.dagger]`: every count in range, the finger's anticipation within τ.
    fn validate_dagger(&self, d: &DaggerConfig) -> Result<(), ExperimentError> {
        let kind = self.task.kind;
        let tau = self.teaching.anticipation(kind);
        for (name, value, range) in [
            ("rounds", u64::from(d.rounds), 1..=MAX_DAGGER_ROUNDS),
            ("rollouts", u64::from(d.rollouts), 1..=MAX_DEMONSTRATIONS),
            (
                "label_every",
                u64::from(d.label_every),
                1..=u64::from(self.task.steps().saturating_sub(1)),
            ),
            ("iterations", d.iterations as u64, 1..=1000),
            (
                "horizon",
                u64::from(d.horizon.unwrap_or(tau)),
                1..=u64::from(self.task.steps()),
            ),
            (
                "finger_anticipation",
                u64::from(d.finger_anticipation.unwrap_or(0)),
                0..=u64::from(d.horizon.unwrap_or(tau)),
            ),
        ] {
            if !range.contains(&value) {
                return Err(self.invalid(format!(
                    "teaching.dagger.{name} is {value}; it must be in {}..={}",
                    range.start(),
                    range.end()
                )));
            }
        }
        if !(d.push > 0.0 && d.push <= 10.0) {
            return Err(self.invalid(format!(
                "teaching.dagger.push is {}; it must be in (0, 10] (a multiple of teaching.force)",
                d.push
            )));
        }
        if self.evolution.alternate.is_some() {
            return Err(self.invalid(
                "teaching.dagger and evolution.alternate cannot be combined: a teaching phase re-fits from the demonstrations alone and would drop the DAgger labels; remove one of them",
            ));
        }
        if self.teaching.file.is_some() {
            return Err(self.invalid(
                "teaching.dagger is a way to teach, but teaching.file names a network already taught: remove one of them",
            ));
        }
        if self.evolution.mode == Mode::Pure {
            return Err(self
                .invalid("teaching.dagger needs a taught network: evolution.mode = \"combined\""));
        }
        if kind != TaskKind::Grasp {
            return Err(self.invalid("teaching.dagger's teacher labels the grasp only (approach, close, lift): it needs task.kind = \"grasp\""));
        }
        if self.network.phase_units > 0 {
            return Err(self.invalid("teaching.dagger and network.phase_units cannot be combined: the teacher gives no phase labels for the network's own states; set one of them to 0"));
        }
        Ok(())
    }

    /// Checks what serde cannot: ranges and consistency. Formula names are checked by the master,
    /// which owns the formula grammar.
    pub fn validate(&self) -> Result<(), ExperimentError> {
        let t = &self.task;
        if t.steps() == 0 {
            return Err(self.invalid("task.steps must be at least 1"));
        }
        if t.table_off_steps.is_some_and(|s| s > t.steps()) {
            return Err(self.invalid("task.table_off_steps must not exceed task.steps"));
        }
        if let (Some(off), Some(on)) = (t.table_off_at, t.table_on_at)
            && !(off < on && on <= t.steps())
        {
            return Err(self.invalid("need task.table_off_at < task.table_on_at <= task.steps"));
        }
        if !positive(t.grasp_success_distance) {
            return Err(self.invalid("task.grasp_success_distance must be positive (metres)"));
        }
        if !positive(t.lift_height) {
            return Err(self.invalid("task.lift_height must be positive (metres)"));
        }
        if t.move_starts == MoveStart::Lift && t.kind != TaskKind::Move {
            return Err(self.invalid("task.move_starts = \"lift\" needs kind = \"move\""));
        }
        let sc = &self.scene;
        for (name, value) in [
            ("ball_diameter", sc.ball_diameter),
            ("ball_mass", sc.ball_mass),
            ("arm_stiffness", sc.arm_stiffness),
            ("arm_damping", sc.arm_damping),
            ("arm_armature", sc.arm_armature),
            ("arm_max_speed", sc.arm_max_speed),
            ("arm_max_torque", sc.arm_max_torque),
            ("finger_stiffness", sc.finger_stiffness),
            ("finger_damping", sc.finger_damping),
            ("finger_closure", sc.finger_closure),
        ] {
            if !positive(value) {
                return Err(self.invalid(format!("scene.{name} must be a positive number")));
            }
        }
        let [gx, gy] = sc.move_goal;
        let on_table = |v: f64, r: [f64; 2]| v.is_finite() && r[0] <= v && v <= r[1];
        if !on_table(gx, sc.table_x) || !on_table(gy, sc.table_y) {
            return Err(self.invalid("scene.move_goal must be [x, y] on the table (within scene.table_x and scene.table_y)"));
        }
        if !non_negative(sc.friction) || !sc.table_top.is_finite() {
            return Err(self.invalid("scene.friction must be >= 0 and scene.table_top finite"));
        }
        if sc.solver_iterations == 0 || sc.pgs_iterations == 0 {
            return Err(
                self.invalid("scene.solver_iterations and scene.pgs_iterations must be at least 1")
            );
        }
        let ordered = |r: [f64; 2]| r[0].is_finite() && r[1].is_finite() && r[0] < r[1];
        if !ordered(sc.table_x)
            || !ordered(sc.table_y)
            || sc
                .areas
                .iter()
                .any(|a| !ordered([a[0], a[1]]) || !ordered([a[2], a[3]]))
        {
            return Err(self
                .invalid("scene.table_x, table_y and every area need [min, max] with min < max"));
        }
        let te = &self.teaching;
        if !non_negative(te.force) || !non_negative(te.tolerance) {
            return Err(self.invalid("teaching.force and teaching.tolerance must be >= 0"));
        }
        // Pure evolution never teaches: its teaching settings are not used.
        if self.evolution.mode != Mode::Pure
            && (te.steps(t) == 0 || te.anticipation(t.kind) >= te.steps(t))
        {
            return Err(self.invalid(
                "teaching needs steps >= 1 and anticipation < steps (teaching.steps defaults to task.steps)",
            ));
        }
        if let Some(r) = self.network.arm_offset
            && !(r > 0.0 && r <= 1.0)
        {
            return Err(self.invalid(format!(
                "network.arm_offset is {r}; it must be in (0, 1] (a share of each joint's range)"
            )));
        }
        if self.network.joint_scale == JointScale::Demonstrated {
            if self.evolution.mode == Mode::Pure {
                return Err(self.invalid(
                    "network.joint_scale = \"demonstrated\" scales by the demonstrations, which pure evolution has none of: use evolution.mode = \"combined\" or \"taught\", or joint_scale = \"range\"",
                ));
            }
            if self.network.arm_offset.is_some() {
                return Err(self.invalid(
                    "network.joint_scale = \"demonstrated\" scales posture outputs; it cannot be combined with network.arm_offset",
                ));
            }
        }
        if !(1..=100).contains(&self.network.image_gain) {
            return Err(self.invalid(format!(
                "network.image_gain is {}; it must be in 1..=100 (1 is the thesis' image inputs)",
                self.network.image_gain
            )));
        }
        if self.network.finger_input && t.kind == TaskKind::Reach {
            return Err(self.invalid(
                "network.finger_input needs a finger output: task.kind = \"grasp\" or \"move\"",
            ));
        }
        if let Some(d) = &te.dagger {
            self.validate_dagger(d)?;
        }
        let ev = &self.evolution;
        if ev.parents == 0 {
            return Err(self.invalid("evolution.parents must be at least 1"));
        }
        if ev.small.step == 0 && ev.mutation != MutationKind::Bitflip {
            return Err(self.invalid(
                "evolution.small.step is 0: small mutations would copy their parent; use 1 to 255",
            ));
        }
        if ev.trials.initial == 0 {
            return Err(self.invalid("evolution.trials.initial must be at least 1"));
        }
        // Sizes far beyond any experiment of the thesis are typos, and would make the master or a
        // worker allocate without bound: refuse them with the limit rather than run out of memory.
        let most_trials = u64::from(ev.trials.initial)
            + u64::from(ev.trials.increment) * ev.trials.thresholds.len() as u64;
        for (name, value, limit) in [
            ("evolution.parents", ev.parents as u64, MAX_PARENTS),
            (
                "trials per individual (initial + increment × thresholds)",
                most_trials,
                MAX_TRIALS,
            ),
            ("task.steps", u64::from(t.steps()), MAX_STEPS),
            (
                "network.kinesthetic_hidden",
                self.network.kinesthetic_hidden as u64,
                MAX_HIDDEN,
            ),
            (
                "network.genetic_hidden",
                self.network.genetic_hidden as u64,
                MAX_HIDDEN,
            ),
            (
                "network.phase_units",
                self.network.phase_units as u64,
                crate::phase::MAX_PHASE_UNITS as u64,
            ),
            (
                "teaching.demonstrations",
                u64::from(te.demonstrations(t.kind)),
                MAX_DEMONSTRATIONS,
            ),
            ("teaching.steps", u64::from(te.steps(t)), MAX_STEPS),
        ] {
            if value > limit {
                return Err(self.invalid(format!("{name} is {value}; at most {limit} is accepted")));
            }
        }
        let thresholds = &ev.trials.thresholds;
        if thresholds.iter().any(|t| !t.is_finite()) || thresholds.windows(2).any(|w| w[0] >= w[1])
        {
            return Err(self.invalid("evolution.trials.thresholds must be increasing"));
        }
        let b = &ev.bitflip;
        for (name, p) in [
            ("initial", b.initial),
            ("floor", b.floor),
            ("decay", b.decay),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return Err(self.invalid(format!("evolution.bitflip.{name} must be in [0, 1]")));
            }
        }
        if !(0.0..=1.0).contains(&ev.mixed_bitflip_probability) {
            return Err(self.invalid("evolution.mixed_bitflip_probability must be in [0, 1]"));
        }
        let n = &self.network;
        match ev.mode {
            Mode::Pure if n.genetic_hidden == 0 => {
                return Err(self.invalid("pure mode needs network.genetic_hidden >= 1"));
            }
            Mode::Combined if n.kinesthetic_hidden == 0 || n.genetic_hidden == 0 => {
                return Err(self.invalid(
                    "combined mode needs network.kinesthetic_hidden and network.genetic_hidden >= 1",
                ));
            }
            Mode::Taught if n.kinesthetic_hidden == 0 => {
                return Err(self.invalid("taught mode needs network.kinesthetic_hidden >= 1"));
            }
            _ => {}
        }
        if let Some(a) = &ev.alternate {
            if ev.mode != Mode::Combined {
                return Err(self.invalid(
                    "evolution.alternate re-teaches the kinesthetic group while the genetic one \
                     evolves: it needs mode = \"combined\"",
                ));
            }
            if a.every == 0 || a.watch == 0 || a.demonstrations == 0 || a.iterations == 0 {
                return Err(self.invalid(
                    "evolution.alternate's every, watch, demonstrations and iterations must be at \
                     least 1",
                ));
            }
            if u64::from(a.watch) > MAX_TRIALS
                || u64::from(a.demonstrations) > MAX_DEMONSTRATIONS
                || a.iterations as u64 > MAX_DEMONSTRATIONS
            {
                return Err(self.invalid("evolution.alternate asks for too much work per phase"));
            }
        }
        Ok(())
    }
}

/// Upper bounds of [`Experiment::validate`]: each about 100× the largest the thesis used.
const MAX_PARENTS: u64 = 10_000;
const MAX_TRIALS: u64 = 10_000;
const MAX_STEPS: u64 = 1_000_000;
const MAX_HIDDEN: u64 = 10_000;
const MAX_DEMONSTRATIONS: u64 = 100_000;
/// DAgger rounds beyond this only add labels where the network already goes.
const MAX_DAGGER_ROUNDS: u64 = 20;

fn positive(x: f64) -> bool {
    x.is_finite() && x > 0.0
}

fn non_negative(x: f64) -> bool {
    x.is_finite() && x >= 0.0
}

/// toml's messages span several lines with a source excerpt; fold them into one line that keeps
/// the position, the offending source line and the reason ("unknown field `x`, expected ...").
fn one_line(message: &str) -> String {
    let lines: Vec<&str> = message
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect();
    let Some((first, rest)) = lines.split_first() else {
        return String::new();
    };
    let first = first.trim_start_matches("TOML parse error at ");
    let source = rest
        .iter()
        .find_map(|l| {
            l.split_once(" | ")
                .filter(|(n, _)| n.trim().parse::<u32>().is_ok())
        })
        .map(|(_, text)| text.trim());
    let reason = rest
        .last()
        .filter(|l| !l.starts_with('|') && !l.contains(" | "));
    match (source, reason) {
        (Some(source), Some(reason)) => format!("{first} (`{source}`): {reason}"),
        (None, Some(reason)) => format!("{first}: {reason}"),
        _ => first.to_owned(),
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    pub(crate) fn minimal(kind: &str, mode: &str) -> Experiment {
        Experiment::from_toml_str(&format!(
            "name = \"t\"\n[task]\nkind = \"{kind}\"\n[evolution]\nmode = \"{mode}\"\n\
             [fitness]\nformula = \"dist\"\n"
        ))
        .unwrap()
    }

    #[test]
    fn defaults_follow_the_thesis() {
        let e = minimal("move", "combined");
        assert_eq!(e.task.steps, Some(370));
        assert_eq!(e.task.table_off_at, Some(200));
        assert_eq!(e.task.table_on_at, Some(220));
        assert_eq!(e.evolution.trials.thresholds, vec![0.5, 0.6, 0.7]);
        assert_eq!(e.evolution.bitflip.floor, 0.025);
    }

    #[test]
    fn unknown_field_is_rejected_with_its_name() {
        let err = Experiment::from_toml_str(
            "name = \"t\"\n[task]\nkind = \"grasp\"\nstepz = 3\n[fitness]\nformula = \"dist\"\n",
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("stepz"), "{err}");
        assert!(!err.contains('\n'), "{err}");
    }

    #[test]
    fn negative_trials_are_rejected() {
        let err = Experiment::from_toml_str(
            "name = \"t\"\n[task]\nkind = \"grasp\"\n[evolution.trials]\ninitial = -4\n\
             [fitness]\nformula = \"dist\"\n",
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("initial"), "{err}");
    }

    #[test]
    fn nonsense_scene_and_teaching_values_are_rejected() {
        for (section, line, mentions) in [
            ("scene", "ball_mass = -1.0", "ball_mass"),
            ("scene", "solver_iterations = 0", "solver_iterations"),
            ("scene", "table_x = [0.1, -0.1]", "table_x"),
            ("teaching", "anticipation = 400", "anticipation"),
            ("scene", "move_goal = [0.5, 0.0]", "move_goal"),
            ("evolution.trials", "thresholds = [0.5, nan]", "thresholds"),
        ] {
            let text = format!(
                "name = \"t\"\n[task]\nkind = \"grasp\"\n[{section}]\n{line}\n[fitness]\nformula = \"dist\"\n"
            );
            let err = Experiment::from_toml_str(&text).unwrap_err().to_string();
            assert!(err.contains(mentions), "{line}: {err}");
        }
    }

    #[test]
    fn teaching_levers_out_of_range_or_combined_wrongly_are_refused_naming_the_field() {
        for (kind, extra, mentions) in [
            (
                "grasp",
                "[teaching.dagger]\nrounds = 0\n",
                "teaching.dagger.rounds is 0",
            ),
            (
                "grasp",
                "[teaching.dagger]\nrounds = 2\nrollouts = 0\n",
                "teaching.dagger.rollouts",
            ),
            (
                "grasp",
                "[teaching.dagger]\nrounds = 2\nlabel_every = 0\n",
                "label_every",
            ),
            (
                "grasp",
                "[teaching.dagger]\nrounds = 2\nhorizon = 400\n",
                "teaching.dagger.horizon is 400",
            ),
            (
                "grasp",
                "[teaching.dagger]\nrounds = 2\nhorizon = 20\nfinger_anticipation = 30\n",
                "finger_anticipation is 30; it must be in 0..=20",
            ),
            (
                "move",
                "[teaching.dagger]\nrounds = 2\n",
                "task.kind = \"grasp\"",
            ),
            (
                "grasp",
                "[teaching]\nfile = \"t.json\"\n[teaching.dagger]\nrounds = 2\n",
                "teaching.file",
            ),
            (
                "grasp",
                "[teaching.dagger]\nrounds = 2\nlabel_every = 320\n",
                "label_every is 320",
            ),
            (
                "grasp",
                "[network]\nphase_units = 2\n[teaching.dagger]\nrounds = 2\n",
                "network.phase_units",
            ),
            (
                "grasp",
                "[network]\narm_offset = -0.1\n",
                "network.arm_offset is -0.1",
            ),
            (
                "grasp",
                "[network]\narm_offset = 1.5\n",
                "network.arm_offset",
            ),
            (
                "reach",
                "[network]\nfinger_input = true\n",
                "network.finger_input",
            ),
            (
                "grasp",
                "mutation = \"small\"\n[evolution.small]\nstep = 0\n",
                "evolution.small.step is 0",
            ),
            (
                "grasp",
                "[network]\narm_offset = 0.2\njoint_scale = \"demonstrated\"\n",
                "cannot be combined with network.arm_offset",
            ),
            (
                "grasp",
                "[network]\njoint_scale = \"demonstrations\"\n",
                "joint_scale",
            ),
            (
                "grasp",
                "[network]\nimage_gain = 0\n",
                "network.image_gain is 0; it must be in 1..=100",
            ),
        ] {
            let text = format!(
                "name = \"t\"\n[task]\nkind = \"{kind}\"\n[evolution]\nmode = \"combined\"\n\
                 {extra}[fitness]\nformula = \"dist\"\n"
            );
            let err = Experiment::from_toml_str(&text).unwrap_err().to_string();
            assert!(err.contains(mentions), "{extra}: {err}");
            assert!(!err.contains('\n'), "one line: {err}");
        }
    }

    #[test]
    fn a_demonstrated_joint_scale_is_refused_for_pure_evolution() {
        let err = Experiment::from_toml_str(
            "name = \"t\"\n[task]\nkind = \"grasp\"\n[evolution]\nmode = \"pure\"\n\
             [network]\njoint_scale = \"demonstrated\"\n[fitness]\nformula = \"dist\"\n",
        )
        .unwrap_err()
        .to_string();
        assert!(
            err.contains("network.joint_scale") && err.contains("pure"),
            "{err}"
        );
        assert!(!err.contains('\n'), "one line: {err}");
    }

    #[test]
    fn the_new_teaching_levers_leave_the_thesis_experiments_hash_alone() {
        // Absent, they are left out of the canonical text, so every earlier run keeps its hash.
        let e = minimal("grasp", "combined");
        for lever in [
            "dagger",
            "finger_input",
            "gene_map",
            "joint_scale",
            "image_gain",
        ] {
            assert!(!e.to_toml().contains(lever), "{lever}");
        }
        let with = Experiment::from_toml_str(
            "name = \"t\"\n[task]\nkind = \"grasp\"\n[evolution]\nmode = \"combined\"\n\
             gene_map = \"centred\"\n[network]\nfinger_input = true\njoint_scale = \"demonstrated\"\nimage_gain = 10\n\
             [teaching.dagger]\nrounds = 2\n\
             [fitness]\nformula = \"dist\"\n",
        )
        .unwrap();
        assert_ne!(e.content_hash(&[]), with.content_hash(&[]));
        assert_eq!(Experiment::from_toml_str(&with.to_toml()).unwrap(), with);
    }

    #[test]
    fn a_lift_height_of_zero_is_rejected() {
        let err = Experiment::from_toml_str(
            "name = \"t\"\n[task]\nkind = \"move\"\nmove_starts = \"lift\"\nlift_height = 0.0\n\
             [fitness]\nformula = \"move\"\n",
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("lift_height"), "{err}");
    }

    #[test]
    fn resolved_toml_round_trips_and_hash_covers_weights() {
        let e = minimal("grasp", "combined");
        let again = Experiment::from_toml_str(&e.to_toml()).unwrap();
        assert_eq!(e, again);
        assert_eq!(e.content_hash(&[]), again.content_hash(&[]));
        assert_ne!(e.content_hash(&[]), e.content_hash(&[0.5]));
    }
}
