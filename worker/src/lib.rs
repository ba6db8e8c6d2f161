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
use kinevo_sim::demo_distance::TaughtReference;
use kinevo_sim::network::Network;
use kinevo_sim::trial::{TrialOutcome, run_trial};
use kinevo_sim::{Component, Experiment, NetworkShape};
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
    /// What `demo_dist` compares with, when the formula uses it.
    taught: Option<TaughtReference>,
}

impl Definition {
    /// The experiment of a `GetExperiment` reply, with the demonstrations rebuilt (seconds of
    /// simulation) when the formula uses `demo_dist`.
    fn of(reply: &pb::GetExperimentResponse) -> Result<Self, String> {
        let experiment =
            Experiment::from_toml_str(&reply.experiment_toml).map_err(|e| e.to_string())?;
        let shape = NetworkShape::of(&experiment);
        let demo_dist = Component::DemoDist.name();
        let taught = if reply.formula_components.iter().any(|c| c == demo_dist)
            && !reply.kinesthetic_weights.is_empty()
        {
            Some(
                TaughtReference::of_experiment(&experiment, &reply.kinesthetic_weights)
                    .map_err(|e| e.to_string())?,
            )
        } else {
            None
        };
        Ok(Definition {
            experiment,
            shape,
            kinesthetic: reply.kinesthetic_weights.clone(),
            taught,
        })
    }
}

