//! The job board of one generation: which candidates wait, which are leased to whom until when,
//! and which are done. A job is one candidate on all of the generation's trials.
//!
//! Leases expire: an expired job goes back to the queue. A report is accepted while its job is
//! still open, whoever holds the lease (results are deterministic, so any copy is the same), and
//! is ignored once the job is done: reports are idempotent by job id.

use std::cmp::Reverse;
use std::collections::{BinaryHeap, VecDeque};
use std::time::{Duration, Instant};

use crate::evolution::TrialOutcome;
use crate::telemetry;

/// Identifies a job within a run: generation in the high 32 bits, candidate in the low ones, so
/// the same job keeps its id across lease expiries and master restarts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct JobId(pub u64);

impl JobId {
    pub fn new(generation: u32, candidate: u32) -> Self {
        JobId((u64::from(generation) << 32) | u64::from(candidate))
    }

    pub fn generation(self) -> u32 {
        (self.0 >> 32) as u32
    }

    pub fn candidate(self) -> u32 {
        self.0 as u32
    }
}

impl std::fmt::Display for JobId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} (generation {}, candidate {})",
            self.0,
            self.generation(),
            self.candidate()
        )
    }
}

#[derive(Clone, Debug)]
enum Slot {
    Waiting,
    /// `since`: when the job was first leased to this worker (renewals keep it).
    Leased {
        worker: String,
        lease: u64,
        since: Instant,
    },
    Done(Vec<TrialOutcome>),
}

/// What a lease request gets.
#[derive(Clone, Debug, PartialEq)]
pub enum Leased {
    /// Run this candidate; the lease lasts `lease` unless renewed.
    Job { candidate: u32, lease: Duration },
    /// Every open job is leased: ask again after this long.
    Wait(Duration),
    /// Every job of the generation is done.
    Drained,
}

/// What happened to a report.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reported {
    Accepted,
    /// The job was already done; nothing changed.
    Duplicate,
}

/// Why a renewal failed.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum RenewRefused {
    /// Another worker holds the job now.
    HeldByOther(String),
    /// The job is already reported.
    Done,
    /// Nobody was ever given this job.
    NeverLeased,
}

/// A generation's jobs by state.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct JobCounts {
    pub done: usize,
    pub leased: usize,
    pub waiting: usize,
}

/// One generation's jobs.
#[derive(Debug)]
pub struct JobBoard {
    generation: u32,
    lease_duration: Duration,
    slots: Vec<Slot>,
    /// Whether each job was ever leased: a second lease of the same job is a requeue.
    leased_before: Vec<bool>,
    queue: VecDeque<u32>,
    /// Lease deadlines, earliest first; entries whose lease number no longer matches are stale.
    deadlines: BinaryHeap<Reverse<(Instant, u64, u32)>>,
    next_lease: u64,
    done: usize,
    expired: u64,
}

impl JobBoard {
    /// `jobs` candidates, all waiting.
    pub fn new(generation: u32, jobs: usize, lease_duration: Duration) -> Self {
        JobBoard {
            generation,
            lease_duration,
            slots: vec![Slot::Waiting; jobs],
            leased_before: vec![false; jobs],
            queue: (0..jobs as u32).collect(),
            deadlines: BinaryHeap::new(),
            next_lease: 0,
            done: 0,
            expired: 0,
        }
    }

    pub fn generation(&self) -> u32 {
        self.generation
    }

