//! One batch of an Adam fit, pair by pair in the arithmetic and the batch's pairs together in
//! the loops: the forward pass of a lane's hidden units and of every output, and the
//! back-propagation of the batch's squared errors. Every activation and every gradient gets the
//! same IEEE 754 operations in the same order as a forward pass of one pair at a time
//! ([`Network::forward`]) and its back-propagation: each sum from −0.0 in its inputs' order, each
//! gradient added to pair by pair. Only the loops are turned, so that a batch's pairs (and a
//! row's weights) sit side by side in vector registers, and the sigmoids of a batch go through
//! [`exp_lanes`] together.

use crate::float::exp_lanes;
use crate::network::Network;

/// Pairs computed side by side.
const SLOTS: usize = 8;

/// A lane's kinesthetic hidden units, and its outputs.
type Units = std::ops::Range<usize>;
type Outs = std::ops::Range<usize>;

/// Adam's decay rates of the gradient's first and second moments, and the step's floor on their
/// root (Kingma & Ba's defaults).
pub(super) const BETA1: f64 = 0.9;
pub(super) const BETA2: f64 = 0.999;
const EPSILON: f64 = 1e-8;

/// One Adam step's numbers: the gradient's scale (one over the batch's residuals), the step size
/// and the moments' bias corrections 1 − β₁ᵗ, 1 − β₂ᵗ.
#[derive(Clone, Copy)]
pub(super) struct Step {
    pub(super) scale: f64,
    pub(super) rate: f64,
    pub(super) c1: f64,
    pub(super) c2: f64,
}

/// A lane's buffers for one batch: per pair of the batch, the inputs as the hidden units saw
/// them, both groups' activations, the outputs and their error terms.
pub(super) struct Batch {
    pub(super) seen: Vec<Vec<f64>>,
    pub(super) hidden: Vec<Vec<f64>>,
    pub(super) genetic: Vec<Vec<f64>>,
    labels: Vec<Vec<f64>>,
    pub(super) outputs: Vec<Vec<f64>>,
    /// ∂(weighted squared error)/∂(output activation), per pair and output.
    pub(super) output_terms: Vec<Vec<f64>>,
    /// Per pair, the back-propagated error of the lane's own hidden units.
    delta: Vec<Vec<f64>>,
    /// A group of `SLOTS` pairs' inputs (or hidden activations), one row per input (unit).
    across: Vec<[f64; SLOTS]>,
    /// Whether the CPU has AVX2, so that the kernels run in 4-value registers (the same bits:
    /// no fused multiply-adds, only wider registers).
    avx2: bool,
}

impl Batch {
    pub(super) fn new(network: &Network, batch: usize) -> Batch {
        let s = network.shape();
        let rows = |width: usize| vec![vec![0.0; width]; batch];
        Batch {
            seen: rows(s.inputs),
            hidden: rows(s.kinesthetic_hidden),
            genetic: rows(s.genetic_hidden),
            labels: rows(s.outputs),
            outputs: rows(s.outputs),
            output_terms: rows(s.outputs),
            delta: rows(s.kinesthetic_hidden),
            across: vec![[0.0; SLOTS]; s.inputs.max(s.kinesthetic_hidden)],
            avx2: has_avx2(),
        }
    }

