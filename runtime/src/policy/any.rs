//! [`AnyPolicy`]: whichever policy a configuration names, as one value without a heap.
//!
//! A robot chooses its policy at start-up (a heuristic's name, or a policy file), so the type
//! is not known at compile time; a boxed trait object would need an allocator. The enum holds
//! any of them, and [`Heuristic::scratch_len`] says how much memory the caller provides.

use super::{
    FeatureNetwork, FilePolicy, Greedy, Heuristic, Infotaxis, MeanDistance, MostLikelyState,
    OneStep, Policy, PolicyError, RandomWalk, SpaceAwareInfotaxis, TwoStep,
};
use crate::belief::Belief;
use crate::file::PolicyFile;
use crate::grid::{Action, Grid};
use crate::model::Likelihood;
use crate::real::Real;
use rand_core::RngCore;

/// Any of the runtime's policies; `R` is the random walk's generator.
// No heap to box the large variants into; a robot holds one policy.
#[allow(clippy::large_enum_variant)]
#[derive(Debug)]
pub enum AnyPolicy<'a, T: Real, R: RngCore> {
    /// [`Infotaxis`].
    Infotaxis(Infotaxis<'a, T>),
    /// [`SpaceAwareInfotaxis`].
    SpaceAwareInfotaxis(SpaceAwareInfotaxis<'a, T>),
    /// [`Greedy`].
    Greedy(Greedy),
    /// [`MeanDistance`].
    MeanDistance(MeanDistance),
    /// [`MostLikelyState`].
    MostLikelyState(MostLikelyState),
    /// [`RandomWalk`].
    RandomWalk(RandomWalk<R>),
    /// The policy in a policy file.
    File(FilePolicy<'a, T>),
    /// A [`TwoStep`] lookahead over a one-step policy.
    TwoStep(TwoStep<'a, T, OneStep<'a, T>>),
}

impl Heuristic {
    /// Scratch elements of `T` the heuristic needs on `grid` (0 for those that need none).
    pub const fn scratch_len(self, grid: Grid) -> usize {
        if self.needs_log_table() {
            grid.cells()
        } else {
            0
        }
    }

    /// The heuristic over `lik` (built with its log plane if [`Self::needs_log_table`]), with
    /// `scratch` of at least [`Self::scratch_len`]; `rng` feeds the random walk and is
    /// dropped by the others.
    pub fn instantiate<'a, T: Real, R: RngCore>(
        self,
        lik: Likelihood<'a, T>,
        scratch: &'a mut [T],
        rng: R,
    ) -> Result<AnyPolicy<'a, T, R>, PolicyError> {
        Ok(match self {
            Heuristic::Infotaxis => AnyPolicy::Infotaxis(Infotaxis::new(lik, scratch)?),
            Heuristic::SpaceAwareInfotaxis => {
                AnyPolicy::SpaceAwareInfotaxis(SpaceAwareInfotaxis::new(lik, scratch)?)
            }
            Heuristic::Greedy => AnyPolicy::Greedy(Greedy),
            Heuristic::MeanDistance => AnyPolicy::MeanDistance(MeanDistance),
            Heuristic::MostLikelyState => AnyPolicy::MostLikelyState(MostLikelyState),
            Heuristic::RandomWalk => AnyPolicy::RandomWalk(RandomWalk::new(rng)),
        })
    }
}

impl Heuristic {
    /// Scratch elements of `T` a [`TwoStep`] lookahead over the heuristic needs on `grid`:
    /// the successor and the heuristic's own; `None` for a heuristic that has no one-step
    /// scores to extend.
    pub const fn two_step_scratch_len(self, grid: Grid) -> Option<usize> {
        if self.has_one_step_scores() {
            Some(TwoStep::<f64, OneStep<'_, f64>>::scratch_len(grid) + self.scratch_len(grid))
        } else {
            None
        }
    }

    /// A [`TwoStep`] lookahead over the heuristic (infotaxis or space-aware infotaxis), over
    /// `lik` (with its log plane) and `scratch` of at least [`Self::two_step_scratch_len`].
    pub fn instantiate_two_step<'a, T: Real, R: RngCore>(
        self,
        lik: Likelihood<'a, T>,
        scratch: &'a mut [T],
    ) -> Result<AnyPolicy<'a, T, R>, PolicyError> {
        let needed = self
            .two_step_scratch_len(lik.grid())
            .ok_or(PolicyError::NoOneStepScores)?;
        super::check_scratch(scratch, needed)?;
        let (successor, own) = scratch.split_at_mut(lik.grid().cells());
        let one_step = match self {
            Heuristic::Infotaxis => OneStep::Infotaxis(Infotaxis::new(lik, own)?),
            Heuristic::SpaceAwareInfotaxis => {
                OneStep::SpaceAwareInfotaxis(SpaceAwareInfotaxis::new(lik, own)?)
            }
            _ => return Err(PolicyError::NoOneStepScores),
        };
        Ok(AnyPolicy::TwoStep(TwoStep::new(one_step, lik, successor)?))
    }
}

