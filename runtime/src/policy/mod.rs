//! Policies: a map from the belief to the next move, behind one [`Policy`] trait.
//!
//! Heuristics score each legal move (moves off the grid are excluded) and take the first
//! action whose score is within [`Real::tie_margin`] of the best, as the reference does.
//! Policies that need working memory take it from the caller at construction (`scratch_len`
//! says how much), so a decision never allocates.
//!
//! ```
//! use plume_runtime::{case::Preset, model::Likelihood, policy::{Infotaxis, Policy}, prior};
//! let case = Preset::IsotropicSmall.case();
//! let n = Likelihood::<f64>::table_len(&case);
//! let (mut table, mut logs) = (vec![0.0; n], vec![0.0; n]);
//! let lik = Likelihood::build_with_log(&case, &mut table, &mut logs).unwrap();
//! let mut storage = vec![0.0; case.grid().cells()];
//! let belief = prior::initial_belief(&case, &lik, 1, &mut storage).unwrap();
//! let mut scratch = vec![0.0; Infotaxis::<f64>::scratch_len(case.grid())];
//! let mut policy = Infotaxis::new(lik, &mut scratch).unwrap();
//! assert_eq!(policy.choose(&belief).unwrap().index(), 0);
//! ```

mod alpha;
mod any;
mod feature_net;
mod infotaxis;
mod simple;
mod two_step;
mod value_net;

pub use alpha::{ALPHA_TIE_TOLERANCE, AlphaVectors, BestVector};
pub use any::AnyPolicy;
pub use feature_net::FeatureNetwork;
pub use infotaxis::{Infotaxis, SpaceAwareInfotaxis, SpaceAwareWeights, space_aware_value};
pub use simple::{Greedy, MeanDistance, MostLikelyState, RandomWalk};
pub use two_step::{OneStep, OneStepScores, TwoStep};
pub use value_net::{VALUE_TIE_TOLERANCE, ValueNetwork};

use crate::belief::{Belief, BeliefError};
use crate::file::{FileError, PolicyFile, PolicySpec};
use crate::grid::{Action, Cell, Grid};
use crate::model::Likelihood;
use crate::real::Real;
use core::fmt;

/// Why a policy could not decide.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum PolicyError {
    /// The belief and the policy's tables disagree, or a belief computation failed.
    Belief(BeliefError),
    /// Scratch memory shorter than `scratch_len`.
    ScratchTooSmall {
        /// Elements needed.
        needed: usize,
        /// Elements given.
        given: usize,
    },
    /// Every move leaves the grid (cannot happen on a valid grid).
    NoLegalMove,
    /// The policy file does not fit (wrong kind, or made for another case).
    File(FileError),
    /// A value computed from the policy's weights is not finite (weights far out of range).
    NonFinite,
    /// A two-step lookahead was asked of a policy that does not score moves by the value of
    /// the next belief (only infotaxis, space-aware infotaxis and feature networks do).
    NoOneStepScores,
}

impl From<FileError> for PolicyError {
    fn from(e: FileError) -> Self {
        PolicyError::File(e)
    }
}

impl From<BeliefError> for PolicyError {
    fn from(e: BeliefError) -> Self {
        PolicyError::Belief(e)
    }
}

impl fmt::Display for PolicyError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PolicyError::Belief(e) => write!(f, "belief: {e}"),
            PolicyError::ScratchTooSmall { needed, given } => {
                write!(f, "policy scratch of {given} elements, {needed} needed")
            }
            PolicyError::NoLegalMove => f.write_str("no legal move"),
            PolicyError::File(e) => write!(f, "policy file: {e}"),
            PolicyError::NonFinite => f.write_str("policy value is not finite"),
            PolicyError::NoOneStepScores => f.write_str(
                "a two-step lookahead needs infotaxis, space-aware infotaxis or a feature network",
            ),
        }
    }
}

impl core::error::Error for PolicyError {}

