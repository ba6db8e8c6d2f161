//! The stateless kinevo worker: lease a job from the master, run its trials in parallel on
//! blocking threads with sim-core, report the raw fitness components, repeat. It keeps nothing
//! the master needs — only a cache of experiment definitions keyed by their hash — so a worker
//! can be killed, replaced or added at any time without changing a run's results.
//!
//! When the master is away (not started yet, restarting after a crash), the worker reconnects
//! with capped exponential backoff and says so at most once a minute.

use std::collections::HashMap;
use std::future::Future;
use std::sync::Arc;
use std::time::{Duration, Instant};

use kinevo_proto::auth::{AttachToken, ClientSecurity};
use kinevo_proto::v1::{self as pb, work_queue_client::WorkQueueClient};
use kinevo_sim::network::Network;
use kinevo_sim::trial::{TrialOutcome, run_trial};
use kinevo_sim::{Experiment, NetworkShape};
use tonic::service::interceptor::InterceptedService;
use tonic::transport::{Channel, Endpoint};

use tonic::{Code, Status};

/// How a worker finds its master and how much of the machine it uses.
#[derive(Clone, Debug)]
pub struct WorkerConfig {
    /// `http://host:port` of the master.
    pub master: String,
    /// Blocking threads that simulate trials.
    pub threads: usize,
    /// Shown in the master's status; unique per worker process.
    pub worker_id: String,
    /// Give up after this long without reaching the master (`None`: never).
    pub give_up_after: Option<Duration>,
    /// TLS and token, for a master that asks for them.
    pub security: ClientSecurity,
}

type Client = WorkQueueClient<InterceptedService<Channel, AttachToken>>;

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

/// An experiment as the worker runs it.
#[derive(Debug)]
struct Definition {
    experiment: Experiment,
    shape: NetworkShape,
    kinesthetic: Vec<f64>,
}

fn identity(config: &WorkerConfig) -> Option<pb::WorkerIdentity> {
    Some(pb::WorkerIdentity {
        worker_id: config.worker_id.clone(),
        build: env!("CARGO_PKG_VERSION").to_owned(),
    })
}

