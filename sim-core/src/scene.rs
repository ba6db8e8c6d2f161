//! The physical scene in rapier3d: an iCub-like torso and right arm fixed in front of a table, a
//! hand with real phalanges, and a ball. Built as the measurements of docs/physics.md showed it
//! holds a ball (the values, and why each, are [`SceneConfig`]'s):
//!
//! - the torso + arm as a chain of **impulse revolute joints** from the iKin DH table, every joint
//!   a `ForceBased` PD position motor, every link carrying the joint's armature (reflected rotor
//!   inertia, as MuJoCo's `armature`). A reduced-coordinate multibody arm was exact but cost 1.8×
//!   the instructions per step: rapier rebuilds its mass matrix every sub-step and solves against
//!   it for every constraint row. Solved link by link, the chain needs the armature to keep its
//!   light links on their axes (the palm lands within 5 mm of the encoders' forward kinematics
//!   while moving) and enough damping to keep the torso from swaying under the arm;
//! - the hand (palm with 4 touch patches) on the arm's last link, the fingers as impulse
//!   revolute joints on it, capsule phalanges with `ForceBased` motors, a truly opposing
//!   two-phalanx thumb;
//! - a few sub-steps and internal PGS iterations per [`DT`] control step;
//! - arm set-points slewed at a bounded speed, as the robot's position control does;
//! - robot–robot contacts off; the hand, the forearm, the upper arm and the chest collide with the
//!   table and the ball (capsules on the DH segments; upper arm and forearm radii from iCub_SIM,
//!   the chest's chosen here), so the arm cannot pass through the table and the forearm can push
//!   or trap the ball (the thesis' pure run did, §4.6.2). The capsules carry no mass: the links'
//!   masses stay where the URDF puts them. The table's collider can be switched off and on.
//!
//! The palm frame is the DH chain's last frame: x towards the fingers, z out of the palm face.

mod build;
mod view;

pub use view::{BodyPose, BodyRole, SceneView, ViewBody, ViewPart, ViewShape};

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rapier3d::prelude::*;

use crate::experiment::SceneConfig;
use crate::kinematics::{ARM_DOF, ARM_JOINTS, RIGHT_ARM, TORSO_ROLL, h0};

/// The control step.
pub const DT: f64 = 0.01;

const ROBOT: Group = Group::GROUP_1;
const TABLE: Group = Group::GROUP_2;
const OBJECT: Group = Group::GROUP_3;
const FLOOR: Group = Group::GROUP_4;

fn robot_groups() -> InteractionGroups {
    InteractionGroups::new(ROBOT, TABLE | OBJECT, InteractionTestMode::And)
}
fn table_groups() -> InteractionGroups {
    InteractionGroups::new(TABLE, ROBOT | OBJECT, InteractionTestMode::And)
}
fn object_groups() -> InteractionGroups {
    InteractionGroups::new(OBJECT, ROBOT | TABLE | FLOOR, InteractionTestMode::And)
}
fn floor_groups() -> InteractionGroups {
    InteractionGroups::new(FLOOR, OBJECT, InteractionTestMode::And)
}

/// Masses of the arm's links (URDF iCubGazeboV2_5, docs/robot.md#link-masses), by DH link; the
/// locked torso roll's mass goes to the pitch link, the chest's to the yaw link.
const LINK_MASS: [f32; 10] = [
    0.671 + 0.426,
    0.0,
    7.638,
    0.115,
    0.238,
    0.359 + 0.745,
    0.268,
    0.635,
    0.036,
    0.05,
];
/// The rest of r_hand's 0.248 kg sits on the last link, with the palm.
const HAND_MASS: f32 = 0.198;

