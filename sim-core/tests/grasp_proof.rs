//! The grasp proof: a scripted controller (test code) drives the palm onto the ball through the
//! arm's own joints (damped least-squares IK on the DH chain sets the joint motors' set-points),
//! closes the fingers, switches the table off and lifts. The ball must stay in the hand for 2 s
//! at the corners and the centre of each of the 4 placement areas: the scene supports the task
//! before any learning.

#![allow(clippy::unwrap_used)] // a test or an example: a panic is its failure report

use kinevo_sim::Component;
use kinevo_sim::experiment::SceneConfig;
use kinevo_sim::kinematics::{ARM_DOF, HOME_POSTURE as HOME, PalmTarget, palm_pose, solve_ik};

use kinevo_sim::scene::Scene;
use nalgebra::Vector3;

struct Scripted {
    q: [f64; ARM_DOF],
}

impl Scripted {
    /// Moves the set-points so the palm heads to `position`, palm down, fingers forward.
    fn aim(&mut self, scene: &mut Scene, position: Vector3<f64>) {
        let target = PalmTarget {
            position,
            fingers: Vector3::new(-1.0, 0.0, 0.0),
            normal: Vector3::new(0.0, 0.0, -1.0),
        };
        let (q, _) = solve_ik(&self.q, &target, 30);
        self.q = q;
        scene.set_arm_targets(&q);
    }
}

fn lerp(a: Vector3<f64>, b: Vector3<f64>, t: f64) -> Vector3<f64> {
    a + (b - a) * t.clamp(0.0, 1.0)
}

/// Runs the scripted grasp; returns (held, ball–palm distance, ball height above the table).
fn scripted_grasp(config: &SceneConfig, ball_xy: [f64; 2], verbose: bool) -> (bool, f64, f64) {
    let mut scene = Scene::new(config, &HOME, ball_xy);
    let mut ctl = Scripted { q: HOME };
    let r = config.ball_diameter / 2.0;
    let start = palm_pose(&HOME).translation.vector;
    for _ in 0..30 {
        scene.step();
    }
    let ball = scene.ball_position();
    let above = ball + Vector3::new(0.0, 0.0, r + 0.05);
    let touch = ball + Vector3::new(0.0, 0.0, r - 0.004);
    let lifted = touch + Vector3::new(0.0, 0.0, 0.10);
    let mut step = 0;
    let mut run = |scene: &mut Scene,
                   ctl: &mut Scripted,
                   n: usize,
                   f: &dyn Fn(f64) -> Option<Vector3<f64>>| {
        for i in 0..n {
            if let Some(p) = f(i as f64 / n as f64) {
                ctl.aim(scene, p);
            }
            scene.step();
            step += 1;
            if verbose && step % 50 == 0 {
                let p = scene.palm_position();
                let b = scene.ball_position();
                println!(
                    "step {step}: palm {:.3?} ball {:.3?} ext {:.2} contacts {:?}",
                    p.as_slice(),
                    b.as_slice(),
                    scene.finger_extension(),
                    scene.contacts()
                );
            }
        }
    };
    run(&mut scene, &mut ctl, 150, &|t| {
        Some(lerp(start, above, t * 1.2))
    });
    run(&mut scene, &mut ctl, 100, &|t| {
        Some(lerp(above, touch, t * 1.2))
    });
    scene.set_finger_closure(1.0);
    run(&mut scene, &mut ctl, 80, &|_| Some(touch));
    scene.set_table(false);
    run(&mut scene, &mut ctl, 100, &|t| Some(lerp(touch, lifted, t)));
    let mut force = 0.0;
    for _ in 0..200 {
        scene.step();
        force += scene.contacts().robot_force / 200.0;
    }
    // Held in the air, the hand carries at least the ball's weight.
    let weight = config.ball_mass * 9.81;
    let carries = force > 0.9 * weight;
    if verbose || !carries {
        println!("robot force {force:.2} N while holding a {weight:.2} N ball");
    }
    let b = scene.ball_position();
    let d = (b - scene.palm_position()).norm();
    let height = b.z - config.table_top;
    // grasp_succ's own test, with its default 8 cm threshold.
    let held =
        kinevo_sim::fitness::grasp_success(&b, &scene.palm_position(), config.table_top, 0.08);
    (held && carries, d, height)
}

