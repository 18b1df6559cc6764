//! A dense ReLU network with its gradient and Adam, written out over [`crate::linalg::matmul`].
//!
//! Layer `l` computes `z_l = a_{l-1} · K_l + b_l` for a batch of row vectors, with
//! `a_l = max(z_l, 0)` on hidden layers and `v = z_L` at the output. The loss is the mean
//! squared error `(1/B) Σ_i (v_i - y_i)²` (Keras's `mse`, as in the paper). Backpropagation:
//! `δ_L = 2 (v - y) / B`, `∂K_l = a_{l-1}ᵀ δ_l`, `∂b_l = Σ_i δ_l`,
//! `δ_{l-1} = (δ_l K_lᵀ) ⊙ [a_{l-1} > 0]`.
//!
//! Hand-written rather than through an autograd library: on these machines it ran a paper-size
//! training step about 10x faster than candle and 2x faster than TensorFlow
//! (`../shared/notes/trainer-math.md`). All parameters live in one flat vector, kernels
//! row-major `(inputs, outputs)` as in [`crate::io::policy_file::Dense`], so that the optimiser,
//! the gradient sums and checkpoints are plain loops over one slice.

use crate::error::{Result, bail};
use rand_core::RngCore;
use serde::{Deserialize, Serialize};

use crate::io::policy_file::{Dense, Network, quantise};
use crate::linalg::{MatRef, matmul};
use plume_host::rng::uniform;
use plume_runtime::grid::Symmetry;

/// A batch of network inputs, row `r` zero outside the `width` consecutive input positions
/// that start at `starts[r]`; `values` holds each row's window (`rows × width`).
///
/// An agent-centred belief of a `nx × ny` grid fills `nx` of the `2nx - 1` blocks of its input,
/// so the first layer needs only the kernel rows under that window: about half the work of the
/// dense product, in one `gemm` per group of rows that share a window.
#[derive(Clone, Copy, Debug)]
pub struct Inputs<'a> {
    /// Each row's window, row-major.
    pub values: &'a [f32],
    /// Width of a window.
    pub width: usize,
    /// Where each row's window starts in the full input.
    pub starts: &'a [usize],
}

impl Inputs<'_> {
    /// Rows in the batch.
    pub fn rows(&self) -> usize {
        self.starts.len()
    }
}

/// Network shape and parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Mlp {
    /// Input width, then each layer's output width (the last is 1 for a value network).
    widths: Vec<usize>,
    /// For each layer, its kernel then its bias.
    params: Vec<f32>,
}

/// Where layer `l`'s kernel and bias start in the flat parameters.
#[derive(Clone, Copy, Debug)]
struct LayerAt {
    inputs: usize,
    outputs: usize,
    kernel: usize,
    bias: usize,
}

impl Mlp {
    /// A network of `widths` (input first), kernels drawn as Keras's default Glorot uniform,
    /// `U(±sqrt(6 / (inputs + outputs)))`, biases 0.
    pub fn glorot(widths: &[usize], rng: &mut impl RngCore) -> Result<Self> {
        if widths.len() < 2 || widths.contains(&0) {
            bail!("a network needs an input and at least one layer, all of positive width");
        }
        let mut net = Mlp {
            widths: widths.to_vec(),
            params: vec![0.0; parameter_count(widths)],
        };
        for l in 0..net.layers() {
            let at = net.at(l);
            let limit = (6.0 / (at.inputs + at.outputs) as f64).sqrt();
            for w in &mut net.params[at.kernel..at.bias] {
                *w = ((2.0 * uniform(rng) - 1.0) * limit) as f32;
            }
        }
        Ok(net)
    }

    /// Input width, then each layer's output width.
    pub fn widths(&self) -> &[usize] {
        &self.widths
    }

    /// Number of layers.
    pub fn layers(&self) -> usize {
        self.widths.len() - 1
    }

    /// Number of parameters.
    pub fn parameters(&self) -> usize {
        self.params.len()
    }

    /// The flat parameters.
    pub fn params(&self) -> &[f32] {
        &self.params
    }

    /// The widest layer output (activation buffers are this wide).
    pub fn max_width(&self) -> usize {
        self.widths[1..].iter().copied().max().unwrap_or(1)
    }

