//! `kinevo teach`: the kinesthetic phase alone — a teaching file, the figures of the fit, and replay
//! pages of the demonstrations and of the taught network.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use kinevo_sim::teaching::evaluate_network;

use super::teaching::teach_now;
use crate::output::say;
use crate::viewer::pages::{demonstrations_page, taught_page};

#[derive(Debug, clap::Args)]
pub struct TeachArgs {
    /// Experiment: a preset name or a TOML file.
    #[arg(long, short = 'e')]
    pub experiment: String,
    /// Where to write the teaching file (JSON).
    #[arg(long, short = 'o')]
    pub out: PathBuf,
    /// Then try the taught network alone on this many fresh placements, against a zero-weight
    /// network (0 to skip).
    #[arg(long, default_value_t = 20)]
    pub evaluate: u32,
    /// Also write web pages to this folder that animate in 3-D every demonstration, as the
    /// teacher moved the arm, and the taught network alone on the `--evaluate` fresh placements
    /// (one self-contained HTML file each).
    #[arg(long, value_name = "DIR")]
    pub replay_html: Option<PathBuf>,
    /// Replace the experiment's seed (the demonstrations' placements, the fit's initial weights,
    /// the DAgger rollouts and the fresh placements of the scores).
    #[arg(long)]
    pub seed: Option<u64>,
}

pub async fn run(args: TeachArgs) -> anyhow::Result<ExitCode> {
    let (mut experiment, _) = super::presets::resolve(&args.experiment)?;
    if let Some(seed) = args.seed {
        experiment.seed = seed;
    }
    let taught = teach_now(experiment.clone()).await?;
    let file = &taught.file;
    file.save(&args.out)
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    say!("teaching file: {}", args.out.display());
    if let Some(dir) = &args.replay_html {
        let tried = taught.demonstrations.trials + taught.failed;
        let (experiment, dir) = (experiment.clone(), dir.clone());
        let page =
            tokio::task::spawn_blocking(move || demonstrations_page(&experiment, tried, &dir))
                .await
                .context("recording the demonstrations panicked")??;
        say!(
            "replay page of the {tried} demonstrations: {}",
            page.display()
        );
    }
    if args.evaluate > 0 {
        let n = args.evaluate;
        let weights = file.kinesthetic_weights.clone();
        if let Some(dir) = &args.replay_html {
            let (experiment, dir, weights) = (experiment.clone(), dir.clone(), weights.clone());
            let page =
                tokio::task::spawn_blocking(move || taught_page(&experiment, &weights, n, &dir))
                    .await
                    .context("recording the taught network panicked")??;
            say!(
                "replay page of the taught network on {n} fresh placements: {}",
                page.display()
            );
        }
        let (taught, zero) = tokio::task::spawn_blocking(move || {
            let zero = vec![0.0; weights.len()];
            (
                evaluate_network(&experiment, &weights, n, super::default_threads()),
                evaluate_network(&experiment, &zero, n, super::default_threads()),
            )
        })
        .await
        .context("evaluation panicked")?;
        say!("taught network, {n} fresh placements: {}", taught.line());
        say!("zero-weight network, {n} fresh placements: {}", zero.line());
    }
    Ok(ExitCode::SUCCESS)
}