#[test]
fn the_hand_holds_the_ball_in_every_area() {
    holds_in_every_area(&SceneConfig::default());
}

/// Upstream rapier's joints, every row rebuilt at every sub-step (the default moves the first
/// sub-step's rows), and its BVH broad phase (the default's is flat) hold it too: the physics
/// that every result before 2026-12-24 ran on.
#[test]
fn the_hand_holds_the_ball_with_upstream_rapiers_joint_rows_and_broad_phase() {
    holds_in_every_area(&SceneConfig {
        linearized_joint_substeps: false,
        flat_broad_phase: false,
        ..SceneConfig::default()
    });
}

fn holds_in_every_area(config: &SceneConfig) {
    let mut failures = Vec::new();
    for (k, area) in config.areas.iter().enumerate() {
        // Every corner and the centre.
        for (fx, fy) in [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0), (0.5, 0.5)] {
            let xy = [
                area[0] + fx * (area[1] - area[0]),
                area[2] + fy * (area[3] - area[2]),
            ];
            let (held, d, h) = scripted_grasp(config, xy, std::env::var("VERBOSE").is_ok());
            println!(
                "area {k} at {xy:.3?}: held {held} (ball {d:.3} m from the palm, {h:.3} m above the table)"
            );
            if !held {
                failures.push((k, xy, d, h));
            }
        }
    }
    assert!(failures.is_empty(), "dropped: {failures:?}");
}

/// Not a test of behaviour: which solver settings still hold the ball at the proof's 20
/// placements, and their cost. `SWEEP="1,3,1,w;2,3,0,-"` sweeps (sub-steps, PGS iterations,
/// stabilization iterations, `w` for warm-started joints) of one's own.
/// `cargo test -p kinevo-sim --release --test grasp_proof sweep -- --ignored --nocapture`
#[test]
#[ignore]
fn sweep_solver_settings() {
    // (sub-steps, PGS iterations, stabilization iterations, warm-started joints)
    let settings = std::env::var("SWEEP").ok().map_or_else(
        || {
            vec![
                (3, 2, 1, false),
                (2, 3, 1, false),
                (2, 2, 1, false),
                (2, 4, 1, false),
                (1, 6, 1, false),
            ]
        },
        |text| {
            text.split(';')
                .map(|s| {
                    let f: Vec<&str> = s.split(',').collect();
                    let n = |i: usize| -> usize {
                        f.get(i).and_then(|v| v.parse().ok()).unwrap_or_else(|| {
                            panic!("SWEEP entries are sub-steps,pgs,stabilization,w-or-: {s:?}")
                        })
                    };
                    (n(0), n(1), n(2), f.get(3) == Some(&"w"))
                })
                .collect()
        },
    );
    for (iters, pgs, stabilization, warm) in settings {
        let config = SceneConfig {
            solver_iterations: iters,
            pgs_iterations: pgs,
            stabilization_iterations: stabilization,
            warmstart_joints: warm,
            linearized_joint_substeps: !warm,
            ..SceneConfig::default()
        };
        let t = std::time::Instant::now();
        let mut held = 0;
        for area in config.areas.iter() {
            for (fx, fy) in [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0), (0.5, 0.5)] {
                let xy = [
                    area[0] + fx * (area[1] - area[0]),
                    area[2] + fy * (area[3] - area[2]),
                ];
                held += usize::from(scripted_grasp(&config, xy, false).0);
            }
        }
        println!(
            "iterations {iters} pgs {pgs} stabilization {stabilization} warm joints {warm}: held {held}/20 in {:.2} s",
            t.elapsed().as_secs_f64()
        );
    }
}

