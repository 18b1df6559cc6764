//! Infotaxis (Vergassola, Villermaux & Shraiman, 2007) and space-aware infotaxis (Loisy &
//! Eloy, 2022).
//!
//! For a move to cell `c` with `p_end = b(c)` and successor beliefs `b'_h`:
//! - infotaxis minimises the expected entropy `(1 - p_end) Σ_h Pr(h) H(b'_h)` (the found
//!   branch has entropy 0); its score is reported minus the current entropy, as the reference;
//! - space-aware infotaxis minimises `Σ_h (1 - p_end) Pr(h) f(D_h + 2^(H_h - 1) - 1/2)` with
//!   `D_h` the mean Manhattan distance from `c` under `b'_h`, `f = log2` where its argument is
//!   positive and the identity otherwise.
//!
//! A move with `p_end > 1 - 1e-10` scores `-1e-10` (minus the current entropy for infotaxis),
//! which makes it the choice. Scratch: `grid.cells()` elements holding `ln b` for one decision.

use super::{ActionScores, Policy, PolicyError, check_scratch, first_minimum, legal_moves};
use crate::belief::{Belief, BeliefError, MOVES, PROBABILITY_FLOOR, Successors};
use crate::grid::{Action, Cell, Grid};
use crate::model::Likelihood;
use crate::real::Real;
use serde::{Deserialize, Serialize};

/// Space-aware infotaxis' value of a belief of mean distance `d` from the agent and entropy
/// `h` bits: `f(d + 2^(h - 1) - 1/2)`, `f = log2` where its argument is positive and the
/// identity otherwise (0 for a found source, where both are 0).
#[inline]
pub fn space_aware_value<T: Real>(d: T, h: T) -> T {
    log2_where_positive(d + (h - T::ONE).exp2() - T::from_f64(0.5))
}

/// Space-aware infotaxis' `f`: `log2` where its argument is positive, the identity otherwise.
#[inline]
fn log2_where_positive<T: Real>(value: T) -> T {
    if value > T::ZERO {
        value.ln() / T::from_f64(core::f64::consts::LN_2)
    } else {
        value
    }
}

/// The weights of a generalised space-aware infotaxis value,
/// `f(w_u D_u + w_d D_d + D_y + a 2^(H - 1) + c)`, `f` as in [`space_aware_value`]: `D_u` and
/// `D_d` are the expected `|dx|` over the source cells upwind (lower `x`, where the windy
/// cases' wind comes from) and downwind of the agent, `D_y` the expected `|dy|`, so that
/// `D_u + D_d + D_y` is the mean Manhattan distance `D`. [`SpaceAwareWeights::PAPER`] is the
/// paper's heuristic; a wind that makes an upwind cell costlier to rule out than a crosswind
/// one is what `w_u`, `w_d` can express, and `a` trades the information still missing
/// against the distance.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct SpaceAwareWeights {
    /// `w_u`, the weight of the distance upwind.
    pub upwind: f32,
    /// `w_d`, the weight of the distance downwind.
    pub downwind: f32,
    /// `a`, the weight of `2^(H - 1)`.
    pub entropy: f32,
    /// `c`, added inside `f` (the paper's is -1/2).
    pub offset: f32,
}

impl SpaceAwareWeights {
    /// Space-aware infotaxis as published: `f(D + 2^(H - 1) - 1/2)`.
    pub const PAPER: SpaceAwareWeights = SpaceAwareWeights {
        upwind: 1.0,
        downwind: 1.0,
        entropy: 1.0,
        offset: -0.5,
    };

    /// The largest weight (and offset magnitude) a file may hold: far past any that decides
    /// differently from a smaller one, and small enough that no sum overflows `f32`.
    pub const MAX: f32 = 1.0e3;

    /// Why these weights cannot make a value, if they cannot: every weight must be positive
    /// and the offset finite, all within [`Self::MAX`].
    pub fn check(&self) -> Result<(), &'static str> {
        let weight = |w: f32| w > 0.0 && w <= Self::MAX;
        if !(weight(self.upwind) && weight(self.downwind) && weight(self.entropy)) {
            return Err("a distance or entropy weight is not in (0, 1000]");
        }
        // NaN is not within any bound.
        if !self.offset.is_finite() || self.offset.abs() > Self::MAX {
            return Err("the offset is not within [-1000, 1000]");
        }
        Ok(())
    }

    /// The value of a belief with mean distances `upwind`, `downwind`, `across` (see the type)
    /// and entropy `h` bits.
    #[inline]
    pub fn value<T: Real>(&self, upwind: T, downwind: T, across: T, h: T) -> T {
        log2_where_positive(
            T::from_f32(self.upwind) * upwind
                + T::from_f32(self.downwind) * downwind
                + across
                + T::from_f32(self.entropy) * (h - T::ONE).exp2()
                + T::from_f32(self.offset),
        )
    }
}

