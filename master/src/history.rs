//! The generation history: one JSON line per finished generation in `history.jsonl`, with every
//! component of every trial of every candidate, so a run can be re-scored under another formula
//! without simulating. The file holds only what the experiment and seed determine; wall times,
//! which differ between runs, are kept apart (`timing.jsonl`).

use std::fs;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use kinevo_sim::FitnessComponents;

use kinevo_sim::trial::TrialOutcome;

use crate::formula::{FitnessFormula, individual_fitness};
use crate::mutation::Origin;

/// One finished generation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GenerationRecord {
    pub generation: u32,
    pub trials_per_individual: u32,
    pub placement_seeds: Vec<u64>,
    /// The bit-flip probability of this generation's offspring (0 for `small` mutation).
    pub mutation_rate: f64,
    /// The highest of the candidates' `fitness` this generation (what the trial schedule
    /// watches). With `parent_fitness = "lifetime"` selection ranks by lifetime fitness, and
    /// with `best` or `parent_fitness = "lower_bound"` the best is the highest lower bound, so
    /// [`Self::best_candidate`] need not be the candidate with this fitness.
    pub best_fitness: f64,
    pub mean_fitness: f64,
    pub worst_fitness: f64,
    /// Component names, the order of `component_means` and of every trial's `components`.
    pub component_names: Vec<String>,
    /// Mean of each component over every trial of every candidate.
    pub component_means: Vec<f64>,
    pub failed_trials: u32,
    /// The teaching phase that came before this generation (`[evolution] alternate`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub teaching: Option<TeachingRecord>,
    /// Parents first, then offspring. The last field: [`GenerationRecord::to_line`] relies on it.
    pub individuals: Vec<IndividualRecord>,
}

/// A teaching phase of alternating teaching and evolution, as the history shows it (the
/// weights it left are in `teaching-phases.jsonl`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TeachingRecord {
    /// The sub-task taught: the first the watched individual failed (`reach`, `grasp`, `lift`,
    /// `carry`, `put_down`).
    pub subtask: String,
    /// Lineage id of the individual watched and corrected: the best of the generation before.
    pub watched_id: u64,
    /// Fresh placements it was watched on, and how many of them it held the ball in.
    pub watched_trials: u32,
    pub watched_held: u32,
    /// Mean components of the watched trials, in `component_names` order.
    pub watched_means: Vec<f64>,
    /// Corrected demonstrations added (they did the task), of those tried.
    pub demonstrations: u32,
    pub tried: u32,
    /// Training pairs of the re-fit, and its MSE before and after.
    pub pairs: usize,
    pub mse_before: f64,
    pub mse_after: f64,
}

/// One candidate of a generation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct IndividualRecord {
    pub candidate: u32,
    pub id: u64,
    pub parent: Option<u64>,
    pub origin: Origin,
    /// Genes as hex, two digits each.
    pub genes: String,
    /// The mean score over this generation's trials.
    pub fitness: f64,
    /// With `[evolution] parent_fitness = "lifetime"` (or `"lower_bound"`): the mean score over
    /// every trial the individual has had, this generation's included — what selection ranked
    /// it by (or what its lower bound is taken from).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lifetime_fitness: Option<f64>,
    /// With `[evolution] parent_fitness` or `best = "lower_bound"`: the lifetime fitness less two
    /// standard errors — what the generation's best was picked by (and, with the former, what
    /// selection ranked).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lower_bound: Option<f64>,
    /// Survived into the next generation's parents.
    pub selected: bool,
    pub trials: Vec<TrialRecord>,
}

impl IndividualRecord {
    /// What the generation's best is picked by: the lower bound where the run has one
    /// (`parent_fitness` or `best = "lower_bound"`), else the lifetime fitness where it has one
    /// (`parent_fitness = "lifetime"`), else this generation's fitness.
    pub fn pick_score(&self) -> f64 {
        self.lower_bound
            .or(self.lifetime_fitness)
            .unwrap_or(self.fitness)
    }

    /// The mean of component `k` (by its place in the generation's `component_names`) over the
    /// individual's trials; 0 without trials.
    pub fn mean_component(&self, k: usize) -> f64 {
        self.trials.iter().map(|t| t.components[k]).sum::<f64>() / self.trials.len().max(1) as f64
    }
}

/// One trial of one candidate.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrialRecord {
    pub components: Vec<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub failure: Option<String>,
}

/// A finished generation and how long it took. The record is shared with the run's history
/// (it holds every trial of every candidate, too much to copy per watcher or per commit).
#[derive(Clone, Debug, PartialEq)]
pub struct GenerationSummary {
    pub record: std::sync::Arc<GenerationRecord>,
    pub wall_time_s: f64,
}

/// How long a generation took, kept beside the history.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GenerationTiming {
    pub generation: u32,
    pub wall_time_s: f64,
}