/// A policy: chooses the next move from the current belief.
pub trait Policy<T: Real> {
    /// The move to make from `belief` (whose agent cell is the current position).
    fn choose(&mut self, belief: &Belief<'_, T>) -> Result<Action, PolicyError>;
}

/// A score per action; `None` for a move off the grid.
pub type ActionScores<T> = [Option<T>; 4];

/// The legal moves from `agent`: the cell each reaches, `None` off the grid.
pub fn legal_moves(grid: Grid, agent: Cell) -> [Option<Cell>; 4] {
    Action::ALL.map(|a| grid.step(agent, a))
}

/// The first action whose score is within [`Real::tie_margin`] of the minimum.
pub fn first_minimum<T: Real>(scores: &ActionScores<T>) -> Result<Action, PolicyError> {
    let best = scores
        .iter()
        .flatten()
        .copied()
        .fold(None, |acc: Option<T>, s| match acc {
            Some(m) if m <= s => Some(m),
            _ => Some(s),
        })
        .ok_or(PolicyError::NoLegalMove)?;
    let margin = T::tie_margin(best);
    Action::ALL
        .into_iter()
        .zip(scores.iter())
        .find(|(_, s)| s.is_some_and(|s| (s - best).abs() < margin))
        .map(|(a, _)| a)
        .ok_or(PolicyError::NoLegalMove)
}

/// The first action whose score is within `tolerance · max(1, |best|)` of the best (the
/// lowest, or the highest if `maximise`); scores are finite.
///
/// In the scores' own precision: an `f32` decision breaks its ties in `f32`, with no software
/// double precision on a single-precision FPU.
pub fn first_within<T: Real>(scores: &[T; 4], tolerance: T, maximise: bool) -> Action {
    let oriented = |s: T| if maximise { -s } else { s };
    let best = scores
        .iter()
        .map(|&s| oriented(s))
        .fold(None, |best: Option<T>, s| match best {
            Some(b) if b <= s => Some(b),
            _ => Some(s),
        })
        .unwrap_or(T::ZERO);
    let magnitude = best.abs();
    let margin = tolerance
        * if magnitude > T::ONE {
            magnitude
        } else {
            T::ONE
        };
    Action::ALL
        .into_iter()
        .zip(scores)
        .find(|&(_, &s)| oriented(s) - best <= margin)
        .map_or(Action::XMinus, |(a, _)| a)
}

/// `f32` scratch elements a value network's decision needs, for `cells` grid cells,
/// `hit_values`, the averaging group's `copies` and the widest hidden layer: the successor
/// beliefs, two activation planes, the outputs and an `i8` layer's list of one row's
/// non-zero inputs. Saturates instead of overflowing (a
/// validated file's needs fit: hidden widths are at most [`crate::file::MAX_WIDTH`]).
pub const fn value_network_scratch_len(
    cells: usize,
    hit_values: usize,
    copies: usize,
    max_hidden_width: usize,
) -> usize {
    let batch = (4 * hit_values).saturating_mul(copies);
    let inputs = (4 * hit_values).saturating_mul(cells);
    let planes = batch.saturating_mul(max_hidden_width).saturating_mul(2);
    // An `i8` layer lists one row's non-zero inputs with their kernel rows: two per input.
    let widest = if cells > max_hidden_width {
        cells
    } else {
        max_hidden_width
    };
    let list = widest.saturating_mul(2);
    inputs
        .saturating_add(planes)
        .saturating_add(batch)
        .saturating_add(list)
}

/// `f32` scratch elements an alpha-vector decision needs on an `nx × ny` grid: the belief laid
/// out on the `nx` rows of the agent-centred layout that the grid covers (`nx · (2ny-1)`), and
/// with lookahead one such plane per `(move, hit)` successor; for a low-rank set of `rank`
/// basis vectors (`rank` 0: dense), each plane's `rank` projections too.
pub const fn alpha_scratch_len(
    nx: usize,
    ny: usize,
    hit_values: usize,
    lookahead: bool,
    rank: usize,
) -> usize {
    let plane = nx.saturating_mul(2 * ny - 1).saturating_add(rank);
    if lookahead {
        (4 * hit_values).saturating_mul(plane)
    } else {
        plane
    }
}

/// The policy a [`PolicyFile`] holds, whichever its kind.
// No heap to box the large variant into; a robot holds one policy.
#[allow(clippy::large_enum_variant)]
#[derive(Debug)]
pub enum FilePolicy<'a, T: Real> {
    /// A value network.
    Network(ValueNetwork<'a, T>),
    /// An alpha-vector set.
    Alpha(AlphaVectors<'a, T>),
    /// A feature network.
    Features(FeatureNetwork<'a, T>),
}

impl<'a, T: Real> FilePolicy<'a, T> {
    /// `f32` scratch elements the policy in `file` needs.
    pub fn scratch_len(file: &PolicyFile<'_>) -> usize {
        match file.header().policy {
            PolicySpec::ValueNetwork(_) => ValueNetwork::<T>::scratch_len(file),
            PolicySpec::AlphaVectors(_)
            | PolicySpec::LowRankAlphaVectors(_)
            | PolicySpec::LowRankAlphaVectorsI8(_) => AlphaVectors::<T>::scratch_len(file, None),
            PolicySpec::FeatureNetwork(_) => FeatureNetwork::<T>::scratch_len(file),
        }
        .unwrap_or(0)
    }

    /// The policy in `file`, deciding with `lik` (built for the file's case).
    pub fn new(
        file: &PolicyFile<'a>,
        lik: Likelihood<'a, T>,
        scratch: &'a mut [f32],
    ) -> Result<Self, PolicyError> {
        Ok(match file.header().policy {
            PolicySpec::ValueNetwork(_) => {
                FilePolicy::Network(ValueNetwork::new(file, lik, scratch)?)
            }
            PolicySpec::AlphaVectors(_)
            | PolicySpec::LowRankAlphaVectors(_)
            | PolicySpec::LowRankAlphaVectorsI8(_) => {
                FilePolicy::Alpha(AlphaVectors::new(file, lik, scratch, None)?)
            }
            PolicySpec::FeatureNetwork(_) => {
                FilePolicy::Features(FeatureNetwork::new(file, lik, scratch)?)
            }
        })
    }
}

impl<T: Real> FilePolicy<'_, T> {
    /// A value network's [`ValueNetwork::set_averaging`]; alpha vectors and feature networks
    /// have no averaging.
    pub fn set_averaging(&mut self, average: bool) {
        if let FilePolicy::Network(network) = self {
            network.set_averaging(average);
        }
    }
}

impl<T: Real> Policy<T> for FilePolicy<'_, T> {
    fn choose(&mut self, belief: &Belief<'_, T>) -> Result<Action, PolicyError> {
        match self {
            FilePolicy::Network(p) => p.choose(belief),
            FilePolicy::Alpha(p) => p.choose(belief),
            FilePolicy::Features(p) => p.choose(belief),
        }
    }
}

/// The belief must be over the grid the policy's likelihood was built for.
pub(crate) fn check_grid<T: Real>(
    belief: &Belief<'_, T>,
    lik: &Likelihood<'_, T>,
) -> Result<(), PolicyError> {
    if belief.grid() == lik.grid() {
        Ok(())
    } else {
        Err(PolicyError::Belief(BeliefError::GridMismatch))
    }
}

/// A generator that always draws 0, for tests (the random walk then takes its first legal
/// move; the other policies never draw).
#[cfg(test)]
pub(crate) struct ZeroRng;

#[cfg(test)]
impl rand_core::RngCore for ZeroRng {
    fn next_u32(&mut self) -> u32 {
        0
    }
    fn next_u64(&mut self) -> u64 {
        0
    }
    fn fill_bytes(&mut self, dest: &mut [u8]) {
        dest.fill(0);
    }
}

pub(crate) fn check_scratch<T>(scratch: &[T], needed: usize) -> Result<(), PolicyError> {
    if scratch.len() < needed {
        Err(PolicyError::ScratchTooSmall {
            needed,
            given: scratch.len(),
        })
    } else {
        Ok(())
    }
}

/// The heuristic policies by stable name, for configuration files and command lines.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Heuristic {
    /// [`Infotaxis`].
    Infotaxis,
    /// [`SpaceAwareInfotaxis`].
    SpaceAwareInfotaxis,
    /// [`Greedy`].
    Greedy,
    /// [`MeanDistance`].
    MeanDistance,
    /// [`MostLikelyState`].
    MostLikelyState,
    /// [`RandomWalk`].
    RandomWalk,
}

