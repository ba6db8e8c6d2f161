//! The iCub's published kinematics (iKin `iCubArm("right")` v2 and `iCubEye("right")`, see
//! docs/robot.md#arm-chain): forward kinematics of the torso + right arm to the palm frame and of
//! the torso + neck to the right eye, and a damped least-squares inverse kinematics on the same
//! chain.
//!
//! The simulator builds its arm from the same table, so the palm computed here and the simulated
//! palm agree to the joint error. Torso roll is locked at 0 (docs/robot.md#degrees-of-freedom): its
//! DH transform is kept with q = 0.

use nalgebra::{Isometry3, Matrix3, SMatrix, SVector, Translation3, UnitQuaternion, Vector3};
use std::f64::consts::{FRAC_PI_2, PI};

/// One standard-DH link: `T = Rz(offset + q) · Tz(d) · Tx(a) · Rx(alpha)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DhLink {
    pub a: f64,
    pub d: f64,
    pub alpha: f64,
    pub offset: f64,
    /// Joint range, radians.
    pub min: f64,
    pub max: f64,
}

const fn deg(x: f64) -> f64 {
    x * PI / 180.0
}

const fn link(a: f64, d: f64, alpha: f64, offset: f64, min_deg: f64, max_deg: f64) -> DhLink {
    DhLink {
        a,
        d,
        alpha,
        offset,
        min: deg(min_deg),
        max: deg(max_deg),
    }
}

/// Torso pitch, torso roll (locked), torso yaw, shoulder pitch/roll/yaw, elbow, wrist
/// pronosupination/pitch/yaw: iKin v2 with iKin's own joint limits.
pub const RIGHT_ARM: [DhLink; 10] = [
    link(0.032, 0.0, FRAC_PI_2, 0.0, -22.0, 84.0),
    link(0.0, -0.0055, FRAC_PI_2, -FRAC_PI_2, -39.0, 39.0),
    link(-0.0233647, -0.1433, FRAC_PI_2, deg(-105.0), -59.0, 59.0),
    link(0.0, -0.10774, FRAC_PI_2, -FRAC_PI_2, -95.5, 5.0),
    link(0.0, 0.0, -FRAC_PI_2, -FRAC_PI_2, 0.0, 160.8),
    link(-0.015, -0.15228, -FRAC_PI_2, deg(-105.0), -37.0, 100.0),
    link(0.015, 0.0, FRAC_PI_2, 0.0, 5.5, 106.0),
    link(0.0, -0.1413, FRAC_PI_2, -FRAC_PI_2, -50.0, 50.0),
    link(0.0, 0.0, FRAC_PI_2, FRAC_PI_2, -65.0, 10.0),
    link(0.0625, 0.02598, 0.0, PI, -25.0, 25.0),
];

/// Index of the locked torso roll in [`RIGHT_ARM`].
pub const TORSO_ROLL: usize = 1;

/// The 9 controlled arm joints, as indices into [`RIGHT_ARM`]: torso pitch, torso yaw,
/// shoulder pitch, roll, yaw, elbow, wrist pronosupination, pitch, yaw. This is the order of the
/// network's arm outputs and of the arm part of proprioception.
pub const ARM_JOINTS: [usize; 9] = [0, 2, 3, 4, 5, 6, 7, 8, 9];

/// Number of controlled arm joints.
pub const ARM_DOF: usize = ARM_JOINTS.len();

/// Where every trial starts: the arm bent in front, the open hand above the table (torso 0°,
/// shoulder pitch −30°, roll 30°, yaw 0°, elbow 50°, wrist 0°).
pub const HOME_POSTURE: [f64; ARM_DOF] = [0.0, 0.0, -0.52, 0.52, 0.0, 0.87, 0.0, 0.0, 0.0];

/// Right-eye chain after the two torso links: torso yaw, neck pitch, neck roll (locked), neck
/// yaw, eye tilt and pan (locked at 0).
pub const RIGHT_EYE_AFTER_TORSO: [DhLink; 6] = [
    link(0.0, -0.2233, -FRAC_PI_2, -FRAC_PI_2, -59.0, 59.0),
    link(0.0095, 0.0, FRAC_PI_2, FRAC_PI_2, -40.0, 30.0),
    link(0.0, 0.0, -FRAC_PI_2, -FRAC_PI_2, -70.0, 60.0),
    link(-0.0509, 0.08205, -FRAC_PI_2, FRAC_PI_2, -55.0, 55.0),
    link(0.0, 0.034, -FRAC_PI_2, 0.0, -35.0, 15.0),
    link(0.0, 0.0, FRAC_PI_2, -FRAC_PI_2, -50.0, 50.0),
];

/// Neck joints driven by the reflex: (pitch = tilt, yaw = pan) as indices into
/// [`RIGHT_EYE_AFTER_TORSO`].
pub const NECK_TILT: usize = 1;
pub const NECK_PAN: usize = 3;

