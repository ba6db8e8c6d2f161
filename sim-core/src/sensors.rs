//! The robot's senses → the 22 network inputs, each in [0, 1], in this order
//! (docs/robot.md#network-inputs):
//!
//! | index | input |
//! |---|---|
//! | 0, 1 | hand offset in the image: palm minus ball, image x then y, `0.5 + d/(2·size)` |
//! | 2, 3 | neck tilt, neck pan |
//! | 4, 5 | torso pitch, torso yaw |
//! | 6–8 | shoulder pitch, roll, yaw |
//! | 9 | elbow |
//! | 10–12 | wrist pronosupination, pitch, yaw |
//! | 13–16 | touch: 4 palm patches |
//! | 17–21 | touch: fingertips index, middle, ring, little, thumb |
//!
//! Encoder angles are scaled by their joint range. The camera is a pinhole at the right eye with
//! the iCub simulator's intrinsics (320 × 240, f = 257.34 px); the same projection of the ball
//! (the focus sensor) drives the hand-coded neck reflex that keeps the ball at the image centre.

use nalgebra::{Point3, Vector3};

use crate::kinematics::{
    ARM_DOF, ARM_JOINTS, EyeChain, NECK_PAN, NECK_TILT, RIGHT_ARM, RIGHT_EYE_AFTER_TORSO,
};
use crate::network::SENSOR_INPUTS;
use crate::scene::{Contacts, Scene};

/// Image size and focal length of the iCub simulator's cameras (docs/robot.md#camera).
/// Where the 9 touch inputs sit among the 22: the 4 palm patches, then the fingertips (thumb last).
pub const TOUCH_INPUTS: std::ops::Range<usize> = 13..22;

pub const IMAGE_WIDTH: f64 = 320.0;
pub const IMAGE_HEIGHT: f64 = 240.0;
pub const FOCAL_PX: f64 = 257.34;

/// Largest neck motion per control step (rad): about 115°/s, a quick but not instant saccade.
const NECK_SPEED: f64 = 0.02;

/// Projects a root-frame point into the right eye's image: pixel (u, v) and whether it lies in
/// front of the camera.
pub fn project(torso: [f64; 2], neck: [f64; 2], point: &Vector3<f64>) -> ([f64; 2], bool) {
    project_from(
        &EyeChain::new(torso[0], torso[1]).eye(neck[0], neck[1]),
        point,
    )
}

/// Projects a root-frame point into the image of a camera at `eye`.
fn project_from(eye: &nalgebra::Isometry3<f64>, point: &Vector3<f64>) -> ([f64; 2], bool) {
    let p = eye.inverse_transform_point(&Point3::from(*point));
    let z = p.z.max(1e-3);
    let u = FOCAL_PX * p.x / z + IMAGE_WIDTH / 2.0;
    let v = FOCAL_PX * p.y / z + IMAGE_HEIGHT / 2.0;
    ([u, v], p.z > 0.0)
}

/// The neck's state and its reflex.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Neck {
    /// Tilt (pitch) and pan (yaw), radians.
    pub angles: [f64; 2],
}

impl Default for Neck {
    fn default() -> Self {
        Neck { angles: [0.0, 0.0] }
    }
}

impl Neck {
    fn limits(k: usize) -> (f64, f64) {
        let l = &RIGHT_EYE_AFTER_TORSO[if k == 0 { NECK_TILT } else { NECK_PAN }];
        (l.min, l.max)
    }

    /// One step of the reflex: a Gauss–Newton step on the ball's image offset from the centre,
    /// limited to the neck's speed and range.
    pub fn track(&mut self, torso: [f64; 2], ball: &Vector3<f64>) {
        const H: f64 = 1e-4;
        let centre = [IMAGE_WIDTH / 2.0, IMAGE_HEIGHT / 2.0];
        let chain = EyeChain::new(torso[0], torso[1]);
        let (uv, _) = project_from(&chain.eye(self.angles[0], self.angles[1]), ball);
        let e = [uv[0] - centre[0], uv[1] - centre[1]];
        let mut j = [[0.0; 2]; 2];
        for k in 0..2 {
            let mut a = self.angles;
            a[k] += H;
            let (uvk, _) = project_from(&chain.eye(a[0], a[1]), ball);
            j[0][k] = (uvk[0] - uv[0]) / H;
            j[1][k] = (uvk[1] - uv[1]) / H;
        }
        let det = j[0][0] * j[1][1] - j[0][1] * j[1][0];
        if det.abs() < 1e-9 || !det.is_finite() {
            return;
        }
        let d0 = -(j[1][1] * e[0] - j[0][1] * e[1]) / det;
        let d1 = -(-j[1][0] * e[0] + j[0][0] * e[1]) / det;
        for (k, d) in [d0, d1].into_iter().enumerate() {
            let (lo, hi) = Self::limits(k);
            self.angles[k] = (self.angles[k] + d.clamp(-NECK_SPEED, NECK_SPEED)).clamp(lo, hi);
        }
    }
}

