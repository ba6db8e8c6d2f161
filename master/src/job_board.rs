//! The job board of one generation: which candidates wait, which are leased to whom until when,
//! and which are done. A job is one candidate on all of the generation's trials.
//!
//! Leases expire: an expired job goes back to the queue. A report is accepted while its job is
//! still open, whoever holds the lease (results are deterministic, so any copy is the same), and
//! is ignored once the job is done: reports are idempotent by job id.
//!
//! A candidate whose genes are an earlier candidate's of the same generation (a *twin*: a
//! parent kept twice by selection, or the initial parents of a zero start) is never handed out.
//! Its trials are the same balls for the same network, so they are the earlier candidate's
//! results, bit for bit; it is done, with a copy of them, when that candidate's report is
//! accepted, and until then it counts as whatever that candidate's job is (waiting, leased).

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

/// A worker holding a job: since when (renewals keep it) and under which lease number.
#[derive(Clone, Debug)]
struct Holder {
    worker: String,
    lease: u64,
    since: Instant,
    deadline: Instant,
}

#[derive(Clone, Debug)]
enum Slot {
    Waiting,
    /// Leased to `holder`; a straggler's job may also be run by a second worker, `hedge`.
    Leased {
        holder: Holder,
        hedge: Option<Holder>,
    },
    /// Reported first by `by`.
    Done {
        outcomes: Vec<TrialOutcome>,
        by: String,
    },
}

/// How a job came to be leased.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LeaseKind {
    /// Its first lease in this generation.
    First,
    /// Handed out again: its earlier holder's lease ran out or its session ended.
    Again,
    /// A second copy of a job another worker is still running (a straggler).
    Hedge,
}

/// What a lease request gets.
#[derive(Clone, Debug, PartialEq)]
pub enum Leased {
    /// Run this candidate; the lease lasts `lease` unless renewed.
    Job {
        candidate: u32,
        lease: Duration,
        kind: LeaseKind,
    },
    /// Every open job is leased: ask again after this long.
    Wait(Duration),
    /// Every job of the generation is done.
    Drained,
}

/// What happened to a report.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Reported {
    /// Recorded; `twins` candidates with the same genes took its results.
    Accepted { twins: usize },
    /// The job was already done; nothing changed. `mismatch`: the worker whose earlier result
    /// this one differs from, bit for bit.
    Duplicate { mismatch: Option<String> },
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

/// What a worker's departure gave back.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Released {
    /// Jobs it held alone, now waiting again (first in the queue).
    pub requeued: Vec<u32>,
    /// Jobs it ran as a hedged copy or whose hedged copy now holds them alone.
    pub handed_to_hedge: Vec<u32>,
}

/// A generation's jobs by state.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct JobCounts {
    pub done: usize,
    pub leased: usize,
    pub waiting: usize,
}

/// A job is hedged once its holder has had it this many times longer than the generation's
/// median job took...
pub const HEDGE_FACTOR: u32 = 2;
/// ...and at least this long, so a burst of fast jobs does not hedge every job of the tail.
pub const HEDGE_MIN_AGE: Duration = Duration::from_millis(200);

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
    /// How long each reported job was held by the worker that reported it first.
    durations: Vec<Duration>,
    /// Whether stragglers' jobs are hedged.
    hedging: bool,
    /// Per candidate, for a twin, the earlier candidate whose results it takes
    /// ([`JobBoard::with_twins`]).
    twin_of: Vec<Option<u32>>,
    /// The candidates that are no twins: the jobs that run.
    runnable: usize,
}

