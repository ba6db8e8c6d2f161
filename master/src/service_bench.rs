//! `kinevo bench service`'s measurement: a master on loopback and many concurrent connections
//! doing lease → report with synthetic components (no physics), so what is measured is the
//! service — its throughput, lease latency, and that every job lands in the history once.

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use kinevo_proto::v1::{self as pb, work_queue_client::WorkQueueClient};
use kinevo_sim::{Component, Experiment};
use tonic::transport::Channel;

use crate::launch::{RunningMaster, Start, no_teaching, open_run};
use crate::run::RunOptions;

type BenchError = Box<dyn std::error::Error + Send + Sync>;

/// What to load the service with.
#[derive(Clone, Debug)]
pub struct ServiceBench {
    /// Concurrent worker connections, each doing lease → report in a loop.
    pub clients: usize,
    /// Jobs to complete in all (rounded up to whole generations).
    pub jobs: usize,
    /// Trials per job.
    pub trials: u32,
    /// Jobs each client asks for in one lease and reports in one call.
    pub batch: u32,
    pub hedging: bool,
}

/// What the load measured.
#[derive(Clone, Debug)]
pub struct ServiceThroughput {
    /// The jobs the generations ran: one per distinct genotype of each (a candidate with the
    /// genes of an earlier one takes its results).
    pub expected_jobs: usize,
    /// Accepted reports.
    pub jobs_reported: usize,
    /// Reports of hedged stragglers' second copies (the first result counted).
    pub second_copies: usize,
    pub generations_expected: usize,
    pub generations: usize,
    pub jobs_in_history: usize,
    /// The candidates of every generation.
    pub candidates_expected: usize,
    /// Every generation holds every job once with all its trials.
    pub history_whole: bool,
    pub wall_time: Duration,
    pub lease_latency_p50: Duration,
    pub lease_latency_p99: Duration,
}

impl ServiceThroughput {
    /// Every job reported once and recorded whole, every generation finished.
    pub fn complete(&self) -> bool {
        self.jobs_reported == self.expected_jobs
            && self.jobs_in_history == self.candidates_expected
            && self.history_whole
            && self.generations == self.generations_expected
    }

    pub fn jobs_per_second(&self) -> f64 {
        self.jobs_reported as f64 / self.wall_time.as_secs_f64()
    }
}

/// Runs `bench` against a master whose run directory is `run_dir` (empty); `started` hears a
/// line saying what runs where once the master listens.
pub async fn measure(
    bench: &ServiceBench,
    run_dir: &Path,
    started: impl FnOnce(String),
) -> Result<ServiceThroughput, BenchError> {
    // Generations large enough that every client has a job to hold.
    let parents = bench.clients.max(500);
    let generations = bench.jobs.div_ceil(2 * parents) as u32;
    let experiment = Experiment::from_toml_str(&format!(
        "name = \"bench-service\"\n[task]\nkind = \"grasp\"\n[evolution]\nmode = \"pure\"\n\
         parents = {parents}\ngenerations = {generations}\n[evolution.trials]\ninitial = {}\nthresholds = []\n\
         [fitness]\nformula = \"0.1*dist + 0.2*touch + 0.1*open_far*close_near + 0.5*grasp + 0.2*grasp_succ\"\n",
        bench.trials
    ))?;
    let options = RunOptions {
        lease: Duration::from_secs(60),
        keep_checkpoints: 2,
        hedging: bench.hedging,
        teacher: None,
        ..RunOptions::default()
    };
    let start = Start::New {
        experiment,
        dir: ".".into(),
    };
    let (run, _) = open_run(start, run_dir, options, &mut no_teaching)?;
    let master = RunningMaster::start(run, "127.0.0.1:0".parse()?).await?;
    let url = master.url();
    started(format!(
        "bench service: {} clients, {} jobs a lease, {generations} generations × {} jobs × {} trials on {url}",
        bench.clients,
        bench.batch,
        2 * parents,
        bench.trials
    ));

    let reported = Arc::new(AtomicUsize::new(0));
    let duplicates = Arc::new(AtomicUsize::new(0));
    let began = Instant::now();
    let mut clients = Vec::with_capacity(bench.clients);
    for i in 0..bench.clients {
        let channel = Channel::from_shared(url.clone())?.connect().await?;
        clients.push(tokio::spawn(client_loop(
            channel,
            format!("bench-{i}"),
            bench.batch,
            reported.clone(),
            duplicates.clone(),
        )));
    }
    let mut latencies = Vec::new();
    for c in clients {
        latencies.extend(c.await??);
    }
    let wall_time = began.elapsed();
    master.handle.finished().await;
    // Every job of every generation once in the history, with all its trials.
    let history = crate::history::read_history_file(&crate::run_dir::history_path(run_dir))?;
    let history_whole = history.iter().all(|r| {
        r.individuals.len() == 2 * parents
            && r.individuals
                .iter()
                .all(|i| i.trials.len() == bench.trials as usize)
    });
    master.stop().await?;
    latencies.sort();
    let pct = |p: f64| {
        latencies
            .get(((latencies.len().max(1) - 1) as f64 * p) as usize)
            .copied()
            .unwrap_or_default()
    };
    Ok(ServiceThroughput {
        // Twins are recorded without a report of their own.
        expected_jobs: history.iter().map(|r| r.simulated()).sum::<usize>()
            + (generations as usize).saturating_sub(history.len()) * 2 * parents,
        candidates_expected: generations as usize * 2 * parents,
        jobs_reported: reported.load(Ordering::Relaxed),
        second_copies: duplicates.load(Ordering::Relaxed),
        generations_expected: generations as usize,
        generations: history.len(),
        jobs_in_history: history.iter().map(|r| r.individuals.len()).sum(),
        history_whole,
        wall_time,
        lease_latency_p50: pct(0.50),
        lease_latency_p99: pct(0.99),
    })
}