impl<'a, T: Real, R: RngCore> AnyPolicy<'a, T, R> {
    /// A [`TwoStep`] lookahead over the feature network in `file`, deciding with `lik` (built
    /// for the file's case, with its log plane), `scratch` of at least
    /// [`TwoStep::scratch_len`] elements for the successor and `scratch_f32` of at least
    /// [`FeatureNetwork::scratch_len`] for the network. Any other kind of file is refused with
    /// [`PolicyError::NoOneStepScores`].
    pub fn two_step_from_file(
        file: &PolicyFile<'a>,
        lik: Likelihood<'a, T>,
        scratch: &'a mut [T],
        scratch_f32: &'a mut [f32],
    ) -> Result<Self, PolicyError> {
        if file.feature_network().is_err() {
            return Err(PolicyError::NoOneStepScores);
        }
        let network = FeatureNetwork::new(file, lik, scratch_f32)?;
        Ok(AnyPolicy::TwoStep(TwoStep::new(
            OneStep::Features(network),
            lik,
            scratch,
        )?))
    }

    /// The policy in `file`, deciding with `lik` (built for the file's case) and `scratch` of
    /// at least [`FilePolicy::scratch_len`].
    pub fn from_file(
        file: &PolicyFile<'a>,
        lik: Likelihood<'a, T>,
        scratch: &'a mut [f32],
    ) -> Result<Self, PolicyError> {
        FilePolicy::new(file, lik, scratch).map(AnyPolicy::File)
    }
}

impl<T: Real, R: RngCore> Policy<T> for AnyPolicy<'_, T, R> {
    fn choose(&mut self, belief: &Belief<'_, T>) -> Result<Action, PolicyError> {
        match self {
            AnyPolicy::Infotaxis(p) => p.choose(belief),
            AnyPolicy::SpaceAwareInfotaxis(p) => p.choose(belief),
            AnyPolicy::Greedy(p) => p.choose(belief),
            AnyPolicy::MeanDistance(p) => p.choose(belief),
            AnyPolicy::MostLikelyState(p) => p.choose(belief),
            AnyPolicy::RandomWalk(p) => p.choose(belief),
            AnyPolicy::File(p) => p.choose(belief),
            AnyPolicy::TwoStep(p) => p.choose(belief),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::case::NamedCase;
    use crate::prior;

    use crate::policy::ZeroRng as Zero;

    #[test]
    fn every_heuristic_decides_as_its_own_type() {
        let case = NamedCase::Isotropic7x7.case();
        let n = Likelihood::<f64>::table_len(&case);
        let (mut table, mut logs) = (std::vec![0.0; n], std::vec![0.0; n]);
        let lik = Likelihood::build_with_log(&case, &mut table, &mut logs).unwrap();
        let mut storage = std::vec![0.0; case.grid().cells()];
        let belief = prior::initial_belief(&case, &lik, 1, &mut storage).unwrap();
        for h in Heuristic::ALL {
            let mut scratch = std::vec![0.0; h.scratch_len(case.grid())];
            let mut any = h.instantiate(lik, &mut scratch, Zero).unwrap();
            let mut own_scratch = std::vec![0.0; case.grid().cells()];
            let expected = match h {
                Heuristic::Infotaxis => Infotaxis::new(lik, &mut own_scratch)
                    .unwrap()
                    .choose(&belief),
                Heuristic::SpaceAwareInfotaxis => SpaceAwareInfotaxis::new(lik, &mut own_scratch)
                    .unwrap()
                    .choose(&belief),
                Heuristic::Greedy => Greedy.choose(&belief),
                Heuristic::MeanDistance => MeanDistance.choose(&belief),
                Heuristic::MostLikelyState => MostLikelyState.choose(&belief),
                Heuristic::RandomWalk => RandomWalk::new(Zero).choose(&belief),
            };
            assert_eq!(any.choose(&belief), expected, "{h}");
        }
    }

    #[test]
    fn short_scratch_is_refused() {
        let case = NamedCase::Isotropic7x7.case();
        let n = Likelihood::<f64>::table_len(&case);
        let (mut table, mut logs) = (std::vec![0.0; n], std::vec![0.0; n]);
        let lik = Likelihood::build_with_log(&case, &mut table, &mut logs).unwrap();
        let mut scratch = std::vec![0.0; 3];
        assert!(matches!(
            Heuristic::Infotaxis.instantiate(lik, &mut scratch, Zero),
            Err(PolicyError::ScratchTooSmall { .. })
        ));
    }
}
