//! Starting a master: open (or resume) the run in its directory, bind the port, serve. Shared
//! by `kinevo master`, `kinevo run` and the benchmarks, so they all take the same path.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;

use kinevo_sim::Experiment;
use tokio::net::TcpListener;
use tokio::sync::oneshot;
use tokio::task::JoinHandle;

use crate::error::RunError;
use crate::run::{ResumeReport, Run, RunOptions, check_experiment};
use crate::run_dir::{load_teaching, stored_experiment, stored_teaching};
use crate::service::{MasterHandle, ServiceConfig, serve};

/// Opens the run in `run_dir`: a new one from `experiment_file`, or with `resume` the newest
/// valid checkpoint (of `experiment_file`, or of the copy in the run directory when none is
/// given).
pub fn open_run(
    experiment_file: Option<&Path>,
    run_dir: &Path,
    resume: bool,
    options: RunOptions,
) -> Result<(Run, Option<ResumeReport>), RunError> {
    let (experiment, teaching) = match experiment_file {
        Some(path) => {
            let experiment = Experiment::load(path)?;
            // The formula first: it is the likeliest mistake and needs no other file.
            check_experiment(&experiment)?;
            let dir = path.parent().unwrap_or(Path::new("."));
            let teaching = if resume {
                // The run keeps its own copy of the teaching file: resume uses exactly that.
                match stored_teaching(run_dir, &experiment)? {
                    Some(t) => Some(t),
                    None => load_teaching(&experiment, dir)?,
                }
            } else {
                load_teaching(&experiment, dir)?
            };
            (experiment, teaching)
        }
        None if resume => {
            let experiment = stored_experiment(run_dir)?;
            let teaching = stored_teaching(run_dir, &experiment)?;
            (experiment, teaching)
        }
        None => {
            return Err(RunError::NothingToResume {
                dir: run_dir.to_owned(),
            });
        }
    };
    if resume {
        let (run, report) = Run::resume(experiment, teaching, run_dir, options)?;
        Ok((run, Some(report)))
    } else {
        Ok((Run::create(experiment, teaching, run_dir, options)?, None))
    }
}

/// A master serving on a port.
#[derive(Debug)]
pub struct RunningMaster {
    pub handle: MasterHandle,
    pub addr: SocketAddr,
    shutdown: Option<oneshot::Sender<()>>,
    server: JoinHandle<Result<(), tonic::transport::Error>>,
    grace: Duration,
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
        let addr_file: PathBuf = run.run_dir().join("master.addr");
        let listener = TcpListener::bind(listen).await?;
        let addr = listener.local_addr()?;
        std::fs::write(&addr_file, format!("{addr}\n"))?;
        let handle = MasterHandle::new(run);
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
        })
    }

    /// `http://ADDR`, for clients.
    pub fn url(&self) -> String {
        format!("http://{}", self.addr)
    }

    /// Stops serving and waits for the server to end: open calls get the shutdown grace to
    /// finish, then their connections are dropped. Everything a resume needs is on disk:
    /// checkpoints are written as each generation finishes.
    pub async fn stop(mut self) -> Result<(), tonic::transport::Error> {
        self.handle.close();
        if let Some(tx) = self.shutdown.take() {
            let _ = tx.send(());
        }
        match tokio::time::timeout(self.grace, &mut self.server).await {
            Ok(Ok(result)) => result,
            Ok(Err(join)) => panic!("the gRPC server task panicked: {join}"),
            Err(_) => {
                tracing::warn!(
                    "connections still open {} s after shutdown began: dropping them",
                    self.grace.as_secs_f64()
                );
                self.server.abort();
                Ok(())
            }
        }
    }
}
