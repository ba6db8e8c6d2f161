//! The session with the master: connect, fetch the experiment, lease, simulate, report, and
//! again, until the master says the run is over, a shutdown is asked for, or the master refuses
//! the worker.

use std::future::Future;
use std::time::{Duration, Instant};

use kinevo_proto::v1::{self as pb, work_queue_client::WorkQueueClient};
use tonic::Status;
use tonic::transport::Endpoint;

use crate::config::{Client, WorkerConfig, WorkerError, WorkerSummary};
use crate::decisions::{Failure, Leased};
use crate::definition::{Definition, Definitions, check_components};
use crate::hints::{explain, explain_status};
use crate::reconnect::{Absence, Retry};
use crate::simulate::simulate;

/// How long a worker told to stop may take to finish the job in hand.
pub const FINISH_GRACE: Duration = Duration::from_secs(30);

/// What one round of the session came to.
#[derive(Debug, PartialEq, Eq)]
enum Step {
    /// On to the next round: a job was reported, or there was nothing to do yet, or the
    /// master was away and the worker waited.
    Continue,
    /// The run is over: the master says so, for this reason.
    RunOver { reason: String },
}

/// How a round of [`run_worker`]'s loop ended.
#[derive(Debug)]
enum Round {
    Stepped(Step),
    /// Told to stop; whether the step in progress ended within the grace.
    Stopped {
        in_time: bool,
    },
}

impl Round {
    /// Why the worker stops after this round, `None` if it goes on; `reported`: whether the
    /// round reported jobs.
    fn end(self, reported: bool) -> Option<String> {
        match self {
            Round::Stepped(Step::Continue) => None,
            Round::Stepped(Step::RunOver { reason }) => Some(reason),
            Round::Stopped { in_time: false } => {
                Some("shutdown requested; the job in hand is left to its lease".into())
            }
            Round::Stopped { in_time: true } if reported => {
                Some("shutdown requested; the job in hand was finished and reported".into())
            }
            Round::Stopped { in_time: true } => Some("shutdown requested".into()),
        }
    }
}

/// Runs the worker loop until the master says stop or `shutdown` resolves.
pub async fn run_worker(
    config: WorkerConfig,
    shutdown: impl Future<Output = ()>,
) -> Result<WorkerSummary, WorkerError> {
    let mut worker = Worker::new(config)?;
    tokio::pin!(shutdown);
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
        let Some(reason) = round.end(worker.summary.jobs > jobs_before) else {
            continue;
        };
        worker.goodbye().await;
        worker.summary.reason = reason;
        return Ok(worker.summary);
    }
}

struct Worker {
    config: WorkerConfig,
    endpoint: Endpoint,
    client: Option<Client>,
    /// The open `Session` call: while it lives the master knows this worker is alive; dropping
    /// it without a goodbye (a crash, `kill -9`) gives its jobs back at once.
    session: Option<tokio::sync::mpsc::Sender<pb::SessionMessage>>,
    definitions: Definitions,
    summary: WorkerSummary,
    absence: Absence,
}

impl Worker {
    fn new(config: WorkerConfig) -> Result<Worker, WorkerError> {
        let endpoint = config
            .security
            .endpoint(&config.master)
            .map_err(WorkerError::Address)?
            .connect_timeout(Duration::from_secs(5))
            .tcp_nodelay(true);
        Ok(Worker {
            config,
            endpoint,
            client: None,
            session: None,
            definitions: Definitions::default(),
            summary: WorkerSummary::default(),
            absence: Absence::default(),
        })
    }

