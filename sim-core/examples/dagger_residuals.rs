//! Where a taught network misses the DAgger labels: mean squared error per output, on the
//! demonstrations' pairs and on one round of labels from its own rollouts.

#![allow(clippy::unwrap_used)] // a test or an example: a panic is its failure report
use kinevo_sim::dagger::label_rollouts;
use kinevo_sim::network::Network;
use kinevo_sim::teaching::{TeachingFile, demonstration_set};
use kinevo_sim::training::Dataset;
use kinevo_sim::{Experiment, NetworkShape};

fn per_output(net: &mut Network, data: &Dataset) -> Vec<f64> {
    let n = net.shape().outputs;
    let mut y = vec![0.0; n];
    let mut sums = vec![0.0; n];
    for (x, t) in data.inputs.iter().zip(&data.targets) {
        net.forward(x, &mut y);
        for k in 0..n {
            sums[k] += (y[k] - t[k]).powi(2);
        }
    }
    sums.iter().map(|s| s / data.len() as f64).collect()
}

fn main() {
    let mut args = std::env::args().skip(1);
    let e = Experiment::load(args.next().expect("experiment").as_ref()).unwrap();
    let shape = NetworkShape::of(&e);
    let file = TeachingFile::load(args.next().expect("teaching file").as_ref(), &shape).unwrap();
    let mut net = Network::new(
        shape,
        file.kinesthetic_weights,
        vec![0.0; shape.genetic_weights()],
    )
    .unwrap();
    let demos = demonstration_set(&e, |_| {}).unwrap().data;
    let labels = label_rollouts(&e, &net, 99, e.teaching.dagger.as_ref().unwrap(), 2);
    let f = |v: Vec<f64>| {
        v.iter()
            .map(|x| format!("{x:.1e}"))
            .collect::<Vec<_>>()
            .join(" ")
    };
    println!("demos  {}", f(per_output(&mut net, &demos)));
    println!("labels {}", f(per_output(&mut net, &labels)));
    // label spread: variance of each output's labels
    let n = shape.outputs;
    let mean: Vec<f64> = (0..n)
        .map(|k| labels.targets.iter().map(|t| t[k]).sum::<f64>() / labels.len() as f64)
        .collect();
    let var: Vec<f64> = (0..n)
        .map(|k| {
            labels
                .targets
                .iter()
                .map(|t| (t[k] - mean[k]).powi(2))
                .sum::<f64>()
                / labels.len() as f64
        })
        .collect();
    println!("var    {}", f(var));
}
