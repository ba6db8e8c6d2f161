//! What a worker is given (its configuration), its connection to the master, what it hands back
//! (its summary), and why it stops with an error.

use std::time::Duration;

use kinevo_proto::auth::{AttachToken, ClientSecurity};
use kinevo_proto::v1::{self as pb, work_queue_client::WorkQueueClient};
use tonic::service::interceptor::InterceptedService;
use tonic::transport::Channel;

/// A connection to the master's WorkQueue, with the token attached to every call.
pub(crate) type Client = WorkQueueClient<InterceptedService<Channel, AttachToken>>;

/// How a worker finds its master and how much of the machine it uses.
#[derive(Clone, Debug)]
pub struct WorkerConfig {
    /// `http://host:port` of the master.
    pub master: String,
    /// Blocking threads that simulate trials.
    pub threads: usize,
    /// Jobs asked for in one lease (at least 1); their trials share the threads.
    pub batch: usize,
    /// Shown in the master's status; unique per worker process.
    pub worker_id: String,
    /// Give up after this long without reaching the master (`None`: never).
    pub give_up_after: Option<Duration>,
    /// TLS and token, for a master that asks for them.
    pub security: ClientSecurity,
    /// The build this worker runs (`kinevo --version`), shown to the master, which may insist
    /// on its own.
    pub build: String,
}

impl WorkerConfig {
    /// Who this worker is, as every request to the master names it.
    pub(crate) fn identity(&self) -> Option<pb::WorkerIdentity> {
        Some(pb::WorkerIdentity {
            worker_id: self.worker_id.clone(),
            build: self.build.clone(),
        })
    }
}

/// Why a worker stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum WorkerError {
    #[error(transparent)]
    Address(#[from] kinevo_proto::auth::EndpointError),
    #[error(
        "the master at {master} has not answered for {:.0?} ({why}); giving up",
        waited
    )]
    Unreachable {
        master: String,
        waited: Duration,
        why: String,
    },
    #[error("the master refused this worker: {0}")]
    Refused(String),
}

/// What a worker did before it stopped.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct WorkerSummary {
    pub jobs: u64,
    pub trials: u64,
    /// Why it stopped: the master's word, or a shutdown signal.
    pub reason: String,
}
