//! Value-network policy: a dense ReLU network `V(b)` estimates the expected number of steps
//! left from belief `b`, and the agent takes the move that minimises the one-step lookahead
//!
//! `Q(a) = 1 + Σ_h P(a,h) V(b'_{a,h})`, with `P(a,h) = Σ_s b(s) Pr(h | s; agent_a)`,
//!
//! floored at `1e-10`, and `b'_{a,h} = b · Pr(h | ·; agent_a) / P(a,h)` (the found branch has
//! value 0). As in the reference (MODEL.md "Value network"): a move off the grid is not
//! excluded (the agent stays, its successors are those of staying), and `V` may be averaged over
//! the symmetric copies of its input (the file says which group).
//!
//! # One decision, one pass over the weights
//! All `4·H·copies` successor inputs form one batch. Each layer is computed in blocks of 16
//! output columns; a block's weights (at most `inputs × 64` bytes) are brought in from memory
//! once and reused from cache by the whole batch (the dense layers take it 4 rows at a time,
//! with the accumulators in registers), so a decision reads every weight from memory once.
//! On a target whose flash has no cache in front of it, that reuse is a re-read: each hidden
//! weight is fetched `batch / 4` times and each first-layer weight once per successor copy.
//!
//! The input `(2nx-1)(2ny-1)` is centred on the agent, so 3/4 of it is always zero: the first
//! layer never builds it. It walks the kernel's rows and, for each, gathers the few successor
//! beliefs whose (transformed) window covers that row, straight from `b · Pr(h | ·)`.
//!
//! Arithmetic is `f32` whatever the belief's precision (what the network was trained in).

use super::{Policy, PolicyError, check_grid, check_scratch};
use crate::belief::{Belief, PROBABILITY_FLOOR};
use crate::file::{DenseView, FileError, NetworkView, PolicyFile, WeightType};
use crate::grid::{Action, Cell, Symmetry};
use crate::model::{Likelihood, MAX_HIT_VALUES};
use crate::real::Real;

/// Output columns computed together (one or two SIMD registers wide).
const BLOCK: usize = 16;
/// Batch rows whose accumulators stay in registers in the dense layers.
const GROUP: usize = 4;
/// Input slots of one decision: one per (action, hit value).
const MAX_SLOTS: usize = 4 * MAX_HIT_VALUES;

/// Two actions whose `Q` differ by at most this fraction of the best `Q` (of 1 step, if
/// smaller) are tied, and the first wins. The network runs in `f32`: on exactly symmetric moves
/// its rounding leaves `Q`s about `1e-7` apart relative to their size (measured up to `2e-4`
/// steps on values of 2000), and such moves must not be told apart by rounding noise.
pub const VALUE_TIE_TOLERANCE: f64 = 1e-6;

/// Decoding of kernel entries, one implementation per [`WeightType`], so that the decision
/// kernels are compiled once for each with the conversion inlined (and no branch per weight).
trait KernelCodec {
    /// Entries `at..at + N` (not scaled).
    fn block<const N: usize>(kernel: &[u8], at: usize) -> [f32; N];
    /// Entries `at..at + out.len()` (not scaled).
    fn partial(kernel: &[u8], at: usize, out: &mut [f32]);
}

/// `f32` little-endian kernels.
struct F32Codec;
/// `i8` kernels (scaled per output by the caller).
struct I8Codec;

impl KernelCodec for F32Codec {
    #[inline(always)]
    fn block<const N: usize>(kernel: &[u8], at: usize) -> [f32; N] {
        let bytes = &kernel[4 * at..4 * (at + N)];
        core::array::from_fn(|j| {
            f32::from_le_bytes([
                bytes[4 * j],
                bytes[4 * j + 1],
                bytes[4 * j + 2],
                bytes[4 * j + 3],
            ])
        })
    }

    #[inline(always)]
    fn partial(kernel: &[u8], at: usize, out: &mut [f32]) {
        let bytes = &kernel[4 * at..4 * (at + out.len())];
        for (o, b) in out.iter_mut().zip(bytes.chunks_exact(4)) {
            *o = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
        }
    }
}