/// Eq. 4.13 (`move_starts = "lift"`): in a move trial, `grasp` stops accumulating and `move`
/// starts at the first step the ball rises `lift_height` above where it rested. The scripted grasp
/// lifts the ball; the table windows are set late so that only the lift matters.
#[test]
fn in_a_lift_move_task_grasp_stops_and_move_starts_at_the_first_lift() {
    use kinevo_sim::Experiment;
    use kinevo_sim::fitness::move_score;
    use kinevo_sim::trial::TaskScore;
    let text = |starts: &str| {
        format!(
            "name = \"lift\"\n[task]\nkind = \"move\"\nsteps = 480\ntable_off_at = 470\ntable_on_at = 475\n\
             move_starts = \"{starts}\"\n[fitness]\nformula = \"move\"\n"
        )
    };
    let xy = [-0.35, 0.03];
    let script = |e: &Experiment| {
        let config = &e.scene;
        let mut scene = Scene::new(config, &HOME, xy);
        let mut score = TaskScore::new(e, &scene, e.task.steps());
        let mut ctl = Scripted { q: HOME };
        let rest = scene.ball_position();
        let r = config.ball_diameter / 2.0;
        let start = palm_pose(&HOME).translation.vector;
        let above = rest + Vector3::new(0.0, 0.0, r + 0.05);
        let touch = rest + Vector3::new(0.0, 0.0, r - 0.004);
        let lifted = touch + Vector3::new(0.0, 0.0, 0.10);
        let (mut balls, mut first_lifted) = (Vec::new(), None);
        for t in 0..480u32 {
            let aim = match t {
                0..150 => lerp(start, above, f64::from(t) / 125.0),
                150..250 => lerp(above, touch, f64::from(t - 150) / 83.0),
                250..330 => touch,
                _ => lerp(touch, lifted, f64::from(t - 330) / 100.0),
            };
            ctl.aim(&mut scene, aim);
            if t == 250 {
                scene.set_finger_closure(1.0);
            }
            assert!(score.before_step(t, &mut scene));
            scene.step();
            score.after_step(t, &scene, &scene.contacts());
            balls.push(scene.ball_position());
            if score.lifted() && first_lifted.is_none() {
                first_lifted = Some(t);
            }
        }
        (score.finish(&scene), balls, first_lifted, rest)
    };

    let lift = Experiment::from_toml_str(&text("lift")).unwrap();
    let (at_lift, balls, first, rest) = script(&lift);
    let expected_first = balls
        .iter()
        .position(|b| b.z > rest.z + lift.task.lift_height)
        .expect("the script lifts the ball") as u32;
    assert_eq!(
        first,
        Some(expected_first),
        "the switch is the first step above rest + lift_height"
    );
    assert!(
        (330..480).contains(&expected_first),
        "the lift starts when the hand rises: step {expected_first}"
    );
    // move: eq. 4.11 summed from the lift on, over the trial's T steps.
    let goal = Scene::new(&lift.scene, &HOME, xy).move_goal();
    let expected_move: f64 = balls[expected_first as usize..]
        .iter()
        .map(|b| move_score(&goal, b))
        .sum::<f64>()
        / 480.0;
    assert!(
        (at_lift.get(Component::Move) - expected_move).abs() < 1e-12,
        "{} vs {expected_move}",
        at_lift.get(Component::Move)
    );

    // The same script scored at the table windows: grasp keeps accumulating while the ball is
    // carried (until step 470), and move only counts the last 5 steps.
    let (at_table, ..) = script(&Experiment::from_toml_str(&text("table_on")).unwrap());
    assert!(
        at_lift.get(Component::Grasp) > 0.0,
        "the grasp before the lift counts"
    );
    assert!(
        at_table.get(Component::Grasp) > at_lift.get(Component::Grasp) * 1.2,
        "grasp stopped at the lift: {} (lift) vs {} (table)",
        at_lift.get(Component::Grasp),
        at_table.get(Component::Grasp)
    );
}
