//! `kinevo master` and `kinevo run`.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use kinevo_master::{RunOptions, RunningMaster, open_run};

#[derive(Debug, clap::Args)]
pub struct MasterArgs {
    /// Experiment file (TOML). With --resume it may be left out: the run directory keeps a copy.
    #[arg(long, short = 'e')]
    pub experiment: Option<PathBuf>,
    /// Where the run lives: resolved experiment, checkpoints, history.
    #[arg(long)]
    pub run_dir: PathBuf,
    /// Address to serve on; port 0 picks a free port (written to RUN_DIR/master.addr).
    #[arg(long, default_value = "0.0.0.0:50051")]
    pub listen: SocketAddr,
    /// Continue the run in --run-dir from its newest valid checkpoint.
    #[arg(long)]
    pub resume: bool,
    #[command(flatten)]
    pub service: ServiceArgs,
}

/// Settings of the service that do not change a run's results.
#[derive(Debug, clap::Args)]
pub struct ServiceArgs {
    /// Seconds a worker may hold a job before it is handed to another.
    #[arg(long, default_value_t = 120)]
    pub lease_secs: u64,
    /// Checkpoints kept in RUN_DIR/checkpoints.
    #[arg(long, default_value_t = 3)]
    pub keep_checkpoints: usize,
    /// Seconds to keep serving after the last generation, so workers hear that the run is over.
    #[arg(long, default_value_t = 5)]
    pub linger_secs: u64,
}

impl ServiceArgs {
    fn options(&self) -> anyhow::Result<RunOptions> {
        anyhow::ensure!(self.lease_secs > 0, "--lease-secs must be at least 1");
        Ok(RunOptions {
            lease: Duration::from_secs(self.lease_secs),
            keep_checkpoints: self.keep_checkpoints,
        })
    }
}

#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// Experiment file (TOML).
    #[arg(long, short = 'e', default_value = "experiments/grasp-pure.toml")]
    pub experiment: PathBuf,
    /// Run directory; default runs/NAME-UNIXTIME.
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// Address to serve on.
    #[arg(long, default_value = "127.0.0.1:50051")]
    pub listen: SocketAddr,
    #[command(flatten)]
    pub service: ServiceArgs,
}

pub async fn master(args: MasterArgs) -> anyhow::Result<ExitCode> {
    let options = args.service.options()?;
    let (run, resumed) = open_run(args.experiment.as_deref(), &args.run_dir, args.resume, options)?;
    if let Some(report) = &resumed {
        for skipped in &report.skipped {
            tracing::warn!("skipped a damaged checkpoint: {skipped}");
        }
        tracing::info!(
            "resuming at generation {} from {}",
            report.generation,
            report.checkpoint.display()
        );
    }
    serve_until_done(run, args.listen, Duration::from_secs(args.service.linger_secs)).await
}

pub async fn run(args: RunArgs) -> anyhow::Result<ExitCode> {
    let options = args.service.options()?;
    let experiment = kinevo_sim::Experiment::load(&args.experiment)?;
    let run_dir = args.run_dir.unwrap_or_else(|| default_run_dir(&experiment.name));
    let (run, _) = open_run(Some(&args.experiment), &run_dir, false, options)?;
    serve_until_done(run, args.listen, Duration::from_secs(args.service.linger_secs)).await
}

fn default_run_dir(name: &str) -> PathBuf {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    Path::new("runs").join(format!("{name}-{secs}"))
}

async fn serve_until_done(run: kinevo_master::Run, listen: SocketAddr, linger: Duration) -> anyhow::Result<ExitCode> {
    let dir = run.run_dir().to_owned();
    let name = run.experiment().name.clone();
    let hash = run.definition().hash.clone();
    let master = RunningMaster::start(run, listen)
        .await
        .with_context(|| format!("cannot serve on {listen}"))?;
    tracing::info!(
        "master of {name} serving on {} (experiment {}), run directory {}",
        master.addr,
        &hash[..12],
        dir.display()
    );
    let handle = master.handle.clone();
    tokio::select! {
        () = handle.finished() => {
            tracing::info!("run finished; serving {}s more so workers hear it", linger.as_secs());
            tokio::time::sleep(linger).await;
        }
        signal = terminate() => {
            // Checkpoints are written as each generation finishes: jobs in flight are simply
            // handed out again on resume.
            tracing::info!("{signal}: stopping; resume with --resume --run-dir {}", dir.display());
        }
    }
    master.stop().await.context("gRPC server failed")?;
    Ok(ExitCode::SUCCESS)
}

/// Resolves on SIGINT or SIGTERM (SLURM and Kubernetes stop jobs with the latter).
async fn terminate() -> &'static str {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{SignalKind, signal};
        match signal(SignalKind::terminate()) {
            Ok(mut term) => tokio::select! {
                _ = term.recv() => "SIGTERM",
                _ = tokio::signal::ctrl_c() => "SIGINT",
            },
            Err(_) => {
                let _ = tokio::signal::ctrl_c().await;
                "SIGINT"
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
        "interrupt"
    }
}
