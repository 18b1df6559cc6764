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

/// A validated alpha-vector set, in place: dense, or in low rank (vector `k` is
/// `Σ_j c_kj β_j` over [`AlphaView::rank`] basis vectors `β_j`).
#[derive(Clone, Copy, Debug)]
pub struct AlphaView<'a> {
    pub(super) count: usize,
    pub(super) len: usize,
    /// 0 for a dense set.
    pub(super) rank: usize,
    /// The basis' and coefficients' type (`f32` for a dense set).
    pub(super) weights: WeightType,
    pub(super) lookahead: bool,
    pub(super) symmetry: Symmetry,
    pub(super) actions: &'a [u8],
    /// The vectors of a dense set, the basis of a low-rank one.
    pub(super) vectors: &'a [u8],
    /// Row-major `(count, rank)`; empty for a dense set.
    pub(super) coefficients: &'a [u8],
    /// An `i8` set's basis scales, row-major `(rank, blocks)`; empty otherwise.
    pub(super) basis_scales: &'a [u8],
    /// An `i8` set's coefficient scales, one per basis vector; empty otherwise.
    pub(super) coefficient_scales: &'a [u8],
    /// An `i8` set's coefficient offsets, one per basis vector; empty otherwise (and in
    /// format version 1, where they are 0).
    pub(super) coefficient_offsets: &'a [u8],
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

    /// Number of basis vectors of a low-rank set; 0 for a dense one.
    pub const fn rank(&self) -> usize {
        self.rank
    }

    /// Numbers stored: `count · len` for a dense set, `rank · len + count · rank` in low rank.
    pub const fn numbers(&self) -> usize {
        if self.rank == 0 {
            self.count * self.len
        } else {
            self.rank * self.len + self.count * self.rank
        }
    }

    /// True if the file asks for one-step lookahead.
    pub const fn lookahead(&self) -> bool {
        self.lookahead
    }

    /// The group the set is closed under ([`crate::file::AlphaSpec::symmetry`]).
    pub const fn symmetry(&self) -> Symmetry {
        self.symmetry
    }

    /// How a low-rank set's basis and coefficients are stored (`f32` for a dense set).
    pub const fn weights(&self) -> WeightType {
        self.weights
    }

    /// The action index (0..4) of vector `k`.
    ///
    /// # Panics
    /// If `k >= count()`.
    pub fn action(&self, k: usize) -> u8 {
        self.actions[k]
    }

    /// Entry `i` of vector `k` (in low rank, `Σ_j c_kj β_j[i]` summed in `f32`).
    ///
    /// # Panics
    /// If `k >= count()` or `i >= len()`.
    pub fn entry(&self, k: usize, i: usize) -> f32 {
        if self.rank == 0 {
            return f32_at(self.vectors, k * self.len + i);
        }
        (0..self.rank).fold(0.0, |sum, j| {
            sum + self.coefficient(k, j) * self.basis_entry(j, i)
        })
    }

    /// Coefficient `j` of vector `k` in a low-rank set.
    ///
    /// # Panics
    /// If the set is dense, `k >= count()` or `j >= rank()`.
    pub fn coefficient(&self, k: usize, j: usize) -> f32 {
        assert!(j < self.rank, "coefficient {j} of a rank-{} set", self.rank);
        match self.weights {
            WeightType::F32 => f32_at(self.coefficients, k * self.rank + j),
            WeightType::I8 => {
                self.coefficient_offset(j)
                    + f32::from(self.coefficients[k * self.rank + j] as i8)
                        * self.coefficient_scale(j)
            }
        }
    }

    /// Entry `i` of basis vector `j` in a low-rank set.
    ///
    /// # Panics
    /// If the set is dense, `j >= rank()` or `i >= len()`.
    pub fn basis_entry(&self, j: usize, i: usize) -> f32 {
        assert!(
            j < self.rank,
            "basis vector {j} of a rank-{} set",
            self.rank
        );
        match self.weights {
            WeightType::F32 => f32_at(self.vectors, j * self.len + i),
            WeightType::I8 => {
                let blocks = low_rank_blocks(self.len);
                f32::from(self.vectors[j * self.len + i] as i8)
                    * f32_at(self.basis_scales, j * blocks + i / LOW_RANK_BLOCK)
            }
        }
    }

    /// The scale of an `i8` set's coefficients of basis vector `j`.
    pub(crate) fn coefficient_scale(&self, j: usize) -> f32 {
        f32_at(self.coefficient_scales, j)
    }

    /// The offset of an `i8` set's coefficients of basis vector `j` (0 without offsets).
    pub(crate) fn coefficient_offset(&self, j: usize) -> f32 {
        if self.coefficient_offsets.is_empty() {
            0.0
        } else {
            f32_at(self.coefficient_offsets, j)
        }
    }

    /// An `i8` set's block scales of basis vector `j` (empty for an `f32` set).
    pub(crate) fn basis_scale_bytes(&self, j: usize) -> &'a [u8] {
        let blocks = low_rank_blocks(self.len);
        self.basis_scales
            .get(4 * j * blocks..4 * (j + 1) * blocks)
            .unwrap_or(&[])
    }

    /// The little-endian bytes of row `k` of the vectors section: vector `k` of a dense set,
    /// basis vector `k` of a low-rank one (`i8` entries in an `i8` set).
    pub(crate) fn row_bytes(&self, k: usize) -> &'a [u8] {
        let size = self.weights.bytes();
        &self.vectors[size * k * self.len..size * (k + 1) * self.len]
    }

    /// Vector `k`'s coefficients, little-endian (empty for a dense set; `i8` in an `i8` set).
    pub(crate) fn coefficient_bytes(&self, k: usize) -> &'a [u8] {
        let size = self.weights.bytes();
        &self.coefficients[size * k * self.rank..size * (k + 1) * self.rank]
    }

    /// Bytes of actions, vectors (or basis), coefficients and their scales.
    pub fn bytes(&self) -> usize {
        self.actions.len()
            + self.vectors.len()
            + self.coefficients.len()
            + self.basis_scales.len()
            + self.coefficient_scales.len()
            + self.coefficient_offsets.len()
    }
}
