//! Fitting the kinesthetic group to demonstrations (docs/algorithm.md#fitting, thesis §2.3.4,
//! §4.4–4.5): anticipation pairs, Nguyen–Widrow initialisation and Levenberg–Marquardt with an
//! analytic Jacobian — or, not in the thesis, mini-batch Adam on standardised inputs for a wider
//! kinesthetic group ([`adam`]). The genetic group's weights stay exactly 0 throughout, so the taught network
//! is the combined network with a silent genetic group.

use nalgebra::{DMatrix, DVector};

use std::sync::atomic::{AtomicU64, AtomicUsize};

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::demonstration::Demonstration;
use crate::experiment::OutputWeights;
use crate::network::{ARM_OUTPUTS, Network, NetworkShape, arm_output_target};
use crate::phase::phase_code;

mod adam_batch;

/// Training pairs: inputs at t, the posture the network should command.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Dataset {
    /// The network's inputs: the 22 sensor inputs, then the fed-back phase units' values.
    pub inputs: Vec<Vec<f64>>,
    pub targets: Vec<Vec<f64>>,
}

impl Dataset {
    /// Pairs of one demonstration with anticipation `tau`: inputs at t → posture at t + τ; the
    /// last τ inputs map to the last posture (thesis Fig. 4.6), so the taught arm heads for the
    /// goal rather than drifting when it is close.
    ///
    /// With `phase_units` the teacher forces the recurrence: the phase outputs at t are taught the
    /// code of the teacher's phase at t + τ (the step the posture target comes from), and the
    /// phase inputs at t are given what the outputs were taught at t − 1 — the code of phase
    /// 0 (approach) at t = 0, where a trial starts — so the fit stays a feed-forward map.
    ///
    /// With `arm_offset` (`[network] arm_offset`) the arm targets are the offsets that take the
    /// posture at t to the one at t + τ ([`arm_output_target`]). With `finger_input` the
    /// finger command of the step is an input, with `clock_steps` the clock on a task of that
    /// many steps ([`crate::network::clock`]).
    pub fn add(
        &mut self,
        demo: &Demonstration,
        tau: usize,
        phase_units: usize,
        arm_offset: Option<f64>,
        finger_input: bool,
        clock_steps: Option<u32>,
    ) {
        let n = demo.inputs.len();
        if n == 0 {
            return;
        }
        let code = |step: usize| {
            let mut c = vec![0.0; phase_units];
            phase_code(
                phase_units,
                usize::from(demo.phases[step.min(n - 1)]),
                &mut c,
            );
            c
        };
        let mut fed_back = vec![0.0; phase_units];
        phase_code(phase_units, 0, &mut fed_back);
        for t in 0..n {
            let mut input = demo.inputs[t].to_vec();
            if finger_input {
                // What the fingers were commanded when the inputs were read: the recorded posture.
                input.push(demo.postures[t].get(ARM_OUTPUTS).copied().unwrap_or(0.0));
            }
            if let Some(steps) = clock_steps {
                // The clock input on the task's length, as a trial reads it.
                input.push(crate::network::clock(t as u32, steps));
            }
            input.extend_from_slice(&fed_back);
            self.inputs.push(input);
            let mut target = demo.postures[(t + tau).min(n - 1)].clone();
            if arm_offset.is_some() {
                for (i, v) in target.iter_mut().take(ARM_OUTPUTS).enumerate() {
                    *v = arm_output_target(arm_offset, demo.postures[t][i], *v);
                }
            }
            if phase_units > 0 {
                fed_back = code(t + tau);
                target.extend_from_slice(&fed_back);
            }
            self.targets.push(target);
        }
    }

    pub fn len(&self) -> usize {
        self.inputs.len()
    }

    pub fn is_empty(&self) -> bool {
        self.inputs.is_empty()
    }
}

/// Nguyen–Widrow initial kinesthetic weights: input→hidden vectors of norm β = K^(1/D) with
/// biases uniform in [−β, β]; hidden→output weights and output biases uniform in [−0.5, 0.5].
pub fn nguyen_widrow(shape: &NetworkShape, seed: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (d, k) = (shape.inputs, shape.kinesthetic_hidden);
    let beta = crate::float::pow(k as f64, 1.0 / d as f64);
    let mut w = Vec::with_capacity(shape.kinesthetic_weights());
    for _ in 0..k {
        let v: Vec<f64> = (0..d).map(|_| rng.random::<f64>() - 0.5).collect();
        let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt().max(1e-12);
        w.extend(v.iter().map(|x| beta * x / norm));
        w.push(beta * (2.0 * rng.random::<f64>() - 1.0));
    }
    let rest = shape.fitted_weights() - w.len();
    w.extend((0..rest).map(|_| rng.random::<f64>() - 0.5));
    // A demonstrated joint scale is not drawn: teaching sets it from the demonstrations.
    w.resize(shape.kinesthetic_weights(), 0.0);
    w
}

/// A dense Jacobian, row-major: one row per (pair, output), one column per kinesthetic weight.
#[derive(Clone, Debug, PartialEq)]
pub struct Jacobian {
    pub rows: usize,
    pub cols: usize,
    pub data: Vec<f64>,
}

impl std::ops::Index<(usize, usize)> for Jacobian {
    type Output = f64;
    fn index(&self, (r, c): (usize, usize)) -> &f64 {
        &self.data[r * self.cols + c]
    }
}

impl std::ops::IndexMut<(usize, usize)> for Jacobian {
    fn index_mut(&mut self, (r, c): (usize, usize)) -> &mut f64 {
        &mut self.data[r * self.cols + c]
    }
}

impl Jacobian {
    /// `JᵀJ`, by a cache-blocked matrix product (the one costly step of an LM iteration:
    /// 32000 × 274² multiply-adds for grasping).
    pub fn gram(&self) -> DMatrix<f64> {
        let n = self.cols;
        let mut c = vec![0.0; n * n];
        gram_into(self.rows, n, &self.data, &mut c);
        DMatrix::from_row_slice(n, n, &c)
    }

    /// `Jᵀe`.
    pub fn transpose_times(&self, e: &DVector<f64>) -> DVector<f64> {
        let mut out = DVector::zeros(self.cols);
        for (r, row) in self.data.chunks_exact(self.cols).enumerate() {
            let er = e[r];
            for (o, v) in out.iter_mut().zip(row) {
                *o += v * er;
            }
        }
        out
    }
}

/// The Jacobian of every output of every pair with respect to the fitted kinesthetic weights
/// (rows: pair-major, output-minor), and the residuals `target − output`.
pub fn jacobian(network: &mut Network, data: &Dataset) -> (Jacobian, DVector<f64>) {
    let s = *network.shape();
    let (d, k, o) = (s.inputs, s.kinesthetic_hidden, s.outputs);
    let rows = data.len() * o;
    let cols = s.fitted_weights();
    let mut j = Jacobian {
        rows,
        cols,
        data: vec![0.0; rows * cols],
    };
    let mut e = DVector::<f64>::zeros(rows);
    let mut y = vec![0.0; o];
    let hidden_out = (d + 1) * k;
    let bias_at = hidden_out + k * o;
    for (p, (x, target)) in data.inputs.iter().zip(&data.targets).enumerate() {
        network.forward(x, &mut y);
        let h = network.kinesthetic_hidden().to_vec();
        let w = network.kinesthetic();
        let x = network.scaled_input(x);
        for out in 0..o {
            let row = p * o + out;
            e[row] = target[out] - y[out];
            let sig = network.output_sigmoid(out, y[out]);
            let dy = network.output_span(out) * sig * (1.0 - sig);
            // hidden → output weights and the output bias
            for hh in 0..k {
                j[(row, hidden_out + out * k + hh)] = dy * h[hh];
            }
            if !s.output_bias_in_genetic {
                j[(row, bias_at + out)] = dy;
            }
            // input → hidden weights through each hidden unit
            for hh in 0..k {
                let g = dy * w[hidden_out + out * k + hh] * h[hh] * (1.0 - h[hh]);
                let base = hh * (d + 1);
                for i in 0..d {
                    j[(row, base + i)] = g * x[i];
                }
                j[(row, base + d)] = g;
            }
        }
    }
    (j, e)
}

