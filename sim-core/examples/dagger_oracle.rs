//! The DAgger labeller as a controller: every `every` steps the teacher is asked, in a copy of
//! the world, where it would take the arm in τ steps, and the position-controlled arm is sent
//! there. If this does not grasp, no network fitted to its labels can.

#![allow(clippy::unwrap_used)] // a test or an example: a panic is its failure report
use kinevo_sim::Experiment;
use kinevo_sim::dagger::teacher_label;
use kinevo_sim::kinematics::{ARM_DOF, ARM_JOINTS, HOME_POSTURE, RIGHT_ARM};
use kinevo_sim::scene::Scene;
use kinevo_sim::teaching::{Summary, evaluation_seed};
use kinevo_sim::trial::{TaskScore, ball_placed, placement};

fn main() {
    let mut args = std::env::args().skip(1);
    let e = Experiment::load(args.next().expect("experiment").as_ref()).unwrap();
    let tau: u32 = args.next().map_or(50, |a| a.parse().unwrap());
    let finger_tau: u32 = args.next().map_or(10, |a| a.parse().unwrap());
    let every: u32 = args.next().map_or(4, |a| a.parse().unwrap());
    let n: u32 = args.next().map_or(10, |a| a.parse().unwrap());
    let push: f64 = args.next().map_or(1.0, |a| a.parse().unwrap());
    // A constant error on every arm output, of this size and a sign per joint and placement:
    // how precise must a network be that imitates this teacher?
    let bias: f64 = args.next().map_or(0.0, |a| a.parse().unwrap());
    // The label's move from the current posture, multiplied: `now + gain·(label − now)`.
    let gain: f64 = args.next().map_or(1.0, |a| a.parse().unwrap());
    let mut summary = Summary::default();
    let mut placed = 0;
    for i in 0..n {
        let seed = evaluation_seed(e.seed, i);
        let steps = e.task.steps();
        let mut scene = Scene::new(&e.scene, &HOME_POSTURE, placement(&e.scene, seed));
        let mut score = TaskScore::new(&e, &scene, steps);
        let mut label = vec![0.0; 10];
        let signs: Vec<f64> = (0..9)
            .map(|k| if (seed >> k) & 1 == 1 { bias } else { -bias })
            .collect();
        for t in 0..steps {
            if t % every == 0 {
                label = teacher_label(&e, &scene, t, tau, finger_tau, push).unwrap_or(label);
                let now = scene.arm_angles();
                for (k, v) in label.iter_mut().take(ARM_DOF).enumerate() {
                    let l = &RIGHT_ARM[ARM_JOINTS[k]];
                    let n = (now[k] - l.min) / (l.max - l.min);
                    *v = (n + gain * (*v - n)).clamp(0.0, 1.0);
                }
            }
            let mut q = [0.0; ARM_DOF];
            for (k, q) in q.iter_mut().enumerate() {
                let l = &RIGHT_ARM[ARM_JOINTS[k]];
                *q = l.min + (label[k] + signs[k]) * (l.max - l.min);
            }
            scene.set_arm_targets(&q);
            scene.set_finger_closure(label[9]);
            if !score.before_step(t, &mut scene) {
                break;
            }
            scene.step();
            let contacts = scene.contacts();
            score.after_step(t, &scene, &contacts);
            if i == std::env::var("TRACE").map_or(0, |v| v.parse().unwrap()) && t % 10 == 0 {
                let (p, b) = (scene.palm_position(), scene.ball_position());
                let g = scene.move_goal();
                println!(
                    "t {t:3} palm-ball {:+.3} {:+.3} {:+.3} ball-goal {:+.3} {:+.3} {:+.3} closure cmd {:.2} tips {} palm {}",
                    p.x - b.x,
                    p.y - b.y,
                    p.z - b.z,
                    b.x - g.x,
                    b.y - g.y,
                    b.z - g.z,
                    scene.commanded_closure(),
                    contacts.fingertips_on_ball.iter().filter(|&&c| c).count(),
                    contacts.palm_on_ball
                );
            }
        }
        let c = score.finish(&scene);
        let (ball, goal) = (scene.ball_position(), scene.move_goal());
        placed += usize::from(ball_placed(&scene));
        println!(
            "placement {i}: ball {:.3} from the goal at the end ({:+.3} up); {:?}",
            (ball - goal).norm(),
            ball.z - goal.z,
            c
        );
        summary.add(&c);
    }
    println!("{}; placed {placed}/{n}", summary.line());
}
