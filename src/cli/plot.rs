//! `kinevo plot`: the thesis' fitness figure of a run's history ([`crate::figures`]).

use std::path::PathBuf;
use std::process::ExitCode;

use kinevo_master::history::read_history_file;
use kinevo_master::run_dir::fitness_plot_path;

use crate::figures::draw_history;
use crate::output::say;

#[derive(Debug, clap::Args)]
pub struct PlotArgs {
    /// The run directory.
    #[arg(long)]
    pub run_dir: PathBuf,
    /// Output file, SVG or PNG by its extension (default RUN_DIR/fitness.svg).
    #[arg(long, short = 'o')]
    pub out: Option<PathBuf>,
}

pub fn run(args: PlotArgs) -> anyhow::Result<ExitCode> {
    let history = read_history_file(&kinevo_master::run_dir::history_path(&args.run_dir))?;
    anyhow::ensure!(
        !history.is_empty(),
        "{} has no finished generation yet",
        args.run_dir.display()
    );
    let out = args.out.unwrap_or_else(|| fitness_plot_path(&args.run_dir));
    draw_history(&history, &out)?;
    say!("{}: {} generations", out.display(), history.len());
    Ok(ExitCode::SUCCESS)
}