/// The arm's colliding links: (DH link index, capsule radius). Each capsule runs along the link's
/// DH segment, from its joint to the next frame's origin. Chest: the torso-yaw link, the spine up
/// to the shoulders, 14 cm wide (chosen here; the iCub's chest is about 0.2 m wide); upper arm and
/// forearm: iCub_SIM's cylinders (r 0.026 and 0.02, docs/robot.md#arm-colliders).
const ARM_CAPSULES: [(usize, f32); 3] = [
    (CHEST_LINK, 0.07),
    (UPPER_ARM_LINK, 0.026),
    (FOREARM_LINK, 0.02),
];
/// DH links (indices into RIGHT_ARM) that end at the chest top, the elbow and the wrist.
const CHEST_LINK: usize = 2;
const UPPER_ARM_LINK: usize = 5;
const FOREARM_LINK: usize = 7;

/// Number of fingers (thumb last) and of touch patches on the palm.
pub const FINGERS: usize = 5;
pub const PALM_PATCHES: usize = 4;

/// Palm box half-extents: 7 cm long, 7.2 cm wide (four 18 mm fingers), 2 cm thick.
const PALM_HALF: [f32; 3] = [0.035, 0.036, 0.01];
/// Finger phalanges (length, radius, mass): the hand that held the ball,
/// docs/physics.md#holding-the-ball.
const FINGER_PHALANGES: [(f32, f32, f32); 3] = [
    (0.035, 0.009, 0.03),
    (0.025, 0.009, 0.02),
    (0.020, 0.009, 0.015),
];
const THUMB_PHALANGES: [(f32, f32, f32); 2] = [(0.035, 0.011, 0.03), (0.030, 0.011, 0.02)];

pub(crate) fn to_pose(iso: &Isometry3<f64>) -> Pose {
    let t = iso.translation.vector;
    let q = iso.rotation.quaternion();
    Pose::from_parts(
        Vector::new(t.x as f32, t.y as f32, t.z as f32),
        Rotation::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32).normalize(),
    )
}

pub(crate) fn to_iso(pose: &Pose) -> Isometry3<f64> {
    let t = pose.translation;
    let r = pose.rotation;
    Isometry3::from_parts(
        Translation3::new(f64::from(t.x), f64::from(t.y), f64::from(t.z)),
        UnitQuaternion::new_normalize(nalgebra::Quaternion::new(
            f64::from(r.w),
            f64::from(r.x),
            f64::from(r.y),
            f64::from(r.z),
        )),
    )
}

/// A freed arm joint: only viscous damping (a velocity motor towards 0); rapier locks a joint
/// whose motor has zero gains, so without damping the motor axis is removed.
fn free_joint(data: &mut GenericJoint, damping: f64) {
    if damping > 0.0 {
        data.set_motor_velocity(JointAxis::AngX, 0.0, damping as f32);
    } else {
        data.motor_axes.remove(JointAxesMask::ANG_X);
    }
}

fn vec3(v: Vector) -> Vector3<f64> {
    Vector3::new(f64::from(v.x), f64::from(v.y), f64::from(v.z))
}

/// One finger: its joints (base first) and phalanx colliders (tip last).
#[derive(Clone, Debug)]
struct Finger {
    joints: Vec<ImpulseJointHandle>,
    colliders: Vec<ColliderHandle>,
}

/// What the hand feels in one step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Contacts {
    /// Palm patches touching anything but the robot (force > 0).
    pub palm_patches: [bool; PALM_PATCHES],
    /// Fingertips (thumb last) touching anything but the robot.
    pub fingertips: [bool; FINGERS],
    /// Some palm patch presses on the ball.
    pub palm_on_ball: bool,
    /// Fingertips pressing on the ball.
    pub fingertips_on_ball: [bool; FINGERS],
    /// Some arm capsule (forearm, upper arm, chest) presses on the ball.
    pub arm_on_ball: bool,
    /// Sum of the normal contact forces between the robot (hand and arm) and anything else, in
    /// newtons: eq. 4.9's inner sum over objects.
    pub robot_force: f64,
}

