//! `kinevo master`: the evolution master alone, serving workers over gRPC until the run ends.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context;
use kinevo_master::RunningMaster;

use kinevo_master::Start;

use super::start::{Overrides, ServiceArgs, requested_experiment, save_on_stop, start};
use super::terminate;

#[derive(Debug, clap::Args)]
pub struct MasterArgs {
    /// Experiment: a preset name (see experiments/) or a TOML file. With --resume it may be left
    /// out: the run directory keeps a copy.
    #[arg(long, short = 'e')]
    pub experiment: Option<String>,
    #[command(flatten)]
    pub overrides: Overrides,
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

pub async fn master(args: MasterArgs) -> anyhow::Result<ExitCode> {
    let options = args.service.options()?;
    // Every file is read before the run directory is touched: a typo costs nothing.
    let config = args.service.service_config(kinevo_master::ServiceConfig {
        token: args.security.token()?,
        tls: args.security.tls()?,
        ..Default::default()
    })?;
    let how = match (&args.experiment, args.resume) {
        (Some(name_or_file), false) => {
            let (experiment, dir) = requested_experiment(name_or_file, &args.overrides)?;
            Start::New { experiment, dir }
        }
        // A preset name or a file, as for a new run; it must be the one the run started with.
        (Some(name_or_file), true) => Start::Resume {
            experiment: Some(requested_experiment(name_or_file, &args.overrides)?),
        },
        (None, true) => Start::Resume { experiment: None },
        (None, false) => anyhow::bail!(
            "no experiment: give --experiment NAME|FILE for a new run, or --resume to continue the one in {}",
            args.run_dir.display()
        ),
    };
    args.service.open_metrics()?;
    // A port in use fails the start now, not after the teaching. The port is bound for good
    // when the run is open; one taken in between still fails there.
    std::net::TcpListener::bind(args.listen).map_err(|e| listen_error(args.listen, &e))?;
    let run = start(how, &args.run_dir, options).await?;
    serve_until_done(run, args.listen, &args.service, config).await
}

/// A `--listen` address that cannot be served, as the user reads it.
fn listen_error(listen: SocketAddr, e: &std::io::Error) -> anyhow::Error {
    anyhow::anyhow!("cannot serve on {listen}: {e}; pick a free port with --listen")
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
    // A TLS file that does not parse fails here too, so the message does not blame the port.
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
    tokio::select! {
        () = master.handle.finished() => {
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
