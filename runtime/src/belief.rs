//! The belief `b(s)` over source cells, in caller storage, and its in-place Bayes update.
//!
//! With the agent at cell `c`, `b(c)` is the probability `p_end` that moving there finds the
//! source. If not found, observing `h` hits gives (paper, Eq. 2)
//! `b'(s) = Pr(h | s) b(s) / Σ_s' Pr(h | s') b(s')` with `b'(c) = 0`. The update is computed
//! into the normaliser first and written only if it is a usable number: an impossible
//! observation, an underflow or a non-finite value returns an error and leaves the belief as
//! it was, so a belief never holds NaN, negative or unnormalised values.
//!
//! [`Belief::successors`] gives, for a candidate move, everything the heuristics need about the successor beliefs `b'_h` without
//! building them: `(1 - p_end) Pr(h)`, the entropy of each `b'_h` and its mean Manhattan
//! distance to the agent. Entropies use
//! `H(b'_h) = (ln Z_h Σ b L - Σ b L (ln b + ln L)) / (Z_h ln 2)` with `ln L` tabulated and
//! `ln b` computed once per decision, so no logarithm is taken per cell per branch.
//! [`Belief::successors_of_moves`] does it for all four moves of a decision in two passes over
//! the belief per hit value (the normalisers `Z_h`, then the entropy sums, which leave out the
//! cells at or below `1e-10 Z_h`: the chunks of a row that hold only such cells are skipped),
//! so that a row and the likelihood rows it meets are read from memory once for all moves.
//!
//! ```
//! use plume_runtime::{belief::Belief, case::Preset, grid::Cell, model::Likelihood};
//! let case = Preset::IsotropicSmall.case();
//! let mut table = vec![0.0f64; Likelihood::<f64>::table_len(&case)];
//! let lik = Likelihood::build(&case, &mut table).unwrap();
//! let mut storage = [0.0f64; 361];
//! let mut belief = Belief::uniform(case.grid(), case.start(), &mut storage).unwrap();
//! belief.observe(&lik, case.start(), 1).unwrap(); // the initial hit h0 = 1
//! assert!((belief.p_end(Cell::new(10, 9)) - 0.0636231026563399).abs() < 1e-12);
//! assert!((belief.entropy_bits() - 5.598729700541722).abs() < 1e-12);
//! ```

use crate::grid::{Cell, Grid};
use crate::model::{Likelihood, MAX_HIT_VALUES};
use crate::real::Real;
use core::fmt;

/// Probabilities at or below this are left out of entropies (as the reference does), and a
/// hit branch whose probability is at or below it contributes nothing.
pub const PROBABILITY_FLOOR: f64 = 1e-10;

/// A cell at or below this never enters the entropy sums of a move that is not certain: such a
/// move has `1 - p_end > 1e-10`, a branch counts only if `Z_h > 1e-10 (1 - p_end)`, and a cell
/// enters its sums only if `b l > 1e-10 Z_h`, so only if `b > 1e-30` (see
/// [`Belief::log_into_live`]).
pub const LIVE_FLOOR: f64 = PROBABILITY_FLOOR * PROBABILITY_FLOOR * PROBABILITY_FLOOR;

/// Whether a hit branch of joint probability `z = (1 - p_end) Pr(h)` counts in an entropy (the
/// reference's rule): `Pr(h) > 1e-10`, and `z` a normal number. One rule for both forms of
/// infotaxis' score.
#[inline]
fn branch_counts<T: Real>(z: T, not_found: T) -> bool {
    z > T::from_f64(PROBABILITY_FLOOR) * not_found && z >= T::MIN_POSITIVE
}

/// Why a belief operation was refused. The belief is unchanged whenever one is returned.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum BeliefError {
    /// The storage is shorter than the grid.
    StorageTooSmall {
        /// Elements needed.
        needed: usize,
        /// Elements given.
        given: usize,
    },
    /// A cell is off the grid.
    CellOffGrid,
    /// The hit count is not one of the model's hit values.
    HitOutOfRange,
    /// The likelihood table was built for another grid.
    GridMismatch,
    /// The observation has probability 0 under this belief.
    ImpossibleObservation,
    /// The normaliser underflowed: the observation is too unlikely to update on.
    Underflow,
    /// A value is NaN or infinite, or a probability is negative.
    NonFinite,
    /// The probabilities sum to 0 (nothing to normalise).
    Empty,
    /// The likelihood table has no `ln Pr` plane (build it with `build_with_log`).
    MissingLogTable,
}

impl fmt::Display for BeliefError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            BeliefError::StorageTooSmall { needed, given } => {
                write!(f, "belief storage of {given} elements, {needed} needed")
            }
            BeliefError::CellOffGrid => f.write_str("cell is off the grid"),
            BeliefError::HitOutOfRange => f.write_str("hit count is out of the model's range"),
            BeliefError::GridMismatch => f.write_str("likelihood table is for another grid"),
            BeliefError::ImpossibleObservation => {
                f.write_str("observation has zero probability under the belief")
            }
            BeliefError::Underflow => f.write_str("belief normaliser underflowed"),
            BeliefError::NonFinite => f.write_str("non-finite or negative probability"),
            BeliefError::Empty => f.write_str("probabilities sum to zero"),
            BeliefError::MissingLogTable => f.write_str("likelihood table has no log plane"),
        }
    }
}

impl core::error::Error for BeliefError {}

/// A probability distribution over source cells, with the agent's cell, in borrowed storage.
#[derive(Debug)]
pub struct Belief<'a, T: Real> {
    grid: Grid,
    agent: Cell,
    p: &'a mut [T],
}

/// What the heuristics need about the successors of one move (see [`Belief::successors`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Successors<T: Real> {
    /// The cell moved to.
    pub cell: Cell,
    /// `b(cell)`: the probability that this move finds the source.
    pub p_end: T,
    /// Number of hit values (entries used in the arrays below).
    pub hit_values: usize,
    /// `(1 - p_end) Pr(h)`: probability of not finding the source and observing `h`.
    pub joint: [T; MAX_HIT_VALUES],
    /// Entropy in bits of the successor belief `b'_h` (0 for a branch of negligible probability).
    pub entropy_bits: [T; MAX_HIT_VALUES],
    /// `Σ_s b'_h(s) |s - cell|_1` (only when asked for; 0 otherwise).
    pub mean_distance: [T; MAX_HIT_VALUES],
}

/// Independent accumulators per reduction: floating-point sums cannot be reordered by the
/// compiler, so without them every loop below would be bound by the latency of one add.
const LANES: usize = 8;

/// The lanes summed as a balanced tree (a fixed order, so results are reproducible).
#[inline]
fn lane_sum<T: Real>(mut lanes: [T; LANES]) -> T {
    let mut width = LANES;
    while width > 1 {
        width /= 2;
        for i in 0..width {
            let upper = lanes[i + width];
            lanes[i] += upper;
        }
    }
    lanes[0]
}

/// One sum over the grid in [`LANES`] independent accumulators plus a scalar one for the cells
/// past the last full chunk of each row. The lanes live across rows, so that short rows (19
/// cells) pay one reduction per grid, not per row; the order of additions is fixed, so a sum
/// is the same whichever other sums share its pass.
#[derive(Clone, Copy)]
struct LaneSum<T: Real> {
    lanes: [T; LANES],
    tail: T,
}

impl<T: Real> LaneSum<T> {
    const ZERO: Self = LaneSum {
        lanes: [T::ZERO; LANES],
        tail: T::ZERO,
    };

    #[inline]
    fn total(self) -> T {
        lane_sum(self.lanes) + self.tail
    }
}

/// The likelihood row of source row `sx`, which starts `stride * sx` after `origin` in `table`
/// (`None` only for a table that does not fit the grid, which a [`Likelihood`] never is).
#[inline(always)]
fn table_row<T>(table: &[T], origin: usize, stride: usize, sx: usize, ny: usize) -> Option<&[T]> {
    let start = origin + stride * sx;
    table.get(start..start + ny)
}

/// `acc += Σ b l` over one row.
#[inline(always)]
fn dot_row<T: Real>(acc: &mut LaneSum<T>, b: &[T], l: &[T]) {
    let body = b.len() - b.len() % LANES;
    let mut lanes = acc.lanes;
    for (x, y) in b[..body]
        .chunks_exact(LANES)
        .zip(l[..body].chunks_exact(LANES))
    {
        for j in 0..LANES {
            lanes[j] += x[j] * y[j];
        }
    }
    acc.lanes = lanes;
    for (&x, &y) in b[body..].iter().zip(&l[body..]) {
        acc.tail += x * y;
    }
}

/// The first `body` cells of a belief row, its logarithms and two likelihood rows, a chunk of
/// [`LANES`] cells of each at a time (the cells after `body` are the caller's).
#[inline(always)]
#[allow(clippy::type_complexity)]
fn full_chunks<'r, T>(
    (b, lb): (&'r [T], &'r [T]),
    (l, ll): (&'r [T], &'r [T]),
    body: usize,
) -> impl Iterator<Item = ((&'r [T], &'r [T]), (&'r [T], &'r [T]))> {
    b[..body]
        .chunks_exact(LANES)
        .zip(lb[..body].chunks_exact(LANES))
        .zip(
            l[..body]
                .chunks_exact(LANES)
                .zip(ll[..body].chunks_exact(LANES)),
        )
}

