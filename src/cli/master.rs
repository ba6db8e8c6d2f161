//! `kinevo master` and `kinevo run`.

use crate::output::say;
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
    fn serve_metrics(&self, handle: &kinevo_master::MasterHandle) -> anyhow::Result<()> {
        if let Some(addr) = self.metrics {
            kinevo_master::telemetry::serve_metrics(addr, handle.clone())
                .map_err(|e| anyhow::anyhow!("{e}; pick a free port with --metrics"))?;
            tracing::info!("metrics on http://{addr}/metrics");
        }
        Ok(())
    }

    /// The service settings these flags set, on top of `config`.
    fn service_config(&self, config: kinevo_master::ServiceConfig) -> anyhow::Result<kinevo_master::ServiceConfig> {
        anyhow::ensure!(self.max_connections > 0, "--max-connections must be at least 1");
        anyhow::ensure!(self.handshake_timeout_secs > 0, "--handshake-timeout-secs must be at least 1");
        Ok(kinevo_master::ServiceConfig {
            max_connections: self.max_connections,
            handshake_timeout: Duration::from_secs(self.handshake_timeout_secs),
            ..config
        })
    }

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
    /// Experiment: a preset name (see experiments/) or a TOML file.
    #[arg(long, short = 'e', default_value = "grasp-combined-small")]
    pub experiment: String,
    /// Generations to run (default: the experiment's).
    #[arg(long, short = 'g')]
    pub generations: Option<u32>,
    /// Worker threads simulating trials (default: every core).
    #[arg(long, short = 'w')]
    pub workers: Option<usize>,
    /// Run directory (default runs/NAME-UNIXTIME).
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// Continue the run in --run-dir from its newest valid checkpoint.
    #[arg(long, requires = "run_dir")]
    pub resume: bool,
    #[command(flatten)]
    pub service: ServiceArgs,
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
        (Some(file), false) => {
            let experiment = kinevo_sim::Experiment::load(file)?;
            kinevo_master::run::check_experiment(&experiment)?;
            let dir = file.parent().unwrap_or(Path::new("."));
            let teaching = super::teach::teaching_for(&experiment, dir).await?;
            (kinevo_master::Run::create(experiment, teaching, &args.run_dir, options)?, None)
        }
        _ => open_run(args.experiment.as_deref(), &args.run_dir, args.resume, options)?,
    };
    if let Some(report) = &resumed {
        log_resume(report);
    }
    serve_until_done(run, args.listen, &args.service, config).await
}

pub async fn run(args: RunArgs) -> anyhow::Result<ExitCode> {
    let options = args.service.options()?;
    let (run, resumed) = if args.resume {
        let dir = args.run_dir.clone().expect("clap requires --run-dir with --resume");
        open_run(None, &dir, true, options)?
    } else {
        let (mut experiment, experiment_dir) = super::presets::resolve(&args.experiment)?;
        if let Some(g) = args.generations {
            experiment.evolution.generations = g;
        }
        let run_dir = args.run_dir.clone().unwrap_or_else(|| default_run_dir(&experiment.name));
        let teaching = super::teach::teaching_for(&experiment, &experiment_dir).await?;
        (kinevo_master::Run::create(experiment, teaching, &run_dir, options)?, None)
    };
    if let Some(report) = &resumed {
        log_resume(report);
    }
    let workers = args.workers.unwrap_or_else(super::worker::default_threads).max(1);
    let dir = run.run_dir().to_owned();
    let name = run.experiment().name.clone();
    let generations = run.experiment().evolution.generations;
    let master = RunningMaster::start(run, "127.0.0.1:0".parse().expect("a valid address"))
        .await
        .context("cannot open a loopback port for the local master")?;
    args.service.serve_metrics(&master.handle)?;
    tracing::info!("{name}: {generations} generations, {workers} workers, run directory {}", dir.display());

    let (stop_tx, _) = tokio::sync::broadcast::channel::<()>(1);
    let mut handles = Vec::new();
    for i in 0..workers {
        let config = kinevo_worker::WorkerConfig {
            master: master.url(),
            threads: 1,
            worker_id: format!("local-{i}"),
            give_up_after: Some(Duration::from_secs(30)),
            security: Default::default(),
        };
        let mut stop = stop_tx.subscribe();
        handles.push(tokio::spawn(kinevo_worker::run_worker(config, async move {
            let _ = stop.recv().await;
        })));
    }
    let progress = tokio::spawn(report_progress(master.handle.clone(), generations));
    let handle = master.handle.clone();
    let interrupted = tokio::select! {
        () = handle.finished() => None,
        signal = terminate() => Some(signal),
    };
    let _ = stop_tx.send(());
    for h in handles {
        match h.await {
            Ok(Ok(_)) => {}
            Ok(Err(e)) => tracing::warn!("a worker stopped: {e}"),
            Err(e) => tracing::warn!("a worker task failed: {e}"),
        }
    }
    progress.abort();
    let _ = progress.await;
    let saved = interrupted.is_some().then(|| save_on_stop(&master.handle));
    let history = master.handle.lock().history().to_vec();
    let done = history.len();
    master.stop().await.context("gRPC server failed")?;
    if let (Some(signal), Some(saved)) = (interrupted, saved) {
        say!("{signal}: stopped after {done} generations; continue with:");
        say!("  kinevo run --resume --run-dir {}", dir.display());
        return Ok(saved);
    }
    if let Some(last) = history.last() {
        say!("{name}: {done} generations, best fitness {:.4} (mean {:.4})", last.best_fitness, last.mean_fitness);
        if let Some((candidate, best)) = last.best_candidate() {
            let means: Vec<String> = last
                .component_names
                .iter()
                .enumerate()
                .map(|(k, c)| {
                    let mean = best.trials.iter().map(|t| t.components[k]).sum::<f64>() / best.trials.len().max(1) as f64;
                    format!("{c} {mean:.3}")
                })
                .collect();
            say!("best individual: generation {}, candidate {candidate} (id {})", last.generation, best.id);
            say!("  mean components: {}", means.join(", "));
            say!("  replay it with:  kinevo replay --run-dir {} --individual best", dir.display());
        }
        let plot = dir.join("fitness.svg");
        match super::plot::draw_history(&history, &plot) {
            Ok(()) => say!("fitness plot: {}", plot.display()),
            Err(e) => tracing::warn!("{e:#}"),
        }
    }
    say!("run directory: {}", dir.display());
    say!("  history.jsonl   one JSON line per generation (every component of every trial)");
    say!("  checkpoints/    continue with: kinevo run --resume --run-dir {}", dir.display());
    Ok(ExitCode::SUCCESS)
}