/// Mean squared error of the network on the data.
pub fn mse(network: &mut Network, data: &Dataset) -> f64 {
    let o = network.shape().outputs;
    let mut y = vec![0.0; o];
    let mut sum = 0.0;
    for (x, t) in data.inputs.iter().zip(&data.targets) {
        network.forward(x, &mut y);
        sum += y.iter().zip(t).map(|(a, b)| (a - b) * (a - b)).sum::<f64>();
    }
    sum / (data.len() * o).max(1) as f64
}

/// How the fit went.
#[derive(Clone, Debug, PartialEq)]
pub struct Fit {
    /// Mean squared error after each iteration (index 0: before the first).
    pub mse: Vec<f64>,
    /// λ after each iteration.
    pub lambda: Vec<f64>,
    /// Every step tried: the λ it used and whether it lowered the error.
    pub attempts: Vec<(f64, bool)>,
    /// Rows × columns of the Jacobian.
    pub jacobian_shape: [usize; 2],
}

/// Levenberg–Marquardt on the kinesthetic weights: `Δ = (JᵀJ + λI)⁻¹ Jᵀe` by Cholesky, λ from
/// 0.1, ÷10 after a step that lowers the error, ×10 and retry after one that does not. Stops
/// when the MSE is below `tolerance`, after `max_iterations`, or when λ runs away.
pub fn levenberg_marquardt(
    network: &mut Network,
    data: &Dataset,
    max_iterations: usize,
    tolerance: f64,
    mut progress: impl FnMut(usize, f64, f64),
) -> Fit {
    let mut lambda = 0.1;
    let mut current = mse(network, data);
    let shape = [
        data.len() * network.shape().outputs,
        network.shape().fitted_weights(),
    ];
    let mut fit = Fit {
        mse: vec![current],
        lambda: vec![lambda],
        attempts: Vec::new(),
        jacobian_shape: shape,
    };
    for iteration in 1..=max_iterations {
        if current < tolerance {
            break;
        }
        let (j, e) = jacobian(network, data);
        let jtj = j.gram();
        let jte = j.transpose_times(&e);
        let before = network.kinesthetic().to_vec();
        loop {
            let mut a = jtj.clone();
            for i in 0..a.nrows() {
                a[(i, i)] += lambda;
            }
            let step = a.cholesky().map(|c| c.solve(&jte));
            if let Some(step) = step {
                for (w, (w0, dw)) in network
                    .kinesthetic_mut()
                    .iter_mut()
                    .zip(before.iter().zip(step.iter()))
                {
                    *w = w0 + dw;
                }
                let trial = mse(network, data);
                fit.attempts.push((lambda, trial < current));
                if trial < current {
                    current = trial;
                    lambda = (lambda / 10.0).max(1e-12);
                    break;
                }
            } else {
                fit.attempts.push((lambda, false));
            }
            network.kinesthetic_mut().copy_from_slice(&before);
            lambda *= 10.0;
            if lambda > 1e10 {
                break;
            }
        }
        fit.mse.push(current);
        fit.lambda.push(lambda);
        progress(iteration, current, lambda);
        if lambda > 1e10 {
            break;
        }
    }
    fit
}

/// Mini-batch Adam on the kinesthetic weights (`[teaching] fitter = "adam"`; Kingma & Ba 2015;
/// not in the thesis): `epochs` passes over the pairs in an order shuffled by `seed`, batches of
/// `batch` pairs, the step size falling from `learning_rate` to a hundredth of it along a cosine.
/// Levenberg–Marquardt's cost grows with the square of the weights (its `JᵀJ`); Adam's only
/// linearly, which is what lets a wider kinesthetic group be fitted to DAgger's growing data in
/// seconds.
///
/// The hidden units are shared out among up to `threads` threads ([`adam_lane`]); the fit is the
/// same to the bit on any number of them, as it is for a given seed.
pub fn adam(
    network: &mut Network,
    data: &Dataset,
    config: &crate::experiment::AdamConfig,
    epochs: usize,
    seed: u64,
    threads: usize,
    mut progress: impl FnMut(usize, f64, f64),
) -> Fit {
    let shape = *network.shape();
    let n = shape.fitted_weights();
    let mut fit = Fit {
        mse: vec![mse(network, data)],
        lambda: vec![config.learning_rate],
        attempts: Vec::new(),
        jacobian_shape: [data.len() * shape.outputs, n],
    };
    if data.is_empty() {
        return fit;
    }
    let (mean, spread, standard) = standardise(network, data);
    let weights = output_weights(config.output_weights, data, shape.outputs);
    let lanes = threads
        .min(shape.kinesthetic_hidden / UNITS_PER_LANE)
        .max(1);
    let shared = LaneShare::new(&shape, config.batch.max(1), lanes);
    // Each pair's inputs and labels in one row of two flat tables: a shuffled batch then reads
    // one run of memory per pair, not a vector's header and then its elements.
    let fit_data = FitData {
        inputs: &standard.concat(),
        targets: &data.targets.concat(),
        weights: &weights,
        config,
        epochs,
        seed,
    };
    let helpers: Vec<Vec<f64>> = std::thread::scope(|scope| {
        // Taken before the helpers start: if one cannot be spawned, the unwinding poisons the
        // barrier, and the helpers already waiting on it stop instead of spinning for ever.
        let _guard = shared.barrier.poison_on_panic();
        let helpers: Vec<_> = (1..lanes)
            .map(|lane| {
                let mut copy = network.clone();
                let (shared, fit_data) = (&shared, &fit_data);
                scope.spawn(move || {
                    let _guard = shared.barrier.poison_on_panic();
                    adam_lane(lane, &mut copy, fit_data, shared, |_, _, _| {});
                    copy.kinesthetic().to_vec()
                })
            })
            .collect();
        adam_lane(0, network, &fit_data, &shared, |epoch, running, rate| {
            fit.mse.push(running);
            fit.lambda.push(rate);
            progress(epoch, running, rate);
        });
        helpers
            .into_iter()
            .map(|h| h.join().expect("a fitting lane panicked"))
            .collect()
    });
    // Each lane ends with the last word on its own units' input weights and its own outputs'.
    for (lane, weights) in helpers.iter().enumerate() {
        for range in shared.owned(lane + 1) {
            network.kinesthetic_mut()[range.clone()].copy_from_slice(&weights[range]);
        }
    }
    fold_standardisation(network, &mean, &spread, Fold::Out);
    if let Some(last) = fit.mse.last_mut() {
        *last = mse(network, data);
    }
    fit
}

/// The fewest hidden units given a thread of their own in an Adam fit, so that a lane computes
/// more than it spends meeting the others every batch. Measured only at 16 units a lane (32
/// units in 2 lanes fit 1.4× faster than in one on a 2-core EPYC); 8 is a guess at where that
/// stops paying.
const UNITS_PER_LANE: usize = 8;

/// What every lane of an Adam fit reads: the standardised pairs and the schedule.
struct FitData<'a> {
    /// The standardised inputs, a row of `inputs` values per pair.
    inputs: &'a [f64],
    /// The labels, a row of `outputs` values per pair.
    targets: &'a [f64],
    /// Each output's weight in the loss (`[teaching.adam] output_weights`).
    weights: &'a [f64],
    config: &'a crate::experiment::AdamConfig,
    epochs: usize,
    seed: u64,
}

