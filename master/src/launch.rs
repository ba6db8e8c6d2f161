//! Starting a master: open the run in its directory (new, taught first when it must be, or
//! resumed), bind the port, serve the services and the metrics. `kinevo master`, `kinevo run`,
//! `kinevo sweep` and the benchmarks all take this path.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;

use kinevo_sim::Experiment;
use kinevo_sim::experiment::Mode;
use kinevo_sim::teaching::TeachingFile;
use tokio::net::TcpListener;
use tokio::sync::oneshot;
use tokio::task::JoinHandle;

use crate::error::RunError;
use crate::handle::MasterHandle;
use crate::run::{ResumeReport, Run, RunOptions, check_experiment};
use crate::run_dir::{load_teaching, master_addr_path, stored_experiment, stored_teaching};
use crate::service::{ServiceConfig, connection_shares, metrics_endpoint, serve};
use crate::telemetry::{self, MetricsError, RunGauges};

/// How a run starts.
// Made once per run: the size of the `New` variant costs nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug)]
pub enum Start {
    /// A new run of `experiment`, whose relative paths (its teaching file) are resolved against
    /// `dir`, the folder of the experiment file.
    New {
        experiment: Experiment,
        dir: PathBuf,
    },
    /// The started run in the run directory, from its newest valid checkpoint, with the
    /// experiment it started from (and the folder its teaching file is named relative to) or,
    /// when none is given, the directory's own copy.
    Resume {
        experiment: Option<(Experiment, PathBuf)>,
    },
}

/// The teaching step of a new combined run that names no teaching file: demonstrations and
/// Levenberg–Marquardt, or whatever the caller does instead. Its error ends the start.
pub type Teach<'a> =
    dyn FnMut(&Experiment) -> Result<TeachingFile, Box<dyn std::error::Error + Send + Sync>> + 'a;

/// Opens the run in `run_dir` — the one way `kinevo master`, `kinevo run`, `kinevo sweep` and
/// the benchmarks start a run. A new combined run uses its experiment's teaching file, or is
/// taught by `teach` first when it names none; a pure run needs no teaching; a resumed run uses
/// the teaching file it keeps.
pub fn open_run(
    start: Start,
    run_dir: &Path,
    options: RunOptions,
    teach: &mut Teach<'_>,
) -> Result<(Run, Option<ResumeReport>), RunError> {
    match start {
        Start::New { experiment, dir } => {
            // The formula first: it is the likeliest mistake and needs no other file.
            check_experiment(&experiment)?;
            let teaching =
                if experiment.evolution.mode == Mode::Pure || experiment.teaching.file.is_some() {
                    load_teaching(&experiment, &dir)?
                } else {
                    tracing::info!("{} names no teaching file: teaching first", experiment.name);
                    Some(teach(&experiment).map_err(|source| RunError::Taught {
                        name: experiment.name.clone(),
                        source,
                    })?)
                };
            Ok((Run::create(experiment, teaching, run_dir, options)?, None))
        }
        Start::Resume { experiment } => {
            let (experiment, teaching) = match experiment {
                Some((experiment, dir)) => {
                    check_experiment(&experiment)?;
                    // The run keeps its own copy of the teaching file: resume uses exactly that.
                    let teaching = match stored_teaching(run_dir, &experiment)? {
                        Some(t) => Some(t),
                        None => load_teaching(&experiment, &dir)?,
                    };
                    (experiment, teaching)
                }
                None => {
                    let experiment = stored_experiment(run_dir)?;
                    let teaching = stored_teaching(run_dir, &experiment)?;
                    (experiment, teaching)
                }
            };
            let (run, report) = Run::resume(experiment, teaching, run_dir, options)?;
            Ok((run, Some(report)))
        }
    }
}

/// For a caller that only starts runs needing no teaching step (pure runs, resumes, runs
/// naming their teaching file): refuses to teach.
pub fn no_teaching(
    experiment: &Experiment,
) -> Result<TeachingFile, Box<dyn std::error::Error + Send + Sync>> {
    Err(format!(
        "{} would need teaching first, which this command does not do",
        experiment.name
    )
    .into())
}

/// How often the metrics' gauges are refreshed from the run.
const SAMPLE_PERIOD: Duration = Duration::from_secs(1);

/// Binds `addr` and serves `/metrics` there, unless this process already does: the endpoint
/// holds its share of `config.max_connections` and closes a connection that has not sent its
/// request within `config.handshake_timeout`, as the gRPC port does. Until [`serve_metrics`]
/// gives it a run, it serves the counters alone. Called before a run's teaching, so that a port
/// in use fails the start at once rather than after minutes of teaching. Must be called inside
/// the tokio runtime. A process serves one endpoint: the runs of a sweep, one after another,
/// share it.
pub fn open_metrics(addr: SocketAddr, config: &ServiceConfig) -> Result<(), MetricsError> {
    let recorder = telemetry::install_recorder()?;
    static SERVING: std::sync::Mutex<Option<SocketAddr>> = std::sync::Mutex::new(None);
    let mut serving = SERVING.lock().unwrap_or_else(|e| e.into_inner());
    if *serving != Some(addr) {
        let bind = |addr| {
            let listener = std::net::TcpListener::bind(addr)?;
            listener.set_nonblocking(true)?;
            TcpListener::from_std(listener)
        };
        let listener = bind(addr).map_err(|source| MetricsError::Bind { addr, source })?;
        metrics_endpoint::spawn(
            listener,
            connection_shares(config.max_connections).metrics,
            config.handshake_timeout,
            recorder.clone(),
        );
        *serving = Some(addr);
    }
    Ok(())
}

