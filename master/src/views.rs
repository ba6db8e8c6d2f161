//! What the run shows: its status, its finished generations and their individuals, as the
//! Monitor service and the metrics read them. Reading changes nothing.

use std::time::Instant;

use crate::error::RunError;
use crate::genotype::Genotype;
pub use crate::history::GenerationSummary;
use crate::job_board::JobCounts;
use crate::run::Run;

/// The last finished generation's fitness figures.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FitnessFigures {
    pub best: f64,
    pub mean: f64,
    pub worst: f64,
}

/// What `GetStatus` shows.
#[derive(Clone, Debug, PartialEq)]
pub struct RunStatus {
    pub run_name: String,
    pub experiment_hash: String,
    pub generation: u32,
    pub generations: u32,
    pub trials_per_individual: u32,
    /// The last finished generation's fitness, once one has finished.
    pub last: Option<FitnessFigures>,
    pub evaluations_per_second: f64,
    pub connected_workers: usize,
    pub finished: bool,
    /// The current generation's jobs.
    pub jobs: JobCounts,
    /// Why the last finished generation could not be stored, until it is.
    pub storage_error: Option<String>,
    /// Second results of a job that differed bit for bit from the first.
    pub result_mismatches: u64,
}

/// One trial of a recorded candidate.
#[derive(Clone, Debug, PartialEq)]
pub struct TrialView {
    pub components: Vec<f64>,
    /// The simulation abandoned it (it scored 0).
    pub failed: bool,
}

/// One candidate of a finished generation, for `GetIndividual`.
#[derive(Clone, Debug, PartialEq)]
pub struct IndividualView {
    pub generation: u32,
    pub candidate: u32,
    pub id: u64,
    pub parent: Option<u64>,
    pub origin: &'static str,
    pub genes: Vec<u8>,
    /// The genes' weights under the experiment's gene map.
    pub weights: Vec<f64>,
    pub fitness: f64,
    /// Its mean over every trial since birth, with `parent_fitness = "lifetime"` (what selection
    /// ranked it by) or `"lower_bound"`.
    pub lifetime_fitness: Option<f64>,
    /// What the generation's best was picked by, with `best` or `parent_fitness =
    /// "lower_bound"`.
    pub lower_bound: Option<f64>,
    pub selected: bool,
    pub trials: Vec<TrialView>,
}

impl Run {
    /// The run at a glance, as of `now` (a lease that has run out counts as waiting).
    pub fn status(&self, now: Instant) -> RunStatus {
        RunStatus {
            run_name: self.experiment().name.clone(),
            experiment_hash: self.definition().hash.clone(),
            generation: self.generation(),
            generations: self.evolution().generations(),
            trials_per_individual: self.evolution().trials_per_individual(),
            last: self.history().last().map(|r| FitnessFigures {
                best: r.best_fitness,
                mean: r.mean_fitness,
                worst: r.worst_fitness,
            }),
            evaluations_per_second: self.throughput().per_second(now),
            connected_workers: self.workers().connected(now),
            finished: self.is_finished(),
            jobs: self.board().counts_at(now),
            storage_error: self.storage_error().map(str::to_owned),
            result_mismatches: self.result_mismatches(),
        }
    }

    /// Finished generations `from..=to` (to the last one when `to` is `None`).
    pub fn generations(
        &self,
        from: u32,
        to: Option<u32>,
    ) -> Result<Vec<GenerationSummary>, RunError> {
        let history = self.history();
        let finished = history.len() as u32;
        if from >= finished {
            return Err(RunError::UnknownGeneration {
                generation: from,
                finished,
            });
        }
        let to = to.unwrap_or(finished - 1).min(finished - 1);
        Ok((from..=to)
            .map(|g| GenerationSummary {
                record: history[g as usize].clone(),
                wall_time_s: self.timings().get(g as usize).copied().unwrap_or(0.0),
            })
            .collect())
    }

    /// A candidate of a finished generation; the best one when `candidate` is `None`.
    pub fn individual(
        &self,
        generation: u32,
        candidate: Option<u32>,
    ) -> Result<IndividualView, RunError> {
        let history = self.history();
        let record = history
            .get(generation as usize)
            .ok_or(RunError::UnknownGeneration {
                generation,
                finished: history.len() as u32,
            })?;
        let index = match candidate {
            Some(c) => c as usize,
            None => record.best_candidate().map_or(0, |(i, _)| i),
        };
        let ind = record
            .individuals
            .get(index)
            .ok_or(RunError::UnknownCandidate {
                generation,
                candidate: index as u32,
                count: record.individuals.len(),
            })?;
        let genes = hex::decode(&ind.genes).unwrap_or_default();
        Ok(IndividualView {
            generation,
            candidate: ind.candidate,
            id: ind.id,
            parent: ind.parent,
            origin: ind.origin.name(),
            genes: genes.clone(),
            weights: Genotype(genes).weights(self.experiment().evolution.gene_map),
            fitness: ind.fitness,
            lifetime_fitness: ind.lifetime_fitness,
            lower_bound: ind.lower_bound,
            selected: ind.selected,
            trials: ind
                .trials
                .iter()
                .map(|t| TrialView {
                    components: t.components.clone(),
                    failed: t.failure.is_some(),
                })
                .collect(),
        })
    }
}