    /// The batch's pairs, in slot order: `(standardised inputs, labels)`. The inputs are kept as
    /// the hidden units see them, with the genetic group's activations. Both rows are read here,
    /// together: in a shuffled order most miss the caches, and read side by side the misses
    /// overlap.
    pub(super) fn load<'a>(
        &mut self,
        network: &Network,
        pairs: impl Iterator<Item = (&'a [f64], &'a [f64])>,
    ) {
        for (slot, (input, label)) in pairs.enumerate() {
            self.labels[slot].copy_from_slice(label);
            if network.rescales_inputs() {
                network.scale_inputs(input, &mut self.seen[slot]);
            } else {
                self.seen[slot].copy_from_slice(input);
            }
            if !network.genetic_silent() {
                network.genetic_hidden_of(&self.seen[slot], &mut self.genetic[slot]);
            }
        }
    }

    /// The activations of kinesthetic hidden units `units` for the first `pairs` slots.
    pub(super) fn forward_hidden(
        &mut self,
        network: &Network,
        pairs: usize,
        units: std::ops::Range<usize>,
    ) {
        #[cfg(target_arch = "x86_64")]
        if self.avx2 {
            // SAFETY: `avx2` is set only where the CPU was found to have AVX2.
            #[allow(unsafe_code)]
            return unsafe { self.forward_hidden_avx2(network, pairs, units) };
        }
        self.forward_hidden_portable(network, pairs, units)
    }

    /// [`Batch::forward_hidden`] compiled for AVX2: the same operations, four values to a register.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn forward_hidden_avx2(
        &mut self,
        network: &Network,
        pairs: usize,
        units: std::ops::Range<usize>,
    ) {
        self.forward_hidden_portable(network, pairs, units)
    }

    #[inline(always)]
    fn forward_hidden_portable(
        &mut self,
        network: &Network,
        pairs: usize,
        units: std::ops::Range<usize>,
    ) {
        let d = network.shape().inputs;
        let stride = d + 1;
        let weights = network.kinesthetic();
        for first in (0..pairs).step_by(SLOTS) {
            let group = SLOTS.min(pairs - first);
            lay_across(&mut self.across, &self.seen[first..first + group]);
            for j in units.clone() {
                let sum = sums_across(&weights[j * stride..j * stride + d], &self.across);
                let bias = weights[j * stride + d];
                let activation = sum.map(|sum| -(bias + sum));
                let e = exp_lanes(activation);
                for (slot, hidden) in self.hidden[first..first + group].iter_mut().enumerate() {
                    hidden[j] = 1.0 / (1.0 + e[slot]);
                }
            }
        }
    }

    /// Outputs `outs` for the first `pairs` slots, from both groups' activations.
    pub(super) fn forward_outputs(&mut self, network: &Network, pairs: usize, outs: Outs) {
        #[cfg(target_arch = "x86_64")]
        if self.avx2 {
            // SAFETY: `avx2` is set only where the CPU was found to have AVX2.
            #[allow(unsafe_code)]
            return unsafe { self.forward_outputs_avx2(network, pairs, outs) };
        }
        self.forward_outputs_portable(network, pairs, outs)
    }

    /// [`Batch::forward_outputs`] compiled for AVX2: the same operations, four values to a register.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn forward_outputs_avx2(&mut self, network: &Network, pairs: usize, outs: Outs) {
        self.forward_outputs_portable(network, pairs, outs)
    }

    #[inline(always)]
    fn forward_outputs_portable(&mut self, network: &Network, pairs: usize, outs: Outs) {
        let s = *network.shape();
        let (k, o) = (s.kinesthetic_hidden, s.outputs);
        let start = (s.inputs + 1) * k;
        let k_out = &network.kinesthetic()[start..start + k * o];
        let bias = network.output_biases();
        for first in (0..pairs).step_by(SLOTS) {
            let group = SLOTS.min(pairs - first);
            let slots = first..first + group;
            lay_across(&mut self.across, &self.hidden[slots.clone()]);
            for out in outs.clone() {
                let sum = sums_across(&k_out[out * k..(out + 1) * k], &self.across);
                for (outputs, sum) in self.outputs[slots.clone()].iter_mut().zip(sum) {
                    outputs[out] = bias[out] + sum;
                }
            }
            if !network.genetic_silent() {
                for (outputs, genetic) in self.outputs[slots.clone()]
                    .iter_mut()
                    .zip(&self.genetic[slots.clone()])
                {
                    network.add_genetic_sums(genetic, outputs);
                }
            }
            for out in outs.clone() {
                let mut activation = [0.0; SLOTS];
                for (a, outputs) in activation.iter_mut().zip(&self.outputs[slots.clone()]) {
                    *a = -outputs[out];
                }
                let e = exp_lanes(activation);
                for (outputs, e) in self.outputs[slots.clone()].iter_mut().zip(e) {
                    outputs[out] = network.output_value(out, 1.0 / (1.0 + e));
                }
            }
        }
    }

    /// The error terms ∂(weighted squared error)/∂(output activation) of outputs `outs` for the
    /// first `pairs` slots, against their labels, from the outputs as they stand. `weights` are
    /// the outputs' weights in the loss.
    pub(super) fn error_terms(
        &mut self,
        network: &Network,
        pairs: usize,
        weights: &[f64],
        outs: Outs,
    ) {
        for ((target, y), terms) in self.labels[..pairs]
            .iter()
            .zip(&self.outputs)
            .zip(self.output_terms.iter_mut())
        {
            for out in outs.clone() {
                let e = target[out] - y[out];
                let sig = network.output_sigmoid(out, y[out]);
                // A weight of 1 leaves the product's bits as they are.
                terms[out] = -2.0 * e * network.output_span(out) * sig * (1.0 - sig) * weights[out];
            }
        }
    }

    /// Back-propagates the first `pairs` slots' squared errors, from every output and error
    /// term: adds to `grad` the derivatives for the weights and biases (when the group owns
    /// them) of outputs `outs` and for the input weights and biases of hidden units `units`, and
    /// each pair's squared error to `sse`.
    pub(super) fn back_propagate(
        &mut self,
        network: &Network,
        pairs: usize,
        units: Units,
        outs: Outs,
        grad: &mut [f64],
        sse: &mut f64,
    ) {
        #[cfg(target_arch = "x86_64")]
        if self.avx2 {
            // SAFETY: `avx2` is set only where the CPU was found to have AVX2.
            #[allow(unsafe_code)]
            return unsafe { self.back_propagate_avx2(network, pairs, units, outs, grad, sse) };
        }
        self.back_propagate_portable(network, pairs, units, outs, grad, sse)
    }

    /// [`Batch::back_propagate`] compiled for AVX2: the same operations, four values to a register.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn back_propagate_avx2(
        &mut self,
        network: &Network,
        pairs: usize,
        units: Units,
        outs: Outs,
        grad: &mut [f64],
        sse: &mut f64,
    ) {
        self.back_propagate_portable(network, pairs, units, outs, grad, sse)
    }

    #[inline(always)]
    fn back_propagate_portable(
        &mut self,
        network: &Network,
        pairs: usize,
        units: Units,
        outs: Outs,
        grad: &mut [f64],
        sse: &mut f64,
    ) {
        let s = *network.shape();
        let (d, k, o) = (s.inputs, s.kinesthetic_hidden, s.outputs);
        let hidden_out = (d + 1) * k;
        let bias_at = hidden_out + k * o;
        let (grad_in, rest) = grad.split_at_mut(hidden_out);
        let (grad_out, grad_bias) = rest.split_at_mut(k * o);
        let w_out = &network.kinesthetic()[hidden_out..bias_at];
        for (target, y) in self.labels[..pairs].iter().zip(&self.outputs) {
            let mut error = 0.0;
            for (t, y) in target.iter().zip(y) {
                let e = t - y;
                error += e * e;
            }
            *sse += error;
        }
        let terms = &self.output_terms[..pairs];
        let hidden = &self.hidden[..pairs];
        for out in outs {
            let row = &mut grad_out[out * k..(out + 1) * k];
            for (terms, hidden) in terms.iter().zip(hidden) {
                let g = terms[out];
                for (gw, &h) in row.iter_mut().zip(hidden) {
                    *gw += g * h;
                }
            }
            if !s.output_bias_in_genetic {
                for terms in terms {
                    grad_bias[out] += terms[out];
                }
            }
        }
        for (delta, terms) in self.delta[..pairs].iter_mut().zip(terms) {
            let delta = &mut delta[..units.len()];
            delta.fill(0.0);
            for (out, &g) in terms.iter().enumerate() {
                let row = &w_out[out * k + units.start..out * k + units.end];
                for (dh, &w) in delta.iter_mut().zip(row) {
                    *dh += g * w;
                }
            }
        }
        for (u, j) in units.enumerate() {
            let row = &mut grad_in[j * (d + 1)..(j + 1) * (d + 1)];
            let (row, bias) = row.split_at_mut(d);
            for ((delta, hidden), seen) in self.delta[..pairs].iter().zip(hidden).zip(&self.seen) {
                let h = hidden[j];
                let g = delta[u] * h * (1.0 - h);
                for (gw, &x) in row.iter_mut().zip(seen) {
                    *gw += g * x;
                }
                bias[0] += g;
            }
        }
    }

    /// One Adam step on weights `w`, with their moments `m` and `v`, from the batch's summed
    /// gradient `grad`.
    pub(super) fn adam_step(
        &self,
        w: &mut [f64],
        m: &mut [f64],
        v: &mut [f64],
        grad: &[f64],
        step: &Step,
    ) {
        #[cfg(target_arch = "x86_64")]
        if self.avx2 {
            // SAFETY: `avx2` is set only where the CPU was found to have AVX2.
            #[allow(unsafe_code)]
            return unsafe { adam_step_avx2(w, m, v, grad, step) };
        }
        adam_step_portable(w, m, v, grad, step);
    }
}

