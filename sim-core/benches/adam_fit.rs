//! The Adam fit of the default experiment's network (`grasp-dagger-adam`: 32 kinesthetic units,
//! batches of 8) on synthetic pairs: µs per pair and epoch on one and on two threads, and a hash
//! of the fitted weights' bits, which a change that keeps the fit's arithmetic must leave as it
//! was (and which must not depend on the thread count).
//!
//! `cargo bench -p kinevo-sim --bench adam_fit [-- PAIRS EPOCHS THREADS]` (default 6000 pairs, 20
//! epochs, threads `1,2`).

#![allow(clippy::unwrap_used)] // a benchmark: a panic is its failure report
use std::time::Instant;

use kinevo_sim::network::Network;
use kinevo_sim::training::{Dataset, adam, nguyen_widrow};
use kinevo_sim::{Experiment, NetworkShape};
use rand::{RngExt, SeedableRng};

fn main() {
    let mut args = std::env::args().skip(1).filter(|a| a != "--bench");
    let pairs: usize = args.next().map_or(6000, |a| a.parse().unwrap());
    let epochs: usize = args.next().map_or(20, |a| a.parse().unwrap());
    let threads: Vec<usize> = args.next().map_or(vec![1, 2], |a| {
        a.split(',').map(|t| t.parse().unwrap()).collect()
    });
    let preset = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../experiments/grasp-dagger-adam.toml"
    );
    let experiment = Experiment::load(preset.as_ref()).unwrap();
    let shape = NetworkShape::of(&experiment);
    let zero_genes = vec![0.0; shape.genetic_weights()];
    // Labels from another network of the same shape, on inputs uniform in [0, 1].
    let mut teacher = Network::new(shape, nguyen_widrow(&shape, 11), zero_genes.clone()).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let mut data = Dataset::default();
    let mut y = vec![0.0; shape.outputs];
    for _ in 0..pairs {
        let x: Vec<f64> = (0..shape.inputs).map(|_| rng.random()).collect();
        teacher.forward(&x, &mut y);
        data.inputs.push(x);
        data.targets.push(y.clone());
    }
    let config = experiment.teaching.adam.clone().unwrap_or_default();
    println!(
        "fit={} pairs={pairs} epochs={epochs} weights={} batch={}",
        experiment.name,
        shape.fitted_weights(),
        config.batch
    );
    for threads in threads {
        let mut network =
            Network::new(shape, nguyen_widrow(&shape, 3), zero_genes.clone()).unwrap();
        let start = Instant::now();
        let fit = adam(
            &mut network,
            &data,
            &config,
            epochs,
            7,
            threads,
            |_, _, _| {},
        );
        let seconds = start.elapsed().as_secs_f64();
        // FNV-1a over the weights' bits.
        let hash = network
            .kinesthetic()
            .iter()
            .fold(0xcbf2_9ce4_8422_2325_u64, |h, w| {
                (h ^ w.to_bits()).wrapping_mul(0x0000_0100_0000_01b3)
            });
        println!(
            "threads={threads} us_per_pair_epoch={:.3} seconds={seconds:.2} mse={:.4e} weights_hash={hash:016x}",
            seconds * 1e6 / (pairs * epochs) as f64,
            fit.mse.last().unwrap()
        );
    }
}
