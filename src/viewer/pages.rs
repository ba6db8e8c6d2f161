//! Replay pages of teaching: the teacher's demonstrations, and the taught network alone on the
//! fresh placements `kinevo teach` scores it on, each trial recorded from the scene.

use std::path::{Path, PathBuf};

use anyhow::Context;
use kinevo_sim::Experiment;
use kinevo_sim::demonstration::demonstrate_observed;
use kinevo_sim::network::{ARM_OUTPUTS, Network};
use kinevo_sim::teaching::evaluation_seed;
use kinevo_sim::trial::run_trial_observed;

use super::{Recorder, Replay};

/// Demonstrations `0..tried` of `experiment` (the ones teaching ran: they are the same on every
/// run) recorded from the scene, as one page in `dir`.
pub fn demonstrations_page(
    experiment: &Experiment,
    tried: u32,
    dir: &Path,
) -> anyhow::Result<PathBuf> {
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
pub fn taught_page(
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
