//! How far one-step mutations move a taught network: the taught network (the zero genotype under
//! the centred gene map) and MUTANTS random walks from it, each `small` mutation moving every gene
//! by a uniform integer in [−STEP, STEP] with probability RATE (1: the thesis' small mutation);
//! after each of the walk's lengths in LENGTHS (comma-separated, mutations applied one after
//! another as an unselected lineage would) each mutant is scored on the first N held-out
//! placements, those `kinevo evaluate` scores on. Prints the held counts and the mean `move` (or
//! `grasp`) per length.
//! Args: EXPERIMENT TEACHING_FILE N MUTANTS STEP RATE LENGTHS

#![allow(clippy::unwrap_used)] // a test or an example: a panic is its failure report
use kinevo_sim::batch::{TrialTask, run_trials};
use kinevo_sim::components::Component;
use kinevo_sim::experiment::TaskKind;
use kinevo_sim::network::Network;
use kinevo_sim::placement::held_out_placement_seed;
use kinevo_sim::teaching::{Summary, TeachingFile};
use kinevo_sim::{Experiment, NetworkShape};
use rand::{RngExt, SeedableRng};

fn main() {
    let mut args = std::env::args().skip(1);
    let e = Experiment::load(args.next().expect("experiment").as_ref()).unwrap();
    let shape = NetworkShape::of(&e);
    let file = TeachingFile::load(args.next().expect("teaching file").as_ref(), &shape).unwrap();
    let n: u32 = args.next().expect("placements").parse().unwrap();
    let mutants: usize = args.next().expect("mutants").parse().unwrap();
    let step: i16 = args.next().expect("step").parse().unwrap();
    let rate: f64 = args.next().expect("rate").parse().unwrap();
    let lengths: Vec<usize> = args
        .next()
        .expect("lengths")
        .split(',')
        .map(|l| l.parse().unwrap())
        .collect();
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let zero = shape.gene_map.zero_gene();
    let score = |genes: &[Vec<u8>]| -> Vec<Summary> {
        let networks: Vec<Network> = genes
            .iter()
            .map(|g| Network::from_genes(shape, file.kinesthetic_weights.clone(), g).unwrap())
            .collect();
        let tasks: Vec<TrialTask> = (0..networks.len())
            .flat_map(|k| {
                (0..n).map(move |i| TrialTask {
                    network: k,
                    placement_seed: held_out_placement_seed(e.seed, i),
                })
            })
            .collect();
        let outcomes = run_trials(&e, &networks, &tasks, threads);
        outcomes
            .chunks(n as usize)
            .map(|chunk| {
                let mut s = Summary::default();
                for o in chunk {
                    s.add(&o.as_ref().unwrap().components);
                }
                s
            })
            .collect()
    };
    let task = if e.task.kind == TaskKind::Move {
        Component::Move
    } else {
        Component::Grasp
    };
    let taught = &score(&[vec![zero; shape.genetic_weights()]])[0];
    println!(
        "taught: held {} of {n}, {} {:.3}",
        taught.held,
        task.name(),
        taught.means().get(task)
    );
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(e.seed);
    let mut walks = vec![vec![zero; shape.genetic_weights()]; mutants];
    let mut done = 0;
    for &length in &lengths {
        for _ in done..length {
            for genes in &mut walks {
                for g in genes.iter_mut() {
                    if rate >= 1.0 || rng.random_bool(rate) {
                        *g = (i16::from(*g) + rng.random_range(-step..=step)).clamp(0, 255) as u8;
                    }
                }
            }
        }
        done = length;
        let scores = score(&walks);
        let held: Vec<u32> = scores.iter().map(|s| s.held).collect();
        let mean_held = f64::from(held.iter().sum::<u32>()) / mutants as f64;
        let mean_task = scores.iter().map(|s| s.means().get(task)).sum::<f64>() / mutants as f64;
        println!(
            "after {length} mutations (step {step}, rate {rate}): held {held:?} of {n}, mean {mean_held:.1}, {} {mean_task:.3}",
            task.name()
        );
    }
}