impl GenerationRecord {
    /// The JSON line for `history.jsonl`, newline included.
    ///
    /// Byte for byte what `serde_json` makes of the whole record, but with the individuals (the
    /// bulk: every trial of every candidate) spelled in two halves on two cores: every worker
    /// waits while a generation is committed. `individuals` is the record's last field, so the
    /// line is the record without them, then their array.
    pub fn to_line(&self) -> String {
        // Sized up front: a generation's line runs to megabytes, and growing it by doubling
        // copies it several times over while every worker waits for the commit.
        let estimate = 1024
            + self
                .individuals
                .iter()
                .map(|i| {
                    160 + i.genes.len() + i.trials.len() * (24 + 24 * self.component_names.len())
                })
                .sum::<usize>();
        let mut line = Vec::with_capacity(estimate);
        serde_json::to_writer(&mut line, self).expect("history records always serialise");
        line.push(b'\n');
        String::from_utf8(line).expect("serde_json writes UTF-8")
    }
}

impl GenerationRecord {
    /// The candidates that were simulated: one per distinct genotype (a twin takes the trials of
    /// the first candidate with its genes, `Evolution::twins`).
    pub fn simulated(&self) -> usize {
        let genes: std::collections::HashSet<&str> =
            self.individuals.iter().map(|i| i.genes.as_str()).collect();
        genes.len()
    }

    /// Every candidate's fitness under `formula`, from the stored components alone (no
    /// simulation): the same computation the master made when the generation ran.
    pub fn rescore(&self, formula: &FitnessFormula) -> Vec<f64> {
        self.individuals
            .iter()
            .map(|ind| {
                let trials: Vec<TrialOutcome> =
                    ind.trials.iter().map(TrialRecord::outcome).collect();
                individual_fitness(formula, &trials)
            })
            .collect()
    }

    /// The generation's best and its index: the highest [`IndividualRecord::pick_score`]
    /// (what selection ranked, or the lower bound with `best = "lower_bound"`); ties go to the
    /// lower index, as in selection.
    pub fn best_candidate(&self) -> Option<(usize, &IndividualRecord)> {
        self.individuals.iter().enumerate().max_by(|a, b| {
            a.1.pick_score()
                .total_cmp(&b.1.pick_score())
                .then(b.0.cmp(&a.0))
        })
    }
}

impl TrialRecord {
    pub fn of(outcome: &TrialOutcome) -> Self {
        TrialRecord {
            components: outcome.components.as_slice().to_vec(),
            failure: outcome.failure.clone(),
        }
    }

    /// The outcome as the master scored it. A record of an older build lacks the components
    /// added since, which read 0; one with more than this build knows reads as all zeros.
    pub fn outcome(&self) -> TrialOutcome {
        TrialOutcome {
            components: FitnessComponents::from_stored(&self.components).unwrap_or_default(),
            failure: self.failure.clone(),
        }
    }
}

/// Why a history file could not be read back.
#[derive(Debug, thiserror::Error)]
pub enum HistoryError {
    #[error("cannot read {}: {source}", path.display())]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{} line {line}: {source}", path.display())]
    Parse {
        path: PathBuf,
        line: usize,
        source: serde_json::Error,
    },
    #[error("{} line {line} holds generation {generation}", path.display())]
    OutOfOrder {
        path: PathBuf,
        line: usize,
        generation: u32,
    },
    #[error("{} holds {holds} generations but the checkpoint follows from {expected}", path.display())]
    Short {
        path: PathBuf,
        holds: usize,
        expected: usize,
    },
}

/// Reads the generations of a history file in order — all of them, or exactly the first
/// `generations` (a resume: a line after them is not part of the run) — and the bytes they
/// take. A last line without its newline is being written (a running master) or was cut short
/// by a crash: it is not read.
pub fn read_history(
    path: &Path,
    generations: Option<usize>,
) -> Result<(Vec<GenerationRecord>, u64), HistoryError> {
    let read = |source| HistoryError::Read {
        path: path.to_owned(),
        source,
    };
    let mut reader = BufReader::new(fs::File::open(path).map_err(read)?);
    let mut records = Vec::with_capacity(generations.unwrap_or(0));
    let mut bytes = 0u64;
    let mut line = String::new();
    while generations.is_none_or(|n| records.len() < n) {
        line.clear();
        let n = reader.read_line(&mut line).map_err(read)?;
        if n == 0 || !line.ends_with('\n') {
            break;
        }
        let i = records.len();
        let record: GenerationRecord =
            serde_json::from_str(&line).map_err(|source| HistoryError::Parse {
                path: path.to_owned(),
                line: i + 1,
                source,
            })?;
        if record.generation as usize != i {
            return Err(HistoryError::OutOfOrder {
                path: path.to_owned(),
                line: i + 1,
                generation: record.generation,
            });
        }
        bytes += n as u64;
        records.push(record);
    }
    if let Some(expected) = generations
        && records.len() < expected
    {
        return Err(HistoryError::Short {
            path: path.to_owned(),
            holds: records.len(),
            expected,
        });
    }
    Ok((records, bytes))
}

/// Every generation of a run's `history.jsonl`.
pub fn read_history_file(path: &Path) -> Result<Vec<GenerationRecord>, HistoryError> {
    read_history(path, None).map(|(records, _)| records)
}
