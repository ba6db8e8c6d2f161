//! One run of an experiment: the evolution, the current generation's job board and the
//! lease → report → commit transaction over them. Plain synchronous Rust with the clock passed
//! in: the gRPC services convert and call. The files are `run_dir`'s, the figures shown to users
//! `views`' and `liveness`'.
//!
//! Finishing a generation: the next state is computed aside, and the generation's files (its
//! history line, then the checkpoint after it) are written by a thread of their own while the
//! next generation's jobs already go out — every worker would otherwise wait for the disk. The
//! run is never more than one generation ahead of its files: the next commit first waits for
//! them, and the last generation's files are written before the run says it is over. If the
//! disk refuses, the run keeps the results in memory, stops at the next generation's end and
//! tries again on every call, so no work is lost and no file is half-written (a checkpoint is
//! renamed into place only after its history line is stored).

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use kinevo_sim::Experiment;

use crate::checkpoint::{Checkpoint, CheckpointStore, FinishedJob};
use crate::error::RunError;
use crate::evolution::TrialOutcome;
use crate::evolution::{Candidate, Evolution};
use crate::formula::FitnessFormula;
use crate::history::{GenerationRecord, GenerationSummary};
use crate::jobs::{JobBoard, JobId, LeaseKind, Leased, RenewRefused, Reported};
use crate::liveness::{Throughput, Workers};
use crate::run_dir::{HistoryWriter, RunDirectory};
use crate::telemetry;
use crate::work::validate_trials;

mod alternation;
mod open;
#[cfg(test)]
mod tests;
pub use crate::work::{JobSpec, LeaseGrant, ReportOutcome, ReportedTrial};
pub use alternation::{TEACHING_PHASES_FILE, Teacher, TeachingRequest, weights_at};
pub use open::check_experiment;

/// Operational settings of a run: they change nothing of its results.
#[derive(Clone, Debug)]
pub struct RunOptions {
    /// How long a worker may hold a job before it goes back to the queue.
    pub lease: Duration,
    /// Checkpoints kept in `checkpoints/`.
    pub keep_checkpoints: usize,
    /// Whether an idle worker is given a second copy of a straggler's job at the end of a
    /// generation (the first result wins; the second is compared with it bit for bit).
    pub hedging: bool,
    /// Runs the teaching phases of an alternating experiment (`[evolution] alternate`).
    pub teacher: Option<Teacher>,
}

/// How long a worker may hold a job by default (`kinevo master --lease-secs`): a grasp job of 16
/// trials takes about 6 s on one core, so 2 minutes leaves room for a slow or busy machine.
pub const DEFAULT_LEASE: Duration = Duration::from_secs(120);

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions {
            lease: DEFAULT_LEASE,
            keep_checkpoints: 3,
            hedging: true,
            teacher: None,
        }
    }
}

/// The experiment as workers receive it.
#[derive(Clone, Debug, PartialEq)]
pub struct ExperimentDefinition {
    pub hash: String,
    pub toml: String,
    pub kinesthetic_weights: Vec<f64>,
    /// The components the formula uses.
    pub formula_components: Vec<kinevo_sim::Component>,
}

impl ExperimentDefinition {
    /// What workers receive of `experiment` with these kinesthetic weights in force.
    pub fn of(
        experiment: &Experiment,
        kinesthetic_weights: Vec<f64>,
        formula: &FitnessFormula,
    ) -> Self {
        ExperimentDefinition {
            hash: experiment.content_hash(&kinesthetic_weights),
            toml: experiment.to_toml(),
            kinesthetic_weights,
            formula_components: formula.components(),
        }
    }
}

/// What resume found.
#[derive(Clone, Debug)]
pub struct ResumeReport {
    pub checkpoint: PathBuf,
    pub generation: u32,
    /// Jobs of that generation already reported before the stop.
    pub jobs_done: usize,
    /// Newer checkpoint files that were corrupt or truncated, with the reason.
    pub skipped: Vec<String>,
}