    pub fn len(&self) -> usize {
        self.slots.len()
    }

    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }

    pub fn is_complete(&self) -> bool {
        self.done == self.slots.len()
    }

    /// How many jobs are done, leased and waiting as of `now`: a lease that ran out counts as
    /// waiting (it is handed out again on the next lease call).
    pub fn counts_at(&self, now: Instant) -> JobCounts {
        let expired = self
            .deadlines
            .iter()
            .filter(|Reverse((deadline, lease, candidate))| {
                *deadline <= now
                    && matches!(&self.slots[*candidate as usize], Slot::Leased { lease: l, .. } if l == lease)
            })
            .count();
        let leased = self
            .slots
            .iter()
            .filter(|s| matches!(s, Slot::Leased { .. }))
            .count()
            - expired;
        JobCounts {
            done: self.done,
            leased,
            waiting: self.slots.len() - self.done - leased,
        }
    }

    /// Leases that ran out so far in this generation.
    pub fn expired_leases(&self) -> u64 {
        self.expired
    }

    /// Puts every job whose lease ran out by `now` back in the queue.
    pub fn reclaim_expired(&mut self, now: Instant) {
        let before = self.expired;
        while let Some(&Reverse((deadline, lease, candidate))) = self.deadlines.peek() {
            if deadline > now {
                break;
            }
            self.deadlines.pop();
            let slot = &mut self.slots[candidate as usize];
            if matches!(slot, Slot::Leased { lease: l, .. } if *l == lease) {
                *slot = Slot::Waiting;
                self.queue.push_back(candidate);
                self.expired += 1;
            }
        }
        if self.expired > before {
            telemetry::leases_expired(self.expired - before);
        }
    }

    /// Hands the next waiting job to `worker`.
    pub fn lease(&mut self, worker: &str, now: Instant) -> Leased {
        self.reclaim_expired(now);
        while let Some(candidate) = self.queue.pop_front() {
            // A queued job may have been reported (or re-leased by renewal) meanwhile.
            if matches!(self.slots[candidate as usize], Slot::Waiting) {
                let lease = self.next_lease;
                self.next_lease += 1;
                let deadline = now + self.lease_duration;
                self.slots[candidate as usize] = Slot::Leased {
                    worker: worker.to_owned(),
                    lease,
                    since: now,
                };
                telemetry::job_leased(std::mem::replace(
                    &mut self.leased_before[candidate as usize],
                    true,
                ));
                self.deadlines.push(Reverse((deadline, lease, candidate)));
                return Leased::Job {
                    candidate,
                    lease: self.lease_duration,
                };
            }
        }
        if self.is_complete() {
            return Leased::Drained;
        }
        // Come back about when the earliest lease could expire, but not so rarely that a freed
        // job waits long for a worker.
        let earliest = self
            .deadlines
            .peek()
            .map(|Reverse((d, _, _))| d.saturating_duration_since(now))
            .unwrap_or(self.lease_duration);
        Leased::Wait(earliest.clamp(Duration::from_millis(10), Duration::from_millis(500)))
    }

    /// How long the job has been leased to its current holder, if it is leased.
    pub fn lease_age(&self, candidate: u32, now: Instant) -> Option<Duration> {
        match &self.slots[candidate as usize] {
            Slot::Leased { since, .. } => Some(now.saturating_duration_since(*since)),
            _ => None,
        }
    }

    /// Whether the job was ever handed to a worker: only then can a report be for its genes.
    pub fn was_leased(&self, candidate: u32) -> bool {
        self.leased_before[candidate as usize]
    }

    /// Records a job's results if it is still open.
    pub fn report(&mut self, candidate: u32, outcomes: Vec<TrialOutcome>) -> Reported {
        let slot = &mut self.slots[candidate as usize];
        if matches!(slot, Slot::Done(_)) {
            return Reported::Duplicate;
        }
        *slot = Slot::Done(outcomes);
        self.done += 1;
        Reported::Accepted
    }

    /// Extends `worker`'s lease on `candidate`; a lease that expired but was not yet handed to
    /// anyone else is taken back.
    pub fn renew(
        &mut self,
        candidate: u32,
        worker: &str,
        now: Instant,
    ) -> Result<Duration, RenewRefused> {
        self.reclaim_expired(now);
        let slot = &mut self.slots[candidate as usize];
        match slot {
            Slot::Done(_) => return Err(RenewRefused::Done),
            _ if !self.leased_before[candidate as usize] => return Err(RenewRefused::NeverLeased),
            Slot::Leased { worker: holder, .. } if holder != worker => {
                return Err(RenewRefused::HeldByOther(holder.clone()));
            }
            _ => {}
        }
        let since = match slot {
            Slot::Leased { since, .. } => *since,
            _ => now,
        };
        let lease = self.next_lease;
        self.next_lease += 1;
        let deadline = now + self.lease_duration;
        *slot = Slot::Leased {
            worker: worker.to_owned(),
            lease,
            since,
        };
        self.deadlines.push(Reverse((deadline, lease, candidate)));
        Ok(self.lease_duration)
    }

    /// The jobs reported so far, in candidate order.
    pub fn finished(&self) -> Vec<(u32, &[TrialOutcome])> {
        self.slots
            .iter()
            .enumerate()
            .filter_map(|(c, s)| match s {
                Slot::Done(o) => Some((c as u32, o.as_slice())),
                _ => None,
            })
            .collect()
    }

    /// Puts back a job reported before a restart (from a checkpoint).
    pub fn restore(&mut self, candidate: u32, outcomes: Vec<TrialOutcome>) {
        let c = candidate as usize;
        if !matches!(self.slots[c], Slot::Done(_)) {
            self.done += 1;
        }
        self.slots[c] = Slot::Done(outcomes);
        self.leased_before[c] = true;
    }

    /// The results of every job, in candidate order, once the board is complete.
    pub fn outcomes(&self) -> Option<Vec<Vec<TrialOutcome>>> {
        if !self.is_complete() {
            return None;
        }
        Some(
            self.slots
                .iter()
                .map(|s| match s {
                    Slot::Done(o) => o.clone(),
                    _ => unreachable!("a complete board has only done slots"),
                })
                .collect(),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use kinevo_sim::FitnessComponents;

    fn outcome() -> Vec<TrialOutcome> {
        vec![TrialOutcome {
            components: FitnessComponents::default(),
            failure: None,
        }]
    }

    const LEASE: Duration = Duration::from_secs(10);

    #[test]
    fn job_ids_round_trip() {
        let id = JobId::new(7, 39);
        assert_eq!((id.generation(), id.candidate()), (7, 39));
    }

    #[test]
    fn leases_every_job_once_then_waits_then_drains() {
        let t0 = Instant::now();
        let mut b = JobBoard::new(0, 2, LEASE);
        assert!(matches!(b.lease("a", t0), Leased::Job { candidate: 0, .. }));
        assert!(matches!(b.lease("a", t0), Leased::Job { candidate: 1, .. }));
        assert!(matches!(b.lease("b", t0), Leased::Wait(_)));
        assert_eq!(b.report(0, outcome()), Reported::Accepted);
        assert_eq!(b.report(1, outcome()), Reported::Accepted);
        assert_eq!(b.lease("b", t0), Leased::Drained);
        assert!(b.outcomes().is_some());
    }

    #[test]
    fn an_expired_lease_is_requeued_and_a_late_report_changes_nothing() {
        let t0 = Instant::now();
        let mut b = JobBoard::new(0, 1, LEASE);
        assert!(matches!(
            b.lease("slow", t0),
            Leased::Job { candidate: 0, .. }
        ));
        assert!(matches!(b.lease("fast", t0 + LEASE / 2), Leased::Wait(_)));
        assert!(matches!(
            b.lease("fast", t0 + LEASE),
            Leased::Job { candidate: 0, .. }
        ));
        assert_eq!(b.expired_leases(), 1);
        assert_eq!(b.report(0, outcome()), Reported::Accepted);
        assert_eq!(b.report(0, outcome()), Reported::Duplicate);
        assert_eq!(
            b.counts_at(t0 + LEASE),
            JobCounts {
                done: 1,
                leased: 0,
                waiting: 0
            }
        );
    }

    #[test]
    fn a_lease_that_ran_out_counts_as_waiting_without_being_reclaimed() {
        let t0 = Instant::now();
        let mut b = JobBoard::new(0, 2, LEASE);
        assert!(matches!(b.lease("w", t0), Leased::Job { .. }));
        let counts = |leased, waiting| JobCounts {
            done: 0,
            leased,
            waiting,
        };
        assert_eq!(b.counts_at(t0), counts(1, 1));
        assert_eq!(b.counts_at(t0 + LEASE), counts(0, 2));
        assert_eq!(b.expired_leases(), 0, "counting reclaims nothing");
    }

    #[test]
    fn a_report_for_a_requeued_job_still_counts_and_the_queue_skips_it() {
        let t0 = Instant::now();
        let mut b = JobBoard::new(0, 2, LEASE);
        b.lease("slow", t0);
        b.reclaim_expired(t0 + LEASE);
        assert_eq!(b.report(0, outcome()), Reported::Accepted);
        assert!(matches!(
            b.lease("x", t0 + LEASE),
            Leased::Job { candidate: 1, .. }
        ));
        assert!(matches!(b.lease("x", t0 + LEASE), Leased::Wait(_)));
    }

    #[test]
    fn renewal_keeps_a_lease_alive() {
        let t0 = Instant::now();
        let mut b = JobBoard::new(0, 1, LEASE);
        b.lease("a", t0);
        assert_eq!(b.renew(0, "a", t0 + LEASE / 2), Ok(LEASE));
        assert!(
            matches!(b.lease("b", t0 + LEASE), Leased::Wait(_)),
            "renewed lease holds"
        );
        assert_eq!(
            b.renew(0, "b", t0 + LEASE),
            Err(RenewRefused::HeldByOther("a".into()))
        );
        b.report(0, outcome());
        assert_eq!(b.renew(0, "a", t0 + LEASE), Err(RenewRefused::Done));
    }
}