impl KernelCodec for I8Codec {
    #[inline(always)]
    fn block<const N: usize>(kernel: &[u8], at: usize) -> [f32; N] {
        let bytes = &kernel[at..at + N];
        core::array::from_fn(|j| f32::from(bytes[j] as i8))
    }

    #[inline(always)]
    fn partial(kernel: &[u8], at: usize, out: &mut [f32]) {
        let bytes = &kernel[at..at + out.len()];
        for (o, &b) in out.iter_mut().zip(bytes) {
            *o = f32::from(b as i8);
        }
    }
}

/// A value-network policy over a validated [`PolicyFile`].
#[derive(Debug)]
pub struct ValueNetwork<'a, T: Real> {
    net: NetworkView<'a>,
    lik: Likelihood<'a, T>,
    scratch: &'a mut [f32],
    last_q: [T; 4],
}

/// The scratch of one forward pass, split once.
struct Buffers<'s> {
    inputs: &'s mut [f32],
    ping: &'s mut [f32],
    pong: &'s mut [f32],
    values: &'s mut [f32],
}

impl<'a, T: Real> ValueNetwork<'a, T> {
    /// Batch rows of one decision: `4 · hit_values · copies`.
    pub const fn batch(hit_values: usize, copies: usize) -> usize {
        4 * hit_values * copies
    }

    /// `f32` scratch elements a decision needs, for `cells` grid cells, `hit_values`, the
    /// averaging group's `copies` and the widest hidden layer: the successor beliefs, two
    /// activation planes and the outputs. A `const fn`, so firmware can size a static buffer.
    ///
    /// The same as [`value_network_scratch_len`](super::value_network_scratch_len), which needs
    /// no type parameter.
    pub const fn scratch_len_for(
        cells: usize,
        hit_values: usize,
        copies: usize,
        max_hidden_width: usize,
    ) -> usize {
        super::value_network_scratch_len(cells, hit_values, copies, max_hidden_width)
    }

    /// `f32` scratch elements the network in `file` needs.
    pub fn scratch_len(file: &PolicyFile<'_>) -> Result<usize, FileError> {
        let net = file.network()?;
        let case = file.case();
        Ok(Self::scratch_len_for(
            case.grid().cells(),
            case.hit_values(),
            net.symmetry().copies(),
            net.max_hidden_width(),
        ))
    }

    /// The policy of `file`, deciding with `lik` (built for the file's case) and `scratch` of
    /// at least [`Self::scratch_len`] elements.
    pub fn new(
        file: &PolicyFile<'a>,
        lik: Likelihood<'a, T>,
        scratch: &'a mut [f32],
    ) -> Result<Self, PolicyError> {
        let net = file.network()?;
        let case = file.case();
        if lik.grid() != case.grid() || lik.hit_values() != case.hit_values() {
            return Err(PolicyError::File(FileError::CaseMismatch));
        }
        check_scratch(scratch, Self::scratch_len(file)?)?;
        Ok(ValueNetwork {
            net,
            lik,
            scratch,
            last_q: [T::ZERO; 4],
        })
    }

