//! `kinevo master`: the evolution master alone, serving workers over gRPC until the run ends.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use kinevo_master::{RunOptions, RunningMaster, open_run};

#[derive(Debug, clap::Args)]
pub struct MasterArgs {
    /// Experiment: a preset name (see experiments/) or a TOML file. With --resume it may be left
    /// out: the run directory keeps a copy.
    #[arg(long, short = 'e')]
    pub experiment: Option<String>,
    #[command(flatten)]
    pub overrides: super::run::Overrides,
    /// Where the run lives: resolved experiment, checkpoints, history.
    #[arg(long)]
    pub run_dir: PathBuf,
    /// Address to serve on; port 0 picks a free port (written to RUN_DIR/master.addr).
    #[arg(long, default_value = "0.0.0.0:50051")]
    pub listen: SocketAddr,
    /// Continue the run in --run-dir from its newest valid checkpoint.
    #[arg(long, conflicts_with_all = ["generations", "seed"])]
    pub resume: bool,
    #[command(flatten)]
    pub service: ServiceArgs,
    #[command(flatten)]
    pub security: super::security::ServerArgs,
}

/// Settings of the service that do not change a run's results.
#[derive(Debug, clap::Args)]
pub struct ServiceArgs {
    /// Seconds a worker may hold a job before it is handed to another.
    #[arg(long, default_value_t = kinevo_master::run::DEFAULT_LEASE.as_secs())]
    pub lease_secs: u64,
    /// Checkpoints kept in RUN_DIR/checkpoints.
    #[arg(long, default_value_t = 3)]
    pub keep_checkpoints: usize,
    /// Seconds to keep serving after the last generation, so workers hear that the run is over.
    #[arg(long, default_value_t = 5)]
    pub linger_secs: u64,
    /// Serve Prometheus metrics over HTTP on this address (e.g. 0.0.0.0:9090; scrape /metrics).
    #[arg(long, value_name = "ADDR")]
    pub metrics: Option<SocketAddr>,
    /// Connections the master holds at once (fewer if `ulimit -n` is lower); more clients wait.
    #[arg(long, default_value_t = 4096)]
    pub max_connections: usize,
    /// Seconds a new connection may stay silent before it is closed.
    #[arg(long, default_value_t = 10)]
    pub handshake_timeout_secs: u64,
}

impl ServiceArgs {
    /// Starts the metrics endpoint, when one was asked for.
    pub fn serve_metrics(&self, handle: &kinevo_master::MasterHandle) -> anyhow::Result<()> {
        if let Some(addr) = self.metrics {
            kinevo_master::telemetry::serve_metrics(addr, handle.clone())
                .map_err(|e| anyhow::anyhow!("{e}; pick a free port with --metrics"))?;
            tracing::info!("metrics on http://{addr}/metrics");
        }
        Ok(())
    }

    /// The service settings these flags set, on top of `config`.
    fn service_config(
        &self,
        config: kinevo_master::ServiceConfig,
    ) -> anyhow::Result<kinevo_master::ServiceConfig> {
        anyhow::ensure!(
            self.max_connections > 0,
            "--max-connections must be at least 1"
        );
        anyhow::ensure!(
            self.handshake_timeout_secs > 0,
            "--handshake-timeout-secs must be at least 1"
        );
        Ok(kinevo_master::ServiceConfig {
            max_connections: self.max_connections,
            handshake_timeout: Duration::from_secs(self.handshake_timeout_secs),
            ..config
        })
    }

    pub fn options(&self) -> anyhow::Result<RunOptions> {
        anyhow::ensure!(self.lease_secs > 0, "--lease-secs must be at least 1");
        Ok(RunOptions {
            lease: Duration::from_secs(self.lease_secs),
            keep_checkpoints: self.keep_checkpoints,
        })
    }
}

