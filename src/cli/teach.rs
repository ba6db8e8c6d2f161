//! `kinevo teach`: the kinesthetic phase alone, and teaching on demand for combined runs.

use crate::output::say;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use kinevo_sim::Experiment;
use kinevo_sim::experiment::Mode;
use kinevo_sim::teaching::{TeachingFile, TeachingProgress, teach};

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
    file.save(&args.out).with_context(|| format!("cannot write {}", args.out.display()))?;
    say!("teaching file: {}", args.out.display());
    if args.evaluate > 0 {
        let n = args.evaluate;
        let weights = file.kinesthetic_weights.clone();
        tokio::task::spawn_blocking(move || evaluate(&experiment, &weights, n))
            .await
            .context("evaluation panicked")?;
    }
    Ok(ExitCode::SUCCESS)
}

/// The taught network alone against a zero-weight one, on fresh placements (seeds no
/// demonstration and no generation uses).
fn evaluate(experiment: &Experiment, kinesthetic: &[f64], trials: u32) {
    use kinevo_sim::components::Component;
    use kinevo_sim::network::Network;
    use kinevo_sim::trial::run_trial;
    let shape = kinevo_sim::NetworkShape::of(experiment);
    for (label, weights) in [("taught", kinesthetic.to_vec()), ("zero-weight", vec![0.0; kinesthetic.len()])] {
        let mut network = Network::new(shape, weights, vec![0.0; shape.genetic_weights()]).expect("teaching fits its shape");
        let (mut dist, mut touched, mut held) = (0.0, 0u32, 0u32);
        for i in 0..trials {
            let seed = kinevo_sim::placement::placement_seed(experiment.seed, u32::MAX - 1, i);
            let c = run_trial(experiment, &mut network, seed).components;
            dist += c.get(Component::Dist);
            touched += u32::from(c.get(Component::Touch) > 0.0);
            held += u32::from(c.get(Component::GraspSucc) > 0.0);
        }
        say!(
            "{label:>11} network on {trials} fresh placements: mean dist {:.3}, touched the ball in {touched}/{trials}, held it in {held}/{trials}",
            dist / f64::from(trials)
        );
    }
}

/// Teaches on blocking threads, logging progress; prints the figures a researcher checks.
pub async fn teach_now(experiment: Experiment) -> anyhow::Result<TeachingFile> {
    let name = experiment.name.clone();
    let started = Instant::now();
    let file = tokio::task::spawn_blocking(move || {
        teach(&experiment, |p| match p {
            TeachingProgress::Demonstration { index, of, succeeded } => {
                tracing::info!("demonstration {}/{of}{}", index + 1, if succeeded { "" } else { " (the teacher missed)" });
            }
            TeachingProgress::Fitting { jacobian } => {
                tracing::info!("Levenberg–Marquardt: Jacobian {} × {}", jacobian[0], jacobian[1]);
            }
            TeachingProgress::Iteration { iteration, mse, lambda } => {
                tracing::info!("iteration {iteration}: MSE {mse:.3e}, λ {lambda:.0e}");
            }
        })
    })
    .await
    .context("teaching panicked")?;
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

/// The teaching a run needs: the experiment's teaching file if it names one, none in pure mode,
/// otherwise taught now (the run keeps it as RUN_DIR/teaching.json).
pub async fn teaching_for(experiment: &Experiment, experiment_dir: &Path) -> anyhow::Result<Option<TeachingFile>> {
    if experiment.evolution.mode == Mode::Pure || experiment.teaching.file.is_some() {
        return Ok(kinevo_master::run::load_teaching(experiment, experiment_dir)?);
    }
    tracing::info!("{} names no teaching file: teaching first", experiment.name);
    Ok(Some(teach_now(experiment.clone()).await?))
}
