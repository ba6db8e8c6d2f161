//! A taught network in closed loop beside the DAgger labeller's answer in the states it reaches.

#![allow(clippy::unwrap_used)] // a test or an example: a panic is its failure report
use kinevo_sim::dagger::teacher_label;
use kinevo_sim::network::Network;
use kinevo_sim::teaching::{TeachingFile, evaluation_seed};
use kinevo_sim::trial::run_trial_observed;
use kinevo_sim::{Experiment, NetworkShape};

fn main() {
    let mut args = std::env::args().skip(1);
    let e = Experiment::load(args.next().expect("experiment").as_ref()).unwrap();
    let shape = NetworkShape::of(&e);
    let file = TeachingFile::load(args.next().expect("teaching file").as_ref(), &shape).unwrap();
    let index: u32 = args.next().map_or(0, |a| a.parse().unwrap());
    let mut net = Network::new(
        shape,
        file.kinesthetic_weights,
        vec![0.0; shape.genetic_weights()],
    )
    .unwrap();
    let out = run_trial_observed(&e, &mut net, evaluation_seed(e.seed, index), |v| {
        if v.step % 10 == 0 {
            let s = v.scene;
            let (p, b) = (s.palm_position(), s.ball_position());
            let c = s.contacts();
            let label = teacher_label(&e, s, v.step + 1, 30, 0, 1.0).expect("the copy ran");
            let err: f64 = (0..9)
                .map(|k| (label[k] - v.outputs[k]).powi(2))
                .sum::<f64>()
                / 9.0;
            println!(
                "t {:3} palm-ball {:+.3} {:+.3} {:+.3} fingers net {:.2} teacher {:.2} tips {} palm {} arm err {:.4}",
                v.step,
                p.x - b.x,
                p.y - b.y,
                p.z - b.z,
                v.outputs[9],
                label[9],
                c.fingertips_on_ball.iter().filter(|&&c| c).count(),
                c.palm_on_ball as u8,
                err
            );
        }
    });
    println!("{:?}", out.components);
}