/// `(z, l_log_l, l_log_b) += (Σ b l, Σ b l ln l, Σ b l ln b)` over one row: the sums of
/// [`Belief::entropy_change_bits`].
#[inline(always)]
fn entropy_change_row<T: Real>(
    sums: &mut [LaneSum<T>; 3],
    (b, lb): (&[T], &[T]),
    (l, ll): (&[T], &[T]),
) {
    let body = b.len() - b.len() % LANES;
    let [z, l_log_l, l_log_b] = sums;
    let (mut z_lanes, mut l_log_l_lanes, mut l_log_b_lanes) =
        (z.lanes, l_log_l.lanes, l_log_b.lanes);
    for ((b, lb), (l, ll)) in full_chunks((b, lb), (l, ll), body) {
        for j in 0..LANES {
            let bl = b[j] * l[j];
            z_lanes[j] += bl;
            l_log_l_lanes[j] += bl * ll[j];
            l_log_b_lanes[j] += bl * lb[j];
        }
    }
    (z.lanes, l_log_l.lanes, l_log_b.lanes) = (z_lanes, l_log_l_lanes, l_log_b_lanes);
    for i in body..b.len().min(lb.len()).min(l.len()).min(ll.len()) {
        let bl = b[i] * l[i];
        z.tail += bl;
        l_log_l.tail += bl * ll[i];
        l_log_b.tail += bl * lb[i];
    }
}

/// `Z_{m,h} = Σ_s b L_h` and `G_m = Σ_h Σ_s b L_h ln L_h` of every move `m` and every one
/// of `N` hit values, over the whole grid: the sums of [`Belief::entropy_changes_of_moves`]
/// (`origins[m][h]` locates move `m`'s rows of hit value `h`).
///
/// Chunk-major: each chunk of a belief row is loaded once and added into all `MOVES * N`
/// normalisers and `MOVES` shares of `G` at once, so that these independent sums overlap
/// instead of each waiting, row after short row, on its own chain of additions. `N` is a
/// constant and the accumulators plain arrays, so that they can live in registers.
#[inline(always)]
#[allow(clippy::type_complexity)]
fn branch_sums<T: Real, const N: usize>(
    p: &[T],
    ny: usize,
    (table, log_table): (&[T], &[T]),
    stride: usize,
    origins: &[[usize; MAX_HIT_VALUES]; MOVES],
) -> ([[LaneSum<T>; N]; MOVES], [LaneSum<T>; MOVES]) {
    let mut z_lanes = [[[T::ZERO; LANES]; N]; MOVES];
    let mut g_lanes = [[T::ZERO; LANES]; MOVES];
    let mut z_tail = [[T::ZERO; N]; MOVES];
    let mut g_tail = [T::ZERO; MOVES];
    let body = ny - ny % LANES;
    let empty: (&[T], &[T]) = (&[], &[]);
    for (sx, b_row) in p.chunks_exact(ny).enumerate() {
        let mut rows = [[empty; N]; MOVES];
        let mut complete = true;
        for (rows, origins) in rows.iter_mut().zip(origins) {
            for (row, &origin) in rows.iter_mut().zip(origins) {
                match (
                    table_row(table, origin, stride, sx, ny),
                    table_row(log_table, origin, stride, sx, ny),
                ) {
                    (Some(l), Some(ll)) => *row = (l, ll),
                    _ => complete = false,
                }
            }
        }
        // A checked model holds every row of every move; the guard keeps the indexing
        // below in bounds whatever.
        if !complete {
            continue;
        }
        for start in (0..body).step_by(LANES) {
            let b = &b_row[start..start + LANES];
            for m in 0..MOVES {
                for h in 0..N {
                    let (l, ll) = rows[m][h];
                    let (l, ll) = (&l[start..start + LANES], &ll[start..start + LANES]);
                    for j in 0..LANES {
                        let bl = b[j] * l[j];
                        z_lanes[m][h][j] += bl;
                        g_lanes[m][j] += bl * ll[j];
                    }
                }
            }
        }
        for i in body..ny {
            for m in 0..MOVES {
                for h in 0..N {
                    let (l, ll) = rows[m][h];
                    let bl = b_row[i] * l[i];
                    z_tail[m][h] += bl;
                    g_tail[m] += bl * ll[i];
                }
            }
        }
    }
    let z = core::array::from_fn(|m| {
        core::array::from_fn(|h| LaneSum {
            lanes: z_lanes[m][h],
            tail: z_tail[m][h],
        })
    });
    let g = core::array::from_fn(|m| LaneSum {
        lanes: g_lanes[m],
        tail: g_tail[m],
    });
    (z, g)
}

/// [`branch_sums`]' normalisers padded to [`MAX_HIT_VALUES`] (zero past `N`).
#[inline(always)]
#[allow(clippy::type_complexity)]
fn widen<T: Real, const N: usize>(
    (z, g): ([[LaneSum<T>; N]; MOVES], [LaneSum<T>; MOVES]),
) -> ([[LaneSum<T>; MAX_HIT_VALUES]; MOVES], [LaneSum<T>; MOVES]) {
    let z = z.map(|z| core::array::from_fn(|h| z.get(h).copied().unwrap_or(LaneSum::ZERO)));
    (z, g)
}

/// The rows of source row `sx` of `N` hit values (`origins[h]` locates hit value `h`'s, as
/// in [`table_row`]); `None` if one is not in `table`.
#[inline(always)]
fn rows_of_hits<'t, T, const N: usize>(
    table: &'t [T],
    origins: &[usize; N],
    stride: usize,
    sx: usize,
    ny: usize,
) -> Option<[&'t [T]; N]> {
    let mut rows: [&[T]; N] = [&[]; N];
    for (row, &origin) in rows.iter_mut().zip(origins) {
        *row = table_row(table, origin, stride, sx, ny)?;
    }
    Some(rows)
}

/// [`dot_row`] of one belief row against `N` likelihood rows at once, each into its own sum
/// (in the order a pass of its own would add it).
#[inline(always)]
fn dot_row_of_hits<T: Real, const N: usize>(acc: &mut [LaneSum<T>; N], b: &[T], l: &[&[T]; N]) {
    let body = b.len() - b.len() % LANES;
    if l.iter().any(|l| l.len() < b.len()) {
        return;
    }
    let mut lanes = acc.map(|a| a.lanes);
    for start in (0..body).step_by(LANES) {
        let x = &b[start..start + LANES];
        for (lanes, l) in lanes.iter_mut().zip(l) {
            let y = &l[start..start + LANES];
            for j in 0..LANES {
                lanes[j] += x[j] * y[j];
            }
        }
    }
    for (acc, lanes) in acc.iter_mut().zip(lanes) {
        acc.lanes = lanes;
    }
    for i in body..b.len() {
        for (acc, l) in acc.iter_mut().zip(l) {
            acc.tail += b[i] * l[i];
        }
    }
}

/// `(k, kl) += (Σ b l, Σ b l (ln b + ln l))` over the cells of one belief row with `b l >
/// threshold`, against `N` likelihood rows at once (hit value `h`'s cells kept above
/// `thresholds[h]`), each into its own sums.
#[inline(always)]
#[allow(clippy::type_complexity)]
fn kept_row_of_hits<T: Real, const N: usize>(
    (k, kl): (&mut [LaneSum<T>; N], &mut [LaneSum<T>; N]),
    (b, lb): (&[T], &[T]),
    (l, ll): ([&[T]; N], [&[T]; N]),
    thresholds: &[T; N],
) {
    let len = b.len();
    if lb.len() < len || l.iter().chain(&ll).any(|row| row.len() < len) {
        return;
    }
    let body = len - len % LANES;
    let mut k_lanes = k.map(|a| a.lanes);
    let mut kl_lanes = kl.map(|a| a.lanes);
    for start in (0..body).step_by(LANES) {
        let (b, lb) = (&b[start..start + LANES], &lb[start..start + LANES]);
        for h in 0..N {
            let (l, ll) = (&l[h][start..start + LANES], &ll[h][start..start + LANES]);
            for j in 0..LANES {
                let bl = b[j] * l[j];
                let keep = bl > thresholds[h];
                k_lanes[h][j] += bl.keep_if(keep);
                kl_lanes[h][j] += (bl * (lb[j] + ll[j])).keep_if(keep);
            }
        }
    }
    for h in 0..N {
        k[h].lanes = k_lanes[h];
        kl[h].lanes = kl_lanes[h];
    }
    for i in body..len {
        for h in 0..N {
            let bl = b[i] * l[h][i];
            let keep = bl > thresholds[h];
            k[h].tail += bl.keep_if(keep);
            kl[h].tail += (bl * (lb[i] + ll[h][i])).keep_if(keep);
        }
    }
}

/// Per move and hit value (0 past the case's hit values): the sums
/// [`Belief::successors_of_moves`] makes its statistics of.
struct SuccessorSums<T> {
    joint: [[T; MAX_HIT_VALUES]; MOVES],
    kept: [[T; MAX_HIT_VALUES]; MOVES],
    kept_log: [[T; MAX_HIT_VALUES]; MOVES],
    weighted_distance: [[T; MAX_HIT_VALUES]; MOVES],
}

/// `$body` with `$N` a constant equal to `$n` (a case's hit values, `2..=MAX_HIT_VALUES`), so
/// that kernels over all hit values at once keep their sums in registers.
macro_rules! with_hit_values {
    ($n:expr, $N:ident => $body:expr) => {
        match $n {
            2 => {
                const $N: usize = 2;
                $body
            }
            3 => {
                const $N: usize = 3;
                $body
            }
            4 => {
                const $N: usize = 4;
                $body
            }
            5 => {
                const $N: usize = 5;
                $body
            }
            6 => {
                const $N: usize = 6;
                $body
            }
            7 => {
                const $N: usize = 7;
                $body
            }
            _ => {
                const $N: usize = MAX_HIT_VALUES;
                $body
            }
        }
    };
}

