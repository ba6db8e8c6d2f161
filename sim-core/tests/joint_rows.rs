//! The joints' rows moved along their Jacobians at the second sub-step (`[scene]
//! linearized_joint_substeps`, the default) against upstream rapier's rows rebuilt at every
//! sub-step: the same commanded motion must give the same arm, to within far less than what one
//! more PGS iteration changes. A wrong sign or frame in the move would let the joints drift apart
//! or throw the arm.

#![allow(clippy::unwrap_used)] // a test: a panic is its failure report
use kinevo_sim::experiment::SceneConfig;
use kinevo_sim::kinematics::{ARM_DOF, HOME_POSTURE as HOME};
use kinevo_sim::scene::Scene;

/// The palm's path (one position per control step) and the final arm angles, for a swing of
/// every arm joint away from home and back at full slew, with the fingers closing and opening
/// on the way (so the finger joints move against their limits too).
fn swing(config: SceneConfig) -> (Vec<[f64; 3]>, [f64; ARM_DOF]) {
    // The ball off to the side, out of the arm's way: only the robot's joints are compared.
    let mut scene = Scene::new(&config, &HOME, [-0.62, -0.3]);
    let away: [f64; ARM_DOF] =
        core::array::from_fn(|j| HOME[j] + if j % 2 == 0 { 0.35 } else { -0.3 });
    let mut path = Vec::new();
    for step in 0..300 {
        scene.set_arm_targets(if step < 150 { &away } else { &HOME });
        scene.set_finger_closure(if (50..200).contains(&step) { 1.0 } else { 0.0 });
        scene.step();
        let p = scene.palm_position();
        path.push([p.x, p.y, p.z]);
    }
    (path, scene.arm_angles())
}

fn distance(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// The farthest apart two palm paths get.
fn apart(a: &[[f64; 3]], b: &[[f64; 3]]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(a, b)| distance(a, b))
        .fold(0.0, f64::max)
}

#[test]
fn moved_joint_rows_give_the_arm_of_rebuilt_ones() {
    let rebuilt_config = SceneConfig {
        linearized_joint_substeps: false,
        ..SceneConfig::default()
    };
    let (moved, moved_q) = swing(SceneConfig::default());
    let (rebuilt, rebuilt_q) = swing(rebuilt_config.clone());
    // The yardstick: one more PGS iteration a sub-step, rows rebuilt.
    let (finer, _) = swing(SceneConfig {
        pgs_iterations: rebuilt_config.pgs_iterations + 1,
        ..rebuilt_config
    });

    let travel = moved
        .iter()
        .map(|p| distance(p, &moved[0]))
        .fold(0.0, f64::max);
    assert!(travel > 0.1, "the swing moved the palm only {travel} m");
    let (moved_apart, finer_apart) = (apart(&moved, &rebuilt), apart(&finer, &rebuilt));
    // Measured 2026-12-24: 3.8 mm, against 13 mm for the extra PGS iteration.
    assert!(
        moved_apart > 0.0,
        "linearized_joint_substeps changed nothing"
    );
    assert!(
        moved_apart < finer_apart / 2.0,
        "moved rows' palm path {moved_apart} m from the rebuilt one's; one more PGS iteration's \
         {finer_apart} m"
    );
    let angles = moved_q
        .iter()
        .zip(&rebuilt_q)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(angles < 1e-3, "the arms came to rest {angles} rad apart");
}
