//! The arm is a body, not a ghost (docs/robot.md#arm-colliders): its forearm cannot pass through
//! the table and can push the ball. A teacher's hand presses the free, weight-compensated forearm,
//! as in kinesthetic teaching.

#![allow(clippy::unwrap_used)] // a test or an example: a panic is its failure report

use kinevo_sim::Component;
use kinevo_sim::experiment::SceneConfig;
use kinevo_sim::fitness::{ComponentMeter, StepObservation};
use kinevo_sim::kinematics::{HOME_POSTURE, PalmTarget, solve_ik};
use kinevo_sim::scene::Scene;
use nalgebra::Vector3;

/// The arm reaching over the table, palm down at (−0.45, 0.15): the forearm lies above the table
/// from x ≈ −0.28 to −0.39, 7 cm over its top; the ball at `ball_xy`.
fn arm_over_the_table(ball_xy: [f64; 2]) -> (Scene, SceneConfig) {
    let config = SceneConfig::default();
    let target = PalmTarget {
        position: Vector3::new(-0.45, 0.15, -0.02),
        fingers: Vector3::new(-1.0, 0.0, 0.0),
        normal: Vector3::new(0.0, 0.0, -1.0),
    };
    let (q, err) = solve_ik(&HOME_POSTURE, &target, 300);
    assert!(err < 1e-3, "the pose is reachable: {err}");
    let mut scene = Scene::new(&config, &q, ball_xy);
    scene.set_arm_free(true);
    scene.compensate_gravity(1.5);
    (scene, config)
}

/// Presses the forearm down with 20 N for `steps`; returns the lowest its capsule went.
fn press_down(scene: &mut Scene, steps: u32) -> f64 {
    let mut lowest = f64::INFINITY;
    for _ in 0..steps {
        scene.push_forearm(&Vector3::new(0.0, 0.0, -20.0));
        scene.step();
        lowest = lowest.min(scene.forearm_bottom());
    }
    lowest
}

#[test]
fn a_forearm_pressed_onto_the_table_stops_at_its_surface() {
    let (mut scene, config) = arm_over_the_table([-0.60, -0.25]);
    let top = config.table_top;
    assert!(
        scene.forearm_bottom() > top + 0.05,
        "starts well above the table"
    );
    let lowest = press_down(&mut scene, 150);
    let now = scene.forearm_bottom();
    assert!(
        lowest > top - 0.005,
        "the forearm went {:.1} mm into the table",
        (top - lowest) * 1e3
    );
    assert!(
        now < top + 0.01,
        "and rests on it: {:.1} mm above",
        (now - top) * 1e3
    );
    // The table pushes back with the teacher's 20 N (the arm's weight is compensated), and the
    // force component scores that contact as eq. 4.9 normalised: 20 / (20 + 100).
    let pushed = scene.contacts().robot_force;
    assert!(
        (pushed - 20.0).abs() < 4.0,
        "the table pushes back with {pushed:.1} N"
    );
    let mut meter = ComponentMeter::new(1);
    meter.observe(&StepObservation {
        ball: scene.ball_position(),
        palm: scene.palm_position(),
        palm_on_ball: false,
        tips_on_ball: &[],
        extension: 1.0,
        robot_force: pushed,
        grasp_window: true,
    });
    let force = meter.finish().get(Component::Force);
    assert!(
        (force - pushed / (pushed + 100.0)).abs() < 1e-12 && (0.15..0.18).contains(&force),
        "force {force}"
    );

    // The same press with the table's collider off goes through: it is the collider that stops it.
    let (mut ghost, _) = arm_over_the_table([-0.60, -0.25]);
    ghost.set_table(false);
    let lowest = press_down(&mut ghost, 150);
    assert!(
        lowest < top - 0.03,
        "without the table the forearm sinks below it: {:.3}",
        lowest - top
    );
}

#[test]
fn the_forearm_pushes_the_ball() {
    let ball_xy = [-0.335, 0.06];
    let (mut scene, _) = arm_over_the_table(ball_xy);
    press_down(&mut scene, 100);
    let start = scene.ball_position();
    let mut pushed = false;
    for _ in 0..150 {
        scene.push_forearm(&Vector3::new(0.0, -20.0, -10.0));
        scene.step();
        pushed |= scene.contacts().arm_on_ball;
    }
    let moved = scene.ball_position() - start;
    assert!(pushed, "the forearm touched the ball");
    assert!(
        moved.y < -0.02,
        "the ball was pushed towards −y: moved {moved:?}"
    );
    assert!(
        !scene.contacts().palm_on_ball,
        "by the forearm, not the palm"
    );
}
