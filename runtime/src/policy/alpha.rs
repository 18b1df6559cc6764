//! Alpha-vector policy: a value function `V(b) = max_k α_k · b`, piecewise linear and convex,
//! as point-based solvers (Perseus, SARSOP) produce it, each vector with its action.
//!
//! The vectors live on the agent-centred offsets (see [`crate::file`]), so `α_k · b` is
//! `Σ_s α_k[s - agent] b(s)` over the grid's cells: only the window of the vector that the grid
//! covers is read. Without lookahead the agent takes the action of the maximising vector (as
//! the reference does, moves off the grid are not excluded). With lookahead it takes
//!
//! `argmax_a Σ_h P(a,h) V(b'_{a,h}) = argmax_a Σ_h max_k α_k · (b · Pr(h | ·; agent_a))`
//!
//! (the reward `-1` and the discount are the same for every move, and the found branch is
//! worth 0), which needs no normalisation and so no probability floor.
//!
//! A low-rank set (`α_k = Σ_j c_kj β_j`) is the same policy computed in another order: the
//! belief (or each successor) is projected on the `rank` basis vectors once, `p_j = β_j · b`,
//! and `α_k · b = Σ_j c_kj p_j`. In an `i8` set the basis entries are `q · s` with one scale
//! per block of entries and the coefficients `o_j + q_kj · s_j`, so `p_j` is the sum over
//! blocks of each block's scale times its integer dot, and
//! `α_k · b = Σ_j o_j p_j + Σ_j q_kj (s_j p_j)`: the first sum is the same for every vector
//! (computed once per belief), and the offsets keep a column whose coefficients all sit near
//! one large value (on `windy-rare` the first, 5,682 to 5,698) from losing its differences
//! to the scale.
//!
//! A set closed under the `y`-flip `σ` ([`Symmetry::YFlip`] in its file) is the set `{α_k} ∪
//! {σα_k}`, the mirror of each vector taken with its move mirrored: `V(b) = max_k max(α_k · b,
//! α_k · σb)`, since `σα_k · b = α_k · σb`. Every case is symmetric under the flip, so a
//! mirrored vector is as valid a bound on the value as its original, and a solve's vectors
//! count twice for the same numbers; a decision lays out and projects `σb` (or each
//! successor's mirror) in the same scratch after `b`, at twice the work.

use super::{Policy, PolicyError, check_grid, check_scratch};
use crate::belief::Belief;
use crate::file::{AlphaView, FileError, LOW_RANK_BLOCK, PolicyFile, WeightType};
use crate::grid::{Action, Cell, Grid, Symmetry};
use crate::model::{Likelihood, MAX_HIT_VALUES};
use crate::real::Real;

/// Moves whose lookahead values differ by at most this fraction of the best (of 1, if smaller)
/// are tied, and the first wins: values are `f32` dot products, equal moves differ by rounding.
pub const ALPHA_TIE_TOLERANCE: f64 = 1e-6;

/// An alpha-vector policy over a validated [`PolicyFile`].
#[derive(Debug)]
pub struct AlphaVectors<'a, T: Real> {
    set: AlphaView<'a>,
    lik: Likelihood<'a, T>,
    scratch: &'a mut [f32],
    lookahead: bool,
}

impl<'a, T: Real> AlphaVectors<'a, T> {
    /// `f32` scratch elements for a dense set on an `nx × ny` grid and `hit_values`: the
    /// belief laid out on the `nx` rows of the agent-centred layout that the grid covers
    /// (`nx · (2ny-1)`), and with lookahead one such plane per `(move, hit)` successor.
    pub const fn scratch_len_for(
        nx: usize,
        ny: usize,
        hit_values: usize,
        lookahead: bool,
    ) -> usize {
        super::alpha_scratch_len(nx, ny, hit_values, lookahead, 0)
    }

    /// [`Self::scratch_len_for`] a low-rank set of `rank` basis vectors (`rank` 0: dense),
    /// which also keeps each plane's `rank` projections.
    pub const fn scratch_len_for_rank(
        nx: usize,
        ny: usize,
        hit_values: usize,
        lookahead: bool,
        rank: usize,
    ) -> usize {
        super::alpha_scratch_len(nx, ny, hit_values, lookahead, rank)
    }