/// Root → frame 0 of both chains (no translation): `[[0,-1,0],[0,0,-1],[1,0,0]]`.
pub fn h0() -> Isometry3<f64> {
    // Converted once: the matrix → quaternion conversion is iterative and FK runs every step.
    static H0: std::sync::LazyLock<UnitQuaternion<f64>> = std::sync::LazyLock::new(|| {
        let r = Matrix3::new(0.0, -1.0, 0.0, 0.0, 0.0, -1.0, 1.0, 0.0, 0.0);
        UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(r))
    });
    Isometry3::from_parts(Translation3::identity(), *H0)
}

impl DhLink {
    /// The link's transform at joint angle `q`: `rotation(q) · fixed()` multiplied out by hand,
    /// with one sine and cosine per angle (the camera and the reflex evaluate ~20 per step).
    pub fn transform(&self, q: f64) -> Isometry3<f64> {
        let (s, c) = crate::float::sin_cos(0.5 * (self.offset + q));
        let (sa, ca) = crate::float::sin_cos(0.5 * self.alpha);
        // Rz(θ)·Rx(α) as quaternions (w, i, j, k): (c, 0, 0, s)·(ca, sa, 0, 0).
        let rotation = UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(
            c * ca,
            c * sa,
            s * sa,
            s * ca,
        ));
        // Rz(θ)·(a, 0, d), with cos θ and sin θ from the half angle.
        let (cos, sin) = (c * c - s * s, 2.0 * s * c);
        Isometry3::from_parts(
            Translation3::new(self.a * cos, self.a * sin, self.d),
            rotation,
        )
    }

    /// `Rz(offset + q)`.
    pub fn rotation(&self, q: f64) -> Isometry3<f64> {
        Isometry3::rotation(Vector3::z() * (self.offset + q))
    }

    /// `Tz(d) · Tx(a) · Rx(alpha)`, the part that does not move.
    pub fn fixed(&self) -> Isometry3<f64> {
        Isometry3::translation(self.a, 0.0, self.d) * Isometry3::rotation(Vector3::x() * self.alpha)
    }

    pub fn clamp(&self, q: f64) -> f64 {
        q.clamp(self.min, self.max)
    }
}

/// The palm frame in the root frame for the 9 controlled arm angles.
pub fn palm_pose(arm: &[f64; ARM_DOF]) -> Isometry3<f64> {
    let mut q = [0.0; 10];
    for (k, &j) in ARM_JOINTS.iter().enumerate() {
        q[j] = arm[k];
    }
    RIGHT_ARM
        .iter()
        .zip(q)
        .fold(h0(), |t, (l, qi)| t * l.transform(qi))
}

/// The right eye frame (z = optical axis) for torso pitch and yaw and neck tilt and pan.
pub fn eye_pose(torso_pitch: f64, torso_yaw: f64, neck_tilt: f64, neck_pan: f64) -> Isometry3<f64> {
    EyeChain::new(torso_pitch, torso_yaw).eye(neck_tilt, neck_pan)
}

/// The eye chain with the torso's part multiplied out once: the neck reflex and the camera
/// project several points, and try several neck angles, per step with the torso fixed.
#[derive(Clone, Copy, Debug)]
pub struct EyeChain {
    /// Root → the neck-pitch link's parent frame.
    torso: Isometry3<f64>,
}

impl EyeChain {
    pub fn new(torso_pitch: f64, torso_yaw: f64) -> EyeChain {
        let torso = h0()
            * RIGHT_ARM[0].transform(torso_pitch)
            * RIGHT_ARM[TORSO_ROLL].transform(0.0)
            * RIGHT_EYE_AFTER_TORSO[0].transform(torso_yaw);
        EyeChain { torso }
    }

    /// The eye frame for neck tilt and pan; the neck roll and the eye's own joints stay at 0.
    pub fn eye(&self, neck_tilt: f64, neck_pan: f64) -> Isometry3<f64> {
        let [_, tilt, roll, pan, eye_tilt, eye_pan] = RIGHT_EYE_AFTER_TORSO;
        self.torso
            * tilt.transform(neck_tilt)
            * roll.transform(0.0)
            * pan.transform(neck_pan)
            * eye_tilt.transform(0.0)
            * eye_pan.transform(0.0)
    }
}

/// A palm target: position and the directions the fingers and the palm face should point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PalmTarget {
    pub position: Vector3<f64>,
    /// Where the palm frame's x axis (towards the fingers) should point.
    pub fingers: Vector3<f64>,
    /// Where the palm frame's z axis should point.
    pub normal: Vector3<f64>,
}

/// How the palm frame's axes map onto the hand: fingers extend along +x of the palm frame (the
/// last DH link's `a` runs from the wrist to the palm centre), and the palm's face — the side the
/// fingers close towards — is −z.
pub const PALM_FACE: Vector3<f64> = Vector3::new(0.0, 0.0, -1.0);