    /// The network's layers.
    pub fn network(&self) -> &NetworkView<'a> {
        &self.net
    }

    /// `Q(a)` of every action at the last decision (expected steps to the source).
    pub fn last_q(&self) -> [f64; 4] {
        self.last_q.map(Real::to_f64)
    }

    /// `V(b)`, averaged over the file's group if `symmetric`, else the raw output.
    pub fn value(&mut self, belief: &Belief<'_, T>, symmetric: bool) -> Result<f32, PolicyError> {
        check_grid(belief, &self.lik)?;
        let group = if symmetric {
            self.net.symmetry()
        } else {
            Symmetry::None
        };
        let cells = belief.grid().cells();
        let net = self.net;
        let mut buffers = self.buffers(1, group.copies());
        for (x, &p) in buffers.inputs[..cells]
            .iter_mut()
            .zip(belief.probabilities())
        {
            *x = p.to_f32();
        }
        let v = forward(&net, &mut buffers, &[belief.agent()], group, cells, belief)?;
        Ok(v[0])
    }

    /// `Q(a)` for every action (see the module docs), lowest is best.
    pub fn q_values(&mut self, belief: &Belief<'_, T>) -> Result<[f64; 4], PolicyError> {
        Ok(self.q_values_in(belief)?.map(Real::to_f64))
    }

    /// [`Self::q_values`] in the belief's precision, as the decision uses them: the successor
    /// probabilities, their floor and the sum over hits are in `T`, so an `f32` decision has
    /// no software double precision (in `f64` they are what the trainer computes).
    fn q_values_in(&mut self, belief: &Belief<'_, T>) -> Result<[T; 4], PolicyError> {
        check_grid(belief, &self.lik)?;
        let grid = belief.grid();
        let cells = grid.cells();
        let hit_values = self.lik.hit_values();
        let group = self.net.symmetry();
        let agents = Action::ALL.map(|a| grid.step_or_stay(belief.agent(), a));
        let floor = T::from_f64(PROBABILITY_FLOOR);
        let mut probability = [[T::ZERO; MAX_HIT_VALUES]; 4];
        let mut slot_cells = [Cell::default(); MAX_SLOTS];
        let (lik, net) = (self.lik, self.net);
        let mut buffers = self.buffers(4 * hit_values, group.copies());
        for (a, &cell) in agents.iter().enumerate() {
            let joint = belief.joint_probabilities(&lik, cell)?;
            for h in 0..hit_values {
                // Not below the floor, and the floor for a NaN (as `f64::max` would).
                let floored = if joint[h] >= floor { joint[h] } else { floor };
                probability[a][h] = floored;
                let slot = a * hit_values + h;
                slot_cells[slot] = cell;
                let x = &mut buffers.inputs[slot * cells..(slot + 1) * cells];
                belief.write_scaled_successor(&lik, cell, h, T::ONE / floored, x)?;
            }
        }
        let slots = 4 * hit_values;
        let values = forward(
            &net,
            &mut buffers,
            &slot_cells[..slots],
            group,
            cells,
            belief,
        )?;
        let mut q = [T::ONE; 4];
        for (a, q) in q.iter_mut().enumerate() {
            for h in 0..hit_values {
                *q += probability[a][h] * T::from_f32(values[a * hit_values + h]);
            }
            if !q.is_finite() {
                return Err(PolicyError::NonFinite);
            }
        }
        self.last_q = q;
        Ok(q)
    }

    fn buffers(&mut self, slots: usize, copies: usize) -> Buffers<'_> {
        let cells = self.lik.grid().cells();
        let batch = slots * copies;
        let width = self.net.max_hidden_width();
        let (inputs, rest) = self.scratch.split_at_mut(slots * cells);
        let (ping, rest) = rest.split_at_mut(batch * width);
        let (pong, rest) = rest.split_at_mut(batch * width);
        Buffers {
            inputs,
            ping,
            pong,
            values: &mut rest[..batch],
        }
    }
}

