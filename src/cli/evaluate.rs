//! `kinevo evaluate`: one individual of a run scored on placements evolution never saw (a seed
//! stream of their own), in parallel on every core. Evolution selects on its own placements, so
//! its recorded fitness is optimistic; this is the figure to compare runs and seeds by.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicUsize, Ordering};

use anyhow::Context;
use kinevo_master::formula::FitnessFormula;
use kinevo_master::formula::individual_fitness;
use kinevo_master::history::read_history_file;
use kinevo_master::run_dir::{history_path, stored_experiment, stored_teaching};
use kinevo_sim::demo_distance::TaughtReference;
use kinevo_sim::experiment::Mode;
use kinevo_sim::network::Network;
use kinevo_sim::placement::held_out_placement_seed;
use kinevo_sim::trial::{TrialOutcome, placement, run_trial};
use kinevo_sim::{Component, Experiment, NetworkShape};

use crate::output::say;

#[derive(Debug, clap::Args)]
pub struct EvaluateArgs {
    /// The run directory.
    #[arg(long)]
    pub run_dir: PathBuf,
    /// Generation (default: the last finished one).
    #[arg(long, short = 'g')]
    pub generation: Option<u32>,
    /// `best`, a candidate index of the generation (parents first), `taught` (the teaching
    /// file's network, genetic weights 0) or `zero` (every weight 0: the untaught network).
    #[arg(long, short = 'i', default_value = "best")]
    pub individual: String,
    /// Held-out placements to score on.
    #[arg(long, default_value_t = 50)]
    pub placements: u32,
    /// Threads simulating trials (default: every core).
    #[arg(long, short = 'w', value_parser = super::at_least_one)]
    pub threads: Option<usize>,
    /// One JSON object on stdout instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Also every trial: its placement (x, y on the table, metres) and components.
    #[arg(long)]
    pub per_trial: bool,
}

/// Which network to evaluate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Pick {
    /// The fittest candidate of the generation, by its recorded fitness.
    Best,
    Candidate(usize),
    /// The taught network alone.
    Taught,
    /// Every weight zero.
    Zero,
}

impl Pick {
    fn parse(text: &str) -> anyhow::Result<Pick> {
        Ok(match text {
            "best" => Pick::Best,
            "taught" => Pick::Taught,
            "zero" => Pick::Zero,
            n => Pick::Candidate(n.parse().with_context(|| {
                format!("--individual {n:?}: use best, taught, zero or a candidate index")
            })?),
        })
    }
}

/// Mean and sample standard deviation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Spread {
    pub mean: f64,
    pub sd: f64,
}