/// `acc += Σ_s b(s) l(s) |s - cell|_1` over source row `sx`.
#[inline(always)]
fn distance_row<T: Real>(acc: &mut LaneSum<T>, b: &[T], l: &[T], sx: usize, cell: Cell) {
    let body = b.len() - b.len() % LANES;
    let dx = (sx as u32).abs_diff(u32::from(cell.x));
    let distance = |sy: usize| T::from_u32(dx + (sy as u32).abs_diff(u32::from(cell.y)));
    let mut lanes = acc.lanes;
    for (c, (x, y)) in b[..body]
        .chunks_exact(LANES)
        .zip(l[..body].chunks_exact(LANES))
        .enumerate()
    {
        for j in 0..LANES {
            lanes[j] += x[j] * y[j] * distance(c * LANES + j);
        }
    }
    acc.lanes = lanes;
    for sy in body..b.len().min(l.len()) {
        acc.tail += b[sy] * l[sy] * distance(sy);
    }
}

/// The cells of `row` from the first chunk of [`LANES`] that holds a value above `above` to the
/// last one (or to the end of the row, if that chunk is the last full one or the partial one
/// after it); `None` if no value is above it. Its start is a multiple of [`LANES`], so a row
/// kernel run on the span puts every cell in the lane a run on the whole row would.
#[inline]
fn live_span<T: Real>(row: &[T], above: T) -> Option<core::ops::Range<usize>> {
    // A whole chunk at a time (one vector compare), not a search cell by cell.
    let live = |chunk: &[T]| chunk.iter().fold(false, |any, &v| any | (v > above));
    let body = row.len() - row.len() % LANES;
    let (chunks, tail) = row.split_at(body);
    let tail_live = live(tail);
    let start = match chunks.chunks_exact(LANES).position(live) {
        Some(chunk) => chunk * LANES,
        None if tail_live => body,
        None => return None,
    };
    let end = match chunks.chunks_exact(LANES).rposition(live) {
        Some(chunk) if !tail_live && (chunk + 1) * LANES < body => (chunk + 1) * LANES,
        _ => row.len(),
    };
    Some(start..end)
}

/// `Σ_s b(s) l(s)` over the whole grid, rows located as in [`table_row`].
#[inline]
fn dot_rows<T: Real>(b: &[T], ny: usize, table: &[T], origin: usize, stride: usize) -> T {
    let mut acc = LaneSum::ZERO;
    for (sx, b_row) in b.chunks_exact(ny).enumerate() {
        let Some(l_row) = table_row(table, origin, stride, sx, ny) else {
            break;
        };
        dot_row(&mut acc, b_row, l_row);
    }
    acc.total()
}

/// The moves whose successors one pass computes together: each source row is read once for
/// all of them, while it and the likelihood rows it meets stay in the nearest cache (the four
/// moves' rows are neighbours in the table). Per move, every sum is added up in the order a
/// pass of its own would use, so the results do not depend on which moves share the pass.
pub const MOVES: usize = 4;

