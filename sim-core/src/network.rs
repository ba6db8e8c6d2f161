//! The shape of the two-group feed-forward controller (docs/algorithm.md#network, thesis Fig. 4.8),
//! derived from an experiment. The weight layout defined here is the one every crate uses: the
//! master sizes genotypes from it, teaching writes kinesthetic weights in it, the simulator reads
//! it.

use serde::{Deserialize, Serialize};

use crate::experiment::{Experiment, GeneMap, JointScale, Mode, TaskKind};
use crate::kinematics::{ARM_DOF, ARM_JOINTS, RIGHT_ARM};

/// Network inputs: image offset (2), proprioception (11), touch (9), each in [0, 1].
pub const SENSOR_INPUTS: usize = 22;

/// Outputs for reaching: torso 2 + arm 7 joint set-points.
pub const ARM_OUTPUTS: usize = 9;

/// The 9 arm set-points (radians) that arm outputs `y` command. With `offset` absent (the
/// thesis) an output is a posture in its joint's range; with `offset = r` it is a move of
/// `(y − 0.5)·2r` of the joint's range from the arm's encoder angles `now` (`[network]
/// arm_offset`) — the angles teaching measures its offset targets from. (Moving the set-point the
/// motor held instead adds every step's offset to the last one, an integrator the labels never
/// showed: the arm drifted off and no ball was held, EXPERIMENTS.md.)
pub fn arm_set_points(offset: Option<f64>, y: &[f64], now: &[f64; ARM_DOF]) -> [f64; ARM_DOF] {
    let mut q = [0.0; ARM_DOF];
    for (i, q) in q.iter_mut().enumerate() {
        let l = &RIGHT_ARM[ARM_JOINTS[i]];
        let range = l.max - l.min;
        *q = match offset {
            None => l.min + y[i] * range,
            Some(r) => now[i] + (y[i] - 0.5) * 2.0 * r * range,
        };
    }
    q
}

/// The arm output that takes joint `i` from `now` to `to` (both scaled to [0, 1] by the joint's
/// range): `to` itself for posture outputs, the offset clamped to the output's range otherwise —
/// what teaching fits.
pub fn arm_output_target(offset: Option<f64>, now: f64, to: f64) -> f64 {
    match offset {
        None => to,
        Some(r) => (0.5 + (to - now) / (2.0 * r)).clamp(0.0, 1.0),
    }
}

/// Sizes of the network's layers and groups, and how a genotype becomes the genetic weights.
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
    /// Recurrent phase units: the last `phase_units` outputs, fed back as the last
    /// `phase_units` inputs at the next step (counted in `inputs` and `outputs`).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub phase_units: usize,
    /// The finger input (`[network] finger_input`): one input after the 22 sensors, the finger
    /// closure the motors were commanded in the step before (counted in `inputs`).
    #[serde(default, skip_serializing_if = "is_false")]
    pub finger_input: bool,
    /// The clock input (`[network] clock_input`): one input after the finger input, the trial's
    /// step over its length ([`clock`]; counted in `inputs`).
    #[serde(default, skip_serializing_if = "is_false")]
    pub clock_input: bool,
    /// How a gene becomes a genetic weight (`[evolution] gene_map`).
    #[serde(default, skip_serializing_if = "is_thesis_map")]
    pub gene_map: GeneMap,
    /// How the arm joints are scaled in and out (`[network] joint_scale`). With
    /// `"demonstrated"` the kinesthetic group ends with the scale: a (low, high) pair per arm
    /// joint ([`JOINT_SCALE_PARAMETERS`]), set by teaching and never fitted.
    #[serde(default, skip_serializing_if = "is_range_scale")]
    pub joint_scale: JointScale,
    /// The gain on the two image inputs (`[network] image_gain`; 1 in the thesis).
    #[serde(
        default = "crate::experiment::defaults::image_gain",
        skip_serializing_if = "crate::experiment::defaults::is_image_gain"
    )]
    pub image_gain: u32,
}

fn is_range_scale(scale: &JointScale) -> bool {
    *scale == JointScale::Range
}

/// The clock input at `step` of a run of `steps` steps (`[network] clock_input`): `step/steps`.
/// Trials, demonstrations and teacher labels all read it on the task's own length, so a value
/// means the same moment of the task in each.
pub fn clock(step: u32, steps: u32) -> f64 {
    f64::from(step) / f64::from(steps.max(1))
}

