//! `kinevo teach`: the kinesthetic phase alone, and teaching on demand for combined runs.

use crate::output::say;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use kinevo_sim::Experiment;
use kinevo_sim::teaching::{Taught, TeachingFile, TeachingProgress, evaluate_network, teach};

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
}

pub async fn run(args: TeachArgs) -> anyhow::Result<ExitCode> {
    let (experiment, _) = super::presets::resolve(&args.experiment)?;
    let file = teach_now(experiment.clone()).await?;
    file.save(&args.out)
        .with_context(|| format!("cannot write {}", args.out.display()))?;
    say!("teaching file: {}", args.out.display());
    if args.evaluate > 0 {
        let n = args.evaluate;
        let weights = file.kinesthetic_weights.clone();
        let (taught, zero) = tokio::task::spawn_blocking(move || {
            let zero = vec![0.0; weights.len()];
            (
                evaluate_network(&experiment, &weights, n),
                evaluate_network(&experiment, &zero, n),
            )
        })
        .await
        .context("evaluation panicked")?;
        say!("taught network, {n} fresh placements: {}", taught.line());
        say!("zero-weight network, {n} fresh placements: {}", zero.line());
    }
    Ok(ExitCode::SUCCESS)
}

/// Teaches on a blocking thread (see [`teach_blocking`]).
pub async fn teach_now(experiment: Experiment) -> anyhow::Result<TeachingFile> {
    tokio::task::spawn_blocking(move || teach_blocking(&experiment))
        .await
        .context("teaching panicked")?
}

/// Teaches, logging progress; prints the figures a researcher checks.
pub fn teach_blocking(experiment: &Experiment) -> anyhow::Result<TeachingFile> {
    let name = experiment.name.clone();
    let started = Instant::now();
    let Taught {
        file,
        demonstrations,
        failed,
    } = teach(experiment, |p| match p {
        TeachingProgress::Demonstration {
            index,
            fitted,
            of,
            succeeded,
        } => {
            if succeeded {
                tracing::info!(
                    "demonstration {} succeeded ({fitted}/{of} to fit)",
                    index + 1
                );
            } else {
                tracing::info!("demonstration {} did not do the task; left out", index + 1);
            }
        }
        TeachingProgress::Fitting { jacobian } => {
            tracing::info!(
                "Levenberg–Marquardt: Jacobian {} × {}",
                jacobian[0],
                jacobian[1]
            );
        }
        TeachingProgress::Iteration {
            iteration,
            mse,
            lambda,
        } => {
            tracing::info!("iteration {iteration}: MSE {mse:.3e}, λ {lambda:.0e}");
        }
    })?;
    say!(
        "demonstrations ({} fitted; {failed} failed and were left out): {}",
        demonstrations.trials,
        demonstrations.line()
    );
    let [rows, cols] = file.jacobian_shape;
    say!(
        "{name}: taught from {} pairs, Jacobian {rows} × {cols}, {} iterations, MSE {:.3e} → {:.3e}, {:.1} s",
        file.dataset_pairs,
        file.mse_per_iteration.len() - 1,
        file.mse_per_iteration[0],
        file.mse_per_iteration.last().copied().unwrap_or(f64::NAN),
        started.elapsed().as_secs_f64()
    );
    Ok(file)
}