/// Shared state of the two entropy-based heuristics: the tables and the `ln b` scratch.
#[derive(Debug)]
struct EntropyKernel<'a, T: Real> {
    lik: Likelihood<'a, T>,
    log_b: &'a mut [T],
}

impl<'a, T: Real> EntropyKernel<'a, T> {
    fn new(lik: Likelihood<'a, T>, scratch: &'a mut [T]) -> Result<Self, PolicyError> {
        if !lik.has_log() {
            return Err(PolicyError::Belief(BeliefError::MissingLogTable));
        }
        check_scratch(scratch, lik.grid().cells())?;
        Ok(EntropyKernel {
            lik,
            log_b: scratch,
        })
    }

    /// `ln b` into scratch (where [`Belief::successors_of_moves`] reads it, or everywhere for
    /// `every_cell`); returns the current entropy in bits (same floor as the belief's).
    fn prepare(&mut self, belief: &Belief<'_, T>, every_cell: bool) -> Result<T, PolicyError> {
        if every_cell {
            belief.log_into(self.log_b)?;
        } else {
            belief.log_into_live(self.log_b)?;
        }
        let floor = T::from_f64(PROBABILITY_FLOOR);
        // Lanes, as in the belief's kernels: one running sum would be bound by an add's latency.
        let mut lanes = [T::ZERO; 8];
        let cells = belief.probabilities();
        let body = cells.len() - cells.len() % lanes.len();
        for (b, lb) in cells[..body]
            .chunks_exact(lanes.len())
            .zip(self.log_b[..body].chunks_exact(lanes.len()))
        {
            for (j, lane) in lanes.iter_mut().enumerate() {
                *lane += (b[j] * lb[j]).keep_if(b[j] > floor);
            }
        }
        let mut sum = T::ZERO;
        for (&b, &lb) in cells[body..].iter().zip(&self.log_b[body..]) {
            sum += (b * lb).keep_if(b > floor);
        }
        let sum = lanes.iter().fold(sum, |acc, &lane| acc + lane);
        Ok(-sum / T::from_f64(core::f64::consts::LN_2))
    }

    /// The score of each legal move, from the successors of that move.
    fn scores(
        &mut self,
        belief: &Belief<'_, T>,
        with_distance: bool,
        score: impl Fn(&Successors<T>) -> T,
    ) -> Result<(ActionScores<T>, T), PolicyError> {
        let entropy = self.prepare(belief, false)?;
        let (lik, log_b) = (self.lik, &*self.log_b);
        let certain = -T::from_f64(PROBABILITY_FLOOR);
        let scores = each_legal_move(belief, certain, |cells| {
            let successors = belief.successors_of_moves(&lik, cells, log_b, with_distance)?;
            Ok(successors.map(|s| s.map(|s| score(&s))))
        })?;
        Ok((scores, entropy))
    }

    /// Infotaxis' score of each legal move from [`Belief::entropy_changes_of_moves`], with
    /// the shortcut of [`Self::scores`] for a move onto all the remaining mass. The current
    /// entropy (and with it `ln b`) is computed only for that shortcut, which scores a move
    /// by it.
    fn entropy_changes(&mut self, belief: &Belief<'_, T>) -> Result<ActionScores<T>, PolicyError> {
        let any_certain = legal_moves(belief.grid(), belief.agent())
            .iter()
            .flatten()
            .any(|&cell| is_certain(belief.p_end(cell)));
        let certain = if any_certain {
            -T::from_f64(PROBABILITY_FLOOR) - self.prepare(belief, true)?
        } else {
            T::ZERO
        };
        let (lik, log_b) = (self.lik, &mut *self.log_b);
        each_legal_move(belief, certain, |cells| {
            Ok(belief.entropy_changes_of_moves(&lik, cells, log_b)?)
        })
    }
}

/// Whether a move that finds the source with probability `p_end` is certain to (`p_end > 1 -
/// 1e-10`): the heuristics score it `certain`, the best there is.
#[inline]
fn is_certain<T: Real>(p_end: T) -> bool {
    // In f32, 1 - 1e-10 rounds to 1: a move onto all the remaining mass (p_end = 1) must
    // still count as certain.
    p_end > T::ONE - T::from_f64(PROBABILITY_FLOOR) || p_end == T::ONE
}