/// Where the two image inputs sit among the sensors.
pub const IMAGE_INPUTS: std::ops::Range<usize> = 0..2;

/// Where the 9 arm joints' proprioceptive inputs sit among the sensors (their order is the arm
/// outputs' order, [`crate::kinematics::ARM_JOINTS`]).
pub const ARM_INPUTS: std::ops::Range<usize> = 4..4 + ARM_DOF;

/// Parameters a demonstrated joint scale adds to the kinesthetic group: low and high end per
/// arm joint, in the joint's range scaled to [0, 1].
pub const JOINT_SCALE_PARAMETERS: usize = 2 * ARM_DOF;

fn is_thesis_map(map: &GeneMap) -> bool {
    *map == GeneMap::Thesis
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

fn is_false(b: &bool) -> bool {
    !*b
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
        let phase_units = experiment.network.phase_units;
        let finger_input = experiment.network.finger_input;
        let clock_input = experiment.network.clock_input;
        NetworkShape {
            inputs: SENSOR_INPUTS
                + usize::from(finger_input)
                + usize::from(clock_input)
                + phase_units,
            kinesthetic_hidden,
            genetic_hidden,
            outputs: outputs + phase_units,
            output_bias_in_genetic: kinesthetic_hidden == 0,
            phase_units,
            finger_input,
            clock_input,
            gene_map: experiment.evolution.gene_map,
            joint_scale: experiment.network.joint_scale,
            image_gain: experiment.network.image_gain,
        }
    }

    /// The inputs read from the robot — the 22 sensors, the finger input and the clock — before
    /// the fed-back phase units.
    pub fn robot_inputs(&self) -> usize {
        self.inputs - self.phase_units
    }

    /// Fills the robot's part of the network's `input`: the sensors `x`, then (with the finger
    /// input) the closure the fingers were commanded in the step before, then (with the clock
    /// input) `clock`, the value of [`clock`] at this step.
    pub fn set_robot_inputs(
        &self,
        x: &[f64; SENSOR_INPUTS],
        closure: f64,
        clock: f64,
        input: &mut [f64],
    ) {
        input[..SENSOR_INPUTS].copy_from_slice(x);
        let mut at = SENSOR_INPUTS;
        if self.finger_input {
            input[at] = closure;
            at += 1;
        }
        if self.clock_input {
            input[at] = clock;
        }
    }

    /// The outputs that command the robot (the joint set-points), before the phase units.
    pub fn control_outputs(&self) -> usize {
        self.outputs - self.phase_units
    }

    /// Parameters of the kinesthetic group: the [`fitted_weights`](Self::fitted_weights), then
    /// the demonstrated joint scale when the network has one. 265 for reaching and 274 for
    /// grasping with 8 units and the thesis' scale.
    pub fn kinesthetic_weights(&self) -> usize {
        let scale = match self.joint_scale {
            JointScale::Range => 0,
            JointScale::Demonstrated => JOINT_SCALE_PARAMETERS,
        };
        self.fitted_weights() + scale
    }

    /// The kinesthetic weights Levenberg–Marquardt fits: input→hidden with biases,
    /// hidden→output, plus the output biases when the group owns them.
    pub fn fitted_weights(&self) -> usize {
        let bias = if self.output_bias_in_genetic {
            0
        } else {
            self.outputs
        };
        (self.inputs + 1) * self.kinesthetic_hidden + self.kinesthetic_hidden * self.outputs + bias
    }

    /// Weights of the genetic group, the ones a genotype encodes (one gene each).
    pub fn genetic_weights(&self) -> usize {
        let bias = if self.output_bias_in_genetic {
            self.outputs
        } else {
            0
        };
        (self.inputs + 1) * self.genetic_hidden + self.genetic_hidden * self.outputs + bias
    }
}

/// The smallest and largest weight a gene encodes: `w = -5 + 10·g/255`.
pub const GENE_WEIGHT_MIN: f64 = -5.0;
pub const GENE_WEIGHT_MAX: f64 = 5.0;

/// The phenotype of one gene under the thesis' map: `w = -5 + 10·g/255` (gene 0 → −5, 255 → +5).
pub fn gene_weight(gene: u8) -> f64 {
    GeneMap::Thesis.weight(gene)
}