/// Runs the network on every slot's input (`buffers.inputs`, one belief over the grid per
/// slot, seen from `slot_cells[slot]`) and every copy of the group; returns `V` per slot,
/// averaged over the copies (written over the start of `buffers.values`).
fn forward<'b, T: Real>(
    net: &NetworkView<'_>,
    buffers: &'b mut Buffers<'_>,
    slot_cells: &[Cell],
    group: Symmetry,
    cells: usize,
    belief: &Belief<'_, T>,
) -> Result<&'b [f32], PolicyError> {
    let grid = belief.grid();
    let copies = group.copies();
    let batch = slot_cells.len() * copies;
    let layers = net.layers();
    let last = layers.len() - 1;
    let width = net.max_hidden_width();
    for (l, layer) in layers.iter().enumerate() {
        // Layer l reads ping (l odd) or pong (l even, l > 0) and writes the other, or the
        // values for the last layer.
        let (input, output): (&[f32], &mut [f32]) = match (l == last, l % 2) {
            (true, 0) => (&*buffers.pong, &mut *buffers.values),
            (true, _) => (&*buffers.ping, &mut *buffers.values),
            (false, 0) => (&*buffers.pong, &mut *buffers.ping),
            (false, _) => (&*buffers.ping, &mut *buffers.pong),
        };
        let out_stride = if l == last { 1 } else { width };
        if l == 0 {
            let inputs = &mut buffers.inputs[..slot_cells.len() * cells];
            match layer.weights() {
                WeightType::F32 => first_layer::<F32Codec>(
                    layer,
                    &*inputs,
                    slot_cells,
                    group,
                    grid,
                    output,
                    out_stride,
                    l != last,
                ),
                WeightType::I8 => {
                    quantise_inputs(inputs);
                    first_layer_quantised(
                        layer,
                        inputs,
                        slot_cells,
                        group,
                        grid,
                        output,
                        out_stride,
                        l != last,
                    );
                }
            }
        } else {
            let dense = match layer.weights() {
                WeightType::F32 => dense::<F32Codec>,
                WeightType::I8 => dense::<I8Codec>,
            };
            dense(layer, input, width, batch, output, out_stride, l != last);
        }
    }
    let values = &mut buffers.values[..batch];
    for slot in 0..slot_cells.len() {
        let copies_sum: f32 = values[slot * copies..(slot + 1) * copies].iter().sum();
        let v = copies_sum / copies as f32;
        if !v.is_finite() {
            return Err(PolicyError::NonFinite);
        }
        values[slot] = v;
    }
    Ok(&buffers.values[..slot_cells.len()])
}

/// `z = W x + bias` for the first layer without building the agent-centred inputs.
///
/// Copy `g` of a slot's input holds, at kernel row `r`, the belief at offset `g(r)` from the
/// slot's agent. Summing over all `g` of the group, the copy labelled `g` may as well put the
/// belief at offset `u` on row `g(u)` (the group is closed under inverses, and `V` is averaged
/// over the copies). A signed permutation of the axes makes that row affine in the source cell:
/// `r = r0 + sx·step_x + sy·step_y`, so each copy walks its window of rows directly, with its
/// 16 accumulators in registers. The rows of a block of columns are read from memory once and
/// then from cache by every copy.
#[allow(clippy::too_many_arguments)]
fn first_layer<C: KernelCodec>(
    layer: &DenseView<'_>,
    inputs: &[f32],
    slot_cells: &[Cell],
    group: Symmetry,
    grid: crate::grid::Grid,
    output: &mut [f32],
    out_stride: usize,
    relu: bool,
) {
    let (nx, ny) = (i32::from(grid.nx()), i32::from(grid.ny()));
    let wy = 2 * ny - 1;
    let row_of = |ux: i32, uy: i32| (nx - 1 + ux) * wy + (ny - 1 + uy);
    let cells = grid.cells();
    let copies = group.copies();
    let outputs = layer.outputs();
    let kernel = layer.kernel_bytes();
    for o0 in (0..outputs).step_by(BLOCK) {
        let width = BLOCK.min(outputs - o0);
        for (slot, agent) in slot_cells.iter().enumerate() {
            let x = &inputs[slot * cells..(slot + 1) * cells];
            let (ax, ay) = (i32::from(agent.x), i32::from(agent.y));
            for g in 0..copies {
                // Rows of the sources (0, 0), (1, 0) and (0, 1): the affine map of this copy.
                let at = |sx: i32, sy: i32| {
                    let (ux, uy) = group.apply(g, sx - ax, sy - ay);
                    row_of(ux, uy)
                };
                let r0 = at(0, 0);
                let (step_x, step_y) = (at(1, 0) - r0, at(0, 1) - r0);
                let rows = CopyRows {
                    r0,
                    step_x,
                    step_y,
                    outputs,
                    o0,
                };
                let acc = if width == BLOCK {
                    gather::<C, true>(kernel, x, nx, ny, &rows, width)
                } else {
                    gather::<C, false>(kernel, x, nx, ny, &rows, width)
                };
                let k = slot * copies + g;
                let out = &mut output[k * out_stride + o0..k * out_stride + o0 + width];
                for (j, out) in out.iter_mut().enumerate() {
                    *out = (acc[0][j] + acc[1][j]) + (acc[2][j] + acc[3][j]);
                }
                finish(layer, o0, out, relu);
            }
        }
    }
}

