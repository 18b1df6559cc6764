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
//! layer never builds it. Each successor copy walks the kernel rows its window covers, straight
//! from `b · Pr(h | ·)`; on a host, two successors of the same move (the same agent, so the
//! same rows) walk together and load each row once.
//!
//! Arithmetic is `f32` whatever the belief's precision (what the network was trained in),
//! except an `i8` first layer: each successor is quantised to 15-bit integers (at most 2^23
//! units a row), and its non-zero inputs are multiplied into exact `i32` sums, which are the
//! same bits on every target whatever the order of the additions. The successors' weights
//! `P(a,h)`, their floor, the sum over hits and the tie rule are in the belief's precision.

use super::{Policy, PolicyError, check_grid, check_scratch};
use crate::belief::{Belief, PROBABILITY_FLOOR};
use crate::file::{DenseView, FileError, NetworkView, PolicyFile, WeightType};
use crate::grid::{Action, Cell, Symmetry};
use crate::model::{Likelihood, MAX_HIT_VALUES};
use crate::real::Real;

/// Output columns computed together (one or two SIMD registers wide) in the `f32` first layer.
const BLOCK: usize = 16;
/// Output columns and batch rows whose sums stay in registers in the dense layers: on a host
/// 16 columns (one or two SIMD registers) by 4 rows; on a Cortex-M (no SIMD, 32
/// single-precision registers) 4 columns by 4 rows, measured fastest there (7.53 M
/// instructions for the 32x2 `f32` network's decision against 8.57 M with the host's shape).
/// Each output's additions come in the same order whatever the shape, so every target
/// computes the same bits.
#[cfg(not(target_arch = "arm"))]
const DENSE_BLOCK: usize = 16;
#[cfg(target_arch = "arm")]
const DENSE_BLOCK: usize = 4;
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
    /// The group `V` is averaged over: the file's, or none (see [`Self::set_averaging`]).
    group: Symmetry,
    last_q: [T; 4],
}

