//! The `demo_dist` component (thesis ch. 5: keep evolution near what the teacher showed): how
//! close an individual's network stays to the taught network on the inputs of the demonstrations,
//!
//! `demo_dist = exp(−k · MSE)`, `k` = [`DEMO_DIST_K`],
//!
//! MSE the mean squared difference of every output (joint set-points, finger closure, phase
//! units) over every [`STRIDE`]th training pair of the [`demonstration_set`] (inputs with the
//! teacher-forced phase units, as Levenberg–Marquardt saw them). The taught network — the kinesthetic group alone,
//! the genetic group silent — scores exactly 1; an individual scores less the more its genetic
//! group changes what the network commands where the teacher was. Unlike every other component
//! it depends on the genotype alone, not on the ball's placement: every trial of an individual
//! gets the same value.
//!
//! [`demonstration_set`]: crate::teaching::demonstration_set

use crate::network::{Network, NetworkShape};

/// `k` of `exp(−k·MSE)`. Outputs lie in (0, 1); k = 20 puts 0.5 at an RMS difference of
/// 0.19 (17 % of a joint's range), 0.82 at 0.1 and 0.98 at 0.03, so the term separates an
/// individual that refines the taught motion from one that has replaced it.
pub const DEMO_DIST_K: f64 = 20.0;

/// Every this many training pairs one is compared: consecutive steps of a demonstration differ
/// little, and all 3,200 pairs of a grasp teaching set cost several milliseconds per individual,
/// as much as a few trials.
pub const STRIDE: usize = 8;

/// The taught network's outputs on the demonstrations' inputs: what `demo_dist` compares with.
#[derive(Clone, Debug, PartialEq)]
pub struct TaughtReference {
    inputs: Vec<Vec<f64>>,
    outputs: Vec<Vec<f64>>,
}

impl TaughtReference {
    /// The reference of the network taught with `kinesthetic` (in `shape`'s layout) on every
    /// [`STRIDE`]th of `inputs` (each `shape.inputs` long), from the first.
    pub fn new(
        shape: NetworkShape,
        kinesthetic: &[f64],
        inputs: Vec<Vec<f64>>,
    ) -> Result<Self, crate::network::WeightCountError> {
        let mut taught = Network::new(
            shape,
            kinesthetic.to_vec(),
            vec![0.0; shape.genetic_weights()],
        )?;
        let inputs: Vec<Vec<f64>> = inputs.into_iter().step_by(STRIDE).collect();
        let outputs = inputs
            .iter()
            .map(|x| {
                let mut y = vec![0.0; shape.outputs];
                taught.forward(x, &mut y);
                y
            })
            .collect();
        Ok(TaughtReference { inputs, outputs })
    }

    /// The reference of `experiment`'s taught network (kinesthetic weights `kinesthetic`) on the
    /// experiment's own demonstrations, rebuilt as teaching makes them (seconds of simulation).
    pub fn of_experiment(
        experiment: &crate::Experiment,
        kinesthetic: &[f64],
    ) -> Result<Self, crate::teaching::TeachingError> {
        let set = crate::teaching::demonstration_set(experiment, |_| {})?;
        TaughtReference::new(NetworkShape::of(experiment), kinesthetic, set.data.inputs).map_err(
            |e| crate::teaching::TeachingError::Invalid {
                experiment: experiment.name.clone(),
                message: e.to_string(),
            },
        )
    }

    /// Training pairs the reference holds.
    pub fn len(&self) -> usize {
        self.inputs.len()
    }

    pub fn is_empty(&self) -> bool {
        self.inputs.is_empty()
    }

    /// `exp(−k·MSE)` of `network` against the taught outputs; 0 when there is nothing to compare
    /// on. `network` must have the reference's shape.
    pub fn demo_dist(&self, network: &mut Network) -> f64 {
        let Some(first) = self.outputs.first() else {
            return 0.0;
        };
        let mut y = vec![0.0; first.len()];
        let mut sum = 0.0;
        for (x, taught) in self.inputs.iter().zip(&self.outputs) {
            network.forward(x, &mut y);
            sum += y
                .iter()
                .zip(taught)
                .map(|(a, b)| (a - b) * (a - b))
                .sum::<f64>();
        }
        let mse = sum / (self.outputs.len() * first.len()) as f64;
        crate::float::exp(-DEMO_DIST_K * mse)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiment::tests::minimal;
    use crate::network::SENSOR_INPUTS;

    fn reference() -> (NetworkShape, Vec<f64>, TaughtReference) {
        let shape = NetworkShape::of(&minimal("grasp", "combined"));
        let kinesthetic = crate::training::nguyen_widrow(&shape, 7);
        let inputs = (0..50 * STRIDE)
            .map(|i| {
                (0..SENSOR_INPUTS)
                    .map(|k| ((i * 7 + k * 3) % 11) as f64 / 10.0)
                    .collect()
            })
            .collect();
        let r = TaughtReference::new(shape, &kinesthetic, inputs).unwrap();
        (shape, kinesthetic, r)
    }

    #[test]
    fn the_taught_network_itself_scores_one_and_moving_weights_score_less() {
        let (shape, kinesthetic, r) = reference();
        let mut taught = Network::new(
            shape,
            kinesthetic.clone(),
            vec![0.0; shape.genetic_weights()],
        )
        .unwrap();
        assert_eq!(r.demo_dist(&mut taught), 1.0);
        // The genetic group's weights grow from 0: the network drifts from the taught one and
        // demo_dist falls, strictly, towards 0.
        let mut last = 1.0;
        for scale in [0.05, 0.2, 0.5, 1.0, 3.0] {
            let genetic = (0..shape.genetic_weights())
                .map(|i| scale * if i % 3 == 0 { 1.0 } else { -0.7 })
                .collect();
            let mut moved = Network::new(shape, kinesthetic.clone(), genetic).unwrap();
            let d = r.demo_dist(&mut moved);
            assert!(d < last && d > 0.0, "scale {scale}: {d} after {last}");
            last = d;
        }
        assert!(last < 0.5, "{last}");
    }

    #[test]
    fn nothing_to_compare_on_scores_zero() {
        let (shape, kinesthetic, _) = reference();
        let empty = TaughtReference::new(shape, &kinesthetic, Vec::new()).unwrap();
        let mut net = Network::new(shape, kinesthetic, vec![0.0; shape.genetic_weights()]).unwrap();
        assert_eq!(empty.demo_dist(&mut net), 0.0);
    }
}