pub async fn master(args: MasterArgs) -> anyhow::Result<ExitCode> {
    let options = args.service.options()?;
    // Every file is read before the run directory is touched: a typo costs nothing.
    let config = args.service.service_config(kinevo_master::ServiceConfig {
        token: args.security.token()?,
        tls: args.security.tls()?,
        ..Default::default()
    })?;
    let (run, resumed) = match (&args.experiment, args.resume) {
        (Some(name_or_file), false) => {
            let (experiment, dir) =
                super::run::requested_experiment(name_or_file, &args.overrides)?;
            (
                super::run::create_run(experiment, &dir, &args.run_dir, options).await?,
                None,
            )
        }
        _ => open_run(
            args.experiment.as_deref().map(Path::new),
            &args.run_dir,
            args.resume,
            options,
        )?,
    };
    if let Some(report) = &resumed {
        log_resume(report);
    }
    serve_until_done(run, args.listen, &args.service, config).await
}

/// Where a resumed run starts, and the damaged checkpoints passed over on the way.
pub fn log_resume(report: &kinevo_master::run::ResumeReport) {
    for skipped in &report.skipped {
        tracing::warn!("skipped a damaged checkpoint: {skipped}");
    }
    tracing::info!(
        "resuming at generation {} ({} of its jobs already done) from {}",
        report.generation,
        report.jobs_done,
        report.checkpoint.display()
    );
}

async fn serve_until_done(
    run: kinevo_master::Run,
    listen: SocketAddr,
    service: &ServiceArgs,
    config: kinevo_master::ServiceConfig,
) -> anyhow::Result<ExitCode> {
    let secured = match (config.tls.is_some(), config.token.is_some()) {
        (true, true) => "TLS, token required",
        (true, false) => "TLS, no token",
        (false, true) => "plaintext, token required",
        (false, false) => "plaintext, no token",
    };
    let linger = Duration::from_secs(service.linger_secs);
    let dir = run.run_dir().to_owned();
    let name = run.experiment().name.clone();
    let hash = run.definition().hash.clone();
    let master = RunningMaster::start_with(run, listen, config)
        .await
        .with_context(|| format!("cannot serve on {listen}"))?;
    service.serve_metrics(&master.handle)?;
    tracing::info!(
        "master of {name} serving on {} ({secured}; experiment {}), run directory {}",
        master.addr,
        &hash[..12],
        dir.display()
    );
    let handle = master.handle.clone();
    tokio::select! {
        () = handle.finished() => {
            tracing::info!("run finished; serving {}s more so workers hear it", linger.as_secs());
            tokio::select! {
                () = tokio::time::sleep(linger) => {}
                signal = terminate() => tracing::info!("{signal}: stopping"),
            }
        }
        signal = terminate() => {
            tracing::info!("{signal}: stopping; resume with --resume --run-dir {}", dir.display());
            let saved = save_on_stop(&master.handle);
            master.stop().await.context("gRPC server failed")?;
            return Ok(saved);
        }
    }
    master.stop().await.context("gRPC server failed")?;
    Ok(ExitCode::SUCCESS)
}

/// On a stop signal: a checkpoint of the state now, with the jobs of the current generation
/// already reported (jobs in flight are handed out again on resume). Exits non-zero only when
/// that checkpoint cannot be written; the last good one is then still there.
pub fn save_on_stop(handle: &kinevo_master::MasterHandle) -> ExitCode {
    let mut run = handle.lock();
    if run.is_finished() {
        return ExitCode::SUCCESS;
    }
    let generation = run.generation();
    match run.checkpoint_now() {
        Ok(written) => {
            tracing::info!(
                "checkpoint at generation {generation} with {} of {} jobs done: {}",
                written.jobs_done,
                written.jobs,
                written.path.display()
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            tracing::error!(
                "cannot write a checkpoint on stop: {e}; the last good checkpoint is kept"
            );
            ExitCode::FAILURE
        }
    }
}

/// Resolves on SIGINT or SIGTERM (SLURM and Kubernetes stop jobs with the latter).
pub async fn terminate() -> &'static str {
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
