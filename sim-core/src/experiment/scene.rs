//! `[scene]`: the physical scene's numbers.

use serde::{Deserialize, Serialize};

/// The physical scene (docs/robot.md, docs/physics.md#scene-settings). Lengths in metres, masses in
/// kg, angles in degrees, gains in N·m/rad and N·m·s/rad. Defaults are the settings measured
/// (docs/physics.md#sub-steps-and-pgs-iterations) to hold the ball.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SceneConfig {
    /// Physics sub-steps per 0.01 s control step (rapier's `num_solver_iterations`). Default 2.
    /// Sub-steps are what a step costs (every one solves every row, and with
    /// `linearized_joint_substeps = false` rebuilds every joint's rows too); PGS iterations are
    /// cheaper. The grasp proof's 20 placements held: 2 sub-steps × 3 PGS
    /// iterations 20 (also at friction 0.9), 2 × 2 17 (16 re-measured on 2026-12-23), 3 × 2 20
    /// at 1.25× the cost, 1 × 6 none.
    pub solver_iterations: usize,
    /// rapier's `num_internal_pgs_iterations` per sub-step. Default 3.
    pub pgs_iterations: usize,
    /// rapier's `num_internal_stabilization_iterations` per sub-step: the position-error pass
    /// after the velocity iterations. Default 1 (rapier's). Written to files only when changed.
    #[serde(skip_serializing_if = "is_one")]
    pub stabilization_iterations: usize,
    /// rapier's `warmstart_joints`: each sub-step starts the joints' impulses from the last
    /// step's instead of from zero, as it does for contacts. Default false (rapier's). Written to
    /// files only when set.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub warmstart_joints: bool,
    /// The joints' constraint rows built once a control step, at its first sub-step, and
    /// moved along their Jacobians by the bodies' displacement at each later one (kinevo's
    /// rapier patch, `linearized_joint_substeps`), as rapier already moves the contacts' rows.
    /// `false` is upstream rapier: every joint's rows rebuilt from the new poses at every
    /// sub-step. Default true: about 10 % fewer instructions a grasp step, the grasp proof's 20
    /// placements held either way, and the same taught networks hold as many held-out balls
    /// (docs/physics.md#joint-rows-once-a-step-a-rapier-patch). `warmstart_joints` needs it false (warm-started
    /// rows are rebuilt at every sub-step). Written to files only when false.
    #[serde(skip_serializing_if = "is_true")]
    pub linearized_joint_substeps: bool,
    /// The broad phase without a tree (kinevo's rapier patch, `BroadPhaseBvh::flat`): the pairs
    /// the collision groups allow (the robot's 22 colliders with the table and the ball, the ball
    /// with the table and the floor) are listed when a filter input changes (a group, as the
    /// table window's) and their AABBs tested every step.
    /// `false` is upstream rapier's BVH, which keeps a tree of every collider up to date and
    /// walks it for overlapping pairs, most of them the robot's own, which the groups then drop.
    /// Written to files only when false.
    #[serde(skip_serializing_if = "is_true")]
    pub flat_broad_phase: bool,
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
            stabilization_iterations: 1,
            warmstart_joints: false,
            linearized_joint_substeps: true,
            flat_broad_phase: true,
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

fn is_true(b: &bool) -> bool {
    *b
}

fn is_one(n: &usize) -> bool {
    *n == 1
}
