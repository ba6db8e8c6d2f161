//! `kinevo.v1.WorkQueue`: what workers call.

use std::pin::Pin;
use std::sync::Arc;
use std::time::Duration;

use kinevo_proto::v1::{self as pb, work_queue_server::WorkQueue};
use tokio::sync::{Semaphore, mpsc};
use tokio_stream::Stream;
use tokio_stream::wrappers::ReceiverStream;
use tonic::{Request, Response, Status, Streaming};

use super::convert;
use crate::handle::MasterHandle;
use crate::job_board::JobId;
use crate::run::{LeaseGrant, ReportOutcome};

type SessionStream = Pin<Box<dyn Stream<Item = Result<pb::SessionEvent, Status>> + Send>>;

fn outcome(outcome: ReportOutcome) -> pb::ReportOutcome {
    match outcome {
        ReportOutcome::Accepted => pb::ReportOutcome::Accepted,
        ReportOutcome::Duplicate => pb::ReportOutcome::Duplicate,
        ReportOutcome::Stale => pb::ReportOutcome::Stale,
    }
}

/// Sessions open at once (or waiting for their hello), over every connection: far more than a
/// cluster's workers, few enough that streams which never speak cannot grow the master's
/// memory without bound (8,000 of them took it from 23 to 116 MiB).
pub const MAX_SESSIONS: usize = 4096;

/// A session must say hello within this long, or it is closed.
pub const HELLO_DEADLINE: Duration = Duration::from_secs(10);

#[derive(Debug, Clone)]
pub struct WorkQueueService {
    handle: MasterHandle,
    sessions: Arc<Semaphore>,
    hello_deadline: Duration,
    build: Option<String>,
    allow_mixed_builds: bool,
}

impl WorkQueueService {
    pub fn new(handle: MasterHandle) -> Self {
        Self::configured(handle, &super::ServiceConfig::default())
    }

    /// A service with `config`'s session limits and build policy.
    pub fn configured(handle: MasterHandle, config: &super::ServiceConfig) -> Self {
        WorkQueueService {
            handle,
            sessions: Arc::new(Semaphore::new(config.max_sessions)),
            hello_deadline: config.hello_deadline,
            build: config.build.clone(),
            allow_mixed_builds: config.allow_mixed_builds,
        }
    }

    /// Refuses a worker of another build than the master insists on (or warns, with
    /// `allow_mixed_builds`).
    fn check_build(&self, worker: Option<&pb::WorkerIdentity>) -> Result<(), Status> {
        let (Some(ours), Some(w)) = (&self.build, worker) else {
            return Ok(());
        };
        if &w.build == ours {
            return Ok(());
        }
        let message = format!(
            "worker {} runs kinevo {:?}, this master {ours:?}: results are the same bit for bit only with one build on every node; run this build on the worker, or start the master with --allow-mixed-builds",
            w.worker_id, w.build
        );
        if self.allow_mixed_builds {
            tracing::warn!("{message} (allowed)");
            return Ok(());
        }
        tracing::warn!("{message}");
        let mut status = Status::failed_precondition(message);
        status.metadata_mut().insert(
            kinevo_proto::ERROR_KIND_KEY,
            tonic::metadata::MetadataValue::from_static(kinevo_proto::OTHER_BUILD),
        );
        Err(status)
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
        self.check_build(request.get_ref().worker.as_ref())?;
        let d = self.handle.lock().definition().clone();
        Ok(Response::new(pb::GetExperimentResponse {
            experiment_hash: d.hash,
            experiment_toml: d.toml,
            kinesthetic_weights: d.kinesthetic_weights,
            component_names: kinevo_sim::Component::names()
                .iter()
                .map(|n| n.to_string())
                .collect(),
            formula_components: d
                .formula_components
                .iter()
                .map(|c| c.name().to_owned())
                .collect(),
        }))
    }

