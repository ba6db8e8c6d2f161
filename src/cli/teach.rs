//! `kinevo teach`: the kinesthetic phase alone, and teaching on demand for combined runs.

use crate::output::say;
use crate::viewer::{Recorder, Replay};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use kinevo_master::run::TeachingRequest;
use kinevo_sim::Experiment;
use kinevo_sim::demonstration::demonstrate_observed;
use kinevo_sim::network::{ARM_OUTPUTS, Network};
use kinevo_sim::teaching::{Taught, TeachingProgress, evaluate_network, evaluation_seed, teach};
use kinevo_sim::trial::run_trial_observed;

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

/// Demonstrations `0..tried` of `experiment` (the ones teaching ran: they are the same on every
/// run) recorded from the scene, as one page in `dir`.
fn demonstrations_page(experiment: &Experiment, tried: u32, dir: &Path) -> anyhow::Result<PathBuf> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let mut page = Replay::new(
        format!("{}: the teacher's demonstrations", experiment.name),
        experiment,
    );
    for index in 0..tried {
        let mut recorder = None;
        let demo = demonstrate_observed(experiment, index, |v| {
            let recorder = recorder.get_or_insert_with(|| Recorder::new(v.scene, &[]));
            recorder.record(v.scene, v.inputs, &[]);
            recorder.label_step(v.phase);
        });
        let Some(recorder) = recorder else { continue };
        let outcome = if demo.succeeded {
            "did the task"
        } else {
            "failed, left out"
        };
        page.push(recorder.finish(
            format!("demonstration {index} ({outcome})"),
            &demo.components,
        ));
    }
    let path = dir.join(format!("{}-demonstrations.html", experiment.name));
    page.write(&path)?;
    Ok(path)
}

/// The taught network alone (genetic weights 0) on fresh placements `0..trials` — those
/// `kinevo teach` scores it on — recorded from the scene, as one page in `dir`.
fn taught_page(
    experiment: &Experiment,
    kinesthetic: &[f64],
    trials: u32,
    dir: &Path,
) -> anyhow::Result<PathBuf> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let shape = kinevo_sim::NetworkShape::of(experiment);
    let network = Network::new(
        shape,
        kinesthetic.to_vec(),
        vec![0.0; shape.genetic_weights()],
    )?;
    let mut page = Replay::new(
        format!("{}: the taught network alone", experiment.name),
        experiment,
    );
    let series = ["closure command".to_owned()];
    for index in 0..trials {
        let mut recorder = None;
        let outcome = run_trial_observed(
            experiment,
            &mut network.clone(),
            evaluation_seed(experiment.seed, index),
            |v| {
                let closure = v.outputs.get(ARM_OUTPUTS).copied().unwrap_or(0.0);
                recorder
                    .get_or_insert_with(|| Recorder::new(v.scene, &series))
                    .record(v.scene, v.inputs, &[closure]);
            },
        );
        let Some(recorder) = recorder else { continue };
        let held = if outcome.components.get(kinevo_sim::Component::GraspSucc) > 0.0 {
            "held the ball"
        } else {
            "did not hold it"
        };
        page.push(recorder.finish(
            format!("fresh placement {index} ({held})"),
            &outcome.components,
        ));
    }
    let path = dir.join(format!("{}-taught.html", experiment.name));
    page.write(&path)?;
    Ok(path)
}

/// Teaches on a blocking thread (see [`teach_blocking`]).
pub async fn teach_now(experiment: Experiment) -> anyhow::Result<Taught> {
    tokio::task::spawn_blocking(move || teach_blocking(&experiment))
        .await
        .context("teaching panicked")?
}

/// Teaches, logging progress; prints the figures a researcher checks.
pub fn teach_blocking(experiment: &Experiment) -> anyhow::Result<Taught> {
    let name = experiment.name.clone();
    let started = Instant::now();
    let taught = teach(experiment, |p| match p {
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
        TeachingProgress::Round {
            round,
            of,
            record,
            closed_loop,
        } => {
            say!(
                "DAgger round {round}/{of}: {} states labelled by the teacher, {} pairs, MSE {:.3e}; \
                 the network alone on {} fresh placements: touched {}/{n}, held {}/{n}, grasp {:.2}",
                record.pairs_added,
                record.pairs,
                record.mse_per_iteration.last().copied().unwrap_or(f64::NAN),
                closed_loop.trials,
                closed_loop.touched,
                closed_loop.held,
                closed_loop.means().get(kinevo_sim::Component::Grasp),
                n = closed_loop.trials,
            );
        }
    })?;
    let Taught {
        file,
        demonstrations,
        failed,
    } = &taught;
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
    Ok(taught)
}

/// The teacher of alternating runs (`[evolution] alternate`): sim-core's teaching phase, run by
/// the master's process between two generations.
pub fn teacher() -> kinevo_master::run::Teacher {
    kinevo_master::run::Teacher(std::sync::Arc::new(|r: &TeachingRequest| {
        kinevo_sim::reteaching::reteach(
            &r.experiment,
            &r.initial,
            &r.earlier,
            r.generation,
            &r.genes,
        )
        .map_err(|e| e.to_string())
    }))
}