/// One connection's lease → report loop; returns its lease latencies.
async fn client_loop(
    channel: Channel,
    id: String,
    batch: u32,
    reported: Arc<AtomicUsize>,
    duplicates: Arc<AtomicUsize>,
) -> Result<Vec<Duration>, BenchError> {
    let mut client = WorkQueueClient::new(channel);
    let worker = Some(pb::WorkerIdentity {
        worker_id: id,
        build: env!("CARGO_PKG_VERSION").into(),
    });
    let hash = client
        .get_experiment(pb::GetExperimentRequest {
            worker: worker.clone(),
        })
        .await?
        .into_inner()
        .experiment_hash;
    let results = |job: &pb::Job| -> Vec<pb::TrialResult> {
        job.trials
            .iter()
            .map(|t| pb::TrialResult {
                index: t.index,
                components: synthetic_components(&job.genes, t.placement_seed),
                failed: false,
                failure: String::new(),
            })
            .collect()
    };
    let mut latencies = Vec::new();
    loop {
        let t = Instant::now();
        let reply = client
            .lease(pb::LeaseRequest {
                worker: worker.clone(),
                experiment_hash: hash.clone(),
                max_jobs: batch,
            })
            .await?
            .into_inner();
        latencies.push(t.elapsed());
        let outcomes = match reply.outcome {
            Some(pb::lease_response::Outcome::Job(job)) => {
                let outcome = client
                    .report(pb::ReportRequest {
                        worker: worker.clone(),
                        experiment_hash: hash.clone(),
                        job_id: job.job_id,
                        trials: results(&job),
                        elapsed_s: 0.0,
                    })
                    .await?
                    .into_inner()
                    .outcome;
                vec![outcome]
            }
            Some(pb::lease_response::Outcome::Batch(batch)) => {
                let reports = batch
                    .jobs
                    .iter()
                    .map(|job| pb::JobReport {
                        job_id: job.job_id,
                        trials: results(job),
                        elapsed_s: 0.0,
                    })
                    .collect();
                client
                    .report_batch(pb::ReportBatchRequest {
                        worker: worker.clone(),
                        experiment_hash: hash.clone(),
                        reports,
                    })
                    .await?
                    .into_inner()
                    .outcomes
            }
            Some(pb::lease_response::Outcome::Wait(w)) => {
                tokio::time::sleep(Duration::from_millis(w.retry_after_ms)).await;
                continue;
            }
            Some(pb::lease_response::Outcome::Stop(_)) | None => return Ok(latencies),
        };
        for outcome in outcomes {
            // A hedged copy reported second is a duplicate (or stale, once its generation is
            // done); only accepted reports count as work done.
            if outcome == pb::ReportOutcome::Accepted as i32 {
                reported.fetch_add(1, Ordering::Relaxed);
            } else {
                duplicates.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

/// Cheap, deterministic stand-in values in [0, 1]: the benchmark loads the service only.
fn synthetic_components(genes: &[u8], seed: u64) -> Vec<f64> {
    let g = f64::from(genes.first().copied().unwrap_or(0)) / 255.0;
    let s = (seed % 997) as f64 / 997.0;
    (0..Component::COUNT)
        .map(|i| (g + s * i as f64) % 1.0)
        .collect()
}
