//! Kinesthetic teaching (`kinevo teach`): the demonstrations fitted by Levenberg–Marquardt, or
//! by Adam (`[teaching] fitter`), with DAgger's rounds when asked ([`teach`]), the teaching file it hands to combined experiments ([`TeachingFile`]), and how a
//! taught network does alone on fresh placements ([`evaluate_network`], [`Summary`]).

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::components::{Component, FitnessComponents};
use crate::demonstration::DEMONSTRATION_ATTEMPTS;
use crate::network::NetworkShape;

/// Format version of teaching files this build reads and writes.
pub const TEACHING_FORMAT: u32 = 1;

/// The result of Levenberg–Marquardt on a demonstration set.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TeachingFile {
    pub format: u32,
    /// Name of the experiment whose demonstrations were fitted.
    pub experiment: String,
    pub shape: NetworkShape,
    /// The kinesthetic group's weights, in the layout of [`NetworkShape`].
    pub kinesthetic_weights: Vec<f64>,
    /// Mean squared error after each LM iteration.
    pub mse_per_iteration: Vec<f64>,
    /// Rows × columns of the Jacobian (e.g. 32000 × 274 for grasping).
    pub jacobian_shape: [usize; 2],
    /// Training pairs in the dataset.
    pub dataset_pairs: usize,
    /// `[teaching.dagger]`'s rounds, in order (absent for the thesis' teaching).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub dagger_rounds: Vec<DaggerRound>,
    /// The round (from 1) whose network these weights are, with `[teaching.dagger] keep =
    /// "best"` (absent: the last round's, or no rounds).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kept_round: Option<u32>,
}

/// One round of teacher labels on the network's own states and the re-fit that followed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DaggerRound {
    /// Pairs this round added: one per labelled state, `grip_weight` per grip state.
    pub pairs_added: usize,
    /// Pairs fitted after it: the demonstrations' and every round's labels so far.
    pub pairs: usize,
    /// Mean squared error after each LM iteration of the re-fit.
    pub mse_per_iteration: Vec<f64>,
    /// The re-fitted network alone on `[teaching.dagger] score_placements` fresh placements.
    pub touched: u32,
    pub held: u32,
}

/// Why a teaching file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum TeachingFileError {
    #[error("cannot read teaching file {path}: {source} (run `kinevo teach` to make it)")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("teaching file {path} is not valid: {message}")]
    Invalid { path: String, message: String },
}

impl TeachingFile {
    /// Reads a teaching file and checks that it fits `shape`.
    pub fn load(path: &Path, shape: &NetworkShape) -> Result<Self, TeachingFileError> {
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| TeachingFileError::Read {
            path: shown.clone(),
            source,
        })?;
        let file: TeachingFile =
            serde_json::from_str(&text).map_err(|e| TeachingFileError::Invalid {
                path: shown.clone(),
                message: e.to_string(),
            })?;
        let invalid = |message: String| TeachingFileError::Invalid {
            path: shown.clone(),
            message,
        };
        if file.format != TEACHING_FORMAT {
            return Err(invalid(format!(
                "format {} but this kinevo reads format {TEACHING_FORMAT}",
                file.format
            )));
        }
        if file.kinesthetic_weights.len() != shape.kinesthetic_weights()
            || file.shape.kinesthetic_hidden != shape.kinesthetic_hidden
            || file.shape.outputs != shape.outputs
        {
            return Err(invalid(format!(
                "it holds {} kinesthetic weights for {} hidden units and {} outputs, but the \
                 experiment needs {} for {} and {}",
                file.kinesthetic_weights.len(),
                file.shape.kinesthetic_hidden,
                file.shape.outputs,
                shape.kinesthetic_weights(),
                shape.kinesthetic_hidden,
                shape.outputs
            )));
        }
        if file.kinesthetic_weights.iter().any(|w| !w.is_finite()) {
            return Err(invalid("it holds a non-finite weight".into()));
        }
        Ok(file)
    }
}

/// What [`teach`] did besides the file: how the teacher fared.
#[derive(Clone, Debug, PartialEq)]
pub struct Taught {
    pub file: TeachingFile,
    /// The fitted demonstrations, scored as trials of the task.
    pub demonstrations: Summary,
    /// Demonstrations that failed (the ball not held, or not touched when reaching): left out of
    /// the fit and replaced by the next seed.
    pub failed: u32,
}