/// A run in progress.
#[derive(Debug)]
pub struct Run {
    pub(crate) experiment: Experiment,
    pub(crate) definition: ExperimentDefinition,
    pub(crate) formula: FitnessFormula,
    pub(crate) evolution: Evolution,
    pub(crate) board: JobBoard,
    pub(crate) dir: RunDirectory,
    pub(crate) options: RunOptions,
    pub(crate) history: Vec<std::sync::Arc<GenerationRecord>>,
    pub(crate) timings: Vec<f64>,
    pub(crate) generation_started: Option<Instant>,
    pub(crate) workers: Workers,
    pub(crate) throughput: Throughput,
    /// The last failure to commit a finished generation, shown until a commit succeeds.
    pub(crate) commit_error: Option<String>,
    /// Second results of a job that differed from the first, over this process's life.
    pub(crate) result_mismatches: u64,
    /// Open worker sessions by worker id (a worker that reconnects may briefly hold two).
    pub(crate) sessions: std::collections::HashMap<String, u32>,
    /// The last committed generation's files, while they are being written (or after their
    /// write failed, to be tried again).
    pub(crate) pending: Option<PendingFiles>,
    /// The hash of the experiment with its first kinesthetic weights: the run's identity, which
    /// checkpoints carry. `definition.hash` moves on with every teaching phase.
    pub(crate) base_hash: String,
    /// The kinesthetic weights of the run's first teaching (empty in pure mode).
    pub(crate) initial_kinesthetic: Vec<f64>,
    /// Teaching phases so far, oldest first (`[evolution] alternate`).
    pub(crate) teaching_phases: Vec<kinevo_sim::reteaching::Reteaching>,
    /// The phase under way, while workers wait.
    pub(crate) teaching: Option<alternation::TeachingInFlight>,
}

/// A committed generation's files: its history line and the checkpoint after it.
#[derive(Debug)]
pub(crate) struct GenerationFiles {
    generation: u32,
    wall_time_s: f64,
    line: String,
    checkpoint: Checkpoint,
}

impl GenerationFiles {
    /// Stores the line, then the checkpoint: the checkpoint is encoded and written under a
    /// temporary name while the line is stored, and renamed into place only once it is, so a
    /// checkpoint never runs ahead of the history.
    fn store(
        &self,
        history: &HistoryWriter,
        checkpoints: &CheckpointStore,
    ) -> Result<(), RunError> {
        std::thread::scope(|scope| {
            let staged = scope.spawn(|| {
                let bytes = self.checkpoint.encode();
                checkpoints.stage(self.checkpoint.history_len, &bytes)
            });
            let stored = history.write(&self.line);
            let staged = staged.join().expect("staging a checkpoint does not panic");
            stored.and_then(|()| {
                staged
                    .and_then(|staged| staged.publish())
                    .map(drop)
                    .map_err(RunError::from)
            })
        })
    }
}

/// Files being written beside the run ([`GenerationFiles`]).
#[derive(Debug)]
pub(crate) struct PendingFiles {
    files: std::sync::Arc<GenerationFiles>,
    /// `None` once a write failed: the next try is made on the run's thread.
    writer: Option<std::thread::JoinHandle<Result<(), RunError>>>,
}

impl Drop for Run {
    fn drop(&mut self) {
        // A run dropped mid-write lets the write finish: a run opened next on this directory
        // must not find it half-done.
        if let Some(PendingFiles {
            writer: Some(writer),
            ..
        }) = self.pending.take()
        {
            let _ = writer.join();
        }
    }
}

/// A report that passed its checks, ready to be recorded.
enum Checked {
    /// For a generation already finished: nothing to record.
    Stale,
    Open(Vec<TrialOutcome>),
}

/// A checkpoint written on request.
#[derive(Clone, Debug, PartialEq)]
pub struct CheckpointWritten {
    pub path: PathBuf,
    /// Jobs of the current generation it holds (reported before it was written)...
    pub jobs_done: usize,
    /// ...of this many.
    pub jobs: usize,
}