impl GeneMap {
    /// The weight gene `gene` stands for.
    pub fn weight(self, gene: u8) -> f64 {
        match self {
            GeneMap::Thesis => {
                GENE_WEIGHT_MIN + (GENE_WEIGHT_MAX - GENE_WEIGHT_MIN) * f64::from(gene) / 255.0
            }
            // 10/256 is a power of two times 5: every weight is exact in binary.
            GeneMap::Centred => (f64::from(gene) - 128.0) * (10.0 / 256.0),
        }
    }

    /// The gene whose weight is closest to 0 (`init = "zero"`): 127 under the thesis' map, where
    /// 127 and 128 tie at ∓0.0196 and the lower is taken; 128, exactly 0, under `centred`.
    pub fn zero_gene(self) -> u8 {
        match self {
            GeneMap::Thesis => 127,
            GeneMap::Centred => 128,
        }
    }
}

/// The (low, span) pairs of a stored joint scale (low, high per joint). A pair that spans
/// nothing — the all-zero kinesthetic group of an untaught network — stands for the joint's
/// whole range.
fn joint_scale_of(stored: &[f64]) -> [(f64, f64); ARM_DOF] {
    let mut scale = [(0.0, 1.0); ARM_DOF];
    for (pair, s) in stored.chunks_exact(2).zip(&mut scale) {
        let (low, high) = (pair[0], pair[1]);
        if high - low > 1e-6 && low.is_finite() && high.is_finite() {
            *s = (low, high - low);
        }
    }
    scale
}

/// The demonstrated joint scale of a taught network's posture targets (`[network] joint_scale =
/// "demonstrated"`): per arm joint, the interval the targets span, widened by a quarter of
/// itself and 0.01 on each side — room to correct beyond where the teacher went — within [0, 1];
/// stored as (low, high) pairs, the kinesthetic group's last [`JOINT_SCALE_PARAMETERS`].
pub fn demonstrated_joint_scale(targets: &[Vec<f64>]) -> Vec<f64> {
    let mut stored = Vec::with_capacity(JOINT_SCALE_PARAMETERS);
    for joint in 0..ARM_DOF {
        let (min, max) = targets
            .iter()
            .map(|t| t[joint])
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                (a.min(v), b.max(v))
            });
        if min > max {
            stored.extend([0.0, 1.0]);
            continue;
        }
        let margin = 0.25 * (max - min) + 0.01;
        stored.extend([(min - margin).max(0.0), (max + margin).min(1.0)]);
    }
    stored
}

fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + crate::float::exp(-x))
}

/// Every weight of a network, laid out group by group. For each group: for each hidden unit its
/// `inputs` weights then its bias; then for each output its weights from that group's hidden
/// units; then, for the group that owns them, one bias per output. The kinesthetic group comes
/// first. [`NetworkShape::kinesthetic_weights`] and [`NetworkShape::genetic_weights`] count them.
#[derive(Clone, Debug, PartialEq)]
pub struct Network {
    shape: NetworkShape,
    kinesthetic: Vec<f64>,
    genetic: Vec<f64>,
    hidden_k: Vec<f64>,
    hidden_g: Vec<f64>,
    /// Per arm joint, the (low, span) of the interval its input and output span
    /// (`[network] joint_scale`); `None` for the thesis' whole range.
    joint_scale: Option<[(f64, f64); ARM_DOF]>,
    /// The inputs of the last forward pass after the joint scale (for back-propagation).
    scaled_input: Vec<f64>,
    /// Every genetic weight is zero (the whole teaching phase, and a zero genotype under the
    /// centred map): for finite inputs (the sensors' are) the group then adds exactly zero to
    /// every output, and the forward pass skips it. The outputs keep their bits — an activation
    /// of −0.0 that the group's +0.0 would have made +0.0 goes through the sigmoid to the same
    /// 0.5. The genetic weights never change after construction.
    genetic_silent: bool,
}

/// Why weights do not fit a shape.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("the {group} group needs {expected} weights, got {got}")]
pub struct WeightCountError {
    pub group: &'static str,
    pub expected: usize,
    pub got: usize,
}