/// Where one symmetric copy finds its kernel rows: source `(sx, sy)` is on row
/// `r0 + sx·step_x + sy·step_y`; the block's columns start at `o0` of `outputs`.
struct CopyRows {
    r0: i32,
    step_x: i32,
    step_y: i32,
    outputs: usize,
    o0: usize,
}

/// `Σ_s x(s) · W[row(s), o0..o0 + BLOCK]` over the grid for one copy, in four independent
/// register accumulators (one per source `y mod 4`) so that consecutive rows do not wait on
/// one chain of adds. `FULL`: the block is `BLOCK` wide.
#[inline(always)]
fn gather<C: KernelCodec, const FULL: bool>(
    kernel: &[u8],
    x: &[f32],
    nx: i32,
    ny: i32,
    rows: &CopyRows,
    width: usize,
) -> [[f32; BLOCK]; 4] {
    let load = |row: i32| -> [f32; BLOCK] {
        let at = row as usize * rows.outputs + rows.o0;
        if FULL {
            C::block(kernel, at)
        } else {
            let mut w = [0.0; BLOCK];
            C::partial(kernel, at, &mut w[..width]);
            w
        }
    };
    #[inline(always)]
    fn axpy(acc: &mut [f32; BLOCK], c: f32, w: [f32; BLOCK]) {
        for (acc, w) in acc.iter_mut().zip(w) {
            *acc += c * w;
        }
    }
    let [mut a0, mut a1, mut a2, mut a3] = [[0.0f32; BLOCK]; 4];
    for sx in 0..nx {
        let row_x = rows.r0 + sx * rows.step_x;
        let xs = &x[(sx * ny) as usize..((sx + 1) * ny) as usize];
        let (quads, rest) = xs.as_chunks::<4>();
        let mut row = row_x;
        // Exact zeros are common (the agent's cell, and far cells for large hit counts,
        // whose likelihood underflows): their rows are skipped.
        for &[c0, c1, c2, c3] in quads {
            if c0 != 0.0 {
                axpy(&mut a0, c0, load(row));
            }
            if c1 != 0.0 {
                axpy(&mut a1, c1, load(row + rows.step_y));
            }
            if c2 != 0.0 {
                axpy(&mut a2, c2, load(row + 2 * rows.step_y));
            }
            if c3 != 0.0 {
                axpy(&mut a3, c3, load(row + 3 * rows.step_y));
            }
            row += 4 * rows.step_y;
        }
        for &c in rest {
            if c != 0.0 {
                axpy(&mut a0, c, load(row));
            }
            row += rows.step_y;
        }
    }
    [a0, a1, a2, a3]
}

/// Fixed-point units of a quantised input: `x = q · 2^-23`.
const INPUT_UNIT: f32 = 1.0 / (1u32 << 23) as f32;

/// Rewrites each input `x` (in `[0, 1]`, summing to at most 1 per slot: a belief, or a
/// successor scaled by `1 / P`) as the integer `q = ⌊x · 2^23 + ½⌋`, kept in the `f32` scratch
/// as the integer's bits (no unsafe, no conversion on reading back).
///
/// With `|w| ≤ 128` and `Σ q ≤ 2^23 + cells`, the first layer's sums `Σ q w` fit in an `i32`
/// for any grid below 2^23 cells, so they are exact: the same on every target whatever the
/// order of the additions, which lets each target take the loop shape it runs fastest. The
/// input keeps 23 bits per unit of probability, far finer than the `i8` weights' 8.
fn quantise_inputs(inputs: &mut [f32]) {
    for x in inputs {
        // `as` saturates, and maps NaN to 0: no input can overflow the sums.
        let q = (*x * (1u32 << 23) as f32 + 0.5) as i32;
        *x = f32::from_bits(q.clamp(0, 1 << 23) as u32);
    }
}

