//! The one place where run errors become gRPC status codes.

use tonic::{Code, Status};

use crate::error::RunError;

impl From<RunError> for Status {
    fn from(error: RunError) -> Status {
        let code = match &error {
            RunError::StaleExperiment { .. }
            | RunError::LeaseLost { .. }
            | RunError::AlreadyReported { .. }
            | RunError::NeverLeased { .. } => Code::FailedPrecondition,
            RunError::WrongTrials { .. }
            | RunError::WrongComponentCount { .. }
            | RunError::NonFinite { .. }
            | RunError::OutOfRange { .. }
            | RunError::WorkerIdTooLong { .. } => Code::InvalidArgument,
            RunError::UnknownJob(_)
            | RunError::UnknownGeneration { .. }
            | RunError::UnknownCandidate { .. } => Code::NotFound,
            RunError::Io { .. }
            | RunError::Checkpoint(_)
            | RunError::Damaged { .. }
            | RunError::ChangedUnderTheRun { .. } => Code::Internal,
            RunError::Experiment(_)
            | RunError::Formula { .. }
            | RunError::Teaching(_)
            | RunError::NoTeachingFile { .. }
            | RunError::NothingTaught { .. }
            | RunError::NoTeacher { .. }
            | RunError::AlreadyStarted { .. }
            | RunError::Locked { .. }
            | RunError::NothingToResume { .. }
            | RunError::ExperimentMismatch { .. }
            | RunError::OtherBuild { .. }
            | RunError::Taught { .. } => Code::FailedPrecondition,
        };
        let mut status = Status::new(code, error.to_string());
        if matches!(error, RunError::StaleExperiment { .. }) {
            status.metadata_mut().insert(
                kinevo_proto::ERROR_KIND_KEY,
                tonic::metadata::MetadataValue::from_static(kinevo_proto::STALE_EXPERIMENT),
            );
        }
        status
    }
}