    /// One round: connect if needed, lease, run, report.
    async fn step(&mut self) -> Result<Step, WorkerError> {
        let Some(mut client) = self.client.clone() else {
            self.connect().await?;
            return Ok(Step::Continue);
        };
        let hash = match self.definitions.current() {
            Some(h) => h.to_owned(),
            None => match self.fetch_experiment(&mut client).await {
                Ok(h) => h,
                Err(status) => return self.failed(status).await,
            },
        };
        let lease = client
            .lease(pb::LeaseRequest {
                worker: self.config.identity(),
                experiment_hash: hash.clone(),
                max_jobs: self.config.batch.max(1) as u32,
            })
            .await;
        let outcome = match lease {
            Ok(reply) => reply.into_inner().outcome,
            Err(status) => return self.failed(status).await,
        };
        self.absence.ended();
        let jobs = match Leased::of(outcome) {
            Leased::Jobs(jobs) => jobs,
            Leased::Again(pause) => {
                // An empty batch: ask again at once.
                if !pause.is_zero() {
                    tokio::time::sleep(pause).await;
                }
                return Ok(Step::Continue);
            }
            Leased::Over(reason) => return Ok(Step::RunOver { reason }),
        };
        tracing::debug!(
            "leased job(s) {:?}",
            jobs.iter().map(|j| j.job_id).collect::<Vec<_>>()
        );
        let definition = self.definitions.get(&hash);
        let trials: u64 = jobs.iter().map(|j| j.trials.len() as u64).sum();
        let started = Instant::now();
        let results = simulate(&mut client, &self.config, definition, &jobs).await;
        let elapsed_s = started.elapsed().as_secs_f64();
        let report = if let [job] = jobs.as_slice() {
            client
                .report(pb::ReportRequest {
                    worker: self.config.identity(),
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
                    worker: self.config.identity(),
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
        Ok(Step::Continue)
    }

    /// Opens the session that tells the master this worker is alive (an older master without
    /// sessions is fine: its leases alone bring back a lost worker's jobs).
    async fn open_session(&mut self, client: &mut Client) {
        let (tx, rx) = tokio::sync::mpsc::channel(2);
        let hello = pb::SessionMessage {
            kind: Some(pb::session_message::Kind::Hello(
                self.config.identity().unwrap_or_default(),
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
                if self.absence.is_away() {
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
        match self
            .absence
            .retry(Instant::now(), self.config.give_up_after)
        {
            Retry::GiveUp { waited } => Err(WorkerError::Unreachable {
                master: self.config.master.clone(),
                waited,
                why: why.to_owned(),
            }),
            Retry::After { pause, complain } => {
                if complain {
                    tracing::warn!(
                        "master at {} not reachable ({why}); retrying",
                        self.config.master
                    );
                }
                self.client = None;
                self.session = None;
                tokio::time::sleep(pause).await;
                Ok(())
            }
        }
    }

    /// A call failed: carry on (after fetching the experiment again, or reconnecting), or stop.
    async fn failed(&mut self, status: Status) -> Result<Step, WorkerError> {
        match Failure::of(&status) {
            Failure::StaleExperiment => {
                tracing::info!("experiment changed on the master; fetching it again");
                self.definitions.forget_current();
            }
            Failure::CarryOn => {}
            Failure::Away => {
                self.away(&explain_status(&status, &self.config.master))
                    .await?;
                self.definitions.forget_current();
            }
            Failure::Refused(why) => return Err(WorkerError::Refused(why)),
        }
        Ok(Step::Continue)
    }

    async fn fetch_experiment(&mut self, client: &mut Client) -> Result<String, Status> {
        let reply = client
            .get_experiment(pb::GetExperimentRequest {
                worker: self.config.identity(),
            })
            .await?
            .into_inner();
        check_components(&reply.component_names)?;
        let hash = reply.experiment_hash.clone();
        if !self.definitions.knows(&hash) {
            let definition = tokio::task::spawn_blocking(move || Definition::of(&reply))
                .await
                .map_err(|e| Status::internal(format!("reading the experiment panicked: {e}")))?
                .map_err(Status::invalid_argument)?;
            self.definitions.insert(hash.clone(), definition);
            tracing::info!("running experiment {}", &hash[..12.min(hash.len())]);
        }
        self.definitions.set_current(hash.clone());
        Ok(hash)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::definition::tests::reply;

    pub(crate) fn config(master: &str) -> WorkerConfig {
        WorkerConfig {
            master: master.into(),
            threads: 1,
            batch: 1,
            worker_id: "unit".into(),
            give_up_after: None,
            security: Default::default(),
            build: "test".into(),
        }
    }

    /// A client of `config`'s master that connects on its first call.
    pub(crate) fn lazy_client(config: &WorkerConfig) -> Client {
        let channel = config
            .security
            .endpoint(&config.master)
            .unwrap()
            .connect_lazy();
        WorkQueueClient::with_interceptor(channel, config.security.interceptor())
    }

    /// A worker of a master that is not there, as if connected and running experiment "h1".
    fn connected(give_up_after: Option<Duration>) -> Worker {
        let config = WorkerConfig {
            give_up_after,
            ..config("http://127.0.0.1:1")
        };
        let mut worker = Worker::new(config).unwrap();
        worker.client = Some(lazy_client(&worker.config));
        worker
            .definitions
            .insert("h1".into(), Definition::of(&reply("one", "h1")).unwrap());
        worker.definitions.set_current("h1".into());
        worker
    }

    #[test]
    fn the_loop_goes_on_after_a_round_until_the_run_is_over_or_a_stop_is_asked_for() {
        assert_eq!(Round::Stepped(Step::Continue).end(true), None);
        assert_eq!(Round::Stepped(Step::Continue).end(false), None);
        let over = Round::Stepped(Step::RunOver {
            reason: "run finished: 1 generations".into(),
        });
        assert_eq!(
            over.end(false).as_deref(),
            Some("run finished: 1 generations")
        );
        assert_eq!(
            Round::Stopped { in_time: false }.end(true).as_deref(),
            Some("shutdown requested; the job in hand is left to its lease")
        );
        assert_eq!(
            Round::Stopped { in_time: true }.end(true).as_deref(),
            Some("shutdown requested; the job in hand was finished and reported")
        );
        assert_eq!(
            Round::Stopped { in_time: true }.end(false).as_deref(),
            Some("shutdown requested")
        );
    }

    fn stale() -> Status {
        let mut status = Status::failed_precondition("another experiment");
        status.metadata_mut().insert(
            kinevo_proto::ERROR_KIND_KEY,
            kinevo_proto::STALE_EXPERIMENT.parse().unwrap(),
        );
        status
    }

    #[tokio::test]
    async fn a_stale_experiment_is_fetched_again_on_the_same_connection() {
        let mut worker = connected(None);
        assert_eq!(worker.failed(stale()).await.unwrap(), Step::Continue);
        assert_eq!(worker.definitions.current(), None, "fetched next round");
        assert!(worker.definitions.knows("h1"), "still cached");
        assert!(worker.client.is_some(), "no reconnection");
        assert!(!worker.absence.is_away());
    }

    #[tokio::test]
    async fn a_lost_lease_changes_nothing() {
        let mut worker = connected(None);
        let status = Status::not_found("no such job");
        assert_eq!(worker.failed(status).await.unwrap(), Step::Continue);
        assert_eq!(worker.definitions.current(), Some("h1"));
        assert!(worker.client.is_some());
    }

    #[tokio::test]
    async fn a_master_away_is_reconnected_to_and_its_experiment_fetched_again() {
        let mut worker = connected(None);
        let status = Status::unavailable("the master restarts");
        assert_eq!(worker.failed(status).await.unwrap(), Step::Continue);
        assert!(worker.client.is_none(), "reconnects next round");
        assert!(worker.session.is_none());
        assert_eq!(worker.definitions.current(), None);
        assert!(worker.absence.is_away());
    }

    #[tokio::test]
    async fn a_master_away_past_the_limit_ends_the_session() {
        let mut worker = connected(Some(Duration::ZERO));
        let status = || Status::unavailable("the master restarts");
        assert_eq!(worker.failed(status()).await.unwrap(), Step::Continue);
        match worker.failed(status()).await {
            Err(WorkerError::Unreachable { master, why, .. }) => {
                assert_eq!(master, "http://127.0.0.1:1");
                assert_eq!(why, "the master restarts");
            }
            other => panic!("{other:?}"),
        }
    }

    #[tokio::test]
    async fn a_refusal_ends_the_session_in_the_masters_words() {
        let mut worker = connected(None);
        let status = Status::permission_denied("no such token");
        match worker.failed(status).await {
            Err(WorkerError::Refused(why)) => assert_eq!(why, "no such token"),
            other => panic!("{other:?}"),
        }
    }

    #[tokio::test]
    async fn a_master_not_there_is_waited_for() {
        let mut worker = Worker::new(config("http://127.0.0.1:1")).unwrap();
        assert_eq!(worker.step().await.unwrap(), Step::Continue);
        assert!(worker.client.is_none());
        assert!(worker.absence.is_away());
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn the_session_runs_until_the_master_says_the_run_is_over() {
        use kinevo_master::{Run, RunOptions, RunningMaster};
        let dir = tempfile::tempdir().unwrap();
        let experiment =
            kinevo_sim::Experiment::from_toml_str(&reply("over", "").experiment_toml).unwrap();
        let run = Run::create(experiment, None, dir.path(), RunOptions::default()).unwrap();
        let master = RunningMaster::start(run, "127.0.0.1:0".parse().unwrap())
            .await
            .unwrap();
        let mut worker = Worker::new(config(&master.url())).unwrap();
        let mut steps = 0;
        let reason = loop {
            steps += 1;
            assert!(steps < 100, "the run never ended");
            match worker.step().await.unwrap() {
                Step::Continue => continue,
                Step::RunOver { reason } => break reason,
            }
        };
        assert!(reason.contains("finished"), "{reason}");
        assert!(worker.summary.jobs >= 1, "{:?}", worker.summary);
        assert!(master.handle.lock().is_finished());
        assert_eq!(
            worker.step().await.unwrap(),
            Step::RunOver { reason },
            "and stays over"
        );
        master.stop().await.unwrap();
    }
}