impl Spread {
    pub fn of(values: &[f64]) -> Spread {
        let n = values.len() as f64;
        if values.is_empty() {
            return Spread {
                mean: f64::NAN,
                sd: f64::NAN,
            };
        }
        let mean = values.iter().sum::<f64>() / n;
        let sd = if values.len() < 2 {
            0.0
        } else {
            (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
        };
        Spread { mean, sd }
    }

    pub fn to_json(self) -> serde_json::Value {
        serde_json::json!({ "mean": self.mean, "sd": self.sd })
    }
}

/// What an evaluation measured.
#[derive(Clone, Debug)]
pub struct Evaluation {
    /// Which network, in words.
    pub individual: String,
    pub placements: u32,
    pub components: Vec<(String, Spread)>,
    pub fitness: Spread,
    /// Trials that ended with the ball held (`grasp_succ`).
    pub held: usize,
    /// Trials the simulation abandoned (they score 0).
    pub failed: usize,
    /// Every trial: where the ball started and what it measured.
    pub trials: Vec<([f64; 2], TrialOutcome)>,
}

pub fn run(args: EvaluateArgs) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(args.placements > 0, "--placements must be at least 1");
    let pick = Pick::parse(&args.individual)?;
    let threads = args.threads.unwrap_or_else(super::default_threads);
    let e = evaluate_run(
        &args.run_dir,
        args.generation,
        pick,
        args.placements,
        threads,
    )?;
    if args.json {
        let mut json = e.to_json(&args.run_dir);
        if args.per_trial {
            json["trials"] = e.trials_json();
        }
        say!(
            "{}",
            serde_json::to_string(&json).expect("evaluations serialise")
        );
        return Ok(ExitCode::SUCCESS);
    }
    say!("{}: {}", args.run_dir.display(), e.individual);
    say!(
        "{} held-out placements (never used in evolution), {threads} threads",
        e.placements
    );
    say!("{:<12} {:>8} {:>8}", "", "mean", "sd");
    for (name, s) in &e.components {
        say!("{name:<12} {:>8.4} {:>8.4}", s.mean, s.sd);
    }
    say!(
        "{:<12} {:>8.4} {:>8.4}",
        "fitness",
        e.fitness.mean,
        e.fitness.sd
    );
    say!(
        "held         {}/{} trials ended with the ball held (grasp_succ)",
        e.held,
        e.placements
    );
    if e.failed > 0 {
        say!(
            "failed       {} trials were abandoned by the simulation (scored 0)",
            e.failed
        );
    }
    if args.per_trial {
        let names: Vec<&str> = Component::ALL.iter().map(|c| c.name()).collect();
        say!(
            "{:>5} {:>7} {:>7}{}",
            "trial",
            "x",
            "y",
            names
                .iter()
                .map(|n| format!(" {n:>10}"))
                .collect::<String>()
        );
        for (k, (at, o)) in e.trials.iter().enumerate() {
            let values: String = o
                .components
                .as_slice()
                .iter()
                .map(|v| format!(" {v:>10.4}"))
                .collect();
            say!(
                "{k:>5} {:>7.3} {:>7.3}{values}{}",
                at[0],
                at[1],
                o.failure
                    .as_deref()
                    .map_or(String::new(), |f| format!("  failed: {f}"))
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}

impl Evaluation {
    pub fn to_json(&self, run_dir: &Path) -> serde_json::Value {
        let components: serde_json::Map<String, serde_json::Value> = self
            .components
            .iter()
            .map(|(n, s)| (n.clone(), s.to_json()))
            .collect();
        serde_json::json!({
            "run_dir": run_dir,
            "individual": self.individual,
            "placements": self.placements,
            "components": components,
            "fitness": self.fitness.to_json(),
            "held": self.held,
            "failed": self.failed,
        })
    }

    fn trials_json(&self) -> serde_json::Value {
        self.trials
            .iter()
            .map(|(at, o)| {
                let components: serde_json::Map<String, serde_json::Value> =
                    Component::ALL.iter().map(|c| (c.name().to_owned(), o.components.get(*c).into())).collect();
                serde_json::json!({ "placement": at, "components": components, "failure": o.failure })
            })
            .collect()
    }

    /// The fraction of trials that ended with the ball held.
    pub fn held_fraction(&self) -> f64 {
        self.held as f64 / f64::from(self.placements.max(1))
    }
}

/// Scores the network `pick` names, of `generation` (default: the last), on `placements`
/// held-out placements with `threads` threads. The result depends on neither the thread count
/// nor the order the trials finish in.
pub fn evaluate_run(
    run_dir: &Path,
    generation: Option<u32>,
    pick: Pick,
    placements: u32,
    threads: usize,
) -> anyhow::Result<Evaluation> {
    let experiment = stored_experiment(run_dir)?;
    let formula = kinevo_master::run::check_experiment(&experiment)?;
    let (network, individual) = chosen_network(run_dir, &experiment, generation, pick)?;
    let seeds: Vec<u64> = (0..placements)
        .map(|k| held_out_placement_seed(experiment.seed, k))
        .collect();
    let demo_dist = demo_dist_of(&experiment, &network)?;
    let mut outcomes = simulate(&experiment, &network, &seeds, threads);
    for o in &mut outcomes {
        set_demo_dist(o, demo_dist);
    }
    let mut e = summarise(&formula, individual, placements, &outcomes);
    e.trials = seeds
        .iter()
        .map(|&s| placement(&experiment.scene, s))
        .zip(outcomes)
        .collect();
    Ok(e)
}

fn summarise(
    formula: &FitnessFormula,
    individual: String,
    placements: u32,
    outcomes: &[TrialOutcome],
) -> Evaluation {
    let components = Component::ALL
        .iter()
        .map(|&c| {
            let values: Vec<f64> = outcomes.iter().map(|o| o.components.get(c)).collect();
            (c.name().to_owned(), Spread::of(&values))
        })
        .collect();
    let fitness: Vec<f64> = outcomes
        .iter()
        .map(|o| individual_fitness(formula, std::slice::from_ref(o)))
        .collect();
    Evaluation {
        individual,
        placements,
        components,
        fitness: Spread::of(&fitness),
        held: outcomes
            .iter()
            .filter(|o| o.failure.is_none() && o.components.get(Component::GraspSucc) >= 0.5)
            .count(),
        failed: outcomes.iter().filter(|o| o.failure.is_some()).count(),
        trials: Vec::new(),
    }
}

/// The network to evaluate and its description.
fn chosen_network(
    run_dir: &Path,
    experiment: &Experiment,
    generation: Option<u32>,
    pick: Pick,
) -> anyhow::Result<(Network, String)> {
    let shape = NetworkShape::of(experiment);
    let taught = || -> anyhow::Result<Vec<f64>> {
        Ok(stored_teaching(run_dir, experiment)?
            .map(|t| t.kinesthetic_weights)
            .unwrap_or_else(|| vec![0.0; shape.kinesthetic_weights()]))
    };
    let zero_genetic = vec![0.0; shape.genetic_weights()];
    let history = read_history_file(&history_path(run_dir))?;
    let candidate = match pick {
        Pick::Zero => {
            let net = Network::new(shape, vec![0.0; shape.kinesthetic_weights()], zero_genetic)?;
            return Ok((
                net,
                "the zero-weight network (nothing taught, nothing evolved)".to_owned(),
            ));
        }
        Pick::Taught => {
            anyhow::ensure!(
                experiment.evolution.mode != Mode::Pure,
                "a pure-evolution run has no taught network"
            );
            let net = Network::new(shape, taught()?, zero_genetic)?;
            return Ok((net, "the taught network (genetic weights 0)".to_owned()));
        }
        Pick::Best if history.is_empty() && experiment.evolution.mode == Mode::Taught => {
            let net = Network::new(shape, taught()?, zero_genetic)?;
            return Ok((
                net,
                "the taught network (the run evolves nothing)".to_owned(),
            ));
        }
        Pick::Best | Pick::Candidate(_) => pick,
    };
    let g = match generation {
        Some(g) => g,
        None => history
            .len()
            .checked_sub(1)
            .context("the run has no finished generation yet")? as u32,
    };
    let record = history
        .get(g as usize)
        .with_context(|| format!("generation {g} has not finished ({} have)", history.len()))?;
    let index = match candidate {
        Pick::Candidate(c) => {
            anyhow::ensure!(
                c < record.individuals.len(),
                "generation {g} has candidates 0..{}",
                record.individuals.len()
            );
            c
        }
        _ => record
            .best_candidate()
            .map(|(i, _)| i)
            .context("the generation has no candidates")?,
    };
    let ind = &record.individuals[index];
    let genes = hex::decode(&ind.genes).context("the history holds malformed genes")?;
    // An alternating run re-taught the kinesthetic group: the weights in force at generation g.
    let kinesthetic =
        kinevo_master::run::weights_at(run_dir, g, taught()?).map_err(anyhow::Error::msg)?;
    let net = Network::from_genes(shape, kinesthetic, &genes)?;
    let description = format!(
        "generation {g}, candidate {index} (id {}), recorded fitness {:.4}",
        ind.id, ind.fitness
    );
    Ok((net, description))
}

/// `network`'s `demo_dist` when the experiment's formula uses it (as workers measure it: they
/// report 0 otherwise), for replays and evaluations to score trials as the run did.
pub fn demo_dist_of(experiment: &Experiment, network: &Network) -> anyhow::Result<Option<f64>> {
    let formula = kinevo_master::run::check_experiment(experiment)?;
    if !formula.components().contains(&Component::DemoDist) {
        return Ok(None);
    }
    let reference = TaughtReference::of_experiment(experiment, network.kinesthetic())?;
    Ok(Some(reference.demo_dist(&mut network.clone())))
}

/// Sets `demo_dist` in every trial that did not fail.
pub fn set_demo_dist(outcome: &mut TrialOutcome, demo_dist: Option<f64>) {
    if let (Some(d), None) = (demo_dist, &outcome.failure) {
        outcome.components.set(Component::DemoDist, d);
    }
}

/// One trial per placement seed, spread over `threads` threads; the outcomes in seed order.
fn simulate(
    experiment: &Experiment,
    network: &Network,
    seeds: &[u64],
    threads: usize,
) -> Vec<TrialOutcome> {
    let next = AtomicUsize::new(0);
    let mut results: Vec<(usize, TrialOutcome)> = std::thread::scope(|s| {
        let workers: Vec<_> = (0..threads.min(seeds.len()).max(1))
            .map(|_| {
                s.spawn(|| {
                    let mut done = Vec::new();
                    loop {
                        let k = next.fetch_add(1, Ordering::Relaxed);
                        let Some(&seed) = seeds.get(k) else { break };
                        let mut net = network.clone();
                        done.push((k, run_trial(experiment, &mut net, seed)));
                    }
                    done
                })
            })
            .collect();
        workers
            .into_iter()
            .flat_map(|w| w.join().expect("a simulation thread panicked"))
            .collect()
    });
    results.sort_by_key(|(k, _)| *k);
    results.into_iter().map(|(_, o)| o).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_is_the_mean_and_the_sample_deviation() {
        let s = Spread::of(&[1.0, 2.0, 3.0, 4.0]);
        assert_eq!(s.mean, 2.5);
        assert!((s.sd - 1.290_994_448_735_805_6).abs() < 1e-12);
        assert_eq!(Spread::of(&[0.7]).sd, 0.0);
    }

    #[test]
    fn individuals_are_named_by_word_or_index() {
        assert_eq!(Pick::parse("best").unwrap(), Pick::Best);
        assert_eq!(Pick::parse("taught").unwrap(), Pick::Taught);
        assert_eq!(Pick::parse("zero").unwrap(), Pick::Zero);
        assert_eq!(Pick::parse("3").unwrap(), Pick::Candidate(3));
        assert!(
            Pick::parse("worst")
                .unwrap_err()
                .to_string()
                .contains("candidate index")
        );
    }
}
