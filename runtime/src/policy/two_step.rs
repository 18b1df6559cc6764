//! Two-step lookahead over a one-step policy's own scores.
//!
//! A one-step policy scores each move `a` by the expected value of the next belief,
//! `S(b, a) = c + Σ_h P(a,h) V(b'_{a,h})`, `P(a,h) = (1 - p_end) Pr(h)` and the found branch
//! worth 0: infotaxis with `V` the entropy, space-aware infotaxis with its `f(D + 2^(H-1) -
//! 1/2)` (`c = 0`: a heuristic's proxy has no cost per move), a feature network with its `V`
//! in steps (`c = 1`). The two-step policy looks one move further, as if it would then act by
//! the one-step policy:
//!
//! `S2(b, a) = c + Σ_h P(a,h) min_{a'} S(b'_{a,h}, a')`.
//!
//! It is computed from scores relative to the belief's own value, `δ(b, a) = S(b, a) - V(b)`,
//! as `S2(b, a) - V(b) = δ(b, a) + Σ_h P(a,h) min_{a'} δ(b'_{a,h}, a')` (the same number, since
//! `Σ_h P(a,h) V(b'_{a,h}) = S(b, a) - c`): infotaxis' `δ` is the entropy change it computes
//! from small terms, and a sum of absolute entropies of a few bits would lose in `f32` the
//! differences of `1e-9` bits that decide far from the source (see
//! [`Belief::entropy_change_bits`]).
//!
//! A branch counts if `P(a,h) > 1e-10 (1 - p_end)`, as in the heuristics' own sums; a move onto
//! all the remaining mass (`p_end > 1 - 1e-10`) keeps its one-step score, which makes it the
//! choice; moves off the grid are excluded; the first action within [`Real::tie_margin`] of the
//! lowest score is taken. Each successor `b'_{a,h}` is built in caller storage (the belief
//! copied, then Bayes' update) and handed to the one-step policy: a decision costs about
//! `4·H + 1` of its decisions. Scratch: `grid.cells()` elements of `T` for the successor,
//! besides the one-step policy's own. A lookahead is itself a one-step policy of its kind, so
//! they nest (`TwoStep<TwoStep<P>>` looks three moves ahead, at `(4·H + 1)²` decisions).

use super::{
    ActionScores, FeatureNetwork, Infotaxis, Policy, PolicyError, SpaceAwareInfotaxis, check_grid,
    check_scratch, first_minimum, legal_moves, space_aware_value,
};
use crate::belief::{Belief, BeliefError, PROBABILITY_FLOOR};
use crate::grid::{Action, Grid};
use crate::model::Likelihood;
use crate::real::Real;

/// A policy that scores each legal move by the expected value of the belief after it (lower
/// is better), which a [`TwoStep`] lookahead can extend.
pub trait OneStepScores<T: Real> {
    /// `δ(b, a) = S(b, a) - V(b)` for each action (`None` for a move off the grid): the score
    /// relative to the belief's own value, so that the scores of different beliefs add up (see
    /// the module docs).
    fn relative_scores(&mut self, belief: &Belief<'_, T>) -> Result<ActionScores<T>, PolicyError>;
}

impl<T: Real> OneStepScores<T> for Infotaxis<'_, T> {
    /// [`Infotaxis::scores`]: the expected entropy after each move minus the current one.
    fn relative_scores(&mut self, belief: &Belief<'_, T>) -> Result<ActionScores<T>, PolicyError> {
        self.scores(belief)
    }
}

impl<T: Real> OneStepScores<T> for SpaceAwareInfotaxis<'_, T> {
    /// [`SpaceAwareInfotaxis::scores`] minus the belief's own value `f(D + 2^(H-1) - 1/2)`.
    fn relative_scores(&mut self, belief: &Belief<'_, T>) -> Result<ActionScores<T>, PolicyError> {
        let scores = self.scores(belief)?;
        let own = space_aware_value(mean_distance(belief), belief.entropy_bits());
        Ok(scores.map(|s| s.map(|s| s - own)))
    }
}

impl<T: Real> OneStepScores<T> for FeatureNetwork<'_, T> {
    /// `Q(a) - V(b)` of the legal moves, the ones the network's own decision chooses among
    /// (its lookahead also scores staying put against a wall).
    fn relative_scores(&mut self, belief: &Belief<'_, T>) -> Result<ActionScores<T>, PolicyError> {
        let q = self.legal_q_values(belief)?;
        let own = T::from_f32(self.value(belief)?);
        Ok(q.map(|q| q.map(|q| q - own)))
    }
}