fn identity(config: &WorkerConfig) -> Option<pb::WorkerIdentity> {
    Some(pb::WorkerIdentity {
        worker_id: config.worker_id.clone(),
        build: config.build.clone(),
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
        session: None,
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
        if !matches!(round, Round::Stepped(None)) {
            worker.goodbye().await;
        }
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
    /// The open `Session` call: while it lives the master knows this worker is alive; dropping
    /// it without a goodbye (a crash, `kill -9`) gives its jobs back at once.
    session: Option<tokio::sync::mpsc::Sender<pb::SessionMessage>>,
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
                max_jobs: self.config.batch.max(1) as u32,
            })
            .await;
        let outcome = match lease {
            Ok(reply) => reply.into_inner().outcome,
            Err(status) => return self.failed(status).await,
        };
        self.away_since = None;
        let jobs = match outcome {
            Some(pb::lease_response::Outcome::Job(job)) => vec![job],
            Some(pb::lease_response::Outcome::Batch(batch)) => batch.jobs,
            Some(pb::lease_response::Outcome::Wait(w)) => {
                tokio::time::sleep(Duration::from_millis(w.retry_after_ms.clamp(1, 5_000))).await;
                return Ok(None);
            }
            Some(pb::lease_response::Outcome::Stop(stop)) => return Ok(Some(stop.reason)),
            None => {
                tokio::time::sleep(Duration::from_millis(200)).await;
                return Ok(None);
            }
        };
        if jobs.is_empty() {
            return Ok(None);
        }
        tracing::debug!(
            "leased job(s) {:?}",
            jobs.iter().map(|j| j.job_id).collect::<Vec<_>>()
        );
        let definition = self.cache[&hash].clone();
        let trials: u64 = jobs.iter().map(|j| j.trials.len() as u64).sum();
        let started = Instant::now();
        let results = self.simulate(&mut client, definition, &jobs).await;
        let elapsed_s = started.elapsed().as_secs_f64();
        let report = if let [job] = jobs.as_slice() {
            client
                .report(pb::ReportRequest {
                    worker: identity(&self.config),
                    experiment_hash: hash,
                    job_id: job.job_id,
                    trials: results.into_iter().next().unwrap_or_default(),
                    elapsed_s,
                })
                .await
                .map(drop)
        } else {
            let per_job = elapsed_s / jobs.len() as f64;
            client
                .report_batch(pb::ReportBatchRequest {
                    worker: identity(&self.config),
                    experiment_hash: hash,
                    reports: jobs
                        .iter()
                        .zip(results)
                        .map(|(job, trials)| pb::JobReport {
                            job_id: job.job_id,
                            trials,
                            elapsed_s: per_job,
                        })
                        .collect(),
                })
                .await
                .map(drop)
        };
        match report {
            Ok(()) => {
                self.summary.jobs += jobs.len() as u64;
                self.summary.trials += trials;
            }
            Err(status) => return self.failed(status).await,
        }
        Ok(None)
    }

    /// Opens the session that tells the master this worker is alive (an older master without
    /// sessions is fine: its leases alone bring back a lost worker's jobs).
    async fn open_session(&mut self, client: &mut Client) {
        let (tx, rx) = tokio::sync::mpsc::channel(2);
        let hello = pb::SessionMessage {
            kind: Some(pb::session_message::Kind::Hello(
                identity(&self.config).unwrap_or_default(),
            )),
        };
        if tx.send(hello).await.is_err() {
            return;
        }
        match client
            .session(tokio_stream::wrappers::ReceiverStream::new(rx))
            .await
        {
            Ok(events) => {
                let mut events = events.into_inner();
                // Read the master's side so the call stays open until either end closes it.
                tokio::spawn(async move { while let Ok(Some(_)) = events.message().await {} });
                self.session = Some(tx);
            }
            Err(status) => tracing::debug!("no session with the master: {}", status.message()),
        }
    }

    /// Tells the master this worker leaves on purpose.
    async fn goodbye(&mut self) {
        if let Some(session) = self.session.take() {
            let goodbye = pb::SessionMessage {
                kind: Some(pb::session_message::Kind::Goodbye(pb::Goodbye {
                    reason: "the worker stops".into(),
                })),
            };
            let _ = session.send(goodbye).await;
            // Give the message a moment on the wire before the process exits.
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }

    async fn connect(&mut self) -> Result<(), WorkerError> {
        match self.endpoint.connect().await {
            Ok(channel) => {
                if self.away_since.is_some() {
                    tracing::info!("reached the master at {}", self.config.master);
                }
                let mut client =
                    WorkQueueClient::with_interceptor(channel, self.config.security.interceptor());
                self.open_session(&mut client).await;
                self.client = Some(client);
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
        self.session = None;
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
            // Another build than the master's: its results could differ in the last bit.
            Code::FailedPrecondition
                if status
                    .metadata()
                    .get(kinevo_proto::ERROR_KIND_KEY)
                    .is_some_and(|v| v == kinevo_proto::OTHER_BUILD) =>
            {
                Err(WorkerError::Refused(status.message().to_owned()))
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
        let hash = reply.experiment_hash.clone();
        if !self.cache.contains_key(&hash) {
            let definition = tokio::task::spawn_blocking(move || Definition::of(&reply))
                .await
                .map_err(|e| Status::internal(format!("reading the experiment panicked: {e}")))?
                .map_err(Status::invalid_argument)?;
            self.cache.insert(hash.clone(), Arc::new(definition));
            tracing::info!("running experiment {}", &hash[..12.min(hash.len())]);
        }
        self.current = Some(hash.clone());
        Ok(hash)
    }

    /// Runs the jobs' trials on the worker's threads, renewing their leases while they run.
    /// Results per job, in the jobs' order.
    async fn simulate(
        &self,
        client: &mut Client,
        definition: Arc<Definition>,
        jobs: &[pb::Job],
    ) -> Vec<Vec<pb::TrialResult>> {
        let threads = self.config.threads.max(1);
        let work: Vec<JobWork> = jobs
            .iter()
            .map(|job| {
                let seeds = job
                    .trials
                    .iter()
                    .map(|t| (t.index, t.placement_seed))
                    .collect();
                (job.genes.clone(), seeds)
            })
            .collect();
        let work = tokio::task::spawn_blocking(move || simulate_jobs(&definition, &work, threads));
        tokio::pin!(work);
        let shortest = jobs.iter().map(|j| j.lease_ms).min().unwrap_or(0);
        let renew_every = Duration::from_millis((shortest / 3).max(100));
        loop {
            tokio::select! {
                done = &mut work => {
                    return done.unwrap_or_else(|panic| {
                        // A panic inside the simulator is a bug; report every trial as failed
                        // rather than losing the jobs.
                        let why = format!("the simulator panicked: {panic}");
                        jobs.iter()
                            .map(|job| job.trials.iter().map(|t| failed_trial(t.index, &why)).collect())
                            .collect()
                    });
                }
                () = tokio::time::sleep(renew_every) => {
                    for job in jobs {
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
}

/// One job as the simulation threads see it: its genes and its (trial index, placement seed)
/// pairs.
type JobWork = (Vec<u8>, Vec<(u32, u64)>);

fn failed_trial(index: u32, why: &str) -> pb::TrialResult {
    pb::TrialResult {
        index,
        components: vec![0.0; kinevo_sim::Component::COUNT],
        failed: true,
        failure: why.to_owned(),
    }
}

/// The trials of several jobs (genes and (index, placement seed) pairs each) on `threads`
/// threads; results per job in trial order. Each trial runs on a fresh copy of its job's
/// network, so which thread ran it changes nothing.
fn simulate_jobs(
    definition: &Definition,
    jobs: &[JobWork],
    threads: usize,
) -> Vec<Vec<pb::TrialResult>> {
    let networks: Vec<Result<Network, String>> = jobs
        .iter()
        .map(|(genes, _)| {
            Network::from_genes(definition.shape, definition.kinesthetic.clone(), genes)
                .map_err(|e| e.to_string())
        })
        .collect();
    // Every (job, trial) whose network could be built, shared out round-robin.
    let tasks: Vec<(usize, usize)> = jobs
        .iter()
        .enumerate()
        .filter(|(j, _)| networks[*j].is_ok())
        .flat_map(|(j, (_, trials))| (0..trials.len()).map(move |t| (j, t)))
        .collect();
    let mut outcomes: Vec<Vec<Option<TrialOutcome>>> =
        jobs.iter().map(|(_, t)| vec![None; t.len()]).collect();
    let threads = threads.min(tasks.len()).max(1);
    std::thread::scope(|scope| {
        let chunks: Vec<_> = (0..threads)
            .map(|k| {
                let (tasks, networks) = (&tasks, &networks);
                scope.spawn(move || {
                    tasks
                        .iter()
                        .skip(k)
                        .step_by(threads)
                        .map(|&(j, t)| {
                            let Ok(network) = &networks[j] else {
                                unreachable!("only jobs with a network have tasks")
                            };
                            let mut network = network.clone();
                            let seed = jobs[j].1[t].1;
                            (j, t, run_trial(&definition.experiment, &mut network, seed))
                        })
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        for chunk in chunks {
            if let Ok(done) = chunk.join() {
                for (j, t, outcome) in done {
                    outcomes[j][t] = Some(outcome);
                }
            }
        }
    });
    // demo_dist depends on the genotype alone: one value per job, the same in each trial.
    let demo_dists: Vec<Option<f64>> = networks
        .iter()
        .map(|network| {
            let (Some(taught), Ok(network)) = (&definition.taught, network) else {
                return None;
            };
            Some(taught.demo_dist(&mut network.clone()))
        })
        .collect();
    jobs.iter()
        .zip(outcomes)
        .zip(networks.iter().zip(demo_dists))
        .map(|(((_, trials), outcomes), (network, demo_dist))| {
            trials
                .iter()
                .zip(outcomes)
                .map(|(&(index, _), outcome)| match (network, outcome) {
                    (Err(e), _) => failed_trial(index, e),
                    (Ok(_), Some(mut o)) => {
                        if let (Some(d), None) = (demo_dist, &o.failure) {
                            o.components.set(Component::DemoDist, d);
                        }
                        pb::TrialResult {
                            index,
                            components: o.components.as_slice().to_vec(),
                            failed: o.failure.is_some(),
                            failure: o.failure.unwrap_or_default(),
                        }
                    }
                    (Ok(_), None) => failed_trial(index, "the simulation thread panicked"),
                })
                .collect()
        })
        .collect()
}