/// The integer a [`quantise_inputs`] entry holds.
#[inline(always)]
fn quantised(x: f32) -> i32 {
    x.to_bits() as i32
}

/// Output columns of one pass of the quantised first layer: eight `i32` accumulators fit the
/// Cortex-M4's registers beside the loop's pointers (and are one AVX2 register on a host).
const QUANTISED_BLOCK: usize = 8;

/// [`first_layer`] for an `i8` kernel on [`quantise_inputs`]'s integers, in exact `i32`
/// arithmetic; each output is then `scale · 2^-23 · Σ q w + bias`.
#[allow(clippy::too_many_arguments)]
fn first_layer_quantised(
    layer: &DenseView<'_>,
    inputs: &[f32],
    slot_cells: &[Cell],
    group: Symmetry,
    grid: crate::grid::Grid,
    output: &mut [f32],
    out_stride: usize,
    relu: bool,
) {
    let (nx, ny) = (i32::from(grid.nx()), i32::from(grid.ny()));
    let wy = 2 * ny - 1;
    let row_of = |ux: i32, uy: i32| (nx - 1 + ux) * wy + (ny - 1 + uy);
    let cells = grid.cells();
    let copies = group.copies();
    let outputs = layer.outputs();
    let kernel = layer.kernel_bytes();
    for o0 in (0..outputs).step_by(QUANTISED_BLOCK) {
        let width = QUANTISED_BLOCK.min(outputs - o0);
        for (slot, agent) in slot_cells.iter().enumerate() {
            let x = &inputs[slot * cells..(slot + 1) * cells];
            let (ax, ay) = (i32::from(agent.x), i32::from(agent.y));
            for g in 0..copies {
                let at = |sx: i32, sy: i32| {
                    let (ux, uy) = group.apply(g, sx - ax, sy - ay);
                    row_of(ux, uy)
                };
                let r0 = at(0, 0);
                let (step_x, step_y) = (at(1, 0) - r0, at(0, 1) - r0);
                let rows = CopyRows {
                    r0,
                    step_x,
                    step_y,
                    outputs,
                    o0,
                };
                let acc = if width == QUANTISED_BLOCK {
                    gather_quantised::<true>(kernel, x, nx, ny, &rows, width)
                } else {
                    gather_quantised::<false>(kernel, x, nx, ny, &rows, width)
                };
                let k = slot * copies + g;
                let out = &mut output[k * out_stride + o0..k * out_stride + o0 + width];
                for (out, &acc) in out.iter_mut().zip(&acc) {
                    // Exact below 2^24; beyond, rounded the same way on every target.
                    *out = acc as f32 * INPUT_UNIT;
                }
                finish(layer, o0, out, relu);
            }
        }
    }
}

/// `Σ_s q(s) · W[row(s), o0..o0 + QUANTISED_BLOCK]` over the grid for one copy, skipping the
/// zeros (the agent's cell, and every cell below half a unit). `FULL`: the block is
/// `QUANTISED_BLOCK` wide (else `width`, the rest reads as zero).
#[inline(always)]
fn gather_quantised<const FULL: bool>(
    kernel: &[u8],
    x: &[f32],
    nx: i32,
    ny: i32,
    rows: &CopyRows,
    width: usize,
) -> [i32; QUANTISED_BLOCK] {
    let mut acc = [0i32; QUANTISED_BLOCK];
    for sx in 0..nx {
        let mut row = rows.r0 + sx * rows.step_x;
        for &c in &x[(sx * ny) as usize..((sx + 1) * ny) as usize] {
            let q = quantised(c);
            if q != 0 {
                let at = row as usize * rows.outputs + rows.o0;
                let mut w = [0u8; QUANTISED_BLOCK];
                if FULL {
                    w.copy_from_slice(&kernel[at..at + QUANTISED_BLOCK]);
                } else {
                    w[..width].copy_from_slice(&kernel[at..at + width]);
                }
                for (acc, &w) in acc.iter_mut().zip(&w) {
                    // Cannot overflow (see `quantise_inputs`); wrapping, so no data can panic.
                    *acc = acc.wrapping_add(q.wrapping_mul(i32::from(w as i8)));
                }
            }
            row += rows.step_y;
        }
    }
    acc
}

