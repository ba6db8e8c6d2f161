//! The shape of the two-group feed-forward controller (SPEC §4, thesis Fig. 4.8), derived from an
//! experiment. The weight layout defined here is the one every crate uses: the master sizes
//! genotypes from it, teaching writes kinesthetic weights in it, the simulator reads it.

use serde::{Deserialize, Serialize};

use crate::experiment::{Experiment, Mode, TaskKind};

/// Network inputs: image offset (2), proprioception (11), touch (9), each in [0, 1].
pub const SENSOR_INPUTS: usize = 22;

/// Outputs for reaching: torso 2 + arm 7 joint set-points.
pub const ARM_OUTPUTS: usize = 9;

/// Sizes of the network's layers and groups.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct NetworkShape {
    /// Sensor inputs (22).
    pub inputs: usize,
    /// Hidden units of the kinesthetic group, fitted by Levenberg–Marquardt (0 in pure mode).
    pub kinesthetic_hidden: usize,
    /// Hidden units of the genetic group, evolved.
    pub genetic_hidden: usize,
    /// Joint set-points: 9 for reaching, 10 with the finger closure.
    pub outputs: usize,
    /// Which group owns the output biases: the kinesthetic one, unless the network has none.
    pub output_bias_in_genetic: bool,
}

impl NetworkShape {
    /// The network an experiment uses.
    pub fn of(experiment: &Experiment) -> Self {
        let outputs = match experiment.task.kind {
            TaskKind::Reach => ARM_OUTPUTS,
            TaskKind::Grasp | TaskKind::Move => ARM_OUTPUTS + 1,
        };
        let kinesthetic_hidden = match experiment.evolution.mode {
            Mode::Pure => 0,
            Mode::Combined | Mode::Taught => experiment.network.kinesthetic_hidden,
        };
        let genetic_hidden = match experiment.evolution.mode {
            Mode::Taught => 0,
            Mode::Pure | Mode::Combined => experiment.network.genetic_hidden,
        };
        NetworkShape {
            inputs: SENSOR_INPUTS,
            kinesthetic_hidden,
            genetic_hidden,
            outputs,
            output_bias_in_genetic: kinesthetic_hidden == 0,
        }
    }

    /// Weights of the kinesthetic group: input→hidden with biases, hidden→output, plus the
    /// output biases when the group owns them. 265 for reaching and 274 for grasping with 8 units.
    pub fn kinesthetic_weights(&self) -> usize {
        let bias = if self.output_bias_in_genetic { 0 } else { self.outputs };
        (self.inputs + 1) * self.kinesthetic_hidden + self.kinesthetic_hidden * self.outputs + bias
    }

    /// Weights of the genetic group, the ones a genotype encodes (one gene each).
    pub fn genetic_weights(&self) -> usize {
        let bias = if self.output_bias_in_genetic { self.outputs } else { 0 };
        (self.inputs + 1) * self.genetic_hidden + self.genetic_hidden * self.outputs + bias
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiment::tests::minimal;

    #[test]
    fn thesis_jacobian_widths() {
        let mut e = minimal("reach", "combined");
        assert_eq!(NetworkShape::of(&e).kinesthetic_weights(), 265);
        e.task.kind = TaskKind::Grasp;
        let shape = NetworkShape::of(&e);
        assert_eq!(shape.kinesthetic_weights(), 274);
        assert_eq!(shape.genetic_weights(), 23 * 8 + 8 * 10);
    }

    #[test]
    fn pure_mode_has_only_a_genetic_group_with_the_output_biases() {
        let mut e = minimal("grasp", "pure");
        e.network.genetic_hidden = 14;
        let shape = NetworkShape::of(&e);
        assert_eq!(shape.kinesthetic_weights(), 0);
        assert_eq!(shape.genetic_weights(), 23 * 14 + 15 * 10);
    }
}