impl Run {
    /// The current state, with the jobs of this generation reported so far.
    pub(crate) fn checkpoint(&self) -> Checkpoint {
        let finished_jobs = self
            .board
            .finished()
            .into_iter()
            .map(|(candidate, outcomes)| FinishedJob::of(candidate, outcomes))
            .collect();
        Checkpoint {
            experiment_hash: self.base_hash.clone(),
            history_len: self.evolution.generation(),
            evolution: self.evolution.state(),
            finished_jobs,
            teaching_phases: self.teaching_phases.clone(),
        }
    }

    /// Writes a checkpoint of the state now, keeping the jobs of the current generation that are
    /// already reported (for a shutdown: jobs in flight are simply handed out again on resume).
    /// Returns the file and how many of the generation's jobs it holds.
    pub fn checkpoint_now(&mut self) -> Result<CheckpointWritten, RunError> {
        let _ = self.flush();
        if self.board.is_complete() && !self.is_finished() {
            // A generation that could not be stored before: this is its last chance.
            self.commit(Instant::now());
            let _ = self.flush();
        }
        if let Some(e) = &self.commit_error {
            return Err(RunError::Damaged {
                dir: self.dir.root.clone(),
                message: e.clone(),
            });
        }
        let checkpoint = self.checkpoint();
        let path = self.dir.checkpoints.write(&checkpoint)?;
        Ok(CheckpointWritten {
            path,
            jobs_done: checkpoint.finished_jobs.len(),
            jobs: self.board.len(),
        })
    }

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
    pub fn history(&self) -> &[std::sync::Arc<GenerationRecord>] {
        &self.history
    }

    fn check_hash(&self, hash: &str) -> Result<(), RunError> {
        if hash != self.definition.hash {
            return Err(RunError::StaleExperiment {
                worker: if hash.is_empty() {
                    "(none)".into()
                } else {
                    hash.to_owned()
                },
                master: self.definition.hash.clone(),
            });
        }
        Ok(())
    }

    /// Workers the master currently remembers (for tests of its memory bound).
    pub fn remembered_workers(&self) -> usize {
        self.workers.remembered()
    }

    /// Hands out up to `max_jobs` jobs (at least one, and no more than a fair share: the
    /// generation's jobs divided among the workers connected now, rounded up), or says to wait
    /// or stop. Also returns the generation record when this call stored a generation whose
    /// commit had failed before.
    pub fn lease(
        &mut self,
        worker: &str,
        experiment_hash: &str,
        max_jobs: usize,
        now: Instant,
    ) -> Result<(LeaseGrant, Option<GenerationSummary>), RunError> {
        // A teaching phase that has just finished changes the hash: put it in force first, so a
        // worker holding the old weights is refused rather than given a job.
        self.teaching_under_way();
        self.check_hash(experiment_hash)?;
        self.workers.saw(worker, now)?;
        let finished = if self.board.is_complete() && !self.is_finished() {
            // A generation whose commit failed earlier: try again before anything else.
            self.commit(now)
        } else {
            None
        };
        let fair_share = self
            .evolution
            .candidates()
            .len()
            .div_ceil(self.workers.connected(now).max(1))
            .max(1);
        Ok((
            self.grant(worker, max_jobs.clamp(1, fair_share), now),
            finished,
        ))
    }

