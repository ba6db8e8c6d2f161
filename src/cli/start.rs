//! Starting a run, as `kinevo master`, `kinevo run` and `kinevo sweep` share it: the service
//! flags, what the command line changes in an experiment, and `kinevo_master::open_run` with
//! kinesthetic teaching as its teaching step.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use kinevo_master::{Run, RunOptions, Start, open_run};
use kinevo_sim::Experiment;

/// Settings of the service that do not change a run's results.
#[derive(Debug, clap::Args)]
pub struct ServiceArgs {
    /// Seconds a worker may hold a job before it is handed to another.
    #[arg(long, default_value_t = kinevo_master::run::DEFAULT_LEASE.as_secs())]
    pub lease_secs: u64,
    /// Checkpoints kept in RUN_DIR/checkpoints.
    #[arg(long, default_value_t = 3)]
    pub keep_checkpoints: usize,
    /// Never give an idle worker a second copy of a straggler's job at the end of a generation
    /// (by default it gets one once the job is held twice as long as the generation's median).
    #[arg(long)]
    pub no_hedging: bool,
    /// Seconds to keep serving after the last generation, so workers hear that the run is over.
    #[arg(long, default_value_t = 5)]
    pub linger_secs: u64,
    /// Take workers of another kinevo build (`kinevo --version`) with a warning, instead of
    /// refusing them, and resume a run last run by another build: their results may differ in
    /// the last bit, and so the history.
    #[arg(long)]
    pub allow_mixed_builds: bool,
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

/// A metrics endpoint that cannot be served, as the user reads it.
fn metrics_error(e: kinevo_master::telemetry::MetricsError) -> anyhow::Error {
    anyhow::anyhow!("{e}; pick a free port with --metrics")
}

impl ServiceArgs {
    /// Binds the metrics port, when one was asked for, before anything is taught or opened: a
    /// port in use then fails the start at once, not after the teaching.
    pub fn open_metrics(&self) -> anyhow::Result<()> {
        if let Some(addr) = self.metrics {
            let config = self.service_config(kinevo_master::ServiceConfig::default())?;
            kinevo_master::open_metrics(addr, &config).map_err(metrics_error)?;
        }
        Ok(())
    }

    /// Starts the metrics endpoint, when one was asked for.
    pub fn serve_metrics(&self, handle: &kinevo_master::MasterHandle) -> anyhow::Result<()> {
        if let Some(addr) = self.metrics {
            let config = self.service_config(kinevo_master::ServiceConfig::default())?;
            kinevo_master::serve_metrics(addr, handle.clone(), &config).map_err(metrics_error)?;
            tracing::info!("metrics on http://{addr}/metrics");
        }
        Ok(())
    }

    /// The service settings these flags set, on top of `config`.
    pub fn service_config(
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
            build: Some(super::BUILD.to_owned()),
            allow_mixed_builds: self.allow_mixed_builds,
            ..config
        })
    }

    pub fn options(&self) -> anyhow::Result<RunOptions> {
        anyhow::ensure!(self.lease_secs > 0, "--lease-secs must be at least 1");
        Ok(RunOptions {
            lease: Duration::from_secs(self.lease_secs),
            keep_checkpoints: self.keep_checkpoints,
            hedging: !self.no_hedging,
            teacher: Some(super::teaching::teacher()),
            build: Some(super::BUILD.to_owned()),
            allow_mixed_builds: self.allow_mixed_builds,
        })
    }
}

/// What the command line changes in an experiment before it starts.
#[derive(Clone, Debug, Default, clap::Args)]
pub struct Overrides {
    /// Generations to run (default: the experiment's).
    #[arg(long, short = 'g')]
    pub generations: Option<u32>,
    /// Seed of the run (default: the experiment's): evolution, placements and teaching.
    #[arg(long)]
    pub seed: Option<u64>,
}

impl Overrides {
    pub fn apply(&self, experiment: &mut Experiment) {
        if let Some(g) = self.generations {
            experiment.evolution.generations = g;
        }
        if let Some(s) = self.seed {
            experiment.seed = s;
        }
    }
}

/// The experiment a preset name or file and the overrides make, and the folder its relative
/// paths are resolved against.
pub fn requested_experiment(
    name_or_file: &str,
    overrides: &Overrides,
) -> anyhow::Result<(Experiment, PathBuf)> {
    let (mut experiment, dir) = super::presets::resolve(name_or_file)?;
    overrides.apply(&mut experiment);
    // The formula first: the likeliest mistake, found before teaching spends any time.
    kinevo_master::run::check_experiment(&experiment)?;
    Ok((experiment, dir))
}

/// Opens the run in `run_dir`, teaching first when a new combined run names no teaching file
/// (on a blocking thread: teaching simulates for seconds).
pub async fn start(start: Start, run_dir: &Path, options: RunOptions) -> anyhow::Result<Run> {
    let run_dir = run_dir.to_owned();
    let (run, report) = tokio::task::spawn_blocking(move || {
        open_run(start, &run_dir, options, &mut |e| {
            super::teaching::teach_blocking(e)
                .map(|taught| taught.file)
                .map_err(Into::into)
        })
    })
    .await
    .context("starting the run panicked")??;
    if let Some(report) = &report {
        log_resume(report);
    }
    Ok(run)
}

/// Where a resumed run starts, and the damaged checkpoints passed over on the way.
pub fn log_resume(report: &kinevo_master::run::ResumeReport) {
    for skipped in &report.skipped {
        tracing::warn!("skipped a checkpoint: {skipped}");
    }
    tracing::info!(
        "resuming at generation {} ({} of its jobs already done) from {}",
        report.generation,
        report.jobs_done,
        report.checkpoint.display()
    );
}

/// On a stop signal: a checkpoint of the state now, with the jobs of the current generation
/// already reported (jobs in flight are handed out again on resume). When the disk refuses it,
/// the stop still loses nothing: the last good checkpoint and its history are intact, and a
/// resume from it runs the jobs since again to the same results — so it exits 0 as well,
/// saying what a resume will redo.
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
            tracing::warn!(
                "cannot write a checkpoint on stop: {e}; the last good checkpoint is kept, and                  --resume runs the generation's jobs since it again, to the same results"
            );
            ExitCode::SUCCESS
        }
    }
}
