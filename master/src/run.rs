//! One run of an experiment: the evolution, the current generation's job board and the
//! lease → report → commit transaction over them. Plain synchronous Rust with the clock passed
//! in: the gRPC services convert and call. The files are `run_dir`'s, the figures shown to users
//! `views`' and `liveness`'.
//!
//! Split by job: what a run is set up with in `options` and `definition`; opening one in
//! `open`; leases, reports and renewals in `transaction`, worker sessions in `sessions`;
//! finishing a generation and writing its files in `commit` (also `checkpoint_now`); teaching
//! phases in `alternation`. The state is [`Run`]'s, here: a submodule changes the fields of its
//! own job and reads the others through the accessors below.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use kinevo_sim::Experiment;
use kinevo_sim::reteaching::Reteaching;

use crate::evolution::{Candidate, Evolution};
use crate::formula::FitnessFormula;
use crate::history::GenerationRecord;
use crate::job_board::JobBoard;
use crate::liveness::{Throughput, Workers};
use crate::run_dir::RunDirectory;

mod alternation;
mod commit;
mod definition;
mod open;
mod options;
mod sessions;
#[cfg(test)]
mod tests;
mod transaction;

pub use crate::job_messages::{JobSpec, LeaseGrant, ReportOutcome, ReportedTrial};
pub use crate::run_dir::TEACHING_PHASES_FILE;
pub use alternation::{Teacher, TeachingRequest, weights_at};
pub use commit::CheckpointWritten;
pub use definition::ExperimentDefinition;
pub use open::{ResumeReport, check_experiment};
pub use options::{DEFAULT_LEASE, RunOptions};

/// A run in progress. Each field is changed by the submodule whose job it is (named with it);
/// the others read it through an accessor.
#[derive(Debug)]
pub struct Run {
    /// Set when the run opens (`open`).
    experiment: Experiment,
    /// Replaced when a teaching phase's weights come into force (`alternation`).
    definition: ExperimentDefinition,
    formula: FitnessFormula,
    /// Moved on by `commit`.
    evolution: Evolution,
    /// Worked by `transaction` and `sessions`, replaced by `commit` (refilled by `open` on
    /// resume).
    board: JobBoard,
    /// The files; the history and the timings are written by `commit`.
    dir: RunDirectory,
    options: RunOptions,
    /// Appended to by `commit`.
    history: Vec<Arc<GenerationRecord>>,
    timings: Vec<f64>,
    /// When the generation's first job went out (`transaction`); taken by `commit`.
    generation_started: Option<Instant>,
    /// Seen by `transaction` and `sessions`.
    workers: Workers,
    throughput: Throughput,
    /// The last failure to commit a finished generation, shown until a commit succeeds.
    commit_error: Option<String>,
    /// Second results of a job that differed from the first, over this process's life.
    result_mismatches: u64,
    /// Open worker sessions by worker id (a worker that reconnects may briefly hold two).
    sessions: std::collections::HashMap<String, u32>,
    /// The last committed generation's files, while they are being written (or after their
    /// write failed, to be tried again).
    pending: Option<commit::PendingFiles>,
    /// The hash of the experiment with its first kinesthetic weights: the run's identity, which
    /// checkpoints carry. `definition.hash` moves on with every teaching phase.
    base_hash: String,
    /// The kinesthetic weights of the run's first teaching (empty in pure mode).
    initial_kinesthetic: Vec<f64>,
    /// Teaching phases so far, oldest first (`[evolution] alternate`).
    teaching_phases: Vec<Reteaching>,
    /// The phase under way, while workers wait.
    teaching: Option<alternation::TeachingInFlight>,
}

/// The board of `evolution`'s generation: one job per candidate, but a candidate with the genes
/// of an earlier one takes that one's results instead of running ([`Evolution::twins`]).
fn board_for(evolution: &Evolution, options: &RunOptions) -> JobBoard {
    JobBoard::new(
        evolution.generation(),
        evolution.candidates().len(),
        options.lease,
        options.hedging,
    )
    .with_twins(evolution.twins())
}

impl Run {
    pub fn experiment(&self) -> &Experiment {
        &self.experiment
    }

    pub fn definition(&self) -> &ExperimentDefinition {
        &self.definition
    }

    pub fn run_dir(&self) -> &Path {
        &self.dir.root
    }

    pub fn is_finished(&self) -> bool {
        self.evolution.is_finished()
    }

    /// The generation being evaluated.
    pub fn generation(&self) -> u32 {
        self.evolution.generation()
    }

    /// The candidates of the generation being evaluated, parents first.
    pub fn candidates(&self) -> &[Candidate] {
        self.evolution.candidates()
    }

    /// Finished generations.
    pub fn history(&self) -> &[Arc<GenerationRecord>] {
        &self.history
    }

    /// The teaching phases so far, oldest first.
    pub fn teaching_phases(&self) -> &[Reteaching] {
        &self.teaching_phases
    }

    /// Workers the master currently remembers (for tests of its memory bound).
    pub fn remembered_workers(&self) -> usize {
        self.workers.remembered()
    }

    pub(crate) fn evolution(&self) -> &Evolution {
        &self.evolution
    }

    pub(crate) fn formula(&self) -> &FitnessFormula {
        &self.formula
    }

    /// The current generation's jobs.
    pub(crate) fn board(&self) -> &JobBoard {
        &self.board
    }

    pub(crate) fn dir(&self) -> &RunDirectory {
        &self.dir
    }

    pub(crate) fn options(&self) -> &RunOptions {
        &self.options
    }

    /// Each finished generation's wall time in seconds.
    pub(crate) fn timings(&self) -> &[f64] {
        &self.timings
    }

    pub(crate) fn workers(&self) -> &Workers {
        &self.workers
    }

    pub(crate) fn throughput(&self) -> &Throughput {
        &self.throughput
    }

    /// Why the last finished generation could not be stored, until it is.
    pub(crate) fn storage_error(&self) -> Option<&str> {
        self.commit_error.as_deref()
    }

    /// Second results of a job that differed bit for bit from the first.
    pub(crate) fn result_mismatches(&self) -> u64 {
        self.result_mismatches
    }

    /// The run's identity: the experiment's hash with its first kinesthetic weights.
    pub(crate) fn base_hash(&self) -> &str {
        &self.base_hash
    }

    /// The kinesthetic weights of the run's first teaching (empty in pure mode).
    pub(crate) fn initial_kinesthetic(&self) -> &[f64] {
        &self.initial_kinesthetic
    }

    /// The teaching phase under way, if one is.
    pub(crate) fn teaching_in_flight(&self) -> Option<&alternation::TeachingInFlight> {
        self.teaching.as_ref()
    }
}