    fn grant(&mut self, worker: &str, max_jobs: usize, now: Instant) -> LeaseGrant {
        if self.is_finished() {
            return LeaseGrant::Stop(format!(
                "run finished: {} generations",
                self.evolution.generations()
            ));
        }
        if self.teaching.is_some() {
            return LeaseGrant::Wait(Duration::from_millis(250));
        }
        let mut jobs = Vec::new();
        while jobs.len() < max_jobs {
            match self.board.lease(worker, now) {
                Leased::Job {
                    candidate,
                    lease,
                    kind,
                } => {
                    self.generation_started.get_or_insert(now);
                    let generation = self.evolution.generation();
                    let job_id = JobId::new(generation, candidate);
                    match kind {
                        LeaseKind::First => {}
                        LeaseKind::Again => {
                            tracing::info!("job {job_id} handed out again, to {worker}")
                        }
                        LeaseKind::Hedge => tracing::info!(
                            "job {job_id} hedged: a straggler holds it, a second copy goes to {worker}"
                        ),
                    }
                    jobs.push(JobSpec {
                        job_id,
                        generation,
                        candidate,
                        genes: self.evolution.candidates()[candidate as usize]
                            .genotype
                            .0
                            .clone(),
                        trials: self.evolution.trials(),
                        lease,
                    });
                }
                _ if !jobs.is_empty() => break,
                Leased::Wait(d) => return LeaseGrant::Wait(d),
                // Complete but not committed: the disk refused; come back later.
                Leased::Drained => return LeaseGrant::Wait(Duration::from_secs(1)),
            }
        }
        LeaseGrant::Jobs(jobs)
    }

    /// Records a job's results. Returns the generation record when this report finished (and
    /// committed) a generation.
    pub fn report(
        &mut self,
        worker: &str,
        experiment_hash: &str,
        job: JobId,
        trials: Vec<ReportedTrial>,
        now: Instant,
    ) -> Result<(ReportOutcome, Option<GenerationSummary>), RunError> {
        self.check_hash(experiment_hash)?;
        self.workers.saw(worker, now)?;
        Ok(match self.check_report(job, trials)? {
            Checked::Stale => (ReportOutcome::Stale, None),
            Checked::Open(outcomes) => self.record(worker, job, outcomes, now),
        })
    }

    /// Records several jobs' results, each as [`Run::report`] would; when one of them is
    /// refused, none is recorded.
    pub fn report_batch(
        &mut self,
        worker: &str,
        experiment_hash: &str,
        reports: Vec<(JobId, Vec<ReportedTrial>)>,
        now: Instant,
    ) -> Result<(Vec<ReportOutcome>, Option<GenerationSummary>), RunError> {
        self.check_hash(experiment_hash)?;
        self.workers.saw(worker, now)?;
        let checked = reports
            .into_iter()
            .map(|(job, trials)| Ok((job, self.check_report(job, trials)?)))
            .collect::<Result<Vec<_>, RunError>>()?;
        let mut finished = None;
        let outcomes = checked
            .into_iter()
            .map(|(job, checked)| match checked {
                // A job of a generation this batch has just finished is stale now too.
                Checked::Open(outcomes) if job.generation() == self.evolution.generation() => {
                    let (outcome, done) = self.record(worker, job, outcomes, now);
                    finished = finished.take().or(done);
                    outcome
                }
                _ => {
                    telemetry::report("stale");
                    ReportOutcome::Stale
                }
            })
            .collect();
        Ok((outcomes, finished))
    }

    /// The checks a report passes before it counts; changes nothing.
    fn check_report(&self, job: JobId, trials: Vec<ReportedTrial>) -> Result<Checked, RunError> {
        let current = self.evolution.generation();
        if job.generation() < current {
            telemetry::report("stale");
            return Ok(Checked::Stale);
        }
        if job.generation() > current
            || job.candidate() as usize >= self.board.len()
            || self.is_finished()
        {
            telemetry::report("refused");
            return Err(RunError::UnknownJob(job));
        }
        if !self.board.was_leased(job.candidate()) {
            telemetry::report("refused");
            return Err(RunError::NeverLeased { job });
        }
        validate_trials(job, self.evolution.trials_per_individual(), trials)
            .inspect_err(|_| telemetry::report("refused"))
            .map(Checked::Open)
    }

