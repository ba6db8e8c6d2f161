//! Alternating teaching and evolution (thesis ch. 5, `[evolution] alternate`): a teaching phase
//! between two generations. The best individual is watched on fresh placements; the sub-task it
//! fails first is named from its components ([`SubTask::weakest`]); the teacher corrects it
//! there while its network acts ([`demonstrate_correcting`]); and Levenberg–Marquardt re-fits the
//! kinesthetic weights, from those in force, on the experiment's demonstrations and every
//! correction so far. Only the kinesthetic weights change: the genotypes evolution holds stay
//! as they are and go on evolving on the re-taught network.
//!
//! Everything is seeded by (experiment seed, generation), so a phase gives the same weights
//! however often it is run — a master that crashed during one runs it again on resume.

use serde::{Deserialize, Serialize};

use crate::components::{Component, FitnessComponents};
use crate::demonstration::DEMONSTRATION_ATTEMPTS;
use crate::demonstration::demonstrate_correcting;
use crate::experiment::{Experiment, TaskKind};
use crate::network::{Network, NetworkShape};
use crate::placement::placement_seed;
use crate::teaching::{Summary, TeachingError, demonstration_set};
use crate::training::{Dataset, levenberg_marquardt, mse};
use crate::trial::run_trial;

/// The parts of a task, in the order the robot does them.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SubTask {
    Reach,
    Grasp,
    Lift,
    Carry,
    PutDown,
}

/// A sub-task counts as done when at least this share of the watched trials did it.
pub const PASS_SHARE: f64 = 0.5;

impl SubTask {
    /// The sub-tasks of a task, in order.
    pub fn of(kind: TaskKind) -> &'static [SubTask] {
        use SubTask::*;
        match kind {
            TaskKind::Reach => &[Reach],
            TaskKind::Grasp => &[Reach, Grasp, Lift],
            TaskKind::Move => &[Reach, Grasp, Lift, Carry, PutDown],
        }
    }

    pub const fn name(self) -> &'static str {
        match self {
            SubTask::Reach => "reach",
            SubTask::Grasp => "grasp",
            SubTask::Lift => "lift",
            SubTask::Carry => "carry",
            SubTask::PutDown => "put_down",
        }
    }

    /// Whether one trial did this sub-task, judged from its components: reach — the palm touched
    /// the ball (`touch` > 0); grasp — fingertips held it for a good part of the trial (`grasp`
    /// ≥ 0.1); lift — it was held when the table went away (`grasp_succ` > 0); carry — it came
    /// near the goal (`move` ≥ 0.5, within about 17 cm on average); put down — it ended at the
    /// goal (`move` ≥ 0.8, the aim of the move task).
    pub fn done(self, c: &FitnessComponents) -> bool {
        match self {
            SubTask::Reach => c.get(Component::Touch) > 0.0,
            SubTask::Grasp => c.get(Component::Grasp) >= 0.1,
            SubTask::Lift => c.get(Component::GraspSucc) > 0.0,
            SubTask::Carry => c.get(Component::Move) >= 0.5,
            SubTask::PutDown => c.get(Component::Move) >= 0.8,
        }
    }

    /// The sub-task to teach after watching `trials`: the first, in the task's order, that fewer
    /// than [`PASS_SHARE`] of them did — a robot that cannot grasp is not taught to carry — or
    /// the last one when it does them all.
    pub fn weakest(kind: TaskKind, trials: &[FitnessComponents]) -> SubTask {
        let order = SubTask::of(kind);
        let n = trials.len().max(1) as f64;
        order
            .iter()
            .copied()
            .find(|s| (trials.iter().filter(|c| s.done(c)).count() as f64) < PASS_SHARE * n)
            .unwrap_or(order[order.len() - 1])
    }

    /// The teacher's phase (index into [`crate::phase::Phase::ALL`]) where this sub-task begins:
    /// where a correcting teacher takes over.
    pub const fn first_phase(self) -> usize {
        match self {
            SubTask::Reach => 0,   // approach
            SubTask::Grasp => 1,   // close
            SubTask::Lift => 2,    // lift
            SubTask::Carry => 3,   // carry
            SubTask::PutDown => 4, // lower
        }
    }
}

impl std::fmt::Display for SubTask {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// One teaching phase, as the run keeps it: enough to repeat it exactly, and what it did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Reteaching {
    /// The phase came before this generation was evaluated.
    pub generation: u32,
    /// The genes of the individual watched and corrected (the best of the generation before).
    pub genes: Vec<u8>,
    /// Mean components of the watched trials, in [`Component::ALL`] order.
    pub watched: Vec<f64>,
    /// Fresh placements watched, and how many of them held the ball (`grasp_succ` > 0).
    pub watched_trials: u32,
    pub watched_held: u32,
    /// The sub-task taught: the first it failed.
    pub subtask: SubTask,
    /// Corrected demonstrations that did the task and were added, and how many were tried.
    pub demonstrations: u32,
    pub tried: u32,
    /// Training pairs of the re-fit: the experiment's demonstrations and every correction so far.
    pub pairs: usize,
    /// MSE on those pairs with the weights in force before the phase, and after the re-fit.
    pub mse_before: f64,
    pub mse_after: f64,
    /// The kinesthetic weights from this phase on.
    pub kinesthetic_weights: Vec<f64>,
}