/// Lays up to [`SLOTS`] pairs' rows across: `across[i][slot]` is value `i` of row `slot`.
#[inline(always)]
fn lay_across(across: &mut [[f64; SLOTS]], rows: &[Vec<f64>]) {
    for (slot, row) in rows.iter().enumerate() {
        for (across, &x) in across.iter_mut().zip(row) {
            across[slot] = x;
        }
    }
}

/// `Σᵢ weights[i]·across[i][slot]` for every slot, each sum from −0.0 in `i`'s order (the bits
/// of `iter().sum()` of one pair's products).
#[inline(always)]
fn sums_across(weights: &[f64], across: &[[f64; SLOTS]]) -> [f64; SLOTS] {
    let mut sum = [-0.0f64; SLOTS];
    for (&w, x) in weights.iter().zip(across) {
        for (sum, &x) in sum.iter_mut().zip(x) {
            *sum += w * x;
        }
    }
    sum
}

/// Whether this CPU has AVX2.
pub(super) fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    return std::arch::is_x86_feature_detected!("avx2");
    #[cfg(not(target_arch = "x86_64"))]
    false
}

/// [`Batch::adam_step`] compiled for AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn adam_step_avx2(w: &mut [f64], m: &mut [f64], v: &mut [f64], grad: &[f64], step: &Step) {
    adam_step_portable(w, m, v, grad, step);
}

