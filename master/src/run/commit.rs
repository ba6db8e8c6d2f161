//! Finishing a generation: the next state is computed aside, and the generation's files (its
//! history line, then the checkpoint after it) are written by a thread of their own while the
//! next generation's jobs already go out — every worker would otherwise wait for the disk. The
//! run is never more than one generation ahead of its files: the next commit first waits for
//! them, and the last generation's files are written before the run says it is over. If the
//! disk refuses, the run keeps the results in memory, stops at the next generation's end and
//! tries again on every call, so no work is lost and no file is half-written (a checkpoint is
//! renamed into place only after its history line is stored).
//!
//! Also the checkpoint of the state now, written on request ([`Run::checkpoint_now`]).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use super::Run;
use crate::checkpoint::{Checkpoint, CheckpointStore, FinishedJob};
use crate::error::RunError;
use crate::history::GenerationSummary;
use crate::run_dir::{HistoryWriter, TIMING_FILE};
use crate::telemetry;

/// A committed generation's files: its history line and the checkpoint after it.
#[derive(Debug)]
struct GenerationFiles {
    generation: u32,
    wall_time_s: f64,
    line: String,
    checkpoint: Checkpoint,
}

impl GenerationFiles {
    /// Stores the line, then the checkpoint: the checkpoint is encoded and written under a
    /// temporary name while the line is stored, and renamed into place only once it is, so a
    /// checkpoint never runs ahead of the history. `run_dir` names the run in an error.
    fn store(
        &self,
        run_dir: &Path,
        history: &HistoryWriter,
        checkpoints: &CheckpointStore,
    ) -> Result<(), RunError> {
        std::thread::scope(|scope| {
            let staged = scope.spawn(|| {
                let bytes = self.checkpoint.encode();
                checkpoints.stage(self.checkpoint.history_len, &bytes)
            });
            let stored = history.write(&self.line);
            // This may run under the run's lock (the last generation, a retry): a panic while
            // staging is a storage failure like any other, kept for the status and retried,
            // rather than a panic here.
            let staged = staged.join().map_err(|_| RunError::Damaged {
                dir: run_dir.to_owned(),
                message: format!(
                    "the thread staging the checkpoint after generation {} panicked",
                    self.generation
                ),
            })?;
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
pub(super) struct PendingFiles {
    files: Arc<GenerationFiles>,
    /// `None` once a write failed: the next try is made on the run's thread.
    writer: Option<std::thread::JoinHandle<Result<(), RunError>>>,
}

impl Drop for Run {
    fn drop(&mut self) {
        // A run dropped mid-write lets the write finish: a run opened next on this directory
        // must not find it half-done. Its result is not looked at: this run is going away, and
        // the next one resumes from the newest checkpoint its history covers.
        if let Some(PendingFiles {
            writer: Some(writer),
            ..
        }) = self.pending.take()
        {
            let _ = writer.join();
        }
    }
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
            experiment_hash: self.base_hash().to_owned(),
            history_len: self.evolution.generation(),
            evolution: self.evolution.state(),
            finished_jobs,
            teaching_phases: self.teaching_phases().to_vec(),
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
            pending.files.store(
                &self.dir.root,
                &self.dir.history_writer(),
                &self.dir.checkpoints,
            )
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
            tracing::warn!(error = %e, "cannot append to {TIMING_FILE}");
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
    pub(super) fn commit(&mut self, now: Instant) -> Option<GenerationSummary> {
        if !self.board.is_complete() || self.flush().is_err() {
            return None;
        }
        let outcomes = self.board.outcomes()?;
        let mut next = self.evolution.clone();
        // Every worker waits for this: the history line is spelled while the offspring are
        // drawn.
        let teaching = self.teaching_record(self.evolution.generation());
        let (record, line) = next.advance_then(self.formula(), &outcomes, |r| {
            r.teaching = teaching;
            r.to_line()
        });
        let wall_time_s = self
            .generation_started
            .map_or(0.0, |t| now.duration_since(t).as_secs_f64());
        let files = Arc::new(GenerationFiles {
            generation: record.generation,
            wall_time_s,
            line,
            checkpoint: Checkpoint {
                experiment_hash: self.base_hash().to_owned(),
                history_len: next.generation(),
                evolution: next.state(),
                finished_jobs: Vec::new(),
                teaching_phases: self.teaching_phases().to_vec(),
            },
        });
        if next.is_finished() {
            // The last generation is stored before the run says it is over.
            if let Err(e) = files.store(
                &self.dir.root,
                &self.dir.history_writer(),
                &self.dir.checkpoints,
            ) {
                self.storage_failed(files.generation, &e);
                return None;
            }
            self.files_stored(&files);
        } else {
            let (root, history, checkpoints, f) = (
                self.dir.root.clone(),
                self.dir.history_writer(),
                self.dir.checkpoints.clone(),
                files.clone(),
            );
            let writer = std::thread::Builder::new()
                .name("kinevo-files".into())
                .spawn(move || f.store(&root, &history, &checkpoints))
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
        self.board = super::board_for(&self.evolution, self.options());
        let record = Arc::new(record);
        self.history.push(record.clone());
        self.start_teaching_if_due();
        Some(GenerationSummary {
            record,
            wall_time_s,
        })
    }
}