/// Why teaching produced nothing.
#[derive(Debug, thiserror::Error)]
pub enum TeachingError {
    #[error(
        "{tried} demonstrations of {experiment} were tried and none succeeded: the teacher cannot \
         do this task in this scene (check scene.areas and the teaching settings)"
    )]
    NoDemonstration { experiment: String, tried: u32 },
    #[error("{experiment} has no [evolution] alternate: there is no teaching phase to run")]
    NotAlternating { experiment: String },
    #[error("cannot re-teach {experiment}: {message}")]
    Invalid { experiment: String, message: String },
}

/// The demonstrations teaching fits, as training pairs, and how the teacher fared.
#[derive(Clone, Debug, PartialEq)]
pub struct DemonstrationSet {
    /// Every succeeded demonstration's anticipation pairs (teacher-forced phase inputs included).
    pub data: crate::training::Dataset,
    /// The fitted demonstrations, scored as trials of the task.
    pub summary: Summary,
    /// Demonstrations that failed and were replaced by the next seed.
    pub failed: u32,
}

/// The demonstrations of `experiment`'s teaching settings: only those that did the task — a
/// teacher repeats a demonstration that went wrong rather than teach the failure — so up to three
/// times the configured number are tried until that many succeeded. The same experiment always
/// gives the same set (workers rebuild it for `demo_dist`). `progress` hears each demonstration.
pub fn demonstration_set(
    experiment: &crate::Experiment,
    mut progress: impl FnMut(TeachingProgress),
) -> Result<DemonstrationSet, TeachingError> {
    use crate::demonstration::demonstrate;
    use crate::training::Dataset;

    let kind = experiment.task.kind;
    let config = &experiment.teaching;
    let phase_units = NetworkShape::of(experiment).phase_units;
    let mut data = Dataset::default();
    let wanted = config.demonstrations(kind);
    let mut summary = Summary::default();
    let (mut fitted, mut failed, mut index) = (0u32, 0u32, 0u32);
    while fitted < wanted && index < wanted.saturating_mul(DEMONSTRATION_ATTEMPTS) {
        let demo = demonstrate(experiment, index);
        if demo.succeeded {
            summary.add(&demo.components);
            data.add(
                &demo,
                config.anticipation(kind) as usize,
                phase_units,
                experiment.network.arm_offset,
                experiment.network.finger_input,
                experiment
                    .network
                    .clock_input
                    .then(|| experiment.task.steps()),
            );
            fitted += 1;
        } else {
            failed += 1;
        }
        progress(TeachingProgress::Demonstration {
            index,
            fitted,
            of: wanted,
            succeeded: demo.succeeded,
        });
        index += 1;
    }
    if fitted == 0 {
        return Err(TeachingError::NoDemonstration {
            experiment: experiment.name.clone(),
            tried: index,
        });
    }
    Ok(DemonstrationSet {
        data,
        summary,
        failed,
    })
}