impl JobBoard {
    /// `jobs` candidates, all waiting; `hedging`: whether an idle worker may be given a copy of
    /// a straggler's job.
    pub fn new(generation: u32, jobs: usize, lease_duration: Duration, hedging: bool) -> Self {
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
            durations: Vec::new(),
            hedging,
            twin_of: vec![None; jobs],
            runnable: jobs,
        }
    }

    /// The same board where candidate `c` with `twin_of[c] = Some(t)` (`t < c`, itself no twin)
    /// is not run but takes candidate `t`'s results ([`crate::evolution::Evolution::twins`]).
    pub fn with_twins(mut self, twin_of: Vec<Option<u32>>) -> Self {
        debug_assert_eq!(twin_of.len(), self.slots.len());
        self.queue.retain(|&c| twin_of[c as usize].is_none());
        self.runnable = twin_of.iter().filter(|t| t.is_none()).count();
        self.twin_of = twin_of;
        self
    }

    /// The jobs that run: every candidate but the twins.
    pub fn runnable(&self) -> usize {
        self.runnable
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

    fn holds(slot: &Slot, lease: u64) -> bool {
        match slot {
            Slot::Leased { holder, .. } => holder.lease == lease,
            _ => false,
        }
    }

    /// How many jobs are done, leased and waiting as of `now`: a lease that ran out counts as
    /// waiting (it is handed out again on the next lease call).
    pub fn counts_at(&self, now: Instant) -> JobCounts {
        // An open twin is counted as the job whose results it will take.
        let leased = (0..self.slots.len())
            .filter(|&c| {
                let job = self.twin_of[c].map_or(c, |t| t as usize);
                match &self.slots[job] {
                    Slot::Leased { holder, hedge } => {
                        holder.deadline > now || hedge.as_ref().is_some_and(|h| h.deadline > now)
                    }
                    _ => false,
                }
            })
            .filter(|&c| !matches!(self.slots[c], Slot::Done { .. }))
            .count();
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

    /// The holder of `candidate` lost its lease (ran out, or its worker left): its hedged copy,
    /// if any, holds the job now; otherwise the job waits again, first in the queue when the
    /// holder is known to be gone.
    fn drop_holder(&mut self, candidate: u32, first: bool) -> bool {
        let slot = &mut self.slots[candidate as usize];
        let Slot::Leased { hedge, .. } = slot else {
            return false;
        };
        match hedge.take() {
            Some(h) => {
                *slot = Slot::Leased {
                    holder: h,
                    hedge: None,
                };
                false
            }
            None => {
                *slot = Slot::Waiting;
                if first {
                    self.queue.push_front(candidate);
                } else {
                    self.queue.push_back(candidate);
                }
                true
            }
        }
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
            if let Slot::Leased { hedge, .. } = slot
                && hedge.as_ref().is_some_and(|h| h.lease == lease)
            {
                *hedge = None;
                self.expired += 1;
            } else if Self::holds(slot, lease) {
                self.drop_holder(candidate, false);
                self.expired += 1;
            }
        }
        if self.expired > before {
            telemetry::leases_expired(self.expired - before);
        }
    }

    fn holder(&mut self, worker: &str, now: Instant, candidate: u32) -> Holder {
        let lease = self.next_lease;
        self.next_lease += 1;
        let deadline = now + self.lease_duration;
        self.deadlines.push(Reverse((deadline, lease, candidate)));
        Holder {
            worker: worker.to_owned(),
            lease,
            since: now,
            deadline,
        }
    }

    /// Hands the next waiting job to `worker`; when none waits, a second copy of the job that
    /// a straggler has held longest (see [`JobBoard::hedge_age`]).
    pub fn lease(&mut self, worker: &str, now: Instant) -> Leased {
        self.reclaim_expired(now);
        while let Some(candidate) = self.queue.pop_front() {
            // A queued job may have been reported (or re-leased by renewal) meanwhile.
            if matches!(self.slots[candidate as usize], Slot::Waiting) {
                let holder = self.holder(worker, now, candidate);
                self.slots[candidate as usize] = Slot::Leased {
                    holder,
                    hedge: None,
                };
                let again = std::mem::replace(&mut self.leased_before[candidate as usize], true);
                telemetry::job_leased(again);
                return Leased::Job {
                    candidate,
                    lease: self.lease_duration,
                    kind: if again {
                        LeaseKind::Again
                    } else {
                        LeaseKind::First
                    },
                };
            }
        }
        if self.is_complete() {
            return Leased::Drained;
        }
        if let Some(candidate) = self.straggler(worker, now) {
            let copy = self.holder(worker, now, candidate);
            if let Slot::Leased { hedge, .. } = &mut self.slots[candidate as usize] {
                *hedge = Some(copy);
            }
            telemetry::job_hedged();
            return Leased::Job {
                candidate,
                lease: self.lease_duration,
                kind: LeaseKind::Hedge,
            };
        }
        // Come back about when the earliest lease could expire or a job could be hedged, but
        // not so rarely that a freed job waits long for a worker.
        let earliest = self
            .deadlines
            .peek()
            .map(|Reverse((d, _, _))| d.saturating_duration_since(now))
            .unwrap_or(self.lease_duration);
        let hedgeable = self.hedge_age().and_then(|limit| {
            self.slots
                .iter()
                .filter_map(|s| match s {
                    Slot::Leased {
                        holder,
                        hedge: None,
                    } if holder.worker != worker => Some(holder.since + limit),
                    _ => None,
                })
                .min()
                .map(|at| at.saturating_duration_since(now))
        });
        let next = hedgeable.map_or(earliest, |h| h.min(earliest));
        Leased::Wait(next.clamp(Duration::from_millis(10), Duration::from_millis(500)))
    }

    /// How long a holder may keep a job before an idle worker is given a copy: `HEDGE_FACTOR`
    /// times the median time this generation's reported jobs took, at least `HEDGE_MIN_AGE`.
    /// `None` before any job is reported: with nothing to compare, nobody is a straggler.
    pub fn hedge_age(&self) -> Option<Duration> {
        if !self.hedging || self.durations.is_empty() {
            return None;
        }
        let mut d = self.durations.clone();
        let mid = d.len() / 2;
        let (_, median, _) = d.select_nth_unstable(mid);
        Some((*median * HEDGE_FACTOR).max(HEDGE_MIN_AGE))
    }

    /// The unhedged job held longest by another worker, if it is held past [`Self::hedge_age`].
    fn straggler(&self, worker: &str, now: Instant) -> Option<u32> {
        let limit = self.hedge_age()?;
        self.slots
            .iter()
            .enumerate()
            .filter_map(|(c, s)| match s {
                Slot::Leased {
                    holder,
                    hedge: None,
                } if holder.worker != worker => Some((holder.since, c as u32)),
                _ => None,
            })
            .min()
            .filter(|(since, _)| now.saturating_duration_since(*since) >= limit)
            .map(|(_, c)| c)
    }

    /// How long the job has been held by `worker` (or by its holder, when `worker` holds no
    /// copy), if it is leased.
    pub fn lease_age(&self, candidate: u32, worker: &str, now: Instant) -> Option<Duration> {
        match &self.slots[candidate as usize] {
            Slot::Leased { holder, hedge } => {
                let h = hedge
                    .as_ref()
                    .filter(|h| h.worker == worker)
                    .unwrap_or(holder);
                Some(now.saturating_duration_since(h.since))
            }
            _ => None,
        }
    }

    /// Whether the job was ever handed to a worker: only then can a report be for its genes.
    pub fn was_leased(&self, candidate: u32) -> bool {
        self.leased_before[candidate as usize]
    }

    /// Records a job's results if it is still open. A second result for a done job changes
    /// nothing, but is compared bit for bit with the first: results are deterministic.
    pub fn report(
        &mut self,
        candidate: u32,
        worker: &str,
        outcomes: Vec<TrialOutcome>,
        now: Instant,
    ) -> Reported {
        if let Slot::Done {
            outcomes: first,
            by,
        } = &self.slots[candidate as usize]
        {
            let same = first.len() == outcomes.len()
                && first.iter().zip(&outcomes).all(|(a, b)| a.same_bits(b));
            return Reported::Duplicate {
                mismatch: (!same).then(|| by.clone()),
            };
        }
        if let Some(age) = self.lease_age(candidate, worker, now) {
            self.durations.push(age);
        }
        let twins = self.complete_twins(candidate, &outcomes, worker);
        self.slots[candidate as usize] = Slot::Done {
            outcomes,
            by: worker.to_owned(),
        };
        self.done += 1;
        Reported::Accepted { twins }
    }

    /// Marks the open twins of `candidate` done with its `outcomes`; how many there were.
    fn complete_twins(&mut self, candidate: u32, outcomes: &[TrialOutcome], by: &str) -> usize {
        let mut completed = 0;
        for c in 0..self.slots.len() {
            if self.twin_of[c] == Some(candidate) && !matches!(self.slots[c], Slot::Done { .. }) {
                self.slots[c] = Slot::Done {
                    outcomes: outcomes.to_vec(),
                    by: by.to_owned(),
                };
                self.done += 1;
                completed += 1;
            }
        }
        completed
    }

    /// Extends `worker`'s lease on `candidate` (or on its hedged copy); a lease that expired
    /// but was not yet handed to anyone else is taken back.
    pub fn renew(
        &mut self,
        candidate: u32,
        worker: &str,
        now: Instant,
    ) -> Result<Duration, RenewRefused> {
        self.reclaim_expired(now);
        let c = candidate as usize;
        if matches!(self.slots[c], Slot::Done { .. }) {
            return Err(RenewRefused::Done);
        }
        if !self.leased_before[c] {
            return Err(RenewRefused::NeverLeased);
        }
        let fresh = self.holder(worker, now, candidate);
        let slot = &mut self.slots[c];
        match slot {
            Slot::Leased { holder, .. } if holder.worker == worker => {
                *holder = Holder {
                    since: holder.since,
                    ..fresh
                };
            }
            Slot::Leased { hedge: Some(h), .. } if h.worker == worker => {
                *h = Holder {
                    since: h.since,
                    ..fresh
                };
            }
            Slot::Leased { holder, .. } => {
                return Err(RenewRefused::HeldByOther(holder.worker.clone()));
            }
            _ => {
                *slot = Slot::Leased {
                    holder: fresh,
                    hedge: None,
                };
            }
        }
        Ok(self.lease_duration)
    }

    /// Takes back everything `worker` holds: it is gone (its session ended).
    pub fn release(&mut self, worker: &str) -> Released {
        let mut released = Released::default();
        for c in 0..self.slots.len() as u32 {
            let Slot::Leased { holder, hedge } = &mut self.slots[c as usize] else {
                continue;
            };
            if hedge.as_ref().is_some_and(|h| h.worker == worker) {
                *hedge = None;
                released.handed_to_hedge.push(c);
            } else if holder.worker == worker {
                if self.drop_holder(c, true) {
                    released.requeued.push(c);
                } else {
                    released.handed_to_hedge.push(c);
                }
            }
        }
        // Requeued at the front one by one, so reverse to keep candidate order.
        let n = released.requeued.len();
        self.queue.make_contiguous()[..n].reverse();
        released
    }

    /// The jobs reported so far, in candidate order.
    pub fn finished(&self) -> Vec<(u32, &[TrialOutcome])> {
        self.slots
            .iter()
            .enumerate()
            .filter_map(|(c, s)| match s {
                Slot::Done { outcomes, .. } => Some((c as u32, outcomes.as_slice())),
                _ => None,
            })
            .collect()
    }

    /// Puts back a job reported before a restart (from a checkpoint), and its twins with it.
    pub fn restore(&mut self, candidate: u32, outcomes: Vec<TrialOutcome>) {
        let c = candidate as usize;
        if !matches!(self.slots[c], Slot::Done { .. }) {
            self.done += 1;
        }
        self.complete_twins(candidate, &outcomes, "a checkpoint");
        self.slots[c] = Slot::Done {
            outcomes,
            by: "a checkpoint".into(),
        };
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
                    Slot::Done { outcomes, .. } => outcomes.clone(),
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
        let mut b = JobBoard::new(0, 2, LEASE, false);
        assert!(matches!(b.lease("a", t0), Leased::Job { candidate: 0, .. }));
        assert!(matches!(b.lease("a", t0), Leased::Job { candidate: 1, .. }));
        assert!(matches!(b.lease("b", t0), Leased::Wait(_)));
        assert_eq!(
            b.report(0, "w", outcome(), t0),
            Reported::Accepted { twins: 0 }
        );
        assert_eq!(
            b.report(1, "w", outcome(), t0),
            Reported::Accepted { twins: 0 }
        );
        assert_eq!(b.lease("b", t0), Leased::Drained);
        assert!(b.outcomes().is_some());
    }

    /// Outcomes a report of one trial could carry, told apart by their `dist`.
    fn outcome_with_dist(dist: f64) -> Vec<TrialOutcome> {
        let mut components = FitnessComponents::default();
        components.set(kinevo_sim::Component::Dist, dist);
        vec![TrialOutcome {
            components,
            failure: None,
        }]
    }

    #[test]
    fn a_twin_is_never_leased_and_is_done_with_a_copy_of_the_first_ones_results() {
        let t0 = Instant::now();
        // Candidates 2 and 3 have candidate 0's genes.
        let mut b =
            JobBoard::new(0, 4, LEASE, false).with_twins(vec![None, None, Some(0), Some(0)]);
        assert_eq!(b.runnable(), 2);
        assert!(matches!(b.lease("a", t0), Leased::Job { candidate: 0, .. }));
        assert!(matches!(b.lease("a", t0), Leased::Job { candidate: 1, .. }));
        assert!(matches!(b.lease("b", t0), Leased::Wait(_)));
        assert!(!b.was_leased(2), "a twin's job never goes out");
        // The twins count as candidate 0's job, leased.
        assert_eq!(
            b.counts_at(t0),
            JobCounts {
                done: 0,
                leased: 4,
                waiting: 0
            }
        );
        assert_eq!(
            b.counts_at(t0 + LEASE),
            JobCounts {
                done: 0,
                leased: 0,
                waiting: 4
            }
        );
        assert_eq!(
            b.renew(2, "a", t0),
            Err(RenewRefused::NeverLeased),
            "nobody holds a twin's job"
        );
        assert_eq!(
            b.report(0, "a", outcome_with_dist(0.25), t0),
            Reported::Accepted { twins: 2 }
        );
        assert!(!b.is_complete());
        assert_eq!(
            b.report(1, "a", outcome_with_dist(0.75), t0),
            Reported::Accepted { twins: 0 }
        );
        assert!(b.is_complete());
        let dists: Vec<f64> = b
            .outcomes()
            .unwrap()
            .iter()
            .map(|o| o[0].components.get(kinevo_sim::Component::Dist))
            .collect();
        assert_eq!(dists, [0.25, 0.75, 0.25, 0.25]);
    }

    #[test]
    fn a_restored_job_restores_its_twins_and_a_twin_restored_alone_is_not_done_twice() {
        // The order this build's checkpoints give: the first candidate, then its twins.
        let mut b = JobBoard::new(0, 3, LEASE, false).with_twins(vec![None, Some(0), Some(0)]);
        b.restore(0, outcome_with_dist(0.5));
        assert!(b.is_complete());
        b.restore(1, outcome_with_dist(0.5));
        b.restore(2, outcome_with_dist(0.5));
        assert_eq!(b.counts_at(Instant::now()).done, 3);

        let mut b = JobBoard::new(0, 3, LEASE, false).with_twins(vec![None, Some(0), Some(0)]);
        // A checkpoint of an older build: candidate 2 done on its own, candidate 0 not yet.
        b.restore(2, outcome_with_dist(0.5));
        assert_eq!(b.counts_at(Instant::now()).done, 1);
        b.restore(0, outcome_with_dist(0.5));
        assert!(b.is_complete());
        assert_eq!(b.counts_at(Instant::now()).done, 3);
    }

    #[test]
    fn an_expired_lease_is_requeued_and_a_late_report_changes_nothing() {
        let t0 = Instant::now();
        let mut b = JobBoard::new(0, 1, LEASE, false);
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
        assert_eq!(
            b.report(0, "w", outcome(), t0),
            Reported::Accepted { twins: 0 }
        );
        assert_eq!(
            b.report(0, "w", outcome(), t0),
            Reported::Duplicate { mismatch: None }
        );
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
        let mut b = JobBoard::new(0, 2, LEASE, false);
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
        let mut b = JobBoard::new(0, 2, LEASE, false);
        b.lease("slow", t0);
        b.reclaim_expired(t0 + LEASE);
        assert_eq!(
            b.report(0, "w", outcome(), t0),
            Reported::Accepted { twins: 0 }
        );
        assert!(matches!(
            b.lease("x", t0 + LEASE),
            Leased::Job { candidate: 1, .. }
        ));
        assert!(matches!(b.lease("x", t0 + LEASE), Leased::Wait(_)));
    }

    #[test]
    fn renewal_keeps_a_lease_alive() {
        let t0 = Instant::now();
        let mut b = JobBoard::new(0, 1, LEASE, false);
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
        b.report(0, "w", outcome(), t0);
        assert_eq!(b.renew(0, "a", t0 + LEASE), Err(RenewRefused::Done));
    }
}
