//! The commands of `kinevo`, one file each (`bench`, `evaluate`, `master`, `plot`, `replay`,
//! `report`, `rescore`, `run`, `stats`, `sweep`, `teach`, `worker`): each parses its arguments,
//! calls the libraries and prints. No command imports another; what several share is in
//! `start` (starting or resuming a run), `local` (a run in one process), `teaching`, `presets`
//! and `security`.

mod bench;
mod evaluate;
mod local;
mod master;
mod plot;
mod presets;
mod replay;
mod report;
mod rescore;
mod run;
mod security;
mod start;
mod stats;
mod sweep;
mod teach;
mod teaching;
mod worker;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

use crate::logging::LogArgs;

/// Kinesthetic teaching and evolution of an iCub-like reach/grasp controller, as a distributed
/// master/worker service.
#[derive(Debug, Parser)]
#[command(name = "kinevo", version = BUILD, about, propagate_version = true)]
pub struct Cli {
    #[command(flatten)]
    pub log: LogArgs,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// The evolution master: holds the population and hands jobs to workers over gRPC.
    Master(master::MasterArgs),
    /// A stateless worker: leases jobs from a master and simulates them.
    Worker(worker::WorkerArgs),
    /// The main job on this machine: a master and workers in one process, over loopback gRPC.
    Run(run::RunArgs),
    /// One experiment over several seeds, one run after another in DIR/seed-K; repeat it to resume.
    Sweep(sweep::SweepArgs),
    /// Kinesthetic teaching alone: demonstrations and Levenberg–Marquardt, to a teaching file.
    Teach(teach::TeachArgs),
    /// A running master's status, or its generations as they finish.
    Stats(stats::StatsArgs),
    /// Fitness per generation (best / mean / worst, trial-count rises) and component means, as SVG.
    Plot(plot::PlotArgs),
    /// Re-run one individual of one generation and write its trajectory.
    Replay(replay::ReplayArgs),
    /// One individual scored on held-out placements: mean ± sd of every component, balls held.
    Evaluate(evaluate::EvaluateArgs),
    /// Sweeps side by side: fitness bands over seeds, threshold generations, held-out success.
    Report(report::ReportArgs),
    /// A run's history under another fitness formula, from the stored components.
    Rescore(rescore::RescoreArgs),
    /// Throughput benchmarks.
    #[command(subcommand)]
    Bench(bench::BenchCommand),
}

pub async fn dispatch(command: Command) -> anyhow::Result<ExitCode> {
    match command {
        Command::Master(args) => master::master(args).await,
        Command::Worker(args) => worker::worker(args).await,
        Command::Run(args) => run::run(args).await,
        Command::Sweep(args) => sweep::run(args).await,
        Command::Teach(args) => teach::run(args).await,
        Command::Stats(args) => stats::run(args).await,
        Command::Plot(args) => plot::run(args),
        Command::Replay(args) => tokio::task::spawn_blocking(move || replay::run(args)).await?,
        Command::Evaluate(args) => tokio::task::spawn_blocking(move || evaluate::run(args)).await?,
        Command::Report(args) => tokio::task::spawn_blocking(move || report::run(args)).await?,
        Command::Rescore(args) => rescore::run(args),
        Command::Bench(args) => bench::bench(args).await,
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

/// This build, by what determines its bits (`build.rs`): version, commit, target, profile.
pub const BUILD: &str = env!("KINEVO_BUILD");

/// Parses a count that must be at least 1 (threads, workers, jobs a lease): 0 is refused rather
/// than quietly taken as 1.
pub fn at_least_one(text: &str) -> Result<usize, String> {
    match text.parse::<usize>() {
        Ok(0) => Err("0 is not allowed: give at least 1".to_owned()),
        Ok(n) => Ok(n),
        Err(e) => Err(format!("{e}: give a whole number of at least 1")),
    }
}

/// Threads a command uses by default: every core.
pub fn default_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}