/// Progress: a bar on a terminal, and one log line per finished generation (for SLURM and
/// Kubernetes logs, where indicatif draws nothing).
async fn report_progress(handle: kinevo_master::MasterHandle, generations: u32) {
    use std::io::IsTerminal;
    let mut finished = handle.subscribe();
    let started = std::time::Instant::now();
    let mut first: Option<u32> = None;
    let bar = std::io::stderr().is_terminal().then(|| {
        let bar = indicatif::ProgressBar::new(u64::from(generations));
        bar.set_style(
            indicatif::ProgressStyle::with_template("{bar:30} gen {pos}/{len} {msg} ETA {eta}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        bar
    });
    while let Ok(s) = finished.recv().await {
        if let Some(bar) = &bar {
            let r = &s.record;
            bar.set_position(u64::from(r.generation + 1));
            bar.set_message(format!(
                "best {:.3} mean {:.3} | {} trials | {:.1} eval/s",
                r.best_fitness,
                r.mean_fitness,
                r.trials_per_individual,
                r.individuals.len() as f64 / s.wall_time_s.max(1e-9)
            ));
            continue;
        }
        let r = &s.record;
        let first = *first.get_or_insert(r.generation);
        let done = r.generation + 1 - first;
        let per_generation = started.elapsed().as_secs_f64() / f64::from(done);
        let left = f64::from(generations.saturating_sub(r.generation + 1)) * per_generation;
        let evaluations = (r.individuals.len() as f64) / s.wall_time_s.max(1e-9);
        tracing::info!(
            "generation {}/{generations}: best {:.4} mean {:.4} worst {:.4} | {} trials | {:.1} evaluations/s | ETA {:.0} s",
            r.generation + 1,
            r.best_fitness,
            r.mean_fitness,
            r.worst_fitness,
            r.trials_per_individual,
            evaluations,
            left
        );
    }
}

/// Where a resumed run starts, and the damaged checkpoints passed over on the way.
fn log_resume(report: &kinevo_master::run::ResumeReport) {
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

fn default_run_dir(name: &str) -> PathBuf {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    Path::new("runs").join(format!("{name}-{secs}"))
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
fn save_on_stop(handle: &kinevo_master::MasterHandle) -> ExitCode {
    let mut run = handle.lock();
    if run.is_finished() {
        return ExitCode::SUCCESS;
    }
    let generation = run.generation();
    match run.checkpoint_now() {
        Ok((path, done, jobs)) => {
            tracing::info!("checkpoint at generation {generation} with {done} of {jobs} jobs done: {}", path.display());
            ExitCode::SUCCESS
        }
        Err(e) => {
            tracing::error!("cannot write a checkpoint on stop: {e}; the last good checkpoint is kept");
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