    fn at(&self, l: usize) -> LayerAt {
        let kernel: usize = (0..l)
            .map(|j| (self.widths[j] + 1) * self.widths[j + 1])
            .sum();
        let (inputs, outputs) = (self.widths[l], self.widths[l + 1]);
        LayerAt {
            inputs,
            outputs,
            kernel,
            bias: kernel + inputs * outputs,
        }
    }

    /// Keeps the output layer's kernel and bias non-negative, as the paper's networks do
    /// (Keras `NonNeg`, applied after every update): `V` counts steps, so it is never negative.
    pub fn project_output(&mut self) {
        let at = self.at(self.layers() - 1);
        for w in &mut self.params[at.kernel..at.bias + at.outputs] {
            *w = w.max(0.0);
        }
    }

    /// Moves every parameter a share `weight` of the way towards `other`'s,
    /// `w ← w + weight · (w_other − w)`: one step of a running or exponential average of
    /// networks. A convex combination, so the output layer stays non-negative.
    pub fn move_towards(&mut self, other: &Mlp, weight: f32) {
        assert_eq!(
            self.widths, other.widths,
            "averaging networks of other shapes"
        );
        for (w, &o) in self.params.iter_mut().zip(&other.params) {
            *w += weight * (o - *w);
        }
    }

    /// Sets the output layer's bias to `value` (for a regression, the targets' mean: starting
    /// there saves the many small Adam steps a bias of 0 would need to reach a scale of
    /// hundreds of steps).
    pub fn set_output_bias(&mut self, value: f32) {
        let at = self.at(self.layers() - 1);
        self.params[at.bias..at.bias + at.outputs].fill(value);
    }

    /// Runs the network on `inputs` and returns the outputs (`rows × widths[last]`), keeping
    /// every layer's activations in `acts`.
    pub fn forward<'a>(&self, inputs: Inputs<'_>, acts: &'a mut Activations) -> &'a [f32] {
        let batch = inputs.rows();
        assert_eq!(
            inputs.values.len(),
            batch * inputs.width,
            "inputs do not fit the batch"
        );
        assert!(
            inputs
                .starts
                .iter()
                .all(|&s| s + inputs.width <= self.widths[0]),
            "an input window reaches past the input"
        );
        acts.layers.resize_with(self.layers(), Vec::new);
        for l in 0..self.layers() {
            let at = self.at(l);
            let (before, rest) = acts.layers.split_at_mut(l);
            let out = &mut rest[0];
            out.resize(batch * at.outputs, 0.0);
            let bias = &self.params[at.bias..at.bias + at.outputs];
            for row in out.chunks_exact_mut(at.outputs) {
                row.copy_from_slice(bias);
            }
            if l == 0 {
                self.first_layer(inputs, out, &mut acts.gathered);
            } else {
                matmul(
                    MatRef::row_major(&before[l - 1], batch, at.inputs),
                    MatRef::row_major(&self.params[at.kernel..at.bias], at.inputs, at.outputs),
                    out,
                    true,
                );
            }
            if l + 1 < self.layers() {
                for z in out.iter_mut() {
                    *z = z.max(0.0);
                }
            }
        }
        &acts.layers[self.layers() - 1]
    }

    /// `out += x · K_0` over each group of rows sharing a window, against the kernel rows
    /// under that window.
    fn first_layer(&self, inputs: Inputs<'_>, out: &mut [f32], gathered: &mut Gathered) {
        let at = self.at(0);
        let (width, outputs) = (inputs.width, at.outputs);
        for group in window_groups(inputs.starts) {
            let start = inputs.starts[group[0]];
            let rows = group_rows(inputs, &group, &mut gathered.inputs);
            gathered.product.resize(group.len() * outputs, 0.0);
            let kernel =
                &self.params[at.kernel + start * outputs..at.kernel + (start + width) * outputs];
            matmul(
                MatRef::row_major(rows, group.len(), width),
                MatRef::row_major(kernel, width, outputs),
                &mut gathered.product,
                false,
            );
            for (&r, z) in group.iter().zip(gathered.product.chunks_exact(outputs)) {
                for (o, &v) in out[r * outputs..(r + 1) * outputs].iter_mut().zip(z) {
                    *o += v;
                }
            }
        }
    }

