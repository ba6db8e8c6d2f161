//! How long `demo_dist` takes per individual, and the demonstrations a worker rebuilds for it.

#![allow(clippy::unwrap_used)] // a test or an example: a panic is its failure report
use kinevo_sim::demo_distance::TaughtReference;
use kinevo_sim::network::Network;
use kinevo_sim::teaching::{demonstration_set, teach};
use kinevo_sim::{Experiment, NetworkShape};
use std::time::Instant;

fn main() {
    let path = std::env::args().nth(1).expect("an experiment file");
    let e = Experiment::load(path.as_ref()).unwrap();
    let shape = NetworkShape::of(&e);
    let taught = teach(&e, |_| {}).unwrap().file.kinesthetic_weights;
    let started = Instant::now();
    let set = demonstration_set(&e, |_| {}).unwrap();
    println!(
        "demonstrations rebuilt in {:.2} s ({} pairs)",
        started.elapsed().as_secs_f64(),
        set.data.len()
    );
    let reference = TaughtReference::new(shape, &taught, set.data.inputs).unwrap();
    let mut net = Network::from_genes(shape, taught, &vec![140; shape.genetic_weights()]).unwrap();
    let n = 200;
    let started = Instant::now();
    let mut d = 0.0;
    for _ in 0..n {
        d += reference.demo_dist(&mut net);
    }
    println!(
        "demo_dist {:.4}: {:.3} ms per individual",
        d / n as f64,
        started.elapsed().as_secs_f64() * 1e3 / n as f64
    );
}