impl<'a, T: Real> Belief<'a, T> {
    fn checked_storage(
        grid: Grid,
        agent: Cell,
        storage: &'a mut [T],
    ) -> Result<&'a mut [T], BeliefError> {
        if !grid.contains(agent) {
            return Err(BeliefError::CellOffGrid);
        }
        let needed = grid.cells();
        if storage.len() < needed {
            return Err(BeliefError::StorageTooSmall {
                needed,
                given: storage.len(),
            });
        }
        Ok(&mut storage[..needed])
    }

    /// The uniform prior `1 / (cells - 1)` on every cell but the agent's.
    pub fn uniform(grid: Grid, agent: Cell, storage: &'a mut [T]) -> Result<Self, BeliefError> {
        let p = Self::checked_storage(grid, agent, storage)?;
        let value = T::ONE / T::from_f64((grid.cells() - 1) as f64);
        p.fill(value);
        p[grid.index(agent)] = T::ZERO;
        Ok(Belief { grid, agent, p })
    }

    /// A belief from probabilities already in `storage` (e.g. restored after a restart): checks
    /// that they are finite and non-negative, zeroes the agent's cell and renormalises.
    pub fn from_storage_checked(
        grid: Grid,
        agent: Cell,
        storage: &'a mut [T],
    ) -> Result<Self, BeliefError> {
        let p = Self::checked_storage(grid, agent, storage)?;
        if p.iter().any(|&v| !v.is_finite() || v < T::ZERO) {
            return Err(BeliefError::NonFinite);
        }
        let mut belief = Belief { grid, agent, p };
        belief.move_to(agent)?;
        Ok(belief)
    }

    /// The agent stands at `cell` and the source is not there: `b(cell) = 0`, the rest
    /// renormalised, and `cell` becomes the agent's. (At the agent's own cell this only
    /// renormalises.) Refused with [`BeliefError::Empty`] if the belief is certain of `cell`,
    /// and with [`BeliefError::CellOffGrid`] off the grid; the belief is then unchanged.
    pub fn move_to(&mut self, cell: Cell) -> Result<(), BeliefError> {
        if !self.grid.contains(cell) {
            return Err(BeliefError::CellOffGrid);
        }
        let index = self.grid.index(cell);
        let total: T = self
            .p
            .iter()
            .enumerate()
            .filter(|&(i, _)| i != index)
            .fold(T::ZERO, |acc, (_, &v)| acc + v);
        if !total.is_finite() {
            return Err(BeliefError::NonFinite);
        }
        if total < T::MIN_POSITIVE {
            return Err(BeliefError::Empty);
        }
        self.p[index] = T::ZERO;
        for v in self.p.iter_mut() {
            *v /= total;
        }
        self.agent = cell;
        Ok(())
    }

    /// This belief copied into `storage` (at least the grid's cells): the same probabilities
    /// and agent in one pass, with nothing to re-check (they are already a belief's).
    pub fn copy_into<'s>(&self, storage: &'s mut [T]) -> Result<Belief<'s, T>, BeliefError> {
        let p = Belief::checked_storage(self.grid, self.agent, storage)?;
        p.copy_from_slice(self.p);
        Ok(Belief {
            grid: self.grid,
            agent: self.agent,
            p,
        })
    }

    /// Copies `other` (same grid) into this belief's storage.
    pub fn copy_from(&mut self, other: &Belief<'_, T>) -> Result<(), BeliefError> {
        if other.grid != self.grid {
            return Err(BeliefError::GridMismatch);
        }
        self.p.copy_from_slice(other.p);
        self.agent = other.agent;
        Ok(())
    }

    /// The grid.
    pub const fn grid(&self) -> Grid {
        self.grid
    }

    /// The agent's cell (where it last moved to).
    pub const fn agent(&self) -> Cell {
        self.agent
    }

    /// The probabilities, x-major (`index = x * ny + y`).
    pub fn probabilities(&self) -> &[T] {
        self.p
    }

    /// `b(cell)`: the probability that the source is in `cell` (0 off the grid).
    #[inline]
    pub fn p_end(&self, cell: Cell) -> T {
        if self.grid.contains(cell) {
            self.p[self.grid.index(cell)]
        } else {
            T::ZERO
        }
    }

    /// The first cell (x-major order) of highest probability.
    pub fn most_likely_cell(&self) -> Cell {
        let mut best = 0;
        for (i, &v) in self.p.iter().enumerate() {
            if v > self.p[best] {
                best = i;
            }
        }
        self.grid.cell(best)
    }

    /// Entropy in bits, `-Σ b log2 b` over cells with `b > 1e-10`.
    pub fn entropy_bits(&self) -> T {
        let floor = T::from_f64(PROBABILITY_FLOOR);
        let mut sum = T::ZERO;
        for &v in self.p.iter() {
            if v > floor {
                sum += v * v.ln();
            }
        }
        -sum / T::from_f64(core::f64::consts::LN_2)
    }

    fn check_model(&self, lik: &Likelihood<'_, T>, cell: Cell) -> Result<(), BeliefError> {
        if lik.grid() != self.grid {
            return Err(BeliefError::GridMismatch);
        }
        if !self.grid.contains(cell) {
            return Err(BeliefError::CellOffGrid);
        }
        Ok(())
    }

    /// `Σ_{s ≠ cell} b(s) Pr(h | s)` for every hit value, agent at `cell`: one pass over the
    /// belief for all of them, each summed in [`dot_rows`]' order (the same bits as a pass of
    /// its own, as [`Self::observe`] takes its normaliser), its own chain of additions beside
    /// the others'.
    fn joint(&self, lik: &Likelihood<'_, T>, cell: Cell) -> [T; MAX_HIT_VALUES] {
        let ny = usize::from(self.grid.ny());
        let n = lik.hit_values();
        let (table, _) = lik.tables();
        let stride = lik.row_stride();
        let origins: [usize; MAX_HIT_VALUES] =
            core::array::from_fn(|h| if h < n { lik.row_origin(h, cell) } else { 0 });
        let mut acc = [LaneSum::ZERO; MAX_HIT_VALUES];
        for (sx, b_row) in self.p.chunks_exact(ny).enumerate() {
            for (acc, &origin) in acc.iter_mut().zip(&origins).take(n) {
                if let Some(l_row) = table_row(table, origin, stride, sx, ny) {
                    dot_row(acc, b_row, l_row);
                }
            }
        }
        core::array::from_fn(|h| if h < n { acc[h].total() } else { T::ZERO })
    }

    /// `Σ_{s ≠ cell} b(s) Pr(h | s)` for every hit value, agent at `cell`: the probability of
    /// not finding the source at `cell` and observing `h` (entries past `hit_values` are 0).
    /// Together with `b(cell)` these sum to 1.
    pub fn joint_probabilities(
        &self,
        lik: &Likelihood<'_, T>,
        cell: Cell,
    ) -> Result<[T; MAX_HIT_VALUES], BeliefError> {
        self.check_model(lik, cell)?;
        Ok(self.joint(lik, cell))
    }

    /// `Pr(h)` for an agent at `cell` that did not find the source there: the belief with
    /// `cell` excluded, marginalised over the hit model. Entries past `hit_values` are 0.
    pub fn hit_probabilities(
        &self,
        lik: &Likelihood<'_, T>,
        cell: Cell,
    ) -> Result<[T; MAX_HIT_VALUES], BeliefError> {
        self.check_model(lik, cell)?;
        hit_probabilities_of(self.joint(lik, cell))
    }

    /// What a move to `cell` predicts, held with the belief until it is observed: every hit
    /// value's joint probability from one pass, for a simulation to draw the hit from, and
    /// then [`Prediction::observe`], which takes its normaliser from them instead of a pass
    /// of its own. The borrow keeps the belief as it was predicted on.
    pub fn predict<'p>(
        &'p mut self,
        lik: &Likelihood<'p, T>,
        cell: Cell,
    ) -> Result<Prediction<'p, 'a, T>, BeliefError> {
        self.check_model(lik, cell)?;
        let joint = self.joint(lik, cell);
        Ok(Prediction {
            belief: self,
            lik: *lik,
            cell,
            joint,
        })
    }

    /// Writes `b(s) Pr(hit | s; cell) · scale` for every source cell `s` into `out` (grid
    /// layout, `f32`): with `scale = 1 / P(hit)` from [`Self::joint_probabilities`], the
    /// successor belief `b'_hit` of a move to `cell`. The belief itself is unchanged.
    ///
    /// This is the input a value network sees for each successor; the runtime's policy and the
    /// trainer's targets both build it here, so that they see the same numbers.
    pub fn write_scaled_successor(
        &self,
        lik: &Likelihood<'_, T>,
        cell: Cell,
        hit: usize,
        scale: T,
        out: &mut [f32],
    ) -> Result<(), BeliefError> {
        self.check_model(lik, cell)?;
        if hit >= lik.hit_values() {
            return Err(BeliefError::HitOutOfRange);
        }
        if out.len() < self.p.len() {
            return Err(BeliefError::StorageTooSmall {
                needed: self.p.len(),
                given: out.len(),
            });
        }
        let ny = usize::from(self.grid.ny());
        // In the belief's own precision: an `f32` belief is scaled in `f32`, with no software
        // double precision per cell on a single-precision FPU.
        for (sx, (x_row, b_row)) in out
            .chunks_exact_mut(ny)
            .zip(self.p.chunks_exact(ny))
            .enumerate()
        {
            for ((x, &b), &l) in x_row
                .iter_mut()
                .zip(b_row)
                .zip(lik.row(hit, cell, sx as u16))
            {
                *x = (b * l * scale).to_f32();
            }
        }
        Ok(())
    }

    /// The agent moved to `cell`, did not find the source, and observed `hit` hits: Bayes'
    /// rule in place. Returns the normaliser `(1 - p_end) Pr(hit)`.
    ///
    /// On error the belief (and the agent's cell) is unchanged.
    pub fn observe(
        &mut self,
        lik: &Likelihood<'_, T>,
        cell: Cell,
        hit: usize,
    ) -> Result<T, BeliefError> {
        self.check_model(lik, cell)?;
        if hit >= lik.hit_values() {
            return Err(BeliefError::HitOutOfRange);
        }
        let ny = usize::from(self.grid.ny());
        let (table, _) = lik.tables();
        let z = dot_rows(
            self.p,
            ny,
            table,
            lik.row_origin(hit, cell),
            lik.row_stride(),
        );
        self.observe_normalised(lik, cell, hit, z)
    }

    /// Bayes' rule in place with the normaliser `z` of `hit` at `cell` already summed (by
    /// [`Self::observe`] or [`Self::joint`], in the same order); unchanged on error.
    #[inline(always)]
    fn observe_normalised(
        &mut self,
        lik: &Likelihood<'_, T>,
        cell: Cell,
        hit: usize,
        z: T,
    ) -> Result<T, BeliefError> {
        let ny = usize::from(self.grid.ny());
        if !z.is_finite() {
            return Err(BeliefError::NonFinite);
        }
        if z == T::ZERO {
            return Err(BeliefError::ImpossibleObservation);
        }
        if z < T::MIN_POSITIVE {
            return Err(BeliefError::Underflow);
        }
        for (sx, b_row) in self.p.chunks_exact_mut(ny).enumerate() {
            for (b, &l) in b_row.iter_mut().zip(lik.row(hit, cell, sx as u16)) {
                *b = *b * l / z;
            }
        }
        // Pr(h | r = 0) = 0 zeroes the agent's cell; make it exact whatever the table holds.
        self.p[self.grid.index(cell)] = T::ZERO;
        self.agent = cell;
        Ok(z)
    }

    /// The checks of an entropy computation's inputs: the model fits the belief and holds its
    /// log plane, and `log_b` covers the grid.
    #[inline]
    fn check_entropy_inputs(
        &self,
        lik: &Likelihood<'_, T>,
        cell: Cell,
        log_b: &[T],
    ) -> Result<(), BeliefError> {
        self.check_model(lik, cell)?;
        if !lik.has_log() {
            return Err(BeliefError::MissingLogTable);
        }
        if log_b.len() < self.p.len() {
            return Err(BeliefError::StorageTooSmall {
                needed: self.p.len(),
                given: log_b.len(),
            });
        }
        Ok(())
    }

    /// Infotaxis' score of a move to `cell`, the expected entropy of the next belief minus the
    /// current one, `Σ_h Z_h H(b'_h) - H(b)` in bits, summed without taking the difference of
    /// two entropies; `log_b` is [`Self::log_into`]'s.
    ///
    /// That difference is a few bits minus a few bits; a move that teaches almost nothing (far
    /// from where the source may be, hits almost impossible) changes the entropy by as little
    /// as `1e-9` bits, below `f32`'s resolution at a few bits, so every such move would tie
    /// and the first would win. With `L_h = Pr(h | s; cell)`, `Σ_h L_h = 1` off `cell` and
    /// `L_h = 0` on it, the difference is, in nats,
    ///
    /// `b(c) ln b(c) + Σ_{h counts} (Z_h ln Z_h - Σ_s b L_h ln L_h) + Σ_{h does not} Σ_s b L_h ln b`
    ///
    /// small terms, each accurate to its own size. A branch counts, as in [`Self::successors`],
    /// if `Z_h > 1e-10 (1 - b(c))`; the largest takes `ln Z_h = ln(1 - (b(c) + Σ_{k≠h} Z_k))`,
    /// so that a logarithm near 0 keeps its digits. The reference's other floor, which leaves
    /// cells below `1e-10` out of every entropy, is not applied: each such cell moves a score
    /// by less than `3e-9` bits, and without it the sums take one pass per branch.
    pub fn entropy_change_bits(
        &self,
        lik: &Likelihood<'_, T>,
        cell: Cell,
        log_b: &[T],
    ) -> Result<T, BeliefError> {
        let [bits, ..] =
            self.entropy_change_bits_of_moves(lik, [Some(cell), None, None, None], log_b)?;
        bits.ok_or(BeliefError::CellOffGrid)
    }

    /// [`Self::entropy_change_bits`] of each of up to [`MOVES`] moves (`None` where `cells` has
    /// none), in one pass per hit value; each score is the one a call for its cell alone gives.
    pub fn entropy_change_bits_of_moves(
        &self,
        lik: &Likelihood<'_, T>,
        cells: [Option<Cell>; MOVES],
        log_b: &[T],
    ) -> Result<[Option<T>; MOVES], BeliefError> {
        for cell in cells.iter().flatten() {
            self.check_entropy_inputs(lik, *cell, log_b)?;
        }
        let ny = usize::from(self.grid.ny());
        let n = lik.hit_values();
        let (table, log_table) = lik.tables();
        let stride = lik.row_stride();
        let mut sums = [[(T::ZERO, T::ZERO, T::ZERO); MAX_HIT_VALUES]; MOVES];
        for h in 0..n {
            let origins = cells.map(|c| c.map(|c| lik.row_origin(h, c)));
            let mut acc = [[LaneSum::ZERO; 3]; MOVES];
            for (sx, rows) in self
                .p
                .chunks_exact(ny)
                .zip(log_b.chunks_exact(ny))
                .enumerate()
            {
                for (acc, origin) in acc.iter_mut().zip(origins) {
                    let Some(origin) = origin else { continue };
                    let (Some(l_row), Some(ll_row)) = (
                        table_row(table, origin, stride, sx, ny),
                        table_row(log_table, origin, stride, sx, ny),
                    ) else {
                        continue;
                    };
                    entropy_change_row(acc, rows, (l_row, ll_row));
                }
            }
            for (sums, acc) in sums.iter_mut().zip(acc) {
                sums[h] = (acc[0].total(), acc[1].total(), acc[2].total());
            }
        }
        let mut scores = [None; MOVES];
        for ((score, cell), sums) in scores.iter_mut().zip(cells).zip(&sums) {
            let Some(cell) = cell else { continue };
            *score = Some(self.entropy_change_from_sums(cell, &sums[..n], log_b)?);
        }
        Ok(scores)
    }

    /// [`Self::entropy_change_bits`] of each of up to [`MOVES`] moves, in one pass over the
    /// belief that takes no logarithm of it (the per-decision `ln b` of the other form).
    ///
    /// Where every branch of a move counts, the `ln b` terms of its score are the one term
    /// `b(c) ln b(c)`, and the rest needs per move only `Z_h` for each branch and
    /// `G = Σ_h Σ_s b L_h ln L_h`, summed together in that pass:
    /// `b(c) ln b(c) + Σ_h Z_h ln Z_h - G` nats, the largest branch's `ln Z_h` taken as in
    /// [`Self::entropy_change_bits`]. A move with a branch that does not count (`Pr(h) <=
    /// 1e-10`, where the score takes `Σ_s b L_h ln b` instead) is scored by
    /// [`Self::entropy_change_bits_of_moves`], with `ln b` written into `log_b_scratch` (at
    /// least the grid's cells) for it; scratch is left as it was otherwise.
    pub fn entropy_changes_of_moves(
        &self,
        lik: &Likelihood<'_, T>,
        cells: [Option<Cell>; MOVES],
        log_b_scratch: &mut [T],
    ) -> Result<[Option<T>; MOVES], BeliefError> {
        for cell in cells.iter().flatten() {
            self.check_entropy_inputs(lik, *cell, log_b_scratch)?;
        }
        let ny = usize::from(self.grid.ny());
        let n = lik.hit_values();
        let (table, log_table) = lik.tables();
        let stride = lik.row_stride();
        // An absent move borrows a present one's rows (its sums are not read), so that the
        // pass has no branch per move; with no move at all there is nothing to score.
        let Some(&any_cell) = cells.iter().flatten().next() else {
            return Ok([None; MOVES]);
        };
        let origins = cells.map(|c| {
            let c = c.unwrap_or(any_cell);
            core::array::from_fn::<_, MAX_HIT_VALUES, _>(|h| {
                if h < n { lik.row_origin(h, c) } else { 0 }
            })
        });
        let tables = (table, log_table);
        let (z, g) = with_hit_values!(n, N => widen(branch_sums::<T, N>(self.p, ny, tables, stride, &origins)));
        let ln2 = T::from_f64(core::f64::consts::LN_2);
        let mut scores = [None; MOVES];
        let mut fallback = [None; MOVES];
        for (m, cell) in cells.iter().enumerate() {
            let Some(cell) = *cell else { continue };
            let joint: [T; MAX_HIT_VALUES] = core::array::from_fn(|h| z[m][h].total());
            match self.entropy_change_without_log_b(cell, &joint[..n], g[m].total()) {
                Some(nats) => {
                    let bits = nats / ln2;
                    if !bits.is_finite() {
                        return Err(BeliefError::NonFinite);
                    }
                    scores[m] = Some(bits);
                }
                None => fallback[m] = Some(cell),
            }
        }
        if fallback.iter().any(Option::is_some) {
            self.log_into(log_b_scratch)?;
            let slow = self.entropy_change_bits_of_moves(lik, fallback, log_b_scratch)?;
            for (score, slow) in scores.iter_mut().zip(slow) {
                if slow.is_some() {
                    *score = slow;
                }
            }
        }
        Ok(scores)
    }

    /// The score of [`Self::entropy_changes_of_moves`] in nats from a move's normalisers and
    /// `G`; `None` if a branch does not count.
    fn entropy_change_without_log_b(&self, cell: Cell, joint: &[T], g: T) -> Option<T> {
        let p_end = self.p[self.grid.index(cell)];
        let not_found = T::ONE - p_end;
        if !joint.iter().all(|&z| branch_counts(z, not_found)) {
            return None;
        }
        let n = joint.len();
        let largest = (0..n).fold(0, |best, h| if joint[h] > joint[best] { h } else { best });
        // `ln b(c)` as `log_into` takes it, so that both forms start from the same term.
        let log_p_end = if p_end > T::ZERO {
            p_end.ln_positive()
        } else {
            T::ZERO
        };
        let mut nats = p_end * log_p_end - g;
        for (h, &z) in joint.iter().enumerate() {
            let others = (0..n)
                .filter(|&k| k != h)
                .fold(p_end, |sum, k| sum + joint[k]);
            let ln_z = if h == largest && others < T::ONE {
                (-others).ln_1p()
            } else {
                z.ln()
            };
            nats += z * ln_z;
        }
        Some(nats)
    }

    /// The score of [`Self::entropy_change_bits`] from its per-branch sums.
    fn entropy_change_from_sums(
        &self,
        cell: Cell,
        sums: &[(T, T, T)],
        log_b: &[T],
    ) -> Result<T, BeliefError> {
        let n = sums.len();
        let c = self.grid.index(cell);
        let p_end = self.p[c];
        let not_found = T::ONE - p_end;
        let largest = (0..n).fold(0, |best, h| if sums[h].0 > sums[best].0 { h } else { best });
        let mut nats = p_end * log_b[c];
        for (h, &(z, l_log_l, l_log_b)) in sums.iter().enumerate() {
            if branch_counts(z, not_found) {
                let others = (0..n)
                    .filter(|&k| k != h)
                    .fold(p_end, |sum, k| sum + sums[k].0);
                let ln_z = if h == largest && others < T::ONE {
                    (-others).ln_1p()
                } else {
                    z.ln()
                };
                nats += z * ln_z - l_log_l;
            } else {
                nats += l_log_b;
            }
        }
        let bits = nats / T::from_f64(core::f64::consts::LN_2);
        if bits.is_finite() {
            Ok(bits)
        } else {
            Err(BeliefError::NonFinite)
        }
    }

    /// Writes `ln b` (0 where `b = 0`) into `out`, the per-decision input of [`Self::successors`].
    pub fn log_into(&self, out: &mut [T]) -> Result<(), BeliefError> {
        if out.len() < self.p.len() {
            return Err(BeliefError::StorageTooSmall {
                needed: self.p.len(),
                given: out.len(),
            });
        }
        for (o, &v) in out.iter_mut().zip(self.p.iter()) {
            // Branch-free logarithm, evaluated on every lane, so that this loop vectorises.
            let ln = v.ln_positive();
            *o = if v > T::ZERO { ln } else { T::ZERO };
        }
        Ok(())
    }

    /// [`Self::log_into`] where [`Self::successors`] can read it for a move that is not
    /// certain (`p_end <= 1 - 1e-10`, the moves the heuristics score): `ln b` in every chunk of
    /// 8 cells of a row, from the first that holds a value above [`LIVE_FLOOR`] to the last,
    /// 0 elsewhere. The other chunks are left out of every sum such a move's
    /// successors take, so their scores are bit for bit those of [`Self::log_into`]'s, for
    /// the logarithms of only the cells that can matter (about half of a windy grid late in a
    /// search). Not for [`Self::entropy_change_bits`], which reads every cell.
    pub fn log_into_live(&self, out: &mut [T]) -> Result<(), BeliefError> {
        if out.len() < self.p.len() {
            return Err(BeliefError::StorageTooSmall {
                needed: self.p.len(),
                given: out.len(),
            });
        }
        let ny = usize::from(self.grid.ny());
        let floor = T::from_f64(LIVE_FLOOR);
        for (o_row, b_row) in out.chunks_exact_mut(ny).zip(self.p.chunks_exact(ny)) {
            let span = live_span(b_row, floor).unwrap_or(0..0);
            o_row[..span.start].fill(T::ZERO);
            for (o, &v) in o_row[span.clone()].iter_mut().zip(&b_row[span.clone()]) {
                let ln = v.ln_positive();
                *o = if v > T::ZERO { ln } else { T::ZERO };
            }
            o_row[span.end..].fill(T::ZERO);
        }
        Ok(())
    }

    /// The per-move, per-branch sums of [`Self::successors_of_moves`] for `N` hit values: the
    /// normalisers `Z_h = (1 - p_end) Pr(h)` (and distances) in one pass, then the entropy
    /// sums they threshold in a second. Within each pass a row of the belief is read once
    /// per move for all its hit values, their sums side by side; each sum is added in the
    /// order of a pass of its own.
    #[inline(always)]
    fn successor_sums<const N: usize>(
        &self,
        lik: &Likelihood<'_, T>,
        cells: [Option<Cell>; MOVES],
        log_b: &[T],
        with_distance: bool,
    ) -> SuccessorSums<T> {
        let ny = usize::from(self.grid.ny());
        let floor = T::from_f64(PROBABILITY_FLOOR);
        let (table, log_table) = lik.tables();
        let stride = lik.row_stride();
        let origins = cells
            .map(|c| c.map(|c| (c, core::array::from_fn::<_, N, _>(|h| lik.row_origin(h, c)))));
        // A checked model holds every row of every hit value; a move whose rows are not all
        // there skips that source row.
        let rows_of = |table, origins, sx| rows_of_hits::<T, N>(table, origins, stride, sx, ny);

        let mut z = [[LaneSum::ZERO; N]; MOVES];
        let mut distance = [[LaneSum::ZERO; N]; MOVES];
        for (sx, b_row) in self.p.chunks_exact(ny).enumerate() {
            for ((z, distance), origin) in z.iter_mut().zip(&mut distance).zip(&origins) {
                let Some((cell, origins)) = origin else {
                    continue;
                };
                let Some(l_rows) = rows_of(table, origins, sx) else {
                    continue;
                };
                dot_row_of_hits(z, b_row, &l_rows);
                if with_distance {
                    for (distance, l_row) in distance.iter_mut().zip(l_rows) {
                        distance_row(distance, b_row, l_row, sx, *cell);
                    }
                }
            }
        }
        // Only a branch that counts needs its thresholded sums (the others' threshold is
        // above every `b l <= 1`, their sums stay 0 and are not read); a cell at or below
        // the smallest threshold is left out of every one of them (`l <= 1`), so the chunks
        // of a row that hold only such cells are skipped. Their terms would have been `+0`,
        // so every sum is bit for bit what a pass over the whole grid gives.
        let above_all = T::ONE + T::ONE;
        let mut thresholds = [[above_all; N]; MOVES];
        let mut skip_at: Option<T> = None;
        for ((thresholds, z), origin) in thresholds.iter_mut().zip(&z).zip(&origins) {
            let Some((cell, _)) = origin else { continue };
            let not_found = T::ONE - self.p_end(*cell);
            for (threshold, z) in thresholds.iter_mut().zip(z) {
                let z = z.total();
                if branch_counts(z, not_found) {
                    *threshold = z * floor;
                    skip_at = Some(
                        skip_at.map_or(*threshold, |s| if *threshold < s { *threshold } else { s }),
                    );
                }
            }
        }
        let mut k = [[LaneSum::ZERO; N]; MOVES];
        let mut kl = [[LaneSum::ZERO; N]; MOVES];
        if let Some(skip_at) = skip_at {
            for (sx, (b_row, lb_row)) in self
                .p
                .chunks_exact(ny)
                .zip(log_b.chunks_exact(ny))
                .enumerate()
            {
                let Some(span) = live_span(b_row, skip_at) else {
                    continue;
                };
                for (((k, kl), origin), thresholds) in
                    k.iter_mut().zip(&mut kl).zip(&origins).zip(&thresholds)
                {
                    let Some((_, origins)) = origin else { continue };
                    let (Some(l_rows), Some(ll_rows)) =
                        (rows_of(table, origins, sx), rows_of(log_table, origins, sx))
                    else {
                        continue;
                    };
                    kept_row_of_hits(
                        (k, kl),
                        (&b_row[span.clone()], &lb_row[span.clone()]),
                        (
                            l_rows.map(|l| &l[span.clone()]),
                            ll_rows.map(|l| &l[span.clone()]),
                        ),
                        thresholds,
                    );
                }
            }
        }
        let widen = |sums: &[[LaneSum<T>; N]; MOVES]| {
            sums.map(|sums| core::array::from_fn(|h| sums.get(h).map_or(T::ZERO, |s| s.total())))
        };
        SuccessorSums {
            joint: widen(&z),
            kept: widen(&k),
            kept_log: widen(&kl),
            weighted_distance: widen(&distance),
        }
    }

    /// Statistics of the successor beliefs of a move to `cell`, given `log_b` from
    /// [`Self::log_into`] for this belief.
    ///
    /// Entropies skip cells where `b'_h <= 1e-10`, and a branch with `Pr(h) <= 1e-10` gets
    /// entropy 0, exactly as the reference. `mean_distance` is filled when `with_distance`.
    pub fn successors(
        &self,
        lik: &Likelihood<'_, T>,
        cell: Cell,
        log_b: &[T],
        with_distance: bool,
    ) -> Result<Successors<T>, BeliefError> {
        let [successors, ..] =
            self.successors_of_moves(lik, [Some(cell), None, None, None], log_b, with_distance)?;
        successors.ok_or(BeliefError::CellOffGrid)
    }

    /// [`Self::successors`] of each of up to [`MOVES`] moves (`None` where `cells` has none),
    /// in two passes over the belief (the normalisers, then the sums thresholded by them),
    /// each for all hit values of a move at once; each is the one a call for its cell alone
    /// gives.
    pub fn successors_of_moves(
        &self,
        lik: &Likelihood<'_, T>,
        cells: [Option<Cell>; MOVES],
        log_b: &[T],
        with_distance: bool,
    ) -> Result<[Option<Successors<T>>; MOVES], BeliefError> {
        for cell in cells.iter().flatten() {
            self.check_entropy_inputs(lik, *cell, log_b)?;
        }
        let n = lik.hit_values();
        let sums =
            with_hit_values!(n, N => self.successor_sums::<N>(lik, cells, log_b, with_distance));
        let SuccessorSums {
            joint,
            kept,
            kept_log,
            weighted_distance,
        } = sums;

        let ln2 = T::from_f64(core::f64::consts::LN_2);
        let mut out = [None; MOVES];
        for (m, (out, cell)) in out.iter_mut().zip(cells).enumerate() {
            let Some(cell) = cell else { continue };
            let p_end = self.p_end(cell);
            let not_found = T::ONE - p_end;
            let mut entropy_bits = [T::ZERO; MAX_HIT_VALUES];
            let mut mean_distance = [T::ZERO; MAX_HIT_VALUES];
            for h in 0..n {
                let z = joint[m][h];
                // The reference's branch probability is Pr(h) = z / (1 - p_end).
                if branch_counts(z, not_found) {
                    entropy_bits[h] = (z.ln() * kept[m][h] - kept_log[m][h]) / (z * ln2);
                    mean_distance[h] = weighted_distance[m][h] / z;
                } else if not_found > T::ZERO {
                    // A negligible branch is left unnormalised by the reference: entropy 0 and
                    // the distance of the unnormalised successor.
                    mean_distance[h] = weighted_distance[m][h] / not_found;
                }
            }
            *out = Some(Successors {
                cell,
                p_end,
                hit_values: n,
                joint: joint[m],
                entropy_bits,
                mean_distance,
            });
        }
        Ok(out)
    }
}