    async fn lease(
        &self,
        request: Request<pb::LeaseRequest>,
    ) -> Result<Response<pb::LeaseResponse>, Status> {
        let r = request.into_inner();
        let batched = r.max_jobs > 1;
        // Subscribed before the first try, so work that appears in between is not missed.
        let mut work = self.handle.work_watch();
        let mut waited = false;
        let grant = loop {
            let (grant, finished) = self.handle.lock().lease(
                worker_id(&r.worker),
                &r.experiment_hash,
                r.max_jobs as usize,
                MasterHandle::now(),
            )?;
            self.handle.announce(finished);
            match grant {
                // Nothing to hand out yet: hold the call until a job may have appeared (the next
                // generation, a lost worker's job) or the hint runs out, then try once more, so
                // a waiting worker starts the next generation at once instead of after a sleep.
                LeaseGrant::Wait(hint) if !waited => {
                    waited = true;
                    // A server going down ends the wait at once: it must not hold the run.
                    tokio::select! {
                        _ = tokio::time::timeout(hint, work.changed()) => {}
                        () = self.handle.done_streaming() => {}
                    }
                }
                grant => break grant,
            }
        };
        let outcome = match grant {
            LeaseGrant::Jobs(jobs) if batched => pb::lease_response::Outcome::Batch(pb::JobBatch {
                jobs: jobs
                    .into_iter()
                    .map(|j| convert::job(j, &r.experiment_hash))
                    .collect(),
            }),
            LeaseGrant::Jobs(jobs) => pb::lease_response::Outcome::Job(convert::job(
                jobs.into_iter()
                    .next()
                    .expect("a grant holds at least one job"),
                &r.experiment_hash,
            )),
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
        if outcome == ReportOutcome::Accepted {
            crate::telemetry::simulated(simulated);
        }
        Ok(Response::new(pb::ReportResponse {
            outcome: self::outcome(outcome) as i32,
        }))
    }

    async fn report_batch(
        &self,
        request: Request<pb::ReportBatchRequest>,
    ) -> Result<Response<pb::ReportBatchResponse>, Status> {
        let r = request.into_inner();
        let simulated: Vec<f64> = r.reports.iter().map(|j| j.elapsed_s).collect();
        let reports = r
            .reports
            .into_iter()
            .map(|j| (JobId(j.job_id), convert::reported_trials(j.trials)))
            .collect();
        let (outcomes, finished) = self.handle.lock().report_batch(
            worker_id(&r.worker),
            &r.experiment_hash,
            reports,
            MasterHandle::now(),
        )?;
        self.handle.announce(finished);
        for (o, s) in outcomes.iter().zip(simulated) {
            if *o == ReportOutcome::Accepted {
                crate::telemetry::simulated(s);
            }
        }
        Ok(Response::new(pb::ReportBatchResponse {
            outcomes: outcomes.into_iter().map(|o| outcome(o) as i32).collect(),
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

    type SessionStream = SessionStream;

    async fn session(
        &self,
        request: Request<Streaming<pb::SessionMessage>>,
    ) -> Result<Response<Self::SessionStream>, Status> {
        let Ok(slot) = self.sessions.clone().try_acquire_owned() else {
            return Err(Status::resource_exhausted(
                "the master holds as many sessions as it accepts; retry later",
            ));
        };
        let mut inbound = request.into_inner();
        let hello = tokio::time::timeout(self.hello_deadline, inbound.message())
            .await
            .map_err(|_| {
                Status::deadline_exceeded(format!(
                    "a session must say hello within {} s",
                    self.hello_deadline.as_secs_f64()
                ))
            })?;
        let worker = match hello? {
            Some(pb::SessionMessage {
                kind: Some(pb::session_message::Kind::Hello(identity)),
            }) => identity.worker_id,
            _ => {
                return Err(Status::invalid_argument(
                    "a session opens with a hello naming the worker",
                ));
            }
        };
        self.handle
            .lock()
            .session_opened(&worker, MasterHandle::now())?;
        let (events, rx) = mpsc::channel(1);
        // The channel has room for this one event: it cannot fail while `rx` is alive.
        let _ = events.try_send(Ok(pb::SessionEvent { registered: true }));
        let handle = self.handle.clone();
        tokio::spawn(async move {
            let goodbye = loop {
                tokio::select! {
                    message = inbound.message() => match message {
                        Ok(Some(pb::SessionMessage { kind: Some(pb::session_message::Kind::Goodbye(_)) })) => break Some(true),
                        Ok(Some(_)) => {}
                        // Closed without a goodbye, or the connection broke: the worker is lost.
                        Ok(None) | Err(_) => break Some(false),
                    },
                    // The run is over or the master is going down: nobody is lost.
                    () = handle.done_streaming() => break None,
                }
            };
            if let Some(goodbye) = goodbye {
                let requeued = handle.lock().session_closed(&worker, goodbye);
                if !requeued.is_empty() {
                    handle.more_work();
                }
            }
            drop(events);
            drop(slot);
        });
        Ok(Response::new(Box::pin(ReceiverStream::new(rx))))
    }
}
