//! Baseline heuristics that need no tables: greedy, mean distance, most likely state and the
//! random walk.
//!
//! - greedy: maximise `p_end = b(c)`, the chance of finding the source on this move;
//! - mean distance: minimise `Σ_{s ≠ c} b(s) |s - c|_1`, the expected Manhattan distance to
//!   the source after the move (the reference's `(1 - p_end) Σ_h Pr(h) D_h`, which is the same
//!   quantity because the successor beliefs average back to the belief);
//! - most likely state: move toward the first most probable cell (Cassandra, Kaelbling &
//!   Kurien, 1996), minimising the Manhattan distance to it;
//! - random walk: a uniformly random legal move, from a seeded `rand_core` generator.

use super::{ActionScores, Policy, PolicyError, first_minimum, legal_moves};
use crate::belief::Belief;
use crate::grid::Action;
use crate::real::Real;
use rand_core::RngCore;

/// Greedy: the move most likely to land on the source.
#[derive(Clone, Copy, Debug, Default)]
pub struct Greedy;

impl Greedy {
    /// `1 - p_end` for each legal move (lower is better).
    pub fn scores<T: Real>(belief: &Belief<'_, T>) -> ActionScores<T> {
        legal_moves(belief.grid(), belief.agent()).map(|c| c.map(|c| T::ONE - belief.p_end(c)))
    }
}

impl<T: Real> Policy<T> for Greedy {
    fn choose(&mut self, belief: &Belief<'_, T>) -> Result<Action, PolicyError> {
        first_minimum(&Greedy::scores(belief))
    }
}

/// Mean distance: the move that minimises the expected Manhattan distance to the source.
#[derive(Clone, Copy, Debug, Default)]
pub struct MeanDistance;

impl MeanDistance {
    /// Expected Manhattan distance to the source after each legal move.
    pub fn scores<T: Real>(belief: &Belief<'_, T>) -> ActionScores<T> {
        let grid = belief.grid();
        let p = belief.probabilities();
        legal_moves(grid, belief.agent()).map(|cell| {
            cell.map(|c| {
                let mut sum = T::ZERO;
                for (i, &b) in p.iter().enumerate() {
                    sum += b * T::from_u32(grid.cell(i).manhattan(c));
                }
                sum
            })
        })
    }
}

impl<T: Real> Policy<T> for MeanDistance {
    fn choose(&mut self, belief: &Belief<'_, T>) -> Result<Action, PolicyError> {
        first_minimum(&MeanDistance::scores(belief))
    }
}

/// Most likely state: head for the most probable source cell.
#[derive(Clone, Copy, Debug, Default)]
pub struct MostLikelyState;

impl MostLikelyState {
    /// Manhattan distance from each legal move's cell to the most likely source cell.
    pub fn scores<T: Real>(belief: &Belief<'_, T>) -> ActionScores<T> {
        let target = belief.most_likely_cell();
        legal_moves(belief.grid(), belief.agent())
            .map(|c| c.map(|c| T::from_u32(c.manhattan(target))))
    }
}

impl<T: Real> Policy<T> for MostLikelyState {
    fn choose(&mut self, belief: &Belief<'_, T>) -> Result<Action, PolicyError> {
        first_minimum(&MostLikelyState::scores(belief))
    }
}

/// Random walk: a uniformly random legal move.
#[derive(Clone, Debug)]
pub struct RandomWalk<R: RngCore> {
    rng: R,
}

impl<R: RngCore> RandomWalk<R> {
    /// A random walk drawing from `rng`.
    pub fn new(rng: R) -> Self {
        RandomWalk { rng }
    }
}

impl<T: Real, R: RngCore> Policy<T> for RandomWalk<R> {
    fn choose(&mut self, belief: &Belief<'_, T>) -> Result<Action, PolicyError> {
        let moves = legal_moves(belief.grid(), belief.agent());
        let legal = moves.iter().filter(|m| m.is_some()).count() as u64;
        if legal == 0 {
            return Err(PolicyError::NoLegalMove);
        }
        // Multiply-shift maps 32 random bits onto 0..legal with a bias below 2^-30.
        let pick = ((u64::from(self.rng.next_u32()) * legal) >> 32) as usize;
        Action::ALL
            .into_iter()
            .zip(moves)
            .filter(|(_, m)| m.is_some())
            .nth(pick)
            .map(|(a, _)| a)
            .ok_or(PolicyError::NoLegalMove)
    }
}