/// Whether a failed call means "the master is away" (reconnect) rather than a refusal.
/// An error and its causes on one line ("transport error" alone names no cause), with the fix
/// for the mistakes a TLS set-up invites.
fn explain(error: &(dyn std::error::Error + 'static), master: &str) -> String {
    explain_chain(error.to_string(), error.source(), master)
}

/// [`explain`] for a call's status: its message, then its transport error's causes.
fn explain_status(status: &Status, master: &str) -> String {
    explain_chain(
        status.message().to_owned(),
        std::error::Error::source(status),
        master,
    )
}

fn explain_chain(
    head: String,
    mut source: Option<&(dyn std::error::Error + 'static)>,
    master: &str,
) -> String {
    let mut chain = head;
    while let Some(cause) = source {
        let text = cause.to_string();
        if !chain.contains(&text) {
            chain = format!("{chain}: {text}");
        }
        source = cause.source();
    }
    let plaintext = master.starts_with("http://");
    let hint = if chain.contains("NotValidForName") || chain.contains("not valid for name") {
        Some(
            "the master's certificate is not issued for this name: pass --tls-domain with a name it is issued for",
        )
    } else if ["UnknownIssuer", "unknown issuer", "BadSignature"]
        .iter()
        .any(|s| chain.contains(s))
    {
        Some(
            "the master's certificate is not signed by the --tls-ca given: pass the CA that signed it",
        )
    } else if !plaintext
        && (chain.contains("InvalidContentType") || chain.contains("corrupt message"))
    {
        Some("the master does not serve TLS: use an http:// address without --tls-ca")
    } else if plaintext
        && [
            "connection reset",
            "broken pipe",
            "connection closed",
            "h2 protocol error",
            "frame with invalid size",
            "end of file",
        ]
        .iter()
        .any(|s| chain.to_ascii_lowercase().contains(s))
    {
        Some("if the master serves TLS, use an https:// address and --tls-ca")
    } else {
        None
    };
    match hint {
        Some(hint) => format!("{chain}; {hint}"),
        None => chain,
    }
}

fn is_transient(status: &Status) -> bool {
    matches!(
        status.code(),
        Code::Unavailable
            | Code::Unknown
            | Code::Cancelled
            | Code::DeadlineExceeded
            | Code::Internal
    )
}

/// Runs the worker loop until the master says stop or `shutdown` resolves.
pub async fn run_worker(
    config: WorkerConfig,
    shutdown: impl Future<Output = ()>,
) -> Result<WorkerSummary, WorkerError> {
    let endpoint = config
        .security
        .endpoint(&config.master)
        .map_err(WorkerError::Address)?
        .connect_timeout(Duration::from_secs(5))
        .tcp_nodelay(true);
    let mut worker = Worker {
        config,
        endpoint,
        client: None,
        cache: HashMap::new(),
        current: None,
        summary: WorkerSummary::default(),
        away_since: None,
        last_complaint: None,
    };
    tokio::pin!(shutdown);
    enum Round {
        Stepped(Option<String>),
        /// Told to stop; whether the step in progress ended within the grace.
        Stopped {
            in_time: bool,
        },
    }
    loop {
        let jobs_before = worker.summary.jobs;
        let round = {
            let step = worker.step();
            tokio::pin!(step);
            tokio::select! {
                biased;
                () = &mut shutdown => {
                    // Stop leasing, but finish and report the job in hand (or end the wait in
                    // progress) within the grace; past it, the job is left to its lease.
                    Round::Stopped { in_time: matches!(tokio::time::timeout(FINISH_GRACE, &mut step).await, Ok(Ok(_))) }
                }
                step = &mut step => Round::Stepped(step?),
            }
        };
        match round {
            Round::Stepped(None) => continue,
            Round::Stepped(Some(reason)) => worker.summary.reason = reason,
            Round::Stopped { in_time: false } => {
                worker.summary.reason =
                    "shutdown requested; the job in hand is left to its lease".into();
            }
            Round::Stopped { in_time: true } if worker.summary.jobs > jobs_before => {
                worker.summary.reason =
                    "shutdown requested; the job in hand was finished and reported".into();
            }
            Round::Stopped { in_time: true } => worker.summary.reason = "shutdown requested".into(),
        }
        return Ok(worker.summary);
    }
}

/// How long a worker told to stop may take to finish the job in hand.
pub const FINISH_GRACE: Duration = Duration::from_secs(30);

struct Worker {
    config: WorkerConfig,
    endpoint: Endpoint,
    client: Option<Client>,
    cache: HashMap<String, Arc<Definition>>,
    /// The hash of the experiment the master runs, as last fetched.
    current: Option<String>,
    summary: WorkerSummary,
    away_since: Option<Instant>,
    last_complaint: Option<Instant>,
}

impl Worker {
    /// One round: connect if needed, lease, run, report. `Some(reason)` when the run is over.
    async fn step(&mut self) -> Result<Option<String>, WorkerError> {
        let Some(mut client) = self.client.clone() else {
            self.connect().await?;
            return Ok(None);
        };
        let hash = match &self.current {
            Some(h) => h.clone(),
            None => match self.fetch_experiment(&mut client).await {
                Ok(h) => h,
                Err(status) => return self.failed(status).await,
            },
        };
        let lease = client
            .lease(pb::LeaseRequest {
                worker: identity(&self.config),
                experiment_hash: hash.clone(),
            })
            .await;
        let outcome = match lease {
            Ok(reply) => reply.into_inner().outcome,
            Err(status) => return self.failed(status).await,
        };
        self.away_since = None;
        match outcome {
            Some(pb::lease_response::Outcome::Job(job)) => {
                let definition = self.cache[&hash].clone();
                let trials = job.trials.len() as u64;
                let started = Instant::now();
                let results = self.simulate(&mut client, definition, &job).await;
                let report = client
                    .report(pb::ReportRequest {
                        worker: identity(&self.config),
                        experiment_hash: hash,
                        job_id: job.job_id,
                        trials: results,
                        elapsed_s: started.elapsed().as_secs_f64(),
                    })
                    .await;
                match report {
                    Ok(_) => {
                        self.summary.jobs += 1;
                        self.summary.trials += trials;
                    }
                    Err(status) => return self.failed(status).await,
                }
            }
            Some(pb::lease_response::Outcome::Wait(w)) => {
                tokio::time::sleep(Duration::from_millis(w.retry_after_ms.clamp(1, 5_000))).await;
            }
            Some(pb::lease_response::Outcome::Stop(stop)) => return Ok(Some(stop.reason)),
            None => tokio::time::sleep(Duration::from_millis(200)).await,
        }
        Ok(None)
    }

    async fn connect(&mut self) -> Result<(), WorkerError> {
        match self.endpoint.connect().await {
            Ok(channel) => {
                if self.away_since.is_some() {
                    tracing::info!("reached the master at {}", self.config.master);
                }
                self.client = Some(WorkQueueClient::with_interceptor(
                    channel,
                    self.config.security.interceptor(),
                ));
                Ok(())
            }
            Err(e) => {
                self.away(&explain(&e, &self.config.master)).await?;
                Ok(())
            }
        }
    }

    /// The master is away: wait with capped backoff, complaining at most once a minute.
    async fn away(&mut self, why: &str) -> Result<(), WorkerError> {
        let now = Instant::now();
        let since = *self.away_since.get_or_insert(now);
        let waited = now - since;
        if let Some(limit) = self.config.give_up_after
            && waited > limit
        {
            return Err(WorkerError::Unreachable {
                master: self.config.master.clone(),
                waited,
                why: why.to_owned(),
            });
        }
        if self
            .last_complaint
            .is_none_or(|t| now - t > Duration::from_secs(60))
        {
            tracing::warn!(
                "master at {} not reachable ({why}); retrying",
                self.config.master
            );
            self.last_complaint = Some(now);
        }
        self.client = None;
        let backoff =
            Duration::from_millis(200) * 2u32.saturating_pow((waited.as_secs() as u32).min(5));
        tokio::time::sleep(backoff.min(Duration::from_secs(5))).await;
        Ok(())
    }

    async fn failed(&mut self, status: Status) -> Result<Option<String>, WorkerError> {
        match status.code() {
            // The master runs another experiment (or restarted with one): fetch it again.
            Code::FailedPrecondition
                if status
                    .metadata()
                    .get(kinevo_proto::ERROR_KIND_KEY)
                    .is_some_and(|v| v == kinevo_proto::STALE_EXPERIMENT) =>
            {
                tracing::info!("experiment changed on the master; fetching it again");
                self.current = None;
                Ok(None)
            }
            // A lease lost to expiry, a stale job: nothing to do but carry on.
            Code::FailedPrecondition | Code::NotFound => Ok(None),
            _ if is_transient(&status) => {
                self.away(&explain_status(&status, &self.config.master))
                    .await?;
                self.current = None;
                Ok(None)
            }
            _ => Err(WorkerError::Refused(status.message().to_owned())),
        }
    }

    async fn fetch_experiment(&mut self, client: &mut Client) -> Result<String, Status> {
        let reply = client
            .get_experiment(pb::GetExperimentRequest {
                worker: identity(&self.config),
            })
            .await?
            .into_inner();
        let ours = kinevo_sim::Component::names();
        if reply.component_names != ours {
            // Another build: its reports would be read in the wrong order.
            return Err(Status::invalid_argument(format!(
                "the master scores components {:?}, this worker measures {:?}: run one kinevo build on master and workers",
                reply.component_names, ours
            )));
        }
        if !self.cache.contains_key(&reply.experiment_hash) {
            let experiment = Experiment::from_toml_str(&reply.experiment_toml)
                .map_err(|e| Status::invalid_argument(e.to_string()))?;
            let shape = NetworkShape::of(&experiment);
            self.cache.insert(
                reply.experiment_hash.clone(),
                Arc::new(Definition {
                    experiment,
                    shape,
                    kinesthetic: reply.kinesthetic_weights,
                }),
            );
            tracing::info!(
                "running experiment {}",
                &reply.experiment_hash[..12.min(reply.experiment_hash.len())]
            );
        }
        self.current = Some(reply.experiment_hash.clone());
        Ok(reply.experiment_hash)
    }

    /// Runs the job's trials on the worker's threads, renewing the lease while they run.
    async fn simulate(
        &self,
        client: &mut Client,
        definition: Arc<Definition>,
        job: &pb::Job,
    ) -> Vec<pb::TrialResult> {
        let threads = self.config.threads.max(1);
        let genes = job.genes.clone();
        let seeds: Vec<(u32, u64)> = job
            .trials
            .iter()
            .map(|t| (t.index, t.placement_seed))
            .collect();
        let work = tokio::task::spawn_blocking(move || {
            simulate_trials(&definition, &genes, &seeds, threads)
        });
        tokio::pin!(work);
        let renew_every = Duration::from_millis((job.lease_ms / 3).max(100));
        loop {
            tokio::select! {
                done = &mut work => {
                    return done.unwrap_or_else(|panic| {
                        // A panic inside the simulator is a bug; report every trial as failed
                        // rather than losing the job.
                        let why = format!("the simulator panicked: {panic}");
                        job.trials.iter().map(|t| failed_trial(t.index, &why)).collect()
                    });
                }
                () = tokio::time::sleep(renew_every) => {
                    let renewal = pb::RenewRequest {
                        worker: identity(&self.config),
                        job_id: job.job_id,
                        experiment_hash: job.experiment_hash.clone(),
                    };
                    let _ = client.renew(renewal).await;
                }
            }
        }
    }
}

fn failed_trial(index: u32, why: &str) -> pb::TrialResult {
    pb::TrialResult {
        index,
        components: vec![0.0; kinevo_sim::Component::COUNT],
        failed: true,
        failure: why.to_owned(),
    }
}

/// The trials of one job on `threads` threads; results in trial order.
fn simulate_trials(
    definition: &Definition,
    genes: &[u8],
    trials: &[(u32, u64)],
    threads: usize,
) -> Vec<pb::TrialResult> {
    let network = match Network::from_genes(definition.shape, definition.kinesthetic.clone(), genes)
    {
        Ok(n) => n,
        Err(e) => {
            return trials
                .iter()
                .map(|&(i, _)| failed_trial(i, &e.to_string()))
                .collect();
        }
    };
    let mut results: Vec<Option<TrialOutcome>> = vec![None; trials.len()];
    std::thread::scope(|scope| {
        let chunks: Vec<_> = (0..threads.min(trials.len()).max(1))
            .map(|k| {
                let network = network.clone();
                scope.spawn(move || {
                    let mut network = network;
                    (k..trials.len())
                        .step_by(threads)
                        .map(|i| {
                            (
                                i,
                                run_trial(&definition.experiment, &mut network, trials[i].1),
                            )
                        })
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        for chunk in chunks {
            if let Ok(done) = chunk.join() {
                for (i, outcome) in done {
                    results[i] = Some(outcome);
                }
            }
        }
    });
    trials
        .iter()
        .zip(results)
        .map(|(&(index, _), outcome)| match outcome {
            Some(o) => pb::TrialResult {
                index,
                components: o.components.as_slice().to_vec(),
                failed: o.failure.is_some(),
                failure: o.failure.unwrap_or_default(),
            },
            None => failed_trial(index, "the simulation thread panicked"),
        })
        .collect()
}