/// The scratch of one forward pass, split once.
struct Buffers<'s> {
    inputs: &'s mut [f32],
    ping: &'s mut [f32],
    pong: &'s mut [f32],
    values: &'s mut [f32],
    /// An `i8` layer's non-zero inputs of one row, with their kernel rows.
    list: &'s mut [[f32; 2]],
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
            group: net.symmetry(),
            last_q: [T::ZERO; 4],
        })
    }

    /// Average `V` over the file's symmetry group (the default, as the network was trained), or
    /// not: then a decision runs the network on `4·H` successors instead of `4·H·copies`
    /// (8 times fewer with D4). That can cost much: the bundled 32x2 network then fails 6 % of
    /// its `isotropic-small` searches, against 0.04 % (README, "The runtime on a
    /// microcontroller").
    pub fn set_averaging(&mut self, average: bool) {
        self.group = if average {
            self.net.symmetry()
        } else {
            Symmetry::None
        };
    }

    /// The group `V` is averaged over in decisions.
    pub fn averaging(&self) -> Symmetry {
        self.group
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
        let group = self.group;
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
        let q = lookahead_q(&probability, values, hit_values)?;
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
        let (values, rest) = rest.split_at_mut(batch);
        let (list, _) = rest.as_chunks_mut::<2>();
        Buffers {
            inputs,
            ping,
            pong,
            values,
            list,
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
        let relu = l != last;
        match (l, layer.weights()) {
            (0, WeightType::F32) => first_layer::<F32Codec>(
                layer,
                &buffers.inputs[..slot_cells.len() * cells],
                slot_cells,
                group,
                grid,
                output,
                out_stride,
                relu,
            ),
            (0, WeightType::I8) => {
                let inputs = &mut buffers.inputs[..slot_cells.len() * cells];
                let mut units = [0.0f32; MAX_SLOTS];
                quantise_rows(inputs, cells, cells, &mut units);
                first_layer_quantised(
                    layer,
                    inputs,
                    &units,
                    buffers.list,
                    slot_cells,
                    group,
                    grid,
                    output,
                    out_stride,
                    relu,
                );
            }
            _ => dense_layer(layer, input, width, batch, output, out_stride, relu),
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
///
/// The `H` successors of one move (consecutive slots with the same agent cell) read the same
/// rows, so up to [`SHARED_SLOTS`] of them walk the window together and each row is loaded
/// once for all of them: a decision reads the kernel `H` times less from cache (the windy
/// grids' 834 KB window of a 16-wide block does not fit a 1 MB L2 with the tables beside it).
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
    let cells = grid.cells();
    let copies = group.copies();
    let outputs = layer.outputs();
    let kernel = layer.kernel_bytes();
    for o0 in (0..outputs).step_by(BLOCK) {
        let width = BLOCK.min(outputs - o0);
        let mut first = 0;
        while first < slot_cells.len() {
            let agent = slot_cells[first];
            let run = slot_cells[first..]
                .iter()
                .take(SHARED_SLOTS)
                .take_while(|&&c| c == agent)
                .count();
            let x = &inputs[first * cells..(first + run) * cells];
            for g in 0..copies {
                let (r0, step_x, step_y) = copy_row_map(group, g, agent, grid);
                let rows = CopyRows {
                    r0,
                    step_x,
                    step_y,
                    outputs,
                    o0,
                };
                let slot_input = |i: usize| &x[i * cells..(i + 1) * cells];
                // The first `run` entries are the slots' sums.
                let sums: [[[f32; BLOCK]; 4]; 2] = match run {
                    #[cfg(not(target_arch = "arm"))]
                    2 => {
                        let pair = [slot_input(0), slot_input(1)];
                        if width == BLOCK {
                            gather_pair::<C, true>(kernel, pair, nx, ny, &rows, width)
                        } else {
                            gather_pair::<C, false>(kernel, pair, nx, ny, &rows, width)
                        }
                    }
                    _ => {
                        let alone = if width == BLOCK {
                            gather::<C, true>(kernel, slot_input(0), nx, ny, &rows, width)
                        } else {
                            gather::<C, false>(kernel, slot_input(0), nx, ny, &rows, width)
                        };
                        [alone, [[0.0; BLOCK]; 4]]
                    }
                };
                for (i, acc) in sums[..run].iter().enumerate() {
                    let k = (first + i) * copies + g;
                    let out = &mut output[k * out_stride + o0..k * out_stride + o0 + width];
                    for (j, out) in out.iter_mut().enumerate() {
                        *out = (acc[0][j] + acc[1][j]) + (acc[2][j] + acc[3][j]);
                    }
                    finish(layer, o0, out, relu);
                }
            }
            first += run;
        }
    }
}

/// Successor slots whose first-layer sums share one walk over the kernel rows. Measured with
/// the `policies` bench: pairs make a windy decision about 1.4x faster and an
/// `isotropic-small` one 1.2x; walking 3 or 4 slots together made the `isotropic-small` ones
/// slower than one at a time (their accumulators spill), and so did a branch per slot and cell.
/// A Cortex-M4 has no cache to spare reads of, and keeps the accumulators in memory either
/// way: pairs cost it 9 % more instructions, so there each slot walks alone ([`gather`]). The
/// sums are the same bits either way.
#[cfg(not(target_arch = "arm"))]
const SHARED_SLOTS: usize = 2;
#[cfg(target_arch = "arm")]
const SHARED_SLOTS: usize = 1;

/// Copy `g`'s kernel row of the source `(sx, sy)` is `r0 + sx·step_x + sy·step_y` for the
/// agent at `agent`: the rows of the sources (0, 0), (1, 0) and (0, 1) give the affine map.
#[inline(always)]
fn copy_row_map(
    group: Symmetry,
    g: usize,
    agent: Cell,
    grid: crate::grid::Grid,
) -> (i32, i32, i32) {
    let (nx, ny) = (i32::from(grid.nx()), i32::from(grid.ny()));
    let (ax, ay) = (i32::from(agent.x), i32::from(agent.y));
    let at = |sx: i32, sy: i32| {
        let (ux, uy) = group.apply(g, sx - ax, sy - ay);
        (nx - 1 + ux) * (2 * ny - 1) + (ny - 1 + uy)
    };
    let r0 = at(0, 0);
    (r0, at(1, 0) - r0, at(0, 1) - r0)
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

impl CopyRows {
    /// The block's `width` entries of kernel row `row` (zeros past `width`; `FULL`: the block
    /// is `BLOCK` wide).
    #[inline(always)]
    fn load<C: KernelCodec, const FULL: bool>(
        &self,
        kernel: &[u8],
        row: i32,
        width: usize,
    ) -> [f32; BLOCK] {
        let at = row as usize * self.outputs + self.o0;
        if FULL {
            C::block(kernel, at)
        } else {
            let mut w = [0.0; BLOCK];
            C::partial(kernel, at, &mut w[..width]);
            w
        }
    }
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
    let load = |row: i32| rows.load::<C, FULL>(kernel, row, width);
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

/// [`gather`] of two slots seen from the same agent (the same rows), each row loaded once for
/// both. Each slot's additions come in the order of [`gather`], and an input of zero beside a
/// non-zero one adds an exact `+0` (weights are finite, and a sum from `+0` is never `-0`),
/// so the sums are the same bits as one slot at a time.
#[cfg(not(target_arch = "arm"))]
#[inline(always)]
fn gather_pair<C: KernelCodec, const FULL: bool>(
    kernel: &[u8],
    [x, y]: [&[f32]; 2],
    nx: i32,
    ny: i32,
    rows: &CopyRows,
    width: usize,
) -> [[[f32; BLOCK]; 4]; 2] {
    let load = |row: i32| rows.load::<C, FULL>(kernel, row, width);
    #[inline(always)]
    fn axpy2(acc: &mut [f32; BLOCK], bcc: &mut [f32; BLOCK], c: f32, d: f32, w: [f32; BLOCK]) {
        for ((acc, bcc), w) in acc.iter_mut().zip(bcc.iter_mut()).zip(w) {
            *acc += c * w;
            *bcc += d * w;
        }
    }
    let [mut a0, mut a1, mut a2, mut a3] = [[0.0f32; BLOCK]; 4];
    let [mut b0, mut b1, mut b2, mut b3] = [[0.0f32; BLOCK]; 4];
    for sx in 0..nx {
        let row_x = rows.r0 + sx * rows.step_x;
        let column = (sx * ny) as usize..((sx + 1) * ny) as usize;
        let (xq, xr) = x[column.clone()].as_chunks::<4>();
        let (yq, yr) = y[column].as_chunks::<4>();
        let mut row = row_x;
        for (&[c0, c1, c2, c3], &[d0, d1, d2, d3]) in xq.iter().zip(yq) {
            if c0 != 0.0 || d0 != 0.0 {
                axpy2(&mut a0, &mut b0, c0, d0, load(row));
            }
            if c1 != 0.0 || d1 != 0.0 {
                axpy2(&mut a1, &mut b1, c1, d1, load(row + rows.step_y));
            }
            if c2 != 0.0 || d2 != 0.0 {
                axpy2(&mut a2, &mut b2, c2, d2, load(row + 2 * rows.step_y));
            }
            if c3 != 0.0 || d3 != 0.0 {
                axpy2(&mut a3, &mut b3, c3, d3, load(row + 3 * rows.step_y));
            }
            row += 4 * rows.step_y;
        }
        for (&c, &d) in xr.iter().zip(yr) {
            if c != 0.0 || d != 0.0 {
                axpy2(&mut a0, &mut b0, c, d, load(row));
            }
            row += rows.step_y;
        }
    }
    [[a0, a1, a2, a3], [b0, b1, b2, b3]]
}

/// The largest quantised input: inputs are 16-bit integers, so that a Cortex-M4 multiplies
/// two pairs of them in one instruction.
const Q_MAX: f32 = 32767.0;
/// The sum of a row's values in units: `Σ q` is at most `2^23` plus half a unit of rounding
/// per value, below `2^24` for any row under `2^23` values, and with `|w| ≤ 128`,
/// `128 · 2^24 = 2^31` bounds every sum `Σ q w`: `i32` sums are exact.
const Q_SUM_MAX: f32 = 8_388_608.0;

/// Rewrites each row's values `x ≥ 0` (a slot's belief or successor, or a layer's
/// activations after ReLU; rows `stride` apart, the first `len` entries of each) as integers
/// `q = ⌊x / unit + ½⌋`, kept in the `f32` scratch as the integer's bits (no unsafe, no
/// conversion on reading back), and writes each row's `unit`: the row's largest value is at
/// most `32767` units and its sum at most `2^23`.
///
/// An `i8` layer then sums `Σ q w` exactly in `i32`: the same on every target whatever the
/// order of the additions, so each target may take the loop shape it runs fastest. Fifteen
/// bits relative to the row's largest value are far finer than the weights' eight.
fn quantise_rows(values: &mut [f32], len: usize, stride: usize, units: &mut [f32]) {
    for (row, unit) in values.chunks_mut(stride).zip(units.iter_mut()) {
        let Some(x) = row.get_mut(..len) else { break };
        let (max, sum) = x
            .iter()
            .fold((0.0f32, 0.0f32), |(m, s), &v| (m.max(v), s + v));
        let scale = (Q_MAX / max).min(Q_SUM_MAX / sum);
        // A row of zeros (or of nothing finite) has no unit: every q is 0.
        let usable = max > 0.0 && scale.is_finite() && scale > 0.0;
        *unit = if usable { 1.0 / scale } else { 0.0 };
        for x in x.iter_mut() {
            // `as` saturates and maps NaN to 0; the clamp keeps q within 16 bits.
            let q = if usable {
                ((*x * scale + 0.5) as i32).clamp(0, Q_MAX as i32)
            } else {
                0
            };
            *x = f32::from_bits(q as u32);
        }
    }
}

/// The integer a [`quantise_rows`] entry holds.
#[inline(always)]
fn quantised(x: f32) -> i32 {
    x.to_bits() as i32
}

/// Output columns of one pass of the compact quantised first layer.
const QUANTISED_BLOCK: usize = 8;

/// [`first_layer`] for an `i8` kernel on [`quantise_rows`]' integers, in exact `i32`
/// arithmetic: each copy's non-zero inputs are listed once with their kernel rows, and the
/// list is run for each block of outputs. Each output is `scale · unit · Σ q w + bias`.
#[allow(clippy::too_many_arguments)]
fn first_layer_quantised(
    layer: &DenseView<'_>,
    inputs: &[f32],
    units: &[f32],
    list: &mut [[f32; 2]],
    slot_cells: &[Cell],
    group: Symmetry,
    grid: crate::grid::Grid,
    output: &mut [f32],
    out_stride: usize,
    relu: bool,
) {
    let ny = usize::from(grid.ny());
    let cells = grid.cells();
    let copies = group.copies();
    let outputs = layer.outputs();
    for (slot, &agent) in slot_cells.iter().enumerate() {
        let x = &inputs[slot * cells..(slot + 1) * cells];
        for g in 0..copies {
            let (r0, step_x, step_y) = copy_row_map(group, g, agent, grid);
            let o = outputs as i32;
            let n = list_inputs(list, x, ny, r0 * o, step_x * o, step_y * o);
            let k = slot * copies + g;
            let out = &mut output[k * out_stride..k * out_stride + outputs];
            quantised_outputs(layer, &list[..n], units[slot], out, relu);
        }
    }
}

/// Lists one copy's non-zero inputs `q` (grid layout, columns of `ny`) with the offsets of
/// their kernel rows, `first + sx·step_x + sy·step_y` (in bytes); returns the count.
/// Not inlined, so that the loop keeps its few values in registers.
#[inline(never)]
fn list_inputs(
    list: &mut [[f32; 2]],
    x: &[f32],
    ny: usize,
    first: i32,
    step_x: i32,
    step_y: i32,
) -> usize {
    let mut n = 0;
    for (sx, column) in x.chunks_exact(ny).enumerate() {
        let mut offset = first + sx as i32 * step_x;
        for &c in column {
            if quantised(c) != 0
                && let Some(entry) = list.get_mut(n)
            {
                *entry = [c, f32::from_bits(offset as u32)];
                n += 1;
            }
            offset += step_y;
        }
    }
    n
}

/// Every output of an `i8` layer for one row given as a `list` of its non-zero inputs `q`
/// with the offsets of their kernel rows: `scale · unit · Σ q w + bias`, then the activation.
fn quantised_outputs(
    layer: &DenseView<'_>,
    list: &[[f32; 2]],
    unit: f32,
    out: &mut [f32],
    relu: bool,
) {
    let kernel = layer.kernel_bytes();
    let outputs = out.len();
    for o0 in (0..outputs).step_by(QUANTISED_BLOCK) {
        let width = QUANTISED_BLOCK.min(outputs - o0);
        // Rows of whole blocks: the block's weights are one 8-byte chunk of the kernel.
        let acc = match kernel.get(o0..) {
            Some(from) if width == QUANTISED_BLOCK && outputs.is_multiple_of(QUANTISED_BLOCK) => {
                accumulate_list(list, from.as_chunks::<QUANTISED_BLOCK>().0)
            }
            _ => accumulate_list_partial(list, kernel, o0, width),
        };
        let block = &mut out[o0..o0 + width];
        for (z, &acc) in block.iter_mut().zip(&acc) {
            *z = acc as f32 * unit;
        }
        finish(layer, o0, block, relu);
    }
}

/// `Σ q · W[offset .. offset + QUANTISED_BLOCK]` over the `list` of `(q, offset)`, the
/// kernel (from the block's first column) as chunks of one block each (offsets are whole
/// rows of whole blocks, so a chunk's index is `offset / QUANTISED_BLOCK`).
///
/// Not inlined, and with its eight sums in named locals: on its own the loop keeps them in
/// registers (a Cortex-M4 has thirteen), which it does not inside a layer's loop nest.
/// Cannot overflow (see [`Q_SUM_MAX`]); wrapping, so that no data can panic.
#[inline(never)]
fn accumulate_list(list: &[[f32; 2]], blocks: &[[u8; QUANTISED_BLOCK]]) -> [i32; QUANTISED_BLOCK] {
    let [
        mut a0,
        mut a1,
        mut a2,
        mut a3,
        mut a4,
        mut a5,
        mut a6,
        mut a7,
    ] = [0i32; 8];
    let Some(last) = blocks.len().checked_sub(1) else {
        return [0; QUANTISED_BLOCK];
    };
    for &[q, offset] in list {
        let q = quantised(q);
        // Offsets are rows of the kernel: the clamp never acts, and proves the index in range
        // without a branch.
        let w = &blocks[(offset.to_bits() as usize / QUANTISED_BLOCK).min(last)];
        // Each weight read and sign-extended in one load, used at once: one register.
        let w = |j: usize| i32::from(w[j] as i8);
        a0 = a0.wrapping_add(q.wrapping_mul(w(0)));
        a1 = a1.wrapping_add(q.wrapping_mul(w(1)));
        a2 = a2.wrapping_add(q.wrapping_mul(w(2)));
        a3 = a3.wrapping_add(q.wrapping_mul(w(3)));
        a4 = a4.wrapping_add(q.wrapping_mul(w(4)));
        a5 = a5.wrapping_add(q.wrapping_mul(w(5)));
        a6 = a6.wrapping_add(q.wrapping_mul(w(6)));
        a7 = a7.wrapping_add(q.wrapping_mul(w(7)));
    }
    [a0, a1, a2, a3, a4, a5, a6, a7]
}

/// [`accumulate_list`] for a block of `width < QUANTISED_BLOCK` outputs (the rest is 0).
fn accumulate_list_partial(
    list: &[[f32; 2]],
    kernel: &[u8],
    o0: usize,
    width: usize,
) -> [i32; QUANTISED_BLOCK] {
    let mut acc = [0i32; QUANTISED_BLOCK];
    for &[q, offset] in list {
        let (q, at) = (quantised(q), offset.to_bits() as usize + o0);
        let Some(w) = kernel.get(at..at + width) else {
            continue;
        };
        for (acc, &w) in acc.iter_mut().zip(w) {
            *acc = acc.wrapping_add(q.wrapping_mul(i32::from(w as i8)));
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
    for o0 in (0..outputs).step_by(DENSE_BLOCK) {
        let width = DENSE_BLOCK.min(outputs - o0);
        for k0 in (0..batch).step_by(GROUP) {
            let rows = GROUP.min(batch - k0);
            // Rows past the batch repeat the first one and are dropped: no branch in the loop.
            let activations: [&[f32]; GROUP] = core::array::from_fn(|m| {
                let base = (k0 + if m < rows { m } else { 0 }) * in_stride;
                &input[base..base + inputs]
            });
            let acc = if width == DENSE_BLOCK {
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

/// `Σ_i a_m[i] · W[i, o0..o0 + DENSE_BLOCK]` for the `GROUP` activation rows `a_m`,
/// accumulators in registers. `FULL`: the block is `DENSE_BLOCK` wide (else `width`, the rest
/// reads as zero).
#[inline(always)]
fn accumulate<C: KernelCodec, const FULL: bool>(
    kernel: &[u8],
    outputs: usize,
    o0: usize,
    width: usize,
    activations: &[&[f32]; GROUP],
) -> [[f32; DENSE_BLOCK]; GROUP] {
    let mut acc = [[0.0f32; DENSE_BLOCK]; GROUP];
    let inputs = activations[0].len();
    for i in 0..inputs {
        let at = i * outputs + o0;
        let w: [f32; DENSE_BLOCK] = if FULL {
            C::block(kernel, at)
        } else {
            let mut w = [0.0; DENSE_BLOCK];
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
/// The one-step lookahead `Q(a) = 1 + Σ_h P(a,h) V(b'_{a,h})` of every action from the
/// successors' probabilities (floored) and values (`values[a·H + h]`), in the belief's
/// precision; a `Q` that is not finite is an error. Shared by the value and feature networks.
pub(super) fn lookahead_q<T: Real>(
    probability: &[[T; MAX_HIT_VALUES]; 4],
    values: &[f32],
    hit_values: usize,
) -> Result<[T; 4], PolicyError> {
    let mut q = [T::ONE; 4];
    for (a, q) in q.iter_mut().enumerate() {
        for h in 0..hit_values {
            *q += probability[a][h] * T::from_f32(values[a * hit_values + h]);
        }
        if !q.is_finite() {
            return Err(PolicyError::NonFinite);
        }
    }
    Ok(q)
}

/// One dense layer over `batch` rows of `input` (`in_stride` apart) into `output` (rows
/// `out_stride` apart), ReLU if `relu`, for either weight type.
pub(super) fn dense_layer(
    layer: &DenseView<'_>,
    input: &[f32],
    in_stride: usize,
    batch: usize,
    output: &mut [f32],
    out_stride: usize,
    relu: bool,
) {
    match layer.weights() {
        WeightType::F32 => {
            dense::<F32Codec>(layer, input, in_stride, batch, output, out_stride, relu);
        }
        WeightType::I8 => {
            dense::<I8Codec>(layer, input, in_stride, batch, output, out_stride, relu);
        }
    }
}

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

#[cfg(test)]
mod tests {
    use super::*;

    fn quantise(values: &[f32]) -> (Vec<i32>, f32) {
        let mut row = values.to_vec();
        let mut unit = [0.0f32];
        quantise_rows(&mut row, values.len(), values.len(), &mut unit);
        (row.iter().map(|&q| quantised(q)).collect(), unit[0])
    }

    /// The bounds that make an `i8` layer's `i32` sums exact: every `q` within 16 bits, and
    /// `128 · Σ q` within `i32`, for a peaked row and for the largest case's uniform belief.
    #[test]
    fn quantised_rows_keep_the_sums_exact() {
        let peaked: Vec<f32> = (0..361)
            .map(|i| if i == 7 { 0.5 } else { 0.5 / 360.0 })
            .collect();
        let uniform = vec![1.0 / 3321.0; 3321];
        for row in [peaked, uniform] {
            let (q, unit) = quantise(&row);
            assert!(q.iter().all(|&q| (0..=32767).contains(&q)));
            let sum: i64 = q.iter().map(|&q| i64::from(q)).sum();
            assert!(128 * sum <= i64::from(i32::MAX), "Σq = {sum}");
            // Each value is its integer times the unit, to half a unit.
            for (&x, &q) in row.iter().zip(&q) {
                assert!((x - q as f32 * unit).abs() <= 0.5 * unit * (1.0 + 1e-6));
            }
        }
        let (q, _) = quantise(&[0.25, 0.5, 0.25]);
        assert_eq!(q, [16384, 32767, 16384]);
    }

    /// A one-layer `f32` network on `case` (20 outputs: a full block and a partial one) with
    /// weights of every sign and scale.
    fn network_file(case: &crate::case::Case, symmetry: Symmetry) -> Vec<u8> {
        use crate::file::{
            CaseSpec, FileLayout, Header, NetworkSpec, PolicySpec, Section, write_file,
        };
        let mut widths = heapless::Vec::new();
        widths.push(case.grid().offsets() as u32).unwrap();
        widths.push(20).unwrap();
        widths.push(1).unwrap();
        let header = Header {
            case: CaseSpec::of(case),
            policy: PolicySpec::ValueNetwork(NetworkSpec {
                widths,
                weights: WeightType::F32,
                symmetry,
            }),
        };
        let len = FileLayout::for_header(&header).unwrap().total_len();
        let mut bytes = vec![0u8; len];
        write_file(&header, &mut bytes, |section, out| {
            let salt = match section {
                Section::Kernel(l) | Section::Bias(l) => 7 + l as u32,
                _ => 1,
            };
            for (j, v) in out.chunks_exact_mut(4).enumerate() {
                let j = j as u32 ^ salt;
                let magnitude = 10f32.powi((j % 7) as i32 - 3);
                let value = if j.is_multiple_of(3) {
                    -magnitude
                } else {
                    magnitude
                } * (1.0 + (j % 11) as f32);
                v.copy_from_slice(&value.to_le_bytes());
            }
        })
        .unwrap();
        bytes
    }

    /// The successors of one move walk the kernel together: their sums are the same bits as
    /// each slot's alone, whatever their zeros (a cell zero in one slot only, a row of zeros)
    /// and for every copy of the group.
    #[test]
    fn slots_sharing_a_walk_sum_as_alone() {
        use crate::case::NamedCase;
        // 21x11: ny = 11 is not a multiple of 4, so the last rows go to the first accumulator.
        let case = NamedCase::Windy21x11.case();
        let grid = case.grid();
        let cells = grid.cells();
        for symmetry in [Symmetry::YFlip, Symmetry::None] {
            let bytes = network_file(&case, symmetry);
            let file = PolicyFile::load(&bytes, &case).unwrap();
            let layer = file.network().unwrap().layers()[0];
            let copies = symmetry.copies();
            let mut inputs = vec![0.0f32; 3 * cells];
            for (i, x) in inputs.iter_mut().enumerate() {
                let (slot, cell) = (i / cells, i % cells);
                *x = match (slot, cell % 5) {
                    (_, 0) => 0.0,
                    (0, 1) => 0.0,
                    (2, _) => 0.0,
                    _ => 1e-3 * (1.0 + (i % 13) as f32) * 10f32.powi(-((i % 9) as i32)),
                };
            }
            let agent = Cell::new(3, 9);
            let slots = [agent, agent, agent];
            let mut together = vec![0.0f32; 3 * copies * 20];
            first_layer::<F32Codec>(
                &layer,
                &inputs,
                &slots,
                symmetry,
                grid,
                &mut together,
                20,
                true,
            );
            for slot in 0..3 {
                let mut alone = vec![0.0f32; copies * 20];
                first_layer::<F32Codec>(
                    &layer,
                    &inputs[slot * cells..(slot + 1) * cells],
                    &slots[..1],
                    symmetry,
                    grid,
                    &mut alone,
                    20,
                    true,
                );
                let shared = &together[slot * copies * 20..(slot + 1) * copies * 20];
                assert!(
                    shared
                        .iter()
                        .zip(&alone)
                        .all(|(a, b)| a.to_bits() == b.to_bits()),
                    "{symmetry:?} slot {slot}"
                );
                assert!(
                    alone.iter().any(|&v| v > 0.0),
                    "a layer of zeros tests nothing"
                );
            }
        }
    }

    #[test]
    fn a_row_of_zeros_or_nan_quantises_to_zeros() {
        for row in [[0.0f32; 4], [f32::NAN; 4], [0.0, f32::NAN, 0.0, 0.0]] {
            let (q, unit) = quantise(&row);
            assert_eq!(q, [0; 4]);
            assert_eq!(unit, 0.0);
        }
    }
}
