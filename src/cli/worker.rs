//! `kinevo worker`: one stateless worker process.

use std::process::ExitCode;
use std::time::Duration;

use kinevo_worker::{WorkerConfig, run_worker};

#[derive(Debug, clap::Args)]
pub struct WorkerArgs {
    /// The master, e.g. http://head-node:50051.
    #[arg(long, env = "KINEVO_MASTER")]
    pub master: String,
    /// Simulation threads (default: every core).
    #[arg(long, value_parser = super::at_least_one)]
    pub threads: Option<usize>,
    /// Jobs asked for in one lease; their trials share the threads (default: the thread count).
    #[arg(long, value_parser = super::at_least_one)]
    pub batch: Option<usize>,
    /// Name shown in the master's status (default: HOSTNAME-PID).
    #[arg(long)]
    pub id: Option<String>,
    /// Give up after this many seconds without reaching the master (default: keep trying).
    #[arg(long)]
    pub give_up_after: Option<u64>,
    #[command(flatten)]
    pub security: super::security::ClientArgs,
}

pub fn default_id() -> String {
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|h| h.trim().to_owned())
        .unwrap_or_else(|_| "worker".to_owned());
    format!("{host}-{}", std::process::id())
}

pub async fn worker(args: WorkerArgs) -> anyhow::Result<ExitCode> {
    let threads = args.threads.unwrap_or_else(super::default_threads);
    let config = WorkerConfig {
        master: args.master,
        threads,
        batch: args.batch.unwrap_or(threads),
        worker_id: args.id.unwrap_or_else(default_id),
        give_up_after: args.give_up_after.map(Duration::from_secs),
        security: args.security.security()?,
        build: super::BUILD.to_owned(),
    };
    // A bad address or a TLS URL without a CA is a usage error: say so before anything else.
    config.security.endpoint(&config.master)?;
    tracing::info!(
        "worker {} with {} threads, up to {} jobs a lease, master {}",
        config.worker_id,
        config.threads,
        config.batch,
        config.master
    );
    let summary = run_worker(config, async {
        let signal = super::terminate().await;
        tracing::info!(
            "{signal}: stopping; finishing the job in hand (up to {} s)",
            kinevo_worker::FINISH_GRACE.as_secs()
        );
    })
    .await?;
    tracing::info!(
        "{} jobs, {} trials; {}",
        summary.jobs,
        summary.trials,
        summary.reason
    );
    Ok(ExitCode::SUCCESS)
}