/// Seed of placement `index` of the teaching phase before `generation`: a stream apart from every
/// generation's, the demonstrations' and the held-out evaluations'.
fn phase_seed(seed: u64, generation: u32, index: u32) -> u64 {
    placement_seed(placement_seed(seed, u32::MAX - 2, generation), 0, index)
}

/// The teaching phase before `generation`: watch `genes` on `watch` fresh placements with the
/// kinesthetic weights now in force (the last of `earlier`'s, or `initial`'s), correct the
/// weakest sub-task on up to 3 × `demonstrations` more until that many did the task, and re-fit.
/// `earlier` are the run's phases so far, oldest first: their corrections are part of the
/// training set and are rebuilt from their records (they are deterministic).
pub fn reteach(
    experiment: &Experiment,
    initial: &[f64],
    earlier: &[Reteaching],
    generation: u32,
    genes: &[u8],
) -> Result<Reteaching, TeachingError> {
    let Some(config) = experiment.evolution.alternate.as_ref() else {
        return Err(TeachingError::NotAlternating {
            experiment: experiment.name.clone(),
        });
    };
    let shape = NetworkShape::of(experiment);
    let mut data = demonstration_set(experiment, |_| {})?.data;
    let mut in_force = initial;
    for phase in earlier {
        corrections(experiment, &shape, in_force, phase, &mut data);
        in_force = &phase.kinesthetic_weights;
    }
    let network = |kinesthetic: &[f64], genes: &[u8]| {
        Network::from_genes(shape, kinesthetic.to_vec(), genes).map_err(|e| {
            TeachingError::Invalid {
                experiment: experiment.name.clone(),
                message: e.to_string(),
            }
        })
    };
    let watching = network(in_force, genes)?;
    let mut watched = Summary::default();
    let trials: Vec<FitnessComponents> = (0..config.watch)
        .map(|k| {
            let outcome = run_trial(
                experiment,
                &mut watching.clone(),
                phase_seed(experiment.seed, generation, k),
            );
            watched.add(&outcome.components);
            outcome.components
        })
        .collect();
    let subtask = SubTask::weakest(experiment.task.kind, &trials);
    let mut phase = Reteaching {
        generation,
        genes: genes.to_vec(),
        watched: watched.means().as_slice().to_vec(),
        watched_trials: watched.trials,
        watched_held: watched.held,
        subtask,
        demonstrations: 0,
        tried: 0,
        pairs: 0,
        mse_before: 0.0,
        mse_after: 0.0,
        kinesthetic_weights: Vec::new(),
    };
    let (added, tried) = corrections(experiment, &shape, in_force, &phase, &mut data);
    phase.demonstrations = added;
    phase.tried = tried;
    phase.pairs = data.len();
    // The taught network: the kinesthetic group alone, as teaching fits it.
    let mut taught = Network::new(shape, in_force.to_vec(), vec![0.0; shape.genetic_weights()])
        .map_err(|e| TeachingError::Invalid {
            experiment: experiment.name.clone(),
            message: e.to_string(),
        })?;
    phase.mse_before = mse(&mut taught, &data);
    let fit = levenberg_marquardt(
        &mut taught,
        &data,
        config.iterations,
        experiment.teaching.tolerance,
        |_, _, _| {},
    );
    phase.mse_after = fit.mse.last().copied().unwrap_or(phase.mse_before);
    phase.kinesthetic_weights = taught.kinesthetic().to_vec();
    Ok(phase)
}

/// The corrected demonstrations of `phase` (its genes acting with the weights `in_force`, its
/// sub-task taken over), added to `data`: those that did the task, tried until
/// `alternate.demonstrations` did or three times that many were tried. Returns (added, tried).
fn corrections(
    experiment: &Experiment,
    shape: &NetworkShape,
    in_force: &[f64],
    phase: &Reteaching,
    data: &mut Dataset,
) -> (u32, u32) {
    let config = experiment
        .evolution
        .alternate
        .as_ref()
        .expect("only alternating experiments have teaching phases");
    let Ok(network) = Network::from_genes(*shape, in_force.to_vec(), &phase.genes) else {
        return (0, 0);
    };
    let tau = experiment.teaching.anticipation(experiment.task.kind) as usize;
    let wanted = config.demonstrations;
    let (mut added, mut tried) = (0u32, 0u32);
    while added < wanted && tried < wanted.saturating_mul(DEMONSTRATION_ATTEMPTS) {
        // Placements after the watched ones.
        let seed = phase_seed(experiment.seed, phase.generation, config.watch + tried);
        let demo = demonstrate_correcting(
            experiment,
            seed,
            &mut network.clone(),
            phase.subtask.first_phase(),
        );
        if demo.succeeded {
            data.add(
                &demo,
                tau,
                shape.phase_units,
                experiment.network.arm_offset,
                shape.finger_input,
                shape.clock_input.then(|| experiment.task.steps()),
            );
            added += 1;
        }
        tried += 1;
    }
    (added, tried)
}
