//! How much of a taught network's miss is the teacher's own: on the network's closed-loop states
//! (as DAgger labels them), the teacher's label is asked twice more with its push changed by
//! ±0.1 %, a perturbation far below anything the network can sense. Where the two labels part by
//! as much as the network misses the first, the label is not a function of the state a network
//! could fit, only of chaos in the contacts.
//!
//! `dagger_label_noise EXPERIMENT TEACHING_FILE PLACEMENTS`; prints, per region of the task, the
//! rms difference between the perturbed labels and between the network's output and the label
//! (arm outputs, share of the joint's range).

#![allow(clippy::unwrap_used)] // a test or an example: a panic is its failure report
use kinevo_sim::dagger::teacher_label;
use kinevo_sim::network::{ARM_OUTPUTS, Network};
use kinevo_sim::teaching::{TeachingFile, evaluation_seed};
use kinevo_sim::trial::run_trial_perturbed;
use kinevo_sim::{Experiment, NetworkShape};

const REGIONS: [&str; 4] = [
    "far (palm > 6 cm off the ball)",
    "near, ball resting",
    "ball up, before step 200",
    "after step 200",
];

#[derive(Default, Clone, Copy)]
struct Sums {
    n: usize,
    label_gap: f64,
    miss: f64,
}

fn rms_arm(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .take(ARM_OUTPUTS)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        / ARM_OUTPUTS as f64
}

fn main() {
    let mut args = std::env::args().skip(1);
    let e = Experiment::load(args.next().expect("experiment").as_ref()).unwrap();
    let shape = NetworkShape::of(&e);
    let file = TeachingFile::load(args.next().expect("teaching file").as_ref(), &shape).unwrap();
    let n: u32 = args.next().map_or(10, |a| a.parse().unwrap());
    let dagger = e.teaching.dagger.clone().unwrap();
    let tau = dagger.horizon(&e.teaching, e.task.kind);
    let finger_tau = dagger.finger_anticipation(tau);
    let r = e.scene.ball_diameter / 2.0;
    let mut sums = [Sums::default(); 4];
    for i in 0..n {
        let mut net = Network::new(
            shape,
            file.kinesthetic_weights.clone(),
            vec![0.0; shape.genetic_weights()],
        )
        .unwrap();
        let mut pending: Option<(usize, f64, Vec<f64>)> = None;
        run_trial_perturbed(
            &e,
            &mut net,
            evaluation_seed(e.seed ^ 0x5eed, i),
            |_, _| {},
            |view| {
                if let Some((region, gap, label)) = pending.take() {
                    let s = &mut sums[region];
                    s.n += 1;
                    s.label_gap += gap;
                    s.miss += rms_arm(view.outputs, &label);
                }
                if (view.step + 1) % dagger.label_every.max(1) == 0
                    && view.step + 1 < e.task.steps()
                {
                    let step = view.step + 1;
                    let scene = view.scene;
                    let label = |push: f64| teacher_label(&e, scene, step, tau, finger_tau, push);
                    let (Some(a), Some(b), Some(c)) = (
                        label(dagger.push),
                        label(dagger.push * 1.001),
                        label(dagger.push * 0.999),
                    ) else {
                        return;
                    };
                    let ball = scene.ball_position();
                    let palm = scene.palm_position();
                    let region = if step >= 200 {
                        3
                    } else if ball.z - (scene.table_top() + r) > 0.01 {
                        2
                    } else if (palm - ball).norm() > 0.06 {
                        0
                    } else {
                        1
                    };
                    pending = Some((region, 0.5 * (rms_arm(&a, &b) + rms_arm(&a, &c)), a));
                }
            },
        );
    }
    for (name, s) in REGIONS.iter().zip(&sums) {
        let k = s.n.max(1) as f64;
        println!(
            "{name:34} states {:5}  label vs label (push ±0.1 %) rms {:.4}  network vs label rms {:.4}",
            s.n,
            (s.label_gap / k).sqrt(),
            (s.miss / k).sqrt()
        );
    }
}
