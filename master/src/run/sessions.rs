//! Worker sessions (`WorkQueue.Session`): a worker counts as connected while it holds one, and
//! what it holds goes back to the queue as soon as its last one ends.

use std::time::Instant;

use super::Run;
use crate::error::RunError;
use crate::job_board::JobId;
use crate::telemetry;

impl Run {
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
        let generation = self.generation();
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
}