/// `Pr(h)` from the joint probabilities `(1 - p_end) Pr(h)` of every hit value.
fn hit_probabilities_of<T: Real>(
    mut joint: [T; MAX_HIT_VALUES],
) -> Result<[T; MAX_HIT_VALUES], BeliefError> {
    let total = joint.iter().fold(T::ZERO, |acc, &z| acc + z);
    if !total.is_finite() {
        return Err(BeliefError::NonFinite);
    }
    if total < T::MIN_POSITIVE {
        return Err(BeliefError::ImpossibleObservation);
    }
    for z in joint.iter_mut() {
        *z /= total;
    }
    Ok(joint)
}

/// A move's prediction ([`Belief::predict`]): the joint probabilities of its hit values, and
/// the belief they were computed on, borrowed until the hit is observed.
#[derive(Debug)]
pub struct Prediction<'p, 'a, T: Real> {
    belief: &'p mut Belief<'a, T>,
    lik: Likelihood<'p, T>,
    cell: Cell,
    joint: [T; MAX_HIT_VALUES],
}

impl<T: Real> Prediction<'_, '_, T> {
    /// [`Belief::joint_probabilities`] of the move.
    pub fn joint_probabilities(&self) -> [T; MAX_HIT_VALUES] {
        self.joint
    }