/// Error of a palm pose against a target: position (m) and orientation (rad, small-angle).
fn pose_error(
    pose: &Isometry3<f64>,
    target: &PalmTarget,
    orientation_weight: f64,
) -> SVector<f64, 6> {
    let p = pose.translation.vector;
    let r = pose.rotation.to_rotation_matrix();
    let x = r.matrix().column(0).into_owned();
    let z = r.matrix().column(2).into_owned();
    let rot = 0.5 * (x.cross(&target.fingers) + z.cross(&target.normal));
    let e = target.position - p;
    SVector::<f64, 6>::new(
        e.x,
        e.y,
        e.z,
        rot.x * orientation_weight,
        rot.y * orientation_weight,
        rot.z * orientation_weight,
    )
}

/// Damped least-squares IK from `start`, within joint limits; returns the angles and the
/// remaining position error in metres.
pub fn solve_ik(
    start: &[f64; ARM_DOF],
    target: &PalmTarget,
    iterations: usize,
) -> ([f64; ARM_DOF], f64) {
    const W_ORIENT: f64 = 0.3;
    const LAMBDA: f64 = 0.02;
    const H: f64 = 1e-6;
    let mut q = *start;
    for _ in 0..iterations {
        let pose = palm_pose(&q);
        let e = pose_error(&pose, target, W_ORIENT);
        if e.norm() < 1e-6 {
            break;
        }
        let mut j = SMatrix::<f64, 6, ARM_DOF>::zeros();
        for k in 0..ARM_DOF {
            let mut qk = q;
            qk[k] += H;
            let ek = pose_error(&palm_pose(&qk), target, W_ORIENT);
            // e decreases as the pose approaches the target: J = -(de/dq).
            j.set_column(k, &(-(ek - e) / H));
        }
        let jjt = j * j.transpose() + SMatrix::<f64, 6, 6>::identity() * (LAMBDA * LAMBDA);
        let Some(inv) = jjt.try_inverse() else { break };
        let dq = j.transpose() * inv * e;
        for k in 0..ARM_DOF {
            let l = &RIGHT_ARM[ARM_JOINTS[k]];
            q[k] = l.clamp(q[k] + dq[k].clamp(-0.2, 0.2));
        }
    }
    let err = (palm_pose(&q).translation.vector - target.position).norm();
    (q, err)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_links_transform_is_its_rotation_times_its_fixed_part() {
        for l in RIGHT_ARM.iter().chain(RIGHT_EYE_AFTER_TORSO.iter()) {
            for q in [-2.0, -0.3, 0.0, 0.7, 1.9] {
                let fast = l.transform(q);
                let composed = l.rotation(q) * l.fixed();
                assert!((fast.translation.vector - composed.translation.vector).norm() < 1e-12);
                assert!(
                    fast.rotation.angle_to(&composed.rotation) < 1e-9,
                    "{l:?} at {q}"
                );
            }
        }
    }

    #[test]
    fn palm_is_in_front_and_to_the_right_at_a_bent_arm_pose() {
        let home = [
            0.0,
            0.0,
            deg(-30.0),
            deg(30.0),
            0.0,
            deg(50.0),
            0.0,
            0.0,
            0.0,
        ];
        let p = palm_pose(&home).translation.vector;
        assert!(p.x < -0.1, "in front (x < 0): {p:?}");
        assert!(p.y > 0.05, "right side: {p:?}");
    }

    #[test]
    fn eye_sits_above_the_torso() {
        let e = eye_pose(0.0, 0.0, 0.0, 0.0).translation.vector;
        assert!(
            (e - Vector3::new(-0.063, 0.034, 0.341)).norm() < 0.03,
            "{e:?}"
        );
    }
}

#[cfg(test)]
mod reach {
    use super::*;
    use crate::experiment::SceneConfig;

    /// Why the placement areas and the move goal are where they are: palm down, fingers forward,
    /// the palm reaches the top of a ball at every corner of every area and at the goal.
    #[test]
    fn the_palm_reaches_every_area_facing_down() {
        let config = SceneConfig::default();
        let top = config.table_top + config.ball_diameter;
        let goal = [(config.move_goal[0], config.move_goal[1])];
        for area in &config.areas {
            let corners = [
                (area[0], area[2]),
                (area[1], area[3]),
                (area[0], area[3]),
                (area[1], area[2]),
            ];
            for (x, y) in corners.into_iter().chain(goal) {
                let t = PalmTarget {
                    position: Vector3::new(x, y, top),
                    fingers: Vector3::new(-1.0, 0.0, 0.0),
                    normal: Vector3::new(0.0, 0.0, -1.0),
                };
                let (q, err) = solve_ik(&HOME_POSTURE, &t, 300);
                let z = palm_pose(&q).rotation * Vector3::z();
                assert!(
                    err < 0.005 && z.dot(&t.normal) > 0.95,
                    "({x}, {y}): error {err}, normal {z:?}"
                );
            }
        }
    }
}