    /// Scratch the set in `file` needs with the file's lookahead setting (or `lookahead`).
    pub fn scratch_len(file: &PolicyFile<'_>, lookahead: Option<bool>) -> Result<usize, FileError> {
        let set = file.alpha_vectors()?;
        let case = file.case();
        let grid = case.grid();
        Ok(Self::scratch_len_for_rank(
            usize::from(grid.nx()),
            usize::from(grid.ny()),
            case.hit_values(),
            lookahead.unwrap_or(set.lookahead()),
            set.rank(),
        ))
    }

    /// The policy of `file`; `lookahead` overrides the file's setting when given.
    pub fn new(
        file: &PolicyFile<'a>,
        lik: Likelihood<'a, T>,
        scratch: &'a mut [f32],
        lookahead: Option<bool>,
    ) -> Result<Self, PolicyError> {
        let set = file.alpha_vectors()?;
        let case = file.case();
        if lik.grid() != case.grid() || lik.hit_values() != case.hit_values() {
            return Err(PolicyError::File(FileError::CaseMismatch));
        }
        check_scratch(scratch, Self::scratch_len(file, lookahead)?)?;
        Ok(AlphaVectors {
            set,
            lik,
            scratch,
            lookahead: lookahead.unwrap_or(set.lookahead()),
        })
    }

    /// `max_k α_k · b` and the maximising vector (the first of equal ones; in a set closed
    /// under the flip, the maximum over `b` and `σb`, `b`'s first, and `b`'s alone where `b`
    /// is its own mirror).
    pub fn value(&mut self, belief: &Belief<'_, T>) -> Result<BestVector, PolicyError> {
        check_grid(belief, &self.lik)?;
        let grid = belief.grid();
        let (x, projections) = self.scratch.split_at_mut(plane_len(grid));
        let p = &mut projections[..self.set.rank()];
        let mut best = BestVector {
            value: f32::NEG_INFINITY,
            vector: 0,
            mirrored: false,
        };
        for mirrored in copies(self.set.symmetry()) {
            // A belief equal to its mirror has the mirror's values but for rounding, which
            // would then choose between a move and its mirror: such a decision is the
            // identity copy's.
            if mirrored && is_symmetric(belief) {
                break;
            }
            place(
                grid,
                belief.agent(),
                belief.probabilities(),
                |_, b| b,
                mirrored,
                x,
            );
            let shared = project(&self.set, grid, belief.agent(), x, p);
            let mut copy_best = (f32::NEG_INFINITY, 0);
            for k in 0..self.set.count() {
                let v = vector_dot(&self.set, k, grid, belief.agent(), x, p);
                // Entries are finite, but a dot product of huge ones can overflow: say so
                // rather than skip the vector.
                if v.is_nan() {
                    return Err(PolicyError::NonFinite);
                }
                if v > copy_best.0 {
                    copy_best = (v, k);
                }
            }
            let value = shared + copy_best.0;
            if !value.is_finite() {
                return Err(PolicyError::NonFinite);
            }
            if value > best.value {
                best = BestVector {
                    value,
                    vector: copy_best.1,
                    mirrored,
                };
            }
        }
        Ok(best)
    }

    /// The lookahead score of every move, highest is best (see the module docs).
    pub fn lookahead_scores(&mut self, belief: &Belief<'_, T>) -> Result<[f64; 4], PolicyError> {
        Ok(self.lookahead_scores_in(belief)?.map(Real::to_f64))
    }