impl Network {
    /// A network from both groups' weights.
    pub fn new(
        shape: NetworkShape,
        kinesthetic: Vec<f64>,
        genetic: Vec<f64>,
    ) -> Result<Self, WeightCountError> {
        for (group, expected, got) in [
            (
                "kinesthetic",
                shape.kinesthetic_weights(),
                kinesthetic.len(),
            ),
            ("genetic", shape.genetic_weights(), genetic.len()),
        ] {
            if expected != got {
                return Err(WeightCountError {
                    group,
                    expected,
                    got,
                });
            }
        }
        let joint_scale = match shape.joint_scale {
            JointScale::Range => None,
            JointScale::Demonstrated => {
                Some(joint_scale_of(&kinesthetic[shape.fitted_weights()..]))
            }
        };
        Ok(Network {
            hidden_k: vec![0.0; shape.kinesthetic_hidden],
            hidden_g: vec![0.0; shape.genetic_hidden],
            scaled_input: vec![0.0; shape.inputs],
            joint_scale,
            shape,
            kinesthetic,
            genetic_silent: genetic.iter().all(|&w| w == 0.0),
            genetic,
        })
    }

    /// A network whose genetic group comes from a genotype (one gene per weight).
    pub fn from_genes(
        shape: NetworkShape,
        kinesthetic: Vec<f64>,
        genes: &[u8],
    ) -> Result<Self, WeightCountError> {
        Self::new(
            shape,
            kinesthetic,
            genes.iter().map(|&g| shape.gene_map.weight(g)).collect(),
        )
    }

    pub fn shape(&self) -> &NetworkShape {
        &self.shape
    }

    pub fn kinesthetic(&self) -> &[f64] {
        &self.kinesthetic
    }

    pub fn kinesthetic_mut(&mut self) -> &mut [f64] {
        &mut self.kinesthetic
    }

    pub fn genetic(&self) -> &[f64] {
        &self.genetic
    }

    /// Forward pass: `outputs` gets one sigmoid value in (0, 1) per output — with a demonstrated
    /// joint scale, mapped from the arm joints' intervals back to their whole ranges, so that
    /// outputs mean the same with either scale. Allocates nothing.
    pub fn forward(&mut self, inputs: &[f64], outputs: &mut [f64]) {
        self.forward_hidden(inputs, 0..self.shape.kinesthetic_hidden);
        self.forward_outputs(outputs);
    }

    /// The first half of [`Network::forward`]: the inputs as the hidden units see them, the
    /// activations of the kinesthetic hidden units `units` (the others keep theirs) and of the
    /// whole genetic group. A fit that shares the hidden units out among threads computes each
    /// thread's own.
    pub(crate) fn forward_hidden(&mut self, inputs: &[f64], units: std::ops::Range<usize>) {
        let s = self.shape;
        debug_assert_eq!(inputs.len(), s.inputs);
        let inputs = if self.rescales_inputs() {
            let mut scaled = std::mem::take(&mut self.scaled_input);
            self.scale_inputs(inputs, &mut scaled);
            self.scaled_input = scaled;
            &self.scaled_input
        } else {
            inputs
        };
        hidden_layer(
            &self.kinesthetic,
            s.inputs,
            inputs,
            &mut self.hidden_k,
            units,
        );
        if !self.genetic_silent {
            hidden_layer(
                &self.genetic,
                s.inputs,
                inputs,
                &mut self.hidden_g,
                0..s.genetic_hidden,
            );
        }
    }

    /// `inputs` as the hidden units see them, into `scaled`, for a network that
    /// [rescales](Network::rescales_inputs) them: with a demonstrated joint scale the arm joints
    /// scaled to their intervals, the image inputs amplified by the image gain.
    pub(crate) fn scale_inputs(&self, inputs: &[f64], scaled: &mut [f64]) {
        scaled.copy_from_slice(inputs);
        if let Some(scale) = &self.joint_scale {
            for (x, &(low, span)) in scaled[ARM_INPUTS].iter_mut().zip(scale) {
                *x = (*x - low) / span;
            }
        }
        // Also at a gain of 1 when the joints are scaled (as it always was: 0.5 + (x − 0.5) need
        // not be x to the bit).
        let gain = f64::from(self.shape.image_gain);
        for x in &mut scaled[IMAGE_INPUTS] {
            *x = (0.5 + gain * (*x - 0.5)).clamp(0.0, 1.0);
        }
    }

