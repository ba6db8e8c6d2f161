//! The teaching file: what kinesthetic teaching (`kinevo teach`) hands to combined experiments.

use std::path::Path;

use serde::{Deserialize, Serialize};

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

/// Kinesthetic teaching of `experiment`: demonstrations, anticipation pairs, Nguyen–Widrow and
/// Levenberg–Marquardt. `progress` hears each LM iteration (iteration, MSE, λ).
pub fn teach(experiment: &crate::Experiment, mut progress: impl FnMut(TeachingProgress)) -> TeachingFile {
    use crate::demonstration::demonstrate;
    use crate::network::Network;
    use crate::training::{Dataset, levenberg_marquardt, nguyen_widrow};

    let kind = experiment.task.kind;
    let config = &experiment.teaching;
    let shape = NetworkShape::of(experiment);
    let mut data = Dataset::default();
    let demonstrations = config.demonstrations(kind);
    for i in 0..demonstrations {
        let demo = demonstrate(experiment, i);
        data.add(&demo, config.anticipation(kind) as usize);
        progress(TeachingProgress::Demonstration {
            index: i,
            of: demonstrations,
            succeeded: demo.succeeded,
        });
    }
    let kinesthetic = nguyen_widrow(&shape, experiment.seed);
    let mut network = Network::new(shape, kinesthetic, vec![0.0; shape.genetic_weights()])
        .expect("Nguyen–Widrow gives the shape's weight count");
    progress(TeachingProgress::Fitting {
        jacobian: [data.len() * shape.outputs, shape.kinesthetic_weights()],
    });
    let fit = levenberg_marquardt(&mut network, &data, config.max_iterations, config.tolerance, |iteration, mse, lambda| {
        progress(TeachingProgress::Iteration { iteration, mse, lambda })
    });
    TeachingFile {
        format: TEACHING_FORMAT,
        experiment: experiment.name.clone(),
        shape,
        kinesthetic_weights: network.kinesthetic().to_vec(),
        mse_per_iteration: fit.mse,
        jacobian_shape: fit.jacobian_shape,
        dataset_pairs: data.len(),
    }
}

/// What [`teach`] reports while it works.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TeachingProgress {
    Demonstration { index: u32, of: u32, succeeded: bool },
    Fitting { jacobian: [usize; 2] },
    Iteration { iteration: usize, mse: f64, lambda: f64 },
}

impl TeachingFile {
    /// Writes the file as pretty JSON.
    pub fn save(&self, path: &Path) -> std::io::Result<()> {
        let text = serde_json::to_string_pretty(self).expect("teaching files serialise");
        std::fs::write(path, text)
    }
}