/// Kinesthetic teaching of `experiment`: the [`demonstration_set`], Nguyen–Widrow and the
/// experiment's fitter (Levenberg–Marquardt or Adam), then its DAgger rounds. `progress` hears
/// each demonstration and each iteration or epoch of the first fit (its number, MSE, and λ or
/// Adam's step size).
pub fn teach(
    experiment: &crate::Experiment,
    mut progress: impl FnMut(TeachingProgress),
) -> Result<Taught, TeachingError> {
    use crate::network::Network;
    use crate::training::nguyen_widrow;

    let config = &experiment.teaching;
    let shape = NetworkShape::of(experiment);
    let DemonstrationSet {
        data,
        summary: demonstrations,
        failed,
    } = demonstration_set(experiment, &mut progress)?;
    let mut kinesthetic = nguyen_widrow(&shape, experiment.seed);
    if shape.joint_scale == crate::experiment::JointScale::Demonstrated {
        // The demonstrations' own targets, before any DAgger label: the teacher's range.
        let scale = crate::network::demonstrated_joint_scale(&data.targets);
        kinesthetic[shape.fitted_weights()..].copy_from_slice(&scale);
    }
    let mut network = Network::new(shape, kinesthetic, vec![0.0; shape.genetic_weights()])
        .expect("Nguyen–Widrow gives the shape's weight count");
    progress(TeachingProgress::Fitting {
        jacobian: [data.len() * shape.outputs, shape.fitted_weights()],
    });
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let fit = fit_kinesthetic(
        experiment,
        &mut network,
        &data,
        None,
        threads,
        |iteration, mse, lambda| {
            progress(TeachingProgress::Iteration {
                iteration,
                mse,
                lambda,
            })
        },
    );
    let mut data = data;
    let mut jacobian_shape = fit.jacobian_shape;
    let mut dagger_rounds = Vec::new();
    // `keep = "best"`: the best round so far, by (held, mean grasp), and its weights.
    let mut best: Option<(u32, (u32, f64), Vec<f64>)> = None;
    if let Some(dagger) = config.dagger.as_ref().filter(|d| d.relabel_demonstrations) {
        data = crate::dagger::label_demonstrations(experiment, dagger);
    }
    if let Some(dagger) = &config.dagger {
        for round in 0..dagger.rounds {
            let added = crate::dagger::label_rollouts(experiment, &network, round, dagger, threads);
            let pairs_added = added.len();
            data.inputs.extend(added.inputs);
            data.targets.extend(added.targets);
            let refit = fit_kinesthetic(
                experiment,
                &mut network,
                &data,
                Some(round),
                threads,
                |_, _, _| {},
            );
            jacobian_shape = refit.jacobian_shape;
            let closed_loop = evaluate_network(
                experiment,
                network.kinesthetic(),
                dagger.score_placements(),
                threads,
            );
            let record = DaggerRound {
                pairs_added,
                pairs: data.len(),
                mse_per_iteration: refit.mse,
                touched: closed_loop.touched,
                held: closed_loop.held,
            };
            progress(TeachingProgress::Round {
                round: round + 1,
                of: dagger.rounds,
                record: &record,
                closed_loop: &closed_loop,
            });
            dagger_rounds.push(record);
            if dagger.keep == crate::experiment::DaggerKeep::Best {
                let score = (closed_loop.held, closed_loop.means().get(Component::Grasp));
                // Ties go to the later round, which has seen more labels.
                if best
                    .as_ref()
                    .is_none_or(|(_, b, _)| score.0 > b.0 || (score.0 == b.0 && score.1 >= b.1))
                {
                    best = Some((round + 1, score, network.kinesthetic().to_vec()));
                }
            }
        }
    }
    let kept_round = best.map(|(round, _, weights)| {
        network.kinesthetic_mut().copy_from_slice(&weights);
        round
    });
    let file = TeachingFile {
        format: TEACHING_FORMAT,
        experiment: experiment.name.clone(),
        shape,
        kinesthetic_weights: network.kinesthetic().to_vec(),
        mse_per_iteration: fit.mse,
        jacobian_shape,
        dataset_pairs: data.len(),
        dagger_rounds,
        kept_round,
    };
    Ok(Taught {
        file,
        demonstrations,
        failed,
    })
}

/// One fit of the kinesthetic weights, from those in force, by the experiment's fitter: the first
/// fit (`round` `None`: `max_iterations`, or `[teaching.adam] epochs`) or DAgger round `round`'s
/// re-fit (`[teaching.dagger] iterations`, or `round_epochs`). Adam shares the hidden units
/// out among `threads` threads, to the same bits.
fn fit_kinesthetic(
    experiment: &crate::Experiment,
    network: &mut crate::network::Network,
    data: &crate::training::Dataset,
    round: Option<u32>,
    threads: usize,
    progress: impl FnMut(usize, f64, f64),
) -> crate::training::Fit {
    use crate::experiment::Fitter;
    let config = &experiment.teaching;
    match config.fitter {
        Fitter::LevenbergMarquardt => {
            let iterations = match (round, &config.dagger) {
                (Some(_), Some(d)) => d.iterations,
                _ => config.max_iterations,
            };
            crate::training::levenberg_marquardt(
                network,
                data,
                iterations,
                config.tolerance,
                progress,
            )
        }
        Fitter::Adam => {
            let adam = config.adam.clone().unwrap_or_default();
            let epochs = if round.is_some() {
                adam.round_epochs
            } else {
                adam.epochs
            };
            // Each fit shuffles in an order of its own, apart from every placement stream.
            let seed = crate::placement::placement_seed(
                experiment.seed,
                u32::MAX - 6,
                round.map_or(0, |r| r + 1),
            );
            crate::training::adam(network, data, &adam, epochs, seed, threads, progress)
        }
    }
}

