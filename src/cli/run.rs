//! `kinevo run`: a master and its workers in one process, over loopback gRPC — the main job on
//! one machine, and each seed of `kinevo sweep`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use super::local::{Ended, run_locally, stop_on_signal, summarise};
use kinevo_master::Start;

use super::start::{Overrides, ServiceArgs, requested_experiment, start};
use crate::output::say;

#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// Experiment: a preset name (see experiments/) or a TOML file. The default, kinevo's grasp,
    /// is taught with DAgger and a wider network (README); the thesis' is grasp-combined-small.
    #[arg(long, short = 'e', default_value = "grasp-dagger-adam")]
    pub experiment: String,
    #[command(flatten)]
    pub overrides: Overrides,
    /// Worker threads simulating trials (default: every core).
    #[arg(long, short = 'w', value_parser = super::at_least_one)]
    pub workers: Option<usize>,
    /// Run directory (default runs/NAME-UNIXTIME).
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// Continue the run in --run-dir from its newest valid checkpoint.
    #[arg(long, requires = "run_dir", conflicts_with_all = ["generations", "seed"])]
    pub resume: bool,
    #[command(flatten)]
    pub service: ServiceArgs,
}

pub async fn run(args: RunArgs) -> anyhow::Result<ExitCode> {
    let options = args.service.options()?;
    let run = if args.resume {
        let dir = args
            .run_dir
            .clone()
            .expect("clap requires --run-dir with --resume");
        args.service.open_metrics()?;
        start(Start::Resume { experiment: None }, &dir, options).await?
    } else {
        // The experiment first, as `master` and `sweep` do: a typo is the likelier mistake.
        let (experiment, dir) = requested_experiment(&args.experiment, &args.overrides)?;
        let run_dir = args
            .run_dir
            .clone()
            .unwrap_or_else(|| default_run_dir(&experiment.name));
        args.service.open_metrics()?;
        start(Start::New { experiment, dir }, &run_dir, options).await?
    };
    let workers = args.workers.unwrap_or_else(super::default_threads);
    let dir = run.run_dir().to_owned();
    let name = run.experiment().name.clone();
    match run_locally(run, workers, &args.service).await? {
        Ended::Stopped {
            signal,
            generations,
            code,
        } => {
            say!("{signal}: stopped after {generations} generations; continue with:");
            say!("  kinevo run --resume --run-dir {}", dir.display());
            Ok(code)
        }
        Ended::Finished { history } => {
            let _stop = stop_on_signal("the run had finished; its files are complete".into());
            summarise(&name, &dir, &history);
            say!("run directory: {}", dir.display());
            say!("  history.jsonl   one JSON line per generation (every component of every trial)");
            say!(
                "  checkpoints/    continue with: kinevo run --resume --run-dir {}",
                dir.display()
            );
            Ok(ExitCode::SUCCESS)
        }
    }
}

fn default_run_dir(name: &str) -> PathBuf {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    Path::new("runs").join(format!("{name}-{secs}"))
}
