//! Which individual of a run, and its network as the run used it.

use std::path::Path;
use std::str::FromStr;

use anyhow::Context;
use kinevo_master::history::{GenerationRecord, IndividualRecord, read_history_file};
use kinevo_master::run_dir::{history_path, stored_teaching};
use kinevo_sim::experiment::Mode;
use kinevo_sim::network::Network;
use kinevo_sim::{Experiment, NetworkShape};

/// Which network of a run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Pick {
    /// The generation's best, as the run named it (`best_candidate`: what selection ranked
    /// first, or the highest lower bound).
    Best,
    /// A candidate of the generation by index (parents first).
    Candidate(usize),
    /// The taught network alone (genetic weights 0).
    Taught,
    /// Every weight zero: nothing taught, nothing evolved.
    Zero,
}

impl FromStr for Pick {
    type Err = anyhow::Error;

    /// `best`, `taught`, `zero` or a candidate index.
    fn from_str(text: &str) -> anyhow::Result<Pick> {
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

/// A recorded candidate of a generation and the network it was.
#[derive(Clone, Debug)]
pub struct Candidate {
    pub generation: u32,
    pub index: usize,
    /// The generation's record: its placement seeds and every candidate's trials.
    pub record: GenerationRecord,
    pub network: Network,
}

impl Candidate {
    pub fn individual(&self) -> &IndividualRecord {
        &self.record.individuals[self.index]
    }
}

/// The kinesthetic weights of the run's teaching file, or zeros for a run that taught nothing.
fn taught_weights(run_dir: &Path, experiment: &Experiment) -> anyhow::Result<Vec<f64>> {
    let shape = NetworkShape::of(experiment);
    Ok(stored_teaching(run_dir, experiment)?
        .map(|t| t.kinesthetic_weights)
        .unwrap_or_else(|| vec![0.0; shape.kinesthetic_weights()]))
}

/// Candidate `pick` (`Best` or `Candidate`) of `generation` (default: the last finished one),
/// with the kinesthetic weights in force at that generation (an alternating run re-teaches).
pub fn candidate(
    run_dir: &Path,
    experiment: &Experiment,
    generation: Option<u32>,
    pick: Pick,
) -> anyhow::Result<Candidate> {
    let mut history = read_history_file(&history_path(run_dir))?;
    let g = match generation {
        Some(g) => g,
        None => history
            .len()
            .checked_sub(1)
            .context("the run has no finished generation yet")? as u32,
    };
    anyhow::ensure!(
        (g as usize) < history.len(),
        "generation {g} has not finished ({} have)",
        history.len()
    );
    let record = history.swap_remove(g as usize);
    let index = match pick {
        Pick::Candidate(c) => {
            anyhow::ensure!(
                c < record.individuals.len(),
                "generation {g} has candidates 0..{}",
                record.individuals.len()
            );
            c
        }
        Pick::Best => record
            .best_candidate()
            .map(|(i, _)| i)
            .context("the generation has no candidates")?,
        Pick::Taught | Pick::Zero => {
            anyhow::bail!("{pick:?} is not a candidate of a generation")
        }
    };
    let genes = hex::decode(&record.individuals[index].genes)
        .context("the history holds malformed genes")?;
    let kinesthetic =
        kinevo_master::run::weights_at(run_dir, g, taught_weights(run_dir, experiment)?)
            .map_err(anyhow::Error::msg)?;
    let network = Network::from_genes(NetworkShape::of(experiment), kinesthetic, &genes)?;
    Ok(Candidate {
        generation: g,
        index,
        record,
        network,
    })
}

/// The network `pick` names, of `generation` (default: the last finished one), and a
/// description of it in words.
pub fn network(
    run_dir: &Path,
    experiment: &Experiment,
    generation: Option<u32>,
    pick: Pick,
) -> anyhow::Result<(Network, String)> {
    let shape = NetworkShape::of(experiment);
    let zero_genetic = || vec![0.0; shape.genetic_weights()];
    match pick {
        Pick::Zero => {
            let net = Network::new(
                shape,
                vec![0.0; shape.kinesthetic_weights()],
                zero_genetic(),
            )?;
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
            let net = Network::new(shape, taught_weights(run_dir, experiment)?, zero_genetic())?;
            return Ok((net, "the taught network (genetic weights 0)".to_owned()));
        }
        Pick::Best if experiment.evolution.mode == Mode::Taught => {
            let history = read_history_file(&history_path(run_dir))?;
            if history.is_empty() {
                let net =
                    Network::new(shape, taught_weights(run_dir, experiment)?, zero_genetic())?;
                return Ok((
                    net,
                    "the taught network (the run evolves nothing)".to_owned(),
                ));
            }
        }
        Pick::Best | Pick::Candidate(_) => {}
    }
    let c = candidate(run_dir, experiment, generation, pick)?;
    let ind = c.individual();
    let description = format!(
        "generation {}, candidate {} (id {}), recorded fitness {:.4}",
        c.generation, c.index, ind.id, ind.fitness
    );
    Ok((c.network, description))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn individuals_are_named_by_word_or_index() {
        assert_eq!("best".parse::<Pick>().unwrap(), Pick::Best);
        assert_eq!("taught".parse::<Pick>().unwrap(), Pick::Taught);
        assert_eq!("zero".parse::<Pick>().unwrap(), Pick::Zero);
        assert_eq!("3".parse::<Pick>().unwrap(), Pick::Candidate(3));
        assert!(
            "worst"
                .parse::<Pick>()
                .unwrap_err()
                .to_string()
                .contains("candidate index")
        );
    }
}