    /// [`Self::lookahead_scores`] in the belief's precision, as the decision uses them.
    fn lookahead_scores_in(&mut self, belief: &Belief<'_, T>) -> Result<[T; 4], PolicyError> {
        check_grid(belief, &self.lik)?;
        let grid = belief.grid();
        let plane = plane_len(grid);
        let hit_values = self.lik.hit_values();
        let rank = self.set.rank();
        let slots = 4 * hit_values;
        // A policy built without lookahead may have the smaller scratch.
        check_scratch(self.scratch, slots * (plane + rank))?;
        let (planes, projections) = self.scratch.split_at_mut(slots * plane);
        let agents = Action::ALL.map(|a| grid.step_or_stay(belief.agent(), a));
        let p = belief.probabilities();
        let lik = self.lik;
        // The value of each successor `b'_{a,h}`: in a symmetric set the larger of its own and
        // its mirror's, each with its copy's offsets' part.
        let mut best = [[f32::NEG_INFINITY; MAX_HIT_VALUES]; 4];
        for mirrored in copies(self.set.symmetry()) {
            let mut shared = [[0.0f32; MAX_HIT_VALUES]; 4];
            for (a, (&cell, shared)) in agents.iter().zip(shared.iter_mut()).enumerate() {
                for (h, shared) in shared.iter_mut().enumerate().take(hit_values) {
                    let slot = a * hit_values + h;
                    let x = &mut planes[slot * plane..(slot + 1) * plane];
                    // b(s) · Pr(h | s; cell), row by row of sources.
                    place(
                        grid,
                        cell,
                        p,
                        |sx, b| (b, lik.row(h, cell, sx)),
                        mirrored,
                        x,
                    );
                    *shared = project(
                        &self.set,
                        grid,
                        cell,
                        x,
                        &mut projections[slot * rank..(slot + 1) * rank],
                    );
                }
            }
            let mut copy_best = [[f32::NEG_INFINITY; MAX_HIT_VALUES]; 4];
            for k in 0..self.set.count() {
                for (a, (&cell, best)) in agents.iter().zip(copy_best.iter_mut()).enumerate() {
                    for (h, best) in best.iter_mut().enumerate().take(hit_values) {
                        let slot = a * hit_values + h;
                        let x = &planes[slot * plane..(slot + 1) * plane];
                        let p = &projections[slot * rank..(slot + 1) * rank];
                        let v = vector_dot(&self.set, k, grid, cell, x, p);
                        if v.is_nan() {
                            return Err(PolicyError::NonFinite);
                        }
                        *best = best.max(v);
                    }
                }
            }
            for ((best, copy_best), shared) in best.iter_mut().zip(&copy_best).zip(&shared) {
                for ((best, &v), &o) in best.iter_mut().zip(copy_best).zip(shared) {
                    *best = best.max(o + v);
                }
            }
        }
        let mut scores = [T::ZERO; 4];
        for (score, best) in scores.iter_mut().zip(&best) {
            *score = best[..hit_values]
                .iter()
                .fold(T::ZERO, |sum, &v| sum + T::from_f32(v));
            if !score.is_finite() {
                return Err(PolicyError::NonFinite);
            }
        }
        Ok(scores)
    }
}

/// The vector that maximises a set's value at a belief ([`AlphaVectors::value`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BestVector {
    /// The value, `max_k α_k · b` (over `b` and `σb` in a set closed under the flip).
    pub value: f32,
    /// The maximising vector's index.
    pub vector: usize,
    /// True if the maximum is at the mirrored belief `σb`: the mirrored vector `σα_k`
    /// maximises, and its move is the vector's own flipped.
    pub mirrored: bool,
}

/// True if the belief is its own mirror under the flip: the agent on the middle row and
/// every column of sources a palindrome, bit for bit.
fn is_symmetric<T: Real>(belief: &Belief<'_, T>) -> bool {
    let ny = usize::from(belief.grid().ny());
    if 2 * usize::from(belief.agent().y) + 1 != ny {
        return false;
    }
    belief
        .probabilities()
        .chunks_exact(ny)
        .all(|column| column.iter().eq(column.iter().rev()))
}

/// The copies of a belief a set is evaluated on: `b`, then `σb` in a set closed under the
/// flip (validated at parse: no other group).
fn copies(symmetry: Symmetry) -> impl Iterator<Item = bool> {
    let flips = if symmetry == Symmetry::YFlip { 2 } else { 1 };
    [false, true].into_iter().take(flips)
}

/// Entries of the `nx` rows of the agent-centred layout that the grid covers.
fn plane_len(grid: Grid) -> usize {
    usize::from(grid.nx()) * (2 * usize::from(grid.ny()) - 1)
}