    /// The mean squared error of a scalar-output network on `inputs` against `targets`, and its
    /// gradient, added into `grad` scaled by `weight` (so that the gradients of a batch split
    /// into parts sum to the whole batch's: each part passes `part / batch`).
    pub fn mse_gradient(
        &self,
        inputs: Inputs<'_>,
        targets: &[f32],
        weight: f32,
        work: &mut Activations,
        grad: &mut [f32],
    ) -> f64 {
        let batch = targets.len();
        assert_eq!(inputs.rows(), batch, "one target per input row");
        assert_eq!(*self.widths.last().expect("layers"), 1, "scalar output");
        assert_eq!(grad.len(), self.params.len(), "gradient of the wrong size");
        self.forward(inputs, work);
        let last = self.layers() - 1;
        let mut loss = 0.0f64;
        // δ_L = 2 (v - y) / B · weight: the part's share of the whole batch's mean.
        let mut delta: Vec<f32> = work.layers[last]
            .iter()
            .zip(targets)
            .map(|(&v, &y)| {
                let e = v - y;
                loss += f64::from(e) * f64::from(e);
                2.0 * e / batch as f32 * weight
            })
            .collect();
        let mut next = Vec::new();
        for l in (0..self.layers()).rev() {
            let at = self.at(l);
            let (kernel_grad, bias_grad) =
                grad[at.kernel..at.bias + at.outputs].split_at_mut(at.bias - at.kernel);
            for row in delta.chunks_exact(at.outputs) {
                for (g, &d) in bias_grad.iter_mut().zip(row) {
                    *g += d;
                }
            }
            if l == 0 {
                // ∂K_0 = xᵀ δ_0, group by group, into the kernel rows under each window.
                let gathered = &mut work.gathered;
                for group in window_groups(inputs.starts) {
                    let start = inputs.starts[group[0]];
                    let rows = group_rows(inputs, &group, &mut gathered.inputs);
                    gathered.product.clear();
                    for &r in &group {
                        gathered
                            .product
                            .extend_from_slice(&delta[r * at.outputs..(r + 1) * at.outputs]);
                    }
                    matmul(
                        MatRef::row_major(rows, group.len(), inputs.width).t(),
                        MatRef::row_major(&gathered.product, group.len(), at.outputs),
                        &mut kernel_grad[start * at.outputs..(start + inputs.width) * at.outputs],
                        true,
                    );
                }
                break;
            }
            let x = &work.layers[l - 1];
            matmul(
                MatRef::row_major(x, batch, at.inputs).t(),
                MatRef::row_major(&delta, batch, at.outputs),
                kernel_grad,
                true,
            );
            next.resize(batch * at.inputs, 0.0);
            matmul(
                MatRef::row_major(&delta, batch, at.outputs),
                MatRef::row_major(&self.params[at.kernel..at.bias], at.inputs, at.outputs).t(),
                &mut next,
                false,
            );
            for (d, &a) in next.iter_mut().zip(x) {
                if a <= 0.0 {
                    *d = 0.0;
                }
            }
            std::mem::swap(&mut delta, &mut next);
        }
        loss / batch as f64
    }

    /// The network as layers for a policy file, averaged over `symmetry` at decision time.
    pub fn to_network(&self, symmetry: Symmetry) -> Network {
        let layers = (0..self.layers())
            .map(|l| {
                let at = self.at(l);
                Dense {
                    inputs: at.inputs,
                    outputs: at.outputs,
                    kernel: self.params[at.kernel..at.bias].to_vec(),
                    bias: self.params[at.bias..at.bias + at.outputs].to_vec(),
                }
            })
            .collect();
        Network { layers, symmetry }
    }

    /// The network its `i8` copy computes with: every kernel rounded as [`quantise`] stores
    /// it, `q · scale[o]`, biases as they are. Quantisation-aware fitting runs its forward
    /// pass and gradient here and applies the gradient to the `f32` weights (straight
    /// through the rounding), so that the rounding is part of what the fit minimises.
    ///
    /// Rounding an already rounded network gives the same integers again: each channel's
    /// largest weight is `±127 · scale`, so the scales come back too.
    pub fn quantised(&self) -> Mlp {
        let mut out = self.clone();
        for (l, layer) in self.to_network(Symmetry::None).layers.iter().enumerate() {
            let at = self.at(l);
            let (q, scales) = quantise(layer);
            for (i, (w, &q)) in out.params[at.kernel..at.bias]
                .iter_mut()
                .zip(&q)
                .enumerate()
            {
                *w = f32::from(q) * scales[i % at.outputs];
            }
        }
        out
    }

