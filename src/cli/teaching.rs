//! Kinesthetic teaching as the commands run it: on a blocking thread, with its progress logged
//! and the figures a researcher checks printed; and the teacher of alternating runs.

use std::time::Instant;

use anyhow::Context;
use kinevo_master::run::TeachingRequest;
use kinevo_sim::Experiment;
use kinevo_sim::experiment::Fitter;
use kinevo_sim::teaching::{Taught, TeachingProgress, teach};

use crate::output::say;

/// Teaches on a blocking thread (see [`teach_blocking`]).
pub async fn teach_now(experiment: Experiment) -> anyhow::Result<Taught> {
    tokio::task::spawn_blocking(move || teach_blocking(&experiment))
        .await
        .context("teaching panicked")?
}

/// Teaches, logging progress; prints the figures a researcher checks.
pub fn teach_blocking(experiment: &Experiment) -> anyhow::Result<Taught> {
    let name = experiment.name.clone();
    let fitter = experiment.teaching.fitter;
    // With `grip_weight` a grip state's label enters the fit several times: the round's count is
    // then of pairs, not of states.
    let added = match experiment.teaching.dagger.as_ref().map(|d| d.grip_weight()) {
        Some(k) if k > 1 => format!("pairs from the teacher's labels (a grip state's {k} times)"),
        _ => "states labelled by the teacher".to_string(),
    };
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
        TeachingProgress::Fitting { jacobian } => match fitter {
            Fitter::LevenbergMarquardt => tracing::info!(
                "Levenberg–Marquardt: Jacobian {} × {}",
                jacobian[0],
                jacobian[1]
            ),
            Fitter::Adam => {
                tracing::info!("Adam: {} residuals, {} weights", jacobian[0], jacobian[1])
            }
        },
        TeachingProgress::Iteration {
            iteration,
            mse,
            lambda,
        } => match fitter {
            Fitter::LevenbergMarquardt => {
                tracing::info!("iteration {iteration}: MSE {mse:.3e}, λ {lambda:.0e}")
            }
            // An epoch is quick and there are a thousand: every hundredth is enough to follow.
            Fitter::Adam if iteration % 100 == 0 => {
                tracing::info!("epoch {iteration}: MSE {mse:.3e}, step size {lambda:.0e}")
            }
            Fitter::Adam => {}
        },
        TeachingProgress::Round {
            round,
            of,
            record,
            closed_loop,
        } => {
            say!(
                "DAgger round {round}/{of}: {} {added}, {} pairs, MSE {:.3e}; \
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
    if let Some(round) = file.kept_round {
        say!(
            "kept round {round}'s network: it held the most balls of the rounds on the fresh placements"
        );
    }
    let [rows, cols] = file.jacobian_shape;
    let steps = file.mse_per_iteration.len() - 1;
    let method = match fitter {
        Fitter::LevenbergMarquardt => format!("Jacobian {rows} × {cols}, {steps} iterations"),
        Fitter::Adam => format!("Adam on {cols} weights, {steps} epochs"),
    };
    // The first fit's error is on the demonstrations alone; after DAgger the network kept was
    // re-fitted on every pair so far, and that error is the one it carries.
    let kept = file
        .kept_round
        .map_or(file.dagger_rounds.len(), |r| r as usize);
    let refit = match kept.checked_sub(1).and_then(|i| file.dagger_rounds.get(i)) {
        Some(round) => format!(
            ", round {kept}'s re-fit MSE {:.3e} on {} pairs",
            round.mse_per_iteration.last().copied().unwrap_or(f64::NAN),
            round.pairs
        ),
        None => String::new(),
    };
    say!(
        "{name}: taught from {} pairs, {}, MSE {:.3e} → {:.3e}{refit}, {:.1} s",
        file.dataset_pairs,
        method,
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
