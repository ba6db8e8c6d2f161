//! The distribution of eq. 4.9's mean contact force (newtons) on the grasp task, behind the
//! `force` normalisation of `kinevo_sim::fitness::normalised_force`: 80 random `grasp-pure`
//! networks × 4 trials, a taught grasp network on 20 fresh placements, and the demonstrations
//! that held the ball.
//!
//! ```sh
//! kinevo teach -e grasp-combined-small -o grasp.json
//! cargo run --release -p kinevo-sim --example force_distribution -- experiments/grasp-combined-small.toml grasp.json
//! ```

#![allow(clippy::unwrap_used)] // a test or an example: a panic is its failure report

use kinevo_sim::fitness::FORCE_REFERENCE;
use kinevo_sim::network::Network;
use kinevo_sim::teaching::{TeachingFile, evaluation_seed};
use kinevo_sim::trial::run_trial;
use kinevo_sim::{Component, Experiment, NetworkShape};
use rand::{RngExt, SeedableRng};
/// The mean force that `normalised_force` turned into `f`.
fn newtons(f: f64) -> f64 {
    FORCE_REFERENCE * f / (1.0 - f)
}

fn report(label: &str, mut v: Vec<f64>) {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let n = v.len();
    let mean = v.iter().sum::<f64>() / n as f64;
    println!(
        "{label}: n {n} mean {mean:.1} N, p50 {:.1}, p90 {:.1}, max {:.1} N; force component p50 {:.3} max {:.3}",
        v[n / 2],
        v[n * 9 / 10],
        v[n - 1],
        kinevo_sim::fitness::normalised_force(v[n / 2]),
        kinevo_sim::fitness::normalised_force(v[n - 1])
    );
}
fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.len() != 3 {
        eprintln!("usage: force_distribution EXPERIMENT.toml TEACHING.json");
        std::process::exit(2);
    }
    let pure = Experiment::from_toml_str("name = \"p\"\n[task]\nkind = \"grasp\"\n[network]\ngenetic_hidden = 14\n[evolution]\nmode = \"pure\"\n[fitness]\nformula = \"force\"\n").unwrap();
    let shape = NetworkShape::of(&pure);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let mut v = vec![];
    for _ in 0..80 {
        let genes: Vec<u8> = (0..shape.genetic_weights()).map(|_| rng.random()).collect();
        let net = Network::from_genes(shape, vec![], &genes).unwrap();
        for _ in 0..4 {
            v.push(newtons(
                run_trial(&pure, &mut net.clone(), rng.random())
                    .components
                    .get(Component::Force),
            ));
        }
    }
    report("random grasp-pure generation (80 networks x 4 trials)", v);
    let e = Experiment::load(args[1].as_ref()).unwrap();
    let shape = NetworkShape::of(&e);
    let file = TeachingFile::load(args[2].as_ref(), &shape).unwrap();
    let net = Network::new(
        shape,
        file.kinesthetic_weights.clone(),
        vec![0.0; shape.genetic_weights()],
    )
    .unwrap();
    let v: Vec<f64> = (0..20)
        .map(|i| {
            newtons(
                run_trial(&e, &mut net.clone(), evaluation_seed(e.seed, i))
                    .components
                    .get(Component::Force),
            )
        })
        .collect();
    report("taught grasp network (20 fresh placements)", v);
    let demos: Vec<f64> = (0..10)
        .map(|i| kinevo_sim::demonstration::demonstrate(&e, i))
        .filter(|d| d.succeeded)
        .map(|d| newtons(d.components.get(Component::Force)))
        .collect();
    report("grasp demonstrations that held the ball", demos);
}
