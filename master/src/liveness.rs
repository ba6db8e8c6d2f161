//! Who has called lately and how fast evaluations come back: the figures `GetStatus` and the
//! metrics show. Nothing here changes a run's results.

use std::collections::{HashMap, VecDeque};
use std::time::{Duration, Instant};

use crate::error::RunError;

/// The longest worker id the master accepts (a host name and a pid fit many times over).
pub const MAX_WORKER_ID_BYTES: usize = 256;

/// Evaluations per second are counted over this window.
const RATE_WINDOW: Duration = Duration::from_secs(60);

/// The workers that called, and when each last did.
#[derive(Debug)]
pub(crate) struct Workers {
    last_seen: HashMap<String, Instant>,
    /// A worker silent for longer is not connected, and may be forgotten.
    silence: Duration,
    /// Size of `last_seen` after it was last pruned.
    after_pruning: usize,
}

impl Workers {
    pub(crate) fn new(silence: Duration) -> Self {
        Workers {
            last_seen: HashMap::new(),
            silence,
            after_pruning: 0,
        }
    }

    /// Notes that `worker` called now. Ids are bounded, and workers silent for a lease period
    /// are forgotten (amortised: whenever the table has doubled since it was last pruned), so
    /// distinct ids cannot grow the master's memory without bound.
    pub(crate) fn saw(&mut self, worker: &str, now: Instant) -> Result<(), RunError> {
        if worker.len() > MAX_WORKER_ID_BYTES {
            return Err(RunError::WorkerIdTooLong {
                len: worker.len(),
                max: MAX_WORKER_ID_BYTES,
            });
        }
        if let Some(seen) = self.last_seen.get_mut(worker) {
            *seen = now;
            return Ok(());
        }
        self.last_seen.insert(worker.to_owned(), now);
        if self.last_seen.len() >= 2 * self.after_pruning.max(32) {
            let silence = self.silence;
            self.last_seen
                .retain(|_, seen| now.duration_since(*seen) <= silence);
            self.after_pruning = self.last_seen.len();
        }
        Ok(())
    }

    /// Forgets `worker`: it closed its last session, so it has left (a lost worker's leases are
    /// requeued at the same moment) and must not be counted as connected until it calls again.
    pub(crate) fn forget(&mut self, worker: &str) {
        self.last_seen.remove(worker);
    }

    /// Workers that called within the silence period.
    pub(crate) fn connected(&self, now: Instant) -> usize {
        self.last_seen
            .values()
            .filter(|&&seen| now.duration_since(seen) <= self.silence)
            .count()
    }

    /// Workers remembered now (connected or not yet forgotten).
    pub(crate) fn remembered(&self) -> usize {
        self.last_seen.len()
    }
}

/// Accepted evaluations of the last minute.
#[derive(Debug, Default)]
pub(crate) struct Throughput {
    recent: VecDeque<Instant>,
    first: Option<Instant>,
}

impl Throughput {
    pub(crate) fn record(&mut self, now: Instant) {
        self.first.get_or_insert(now);
        self.recent.push_back(now);
        while self
            .recent
            .front()
            .is_some_and(|t| now.duration_since(*t) > RATE_WINDOW)
        {
            self.recent.pop_front();
        }
    }

    /// Evaluations per second over the last minute (or since the first, if sooner).
    pub(crate) fn per_second(&self, now: Instant) -> f64 {
        let window = self.first.map_or(RATE_WINDOW, |first| {
            now.duration_since(first).min(RATE_WINDOW)
        });
        let recent = self
            .recent
            .iter()
            .filter(|t| now.duration_since(**t) <= RATE_WINDOW)
            .count();
        if window.is_zero() {
            0.0
        } else {
            recent as f64 / window.as_secs_f64()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn silent_workers_are_not_connected_and_are_forgotten_as_the_table_grows() {
        let t0 = Instant::now();
        let mut w = Workers::new(Duration::from_secs(10));
        for i in 0..40 {
            w.saw(&format!("w{i}"), t0).unwrap();
        }
        assert_eq!(w.connected(t0 + Duration::from_secs(5)), 40);
        assert_eq!(w.connected(t0 + Duration::from_secs(11)), 0);
        let later = t0 + Duration::from_secs(20);
        for i in 0..40 {
            w.saw(&format!("late{i}"), later).unwrap();
        }
        assert!(w.remembered() < 80, "{}", w.remembered());
        assert!(w.saw(&"x".repeat(MAX_WORKER_ID_BYTES + 1), later).is_err());
    }

    #[test]
    fn throughput_counts_the_last_minute() {
        let t0 = Instant::now();
        let mut t = Throughput::default();
        for s in 0..10 {
            t.record(t0 + Duration::from_secs(s));
        }
        assert!((t.per_second(t0 + Duration::from_secs(10)) - 1.0).abs() < 1e-9);
        assert_eq!(t.per_second(t0 + Duration::from_secs(200)), 0.0);
    }
}
