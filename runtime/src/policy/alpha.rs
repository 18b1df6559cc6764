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

use super::{Policy, PolicyError, check_scratch};
use crate::belief::Belief;
use crate::file::{AlphaView, FileError, PolicyFile};
use crate::grid::{Action, Cell, Grid};
use crate::model::{Likelihood, MAX_HIT_VALUES};
use crate::real::Real;

/// Moves whose lookahead values differ by less than this are tied (the first wins): values are
/// `f32` dot products of order 1–1000.
pub const ALPHA_TIE_TOLERANCE: f64 = 1e-5;

/// An alpha-vector policy over a validated [`PolicyFile`].
#[derive(Debug)]
pub struct AlphaVectors<'a, T: Real> {
    set: AlphaView<'a>,
    lik: Likelihood<'a, T>,
    scratch: &'a mut [f32],
    lookahead: bool,
}

impl<'a, T: Real> AlphaVectors<'a, T> {
    /// `f32` scratch elements for `cells` grid cells and `hit_values`: the belief in `f32`, and
    /// with lookahead the `4 · hit_values` weighted successors.
    pub const fn scratch_len_for(cells: usize, hit_values: usize, lookahead: bool) -> usize {
        if lookahead {
            4 * hit_values * cells
        } else {
            cells
        }
    }

    /// Scratch the set in `file` needs with the file's lookahead setting (or `lookahead`).
    pub fn scratch_len(file: &PolicyFile<'_>, lookahead: Option<bool>) -> Result<usize, FileError> {
        let set = file.alpha_vectors()?;
        let case = file.case();
        Ok(Self::scratch_len_for(
            case.grid().cells(),
            case.hit_values(),
            lookahead.unwrap_or(set.lookahead()),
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

    /// `max_k α_k · b` and the maximising vector (the first of equal ones).
    pub fn value(&mut self, belief: &Belief<'_, T>) -> Result<(f32, usize), PolicyError> {
        if belief.grid() != self.lik.grid() {
            return Err(PolicyError::Belief(
                crate::belief::BeliefError::GridMismatch,
            ));
        }
        let grid = belief.grid();
        let x = &mut self.scratch[..grid.cells()];
        for (x, &p) in x.iter_mut().zip(belief.probabilities()) {
            *x = p.to_f64() as f32;
        }
        let mut best = (f32::NEG_INFINITY, 0);
        for k in 0..self.set.count() {
            let v = window_dot(&self.set, k, grid, belief.agent(), x);
            if v > best.0 {
                best = (v, k);
            }
        }
        if !best.0.is_finite() {
            return Err(PolicyError::NonFinite);
        }
        Ok(best)
    }

    /// The lookahead score of every move, highest is best (see the module docs).
    pub fn lookahead_scores(&mut self, belief: &Belief<'_, T>) -> Result<[f64; 4], PolicyError> {
        if belief.grid() != self.lik.grid() {
            return Err(PolicyError::Belief(
                crate::belief::BeliefError::GridMismatch,
            ));
        }
        let grid = belief.grid();
        let (cells, ny) = (grid.cells(), usize::from(grid.ny()));
        let hit_values = self.lik.hit_values();
        // A policy built without lookahead may have the smaller scratch.
        check_scratch(self.scratch, Self::scratch_len_for(cells, hit_values, true))?;
        let agents = Action::ALL.map(|a| grid.step_or_stay(belief.agent(), a));
        let p = belief.probabilities();
        for (a, &cell) in agents.iter().enumerate() {
            for h in 0..hit_values {
                let slot = a * hit_values + h;
                let x = &mut self.scratch[slot * cells..(slot + 1) * cells];
                for sx in 0..grid.nx() {
                    let row = self.lik.row(h, cell, sx);
                    let at = usize::from(sx) * ny;
                    for ((x, &b), &l) in x[at..at + ny].iter_mut().zip(&p[at..at + ny]).zip(row) {
                        *x = (b * l).to_f64() as f32;
                    }
                }
            }
        }
        let mut best = [[f32::NEG_INFINITY; MAX_HIT_VALUES]; 4];
        for k in 0..self.set.count() {
            for (a, (&cell, best)) in agents.iter().zip(best.iter_mut()).enumerate() {
                for (h, best) in best.iter_mut().enumerate().take(hit_values) {
                    let slot = a * hit_values + h;
                    let x = &self.scratch[slot * cells..(slot + 1) * cells];
                    *best = best.max(window_dot(&self.set, k, grid, cell, x));
                }
            }
        }
        let mut scores = [0.0f64; 4];
        for (score, best) in scores.iter_mut().zip(&best) {
            *score = best[..hit_values].iter().map(|&v| f64::from(v)).sum();
            if !score.is_finite() {
                return Err(PolicyError::NonFinite);
            }
        }
        Ok(scores)
    }
}

/// `Σ_s α_k[s - agent] x(s)` over the grid.
fn window_dot(set: &AlphaView<'_>, k: usize, grid: Grid, agent: Cell, x: &[f32]) -> f32 {
    let (nx, ny) = (usize::from(grid.nx()), usize::from(grid.ny()));
    let wy = 2 * ny - 1;
    let vector = set.vector_bytes(k);
    // Eight independent sums, so the loop is not bound by the latency of one add.
    let mut lanes = [0.0f32; 8];
    for sx in 0..nx {
        let start = (nx - 1 + sx - usize::from(agent.x)) * wy + ny - 1 - usize::from(agent.y);
        let row = &vector[4 * start..4 * (start + ny)];
        let xs = &x[sx * ny..(sx + 1) * ny];
        let (mut xc, mut rc) = (xs.chunks_exact(8), row.chunks_exact(32));
        for (x8, r32) in (&mut xc).zip(&mut rc) {
            for (j, lane) in lanes.iter_mut().enumerate() {
                let b = &r32[4 * j..4 * j + 4];
                *lane += x8[j] * f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
            }
        }
        for (&x, b) in xc.remainder().iter().zip(rc.remainder().chunks_exact(4)) {
            lanes[0] += x * f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
        }
    }
    lanes.iter().sum()
}

impl<T: Real> Policy<T> for AlphaVectors<'_, T> {
    fn choose(&mut self, belief: &Belief<'_, T>) -> Result<Action, PolicyError> {
        if self.lookahead {
            let scores = self.lookahead_scores(belief)?;
            Ok(super::first_within(&scores, ALPHA_TIE_TOLERANCE, true))
        } else {
            let (_, k) = self.value(belief)?;
            // Validated at parse: every action byte is 0..4.
            Action::from_index(self.set.action(k)).ok_or(PolicyError::NoLegalMove)
        }
    }
}