    /// Whether every genetic weight is zero, so that the group adds nothing to any output.
    pub(crate) fn genetic_silent(&self) -> bool {
        self.genetic_silent
    }

    /// The genetic group's activations for the (scaled) inputs `scaled`, into `hidden`.
    pub(crate) fn genetic_hidden_of(&self, scaled: &[f64], hidden: &mut [f64]) {
        let s = self.shape;
        hidden_layer(&self.genetic, s.inputs, scaled, hidden, 0..s.genetic_hidden);
    }

    /// Adds the genetic group's sum to each output's activation `activation`, as
    /// [`Network::forward_outputs`] does after the kinesthetic group's.
    pub(crate) fn add_genetic_sums(&self, genetic_hidden: &[f64], activation: &mut [f64]) {
        let s = self.shape;
        let g_out = &self.genetic[(s.inputs + 1) * s.genetic_hidden..];
        for_each_dot(
            g_out,
            s.genetic_hidden,
            s.outputs,
            genetic_hidden,
            |o, sum| activation[o] += sum,
        );
    }

    /// The biases of the outputs (the kinesthetic group's, or in pure mode the genetic one's).
    pub(crate) fn output_biases(&self) -> &[f64] {
        let s = self.shape;
        if s.output_bias_in_genetic {
            &self.genetic[(s.inputs + 1) * s.genetic_hidden + s.genetic_hidden * s.outputs..]
        } else {
            &self.kinesthetic
                [(s.inputs + 1) * s.kinesthetic_hidden + s.kinesthetic_hidden * s.outputs..]
        }
    }

    /// Output `o`'s value for its sigmoid `sig`: with a demonstrated joint scale an arm joint's
    /// is mapped from its interval back to its whole range.
    pub(crate) fn output_value(&self, o: usize, sig: f64) -> f64 {
        match self.joint_scale.and_then(|scale| scale.get(o).copied()) {
            None => sig,
            Some((low, span)) => low + span * sig,
        }
    }

    /// The second half of [`Network::forward`]: the outputs from the hidden activations as they
    /// stand.
    pub(crate) fn forward_outputs(&mut self, outputs: &mut [f64]) {
        let s = self.shape;
        debug_assert_eq!(outputs.len(), s.outputs);
        let k_out = &self.kinesthetic[(s.inputs + 1) * s.kinesthetic_hidden..];
        let g_out = &self.genetic[(s.inputs + 1) * s.genetic_hidden..];
        let bias = if s.output_bias_in_genetic {
            &g_out[s.genetic_hidden * s.outputs..]
        } else {
            &k_out[s.kinesthetic_hidden * s.outputs..]
        };
        // Each output's activation is its bias, plus the kinesthetic units' sum, plus the
        // genetic units' sum, added in that order.
        for_each_dot(
            k_out,
            s.kinesthetic_hidden,
            s.outputs,
            &self.hidden_k,
            |o, sum| outputs[o] = bias[o] + sum,
        );
        if !self.genetic_silent {
            for_each_dot(
                g_out,
                s.genetic_hidden,
                s.outputs,
                &self.hidden_g,
                |o, sum| outputs[o] += sum,
            );
        }
        for out in outputs.iter_mut() {
            *out = sigmoid(*out);
        }
        if let Some(scale) = &self.joint_scale {
            for (y, &(low, span)) in outputs.iter_mut().zip(scale) {
                *y = low + span * *y;
            }
        }
    }

    /// The inputs the hidden units saw in the last forward pass: `inputs` itself, or with a
    /// demonstrated joint scale the arm joints scaled to their intervals and with an image gain
    /// the image inputs amplified.
    pub fn scaled_input<'a>(&'a self, inputs: &'a [f64]) -> &'a [f64] {
        if self.rescales_inputs() {
            &self.scaled_input
        } else {
            inputs
        }
    }

    /// Whether the hidden units see other inputs than the sensors give: a demonstrated joint
    /// scale or an image gain.
    pub(crate) fn rescales_inputs(&self) -> bool {
        self.joint_scale.is_some() || self.shape.image_gain != 1
    }

    /// How far output `o` moves per unit of its sigmoid: the span of its joint's interval (1 for
    /// the thesis' scale, the finger and the phase units).
    pub fn output_span(&self, o: usize) -> f64 {
        self.joint_scale
            .and_then(|scale| scale.get(o).map(|&(_, span)| span))
            .unwrap_or(1.0)
    }