/// The whole scene of one trial.
pub struct Scene {
    world: PhysicsWorld,
    config: SceneConfig,
    arm: [ImpulseJointHandle; ARM_DOF],
    /// Viscous damping of the freed arm joints (kinesthetic teaching), N·m·s/rad.
    free_damping: f64,
    /// The body of every moving DH link (None for the locked torso roll), by RIGHT_ARM index.
    links: [Option<RigidBodyHandle>; RIGHT_ARM.len()],
    arm_colliders: Vec<ColliderHandle>,
    hand: RigidBodyHandle,
    palm: [ColliderHandle; PALM_PATCHES],
    fingers: Vec<Finger>,
    ball: RigidBodyHandle,
    ball_collider: ColliderHandle,
    table: ColliderHandle,
    closure: f64,
    /// The set-points the motors hold now, slewing towards the requested ones.
    set_points: [f64; ARM_DOF],
    arm_free: bool,
}

impl std::fmt::Debug for Scene {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Scene")
            .field("bodies", &self.world.bodies.len())
            .field("closure", &self.closure)
            .finish_non_exhaustive()
    }
}

/// A copy of the world as it is now, to run on from this step without touching the original: a
/// teacher asked what it would do from a state the network reached runs on a clone
/// (`crate::dagger`). The pipelines are workspaces rebuilt fresh; warm-start impulses live in
/// the narrow phase's manifolds (and, with `[scene] warmstart_joints`, in the impulse joints),
/// and are copied with them.
impl Clone for Scene {
    fn clone(&self) -> Scene {
        let w = &self.world;
        let world = PhysicsWorld {
            gravity: w.gravity,
            integration_parameters: w.integration_parameters,
            islands: w.islands.clone(),
            broad_phase: w.broad_phase.clone(),
            narrow_phase: w.narrow_phase.clone(),
            bodies: w.bodies.clone(),
            colliders: w.colliders.clone(),
            impulse_joints: w.impulse_joints.clone(),
            multibody_joints: w.multibody_joints.clone(),
            soft_bodies: w.soft_bodies.clone(),
            ..PhysicsWorld::default()
        };
        Scene {
            world,
            config: self.config.clone(),
            arm: self.arm,
            free_damping: self.free_damping,
            links: self.links,
            arm_colliders: self.arm_colliders.clone(),
            hand: self.hand,
            palm: self.palm,
            fingers: self.fingers.clone(),
            ball: self.ball,
            ball_collider: self.ball_collider,
            table: self.table,
            closure: self.closure,
            set_points: self.set_points,
            arm_free: self.arm_free,
        }
    }
}

impl Scene {
    /// Targets for the 9 arm joints, clamped to their ranges; each motor's set-point moves
    /// towards its target by at most `arm_max_speed` per second.
    pub fn set_arm_targets(&mut self, q: &[f64; ARM_DOF]) {
        if self.arm_free {
            return;
        }
        let (k, d) = (
            self.config.arm_stiffness as f32,
            self.config.arm_damping as f32,
        );
        let max_step = self.config.arm_max_speed.to_radians() * DT;
        for (i, &h) in self.arm.iter().enumerate() {
            let l = &RIGHT_ARM[ARM_JOINTS[i]];
            let target = l.clamp(q[i]);
            let sp = &mut self.set_points[i];
            *sp += (target - *sp).clamp(-max_step, max_step);
            // Without waking the bodies (none can sleep) or re-linking the joint's island (a
            // motor cannot change it): kinevo's rapier patch, vendor/README.md item 11.
            let set =
                self.world
                    .impulse_joints
                    .set_motor_position(h, JointAxis::AngX, *sp as f32, k, d);
            assert!(set, "arm joint");
        }
    }

    /// Frees the arm and torso joints (kinesthetic teaching: a teacher's force moves the arm) or
    /// gives them back their motors, holding the current pose. A freed joint keeps only the
    /// viscous damping of [`Scene::compensate_gravity`] (a velocity motor towards 0); rapier locks
    /// a joint whose motor has zero gains, so without damping the motor axis is removed.
    pub fn set_arm_free(&mut self, free: bool) {
        if free == self.arm_free {
            return;
        }
        self.arm_free = free;
        let current = self.arm_angles();
        let (k, d) = (
            self.config.arm_stiffness as f32,
            self.config.arm_damping as f32,
        );
        for (i, &h) in self.arm.iter().enumerate() {
            let data = &mut self
                .world
                .impulse_joints
                .get_mut(h, true)
                .expect("arm joint")
                .data;
            if free {
                free_joint(data, self.free_damping);
            } else {
                data.set_motor_position(JointAxis::AngX, current[i] as f32, k, d);
            }
        }
        self.set_points = current;
    }