/// The score of each legal move: `certain` for a move onto all the remaining mass, which makes
/// it the choice, and `score_all`'s for the others, asked for all of them at once (the cells
/// it is not asked about are `None`).
fn each_legal_move<T: Real>(
    belief: &Belief<'_, T>,
    certain: T,
    score_all: impl FnOnce([Option<Cell>; MOVES]) -> Result<[Option<T>; MOVES], PolicyError>,
) -> Result<ActionScores<T>, PolicyError> {
    let mut scores = [None; MOVES];
    let mut asked = [None; MOVES];
    for ((slot, ask), cell) in scores
        .iter_mut()
        .zip(&mut asked)
        .zip(legal_moves(belief.grid(), belief.agent()))
    {
        let Some(cell) = cell else { continue };
        if is_certain(belief.p_end(cell)) {
            *slot = Some(certain);
        } else {
            *ask = Some(cell);
        }
    }
    for (slot, score) in scores.iter_mut().zip(score_all(asked)?) {
        if score.is_some() {
            *slot = score;
        }
    }
    Ok(scores)
}

/// Infotaxis: the move that minimises the expected entropy of the next belief.
#[derive(Debug)]
pub struct Infotaxis<'a, T: Real> {
    kernel: EntropyKernel<'a, T>,
}

impl<'a, T: Real> Infotaxis<'a, T> {
    /// Scratch elements a decision needs on `grid`.
    pub const fn scratch_len(grid: Grid) -> usize {
        grid.cells()
    }

    /// Infotaxis over `lik` (built with its log plane) with `scratch` for `ln b`.
    pub fn new(lik: Likelihood<'a, T>, scratch: &'a mut [T]) -> Result<Self, PolicyError> {
        Ok(Infotaxis {
            kernel: EntropyKernel::new(lik, scratch)?,
        })
    }

    /// Expected entropy after each legal move minus the current entropy, in bits.
    ///
    /// In `f64` summed as the reference sums it; in `f32` from
    /// [`Belief::entropy_changes_of_moves`] ([`Belief::entropy_change_bits`]' score in one
    /// pass without `ln b`), which resolves nearly uninformative moves (see
    /// [`Real::REFERENCE_SUMS`]).
    pub fn scores(&mut self, belief: &Belief<'_, T>) -> Result<ActionScores<T>, PolicyError> {
        if !T::REFERENCE_SUMS {
            return self.kernel.entropy_changes(belief);
        }
        let (mut scores, entropy) = self.kernel.scores(belief, false, |s| {
            let mut expected = T::ZERO;
            for h in 0..s.hit_values {
                expected += s.joint[h] * s.entropy_bits[h];
            }
            expected
        })?;
        for s in scores.iter_mut().flatten() {
            *s -= entropy;
        }
        Ok(scores)
    }
}

impl<T: Real> Policy<T> for Infotaxis<'_, T> {
    fn choose(&mut self, belief: &Belief<'_, T>) -> Result<Action, PolicyError> {
        first_minimum(&self.scores(belief)?)
    }
}

/// Space-aware infotaxis: entropy and distance combined into a proxy of the remaining time.
#[derive(Debug)]
pub struct SpaceAwareInfotaxis<'a, T: Real> {
    kernel: EntropyKernel<'a, T>,
}

impl<'a, T: Real> SpaceAwareInfotaxis<'a, T> {
    /// Scratch elements a decision needs on `grid`.
    pub const fn scratch_len(grid: Grid) -> usize {
        grid.cells()
    }

    /// Space-aware infotaxis over `lik` (built with its log plane) with `scratch` for `ln b`.
    pub fn new(lik: Likelihood<'a, T>, scratch: &'a mut [T]) -> Result<Self, PolicyError> {
        Ok(SpaceAwareInfotaxis {
            kernel: EntropyKernel::new(lik, scratch)?,
        })
    }

    /// The objective of each legal move (lower is better).
    pub fn scores(&mut self, belief: &Belief<'_, T>) -> Result<ActionScores<T>, PolicyError> {
        let (scores, _) = self.kernel.scores(belief, true, |s| {
            let mut expected = T::ZERO;
            for h in 0..s.hit_values {
                expected += s.joint[h] * space_aware_value(s.mean_distance[h], s.entropy_bits[h]);
            }
            expected
        })?;
        Ok(scores)
    }
}

impl<T: Real> Policy<T> for SpaceAwareInfotaxis<'_, T> {
    fn choose(&mut self, belief: &Belief<'_, T>) -> Result<Action, PolicyError> {
        first_minimum(&self.scores(belief)?)
    }
}
