//! Views of a validated file's payload, in place: dense layers, networks, alpha vectors.

use super::*;

/// One dense layer of a validated file, in place.
#[derive(Clone, Copy, Debug)]
pub struct DenseView<'a> {
    pub(super) inputs: usize,
    pub(super) outputs: usize,
    pub(super) weights: WeightType,
    pub(super) kernel: &'a [u8],
    pub(super) scales: &'a [u8],
    pub(super) bias: &'a [u8],
}

impl<'a> DenseView<'a> {
    pub(super) const EMPTY: DenseView<'static> = DenseView {
        inputs: 0,
        outputs: 0,
        weights: WeightType::F32,
        kernel: &[],
        scales: &[],
        bias: &[],
    };

    /// Input width.
    pub const fn inputs(&self) -> usize {
        self.inputs
    }

    /// Output width.
    pub const fn outputs(&self) -> usize {
        self.outputs
    }

    /// Kernel storage.
    pub const fn weights(&self) -> WeightType {
        self.weights
    }

    /// Kernel weight `(i, o)`, dequantised.
    ///
    /// # Panics
    /// If `i >= inputs()` or `o >= outputs()`.
    pub fn weight(&self, i: usize, o: usize) -> f32 {
        let at = i * self.outputs + o;
        match self.weights {
            WeightType::F32 => f32_at(self.kernel, at),
            WeightType::I8 => f32::from(self.kernel[at] as i8) * f32_at(self.scales, o),
        }
    }

    /// Bias of output `o`.
    pub fn bias(&self, o: usize) -> f32 {
        f32_at(self.bias, o)
    }

    /// The scale of output `o` (1 for `f32` kernels).
    pub fn scale(&self, o: usize) -> f32 {
        match self.weights {
            WeightType::F32 => 1.0,
            WeightType::I8 => f32_at(self.scales, o),
        }
    }

    /// The kernel's bytes, row-major `(inputs, outputs)`, as stored.
    #[inline(always)]
    pub(crate) fn kernel_bytes(&self) -> &'a [u8] {
        self.kernel
    }

    /// Bytes of this layer's kernel, scales and bias.
    pub fn bytes(&self) -> usize {
        self.kernel.len() + self.scales.len() + self.bias.len()
    }
}

/// The layers of a validated value network, in place.
#[derive(Clone, Copy, Debug)]
pub struct NetworkView<'a> {
    pub(super) layers: [DenseView<'a>; MAX_LAYERS],
    pub(super) count: usize,
    pub(super) symmetry: Symmetry,
}

impl<'a> NetworkView<'a> {
    /// The dense layers, input first.
    pub fn layers(&self) -> &[DenseView<'a>] {
        &self.layers[..self.count]
    }

    /// The averaging group.
    pub const fn symmetry(&self) -> Symmetry {
        self.symmetry
    }

    /// The widest hidden layer.
    pub fn max_hidden_width(&self) -> usize {
        self.layers()
            .iter()
            .take(self.count - 1)
            .map(|l| l.outputs)
            .max()
            .unwrap_or(0)
    }

    /// Bytes of weights, scales and biases: what one decision streams.
    pub fn weight_bytes(&self) -> usize {
        self.layers().iter().map(DenseView::bytes).sum()
    }
}

/// A validated alpha-vector set, in place.
#[derive(Clone, Copy, Debug)]
pub struct AlphaView<'a> {
    pub(super) count: usize,
    pub(super) len: usize,
    pub(super) lookahead: bool,
    pub(super) actions: &'a [u8],
    pub(super) vectors: &'a [u8],
}

impl<'a> AlphaView<'a> {
    /// Number of vectors.
    pub const fn count(&self) -> usize {
        self.count
    }

    /// Entries per vector, `(2nx-1)(2ny-1)`.
    pub const fn len(&self) -> usize {
        self.len
    }

    /// Always false: a validated set has at least one vector.
    pub const fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// True if the file asks for one-step lookahead.
    pub const fn lookahead(&self) -> bool {
        self.lookahead
    }

    /// The action index (0..4) of vector `k`.
    ///
    /// # Panics
    /// If `k >= count()`.
    pub fn action(&self, k: usize) -> u8 {
        self.actions[k]
    }

    /// Entry `i` of vector `k`.
    ///
    /// # Panics
    /// If `k >= count()` or `i >= len()`.
    pub fn entry(&self, k: usize, i: usize) -> f32 {
        f32_at(self.vectors, k * self.len + i)
    }

    /// Vector `k`'s little-endian bytes.
    pub(crate) fn vector_bytes(&self, k: usize) -> &'a [u8] {
        &self.vectors[4 * k * self.len..4 * (k + 1) * self.len]
    }

    /// Bytes of actions and vectors.
    pub fn bytes(&self) -> usize {
        self.actions.len() + self.vectors.len()
    }
}
