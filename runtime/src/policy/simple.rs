//! Baseline heuristics that need no tables: greedy, mean distance, most likely state and the
//! random walk.
//!
//! - greedy: maximise `p_end = b(c)`, the chance of finding the source on this move;
//! - mean distance: minimise `Σ_{s ≠ c} b(s) |s - c|_1`, the expected Manhattan distance to
//!   the source after the move. The reference computes `(1 - p_end) Σ_h Pr(h) D_h`, the same
//!   quantity (the successor beliefs average back to the belief) except that it leaves hit
//!   branches of probability below 1e-10 unnormalised, a difference below 1e-8;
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::{Cell, Grid};

    /// A 3x3 belief with the agent in the corner (0, 0), so two moves leave the grid.
    fn corner_belief(p: &mut [f64; 9]) -> Belief<'_, f64> {
        let grid = Grid::new(3, 3).unwrap();
        Belief::from_storage_checked(grid, Cell::new(0, 0), p).unwrap()
    }

    #[test]
    fn greedy_takes_the_most_probable_neighbour_and_skips_the_edge() {
        // Index x*3 + y: (1, 0) holds 0.2, (0, 1) holds 0.3.
        let mut p = [0.0, 0.3, 0.1, 0.2, 0.1, 0.1, 0.1, 0.05, 0.05];
        let b = corner_belief(&mut p);
        let scores = Greedy::scores(&b);
        assert_eq!(scores[Action::XMinus.index()], None);
        assert_eq!(scores[Action::YMinus.index()], None);
        assert!((scores[Action::XPlus.index()].unwrap() - 0.8).abs() < 1e-12);
        assert_eq!(Greedy.choose(&b), Ok(Action::YPlus));
    }

    #[test]
    fn mean_distance_is_the_expected_manhattan_distance() {
        // All mass on (2, 0): from (1, 0) it is 1 away, from (0, 1) 3 away.
        let mut p = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0];
        let b = corner_belief(&mut p);
        let scores = MeanDistance::scores(&b);
        assert_eq!(scores[Action::XPlus.index()], Some(1.0));
        assert_eq!(scores[Action::YPlus.index()], Some(3.0));
        assert_eq!(MeanDistance.choose(&b), Ok(Action::XPlus));
    }

    #[test]
    fn most_likely_state_heads_for_the_first_maximum() {
        // Equal maxima at (1, 2) and (2, 1): the first in x-major order, (1, 2), is the target;
        // both moves get one step closer, and the tie goes to the lower action index.
        let mut p = [0.0, 0.1, 0.1, 0.1, 0.1, 0.25, 0.1, 0.25, 0.0];
        let b = corner_belief(&mut p);
        assert_eq!(b.most_likely_cell(), Cell::new(1, 2));
        assert_eq!(
            MostLikelyState::scores(&b)[Action::XPlus.index()],
            Some(2.0)
        );
        assert_eq!(MostLikelyState.choose(&b), Ok(Action::XPlus));
    }

    /// A counter standing in for a random generator.
    struct Counter(u32);

    impl RngCore for Counter {
        fn next_u32(&mut self) -> u32 {
            self.0 = self.0.wrapping_add(0x4000_0000);
            self.0
        }
        fn next_u64(&mut self) -> u64 {
            u64::from(self.next_u32())
        }
        fn fill_bytes(&mut self, dest: &mut [u8]) {
            dest.fill(0);
        }
    }

    #[test]
    fn random_walk_only_takes_legal_moves_and_covers_them() {
        let mut p = [0.0, 0.2, 0.1, 0.2, 0.1, 0.1, 0.1, 0.1, 0.1];
        let b = corner_belief(&mut p);
        let mut walk = RandomWalk::new(Counter(0));
        let mut seen = [0; 4];
        for _ in 0..8 {
            seen[Policy::<f64>::choose(&mut walk, &b).unwrap().index()] += 1;
        }
        assert_eq!(
            seen[Action::XMinus.index()] + seen[Action::YMinus.index()],
            0
        );
        assert!(seen[Action::XPlus.index()] > 0 && seen[Action::YPlus.index()] > 0);
    }
}
