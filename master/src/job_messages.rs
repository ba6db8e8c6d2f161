//! What crosses between a run and its workers: the job a lease hands out, the trials a report
//! brings back, and the check every report passes before it counts. These are the domain side
//! of the `WorkQueue` messages; `service::convert` turns them to and from protobuf.

use std::time::Duration;

use kinevo_sim::{Component, FitnessComponents};

use crate::error::RunError;
use crate::evolution::{TrialOutcome, TrialSpec};
use crate::job_board::JobId;

/// A job handed to a worker.
#[derive(Clone, Debug, PartialEq)]
pub struct JobSpec {
    pub job_id: JobId,
    pub generation: u32,
    pub candidate: u32,
    pub genes: Vec<u8>,
    pub trials: Vec<TrialSpec>,
    pub lease: Duration,
}

/// The answer to a lease request.
#[derive(Clone, Debug, PartialEq)]
pub enum LeaseGrant {
    /// One job or more (never more than asked for, never none).
    Jobs(Vec<JobSpec>),
    Wait(Duration),
    Stop(String),
}

/// One trial's results as a worker reports them.
#[derive(Clone, Debug, PartialEq)]
pub struct ReportedTrial {
    pub index: u32,
    pub components: Vec<f64>,
    pub failure: Option<String>,
}

/// What a report did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReportOutcome {
    Accepted,
    Duplicate,
    /// The job belongs to a generation already finished.
    Stale,
}

/// The trials of a report for `job`, checked: exactly the generation's `expected` trials, each
/// with every component, finite and in range. Anything else is refused whole.
pub(crate) fn validate_trials(
    job: JobId,
    expected: u32,
    mut trials: Vec<ReportedTrial>,
) -> Result<Vec<TrialOutcome>, RunError> {
    trials.sort_by_key(|t| t.index);
    if trials.len() != expected as usize
        || trials
            .iter()
            .enumerate()
            .any(|(i, t)| t.index as usize != i)
    {
        return Err(RunError::WrongTrials {
            job,
            expected,
            got: format!("{:?}", trials.iter().map(|t| t.index).collect::<Vec<_>>()),
        });
    }
    trials
        .into_iter()
        .map(|t| {
            let components = FitnessComponents::from_slice(&t.components).ok_or(
                RunError::WrongComponentCount {
                    job,
                    trial: t.index,
                    expected: Component::COUNT,
                    got: t.components.len(),
                },
            )?;
            if let Some(c) = Component::ALL
                .into_iter()
                .find(|&c| !components.get(c).is_finite())
            {
                return Err(RunError::NonFinite {
                    job,
                    trial: t.index,
                    component: c.name(),
                    value: components.get(c),
                });
            }
            if let Some(c) = Component::ALL
                .into_iter()
                .find(|&c| !c.admits(components.get(c)))
            {
                return Err(RunError::OutOfRange {
                    job,
                    trial: t.index,
                    component: c.name(),
                    value: components.get(c),
                    max: Component::MAX,
                });
            }
            Ok(TrialOutcome {
                components,
                failure: t.failure,
            })
        })
        .collect()
}