/// How the lanes of an Adam fit share the kinesthetic hidden units and the outputs out, and
/// what they pass each other batch by batch: each lane's hidden activations, its outputs and
/// their error terms for every pair of the batch, and its outputs' weights after the batch's
/// step, each in one of two buffers by the batch's parity, so that two barriers per batch are
/// enough (one after the activations, one after the outputs; a lane's new weights are read
/// after the next batch's first).
struct LaneShare {
    shape: NetworkShape,
    /// Where lane j's units start; the last entry is the unit count.
    bounds: Vec<usize>,
    /// Where lane j's outputs start; the last entry is the output count.
    output_bounds: Vec<usize>,
    /// Per parity, per batch slot, every unit's activation.
    hidden: [Vec<AtomicU64>; 2],
    /// Per parity, per batch slot, every output and its error term.
    outputs: [Vec<AtomicU64>; 2],
    /// Per parity, every output weight and bias after the batch's step (each lane writes its
    /// own outputs').
    output_weights: [Vec<AtomicU64>; 2],
    barrier: SpinBarrier,
}

impl LaneShare {
    fn new(shape: &NetworkShape, batch: usize, lanes: usize) -> LaneShare {
        let zeros = |len: usize| (0..len).map(|_| AtomicU64::new(0)).collect::<Vec<_>>();
        // One lane trades nothing.
        let both = |len: usize| {
            if lanes > 1 {
                [zeros(len), zeros(len)]
            } else {
                [Vec::new(), Vec::new()]
            }
        };
        let (k, o) = (shape.kinesthetic_hidden, shape.outputs);
        LaneShare {
            shape: *shape,
            bounds: (0..=lanes).map(|j| j * k / lanes).collect(),
            output_bounds: (0..=lanes).map(|j| j * o / lanes).collect(),
            hidden: both(batch * k),
            outputs: both(batch * o * 2),
            output_weights: both(k * o + o),
            barrier: SpinBarrier::new(lanes),
        }
    }

    fn lanes(&self) -> usize {
        self.bounds.len() - 1
    }

    fn units(&self, lane: usize) -> std::ops::Range<usize> {
        self.bounds[lane]..self.bounds[lane + 1]
    }

    fn outputs(&self, lane: usize) -> std::ops::Range<usize> {
        self.output_bounds[lane]..self.output_bounds[lane + 1]
    }

    /// The weights only lane `lane` updates: its units' input weights and biases, its outputs'
    /// weights, and its outputs' biases where the kinesthetic group has them.
    fn owned(&self, lane: usize) -> [std::ops::Range<usize>; 3] {
        let s = &self.shape;
        let (stride, k) = (s.inputs + 1, s.kinesthetic_hidden);
        let units = self.units(lane);
        let outs = self.outputs(lane);
        let (rows, bias_at) = (stride * k, stride * k + k * s.outputs);
        let biases = if s.output_bias_in_genetic {
            0..0
        } else {
            bias_at + outs.start..bias_at + outs.end
        };
        [
            units.start * stride..units.end * stride,
            rows + outs.start * k..rows + outs.end * k,
            biases,
        ]
    }

    /// Where lane `lane`'s outputs' weights and biases sit in `output_weights`.
    fn owned_output_weights(&self, lane: usize) -> [std::ops::Range<usize>; 2] {
        let start = (self.shape.inputs + 1) * self.shape.kinesthetic_hidden;
        let [_, rows, biases] = self.owned(lane);
        let shift = |r: std::ops::Range<usize>| r.start - start..r.end - start;
        [shift(rows), shift(biases)]
    }
}

/// Lane `lane` of an Adam fit, on its own copy of the network. Every lane walks the same
/// seeded schedule and, of every batch, computes its own hidden units' activations for all the
/// pairs and trades them for the other lanes'; then its own outputs and their error terms, and
/// trades those; then back-propagates into its own units' input weights and its own outputs'
/// weights, steps them, and hands its outputs' new weights to the other lanes for the next
/// batch. Every weight's gradient is summed in pair order and every activation computed as one
/// thread computes it, so the fit has the same bits on any number of lanes. Lane 0 hears each
/// epoch's running error and step size.
fn adam_lane(
    lane: usize,
    network: &mut Network,
    data: &FitData<'_>,
    shared: &LaneShare,
    mut on_epoch: impl FnMut(usize, f64, f64),
) {
    use adam_batch::{BETA1, BETA2};
    use rand::seq::SliceRandom;
    let shape = *network.shape();
    let (d, k, o) = (shape.inputs, shape.kinesthetic_hidden, shape.outputs);
    let n = shape.fitted_weights();
    let hidden_out = (d + 1) * k;
    let lanes = shared.lanes();
    let (units, outs) = (shared.units(lane), shared.outputs(lane));
    let updated = shared.owned(lane);
    let others: Vec<_> = (0..lanes).filter(|&j| j != lane).collect();
    let config = data.config;
    let batch = config.batch.max(1);
    let mut rng = ChaCha8Rng::seed_from_u64(data.seed);
    let input = |p: usize| &data.inputs[p * d..(p + 1) * d];
    let target = |p: usize| &data.targets[p * o..(p + 1) * o];
    let mut order: Vec<usize> = (0..data.inputs.len() / d).collect();
    let (mut m, mut v) = (vec![0.0; n], vec![0.0; n]);
    let mut grad = vec![0.0; n];
    let mut pairs = adam_batch::Batch::new(network, batch);
    let steps_per_epoch = order.len().div_ceil(batch);
    let total = (data.epochs * steps_per_epoch).max(1) as f64;
    let mut t = 0u64;
    for epoch in 1..=data.epochs {
        order.shuffle(&mut rng);
        let mut sse = 0.0;
        let mut rate = config.learning_rate;
        for chunk in order.chunks(batch) {
            let parity = (t % 2) as usize;
            let len = chunk.len();
            pairs.load(network, chunk.iter().map(|&p| (input(p), target(p))));
            pairs.forward_hidden(network, len, units.clone());
            if lanes > 1 {
                // Every unit's activations, and the other lanes' outputs' weights as the last
                // batch's step left them.
                let to_hidden = &shared.hidden[parity];
                for (slot, h) in pairs.hidden[..len].iter().enumerate() {
                    publish(&to_hidden[slot * k..][units.clone()], &h[units.clone()]);
                }
                shared.barrier.wait();
                for (slot, h) in pairs.hidden[..len].iter_mut().enumerate() {
                    for &j in &others {
                        let theirs = shared.units(j);
                        read(&mut h[theirs.clone()], &to_hidden[slot * k..][theirs]);
                    }
                }
                if t > 0 {
                    let last = &shared.output_weights[1 - parity];
                    let w = &mut network.kinesthetic_mut()[hidden_out..];
                    for &j in &others {
                        for range in shared.owned_output_weights(j) {
                            read(&mut w[range.clone()], &last[range]);
                        }
                    }
                }
            }
            pairs.forward_outputs(network, len, outs.clone());
            pairs.error_terms(network, len, data.weights, outs.clone());
            if lanes > 1 {
                // Every output and error term.
                let to_outputs = &shared.outputs[parity];
                for slot in 0..len {
                    let row = &to_outputs[slot * 2 * o..(slot + 1) * 2 * o];
                    publish(&row[outs.clone()], &pairs.outputs[slot][outs.clone()]);
                    publish(
                        &row[o..][outs.clone()],
                        &pairs.output_terms[slot][outs.clone()],
                    );
                }
                shared.barrier.wait();
                for slot in 0..len {
                    let row = &to_outputs[slot * 2 * o..(slot + 1) * 2 * o];
                    for &j in &others {
                        let theirs = shared.outputs(j);
                        read(
                            &mut pairs.outputs[slot][theirs.clone()],
                            &row[theirs.clone()],
                        );
                        read(
                            &mut pairs.output_terms[slot][theirs.clone()],
                            &row[o..][theirs],
                        );
                    }
                }
            }
            grad.fill(0.0);
            pairs.back_propagate(
                network,
                len,
                units.clone(),
                outs.clone(),
                &mut grad,
                &mut sse,
            );
            let scale = 1.0 / (len * o) as f64;
            let progress_share = t as f64 / total;
            rate = config.learning_rate
                * (0.01
                    + 0.99
                        * 0.5
                        * (1.0 + crate::float::cos(std::f64::consts::PI * progress_share)));
            t += 1;
            let (c1, c2) = (
                1.0 - crate::float::pow(BETA1, t as f64),
                1.0 - crate::float::pow(BETA2, t as f64),
            );
            let w = network.kinesthetic_mut();
            let step = adam_batch::Step {
                scale,
                rate,
                c1,
                c2,
            };
            for range in &updated {
                let r = range.clone();
                pairs.adam_step(
                    &mut w[r.clone()],
                    &mut m[r.clone()],
                    &mut v[r.clone()],
                    &grad[r],
                    &step,
                );
            }
            if lanes > 1 {
                let to_weights = &shared.output_weights[parity];
                for range in shared.owned_output_weights(lane) {
                    publish(&to_weights[range.clone()], &w[hidden_out..][range]);
                }
            }
        }
        // The epoch's running error (weights moving within it), cheaper than another pass.
        on_epoch(epoch, sse / (order.len() * o) as f64, rate);
    }
}

