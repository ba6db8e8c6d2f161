//! `kinevo bench`: throughput figures, measured here rather than in timed tests.

use std::process::ExitCode;

use anyhow::Context;
use kinevo_master::service_bench::{ServiceBench, measure};

use crate::output::say;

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
    let bench = ServiceBench {
        clients: args.clients,
        jobs: args.jobs,
        trials: args.trials,
        batch: args.batch,
        hedging: !args.no_hedging,
    };
    let dir = tempfile::tempdir().context("cannot make a temporary run directory")?;
    let t = measure(&bench, dir.path(), |line| eprintln!("{line}"))
        .await
        .map_err(|e| anyhow::anyhow!(e))?;
    say!("clients             {}", args.clients);
    say!("jobs per lease      {}", args.batch);
    say!(
        "jobs reported       {} (expected {})",
        t.jobs_reported,
        t.expected_jobs
    );
    say!(
        "second copies       {} (hedged stragglers; the first result counted)",
        t.second_copies
    );
    say!("generations         {}", t.generations);
    say!(
        "jobs in history     {}, each once with all {} trials: {}",
        t.jobs_in_history,
        args.trials,
        if t.history_whole { "yes" } else { "NO" }
    );
    say!("wall time           {:.2} s", t.wall_time.as_secs_f64());
    say!("jobs/s              {:.0}", t.jobs_per_second());
    say!(
        "lease latency p50   {:.3} ms",
        t.lease_latency_p50.as_secs_f64() * 1e3
    );
    say!(
        "lease latency p99   {:.3} ms",
        t.lease_latency_p99.as_secs_f64() * 1e3
    );
    Ok(if t.complete() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}