/// The mean Manhattan distance from the agent under `belief`, `D` of space-aware infotaxis.
fn mean_distance<T: Real>(belief: &Belief<'_, T>) -> T {
    let grid = belief.grid();
    let ny = usize::from(grid.ny());
    let agent = belief.agent();
    let mut sum = T::ZERO;
    for (x, row) in belief.probabilities().chunks_exact(ny).enumerate() {
        let dx = (x as i32 - i32::from(agent.x)).unsigned_abs();
        for (y, &p) in row.iter().enumerate() {
            let dy = (y as i32 - i32::from(agent.y)).unsigned_abs();
            sum += p * T::from_f64(f64::from(dx + dy));
        }
    }
    sum
}

/// The one-step policies a [`TwoStep`] lookahead can extend, as one type (no heap to box a
/// trait object into).
#[allow(clippy::large_enum_variant)]
#[derive(Debug)]
pub enum OneStep<'a, T: Real> {
    /// [`Infotaxis`].
    Infotaxis(Infotaxis<'a, T>),
    /// [`SpaceAwareInfotaxis`].
    SpaceAwareInfotaxis(SpaceAwareInfotaxis<'a, T>),
    /// [`FeatureNetwork`].
    Features(FeatureNetwork<'a, T>),
}

impl<T: Real> OneStepScores<T> for OneStep<'_, T> {
    fn relative_scores(&mut self, belief: &Belief<'_, T>) -> Result<ActionScores<T>, PolicyError> {
        match self {
            OneStep::Infotaxis(p) => p.relative_scores(belief),
            OneStep::SpaceAwareInfotaxis(p) => p.relative_scores(belief),
            OneStep::Features(p) => p.relative_scores(belief),
        }
    }
}

/// The two-step lookahead over the one-step policy `P` (see the module docs).
#[derive(Debug)]
pub struct TwoStep<'a, T: Real, P> {
    one_step: P,
    lik: Likelihood<'a, T>,
    successor: &'a mut [T],
}

impl<'a, T: Real, P: OneStepScores<T>> TwoStep<'a, T, P> {
    /// Scratch elements of `T` a decision needs on `grid`, besides the one-step policy's.
    pub const fn scratch_len(grid: Grid) -> usize {
        grid.cells()
    }

    /// The lookahead over `one_step`, building successors with `lik` (the one-step policy's
    /// case) in `scratch` of at least [`Self::scratch_len`] elements.
    pub fn new(
        one_step: P,
        lik: Likelihood<'a, T>,
        scratch: &'a mut [T],
    ) -> Result<Self, PolicyError> {
        check_scratch(scratch, Self::scratch_len(lik.grid()))?;
        Ok(TwoStep {
            one_step,
            lik,
            successor: scratch,
        })
    }

    /// The one-step policy.
    pub fn one_step(&self) -> &P {
        &self.one_step
    }

    /// `S2(b, a) - V(b)` for each action (`None` off the grid), lowest is best.
    pub fn scores(&mut self, belief: &Belief<'_, T>) -> Result<ActionScores<T>, PolicyError> {
        check_grid(belief, &self.lik)?;
        let grid = belief.grid();
        let floor = T::from_f64(PROBABILITY_FLOOR);
        let near_certain = T::ONE - floor;
        let mut scores = self.one_step.relative_scores(belief)?;
        for (score, cell) in scores.iter_mut().zip(legal_moves(grid, belief.agent())) {
            let (Some(cell), Some(score)) = (cell, score.as_mut()) else {
                continue;
            };
            let p_end = belief.p_end(cell);
            if p_end > near_certain || p_end == T::ONE {
                continue;
            }
            let mut ahead = T::ZERO;
            for hit in 0..self.lik.hit_values() {
                let mut successor = belief.copy_into(self.successor)?;
                let joint = match successor.observe(&self.lik, cell, hit) {
                    Ok(joint) => joint,
                    // A branch the belief holds (almost) no mass for contributes nothing.
                    Err(BeliefError::ImpossibleObservation | BeliefError::Underflow) => continue,
                    Err(e) => return Err(e.into()),
                };
                if joint <= floor * (T::ONE - p_end) {
                    continue;
                }
                let next = self.one_step.relative_scores(&successor)?;
                let best = next
                    .iter()
                    .flatten()
                    .copied()
                    .fold(None, |acc: Option<T>, s| match acc {
                        Some(m) if m <= s => Some(m),
                        _ => Some(s),
                    })
                    .ok_or(PolicyError::NoLegalMove)?;
                ahead += joint * best;
            }
            *score += ahead;
            if !score.is_finite() {
                return Err(PolicyError::NonFinite);
            }
        }
        Ok(scores)
    }
}