    /// The network of a policy file's layers.
    pub fn from_network(net: &Network) -> Result<Self> {
        net.check()?;
        let mut widths = vec![net.layers[0].inputs];
        let mut params = Vec::new();
        for layer in &net.layers {
            widths.push(layer.outputs);
            params.extend_from_slice(&layer.kernel);
            params.extend_from_slice(&layer.bias);
        }
        Ok(Mlp { widths, params })
    }
}

/// Parameters of a network of `widths`.
pub fn parameter_count(widths: &[usize]) -> usize {
    widths.windows(2).map(|w| (w[0] + 1) * w[1]).sum()
}

/// Per-layer activations of the last forward pass, reused between calls.
#[derive(Clone, Debug, Default)]
pub struct Activations {
    layers: Vec<Vec<f32>>,
    gathered: Gathered,
}

/// The rows of one window group, copied together for one product.
#[derive(Clone, Debug, Default)]
struct Gathered {
    inputs: Vec<f32>,
    product: Vec<f32>,
}

/// The windows of rows `group` of `inputs`, one after the other: where they already are if
/// the rows are consecutive (a batch written in order of window start, as the DQN minibatches
/// are), else copied into `copy`.
fn group_rows<'s>(inputs: Inputs<'s>, group: &[usize], copy: &'s mut Vec<f32>) -> &'s [f32] {
    let width = inputs.width;
    if group.windows(2).all(|w| w[1] == w[0] + 1) {
        return &inputs.values[group[0] * width..(group[0] + group.len()) * width];
    }
    copy.clear();
    for &r in group {
        copy.extend_from_slice(&inputs.values[r * width..(r + 1) * width]);
    }
    copy
}

/// The rows of a batch grouped by window start, in order of start, rows in batch order.
fn window_groups(starts: &[usize]) -> Vec<Vec<usize>> {
    let mut order: Vec<usize> = (0..starts.len()).collect();
    order.sort_by_key(|&r| starts[r]);
    order
        .chunk_by(|&a, &b| starts[a] == starts[b])
        .map(<[usize]>::to_vec)
        .collect()
}

/// Adam (Kingma & Ba), in Keras's form: `m ← β1 m + (1-β1) g`, `v ← β2 v + (1-β2) g²`,
/// `w ← w - lr √(1-β2^t) / (1-β1^t) · m / (√v + ε)`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Adam {
    /// Learning rate.
    pub learning_rate: f32,
    /// Decay of the first moment.
    pub beta1: f32,
    /// Decay of the second moment.
    pub beta2: f32,
    /// Added to `√v` (Keras's default 1e-7).
    pub epsilon: f32,
    /// Updates so far.
    pub steps: u64,
    m: Vec<f32>,
    v: Vec<f32>,
}

impl Adam {
    /// An optimiser for `parameters` parameters with Keras's defaults and `learning_rate`.
    pub fn new(parameters: usize, learning_rate: f32) -> Self {
        Adam {
            learning_rate,
            beta1: 0.9,
            beta2: 0.999,
            epsilon: 1e-7,
            steps: 0,
            m: vec![0.0; parameters],
            v: vec![0.0; parameters],
        }
    }

    /// Length of the moment vectors (the parameters this optimiser was made for).
    pub fn moments_len(&self) -> usize {
        if self.m.len() == self.v.len() {
            self.m.len()
        } else {
            usize::MAX
        }
    }