    /// [`Belief::hit_probabilities`] of the move.
    pub fn hit_probabilities(&self) -> Result<[T; MAX_HIT_VALUES], BeliefError> {
        hit_probabilities_of(self.joint)
    }

    /// [`Belief::observe`] of `hit` at the predicted cell, bit for bit: its normaliser is the
    /// predicted joint probability, summed in the order `observe` sums it.
    pub fn observe(self, hit: usize) -> Result<T, BeliefError> {
        if hit >= self.lik.hit_values() {
            return Err(BeliefError::HitOutOfRange);
        }
        let z = self.joint[hit];
        self.belief.observe_normalised(&self.lik, self.cell, hit, z)
    }
}

/// A belief that keeps its storage `S` (a `Vec` on a host, an array or a `&mut [T]` in
/// firmware) for as long as the caller keeps it: validated once, when it is made, and from
/// then on changed only by Bayes' rule ([`Self::observe`]) and by moves ([`Self::move_to`]),
/// which keep it a probability distribution. A robot holds one for a whole search, instead of
/// re-checking its storage at every step.
///
/// ```
/// use plume_runtime::{belief::KeptBelief, case::Preset, grid::Cell, model::Likelihood};
/// let case = Preset::IsotropicSmall.case();
/// let mut table = vec![0.0f64; Likelihood::<f64>::table_len(&case)];
/// let lik = Likelihood::build(&case, &mut table).unwrap();
/// let storage = vec![0.0f64; case.grid().cells()];
/// let mut belief = KeptBelief::initial(&case, &lik, 1, storage).unwrap();
/// belief.observe(&lik, Cell::new(10, 9), 0).unwrap();
/// assert_eq!(belief.agent(), Cell::new(10, 9));
/// assert!(belief.view().entropy_bits() > 0.0);
/// ```
#[derive(Clone, Debug)]
pub struct KeptBelief<T: Real, S: AsRef<[T]> + AsMut<[T]>> {
    grid: Grid,
    agent: Cell,
    storage: S,
    _values: core::marker::PhantomData<T>,
}

/// A read-only view of a [`KeptBelief`]: everything a policy or a status report reads, and
/// no way to change the belief behind its keeper's back.
#[derive(Debug)]
pub struct BeliefView<'b, T: Real>(Belief<'b, T>);

impl<'b, T: Real> core::ops::Deref for BeliefView<'b, T> {
    type Target = Belief<'b, T>;

    fn deref(&self) -> &Belief<'b, T> {
        &self.0
    }
}

impl<T: Real, S: AsRef<[T]> + AsMut<[T]>> KeptBelief<T, S> {
    /// The uniform prior in `storage` (see [`Belief::uniform`]).
    pub fn uniform(grid: Grid, agent: Cell, mut storage: S) -> Result<Self, BeliefError> {
        Belief::uniform(grid, agent, storage.as_mut())?;
        Ok(Self::kept(grid, agent, storage))
    }