    /// Records a checked report of the current generation, committing it when it was the last.
    fn record(
        &mut self,
        worker: &str,
        job: JobId,
        outcomes: Vec<TrialOutcome>,
        now: Instant,
    ) -> (ReportOutcome, Option<GenerationSummary>) {
        let trials = outcomes.len();
        let held = self.board.lease_age(job.candidate(), worker, now);
        match self.board.report(job.candidate(), worker, outcomes, now) {
            Reported::Duplicate { mismatch } => {
                telemetry::report("duplicate");
                if let Some(first) = mismatch {
                    // The first result stays; which of the two is right cannot be told here.
                    self.result_mismatches += 1;
                    telemetry::result_mismatch();
                    tracing::warn!(
                        "job {job}: the result of worker {worker} differs bit for bit from the one {first} reported first; \
                         the first is kept. Results are deterministic: one of the two nodes is broken or runs another build"
                    );
                }
                (ReportOutcome::Duplicate, None)
            }
            Reported::Accepted => {
                telemetry::report("accepted");
                telemetry::evaluation(trials, held);
                self.throughput.record(now);
                let finished = if self.board.is_complete() {
                    self.commit(now)
                } else {
                    None
                };
                (ReportOutcome::Accepted, finished)
            }
        }
    }

    /// A worker opened a session (`WorkQueue.Session`).
    pub fn session_opened(&mut self, worker: &str, now: Instant) -> Result<(), RunError> {
        self.workers.saw(worker, now)?;
        *self.sessions.entry(worker.to_owned()).or_default() += 1;
        Ok(())
    }

