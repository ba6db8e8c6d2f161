//! `kinevo.v1.WorkQueue`: what workers call.

use kinevo_proto::v1::{self as pb, work_queue_server::WorkQueue};
use tonic::{Request, Response, Status};

use super::{MasterHandle, convert};
use crate::jobs::JobId;
use crate::run::{LeaseGrant, ReportOutcome};

#[derive(Debug, Clone)]
pub struct WorkQueueService {
    handle: MasterHandle,
}

impl WorkQueueService {
    pub fn new(handle: MasterHandle) -> Self {
        WorkQueueService { handle }
    }
}

fn worker_id(identity: &Option<pb::WorkerIdentity>) -> &str {
    identity
        .as_ref()
        .map_or("anonymous", |w| w.worker_id.as_str())
}

#[tonic::async_trait]
impl WorkQueue for WorkQueueService {
    async fn get_experiment(
        &self,
        request: Request<pb::GetExperimentRequest>,
    ) -> Result<Response<pb::GetExperimentResponse>, Status> {
        if let Some(w) = &request.get_ref().worker
            && w.build != env!("CARGO_PKG_VERSION")
        {
            // Results are reproducible bit for bit only with one build everywhere.
            tracing::warn!(
                "worker {} runs kinevo {:?}, this master {}: use one build on every node",
                w.worker_id,
                w.build,
                env!("CARGO_PKG_VERSION")
            );
        }
        let d = self.handle.lock().definition().clone();
        Ok(Response::new(pb::GetExperimentResponse {
            experiment_hash: d.hash,
            experiment_toml: d.toml,
            kinesthetic_weights: d.kinesthetic_weights,
            component_names: kinevo_sim::Component::names()
                .iter()
                .map(|n| n.to_string())
                .collect(),
        }))
    }

    async fn lease(
        &self,
        request: Request<pb::LeaseRequest>,
    ) -> Result<Response<pb::LeaseResponse>, Status> {
        let r = request.into_inner();
        let (grant, finished) = self.handle.lock().lease(
            worker_id(&r.worker),
            &r.experiment_hash,
            MasterHandle::now(),
        )?;
        self.handle.announce(finished);
        let outcome = match grant {
            LeaseGrant::Job(job) => pb::lease_response::Outcome::Job(pb::Job {
                job_id: job.job_id.0,
                experiment_hash: r.experiment_hash,
                generation: job.generation,
                candidate: job.candidate,
                genes: job.genes,
                trials: job
                    .trials
                    .iter()
                    .map(|t| pb::Trial {
                        index: t.index,
                        placement_seed: t.placement_seed,
                    })
                    .collect(),
                lease_ms: job.lease.as_millis() as u64,
            }),
            LeaseGrant::Wait(d) => pb::lease_response::Outcome::Wait(pb::Wait {
                retry_after_ms: d.as_millis() as u64,
            }),
            LeaseGrant::Stop(reason) => pb::lease_response::Outcome::Stop(pb::Stop { reason }),
        };
        Ok(Response::new(pb::LeaseResponse {
            outcome: Some(outcome),
        }))
    }

    async fn report(
        &self,
        request: Request<pb::ReportRequest>,
    ) -> Result<Response<pb::ReportResponse>, Status> {
        let r = request.into_inner();
        let simulated = r.elapsed_s;
        let trials = convert::reported_trials(r.trials);
        let (outcome, finished) = self.handle.lock().report(
            worker_id(&r.worker),
            &r.experiment_hash,
            JobId(r.job_id),
            trials,
            MasterHandle::now(),
        )?;
        self.handle.announce(finished);
        let outcome = match outcome {
            ReportOutcome::Accepted => {
                crate::telemetry::simulated(simulated);
                pb::ReportOutcome::Accepted
            }
            ReportOutcome::Duplicate => pb::ReportOutcome::Duplicate,
            ReportOutcome::Stale => pb::ReportOutcome::Stale,
        };
        Ok(Response::new(pb::ReportResponse {
            outcome: outcome as i32,
        }))
    }

    async fn renew(
        &self,
        request: Request<pb::RenewRequest>,
    ) -> Result<Response<pb::RenewResponse>, Status> {
        let r = request.into_inner();
        let lease = self.handle.lock().renew(
            worker_id(&r.worker),
            &r.experiment_hash,
            JobId(r.job_id),
            MasterHandle::now(),
        )?;
        Ok(Response::new(pb::RenewResponse {
            lease_ms: lease.as_millis() as u64,
        }))
    }
}