/// Serves `/metrics` on `addr` ([`open_metrics`], if the process does not yet) and keeps the
/// gauges of `handle`'s run fresh until the run is finished or the server closes. Must be called
/// inside the tokio runtime.
pub fn serve_metrics(
    addr: SocketAddr,
    handle: MasterHandle,
    config: &ServiceConfig,
) -> Result<(), MetricsError> {
    open_metrics(addr, config)?;
    let recorder = telemetry::install_recorder()?;
    let sample = move |handle: &MasterHandle| {
        // Histograms are kept in buckets only when the recorder's upkeep runs.
        recorder.run_upkeep();
        let s = handle.lock().status(std::time::Instant::now());
        telemetry::set_run_gauges(RunGauges {
            generation: s.generation,
            generations: s.generations,
            trials_per_individual: s.trials_per_individual,
            connected_workers: s.connected_workers,
            evaluations_per_second: s.evaluations_per_second,
            last: s.last.map(|l| (l.best, l.mean)),
        });
    };
    // At once, so that the first scrape already shows the run.
    sample(&handle);
    tokio::spawn(async move {
        let mut tick = tokio::time::interval(SAMPLE_PERIOD);
        loop {
            tokio::select! {
                _ = tick.tick() => sample(&handle),
                () = handle.done_streaming() => {
                    // One last sample, so a final scrape shows the finished run.
                    sample(&handle);
                    break;
                }
            }
        }
    });
    Ok(())
}

/// A master serving on a port.
#[derive(Debug)]
pub struct RunningMaster {
    pub handle: MasterHandle,
    pub addr: SocketAddr,
    shutdown: Option<oneshot::Sender<()>>,
    server: JoinHandle<Result<(), tonic::transport::Error>>,
    grace: Duration,
    released: oneshot::Receiver<()>,
}

impl RunningMaster {
    /// Binds `listen` (port 0 picks a free one) and serves `run` there. The bound address is
    /// also written to `master.addr` in the run directory, for scripts and batch jobs.
    pub async fn start(run: Run, listen: SocketAddr) -> std::io::Result<RunningMaster> {
        Self::start_with(run, listen, ServiceConfig::default()).await
    }

    /// [`RunningMaster::start`] with the service configured.
    pub async fn start_with(
        run: Run,
        listen: SocketAddr,
        config: ServiceConfig,
    ) -> std::io::Result<RunningMaster> {
        if let Some(tls) = &config.tls {
            // Parse the certificate and key now, so a bad file is an error at start-up rather
            // than a server that silently never comes up.
            let identity = tonic::transport::Identity::from_pem(&tls.cert_pem, &tls.key_pem);
            tonic::transport::Server::builder()
                .tls_config(tonic::transport::ServerTlsConfig::new().identity(identity))
                .map_err(|e| {
                    let why =
                        std::error::Error::source(&e).map_or(e.to_string(), |s| s.to_string());
                    std::io::Error::new(
                        std::io::ErrorKind::InvalidInput,
                        format!("TLS certificate or key: {why}"),
                    )
                })?;
        }
        let addr_file: PathBuf = master_addr_path(run.run_dir());
        let listener = TcpListener::bind(listen).await?;
        let addr = listener.local_addr()?;
        std::fs::write(&addr_file, format!("{addr}\n"))?;
        let (handle, released) = MasterHandle::with_release_signal(run);
        let (tx, rx) = oneshot::channel::<()>();
        let grace = config.shutdown_grace;
        let server = tokio::spawn(serve(listener, handle.clone(), config, async {
            let _ = rx.await;
        }));
        Ok(RunningMaster {
            handle,
            addr,
            shutdown: Some(tx),
            server,
            grace,
            released,
        })
    }

    /// `http://ADDR`, for clients.
    pub fn url(&self) -> String {
        format!("http://{}", self.addr)
    }

    /// Stops serving and waits for the server to end: open calls get the shutdown grace to
    /// finish, then their connections are dropped. Everything a resume needs is on disk:
    /// checkpoints are written as each generation finishes.
    pub async fn stop(self) -> Result<(), tonic::transport::Error> {
        let RunningMaster {
            handle,
            shutdown,
            mut server,
            grace,
            released,
            ..
        } = self;
        handle.close();
        if let Some(tx) = shutdown {
            let _ = tx.send(());
        }
        let served = match tokio::time::timeout(grace, &mut server).await {
            Ok(Ok(result)) => result,
            Ok(Err(join)) => panic!("the gRPC server task panicked: {join}"),
            Err(_) => {
                tracing::warn!(
                    "connections still open {} s after shutdown began: dropping them",
                    grace.as_secs_f64()
                );
                server.abort();
                Ok(())
            }
        };
        // The server can end a moment before the tasks it spawned (a session's, a watcher's)
        // drop their handles: wait for the run itself to be dropped, so that a resume right
        // after `stop` finds the run directory unlocked.
        drop(handle);
        if tokio::time::timeout(grace, released).await.is_err() {
            tracing::warn!(
                "the run is still held {} s after the server stopped: its directory stays \
                 locked until whoever holds a handle to it lets go",
                grace.as_secs_f64()
            );
        }
        served
    }
}