/// A row of sources to lay out: the belief alone, or with the likelihood row to weight it by.
trait SourceRow<'r, T: Real> {
    fn value(&self, y: usize) -> f32;
}

impl<'r, T: Real> SourceRow<'r, T> for &'r [T] {
    #[inline]
    fn value(&self, y: usize) -> f32 {
        self[y].to_f32()
    }
}

impl<'r, T: Real> SourceRow<'r, T> for (&'r [T], &'r [T]) {
    #[inline]
    fn value(&self, y: usize) -> f32 {
        (self.0[y] * self.1[y]).to_f32()
    }
}

/// Lays `belief` (weighted by `row(sx, belief_row)`) out on the rows `nx-1-ax ..` of the
/// agent-centred layout seen from `agent`, zeros elsewhere: a vector's dot with it is then one
/// contiguous pass over `nx · (2ny-1)` entries. `mirrored` lays out `σb` instead, the belief
/// flipped `y → ny-1-y` with its agent: each row of offsets reversed, on the same rows.
fn place<'r, T: Real, R: SourceRow<'r, T>>(
    grid: Grid,
    agent: Cell,
    belief: &'r [T],
    row: impl Fn(u16, &'r [T]) -> R,
    mirrored: bool,
    out: &mut [f32],
) {
    let ny = usize::from(grid.ny());
    let wy = 2 * ny - 1;
    out.fill(0.0);
    // The flipped agent's row is `ny-1-ay`, so its belief starts at offset `ay`.
    let y0 = if mirrored {
        usize::from(agent.y)
    } else {
        ny - 1 - usize::from(agent.y)
    };
    for sx in 0..grid.nx() {
        let at = usize::from(sx) * ny;
        let source_row = row(sx, &belief[at..at + ny]);
        let dst = &mut out[usize::from(sx) * wy + y0..usize::from(sx) * wy + y0 + ny];
        if mirrored {
            for (y, d) in dst.iter_mut().rev().enumerate() {
                *d = source_row.value(y);
            }
        } else {
            for (y, d) in dst.iter_mut().enumerate() {
                *d = source_row.value(y);
            }
        }
    }
}

/// `α_k · x` with `x` laid out by [`place`] for `agent`: the window dot of a dense set's
/// vector, or the coefficients of a low-rank set's against the projections `p` of `x` (in an
/// `i8` set, `p` already carries the coefficients' scales, and the offsets' part, the same for
/// every `k`, is left to the caller: [`project`] returns it).
#[inline]
fn vector_dot(set: &AlphaView<'_>, k: usize, grid: Grid, agent: Cell, x: &[f32], p: &[f32]) -> f32 {
    if set.rank() == 0 {
        return window_dot(set.row_bytes(k), grid, agent, x);
    }
    let mut lanes = [0.0f32; 4];
    let (ps, p_rest) = p.as_chunks::<4>();
    if set.weights() == WeightType::I8 {
        let (cs, c_rest) = set.coefficient_bytes(k).as_chunks::<4>();
        for (c4, p4) in cs.iter().zip(ps) {
            for (j, lane) in lanes.iter_mut().enumerate() {
                *lane += p4[j] * f32::from(c4[j] as i8);
            }
        }
        for (&p, &c) in p_rest.iter().zip(c_rest) {
            lanes[0] += p * f32::from(c as i8);
        }
        return lanes.iter().sum();
    }
    let (cs, c_rest) = set.coefficient_bytes(k).as_chunks::<16>();
    for (c16, p4) in cs.iter().zip(ps) {
        for (j, lane) in lanes.iter_mut().enumerate() {
            let b = &c16[4 * j..4 * j + 4];
            *lane += p4[j] * f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
        }
    }
    for (&p, b) in p_rest.iter().zip(c_rest.chunks_exact(4)) {
        lanes[0] += p * f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
    }
    lanes.iter().sum()
}

/// The projections `p_j = β_j · x` of `x` (laid out for `agent`) on a low-rank set's basis,
/// times the coefficients' scale `s_j` in an `i8` set; nothing for a dense set (`p` is empty).
/// Returns the offsets' part of every vector's value, `Σ_j o_j p_j` (0 but in an `i8` set).
fn project(set: &AlphaView<'_>, grid: Grid, agent: Cell, x: &[f32], p: &mut [f32]) -> f32 {
    let mut shared = 0.0;
    for (j, p) in p.iter_mut().enumerate() {
        *p = match set.weights() {
            WeightType::F32 => window_dot(set.row_bytes(j), grid, agent, x),
            WeightType::I8 => {
                let dot = window_dot_i8(set.row_bytes(j), set.basis_scale_bytes(j), grid, agent, x);
                shared += set.coefficient_offset(j) * dot;
                set.coefficient_scale(j) * dot
            }
        };
    }
    shared
}

/// [`window_dot`] for an `i8` basis vector with one `f32` scale per [`LOW_RANK_BLOCK`]
/// entries: each block's integer dot is summed, then scaled.
fn window_dot_i8(vector: &[u8], scales: &[u8], grid: Grid, agent: Cell, x: &[f32]) -> f32 {
    let (nx, ny) = (usize::from(grid.nx()), usize::from(grid.ny()));
    let wy = 2 * ny - 1;
    let start = (nx - 1 - usize::from(agent.x)) * wy;
    let end = start + nx * wy;
    let mut total = 0.0f32;
    let mut at = start;
    while at < end {
        let block = at / LOW_RANK_BLOCK;
        let stop = ((block + 1) * LOW_RANK_BLOCK).min(end);
        // Independent sums, as in `window_dot` (eight: a block has at most 64 entries).
        let mut lanes = [0.0f32; 8];
        let (xs, x_rest) = x[at - start..stop - start].as_chunks::<8>();
        let (qs, q_rest) = vector[at..stop].as_chunks::<8>();
        for (x8, q8) in xs.iter().zip(qs) {
            for (j, lane) in lanes.iter_mut().enumerate() {
                *lane += x8[j] * f32::from(q8[j] as i8);
            }
        }
        for (&x, &q) in x_rest.iter().zip(q_rest) {
            lanes[0] += x * f32::from(q as i8);
        }
        let b = &scales[4 * block..4 * block + 4];
        total += f32::from_le_bytes([b[0], b[1], b[2], b[3]]) * lanes.iter().sum::<f32>();
        at = stop;
    }
    total
}

/// `Σ_s v[s - agent] x(s)` over the grid for the vector `v` (little-endian `f32` over the
/// agent-centred offsets), with `x` laid out by [`place`].
fn window_dot(vector: &[u8], grid: Grid, agent: Cell, x: &[f32]) -> f32 {
    let (nx, ny) = (usize::from(grid.nx()), usize::from(grid.ny()));
    let wy = 2 * ny - 1;
    let start = (nx - 1 - usize::from(agent.x)) * wy;
    let vector = &vector[4 * start..4 * (start + nx * wy)];
    // Sixteen independent sums, so the loop is not bound by the latency of one add.
    let mut lanes = [0.0f32; 16];
    let (xs, x_rest) = x.as_chunks::<16>();
    let (vs, v_rest) = vector.as_chunks::<64>();
    for (x16, v64) in xs.iter().zip(vs) {
        for (j, lane) in lanes.iter_mut().enumerate() {
            let b = &v64[4 * j..4 * j + 4];
            *lane += x16[j] * f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
        }
    }
    for (&x, b) in x_rest.iter().zip(v_rest.chunks_exact(4)) {
        lanes[0] += x * f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
    }
    lanes.iter().sum()
}

impl<T: Real> Policy<T> for AlphaVectors<'_, T> {
    fn choose(&mut self, belief: &Belief<'_, T>) -> Result<Action, PolicyError> {
        if self.lookahead {
            let scores = self.lookahead_scores_in(belief)?;
            let tolerance = T::from_f64(ALPHA_TIE_TOLERANCE);
            Ok(super::first_within(&scores, tolerance, true))
        } else {
            let best = self.value(belief)?;
            // Validated at parse: every action byte is 0..4.
            let action =
                Action::from_index(self.set.action(best.vector)).ok_or(PolicyError::NoLegalMove)?;
            Ok(if best.mirrored {
                action.flipped_y()
            } else {
                action
            })
        }
    }
}
