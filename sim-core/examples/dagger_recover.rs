//! Can the DAgger teacher recover from where a taught network leaves the arm? The network drives
//! for `handoff` steps; then, in a copy of that world, the teacher's labels drive the position-
//! controlled arm (as `dagger_oracle` does from home) to the trial's end. A teacher that cannot
//! finish from the network's states gives DAgger labels that do not lead to a grasp.

#![allow(clippy::unwrap_used)] // a test or an example: a panic is its failure report
use kinevo_sim::dagger::teacher_label;
use kinevo_sim::kinematics::{ARM_DOF, ARM_JOINTS, RIGHT_ARM};
use kinevo_sim::network::Network;
use kinevo_sim::scene::Scene;
use kinevo_sim::teaching::{TeachingFile, evaluation_seed};
use kinevo_sim::trial::run_trial_observed;
use kinevo_sim::{Experiment, NetworkShape};

fn main() {
    let mut args = std::env::args().skip(1);
    let e = Experiment::load(args.next().expect("experiment").as_ref()).unwrap();
    let shape = NetworkShape::of(&e);
    let file = TeachingFile::load(args.next().expect("teaching file").as_ref(), &shape).unwrap();
    let handoff: u32 = args.next().map_or(150, |a| a.parse().unwrap());
    let n: u32 = args.next().map_or(10, |a| a.parse().unwrap());
    // Print the teacher's course every 10 steps on this placement.
    let trace: Option<u32> = args.next().map(|a| a.parse().unwrap());
    let net = Network::new(
        shape,
        file.kinesthetic_weights,
        vec![0.0; shape.genetic_weights()],
    )
    .unwrap();
    let steps = e.task.steps();
    let rest = |s: &Scene| s.table_top() + e.scene.ball_diameter / 2.0;
    let held = |s: &Scene| {
        let tips = s
            .contacts()
            .fingertips_on_ball
            .iter()
            .filter(|&&c| c)
            .count();
        s.ball_position().z - rest(s) > 0.03 && tips >= 2
    };
    let (mut net_held, mut teacher_held) = (0, 0);
    for i in 0..n {
        let mut at_handoff: Option<Scene> = None;
        let mut end: Option<bool> = None;
        run_trial_observed(&e, &mut net.clone(), evaluation_seed(e.seed, i), |v| {
            if v.step + 1 == handoff {
                at_handoff = Some(v.scene.clone());
            }
            if v.step + 1 == steps {
                end = Some(held(v.scene));
            }
        });
        let mut s = at_handoff.expect("the trial reached the hand-off");
        let (p, b) = (s.palm_position(), s.ball_position());
        let before = format!("{:+.3} {:+.3} {:+.3}", p.x - b.x, p.y - b.y, p.z - b.z);
        let mut label = vec![0.0; 10];
        for t in handoff..steps {
            if (t - handoff).is_multiple_of(4) {
                label = teacher_label(&e, &s, t, 30, 10, 1.0).unwrap_or(label);
            }
            let mut q = [0.0; ARM_DOF];
            for (k, q) in q.iter_mut().enumerate() {
                let l = &RIGHT_ARM[ARM_JOINTS[k]];
                *q = l.min + label[k] * (l.max - l.min);
            }
            s.set_arm_targets(&q);
            s.set_finger_closure(label[9]);
            s.step();
            if trace == Some(i) && (t - handoff).is_multiple_of(5) {
                let (p, b) = (s.palm_position(), s.ball_position());
                let c = s.contacts();
                let r = s.palm_pose().rotation;
                let (nz, fx) = (
                    (r * nalgebra::Vector3::z()).z,
                    (r * nalgebra::Vector3::x()).x,
                );
                println!(
                    "  t {t:3} palm normal z {nz:+.2} fingers x {fx:+.2} closure {:.2} palm-ball {:+.3} {:+.3} {:+.3} ball z {:+.3} finger {:.2} tips {} palm {}",
                    s.finger_closure(),
                    p.x - b.x,
                    p.y - b.y,
                    p.z - b.z,
                    b.z - rest(&s),
                    label[9],
                    c.fingertips_on_ball.iter().filter(|&&c| c).count(),
                    c.palm_on_ball as u8
                );
            }
        }
        let recovered = held(&s);
        let network = end.unwrap_or(false);
        net_held += u32::from(network);
        teacher_held += u32::from(recovered);
        let (p, b) = (s.palm_position(), s.ball_position());
        println!(
            "placement {i}: palm-ball at hand-off {before}; network alone held {network}; teacher from there held {recovered} (palm-ball {:+.3} {:+.3} {:+.3}, ball {:.3} above rest)",
            p.x - b.x,
            p.y - b.y,
            p.z - b.z,
            b.z - rest(&s)
        );
    }
    println!(
        "network alone held {net_held}/{n}; the teacher from step {handoff} held {teacher_held}/{n}"
    );
}