#[inline(always)]
fn adam_step_portable(w: &mut [f64], m: &mut [f64], v: &mut [f64], grad: &[f64], step: &Step) {
    let Step {
        scale,
        rate,
        c1,
        c2,
    } = *step;
    for (((w, m), v), &g) in w.iter_mut().zip(m).zip(v).zip(grad) {
        let g = g * scale;
        *m = BETA1 * *m + (1.0 - BETA1) * g;
        *v = BETA2 * *v + (1.0 - BETA2) * g * g;
        *w -= rate * (*m / c1) / ((*v / c2).sqrt() + EPSILON);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::network::NetworkShape;
    use crate::training::nguyen_widrow;
    use rand::{RngExt, SeedableRng};

    /// Where the CPU has AVX2, its kernels give the bits of the portable ones (which a CPU
    /// without it runs): a partial batch of pairs through every kernel and an Adam step.
    #[test]
    fn the_avx2_kernels_give_the_portable_kernels_bits() {
        if !has_avx2() {
            return;
        }
        let shape = NetworkShape {
            kinesthetic_hidden: 13,
            outputs: 10,
            ..NetworkShape::of(&crate::experiment::tests::minimal("grasp", "combined"))
        };
        let network = Network::new(
            shape,
            nguyen_widrow(&shape, 2),
            vec![0.0; shape.genetic_weights()],
        )
        .unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let pairs = 11;
        let rows: Vec<(Vec<f64>, Vec<f64>)> = (0..pairs)
            .map(|_| {
                let x = (0..shape.inputs)
                    .map(|_| rng.random_range(-2.0..2.0))
                    .collect();
                let t = (0..shape.outputs).map(|_| rng.random()).collect();
                (x, t)
            })
            .collect();
        let run = |avx2: bool| {
            let mut batch = Batch::new(&network, pairs);
            batch.avx2 = avx2;
            batch.load(&network, rows.iter().map(|(x, t)| (&x[..], &t[..])));
            batch.forward_hidden(&network, pairs, 0..shape.kinesthetic_hidden);
            batch.forward_outputs(&network, pairs, 0..shape.outputs);
            let n = shape.fitted_weights();
            let (mut grad, mut sse) = (vec![0.0; n], 0.0);
            let weights = vec![1.5; shape.outputs];
            batch.error_terms(&network, pairs, &weights, 0..shape.outputs);
            batch.back_propagate(&network, pairs, 2..9, 3..7, &mut grad, &mut sse);
            let mut w = network.kinesthetic()[..n].to_vec();
            let (mut m, mut v) = (vec![0.1; n], vec![0.2; n]);
            let step = Step {
                scale: 0.3,
                rate: 0.01,
                c1: 0.5,
                c2: 0.25,
            };
            batch.adam_step(&mut w, &mut m, &mut v, &grad, &step);
            let mut bits: Vec<u64> = [w, m, v, grad, vec![sse]]
                .concat()
                .iter()
                .map(|x| x.to_bits())
                .collect();
            for row in batch.hidden.iter().chain(&batch.outputs) {
                bits.extend(row.iter().map(|x| x.to_bits()));
            }
            bits
        };
        assert_eq!(run(true), run(false));
    }
}