/// Stores `values` for another lane to [`read`] after the next barrier.
fn publish(to: &[AtomicU64], values: &[f64]) {
    for (to, v) in to.iter().zip(values) {
        to.store(v.to_bits(), std::sync::atomic::Ordering::Relaxed);
    }
}

/// What another lane [`publish`]ed before the last barrier.
fn read(values: &mut [f64], from: &[AtomicU64]) {
    for (v, from) in values.iter_mut().zip(from) {
        *v = f64::from_bits(from.load(std::sync::atomic::Ordering::Relaxed));
    }
}

/// A barrier for the lanes of one fit, which meet once per batch — every few microseconds,
/// too often to sleep and be woken (`std::sync::Barrier`'s futex costs about as much as a
/// batch): a lane that arrives early spins, then yields, until the last one arrives. A lane
/// that panics poisons it, so that the others panic too instead of waiting for ever.
struct SpinBarrier {
    lanes: usize,
    arrived: AtomicUsize,
    generation: AtomicUsize,
    poisoned: std::sync::atomic::AtomicBool,
}

impl SpinBarrier {
    fn new(lanes: usize) -> SpinBarrier {
        SpinBarrier {
            lanes,
            arrived: AtomicUsize::new(0),
            generation: AtomicUsize::new(0),
            poisoned: std::sync::atomic::AtomicBool::new(false),
        }
    }

    fn wait(&self) {
        use std::sync::atomic::Ordering::{AcqRel, Acquire, Relaxed, Release};
        let generation = self.generation.load(Acquire);
        if self.arrived.fetch_add(1, AcqRel) + 1 == self.lanes {
            self.arrived.store(0, Relaxed);
            self.generation.fetch_add(1, Release);
            return;
        }
        let mut spins = 0u32;
        while self.generation.load(Acquire) == generation {
            assert!(
                !self.poisoned.load(Relaxed),
                "another lane of the fit panicked"
            );
            // About 10–50 µs of spinning: the other lanes of a batch arrive within a few µs
            // when each has a core. Past that they are likely waiting for one (a busy machine),
            // and spinning would only keep them off it.
            if spins < 1 << 10 {
                spins += 1;
                std::hint::spin_loop();
            } else {
                std::thread::yield_now();
            }
        }
    }

    /// Poisons the barrier if dropped while its thread unwinds.
    fn poison_on_panic(&self) -> impl Drop + '_ {
        struct Guard<'a>(&'a SpinBarrier);
        impl Drop for Guard<'_> {
            fn drop(&mut self) {
                if std::thread::panicking() {
                    self.0
                        .poisoned
                        .store(true, std::sync::atomic::Ordering::Relaxed);
                }
            }
        }
        Guard(self)
    }
}

/// Each output's weight in an Adam fit's loss ([`OutputWeights`]): all 1, or the inverse of the
/// variance of its labels over `data`, each spread at least [`LEAST_TARGET_SPREAD`], scaled to a
/// mean of 1.
fn output_weights(rule: OutputWeights, data: &Dataset, outputs: usize) -> Vec<f64> {
    match rule {
        OutputWeights::Equal => vec![1.0; outputs],
        OutputWeights::Spread => {
            let (_, var) = column_moments(&data.targets, outputs);
            let inverse: Vec<f64> = var
                .iter()
                .map(|v| 1.0 / v.max(LEAST_TARGET_SPREAD * LEAST_TARGET_SPREAD))
                .collect();
            let scale = outputs as f64 / inverse.iter().sum::<f64>();
            inverse.iter().map(|w| w * scale).collect()
        }
    }
}

/// The least spread of an output's labels that `output_weights = "spread"` weights by: 1 % of
/// the output's range, so that an output whose labels hardly move is not made the whole loss.
const LEAST_TARGET_SPREAD: f64 = 0.01;

/// Adam's steps are per weight; with inputs in [0, 1] that barely vary (a joint's share of its
/// range, an image offset near 0.5) the error surface is badly conditioned along them. The fit
/// runs on inputs standardised by the pairs' own mean and spread, and the affine map is folded
/// into the input weights and biases before (here) and after (`Fold::Out`) — the same network,
/// written in better coordinates. Returns the mean, the spread and the standardised inputs.
fn standardise(network: &mut Network, data: &Dataset) -> (Vec<f64>, Vec<f64>, Vec<Vec<f64>>) {
    let (mean, spread) = input_statistics(data, network.shape().inputs);
    fold_standardisation(network, &mean, &spread, Fold::In);
    let standard = data
        .inputs
        .iter()
        .map(|x| {
            x.iter()
                .zip(mean.iter().zip(&spread))
                .map(|(v, (m, s))| (v - m) / s)
                .collect()
        })
        .collect();
    (mean, spread, standard)
}

/// Each input's mean and standard deviation over the pairs (a spread of at least 10⁻³, so that
/// an input that never varies is left as it is).
fn input_statistics(data: &Dataset, d: usize) -> (Vec<f64>, Vec<f64>) {
    let (mean, var) = column_moments(&data.inputs, d);
    let spread = var.iter().map(|v| v.sqrt().max(1e-3)).collect();
    (mean, spread)
}

/// The mean and variance of each of the first `d` columns of `rows`.
fn column_moments(rows: &[Vec<f64>], d: usize) -> (Vec<f64>, Vec<f64>) {
    let n = rows.len().max(1) as f64;
    let mut mean = vec![0.0; d];
    for x in rows {
        for (m, v) in mean.iter_mut().zip(x) {
            *m += v / n;
        }
    }
    let mut var = vec![0.0; d];
    for x in rows {
        for ((s, v), m) in var.iter_mut().zip(x).zip(&mean) {
            *s += (v - m) * (v - m) / n;
        }
    }
    (mean, var)
}

/// Which way [`fold_standardisation`] rewrites the input weights.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Fold {
    /// From raw inputs to standardised ones.
    In,
    /// Back.
    Out,
}