    /// The sigmoid value behind output value `y` of output `o`.
    pub fn output_sigmoid(&self, o: usize, y: f64) -> f64 {
        match self.joint_scale.and_then(|scale| scale.get(o).copied()) {
            None => y,
            Some((low, span)) => (y - low) / span,
        }
    }

    /// The kinesthetic hidden activations of the last forward pass (for back-propagation).
    pub fn kinesthetic_hidden(&self) -> &[f64] {
        &self.hidden_k
    }
}

/// The activations of hidden units `units` of a group (row-major, one row of input weights and a
/// bias per unit).
fn hidden_layer(
    weights: &[f64],
    inputs_len: usize,
    inputs: &[f64],
    hidden: &mut [f64],
    units: std::ops::Range<usize>,
) {
    let stride = inputs_len + 1;
    let first = units.start;
    for_each_dot(
        &weights[first * stride..],
        stride,
        units.len(),
        &inputs[..inputs_len],
        |j, sum| {
            let h = first + j;
            hidden[h] = sigmoid(weights[h * stride + inputs_len] + sum);
        },
    );
}

/// `f(j, Σᵢ rows[j][i]·x[i])` for each of the first `count` rows of `rows` (row-major, `stride`
/// apart, the first `x.len()` of each row). Every sum is taken in the plain loop's order, from
/// −0.0 as `Iterator::sum` does, so it has exactly the bits of `iter().sum()`; but four rows go
/// at a time, so that four independent chains of additions overlap instead of each addition
/// waiting on the one before — the forward pass of the fit and of every control step is bound by
/// that latency, not by the multiplications.
fn for_each_dot(
    rows: &[f64],
    stride: usize,
    count: usize,
    x: &[f64],
    mut f: impl FnMut(usize, f64),
) {
    let n = x.len();
    let row = |j: usize| &rows[j * stride..j * stride + n];
    let mut j = 0;
    while j + 4 <= count {
        let mut sum = [-0.0f64; 4];
        for ((((&a, &b), &c), &d), &xi) in row(j)
            .iter()
            .zip(row(j + 1))
            .zip(row(j + 2))
            .zip(row(j + 3))
            .zip(x)
        {
            sum[0] += a * xi;
            sum[1] += b * xi;
            sum[2] += c * xi;
            sum[3] += d * xi;
        }
        for (q, s) in sum.into_iter().enumerate() {
            f(j + q, s);
        }
        j += 4;
    }
    for j in j..count {
        f(j, row(j).iter().zip(x).map(|(w, xi)| w * xi).sum::<f64>());
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiment::tests::minimal;

    /// `n` values uniform in (−`bound`, `bound`), every `every`-th one −0.0: the signed zero
    /// that a change of summation order would show.
    fn with_negative_zeros(
        rng: &mut rand_chacha::ChaCha8Rng,
        n: usize,
        every: usize,
        bound: f64,
    ) -> Vec<f64> {
        use rand::RngExt;
        (0..n)
            .map(|i| {
                if i % every == 0 {
                    -0.0
                } else {
                    rng.random_range(-bound..bound)
                }
            })
            .collect()
    }

    /// A network whose genetic weights are all zero skips its genetic group and gives the same
    /// output bits as one that computes it: with the kinesthetic group random, with an output
    /// whose bias and weights are −0.0 (the activation −0.0 that the group's +0.0 would make
    /// +0.0), and in pure mode, where the output biases are the genetic group's own.
    #[test]
    fn a_silent_genetic_group_is_skipped_without_changing_a_bit() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for (mode, hidden) in [("combined", 6), ("pure", 0)] {
            let mut e = minimal("grasp", mode);
            e.network.kinesthetic_hidden = hidden;
            e.evolution.gene_map = GeneMap::Centred;
            let shape = NetworkShape::of(&e);
            let mut kinesthetic =
                with_negative_zeros(&mut rng, shape.kinesthetic_weights(), 9, 2.0);
            if hidden > 0 {
                // Output 0: weights and bias −0.0, so its activation is exactly −0.0.
                let out = (shape.inputs + 1) * hidden;
                kinesthetic[out..out + hidden].fill(-0.0);
                kinesthetic[out + hidden * shape.outputs] = -0.0;
            }
            let zero = vec![shape.gene_map.zero_gene(); shape.genetic_weights()];
            let mut silent = Network::from_genes(shape, kinesthetic.clone(), &zero).unwrap();
            assert!(silent.genetic_silent, "{mode}");
            let mut computed = silent.clone();
            computed.genetic_silent = false;
            let (mut a, mut b) = (vec![0.0; shape.outputs], vec![0.0; shape.outputs]);
            for _ in 0..200 {
                let x: Vec<f64> = (0..shape.inputs)
                    .map(|_| rng.random_range(0.0..1.0))
                    .collect();
                silent.forward(&x, &mut a);
                computed.forward(&x, &mut b);
                let bits = |v: &[f64]| v.iter().map(|y| y.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&a), bits(&b), "{mode}");
            }
            let mut genes = zero;
            genes[0] += 1;
            let loud = Network::from_genes(shape, kinesthetic, &genes).unwrap();
            assert!(
                !loud.genetic_silent,
                "{mode}: one non-zero weight and the group counts"
            );
        }
    }

    /// The interleaved sums are bit for bit the plain ones, whatever the row count (a multiple
    /// of four or not), including zeros of either sign.
    #[test]
    fn interleaved_dot_products_have_the_plain_loops_bits() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for (count, n, stride) in [
            (0, 5, 6),
            (1, 5, 6),
            (4, 23, 24),
            (7, 23, 24),
            (10, 32, 32),
            (9, 0, 1),
        ] {
            let rows: Vec<f64> = (0..count * stride)
                .map(|i| match i % 7 {
                    0 => 0.0,
                    1 => -0.0,
                    _ => rng.random_range(-3.0..3.0),
                })
                .collect();
            let x = with_negative_zeros(&mut rng, n, 5, 1.0);
            let mut got = vec![f64::NAN; count];
            for_each_dot(&rows, stride, count, &x, |j, s| got[j] = s);
            for (j, g) in got.iter().enumerate() {
                let plain = rows[j * stride..j * stride + n]
                    .iter()
                    .zip(&x)
                    .map(|(w, xi)| w * xi)
                    .sum::<f64>();
                assert_eq!(
                    g.to_bits(),
                    plain.to_bits(),
                    "row {j} of {count}, {n} inputs"
                );
            }
        }
    }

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

    #[test]
    fn genes_map_to_plus_minus_five() {
        assert_eq!(gene_weight(0), -5.0);
        assert_eq!(gene_weight(255), 5.0);
        assert!(gene_weight(GeneMap::Thesis.zero_gene()).abs() < 0.02);
        assert!(gene_weight(127).abs() <= gene_weight(128).abs());
    }

    #[test]
    fn the_centred_map_has_an_exact_zero_and_even_steps() {
        let map = GeneMap::Centred;
        assert_eq!(map.weight(map.zero_gene()), 0.0);
        assert_eq!(map.weight(0), -5.0);
        assert_eq!(map.weight(255), 4.9609375);
        for g in 0..255u8 {
            assert_eq!(map.weight(g + 1) - map.weight(g), 0.0390625);
        }
    }

    #[test]
    fn zero_genes_under_the_centred_map_leave_the_taught_outputs_exact() {
        let mut e = minimal("grasp", "combined");
        e.evolution.gene_map = GeneMap::Centred;
        let shape = NetworkShape::of(&e);
        let kin: Vec<f64> = (0..shape.kinesthetic_weights())
            .map(|i| ((i * 37 % 11) as f64 - 5.0) * 0.1)
            .collect();
        let mut taught =
            Network::new(shape, kin.clone(), vec![0.0; shape.genetic_weights()]).unwrap();
        let genes = vec![GeneMap::Centred.zero_gene(); shape.genetic_weights()];
        let mut zero = Network::from_genes(shape, kin, &genes).unwrap();
        let x = [0.3; SENSOR_INPUTS];
        let (mut a, mut b) = (vec![0.0; shape.outputs], vec![0.0; shape.outputs]);
        taught.forward(&x, &mut a);
        zero.forward(&x, &mut b);
        assert_eq!(a, b);
    }

    #[test]
    fn zero_weights_give_one_half_and_output_bias_is_used() {
        let shape = NetworkShape::of(&minimal("grasp", "combined"));
        let mut kin = vec![0.0; shape.kinesthetic_weights()];
        let n = kin.len();
        kin[n - 1] = 2.0; // last output's bias
        let mut net = Network::new(shape, kin, vec![0.0; shape.genetic_weights()]).unwrap();
        let mut out = vec![0.0; shape.outputs];
        net.forward(&[0.3; SENSOR_INPUTS], &mut out);
        assert!(out[..9].iter().all(|&y| (y - 0.5).abs() < 1e-12));
        assert!((out[9] - sigmoid(2.0)).abs() < 1e-12);
    }

    #[test]
    fn wrong_weight_counts_are_refused() {
        let shape = NetworkShape::of(&minimal("reach", "combined"));
        let err =
            Network::new(shape, vec![0.0; 264], vec![0.0; shape.genetic_weights()]).unwrap_err();
        assert_eq!(err.expected, 265);
    }

    #[test]
    fn the_demonstrated_joint_scale_widens_the_targets_range_within_the_joint() {
        let targets = vec![vec![0.2, 0.0, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.98, 1.0]; 1]
            .into_iter()
            .chain([vec![0.4, 0.1, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 1.0, 0.0]])
            .collect::<Vec<_>>();
        let scale = demonstrated_joint_scale(&targets);
        assert_eq!(scale.len(), JOINT_SCALE_PARAMETERS);
        // 0.2..0.4 widened by a quarter of itself and 0.01 on each side.
        assert!((scale[0] - 0.14).abs() < 1e-12 && (scale[1] - 0.46).abs() < 1e-12);
        // Clamped to the joint's range at 0 and at 1.
        assert_eq!(scale[2], 0.0);
        assert_eq!(scale[17], 1.0);
        // A joint the teacher never moved still gets an interval to correct in.
        assert!(scale[5] - scale[4] >= 0.02 - 1e-12);
    }

    #[test]
    fn an_untaught_network_with_a_demonstrated_scale_reads_the_whole_range() {
        let mut e = minimal("grasp", "combined");
        e.network.joint_scale = JointScale::Demonstrated;
        let shape = NetworkShape::of(&e);
        assert_eq!(
            shape.kinesthetic_weights(),
            shape.fitted_weights() + JOINT_SCALE_PARAMETERS
        );
        let thesis = NetworkShape {
            joint_scale: JointScale::Range,
            ..shape
        };
        let zero = |s: NetworkShape| {
            Network::new(
                s,
                vec![0.0; s.kinesthetic_weights()],
                vec![0.0; s.genetic_weights()],
            )
            .unwrap()
        };
        let (mut a, mut b) = (zero(shape), zero(thesis));
        let x = [0.3; SENSOR_INPUTS];
        let (mut ya, mut yb) = (vec![0.0; shape.outputs], vec![0.0; shape.outputs]);
        a.forward(&x, &mut ya);
        b.forward(&x, &mut yb);
        assert_eq!(ya, yb);
    }

    #[test]
    fn the_image_gain_amplifies_the_palm_offset_around_the_centre_and_clamps_it() {
        let mut e = minimal("grasp", "combined");
        e.network.image_gain = 10;
        let shape = NetworkShape::of(&e);
        let thesis = NetworkShape {
            image_gain: 1,
            ..shape
        };
        let weights: Vec<f64> = (0..shape.kinesthetic_weights())
            .map(|i| ((i * 37) % 11) as f64 / 10.0 - 0.5)
            .collect();
        let genetic = vec![0.0; shape.genetic_weights()];
        let mut amplified = Network::new(shape, weights.clone(), genetic.clone()).unwrap();
        let mut plain = Network::new(thesis, weights, genetic).unwrap();
        let mut x = [0.3; SENSOR_INPUTS];
        (x[0], x[1]) = (0.51, 0.42);
        let mut by_hand = x;
        (by_hand[0], by_hand[1]) = (0.6, 0.0);
        let (mut ya, mut yb) = (vec![0.0; shape.outputs], vec![0.0; shape.outputs]);
        amplified.forward(&x, &mut ya);
        plain.forward(&by_hand, &mut yb);
        for (a, b) in ya.iter().zip(&yb) {
            assert!((a - b).abs() < 1e-12, "{ya:?} vs {yb:?}");
        }
    }
}