    /// Kinesthetic teaching: switches gravity off for every robot body (the compensation a
    /// person's hand gives a compliant robot) and sets the freed arm joints' viscous damping
    /// (N·m·s/rad), so that the teacher's force alone moves the arm.
    pub fn compensate_gravity(&mut self, joint_damping: f64) {
        let ball = self.ball;
        let handles: Vec<RigidBodyHandle> = self
            .world
            .bodies
            .iter()
            .map(|(h, _)| h)
            .filter(|&h| h != ball)
            .collect();
        for h in handles {
            self.world.bodies[h].set_gravity_scale(0.0, true);
        }
        self.free_damping = joint_damping;
        if self.arm_free {
            for &h in &self.arm {
                free_joint(
                    &mut self
                        .world
                        .impulse_joints
                        .get_mut(h, true)
                        .expect("arm joint")
                        .data,
                    joint_damping,
                );
            }
        }
    }

    /// The set-points the arm motors hold now (radians; slewing towards the last targets).
    pub fn arm_set_points(&self) -> [f64; ARM_DOF] {
        self.set_points
    }

    /// Stops every robot body where it is (velocities to zero), the ball untouched: a teacher
    /// taking hold of a moving arm (`crate::dagger`), so that what follows is the teacher's push
    /// rather than the momentum the motors gave the arm.
    pub fn stop_robot(&mut self) {
        let ball = self.ball;
        for (h, body) in self.world.bodies.iter_mut() {
            if h != ball && body.is_dynamic() {
                body.set_linvel(Vector::ZERO, true);
                body.set_angvel(Vector::ZERO, true);
            }
        }
    }

    /// The teacher's hand on the palm for the coming step: a force (N) at the palm centre and a
    /// torque (N·m), both in the root frame.
    pub fn push_palm(&mut self, force: &Vector3<f64>, torque: &Vector3<f64>) {
        let body = &mut self.world.bodies[self.hand];
        body.reset_forces(true);
        body.reset_torques(true);
        body.add_force(
            Vector::new(force.x as f32, force.y as f32, force.z as f32),
            true,
        );
        body.add_torque(
            Vector::new(torque.x as f32, torque.y as f32, torque.z as f32),
            true,
        );
    }

    /// Angular velocity of the palm, rad/s.
    pub fn palm_angular_velocity(&self) -> Vector3<f64> {
        vec3(self.world.bodies[self.hand].angvel())
    }

    /// Mean finger closure in [0, 1] as the finger output would command it (1 − extension).
    pub fn finger_closure(&self) -> f64 {
        1.0 - self.finger_extension()
    }

    /// The closure the finger motors are commanded to, in [0, 1] (the finger output's value).
    pub fn commanded_closure(&self) -> f64 {
        self.closure
    }

    /// Finger closure in [0, 1]: 0 open, 1 every joint at `finger_closure`.
    pub fn set_finger_closure(&mut self, closure: f64) {
        let closure = closure.clamp(0.0, 1.0);
        self.closure = closure;
        let target = (closure * self.config.finger_closure.to_radians()) as f32;
        let (k, d) = (
            self.config.finger_stiffness as f32,
            self.config.finger_damping as f32,
        );
        // As `set_arm_targets` does: without waking the bodies (no robot body can sleep,
        // `can_sleep(false)`, and a wake-up request is two hash-set inserts a joint, every step:
        // 1 % of a grasp step) or re-linking the joints' island (1.4 %).
        for finger in &self.fingers {
            for &j in &finger.joints {
                self.world
                    .impulse_joints
                    .set_motor_position(j, JointAxis::AngX, target, k, d);
            }
        }
    }

