//! The lease → report transaction of a generation's jobs, and lease renewals: every call checks
//! the worker's experiment and notes the worker as seen; the report that completes the board
//! commits the generation (`commit`).

use std::time::{Duration, Instant};

use super::{JobSpec, LeaseGrant, ReportOutcome, ReportedTrial, Run};
use crate::error::RunError;
use crate::evolution::TrialOutcome;
use crate::history::GenerationSummary;
use crate::job_board::{JobId, LeaseKind, Leased, RenewRefused, Reported};
use crate::job_messages::validate_trials;
use crate::telemetry;

/// A report that passed its checks, ready to be recorded.
enum Checked {
    /// For a generation already finished: nothing to record.
    Stale,
    Open(Vec<TrialOutcome>),
}

impl Run {
    fn check_hash(&self, hash: &str) -> Result<(), RunError> {
        let master = &self.definition().hash;
        if hash != master {
            return Err(RunError::StaleExperiment {
                worker: if hash.is_empty() {
                    "(none)".into()
                } else {
                    hash.to_owned()
                },
                master: master.clone(),
            });
        }
        Ok(())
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
            .board
            .runnable()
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
                self.evolution().generations()
            ));
        }
        if self.teaching_in_flight().is_some() {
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
                    let evolution = self.evolution();
                    let generation = evolution.generation();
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
                        genes: evolution.candidates()[candidate as usize]
                            .genotype
                            .0
                            .clone(),
                        trials: evolution.trials(),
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
                Checked::Open(outcomes) if job.generation() == self.generation() => {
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
        let current = self.generation();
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
        validate_trials(job, self.evolution().trials_per_individual(), trials)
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
            Reported::Accepted { twins } => {
                telemetry::report("accepted");
                telemetry::evaluation(trials, held);
                telemetry::evaluations_shared(twins);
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
        if job.generation() != self.generation() || job.candidate() as usize >= self.board.len() {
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
}