impl Heuristic {
    /// Every heuristic.
    pub const ALL: [Heuristic; 6] = [
        Heuristic::Infotaxis,
        Heuristic::SpaceAwareInfotaxis,
        Heuristic::Greedy,
        Heuristic::MeanDistance,
        Heuristic::MostLikelyState,
        Heuristic::RandomWalk,
    ];

    /// The stable name.
    pub const fn name(self) -> &'static str {
        match self {
            Heuristic::Infotaxis => "infotaxis",
            Heuristic::SpaceAwareInfotaxis => "space-aware-infotaxis",
            Heuristic::Greedy => "greedy",
            Heuristic::MeanDistance => "mean-distance",
            Heuristic::MostLikelyState => "most-likely-state",
            Heuristic::RandomWalk => "random-walk",
        }
    }

    /// The heuristic with this stable name.
    pub fn from_name(name: &str) -> Option<Heuristic> {
        Heuristic::ALL.into_iter().find(|h| h.name() == name)
    }

    /// True if the heuristic scores moves by the value of the next belief ([`OneStepScores`]), so
    /// that a [`TwoStep`] lookahead can extend it.
    pub const fn has_one_step_scores(self) -> bool {
        matches!(self, Heuristic::Infotaxis | Heuristic::SpaceAwareInfotaxis)
    }

    /// True if the policy needs the `ln Pr` likelihood plane and `grid.cells()` of scratch.
    pub const fn needs_log_table(self) -> bool {
        matches!(self, Heuristic::Infotaxis | Heuristic::SpaceAwareInfotaxis)
    }
}

impl fmt::Display for Heuristic {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}
