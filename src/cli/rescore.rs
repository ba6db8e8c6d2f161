//! `kinevo rescore`: a finished (or running) run's history under another fitness formula,
//! from the stored components, without simulating.

use crate::output::say;
use std::path::PathBuf;
use std::process::ExitCode;

use kinevo_analysis::rescore::rescore;
use kinevo_master::formula::FitnessFormula;
use kinevo_master::history::read_history_file;

#[derive(Debug, clap::Args)]
pub struct RescoreArgs {
    /// The run directory (its history.jsonl is read).
    #[arg(long)]
    pub run_dir: PathBuf,
    /// The formula to score with, e.g. "0.1*dist + 0.3*grasp + 0.6*grasp_succ".
    #[arg(long)]
    pub formula: String,
    /// One JSON object per generation instead of a table.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: RescoreArgs) -> anyhow::Result<ExitCode> {
    let formula = FitnessFormula::parse(&args.formula)?;
    let history = read_history_file(&kinevo_master::run_dir::history_path(&args.run_dir))?;
    anyhow::ensure!(
        !history.is_empty(),
        "{} has no finished generation yet",
        args.run_dir.display()
    );
    if !args.json {
        say!("formula: {formula}");
        say!(
            "{:>10} {:>12} {:>12} {:>12} {:>12}",
            "generation",
            "recorded",
            "best",
            "mean",
            "worst"
        );
    }
    for r in rescore(&history, &formula) {
        if args.json {
            let line = serde_json::json!({
                "generation": r.generation,
                "recorded_best": r.recorded_best,
                "best": r.best,
                "mean": r.mean,
                "worst": r.worst,
                "fitness": r.fitness,
            });
            say!("{line}");
        } else {
            say!(
                "{:>10} {:>12.6} {:>12.6} {:>12.6} {:>12.6}",
                r.generation,
                r.recorded_best,
                r.best,
                r.mean,
                r.worst
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}