    /// The 9 arm joint angles (encoders), radians.
    pub fn arm_angles(&self) -> [f64; ARM_DOF] {
        let mut q = [0.0; ARM_DOF];
        for (i, &h) in self.arm.iter().enumerate() {
            let joint = self.world.impulse_joints.get(h).expect("arm joint");
            let r1 = self.world.bodies[joint.body1()].rotation() * joint.data.local_frame1.rotation;
            let r2 = self.world.bodies[joint.body2()].rotation() * joint.data.local_frame2.rotation;
            // The relative rotation is about the joint's x axis: angle = 2·asin(x) on the
            // hemisphere w ≥ 0.
            let rel = r1.inverse() * r2;
            let x = if rel.w < 0.0 { -rel.x } else { rel.x };
            q[i] = 2.0 * crate::float::asin(f64::from(x.clamp(-1.0, 1.0)));
        }
        q
    }

    /// Mean finger extension in [0, 1] (1 = straight), from the joint angles.
    pub fn finger_extension(&self) -> f64 {
        let max = self.config.finger_closure.to_radians();
        let (mut sum, mut n) = (0.0, 0usize);
        for finger in &self.fingers {
            for &j in &finger.joints {
                if let Some(joint) = self.world.impulse_joints.get(j) {
                    let b1 = &self.world.bodies[joint.body1()];
                    let b2 = &self.world.bodies[joint.body2()];
                    let rel = b1.rotation().inverse() * *b2.rotation();
                    let (axis, angle) = rel.to_axis_angle();
                    let signed = if axis.dot(joint.data.local_axis1()) >= 0.0 {
                        angle
                    } else {
                        -angle
                    };
                    sum += (1.0 - f64::from(signed) / max).clamp(0.0, 1.0);
                    n += 1;
                }
            }
        }
        if n == 0 { 1.0 } else { sum / n as f64 }
    }

    /// The palm frame in the root frame.
    pub fn palm_pose(&self) -> Isometry3<f64> {
        to_iso(self.world.bodies[self.hand].position())
    }

    /// Palm centre: the middle of the palm face.
    pub fn palm_position(&self) -> Vector3<f64> {
        self.palm_pose().translation.vector
    }

    pub fn ball_position(&self) -> Vector3<f64> {
        vec3(self.world.bodies[self.ball].translation())
    }

    /// Switches the table's collider on or off.
    pub fn set_table(&mut self, on: bool) {
        let groups = if on {
            table_groups()
        } else {
            InteractionGroups::none()
        };
        self.world.colliders[self.table].set_collision_groups(groups);
    }

    pub fn config(&self) -> &SceneConfig {
        &self.config
    }

    /// Advances one control step.
    pub fn step(&mut self) {
        self.world.step();
    }

    /// Normal force (N) of the contacts between `collider` and non-robot colliders, split into
    /// (with the ball, with anything else).
    fn contact_forces(&self, collider: ColliderHandle) -> (f64, f64) {
        let dt = f64::from(self.world.integration_parameters.dt);
        let (mut ball, mut other) = (0.0, 0.0);
        for pair in self.world.narrow_phase.contact_pairs_with(collider) {
            if !pair.has_any_active_contact() {
                continue;
            }
            let f = f64::from(pair.total_impulse_magnitude()) / dt;
            if f <= 0.0 {
                continue;
            }
            let other_collider = if pair.collider1 == collider {
                pair.collider2
            } else {
                pair.collider1
            };
            if other_collider == self.ball_collider {
                ball += f;
            } else {
                other += f;
            }
        }
        (ball, other)
    }

    /// What the hand feels now (after the last step).
    pub fn contacts(&self) -> Contacts {
        let mut c = Contacts::default();
        for (k, &patch) in self.palm.iter().enumerate() {
            let (ball, other) = self.contact_forces(patch);
            c.palm_patches[k] = ball + other > 0.0;
            c.palm_on_ball |= ball > 0.0;
            c.robot_force += ball + other;
        }
        for &collider in &self.arm_colliders {
            let (ball, other) = self.contact_forces(collider);
            c.arm_on_ball |= ball > 0.0;
            c.robot_force += ball + other;
        }
        for (f, finger) in self.fingers.iter().enumerate() {
            let last = finger.colliders.len() - 1;
            for (p, &collider) in finger.colliders.iter().enumerate() {
                let (ball, other) = self.contact_forces(collider);
                c.robot_force += ball + other;
                if p == last {
                    c.fingertips[f] = ball + other > 0.0;
                    c.fingertips_on_ball[f] = ball > 0.0;
                }
            }
        }
        c
    }