/// `z = W a + bias` over the batch, `a` rows `in_stride` apart.
fn dense<C: KernelCodec>(
    layer: &DenseView<'_>,
    input: &[f32],
    in_stride: usize,
    batch: usize,
    output: &mut [f32],
    out_stride: usize,
    relu: bool,
) {
    let (inputs, outputs) = (layer.inputs(), layer.outputs());
    let kernel = layer.kernel_bytes();
    for o0 in (0..outputs).step_by(BLOCK) {
        let width = BLOCK.min(outputs - o0);
        for k0 in (0..batch).step_by(GROUP) {
            let rows = GROUP.min(batch - k0);
            // Rows past the batch repeat the first one and are dropped: no branch in the loop.
            let activations: [&[f32]; GROUP] = core::array::from_fn(|m| {
                let base = (k0 + if m < rows { m } else { 0 }) * in_stride;
                &input[base..base + inputs]
            });
            let acc = if width == BLOCK {
                accumulate::<C, true>(kernel, outputs, o0, width, &activations)
            } else {
                accumulate::<C, false>(kernel, outputs, o0, width, &activations)
            };
            for (m, acc) in acc.iter().enumerate().take(rows) {
                let k = k0 + m;
                let out = &mut output[k * out_stride + o0..k * out_stride + o0 + width];
                out.copy_from_slice(&acc[..width]);
                finish(layer, o0, out, relu);
            }
        }
    }
}

/// `Σ_i a_m[i] · W[i, o0..o0 + BLOCK]` for the `GROUP` activation rows `a_m`, accumulators in
/// registers. `FULL`: the block is `BLOCK` wide (else `width`, the rest reads as zero).
#[inline(always)]
fn accumulate<C: KernelCodec, const FULL: bool>(
    kernel: &[u8],
    outputs: usize,
    o0: usize,
    width: usize,
    activations: &[&[f32]; GROUP],
) -> [[f32; BLOCK]; GROUP] {
    let mut acc = [[0.0f32; BLOCK]; GROUP];
    let inputs = activations[0].len();
    for i in 0..inputs {
        let at = i * outputs + o0;
        let w: [f32; BLOCK] = if FULL {
            C::block(kernel, at)
        } else {
            let mut w = [0.0; BLOCK];
            C::partial(kernel, at, &mut w[..width]);
            w
        };
        for (acc, a) in acc.iter_mut().zip(activations) {
            // `a` has `inputs` entries (sliced so), so this index is checked once per row.
            let a = a[i];
            for (acc, w) in acc.iter_mut().zip(w) {
                *acc += a * w;
            }
        }
    }
    acc
}

/// Scale (for `i8` kernels), bias and activation of outputs `o0..o0 + out.len()`.
#[inline]
fn finish(layer: &DenseView<'_>, o0: usize, out: &mut [f32], relu: bool) {
    let quantised = layer.weights() == WeightType::I8;
    for (j, z) in out.iter_mut().enumerate() {
        let scaled = if quantised {
            *z * layer.scale(o0 + j)
        } else {
            *z
        };
        let v = scaled + layer.bias(o0 + j);
        // Not `v.max(0.0)`: that would turn a NaN (an overflow inside the network) into 0
        // and hide it; this lets it reach the finiteness check on the output.
        *z = if relu && v < 0.0 { 0.0 } else { v };
    }
}

impl<T: Real> Policy<T> for ValueNetwork<'_, T> {
    fn choose(&mut self, belief: &Belief<'_, T>) -> Result<Action, PolicyError> {
        let q = self.q_values_in(belief)?;
        let tolerance = T::from_f64(VALUE_TIE_TOLERANCE);
        Ok(super::first_within(&q, tolerance, false))
    }
}