/// Rewrites the kinesthetic input weights so that the network computes the same hidden
/// activations from standardised inputs `(x − mean)/spread` as before from raw `x` (`In`), or
/// the reverse (`Out`): `w' = w·spread, b' = b + Σ w·mean` and its inverse.
fn fold_standardisation(network: &mut Network, mean: &[f64], spread: &[f64], fold: Fold) {
    let s = *network.shape();
    let (d, k) = (s.inputs, s.kinesthetic_hidden);
    let w = network.kinesthetic_mut();
    for h in 0..k {
        let unit = &mut w[h * (d + 1)..(h + 1) * (d + 1)];
        match fold {
            Fold::In => {
                let shift: f64 = (0..d).map(|i| unit[i] * mean[i]).sum();
                unit[d] += shift;
                for i in 0..d {
                    unit[i] *= spread[i];
                }
            }
            Fold::Out => {
                for i in 0..d {
                    unit[i] /= spread[i];
                }
                let shift: f64 = (0..d).map(|i| unit[i] * mean[i]).sum();
                unit[d] -= shift;
            }
        }
    }
}

/// `C = AᵀA` for a row-major `rows × n` matrix A, into row-major `n × n` C.
fn gram_into(rows: usize, n: usize, a: &[f64], c: &mut [f64]) {
    assert_eq!(a.len(), rows * n);
    assert_eq!(c.len(), n * n);
    let stride = n as isize;
    // Aᵀ is n × rows with row stride 1 and column stride n; A is rows × n with row stride n.
    matrixmultiply_dgemm(n, rows, n, a, (1, stride), a, (stride, 1), c, (stride, 1));
}