    /// One update of `net` with the gradient `grad`, then the output-layer projection.
    pub fn step(&mut self, net: &mut Mlp, grad: &[f32]) {
        assert_eq!(grad.len(), net.params.len(), "gradient of the wrong size");
        assert_eq!(
            self.moments_len(),
            net.params.len(),
            "optimiser of another network"
        );
        self.steps += 1;
        let t = self.steps as f64;
        let rate = (f64::from(self.learning_rate) * (1.0 - f64::from(self.beta2).powf(t)).sqrt()
            / (1.0 - f64::from(self.beta1).powf(t))) as f32;
        let (b1, b2, eps) = (self.beta1, self.beta2, self.epsilon);
        for (((w, &g), m), v) in net
            .params
            .iter_mut()
            .zip(grad)
            .zip(&mut self.m)
            .zip(&mut self.v)
        {
            *m = b1 * *m + (1.0 - b1) * g;
            *v = b2 * *v + (1.0 - b2) * g * g;
            *w -= rate * *m / (v.sqrt() + eps);
        }
        net.project_output();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use plume_host::rng::{Stream, stream};

    fn tiny() -> Mlp {
        let mut net = Mlp::glorot(&[5, 4, 3, 1], &mut stream(7, 0, Stream::Training)).unwrap();
        // Biases away from 0, so that the bias gradients are tested too.
        for (i, p) in net.params.iter_mut().enumerate() {
            *p += 0.01 * (i % 5) as f32;
        }
        net
    }

    /// Six rows of 5 inputs, each zero outside a window of 3 (starting at 0, 1 or 2).
    fn batch() -> (Vec<f32>, Vec<f32>) {
        let x: Vec<f32> = (0..6 * 3).map(|i| ((i * 7) % 11) as f32 / 11.0).collect();
        let y: Vec<f32> = (0..6).map(|i| i as f32 * 0.3).collect();
        (x, y)
    }

    const STARTS: [usize; 6] = [2, 0, 1, 0, 2, 2];

    fn inputs(x: &[f32]) -> Inputs<'_> {
        Inputs {
            values: x,
            width: 3,
            starts: &STARTS[..x.len() / 3],
        }
    }

    /// A batch in order of window start is multiplied where it lies (its groups are runs of
    /// rows), the same rows in another order through a copy: the same values, bit for bit.
    #[test]
    fn rows_read_in_place_or_copied_give_the_same_bits() {
        let net = tiny();
        let (x, y) = batch();
        let mut order: Vec<usize> = (0..STARTS.len()).collect();
        order.sort_by_key(|&r| STARTS[r]);
        let sorted_x: Vec<f32> = order
            .iter()
            .flat_map(|&r| x[3 * r..3 * r + 3].iter().copied())
            .collect();
        let sorted_y: Vec<f32> = order.iter().map(|&r| y[r]).collect();
        let sorted_starts: Vec<usize> = order.iter().map(|&r| STARTS[r]).collect();
        let sorted = Inputs {
            values: &sorted_x,
            width: 3,
            starts: &sorted_starts,
        };
        let mut acts = Activations::default();
        let v = net.forward(inputs(&x), &mut acts).to_vec();
        let w = net.forward(sorted, &mut acts).to_vec();
        for (k, &r) in order.iter().enumerate() {
            assert_eq!(v[r].to_bits(), w[k].to_bits());
        }
        let mut g = vec![0.0f32; net.parameters()];
        let mut h = vec![0.0f32; net.parameters()];
        let loss = net.mse_gradient(inputs(&x), &y, 1.0, &mut acts, &mut g);
        let sorted_loss = net.mse_gradient(sorted, &sorted_y, 1.0, &mut acts, &mut h);
        assert!((loss - sorted_loss).abs() < 1e-12);
        // The deeper layers sum over the batch in its order, so the gradient is the same to
        // rounding only.
        assert!(
            g.iter()
                .zip(&h)
                .all(|(a, b)| (a - b).abs() <= 1e-6 * (1.0 + a.abs()))
        );
    }