/// What [`teach`] reports while it works.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TeachingProgress<'a> {
    /// Demonstration `index` (from 0) ran; `fitted` of the `of` wanted have succeeded so far.
    Demonstration {
        index: u32,
        fitted: u32,
        of: u32,
        succeeded: bool,
    },
    Fitting {
        jacobian: [usize; 2],
    },
    Iteration {
        iteration: usize,
        mse: f64,
        lambda: f64,
    },
    /// `[teaching.dagger]` round `round` of `of` labelled and re-fitted; the network alone on
    /// its `score_placements` fresh placements.
    Round {
        round: u32,
        of: u32,
        record: &'a DaggerRound,
        closed_loop: &'a Summary,
    },
}

/// Means of every component over a set of trials, and how many touched and held the ball.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Summary {
    sums: FitnessComponents,
    pub trials: u32,
    /// Trials in which the palm touched the ball.
    pub touched: u32,
    /// Trials that held the ball when the table went away (`grasp_succ` = 1).
    pub held: u32,
}

impl Summary {
    pub fn add(&mut self, c: &FitnessComponents) {
        for (sum, v) in self.sums.0.iter_mut().zip(c.as_slice()) {
            *sum += v;
        }
        self.trials += 1;
        self.touched += u32::from(c.get(Component::Touch) > 0.0);
        self.held += u32::from(c.get(Component::GraspSucc) > 0.0);
    }

    /// The mean of each component.
    pub fn means(&self) -> FitnessComponents {
        let n = f64::from(self.trials.max(1));
        FitnessComponents(self.sums.0.map(|s| s / n))
    }

    /// `dist 0.99 touch 1.00 … force 0.12, touched 10/10, held 9/10` (the components a trial
    /// measures).
    pub fn line(&self) -> String {
        let means = self.means();
        let parts: Vec<String> = Component::ALL
            .iter()
            .filter(|c| c.measured_in_trial())
            .map(|&c| format!("{c} {:.2}", means.get(c)))
            .collect();
        format!(
            "{}, touched {}/{n}, held {}/{n}",
            parts.join(" "),
            self.touched,
            self.held,
            n = self.trials
        )
    }
}

/// The taught network alone (genetic weights 0) on `trials` fresh placements — seeds that no
/// demonstration and no generation uses — on up to `threads` threads. The trials are summed in
/// placement order, so the summary does not depend on the thread count.
pub fn evaluate_network(
    experiment: &crate::Experiment,
    kinesthetic: &[f64],
    trials: u32,
    threads: usize,
) -> Summary {
    use crate::batch::{TrialTask, run_trials};
    use crate::network::Network;
    let shape = NetworkShape::of(experiment);
    let network = Network::new(
        shape,
        kinesthetic.to_vec(),
        vec![0.0; shape.genetic_weights()],
    )
    .expect("teaching fits its shape");
    let tasks: Vec<TrialTask> = (0..trials)
        .map(|i| TrialTask {
            network: 0,
            placement_seed: evaluation_seed(experiment.seed, i),
        })
        .collect();
    let mut summary = Summary::default();
    for outcome in run_trials(experiment, &[network], &tasks, threads) {
        summary.add(&outcome.expect("a trial thread panicked").components);
    }
    summary
}

/// Seed of fresh evaluation placement `index`: apart from every generation's and from the
/// demonstrations'.
pub fn evaluation_seed(seed: u64, index: u32) -> u64 {
    crate::placement::placement_seed(seed, u32::MAX - 1, index)
}

impl TeachingFile {
    /// Writes the file as pretty JSON.
    pub fn save(&self, path: &Path) -> std::io::Result<()> {
        let text = serde_json::to_string_pretty(self).expect("teaching files serialise");
        std::fs::write(path, text)
    }
}
