//! `kinevo bench`: throughput figures, measured here rather than in timed tests.

use crate::output::say;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context;
use kinevo_master::{RunOptions, RunningMaster};
use kinevo_proto::v1::{self as pb, work_queue_client::WorkQueueClient};
use kinevo_sim::{Component, Experiment};
use tonic::transport::Channel;

#[derive(Debug, clap::Subcommand)]
pub enum BenchCommand {
    /// Lease → report throughput of a master on loopback with many concurrent worker
    /// connections. The clients report synthetic components (no physics): this measures the
    /// service, not the simulation.
    Service(ServiceArgs),
    /// Simulation speed on one thread: µs per control step and ms per trial for reach, grasp and
    /// move, each with random networks, as `key=value` lines.
    Sim(SimArgs),
}

#[derive(Debug, clap::Args)]
pub struct SimArgs {
    /// Trials per task.
    #[arg(long, default_value_t = 20)]
    pub trials: usize,
    /// Tasks to measure.
    #[arg(long, value_delimiter = ',', default_value = "reach,grasp,move")]
    pub tasks: Vec<String>,
}

#[derive(Debug, clap::Args)]
pub struct ServiceArgs {
    /// Concurrent worker connections, each doing lease → report in a loop.
    #[arg(long, default_value_t = 64)]
    pub clients: usize,
    /// Jobs to complete in all (rounded up to whole generations).
    #[arg(long, default_value_t = 40_000)]
    pub jobs: usize,
    /// Trials per job.
    #[arg(long, default_value_t = 4)]
    pub trials: u32,
    /// Jobs each client asks for in one lease and reports in one call (1: one job per call).
    #[arg(long, default_value_t = 1)]
    pub batch: u32,
    /// Do not hedge stragglers' jobs.
    #[arg(long)]
    pub no_hedging: bool,
}

pub async fn bench(command: BenchCommand) -> anyhow::Result<ExitCode> {
    match command {
        BenchCommand::Service(args) => service(args).await,
        BenchCommand::Sim(args) => tokio::task::spawn_blocking(move || sim(args))
            .await
            .context("the simulation benchmark panicked")?,
    }
}

fn sim(args: SimArgs) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(args.trials > 0, "--trials must be at least 1");
    for task in &args.tasks {
        anyhow::ensure!(
            ["reach", "grasp", "move"].contains(&task.as_str()),
            "unknown task {task:?}: choose from reach, grasp, move"
        );
        let speed = kinevo_sim::speed::measure(task, args.trials)?;
        for why in &speed.failures {
            eprintln!("task={task}: a trial failed: {why}");
        }
        say!(
            "task={task} trials={} steps={} us_per_step={:.1} ms_per_trial={:.2} failed={}",
            speed.trials,
            speed.steps,
            speed.us_per_step(),
            speed.ms_per_trial(),
            speed.failures.len()
        );
    }
    Ok(ExitCode::SUCCESS)
}

async fn service(args: ServiceArgs) -> anyhow::Result<ExitCode> {
    anyhow::ensure!(
        args.clients > 0 && args.jobs > 0 && args.trials > 0 && args.batch > 0,
        "--clients, --jobs, --trials and --batch must be at least 1"
    );
    // Generations large enough that every client has a job to hold.
    let parents = args.clients.max(500);
    let generations = args.jobs.div_ceil(2 * parents) as u32;
    let experiment = Experiment::from_toml_str(&format!(
        "name = \"bench-service\"\n[task]\nkind = \"grasp\"\n[evolution]\nmode = \"pure\"\n\
         parents = {parents}\ngenerations = {generations}\n[evolution.trials]\ninitial = {}\nthresholds = []\n\
         [fitness]\nformula = \"0.1*dist + 0.2*touch + 0.1*open_far*close_near + 0.5*grasp + 0.2*grasp_succ\"\n",
        args.trials
    ))?;
    let dir = tempfile::tempdir().context("cannot make a temporary run directory")?;
    let options = RunOptions {
        lease: Duration::from_secs(60),
        keep_checkpoints: 2,
        hedging: !args.no_hedging,
        teacher: None,
    };
    let start = kinevo_master::Start::New {
        experiment,
        dir: ".".into(),
    };
    let (run, _) =
        kinevo_master::open_run(start, dir.path(), options, &mut kinevo_master::no_teaching)?;
    let master = RunningMaster::start(run, "127.0.0.1:0".parse()?).await?;
    let url = master.url();
    eprintln!(
        "bench service: {} clients, {} jobs a lease, {generations} generations × {} jobs × {} trials on {url}",
        args.clients,
        args.batch,
        2 * parents,
        args.trials
    );

    let reported = Arc::new(AtomicUsize::new(0));
    let duplicates = Arc::new(AtomicUsize::new(0));
    let started = Instant::now();
    let mut clients = Vec::with_capacity(args.clients);
    for i in 0..args.clients {
        let channel = Channel::from_shared(url.clone())?.connect().await?;
        clients.push(tokio::spawn(client_loop(
            channel,
            format!("bench-{i}"),
            args.batch,
            reported.clone(),
            duplicates.clone(),
        )));
    }
    let mut latencies = Vec::new();
    for c in clients {
        latencies.extend(c.await.context("a bench client panicked")??);
    }
    let elapsed = started.elapsed();
    master.handle.finished().await;
    // Every job of every generation once in the history, with all its trials.
    let history = kinevo_master::history::read_history_file(&kinevo_master::run_dir::history_path(
        dir.path(),
    ))
    .map_err(anyhow::Error::msg)?;
    let history_lines = history.len();
    let in_history: usize = history.iter().map(|r| r.individuals.len()).sum();
    let whole = history.iter().all(|r| {
        r.individuals.len() == 2 * parents
            && r.individuals
                .iter()
                .all(|i| i.trials.len() == args.trials as usize)
    });
    master.stop().await?;

    let jobs = reported.load(Ordering::Relaxed);
    latencies.sort();
    let pct = |p: f64| latencies[((latencies.len() - 1) as f64 * p) as usize];
    say!("clients             {}", args.clients);
    say!("jobs per lease      {}", args.batch);
    say!(
        "jobs reported       {jobs} (expected {})",
        generations as usize * 2 * parents
    );
    say!(
        "second copies       {} (hedged stragglers; the first result counted)",
        duplicates.load(Ordering::Relaxed)
    );
    say!("generations         {history_lines}");
    say!(
        "jobs in history     {in_history}, each once with all {} trials: {}",
        args.trials,
        if whole { "yes" } else { "NO" }
    );
    say!("wall time           {:.2} s", elapsed.as_secs_f64());
    say!(
        "jobs/s              {:.0}",
        jobs as f64 / elapsed.as_secs_f64()
    );
    say!(
        "lease latency p50   {:.3} ms",
        pct(0.50).as_secs_f64() * 1e3
    );
    say!(
        "lease latency p99   {:.3} ms",
        pct(0.99).as_secs_f64() * 1e3
    );
    let expected = generations as usize * 2 * parents;
    let complete = jobs == expected
        && in_history == expected
        && whole
        && history_lines == generations as usize;
    Ok(if complete {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

/// One connection's lease → report loop; returns its lease latencies.
async fn client_loop(
    channel: Channel,
    id: String,
    batch: u32,
    reported: Arc<AtomicUsize>,
    duplicates: Arc<AtomicUsize>,
) -> anyhow::Result<Vec<Duration>> {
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