    /// A worker's session ended. When it was the worker's last, everything the worker holds
    /// goes back to the queue now (or to the hedged copy another worker runs), rather than when
    /// its leases run out. `goodbye`: it said it was leaving; otherwise it is lost (crashed,
    /// killed, its node gone). Returns the jobs put back in the queue.
    pub fn session_closed(&mut self, worker: &str, goodbye: bool) -> Vec<JobId> {
        match self.sessions.get_mut(worker) {
            Some(n) if *n > 1 => {
                *n -= 1;
                return Vec::new();
            }
            Some(_) => {
                self.sessions.remove(worker);
                self.workers.forget(worker);
            }
            None => return Vec::new(),
        }
        if self.is_finished() {
            return Vec::new();
        }
        let released = self.board.release(worker);
        let generation = self.evolution.generation();
        let requeued: Vec<JobId> = released
            .requeued
            .iter()
            .map(|&c| JobId::new(generation, c))
            .collect();
        let ids = |c: &[JobId]| {
            c.iter()
                .map(|j| j.0.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        };
        if !goodbye {
            telemetry::worker_lost();
            tracing::warn!(
                "worker {worker} lost (its session ended without a goodbye): {} job(s) back in the queue [{}], {} left to their hedged copies",
                requeued.len(),
                ids(&requeued),
                released.handed_to_hedge.len()
            );
        } else if !requeued.is_empty() {
            tracing::info!(
                "worker {worker} left holding {} job(s); back in the queue: [{}]",
                requeued.len(),
                ids(&requeued)
            );
        }
        requeued
    }

    /// Extends a lease.
    pub fn renew(
        &mut self,
        worker: &str,
        experiment_hash: &str,
        job: JobId,
        now: Instant,
    ) -> Result<Duration, RunError> {
        self.check_hash(experiment_hash)?;
        self.workers.saw(worker, now)?;
        if job.generation() != self.evolution.generation()
            || job.candidate() as usize >= self.board.len()
        {
            return Err(RunError::UnknownJob(job));
        }
        self.board
            .renew(job.candidate(), worker, now)
            .map_err(|refused| match refused {
                RenewRefused::Done => RunError::AlreadyReported { job },
                RenewRefused::NeverLeased => RunError::NeverLeased { job },
                RenewRefused::HeldByOther(holder) => RunError::LeaseLost { job, holder },
            })
    }

    /// Waits for the last committed generation's files; a write that failed is tried again
    /// here. Until they are stored, no further generation is committed. The error is also kept
    /// for the status and logged.
    pub fn flush(&mut self) -> Result<(), RunError> {
        let Some(pending) = self.pending.take() else {
            return Ok(());
        };
        let written = match pending.writer {
            Some(writer) => writer.join().unwrap_or_else(|_| {
                Err(RunError::Damaged {
                    dir: self.dir.root.clone(),
                    message: "the thread writing a generation's files panicked".into(),
                })
            }),
            None => Err(RunError::Damaged {
                dir: self.dir.root.clone(),
                message: "not written yet".into(),
            }),
        };
        let written = written.or_else(|_| {
            pending
                .files
                .store(&self.dir.history_writer(), &self.dir.checkpoints)
        });
        match written {
            Ok(()) => {
                self.files_stored(&pending.files);
                Ok(())
            }
            Err(e) => {
                self.storage_failed(pending.files.generation, &e);
                self.pending = Some(PendingFiles {
                    files: pending.files,
                    writer: None,
                });
                Err(e)
            }
        }
    }

    /// A generation's files are on disk: its line counts as the history's now.
    fn files_stored(&mut self, files: &GenerationFiles) {
        self.commit_error = None;
        self.dir.history_committed(&files.line);
        // Timings are informative only: losing one costs no result.
        if let Err(e) = self.dir.append_timing(files.generation, files.wall_time_s) {
            tracing::warn!(error = %e, "cannot append to timing.jsonl");
        }
    }

    fn storage_failed(&mut self, generation: u32, e: &RunError) {
        let message =
            format!("cannot save generation {generation}: {e:#}; the run waits and retries");
        if self.commit_error.as_ref() != Some(&message) {
            tracing::error!("{message}");
        }
        telemetry::commit_failed();
        self.commit_error = Some(message);
    }

    /// Commits the complete board: the next generation, with this one's files written beside
    /// the run (see the module's docs). While the previous generation's files cannot be stored
    /// the run stays where it is and the error is kept for status and logs.
    fn commit(&mut self, now: Instant) -> Option<GenerationSummary> {
        if !self.board.is_complete() || self.flush().is_err() {
            return None;
        }
        let outcomes = self.board.outcomes()?;
        let mut next = self.evolution.clone();
        // Every worker waits for this: the history line is spelled while the offspring are
        // drawn.
        let teaching = self.teaching_record(self.evolution.generation());
        let (record, line) = next.advance_then(&self.formula, &outcomes, |r| {
            r.teaching = teaching;
            r.to_line()
        });
        let wall_time_s = self
            .generation_started
            .map_or(0.0, |t| now.duration_since(t).as_secs_f64());
        let files = std::sync::Arc::new(GenerationFiles {
            generation: record.generation,
            wall_time_s,
            line,
            checkpoint: Checkpoint {
                experiment_hash: self.base_hash.clone(),
                history_len: next.generation(),
                evolution: next.state(),
                finished_jobs: Vec::new(),
                teaching_phases: self.teaching_phases.clone(),
            },
        });
        if next.is_finished() {
            // The last generation is stored before the run says it is over.
            if let Err(e) = files.store(&self.dir.history_writer(), &self.dir.checkpoints) {
                self.storage_failed(files.generation, &e);
                return None;
            }
            self.files_stored(&files);
        } else {
            let (history, checkpoints, f) = (
                self.dir.history_writer(),
                self.dir.checkpoints.clone(),
                files.clone(),
            );
            let writer = std::thread::Builder::new()
                .name("kinevo-files".into())
                .spawn(move || f.store(&history, &checkpoints))
                .ok();
            // Without a thread (none could be spawned) the files are written by `flush` below
            // instead.
            self.pending = Some(PendingFiles { files, writer });
            if self.pending.as_ref().is_some_and(|p| p.writer.is_none()) && self.flush().is_err() {
                return None;
            }
        }
        self.generation_started = None;
        self.timings.push(wall_time_s);
        self.evolution = next;
        self.board = JobBoard::new(
            self.evolution.generation(),
            self.evolution.candidates().len(),
            self.options.lease,
            self.options.hedging,
        );
        let record = std::sync::Arc::new(record);
        self.history.push(record.clone());
        self.start_teaching_if_due();
        Some(GenerationSummary {
            record,
            wall_time_s,
        })
    }
}