#[allow(clippy::too_many_arguments)]
fn matrixmultiply_dgemm(
    m: usize,
    k: usize,
    n: usize,
    a: &[f64],
    (rsa, csa): (isize, isize),
    b: &[f64],
    (rsb, csb): (isize, isize),
    c: &mut [f64],
    (rsc, csc): (isize, isize),
) {
    // matrixmultiply's entry point is `unsafe` because it takes raw pointers and strides; the
    // asserts above guarantee every index it forms lies inside the slices.
    #[allow(unsafe_code)]
    unsafe {
        matrixmultiply::dgemm(
            m,
            k,
            n,
            1.0,
            a.as_ptr(),
            rsa,
            csa,
            b.as_ptr(),
            rsb,
            csb,
            0.0,
            c.as_mut_ptr(),
            rsc,
            csc,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiment::tests::minimal;
    use crate::network::SENSOR_INPUTS;

    fn small_shape() -> NetworkShape {
        NetworkShape {
            inputs: SENSOR_INPUTS,
            kinesthetic_hidden: 3,
            genetic_hidden: 2,
            outputs: 2,
            output_bias_in_genetic: false,
            phase_units: 0,
            finger_input: false,
            clock_input: false,
            gene_map: Default::default(),
            joint_scale: Default::default(),
            image_gain: 1,
        }
    }

    /// A grasping-sized shape (9 arm outputs and the finger) with a demonstrated joint scale and
    /// amplified image inputs.
    fn scaled_shape() -> NetworkShape {
        NetworkShape {
            outputs: ARM_OUTPUTS + 1,
            joint_scale: crate::experiment::JointScale::Demonstrated,
            image_gain: 10,
            ..small_shape()
        }
    }

    /// `shape`'s Nguyen–Widrow weights with the arm joints scaled to [0.2, 0.45].
    fn scaled_network(shape: NetworkShape, seed: u64) -> Network {
        let mut w = nguyen_widrow(&shape, seed);
        let fitted = shape.fitted_weights();
        for pair in w[fitted..].chunks_exact_mut(2) {
            pair.copy_from_slice(&[0.2, 0.45]);
        }
        Network::new(shape, w, vec![0.0; shape.genetic_weights()]).unwrap()
    }

    /// Back-propagation of one pair's squared error after its forward pass, as the fit computed it
    /// pair by pair before its batches (`adam_batch`) — the oracle they must match to the bit: adds to `grad` the
    /// derivatives for every output weight and bias (when the group owns them) and for the input
    /// weights and biases of hidden units `units`; returns the pair's squared error. `x` is the
    /// input the hidden units saw, `hidden` their activations, `y` the outputs. Each weight's
    /// gradient gets one product per pair, so a fit that shares the units out among threads adds,
    /// weight by weight, exactly what one thread would.
    #[allow(clippy::too_many_arguments)] // one pair's forward state; a struct would only rename it
    fn back_propagate(
        network: &Network,
        x: &[f64],
        hidden: &[f64],
        target: &[f64],
        y: &[f64],
        weights: &[f64],
        units: std::ops::Range<usize>,
        delta: &mut [f64],
        grad: &mut [f64],
    ) -> f64 {
        let s = *network.shape();
        let (d, k, o) = (s.inputs, s.kinesthetic_hidden, s.outputs);
        let hidden_out = (d + 1) * k;
        let bias_at = hidden_out + k * o;
        // Element by element, as slices zipped: the loops vectorise.
        let (grad_in, rest) = grad.split_at_mut(hidden_out);
        let (grad_out, grad_bias) = rest.split_at_mut(k * o);
        let w_out = &network.kinesthetic()[hidden_out..bias_at];
        let mut sse = 0.0;
        let delta = &mut delta[units.clone()];
        delta.fill(0.0);
        for out in 0..o {
            let e = target[out] - y[out];
            sse += e * e;
            let sig = network.output_sigmoid(out, y[out]);
            // A weight of 1 leaves the product's bits as they are.
            let g = -2.0 * e * network.output_span(out) * sig * (1.0 - sig) * weights[out];
            for (gw, &hv) in grad_out[out * k..(out + 1) * k].iter_mut().zip(hidden) {
                *gw += g * hv;
            }
            let row = out * k + units.start..out * k + units.end;
            for (dh, &wv) in delta.iter_mut().zip(&w_out[row]) {
                *dh += g * wv;
            }
            if !s.output_bias_in_genetic {
                grad_bias[out] += g;
            }
        }
        let rows = grad_in[units.start * (d + 1)..units.end * (d + 1)].chunks_exact_mut(d + 1);
        for ((row, &dh), &hv) in rows.zip(delta.iter()).zip(&hidden[units]) {
            let g = dh * hv * (1.0 - hv);
            for (gw, &xv) in row[..d].iter_mut().zip(x) {
                *gw += g * xv;
            }
            row[d] += g;
        }
        sse
    }

    /// Adds the gradient of one pair's squared error, `Σ (target − output)²`, with respect to the
    /// fitted kinesthetic weights to `grad`, and returns that error. The same derivatives as
    /// [`jacobian`]'s rows, summed against the residuals (`∂/∂w = −2 Σ_o e_o J_o`) without
    /// storing them: what a first-order fit needs.
    fn add_gradient(
        network: &mut Network,
        x: &[f64],
        target: &[f64],
        y: &mut [f64],
        delta: &mut [f64],
        grad: &mut [f64],
    ) -> f64 {
        let k = network.shape().kinesthetic_hidden;
        network.forward(x, y);
        let x = network.scaled_input(x).to_vec();
        let h = network.kinesthetic_hidden().to_vec();
        let weights = vec![1.0; y.len()];
        back_propagate(network, &x, &h, target, y, &weights, 0..k, delta, grad)
    }

    /// The fit as it was on one thread before the lanes (a074193^), pair by pair through
    /// [`Network::forward`] and [`add_gradient`]: the oracle the lanes must match to the bit.
    fn one_thread_adam(
        network: &mut Network,
        data: &Dataset,
        config: &crate::experiment::AdamConfig,
        epochs: usize,
        seed: u64,
    ) -> Fit {
        use rand::seq::SliceRandom;
        const BETA1: f64 = 0.9;
        const BETA2: f64 = 0.999;
        const EPSILON: f64 = 1e-8;
        let shape = *network.shape();
        let n = shape.fitted_weights();
        let mut fit = Fit {
            mse: vec![mse(network, data)],
            lambda: vec![config.learning_rate],
            attempts: Vec::new(),
            jacobian_shape: [data.len() * shape.outputs, n],
        };
        if data.is_empty() {
            return fit;
        }
        let (mean, spread, standard) = standardise(network, data);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut order: Vec<usize> = (0..data.len()).collect();
        let (mut m, mut v) = (vec![0.0; n], vec![0.0; n]);
        let mut grad = vec![0.0; n];
        let mut y = vec![0.0; shape.outputs];
        let mut delta = vec![0.0; shape.kinesthetic_hidden];
        let batch = config.batch.max(1);
        let steps_per_epoch = data.len().div_ceil(batch);
        let total = (epochs * steps_per_epoch).max(1) as f64;
        let mut t = 0u64;
        for _ in 0..epochs {
            order.shuffle(&mut rng);
            let mut sse = 0.0;
            let mut rate = config.learning_rate;
            for chunk in order.chunks(batch) {
                grad.iter_mut().for_each(|g| *g = 0.0);
                for &p in chunk {
                    sse += add_gradient(
                        network,
                        &standard[p],
                        &data.targets[p],
                        &mut y,
                        &mut delta,
                        &mut grad,
                    );
                }
                let scale = 1.0 / (chunk.len() * shape.outputs) as f64;
                let progress_share = t as f64 / total;
                rate = config.learning_rate
                    * (0.01
                        + 0.99
                            * 0.5
                            * (1.0 + crate::float::cos(std::f64::consts::PI * progress_share)));
                t += 1;
                let (c1, c2) = (
                    1.0 - crate::float::pow(BETA1, t as f64),
                    1.0 - crate::float::pow(BETA2, t as f64),
                );
                let w = &mut network.kinesthetic_mut()[..n];
                for (((w, m), v), &g) in w.iter_mut().zip(&mut m).zip(&mut v).zip(&grad) {
                    let g = g * scale;
                    *m = BETA1 * *m + (1.0 - BETA1) * g;
                    *v = BETA2 * *v + (1.0 - BETA2) * g * g;
                    *w -= rate * (*m / c1) / ((*v / c2).sqrt() + EPSILON);
                }
            }
            // The epoch's running error (weights moving within it), cheaper than another pass.
            let running = sse / (data.len() * shape.outputs) as f64;
            fit.mse.push(running);
            fit.lambda.push(rate);
        }
        fold_standardisation(network, &mean, &spread, Fold::Out);
        if let Some(last) = fit.mse.last_mut() {
            *last = mse(network, data);
        }
        fit
    }

    /// Whether `a` and `b` agree value by value to the bit (over the shorter of the two).
    fn same_bits(a: &[f64], b: &[f64]) -> bool {
        a.iter().zip(b).all(|(a, b)| a.to_bits() == b.to_bits())
    }

    fn network(shape: NetworkShape, seed: u64) -> Network {
        Network::new(
            shape,
            nguyen_widrow(&shape, seed),
            vec![0.0; shape.genetic_weights()],
        )
        .unwrap()
    }

    fn synthetic(target: &mut Network, n: usize) -> Dataset {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let mut data = Dataset::default();
        let mut y = vec![0.0; target.shape().outputs];
        for _ in 0..n {
            let mut x = [0.0; SENSOR_INPUTS];
            for v in x.iter_mut() {
                *v = rng.random();
            }
            target.forward(&x, &mut y);
            data.inputs.push(x.to_vec());
            data.targets.push(y.clone());
        }
        data
    }

    #[test]
    fn gram_matches_the_naive_product() {
        let j = Jacobian {
            rows: 3,
            cols: 2,
            data: vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0],
        };
        let g = j.gram();
        assert_eq!(g, DMatrix::from_row_slice(2, 2, &[35.0, 44.0, 44.0, 56.0]));
        let e = DVector::from_vec(vec![1.0, 0.0, -1.0]);
        assert_eq!(j.transpose_times(&e), DVector::from_vec(vec![-4.0, -4.0]));
    }

    #[test]
    fn analytic_jacobian_matches_finite_differences() {
        let shape = small_shape();
        let mut target = network(shape, 1);
        let data = synthetic(&mut target, 5);
        let mut net = network(shape, 2);
        let (j, _) = jacobian(&mut net, &data);
        let h = 1e-6;
        let o = shape.outputs;
        let mut y0 = vec![0.0; o];
        let mut y1 = vec![0.0; o];
        for col in 0..shape.kinesthetic_weights() {
            let mut plus = net.clone();
            plus.kinesthetic_mut()[col] += h;
            for (p, x) in data.inputs.iter().enumerate() {
                net.forward(x, &mut y0);
                plus.forward(x, &mut y1);
                for out in 0..o {
                    let numeric = (y1[out] - y0[out]) / h;
                    let analytic = j[(p * o + out, col)];
                    assert!(
                        (numeric - analytic).abs() < 1e-5,
                        "column {col}: {numeric} vs {analytic}"
                    );
                }
            }
        }
    }

    #[test]
    fn analytic_jacobian_matches_finite_differences_with_rescaled_inputs_and_outputs() {
        let shape = scaled_shape();
        let mut target = scaled_network(shape, 1);
        let data = synthetic(&mut target, 5);
        let mut net = scaled_network(shape, 2);
        let (j, _) = jacobian(&mut net, &data);
        assert_eq!(j.cols, shape.fitted_weights());
        let h = 1e-6;
        let o = shape.outputs;
        let (mut y0, mut y1) = (vec![0.0; o], vec![0.0; o]);
        for col in 0..shape.fitted_weights() {
            let mut plus = net.clone();
            plus.kinesthetic_mut()[col] += h;
            for (p, x) in data.inputs.iter().enumerate() {
                net.forward(x, &mut y0);
                plus.forward(x, &mut y1);
                for out in 0..o {
                    let numeric = (y1[out] - y0[out]) / h;
                    let analytic = j[(p * o + out, col)];
                    assert!(
                        (numeric - analytic).abs() < 1e-5,
                        "column {col}, output {out}: {numeric} vs {analytic}"
                    );
                }
            }
        }
    }

    #[test]
    fn a_demonstrated_joint_scale_bounds_the_arm_outputs_and_is_never_fitted() {
        let shape = scaled_shape();
        let mut target = scaled_network(shape, 1);
        let data = synthetic(&mut target, 40);
        let mut net = scaled_network(shape, 3);
        let scale = net.kinesthetic()[shape.fitted_weights()..].to_vec();
        let fit = levenberg_marquardt(&mut net, &data, 5, 0.0, |_, _, _| {});
        assert!(fit.mse.last() < fit.mse.first(), "{:?}", fit.mse);
        assert_eq!(net.kinesthetic()[shape.fitted_weights()..], scale[..]);
        let mut y = vec![0.0; shape.outputs];
        for x in &data.inputs {
            net.forward(x, &mut y);
            assert!(
                y[..ARM_OUTPUTS].iter().all(|&v| (0.2..=0.45).contains(&v)),
                "{y:?}"
            );
        }
    }

    #[test]
    fn lm_fits_a_known_network_touching_only_kinesthetic_weights() {
        let shape = small_shape();
        let mut target = network(shape, 3);
        let data = synthetic(&mut target, 200);
        let mut net = network(shape, 4);
        let genetic_before = net.genetic().to_vec();
        let fit = levenberg_marquardt(&mut net, &data, 200, 1e-7, |_, _, _| {});
        let last = *fit.mse.last().unwrap();
        assert!(
            last < 1e-6,
            "MSE {last} after {} iterations",
            fit.mse.len() - 1
        );
        assert_eq!(
            net.genetic(),
            &genetic_before[..],
            "genetic weights untouched"
        );
        assert!(net.genetic().iter().all(|&w| w == 0.0));
        assert!(
            fit.mse.windows(2).all(|w| w[1] <= w[0]),
            "the error never rises"
        );
    }

    #[test]
    fn the_gradient_is_the_jacobian_against_the_residuals() {
        let shape = NetworkShape {
            outputs: ARM_OUTPUTS + 1,
            ..small_shape()
        };
        let mut target = network(shape, 3);
        let data = synthetic(&mut target, 5);
        let mut net = network(shape, 4);
        let (j, e) = jacobian(&mut net, &data);
        let expected = j.transpose_times(&e);
        let mut grad = vec![0.0; shape.fitted_weights()];
        let (mut y, mut delta) = (
            vec![0.0; shape.outputs],
            vec![0.0; shape.kinesthetic_hidden],
        );
        let mut sse = 0.0;
        for (x, t) in data.inputs.iter().zip(&data.targets) {
            sse += add_gradient(&mut net, x, t, &mut y, &mut delta, &mut grad);
        }
        for (g, want) in grad.iter().zip(expected.iter()) {
            assert!(
                (g + 2.0 * want).abs() < 1e-12,
                "{g} against {}",
                -2.0 * want
            );
        }
        assert!((sse - e.norm_squared()).abs() < 1e-12);
    }

    #[test]
    fn standardising_the_inputs_and_back_leaves_the_network_as_it_was() {
        let shape = small_shape();
        let mut target = network(shape, 3);
        let data = synthetic(&mut target, 50);
        let mut net = network(shape, 4);
        let before = net.kinesthetic().to_vec();
        let (mean, spread) = input_statistics(&data, shape.inputs);
        let (mut raw, mut standard) = (vec![0.0; 2], vec![0.0; 2]);
        net.forward(&data.inputs[7], &mut raw);
        fold_standardisation(&mut net, &mean, &spread, Fold::In);
        let x: Vec<f64> = data.inputs[7]
            .iter()
            .zip(mean.iter().zip(&spread))
            .map(|(v, (m, s))| (v - m) / s)
            .collect();
        net.forward(&x, &mut standard);
        for (a, b) in raw.iter().zip(&standard) {
            assert!((a - b).abs() < 1e-12, "{a} against {b}");
        }
        fold_standardisation(&mut net, &mean, &spread, Fold::Out);
        for (a, b) in net.kinesthetic().iter().zip(&before) {
            assert!((a - b).abs() < 1e-12);
        }
    }

    /// The fit shares each batch's hidden units out among threads; the weights, and every
    /// epoch's error, come out the same to the bit on any number of them — also where the last
    /// batch is short and the units do not divide evenly.
    /// With a demonstrated joint scale and amplified image inputs (the inputs rescaled before
    /// the hidden units, the arm outputs mapped back from their intervals), the batched fit on
    /// one and on two threads still has the bits of the fit computed pair by pair.
    #[test]
    fn adam_with_rescaled_inputs_and_outputs_has_the_pair_by_pair_fit_s_bits() {
        let shape = NetworkShape {
            kinesthetic_hidden: 17,
            ..scaled_shape()
        };
        let mut target = scaled_network(shape, 5);
        let data = synthetic(&mut target, 61);
        let config = crate::experiment::AdamConfig {
            batch: 5,
            ..Default::default()
        };
        let mut oracle = scaled_network(shape, 6);
        let expected = one_thread_adam(&mut oracle, &data, &config, 7, 3);
        for threads in [1, 2] {
            let mut net = scaled_network(shape, 6);
            let fit = adam(&mut net, &data, &config, 7, 3, threads, |_, _, _| {});
            let same = same_bits(net.kinesthetic(), oracle.kinesthetic())
                && same_bits(&fit.mse, &expected.mse);
            assert!(
                same,
                "{threads} threads fitted other bits than pair by pair"
            );
        }
    }

    #[test]
    fn adam_gives_the_same_bits_on_one_two_and_three_threads() {
        let shape = NetworkShape {
            kinesthetic_hidden: 26,
            ..small_shape()
        };
        let mut target = network(small_shape(), 3);
        let data = synthetic(&mut target, 203);
        let equal = crate::experiment::AdamConfig::default();
        let spread = crate::experiment::AdamConfig {
            output_weights: OutputWeights::Spread,
            ..equal.clone()
        };
        // A genetic group that is not silent adds its own activations to every output.
        let genetic: Vec<f64> = (0..shape.genetic_weights())
            .map(|i| 0.01 * (i % 7) as f64 - 0.03)
            .collect();
        for genetic in [vec![0.0; shape.genetic_weights()], genetic] {
            for config in [&equal, &spread] {
                let fit_on = |threads: usize| {
                    let mut net =
                        Network::new(shape, nguyen_widrow(&shape, 4), genetic.clone()).unwrap();
                    let fit = adam(&mut net, &data, config, 40, 7, threads, |_, _, _| {});
                    (net.kinesthetic().to_vec(), fit.mse)
                };
                let one = fit_on(1);
                if config.output_weights == OutputWeights::Equal {
                    let mut net =
                        Network::new(shape, nguyen_widrow(&shape, 4), genetic.clone()).unwrap();
                    let oracle = one_thread_adam(&mut net, &data, config, 40, 7);
                    let same =
                        same_bits(&one.0, net.kinesthetic()) && same_bits(&one.1, &oracle.mse);
                    assert!(
                        same,
                        "one thread fitted other bits than the fit before the lanes"
                    );
                }
                for threads in [2, 3] {
                    let many = fit_on(threads);
                    let same = same_bits(&one.0, &many.0) && same_bits(&one.1, &many.1);
                    assert!(same, "{threads} threads fitted other bits than one");
                }
            }
        }
    }

    #[test]
    fn spread_output_weights_are_the_inverse_label_variances_with_a_mean_of_one() {
        let data = Dataset {
            inputs: vec![vec![0.0]; 4],
            // Output 0 spreads 0.2 (variance 0.04), output 1 0.1 (0.01), output 2 not at all.
            targets: vec![
                vec![0.3, 0.4, 0.5],
                vec![0.7, 0.6, 0.5],
                vec![0.3, 0.4, 0.5],
                vec![0.7, 0.6, 0.5],
            ],
        };
        assert_eq!(output_weights(OutputWeights::Equal, &data, 3), [1.0; 3]);
        let w = output_weights(OutputWeights::Spread, &data, 3);
        // Inverse variances 25, 100 and (floored at a spread of 0.01) 10,000.
        let inverse = [25.0, 100.0, 10_000.0];
        let scale = 3.0 / inverse.iter().sum::<f64>();
        for (w, i) in w.iter().zip(inverse) {
            assert!((w - i * scale).abs() < 1e-9, "{w} against {}", i * scale);
        }
    }

    #[test]
    fn spread_output_weights_fit_an_output_whose_labels_move_little_more_closely() {
        let shape = NetworkShape {
            kinesthetic_hidden: 6,
            ..small_shape()
        };
        // Output 0 spans most of its range, output 1 a tenth of it, as the finger's open and
        // closed beside an arm joint's few per cent.
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let mut data = Dataset::default();
        for _ in 0..300 {
            let x: Vec<f64> = (0..SENSOR_INPUTS).map(|_| rng.random()).collect();
            data.targets
                .push(vec![0.1 + 0.8 * x[0] * x[2], 0.45 + 0.1 * x[1] * x[3]]);
            data.inputs.push(x);
        }
        let output_mse = |config: &crate::experiment::AdamConfig| {
            let mut net = network(shape, 4);
            adam(&mut net, &data, config, 60, 7, 1, |_, _, _| {});
            let mut y = vec![0.0; 2];
            let mut sums = [0.0; 2];
            for (x, t) in data.inputs.iter().zip(&data.targets) {
                net.forward(x, &mut y);
                for k in 0..2 {
                    sums[k] += (y[k] - t[k]).powi(2);
                }
            }
            sums
        };
        let equal = crate::experiment::AdamConfig::default();
        let spread = crate::experiment::AdamConfig {
            output_weights: OutputWeights::Spread,
            ..equal.clone()
        };
        let (e, s) = (output_mse(&equal), output_mse(&spread));
        assert!(
            s[1] < 0.5 * e[1],
            "the narrow output's error: {:.3e} weighted by spread, {:.3e} with equal weights",
            s[1],
            e[1]
        );
    }

    #[test]
    fn adam_fits_a_known_network_touching_only_kinesthetic_weights_and_repeats_itself() {
        let shape = NetworkShape {
            kinesthetic_hidden: 12,
            ..small_shape()
        };
        let mut target = network(small_shape(), 3);
        let data = synthetic(&mut target, 200);
        let config = crate::experiment::AdamConfig::default();
        let fit_with = |seed: u64| {
            let mut net = network(shape, 4);
            let fit = adam(&mut net, &data, &config, 300, seed, 1, |_, _, _| {});
            (net, fit)
        };
        let (net, fit) = fit_with(1);
        let (first, last) = (fit.mse[0], *fit.mse.last().unwrap());
        assert_eq!(fit.mse.len(), 301, "the error before and after every epoch");
        assert!(last < 1e-5 && last < first / 100.0, "MSE {first} → {last}");
        assert!(
            net.genetic().iter().all(|&w| w == 0.0),
            "genetic weights untouched"
        );
        let (again, _) = fit_with(1);
        assert_eq!(
            net.kinesthetic(),
            again.kinesthetic(),
            "same seed, same weights"
        );
        let (other, _) = fit_with(2);
        assert_ne!(
            net.kinesthetic(),
            other.kinesthetic(),
            "the seed orders the batches"
        );
    }

    #[test]
    fn lambda_rises_after_a_failed_step_and_falls_after_a_good_one() {
        let shape = small_shape();
        let mut target = network(shape, 5);
        let data = synthetic(&mut target, 100);
        let mut net = network(shape, 6);
        let fit = levenberg_marquardt(&mut net, &data, 40, 0.0, |_, _, _| {});
        let a = &fit.attempts;
        assert!(a.iter().any(|&(_, ok)| !ok), "some step failed: {a:?}");
        for w in a.windows(2) {
            let ((l0, ok), (l1, _)) = (w[0], w[1]);
            if ok {
                assert!(
                    (l1 - l0 / 10.0).abs() <= 1e-9 * l0 || l1 == 1e-12,
                    "÷10 after a good step: {a:?}"
                );
            } else {
                assert!(
                    (l1 - l0 * 10.0).abs() <= 1e-9 * l1,
                    "×10 after a failed step: {a:?}"
                );
            }
        }
    }

    #[test]
    fn anticipation_pairs_are_right_at_trial_boundaries() {
        let demo = |offset: f64, n: usize| Demonstration {
            inputs: (0..n).map(|t| [offset + t as f64; SENSOR_INPUTS]).collect(),
            postures: (0..n).map(|t| vec![offset + t as f64]).collect(),
            phases: vec![0; n],
            components: Default::default(),
            succeeded: true,
        };
        let mut data = Dataset::default();
        data.add(&demo(0.0, 6), 2, 0, None, false, None);
        data.add(&demo(100.0, 4), 2, 0, None, false, None);
        let targets: Vec<f64> = data.targets.iter().map(|t| t[0]).collect();
        // t → t + 2 inside each trial; the last τ inputs map to the trial's last posture, never to
        // the next trial's first.
        assert_eq!(
            targets,
            vec![2.0, 3.0, 4.0, 5.0, 5.0, 5.0, 102.0, 103.0, 103.0, 103.0]
        );
        assert_eq!(data.inputs[6][0], 100.0);
    }

    /// A demonstration of `n` steps whose teacher goes through `phases` (one per step).
    fn phased_demo(phases: &[u8]) -> Demonstration {
        let n = phases.len();
        Demonstration {
            inputs: (0..n)
                .map(|t| [t as f64 / n as f64; SENSOR_INPUTS])
                .collect(),
            postures: (0..n)
                .map(|t| vec![0.2 + 0.5 * t as f64 / n as f64])
                .collect(),
            phases: phases.to_vec(),
            components: Default::default(),
            succeeded: true,
        }
    }

    #[test]
    fn teacher_forcing_feeds_back_what_the_phase_outputs_were_taught_one_step_earlier() {
        let (units, tau) = (3, 2);
        let phases = [0, 0, 0, 1, 1, 2, 2, 2];
        let mut data = Dataset::default();
        data.add(&phased_demo(&phases), tau, units, None, false, None);
        let code = |i: usize| {
            let mut c = vec![0.0; units];
            phase_code(units, i, &mut c);
            c
        };
        for t in 0..phases.len() {
            let (input, target) = (&data.inputs[t], &data.targets[t]);
            assert_eq!(input.len(), SENSOR_INPUTS + units);
            assert_eq!(target.len(), 1 + units);
            // The target: the posture and the teacher's phase, both τ steps ahead.
            let ahead = (t + tau).min(phases.len() - 1);
            assert_eq!(target[1..], code(usize::from(phases[ahead]))[..]);
            // The fed-back input: the previous step's phase target; approach at the start.
            let fed = &input[SENSOR_INPUTS..];
            if t == 0 {
                assert_eq!(fed, &code(0)[..]);
            } else {
                assert_eq!(fed, &data.targets[t - 1][1..]);
            }
        }
        // Gray code over 3 units: consecutive phases differ in one unit.
        for i in 1..7 {
            let changed = code(i)
                .iter()
                .zip(code(i - 1))
                .filter(|(a, b)| **a != *b)
                .count();
            assert_eq!(changed, 1, "phases {} and {i}", i - 1);
        }
    }

    #[test]
    fn levenberg_marquardt_fits_the_phase_outputs_under_teacher_forcing() {
        let units = 2;
        let shape = NetworkShape {
            inputs: SENSOR_INPUTS + units,
            outputs: 1 + units,
            phase_units: units,
            ..small_shape()
        };
        let phases: Vec<u8> = (0..60).map(|t| (t / 20) as u8).collect();
        let mut data = Dataset::default();
        data.add(&phased_demo(&phases), 1, units, None, false, None);
        let mut net = network(shape, 3);
        let fit = levenberg_marquardt(&mut net, &data, 60, 0.0, |_, _, _| {});
        assert_eq!(fit.jacobian_shape, [60 * 3, shape.kinesthetic_weights()]);
        // Every phase output, not only the posture, ends near its teacher's code.
        let mut y = vec![0.0; 3];
        for (x, target) in data.inputs.iter().zip(&data.targets) {
            net.forward(x, &mut y);
            for k in 1..3 {
                assert!((y[k] - target[k]).abs() < 0.1, "{y:?} vs {target:?}");
            }
        }
        assert!(
            fit.mse.last().unwrap() < &(fit.mse[0] / 10.0),
            "{:?}",
            fit.mse
        );
    }

    #[test]
    fn thesis_network_widths() {
        let reach = NetworkShape::of(&minimal("reach", "combined"));
        assert_eq!(nguyen_widrow(&reach, 1).len(), 265);
        let grasp = NetworkShape::of(&minimal("grasp", "combined"));
        assert_eq!(nguyen_widrow(&grasp, 1).len(), 274);
    }
}