    /// `b0(h0)`, the belief after the initial hits `h0` at the case's start (see
    /// [`crate::prior::initial_belief`]).
    pub fn initial(
        case: &crate::case::Case,
        lik: &Likelihood<'_, T>,
        h0: usize,
        mut storage: S,
    ) -> Result<Self, BeliefError> {
        crate::prior::initial_belief(case, lik, h0, storage.as_mut())?;
        Ok(Self::kept(case.grid(), case.start(), storage))
    }

    /// Probabilities already in `storage` (e.g. restored after a restart), checked and
    /// renormalised as by [`Belief::from_storage_checked`].
    pub fn from_storage_checked(
        grid: Grid,
        agent: Cell,
        mut storage: S,
    ) -> Result<Self, BeliefError> {
        Belief::from_storage_checked(grid, agent, storage.as_mut())?;
        Ok(Self::kept(grid, agent, storage))
    }

    fn kept(grid: Grid, agent: Cell, storage: S) -> Self {
        KeptBelief {
            grid,
            agent,
            storage,
            _values: core::marker::PhantomData,
        }
    }

    /// The belief, to decide on or report. No check and no copy: the belief is valid since
    /// it was made.
    pub fn view(&mut self) -> BeliefView<'_, T> {
        let cells = self.grid.cells();
        BeliefView(Belief {
            grid: self.grid,
            agent: self.agent,
            p: &mut self.storage.as_mut()[..cells],
        })
    }

    /// Bayes' rule in place (see [`Belief::observe`]); unchanged on error.
    pub fn observe(
        &mut self,
        lik: &Likelihood<'_, T>,
        cell: Cell,
        hit: usize,
    ) -> Result<T, BeliefError> {
        let mut belief = self.belief_mut();
        let z = belief.observe(lik, cell, hit)?;
        self.agent = cell;
        Ok(z)
    }

    /// The agent stands at `cell`, where the source is not (see [`Belief::move_to`]);
    /// unchanged on error.
    pub fn move_to(&mut self, cell: Cell) -> Result<(), BeliefError> {
        self.belief_mut().move_to(cell)?;
        self.agent = cell;
        Ok(())
    }

    /// Starts over from the uniform prior with the agent at `agent`.
    pub fn reset_uniform(&mut self, agent: Cell) -> Result<(), BeliefError> {
        Belief::uniform(self.grid, agent, self.storage.as_mut())?;
        self.agent = agent;
        Ok(())
    }

    fn belief_mut(&mut self) -> Belief<'_, T> {
        let cells = self.grid.cells();
        Belief {
            grid: self.grid,
            agent: self.agent,
            p: &mut self.storage.as_mut()[..cells],
        }
    }

    /// The grid.
    pub const fn grid(&self) -> Grid {
        self.grid
    }

    /// The agent's cell: where the belief was last updated, its zero.
    pub const fn agent(&self) -> Cell {
        self.agent
    }

    /// The probabilities, x-major (`index = x * ny + y`).
    pub fn probabilities(&self) -> &[T] {
        &self.storage.as_ref()[..self.grid.cells()]
    }

    /// The storage back.
    pub fn into_storage(self) -> S {
        self.storage
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::case::{NamedCase, Preset};
    use std::vec;
    use std::vec::Vec;

    #[test]
    fn impossible_observation_leaves_belief_unchanged() {
        let case = Preset::IsotropicSmall.case();
        let mut table = [0.0f64; 3 * 37 * 37];
        let lik = Likelihood::build(&case, &mut table).unwrap();
        let mut storage = [0.0f64; 361];
        let mut b = Belief::uniform(case.grid(), case.start(), &mut storage).unwrap();
        // Put all mass on one cell; then the agent moves onto it: nothing is left to observe.
        let target = Cell::new(10, 9);
        let mut only = [0.0f64; 361];
        only[case.grid().index(target)] = 1.0;
        let mut b2 = Belief::from_storage_checked(case.grid(), case.start(), &mut only).unwrap();
        assert_eq!(
            b2.observe(&lik, target, 0),
            Err(BeliefError::ImpossibleObservation)
        );
        assert_eq!(b2.p_end(target), 1.0);
        assert_eq!(b2.agent(), case.start());
        assert_eq!(
            b.observe(&lik, case.start(), 3),
            Err(BeliefError::HitOutOfRange)
        );
        assert_eq!(
            b.observe(&lik, Cell::new(19, 0), 0),
            Err(BeliefError::CellOffGrid)
        );
    }

    #[test]
    fn a_kept_belief_updates_as_a_borrowed_one() {
        let case = Preset::IsotropicSmall.case();
        let mut table = [0.0f64; 3 * 37 * 37];
        let lik = Likelihood::build(&case, &mut table).unwrap();
        let mut storage = [0.0f64; 361];
        let mut borrowed = crate::prior::initial_belief(&case, &lik, 1, &mut storage).unwrap();
        // The keeper owns an array here; a `Vec` or a `&mut [T]` work the same way.
        let mut kept = KeptBelief::initial(&case, &lik, 1, [0.0f64; 361]).unwrap();
        let path = [
            (Cell::new(10, 9), 0),
            (Cell::new(10, 10), 2),
            (Cell::new(11, 10), 1),
        ];
        for (cell, h) in path {
            assert_eq!(kept.observe(&lik, cell, h), borrowed.observe(&lik, cell, h));
            assert_eq!(kept.agent(), borrowed.agent());
            assert_eq!(kept.probabilities(), borrowed.probabilities());
            assert_eq!(kept.view().entropy_bits(), borrowed.entropy_bits());
        }
        // Moving excludes the cell moved to, as viewing restored storage there does.
        let cell = Cell::new(12, 10);
        kept.move_to(cell).unwrap();
        let mut copy = [0.0f64; 361];
        copy.copy_from_slice(borrowed.probabilities());
        let viewed = Belief::from_storage_checked(case.grid(), cell, &mut copy).unwrap();
        assert_eq!(kept.probabilities(), viewed.probabilities());
        assert_eq!(kept.agent(), cell);
        // An impossible observation is refused and changes nothing.
        let before = kept.clone();
        assert_eq!(kept.observe(&lik, cell, 3), Err(BeliefError::HitOutOfRange));
        assert_eq!(kept.probabilities(), before.probabilities());
        assert_eq!(kept.agent(), before.agent());
    }

    #[test]
    fn moving_onto_a_certain_cell_is_refused_and_changes_nothing() {
        let grid = Grid::new(3, 3).unwrap();
        let mut only = [0.0f64; 9];
        only[grid.index(Cell::new(2, 2))] = 1.0;
        let mut kept = KeptBelief::from_storage_checked(grid, Cell::new(0, 0), only).unwrap();
        assert_eq!(kept.move_to(Cell::new(2, 2)), Err(BeliefError::Empty));
        assert_eq!(kept.move_to(Cell::new(3, 0)), Err(BeliefError::CellOffGrid));
        assert_eq!(kept.probabilities(), &only[..]);
        assert_eq!(kept.agent(), Cell::new(0, 0));
        kept.reset_uniform(Cell::new(2, 2)).unwrap();
        assert_eq!(kept.view().p_end(Cell::new(2, 2)), 0.0);
        assert_eq!(kept.view().p_end(Cell::new(0, 0)), 1.0 / 8.0);
        assert!(matches!(
            KeptBelief::<f64, _>::uniform(grid, Cell::new(0, 0), [0.0; 8]),
            Err(BeliefError::StorageTooSmall {
                needed: 9,
                given: 8
            })
        ));
    }

    #[test]
    fn rejects_bad_storage() {
        let grid = Grid::new(4, 4).unwrap();
        let mut short = [0.0f32; 15];
        assert!(matches!(
            Belief::uniform(grid, Cell::new(0, 0), &mut short),
            Err(BeliefError::StorageTooSmall {
                needed: 16,
                given: 15
            })
        ));
        let mut nan = [0.1f32; 16];
        nan[3] = f32::NAN;
        assert_eq!(
            Belief::from_storage_checked(grid, Cell::new(0, 0), &mut nan).unwrap_err(),
            BeliefError::NonFinite
        );
        let mut zeros = [0.0f32; 16];
        zeros[0] = 1.0; // only the agent's own cell
        assert_eq!(
            Belief::from_storage_checked(grid, Cell::new(0, 0), &mut zeros).unwrap_err(),
            BeliefError::Empty
        );
    }

    // The passes shared by several moves, against each move alone and the definitions.

    /// The successors of a move to `cell` computed cell by cell from their definitions.
    fn direct_successors(
        belief: &Belief<'_, f64>,
        lik: &Likelihood<'_, f64>,
        cell: Cell,
    ) -> Vec<(f64, f64, f64)> {
        let grid = belief.grid();
        let p_end = belief.p_end(cell);
        let not_found = 1.0 - p_end;
        (0..lik.hit_values())
            .map(|h| {
                let weights: Vec<(f64, u32)> = (0..grid.cells())
                    .map(|i| {
                        let s = grid.cell(i);
                        let l = lik.get(h, cell, s).unwrap();
                        let d = u32::from(s.x.abs_diff(cell.x)) + u32::from(s.y.abs_diff(cell.y));
                        (belief.probabilities()[i] * l, d)
                    })
                    .collect();
                let z: f64 = weights.iter().map(|w| w.0).sum();
                let weighted: f64 = weights.iter().map(|&(w, d)| w * f64::from(d)).sum();
                if z > PROBABILITY_FLOOR * not_found {
                    let entropy = -weights
                        .iter()
                        .map(|&(w, _)| w / z)
                        .filter(|&q| q > PROBABILITY_FLOOR)
                        .map(|q| q * q.log2())
                        .sum::<f64>();
                    (z, entropy, weighted / z)
                } else {
                    (z, 0.0, weighted / not_found)
                }
            })
            .collect()
    }

    /// A windy belief where much of the grid is negligible (down to `1e-200`), whole rows
    /// and chunks of rows included, with values at every scale and a few visited (zero)
    /// cells, as late in a search.
    fn sparse_belief(grid: Grid) -> Vec<f64> {
        let mut state = 0x2545_f491_4f6c_dd1d_u64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let ny = usize::from(grid.ny());
        let mut p: Vec<f64> = (0..grid.cells())
            .map(|i| {
                let (x, y) = (i / ny, i % ny);
                let u = next();
                if x % 5 == 0 || (y < 9 && x % 2 == 0) {
                    u * 1e-200
                } else if u < 0.05 {
                    0.0
                } else if u < 0.5 {
                    // Every scale from 1 down to 1e-25, across the branches' thresholds.
                    libm::pow(10.0, -25.0 * (u - 0.05) / 0.45)
                } else {
                    u
                }
            })
            .collect();
        let total: f64 = p.iter().sum();
        p.iter_mut().for_each(|v| *v /= total);
        p
    }

    #[test]
    fn moves_sharing_a_pass_score_as_alone_and_as_their_definitions() {
        let case = NamedCase::Windy21x11.case();
        let grid = case.grid();
        let n = Likelihood::<f64>::table_len(&case);
        let (mut table, mut logs) = (vec![0.0; n], vec![0.0; n]);
        let lik = Likelihood::build_with_log(&case, &mut table, &mut logs).unwrap();
        let mut storage = sparse_belief(grid);
        for agent in [
            Cell::new(10, 5),
            Cell::new(0, 0),
            Cell::new(20, 10),
            Cell::new(3, 7),
        ] {
            let belief = Belief::from_storage_checked(grid, agent, &mut storage).unwrap();
            let mut log_b = vec![0.0; grid.cells()];
            belief.log_into(&mut log_b).unwrap();
            let moves = crate::policy::legal_moves(grid, agent);
            for with_distance in [false, true] {
                let together = belief
                    .successors_of_moves(&lik, moves, &log_b, with_distance)
                    .unwrap();
                for (cell, shared) in moves.iter().zip(together) {
                    let Some(cell) = *cell else {
                        assert!(shared.is_none());
                        continue;
                    };
                    let shared = shared.unwrap();
                    let alone = belief
                        .successors(&lik, cell, &log_b, with_distance)
                        .unwrap();
                    assert_eq!(shared, alone, "{cell:?}");
                    for (h, &(z, entropy, distance)) in
                        direct_successors(&belief, &lik, cell).iter().enumerate()
                    {
                        let close = |a: f64, b: f64| (a - b).abs() <= 1e-11 * b.abs().max(1e-30);
                        assert!(close(shared.joint[h], z), "{cell:?} {h}: Z");
                        assert!(close(shared.entropy_bits[h], entropy), "{cell:?} {h}: H");
                        if with_distance {
                            assert!(close(shared.mean_distance[h], distance), "{cell:?} {h}: D");
                        }
                    }
                }
            }
            let together = belief
                .entropy_change_bits_of_moves(&lik, moves, &log_b)
                .unwrap();
            for (cell, shared) in moves.iter().zip(together) {
                if let Some(cell) = *cell {
                    let alone = belief.entropy_change_bits(&lik, cell, &log_b).unwrap();
                    assert_eq!(shared.unwrap().to_bits(), alone.to_bits(), "{cell:?}");
                }
            }
        }
    }

    /// The one-pass form without `ln b` against the per-branch form it replaces, on
    /// beliefs where every branch counts and where some do not (the fallback path).
    #[test]
    fn entropy_changes_without_log_b_agree_with_the_per_branch_form() {
        let case = NamedCase::Windy21x11.case();
        let grid = case.grid();
        let n = Likelihood::<f64>::table_len(&case);
        let (mut table, mut logs) = (vec![0.0; n], vec![0.0; n]);
        let lik = Likelihood::build_with_log(&case, &mut table, &mut logs).unwrap();
        // All the mass on two cells far upwind of (0, 0): from there some hit values are
        // (almost) impossible, their branches do not count.
        let mut concentrated = vec![0.0; grid.cells()];
        concentrated[grid.index(Cell::new(20, 0))] = 0.75;
        concentrated[grid.index(Cell::new(20, 10))] = 0.25;
        let mut fallback_seen = false;
        for (mut storage, agents) in [
            (
                sparse_belief(grid),
                vec![Cell::new(10, 5), Cell::new(0, 0), Cell::new(3, 7)],
            ),
            (
                vec![1.0 / grid.cells() as f64; grid.cells()],
                vec![Cell::new(10, 5)],
            ),
            (concentrated, vec![Cell::new(0, 0), Cell::new(1, 5)]),
        ] {
            for agent in agents {
                storage[grid.index(agent)] = 0.0;
                let total: f64 = storage.iter().sum();
                storage.iter_mut().for_each(|v| *v /= total);
                let belief = Belief::from_storage_checked(grid, agent, &mut storage).unwrap();
                let moves = crate::policy::legal_moves(grid, agent);
                for cell in moves.iter().flatten() {
                    let joint = belief.joint_probabilities(&lik, *cell).unwrap();
                    let not_found = 1.0 - belief.p_end(*cell);
                    fallback_seen |= joint[..lik.hit_values()]
                        .iter()
                        .any(|&z| !branch_counts(z, not_found));
                }
                let mut log_b = vec![0.0; grid.cells()];
                belief.log_into(&mut log_b).unwrap();
                let per_branch = belief
                    .entropy_change_bits_of_moves(&lik, moves, &log_b)
                    .unwrap();
                let mut scratch = vec![0.0; grid.cells()];
                let one_pass = belief
                    .entropy_changes_of_moves(&lik, moves, &mut scratch)
                    .unwrap();
                for ((cell, a), b) in moves.iter().zip(per_branch).zip(one_pass) {
                    assert_eq!(a.is_some(), cell.is_some());
                    assert_eq!(b.is_some(), cell.is_some());
                    if let (Some(a), Some(b)) = (a, b) {
                        // Terms of a few bits each, summed in another order.
                        assert!((a - b).abs() <= 1e-12, "{agent:?} {cell:?}: {a} vs {b}");
                    }
                }
            }
        }
        assert!(fallback_seen, "no belief exercised the fallback");
    }

    /// A prediction's probabilities and observation are the belief's own, bit for bit.
    #[test]
    fn a_prediction_observes_as_the_belief_does() {
        let case = NamedCase::Windy21x11.case();
        let grid = case.grid();
        let mut table = vec![0.0; Likelihood::<f64>::table_len(&case)];
        let lik = Likelihood::build(&case, &mut table).unwrap();
        let cell = Cell::new(5, 4);
        for hit in 0..lik.hit_values() {
            let (mut direct, mut predicted) = (sparse_belief(grid), sparse_belief(grid));
            let mut a = Belief::from_storage_checked(grid, Cell::new(4, 4), &mut direct).unwrap();
            let mut b =
                Belief::from_storage_checked(grid, Cell::new(4, 4), &mut predicted).unwrap();
            let expected = (
                a.joint_probabilities(&lik, cell).unwrap(),
                a.hit_probabilities(&lik, cell).unwrap(),
            );
            let z = a.observe(&lik, cell, hit).unwrap();
            let prediction = b.predict(&lik, cell).unwrap();
            assert_eq!(
                (
                    prediction.joint_probabilities(),
                    prediction.hit_probabilities().unwrap()
                ),
                expected
            );
            assert_eq!(prediction.observe(hit).unwrap().to_bits(), z.to_bits());
            assert_eq!(b.agent(), cell);
            let bits = |p: &[f64]| p.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(b.probabilities()), bits(a.probabilities()));
        }
        let mut storage = sparse_belief(grid);
        let mut b = Belief::from_storage_checked(grid, Cell::new(4, 4), &mut storage).unwrap();
        let before = b.probabilities().to_vec();
        let prediction = b.predict(&lik, cell).unwrap();
        assert_eq!(
            prediction.observe(lik.hit_values()),
            Err(BeliefError::HitOutOfRange)
        );
        assert_eq!(b.probabilities(), &before[..]);
        assert_eq!(b.agent(), Cell::new(4, 4));
        assert!(b.predict(&lik, Cell::new(99, 0)).is_err());
    }

    /// The normalisers of every hit value, summed in one pass, are those of a pass each.
    #[test]
    fn joint_probabilities_are_the_per_hit_value_sums() {
        let case = NamedCase::Windy21x11.case();
        let grid = case.grid();
        let mut table = vec![0.0; Likelihood::<f64>::table_len(&case)];
        let lik = Likelihood::build(&case, &mut table).unwrap();
        let mut storage = sparse_belief(grid);
        let belief = Belief::from_storage_checked(grid, Cell::new(4, 4), &mut storage).unwrap();
        let ny = usize::from(grid.ny());
        let (table, _) = lik.tables();
        for cell in [Cell::new(4, 4), Cell::new(0, 10), Cell::new(20, 0)] {
            let joint = belief.joint_probabilities(&lik, cell).unwrap();
            for (h, z) in joint.iter().enumerate().take(lik.hit_values()) {
                let alone = dot_rows(
                    belief.p,
                    ny,
                    table,
                    lik.row_origin(h, cell),
                    lik.row_stride(),
                );
                assert_eq!(z.to_bits(), alone.to_bits(), "{cell:?} {h}");
            }
        }
    }
}