/// A two-step lookahead is itself a one-step policy of its kind, so that lookaheads nest.
impl<T: Real, P: OneStepScores<T>> OneStepScores<T> for TwoStep<'_, T, P> {
    fn relative_scores(&mut self, belief: &Belief<'_, T>) -> Result<ActionScores<T>, PolicyError> {
        self.scores(belief)
    }
}

impl<T: Real, P: OneStepScores<T>> Policy<T> for TwoStep<'_, T, P> {
    fn choose(&mut self, belief: &Belief<'_, T>) -> Result<Action, PolicyError> {
        first_minimum(&self.scores(belief)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::case::{Case, NamedCase};
    use crate::grid::Cell;
    use crate::policy::{Heuristic, ZeroRng as Zero, space_aware_value};
    use crate::prior;
    use std::vec::Vec;

    struct Model {
        case: Case,
        table: Vec<f64>,
        logs: Vec<f64>,
    }

    impl Model {
        fn new(named: NamedCase) -> Model {
            let case = named.case();
            let n = Likelihood::<f64>::table_len(&case);
            let (mut table, mut logs) = (std::vec![0.0; n], std::vec![0.0; n]);
            Likelihood::build_with_log(&case, &mut table, &mut logs).unwrap();
            Model { case, table, logs }
        }

        fn lik(&self) -> Likelihood<'_, f64> {
            Likelihood::from_filled(&self.case, &self.table, Some(&self.logs)).unwrap()
        }
    }

    /// The mean Manhattan distance from the agent under `belief`.
    fn mean_distance(belief: &Belief<'_, f64>) -> f64 {
        let grid = belief.grid();
        belief
            .probabilities()
            .iter()
            .enumerate()
            .map(|(i, &p)| p * f64::from(grid.cell(i).manhattan(belief.agent())))
            .sum()
    }

    /// The successor of a move to `cell` observing `hit`, and its joint probability `P(a,h)`
    /// (`None` for a branch that does not count), from Bayes' rule alone.
    fn successor(
        lik: &Likelihood<'_, f64>,
        belief: &Belief<'_, f64>,
        cell: Cell,
        hit: usize,
    ) -> Option<(Vec<f64>, f64)> {
        let mut storage = belief.probabilities().to_vec();
        let mut next =
            Belief::from_storage_checked(belief.grid(), belief.agent(), &mut storage).unwrap();
        let joint = next.observe(lik, cell, hit).ok()?;
        (joint > PROBABILITY_FLOOR * (1.0 - belief.p_end(cell))).then_some((storage, joint))
    }

    /// `Σ_h P(a,h) V(b'_{a,h})` of every legal move, the found branch worth 0: the one-step
    /// score written out, for `V` given.
    fn one_step(
        lik: &Likelihood<'_, f64>,
        belief: &Belief<'_, f64>,
        value: &dyn Fn(&Belief<'_, f64>) -> f64,
    ) -> ActionScores<f64> {
        legal_moves(belief.grid(), belief.agent()).map(|cell| {
            let cell = cell?;
            Some(
                (0..lik.hit_values())
                    .filter_map(|h| successor(lik, belief, cell, h))
                    .map(|(mut storage, joint)| {
                        let next = Belief::from_storage_checked(belief.grid(), cell, &mut storage)
                            .unwrap();
                        joint * value(&next)
                    })
                    .sum(),
            )
        })
    }

    /// `Σ_h P(a,h) min_a' S(b'_{a,h}, a')`, written out: the one-step score of the value
    /// "the best one-step score from here".
    fn two_step(
        lik: &Likelihood<'_, f64>,
        belief: &Belief<'_, f64>,
        value: &dyn Fn(&Belief<'_, f64>) -> f64,
    ) -> ActionScores<f64> {
        let best_next = |next: &Belief<'_, f64>| {
            one_step(lik, next, value)
                .into_iter()
                .flatten()
                .fold(f64::INFINITY, f64::min)
        };
        one_step(lik, belief, &best_next)
    }

    fn assert_close(got: &ActionScores<f64>, want: &ActionScores<f64>) {
        for (g, w) in got.iter().zip(want) {
            match (g, w) {
                (Some(g), Some(w)) => assert!((g - w).abs() <= 1e-7 * w.abs().max(1.0), "{g} {w}"),
                (None, None) => {}
                _ => panic!("legal moves differ: {got:?} against {want:?}"),
            }
        }
    }

    /// A belief some way into a search on `named`: the initial hit, then a few observations.
    fn searched<'s>(
        model: &Model,
        lik: &Likelihood<'_, f64>,
        storage: &'s mut [f64],
        path: &[(Cell, usize)],
    ) -> Belief<'s, f64> {
        let mut belief = prior::initial_belief(&model.case, lik, 1, storage).unwrap();
        for &(cell, hit) in path {
            belief.observe(lik, cell, hit).unwrap();
        }
        belief
    }

    #[test]
    fn each_heuristic_looks_two_moves_ahead_on_its_own_value() {
        let model = Model::new(NamedCase::Isotropic7x7);
        let lik = model.lik();
        let start = model.case.start();
        let mut storage = std::vec![0.0; model.case.grid().cells()];
        let east = Cell::new(start.x + 1, start.y);
        let path = [(east, 0), (Cell::new(start.x + 1, start.y + 1), 1)];
        let belief = searched(&model, &lik, &mut storage, &path);
        let entropy = |b: &Belief<'_, f64>| b.entropy_bits();
        let space_aware =
            |b: &Belief<'_, f64>| space_aware_value(mean_distance(b), b.entropy_bits());
        for (heuristic, value) in [
            (
                Heuristic::Infotaxis,
                &entropy as &dyn Fn(&Belief<'_, f64>) -> f64,
            ),
            (Heuristic::SpaceAwareInfotaxis, &space_aware),
        ] {
            let grid = model.case.grid();
            let mut scratch = std::vec![0.0; heuristic.two_step_scratch_len(grid).unwrap()];
            let super::super::AnyPolicy::<f64, Zero>::TwoStep(mut policy) =
                heuristic.instantiate_two_step(lik, &mut scratch).unwrap()
            else {
                panic!("{heuristic} is not a two-step lookahead");
            };
            // The one-step scores the lookahead extends are the heuristic's own value...
            let own_value = value(&belief);
            let relative = |scores: ActionScores<f64>| scores.map(|s| s.map(|s| s - own_value));
            let mut one = std::vec![0.0; grid.cells()];
            let own = match heuristic {
                Heuristic::Infotaxis => Infotaxis::new(lik, &mut one)
                    .unwrap()
                    .relative_scores(&belief),
                _ => SpaceAwareInfotaxis::new(lik, &mut one)
                    .unwrap()
                    .relative_scores(&belief),
            };
            assert_close(&own.unwrap(), &relative(one_step(&lik, &belief, value)));
            // ... and the lookahead is that value two moves ahead, the better of the second.
            let scores = policy.scores(&belief).unwrap();
            let want = two_step(&lik, &belief, value);
            assert_close(&scores, &relative(want));
            let best = (0..4)
                .filter(|&a| want[a].is_some())
                .fold(None, |b: Option<usize>, a| match b {
                    Some(b) if want[b] <= want[a] => Some(b),
                    _ => Some(a),
                })
                .unwrap();
            assert_eq!(
                policy.choose(&belief).unwrap(),
                Action::ALL[best],
                "{heuristic}"
            );
        }
    }

    #[test]
    fn a_move_onto_all_the_mass_is_the_choice() {
        let model = Model::new(NamedCase::Isotropic7x7);
        let lik = model.lik();
        let grid = model.case.grid();
        let agent = model.case.start();
        let north = Cell::new(agent.x, agent.y + 1);
        let mut storage = std::vec![0.0; grid.cells()];
        storage[grid.index(north)] = 1.0;
        let belief = Belief::from_storage_checked(grid, agent, &mut storage).unwrap();
        let mut scratch = std::vec![0.0; Heuristic::Infotaxis.two_step_scratch_len(grid).unwrap()];
        let mut policy = Heuristic::Infotaxis
            .instantiate_two_step::<f64, Zero>(lik, &mut scratch)
            .unwrap();
        assert_eq!(policy.choose(&belief).unwrap(), Action::YPlus);
    }

    #[test]
    fn what_cannot_be_extended_or_lacks_memory_is_refused() {
        let model = Model::new(NamedCase::Isotropic7x7);
        let lik = model.lik();
        let grid = model.case.grid();
        let mut scratch = std::vec![0.0; 2 * grid.cells()];
        for heuristic in [
            Heuristic::Greedy,
            Heuristic::RandomWalk,
            Heuristic::MostLikelyState,
        ] {
            assert_eq!(heuristic.two_step_scratch_len(grid), None);
            assert!(matches!(
                heuristic.instantiate_two_step::<f64, Zero>(lik, &mut scratch),
                Err(PolicyError::NoOneStepScores)
            ));
        }
        let mut short = std::vec![0.0; 2 * grid.cells() - 1];
        assert!(matches!(
            Heuristic::SpaceAwareInfotaxis.instantiate_two_step::<f64, Zero>(lik, &mut short),
            Err(PolicyError::ScratchTooSmall { .. })
        ));
    }
}