/// What one step of sensing read from the scene, besides the inputs it filled.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reading {
    pub arm: [f64; ARM_DOF],
    pub palm: Vector3<f64>,
    pub ball: Vector3<f64>,
}

/// One step of the robot's senses: the neck reflex follows the ball, then the 22 inputs are
/// filled from the scene and the contacts felt after the previous step.
pub fn sense(
    scene: &Scene,
    neck: &mut Neck,
    contacts: &Contacts,
    out: &mut [f64; SENSOR_INPUTS],
) -> Reading {
    let arm = scene.arm_angles();
    let palm = scene.palm_position();
    let ball = scene.ball_position();
    neck.track([arm[0], arm[1]], &ball);
    inputs(&arm, neck, &palm, &ball, contacts, out);
    Reading { arm, palm, ball }
}

/// Scales `q` from the range of DH link `l` to [0, 1].
fn scaled(q: f64, min: f64, max: f64) -> f64 {
    ((q - min) / (max - min)).clamp(0.0, 1.0)
}

/// Fills the 22 inputs.
pub fn inputs(
    arm: &[f64; ARM_DOF],
    neck: &Neck,
    palm: &Vector3<f64>,
    ball: &Vector3<f64>,
    contacts: &Contacts,
    out: &mut [f64; SENSOR_INPUTS],
) {
    let eye = EyeChain::new(arm[0], arm[1]).eye(neck.angles[0], neck.angles[1]);
    let (p, _) = project_from(&eye, palm);
    let (b, _) = project_from(&eye, ball);
    out[0] = (0.5 + (p[0] - b[0]) / (2.0 * IMAGE_WIDTH)).clamp(0.0, 1.0);
    out[1] = (0.5 + (p[1] - b[1]) / (2.0 * IMAGE_HEIGHT)).clamp(0.0, 1.0);
    for k in 0..2 {
        let (lo, hi) = Neck::limits(k);
        out[2 + k] = scaled(neck.angles[k], lo, hi);
    }
    for (i, &q) in arm.iter().enumerate() {
        let l = &RIGHT_ARM[ARM_JOINTS[i]];
        out[4 + i] = scaled(q, l.min, l.max);
    }
    let touch = contacts.palm_patches.iter().chain(&contacts.fingertips);
    for (k, &t) in touch.enumerate() {
        out[TOUCH_INPUTS.start + k] = f64::from(u8::from(t));
    }
    // NaN from a broken simulation must not reach the network as a valid input.
    for x in out.iter_mut() {
        if !x.is_finite() {
            *x = 0.0;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_reflex_centres_the_ball() {
        let ball = Vector3::new(-0.5, 0.1, 0.1);
        let mut neck = Neck::default();
        for _ in 0..200 {
            neck.track([0.0, 0.0], &ball);
        }
        let (uv, in_front) = project([0.0, 0.0], neck.angles, &ball);
        assert!(in_front);
        assert!(
            (uv[0] - 160.0).abs() < 1.0 && (uv[1] - 120.0).abs() < 1.0,
            "{uv:?}"
        );
    }

    #[test]
    fn a_ball_on_the_table_stays_in_view_with_the_tilt_at_its_limit() {
        // The table is about 50° below the eyes; the neck tilts 40° at most.
        let ball = Vector3::new(-0.35, 0.1, -0.05);
        let mut neck = Neck::default();
        for _ in 0..200 {
            neck.track([0.0, 0.0], &ball);
        }
        let (uv, in_front) = project([0.0, 0.0], neck.angles, &ball);
        assert!(
            in_front && (0.0..IMAGE_WIDTH).contains(&uv[0]) && (0.0..IMAGE_HEIGHT).contains(&uv[1]),
            "{uv:?}"
        );
        let (lo, hi) = Neck::limits(0);
        assert!(neck.angles[0] >= lo && neck.angles[0] <= hi);
    }
}