    /// Normal force (N) of every contact on the ball except the hand's: on a resting ball, its
    /// weight.
    pub fn ball_support_force(&self) -> f64 {
        let dt = f64::from(self.world.integration_parameters.dt);
        self.world
            .narrow_phase
            .contact_pairs_with(self.ball_collider)
            .filter(|p| p.has_any_active_contact())
            .filter(|p| {
                let other = if p.collider1 == self.ball_collider {
                    p.collider2
                } else {
                    p.collider1
                };
                self.world.colliders[other].collision_groups().memberships != ROBOT
            })
            .map(|p| f64::from(p.total_impulse_magnitude()) / dt)
            .sum()
    }

    /// Positions of the fingertips' centres (thumb last).
    pub fn fingertip_positions(&self) -> [Vector3<f64>; FINGERS] {
        let mut out = [Vector3::zeros(); FINGERS];
        for (f, finger) in self.fingers.iter().enumerate() {
            let tip = finger.colliders[finger.colliders.len() - 1];
            out[f] = vec3(self.world.colliders[tip].translation());
        }
        out
    }

    /// Why the simulation can no longer be trusted, if it cannot: NaN or runaway speeds.
    pub fn explosion(&self) -> Option<String> {
        const MAX_SPEED: f32 = 50.0;
        for (_, body) in self.world.bodies.iter() {
            let v = body.linvel();
            let p = body.translation();
            if !(v.is_finite() && p.is_finite() && body.angvel().is_finite()) {
                return Some("the simulation produced NaN".into());
            }
            if v.length() > MAX_SPEED {
                return Some(format!("a body moved at {:.0} m/s", v.length()));
            }
        }
        None
    }

    /// The table top height.
    pub fn table_top(&self) -> f64 {
        self.config.table_top
    }

    /// The move task's goal `c`: `scene.move_goal` on the table, at a resting ball's height.
    pub fn move_goal(&self) -> Vector3<f64> {
        let c = &self.config;
        Vector3::new(
            c.move_goal[0],
            c.move_goal[1],
            c.table_top + c.ball_diameter / 2.0,
        )
    }

    /// The elbow (the end of the upper arm) in the root frame.
    pub fn elbow_position(&self) -> Vector3<f64> {
        self.link_origin(UPPER_ARM_LINK)
    }

    /// The wrist (the end of the forearm) in the root frame.
    pub fn wrist_position(&self) -> Vector3<f64> {
        self.link_origin(FOREARM_LINK)
    }

    fn link_origin(&self, link: usize) -> Vector3<f64> {
        let body = self.links[link].expect("a moving DH link");
        vec3(self.world.bodies[body].translation())
    }

    /// A hand on the forearm, for the coming step: a force (N, root frame) at the forearm link.
    /// With the arm free ([`Scene::set_arm_free`]) it presses the forearm as a teacher would.
    pub fn push_forearm(&mut self, force: &Vector3<f64>) {
        let body = &mut self.world.bodies[self.links[FOREARM_LINK].expect("the forearm link")];
        body.reset_forces(true);
        body.add_force(
            Vector::new(force.x as f32, force.y as f32, force.z as f32),
            true,
        );
    }

    /// The height (root-frame z) of the forearm capsule's lowest point.
    pub fn forearm_bottom(&self) -> f64 {
        let body = &self.world.bodies[self.links[FOREARM_LINK].expect("the forearm link")];
        let handle = body
            .colliders()
            .iter()
            .find(|h| self.arm_colliders.contains(h))
            .expect("the forearm has a capsule");
        let collider = &self.world.colliders[*handle];
        let pose = *body.position() * *collider.position_wrt_parent().expect("attached");
        f64::from(collider.shape().compute_aabb(&pose).mins.z)
    }
}