    #[test]
    fn forward_is_the_definition() {
        let net = tiny();
        let (x, _) = batch();
        let mut acts = Activations::default();
        let v = net.forward(inputs(&x), &mut acts).to_vec();
        let layers = net.to_network(Symmetry::None).layers;
        for ((window, &start), &got) in x.chunks_exact(3).zip(&STARTS).zip(&v) {
            let mut a = vec![0.0f32; 5];
            a[start..start + 3].copy_from_slice(window);
            for (l, d) in layers.iter().enumerate() {
                let mut z = d.bias.clone();
                for (i, &ai) in a.iter().enumerate() {
                    for (o, zo) in z.iter_mut().enumerate() {
                        *zo += ai * d.kernel[i * d.outputs + o];
                    }
                }
                if l + 1 < layers.len() {
                    z.iter_mut().for_each(|z| *z = z.max(0.0));
                }
                a = z;
            }
            assert!((a[0] - got).abs() < 1e-5, "{} vs {got}", a[0]);
        }
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let net = tiny();
        let (x, y) = batch();
        let mut work = Activations::default();
        let mut grad = vec![0.0; net.parameters()];
        net.mse_gradient(inputs(&x), &y, 1.0, &mut work, &mut grad);
        let loss = |n: &Mlp| {
            let mut w = Activations::default();
            let mut g = vec![0.0; n.parameters()];
            n.mse_gradient(inputs(&x), &y, 1.0, &mut w, &mut g)
        };
        let h = 1e-3f32;
        for (i, &analytic) in grad.iter().enumerate() {
            let (mut plus, mut minus) = (net.clone(), net.clone());
            plus.params[i] += h;
            minus.params[i] -= h;
            let numeric = (loss(&plus) - loss(&minus)) / (2.0 * f64::from(h));
            let analytic = f64::from(analytic);
            assert!(
                (numeric - analytic).abs() < 2e-3 * analytic.abs().max(1.0),
                "parameter {i}: {analytic} vs {numeric}"
            );
        }
    }

    #[test]
    fn split_batches_sum_to_the_whole() {
        let net = tiny();
        let (x, y) = batch();
        let mut work = Activations::default();
        let mut whole = vec![0.0; net.parameters()];
        net.mse_gradient(inputs(&x), &y, 1.0, &mut work, &mut whole);
        let mut parts = vec![0.0; net.parameters()];
        net.mse_gradient(inputs(&x[..9]), &y[..3], 0.5, &mut work, &mut parts);
        let second = Inputs {
            values: &x[9..],
            width: 3,
            starts: &STARTS[3..],
        };
        net.mse_gradient(second, &y[3..], 0.5, &mut work, &mut parts);
        for (a, b) in whole.iter().zip(&parts) {
            assert!((a - b).abs() < 1e-5 * a.abs().max(1.0), "{a} vs {b}");
        }
    }

    #[test]
    fn adam_fits_a_batch_and_keeps_the_output_non_negative() {
        let mut net = tiny();
        let (x, y) = batch();
        let mut adam = Adam::new(net.parameters(), 1e-2);
        let mut work = Activations::default();
        let mut first = None;
        let mut last = 0.0;
        for _ in 0..300 {
            let mut grad = vec![0.0; net.parameters()];
            last = net.mse_gradient(inputs(&x), &y, 1.0, &mut work, &mut grad);
            first.get_or_insert(last);
            adam.step(&mut net, &grad);
        }
        assert!(last < 0.05 * first.unwrap(), "{first:?} -> {last}");
        let at = net.at(net.layers() - 1);
        assert!(net.params[at.kernel..].iter().all(|&w| w >= 0.0));
    }

    /// The rounded network is the one the `i8` file stores: quantising it again gives the
    /// same integers and scales, and its kernels sit on each channel's grid.
    #[test]
    fn quantised_is_what_the_i8_copy_stores() {
        let net = tiny();
        let rounded = net.quantised();
        assert_ne!(rounded.params, net.params);
        let (before, after) = (
            net.to_network(Symmetry::None),
            rounded.to_network(Symmetry::None),
        );
        for (a, b) in before.layers.iter().zip(&after.layers) {
            assert_eq!(quantise(a), quantise(b));
            assert_eq!(a.bias, b.bias);
            let (q, scales) = quantise(a);
            for (i, (&w, &q)) in b.kernel.iter().zip(&q).enumerate() {
                assert_eq!(w, f32::from(q) * scales[i % a.outputs]);
                // Within half a step of the weight it rounds.
                let step = scales[i % a.outputs];
                assert!(
                    (w - a.kernel[i]).abs() <= 0.5 * step * (1.0 + 1e-6),
                    "{w} {}",
                    a.kernel[i]
                );
            }
        }
        assert_eq!(rounded.quantised(), rounded);
    }

    #[test]
    fn network_round_trip() {
        let net = tiny();
        let back = Mlp::from_network(&net.to_network(Symmetry::D4)).unwrap();
        assert_eq!(back, net);
        assert_eq!(parameter_count(&[1369, 512, 512, 512, 1]), 1_227_265);
    }
}
