//! What the session does with the master's answers: the loop's decisions, apart from its I/O
//! so that they are tested without a master.

use std::time::Duration;

use kinevo_proto::v1::{self as pb, lease_response::Outcome};
use tonic::{Code, Status};

/// Whether a failed call means "the master is away" (reconnect) rather than a refusal.
pub(crate) fn is_transient(status: &Status) -> bool {
    matches!(
        status.code(),
        Code::Unavailable
            | Code::Unknown
            | Code::Cancelled
            | Code::DeadlineExceeded
            | Code::Internal
    )
}

/// What a failed call means for the session.
#[derive(Debug, PartialEq, Eq)]
pub(crate) enum Failure {
    /// The master runs another experiment (or restarted with one): fetch it again.
    StaleExperiment,
    /// A lease lost to expiry, a stale job: nothing to do but carry on.
    CarryOn,
    /// The master is away: reconnect with backoff, then fetch the experiment again.
    Away,
    /// The master refused this worker, saying this: stop.
    Refused(String),
}

impl Failure {
    pub(crate) fn of(status: &Status) -> Failure {
        let kind = status.metadata().get(kinevo_proto::ERROR_KIND_KEY);
        match status.code() {
            Code::FailedPrecondition
                if kind.is_some_and(|v| v == kinevo_proto::STALE_EXPERIMENT) =>
            {
                Failure::StaleExperiment
            }
            // Another build than the master's: its results could differ in the last bit.
            Code::FailedPrecondition if kind.is_some_and(|v| v == kinevo_proto::OTHER_BUILD) => {
                Failure::Refused(status.message().to_owned())
            }
            Code::FailedPrecondition | Code::NotFound => Failure::CarryOn,
            _ if is_transient(status) => Failure::Away,
            _ => Failure::Refused(status.message().to_owned()),
        }
    }
}

/// What a lease's answer asks of the worker.
#[derive(Debug, PartialEq)]
pub(crate) enum Leased {
    /// Run these jobs and report them.
    Jobs(Vec<pb::Job>),
    /// Nothing to run now: lease again after this pause (none after an empty batch).
    Again(Duration),
    /// The run is over, for the master's reason.
    Over(String),
}

impl Leased {
    pub(crate) fn of(outcome: Option<Outcome>) -> Leased {
        match outcome {
            Some(Outcome::Job(job)) => Leased::Jobs(vec![job]),
            Some(Outcome::Batch(batch)) if batch.jobs.is_empty() => Leased::Again(Duration::ZERO),
            Some(Outcome::Batch(batch)) => Leased::Jobs(batch.jobs),
            Some(Outcome::Wait(w)) => {
                Leased::Again(Duration::from_millis(w.retry_after_ms.clamp(1, 5_000)))
            }
            Some(Outcome::Stop(stop)) => Leased::Over(stop.reason),
            None => Leased::Again(Duration::from_millis(200)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn failed_precondition(kind: &str) -> Status {
        let mut status = Status::failed_precondition(format!("the master says {kind}"));
        status
            .metadata_mut()
            .insert(kinevo_proto::ERROR_KIND_KEY, kind.parse().unwrap());
        status
    }

    #[test]
    fn the_worker_reconnects_on_a_master_that_is_away_and_stops_on_a_refusal() {
        let away = [
            Code::Unavailable,
            Code::Unknown,
            Code::Cancelled,
            Code::DeadlineExceeded,
            Code::Internal,
        ];
        let refusals = [
            Code::InvalidArgument,
            Code::AlreadyExists,
            Code::PermissionDenied,
            Code::ResourceExhausted,
            Code::Aborted,
            Code::OutOfRange,
            Code::Unimplemented,
            Code::DataLoss,
            Code::Unauthenticated,
        ];
        for code in away {
            let status = Status::new(code, "gone");
            assert!(is_transient(&status), "{code:?}");
            assert_eq!(Failure::of(&status), Failure::Away, "{code:?}");
        }
        for code in refusals {
            let status = Status::new(code, "not you");
            assert!(!is_transient(&status), "{code:?}");
            assert_eq!(
                Failure::of(&status),
                Failure::Refused("not you".into()),
                "{code:?}"
            );
        }
    }

    #[test]
    fn a_stale_experiment_is_fetched_again() {
        assert_eq!(
            Failure::of(&failed_precondition(kinevo_proto::STALE_EXPERIMENT)),
            Failure::StaleExperiment
        );
    }

    #[test]
    fn a_worker_of_another_build_is_refused_in_the_masters_words() {
        assert_eq!(
            Failure::of(&failed_precondition(kinevo_proto::OTHER_BUILD)),
            Failure::Refused(format!("the master says {}", kinevo_proto::OTHER_BUILD))
        );
    }

    #[test]
    fn a_lost_lease_or_a_stale_job_is_carried_on_from() {
        for status in [
            Status::failed_precondition("the lease expired"),
            failed_precondition("something new"),
            Status::not_found("no such job"),
        ] {
            assert_eq!(Failure::of(&status), Failure::CarryOn, "{status:?}");
        }
    }

    #[test]
    fn the_worker_s_own_component_check_is_a_refusal() {
        let status = crate::definition::check_components(&[]).unwrap_err();
        assert!(matches!(Failure::of(&status), Failure::Refused(_)));
    }

    fn job(job_id: u64) -> pb::Job {
        pb::Job {
            job_id,
            ..pb::Job::default()
        }
    }

    #[test]
    fn a_lease_answer_says_what_to_run_when_to_ask_again_or_that_the_run_is_over() {
        assert_eq!(
            Leased::of(Some(Outcome::Job(job(7)))),
            Leased::Jobs(vec![job(7)])
        );
        let batch = pb::JobBatch {
            jobs: vec![job(1), job(2)],
        };
        assert_eq!(
            Leased::of(Some(Outcome::Batch(batch))),
            Leased::Jobs(vec![job(1), job(2)])
        );
        assert_eq!(
            Leased::of(Some(Outcome::Batch(pb::JobBatch::default()))),
            Leased::Again(Duration::ZERO),
            "an empty batch: lease again at once"
        );
        for (retry_after_ms, pause_ms) in [(0, 1), (250, 250), (60_000, 5_000)] {
            assert_eq!(
                Leased::of(Some(Outcome::Wait(pb::Wait { retry_after_ms }))),
                Leased::Again(Duration::from_millis(pause_ms)),
                "{retry_after_ms} ms"
            );
        }
        assert_eq!(Leased::of(None), Leased::Again(Duration::from_millis(200)));
        let stop = pb::Stop {
            reason: "run finished at generation 1".into(),
        };
        assert_eq!(
            Leased::of(Some(Outcome::Stop(stop))),
            Leased::Over("run finished at generation 1".into())
        );
    }
}
