//! Belief features: a few numbers that summarise a belief as seen from the agent, the input of
//! a feature network ([`crate::policy::FeatureNetwork`]).
//!
//! A value network over the whole agent-centred belief has `(2nx-1)(2ny-1)` inputs, 13,041 on
//! the windy grids: its first layer alone is most of its size and of its training time. The
//! heuristics that work best decide from two numbers of each successor belief, its entropy
//! and its mean distance (space-aware infotaxis). The [`FeatureSet::Moments`] set extends them
//! with the moments that tell where the mass lies from the agent, up- or downwind. With
//! `d = s - c = (dx, dy)` the offset of a source cell `s` from the agent's cell `c` (`x` is the
//! wind axis), under a belief `b`:
//!
//! | # | feature |
//! |---|---|
//! | 0 | entropy `H(b) = -Σ b log2 b`, in bits |
//! | 1 | mean Manhattan distance `E|dx| + E|dy|` (`E|d|_1`, as space-aware infotaxis) |
//! | 2 | mean offset along the wind, `E dx` |
//! | 3 | mean offset across it, `|E dy|` (the windy cases are symmetric under `y → -y`) |
//! | 4 | `Var dx` |
//! | 5 | `Var dy` |
//! | 6 | the probability that the source is one move away, `Σ_{|d|_1 = 1} b` |
//! | 7 | space-aware infotaxis' value of `b`, `f(E|d|_1 + 2^(H - 1) - 1/2)` |
//!
//! [`FeatureSet::WeightedMoments`] is the same set with `x_7` space-aware infotaxis' value
//! under other [`SpaceAwareWeights`] (distances upwind, downwind and across weighed apart, the
//! entropy's weight and the offset), which the file carries.
//!
//! The last makes the heuristic one of the networks the set can express: space-aware infotaxis
//! is the one-step lookahead on that value, so a network `V = a·x_7 + c` decides nearly as it
//! does, and training starts from a function class that holds the heuristic. Every feature is invariant under the `y`-flip. A decision needs them for every successor
//! `b'_{m,h} ∝ b · Pr(h | ·; c_m)`: [`successor_features`] computes them from `b` and the
//! likelihood rows in one pass per hit value, without writing the successor out. The
//! trainer fits on features computed here, the same numbers the runtime decides with.

use crate::belief::{Belief, BeliefError, PROBABILITY_FLOOR};
use crate::grid::{Action, Cell};
use crate::model::{Likelihood, MAX_HIT_VALUES};
use crate::policy::{SpaceAwareWeights, space_aware_value};
use crate::real::Real;
use serde::{Deserialize, Serialize};

/// The most features any set has.
pub const MAX_FEATURES: usize = 8;

/// Where the entropy is in the moments set: infotaxis decides by the one-step lookahead on it.
pub const ENTROPY: usize = 0;
/// Where space-aware infotaxis' value is in the moments set: that heuristic decides by the
/// one-step lookahead on it.
pub const SPACE_AWARE_VALUE: usize = 7;

/// One belief's features (entries past the set's [`FeatureSet::len`] are 0).
pub type Features = [f32; MAX_FEATURES];

/// Which features a feature network reads, in which order.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum FeatureSet {
    /// Entropy, mean distance, the first and second moments of the offset, and the
    /// probability one move away (the table of the module docs).
    Moments,
    /// The moments with `x_7` the generalised space-aware value under these weights (a
    /// later variant: files of the moments set encode as before).
    WeightedMoments(SpaceAwareWeights),
}

impl FeatureSet {
    /// Number of features.
    pub const fn len(self) -> usize {
        match self {
            FeatureSet::Moments | FeatureSet::WeightedMoments(_) => 8,
        }
    }

    /// Always false: a set has at least one feature.
    pub const fn is_empty(self) -> bool {
        false
    }

    /// The stable name (`moments`, `weighted-moments`).
    pub const fn name(self) -> &'static str {
        match self {
            FeatureSet::Moments => "moments",
            FeatureSet::WeightedMoments(_) => "weighted-moments",
        }
    }

    /// The set with this stable name, for a set without parameters.
    pub fn from_name(name: &str) -> Option<FeatureSet> {
        (name == "moments").then_some(FeatureSet::Moments)
    }

    /// The weights of `x_7`: the paper's for [`FeatureSet::Moments`].
    pub const fn space_aware_weights(self) -> SpaceAwareWeights {
        match self {
            FeatureSet::Moments => SpaceAwareWeights::PAPER,
            FeatureSet::WeightedMoments(w) => w,
        }
    }

    /// Why the set's parameters cannot make features, if they cannot
    /// ([`SpaceAwareWeights::check`]).
    pub fn check(self) -> Result<(), &'static str> {
        match self {
            FeatureSet::Moments => Ok(()),
            FeatureSet::WeightedMoments(w) => w.check(),
        }
    }
}

/// The features of the successors of one move.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SuccessorFeatures<T: Real> {
    /// `b(c)`: the probability that the move finds the source.
    pub p_end: T,
    /// Number of hit values (entries used below).
    pub hit_values: usize,
    /// `Σ_s b(s) Pr(h | s; c)`: the probability of not finding the source and observing `h`.
    pub joint: [T; MAX_HIT_VALUES],
    /// The features of `b'_h`; all 0 for a branch of probability at most `1e-10`.
    pub features: [Features; MAX_HIT_VALUES],
}

/// The sums one pass accumulates for a (possibly unnormalised) distribution `w(s)`.
#[derive(Clone, Copy, Debug)]
struct Sums<T: Real> {
    /// `Σ w`.
    mass: T,
    /// `Σ w ln w` (terms with `w = 0` left out).
    w_log_w: T,
    /// `Σ w dx`, `Σ w dy`.
    first: (T, T),
    /// `Σ w dx²`, `Σ w dy²`.
    second: (T, T),
    /// `Σ w (|dx| + |dy|)`.
    manhattan: T,
    /// `Σ w |dx|` over the cells upwind (`dx < 0`) and downwind (`dx > 0`), `Σ w |dy|`.
    upwind: T,
    downwind: T,
    across: T,
}

/// The sums of `w(s) = b(s) l(s)` over the grid, `l` and `ln l` from `rows(sx)` (the
/// likelihood rows of one hit value, or `None` for `l = 1`, the belief itself), `log_b` being
/// `ln b` in `f32`.
///
/// Each grid row sums its `y` terms; its `x` terms follow from the row's mass, `dx` being the
/// same along it.
#[inline]
fn sums<'t, T: Real + 't>(
    b: &[T],
    log_b: &[f32],
    ny: usize,
    cell: Cell,
    mut rows: impl FnMut(usize) -> Option<(&'t [T], &'t [T])>,
) -> Sums<T> {
    let (cx, cy) = (i32::from(cell.x), i32::from(cell.y));
    let mut total = Sums {
        mass: T::ZERO,
        w_log_w: T::ZERO,
        first: (T::ZERO, T::ZERO),
        second: (T::ZERO, T::ZERO),
        manhattan: T::ZERO,
        upwind: T::ZERO,
        downwind: T::ZERO,
        across: T::ZERO,
    };
    for (sx, (b_row, lb_row)) in b.chunks_exact(ny).zip(log_b.chunks_exact(ny)).enumerate() {
        let (mut mass, mut w_log_w, mut y1, mut y2, mut y_abs) =
            (T::ZERO, T::ZERO, T::ZERO, T::ZERO, T::ZERO);
        let mut add = |sy: usize, w: T, ln_w: T| {
            let dy = T::from_f32((sy as i32 - cy) as f32);
            mass += w;
            // `w = 0` has `ln w = -inf` (or a table's floor): left out.
            w_log_w += (w * ln_w).keep_if(w > T::ZERO);
            y1 += w * dy;
            y2 += w * dy * dy;
            y_abs += w * dy.abs();
        };
        match rows(sx) {
            Some((l_row, ll_row)) => {
                for (sy, (((&b, &lb), &l), &ll)) in
                    b_row.iter().zip(lb_row).zip(l_row).zip(ll_row).enumerate()
                {
                    add(sy, b * l, T::from_f32(lb) + ll);
                }
            }
            None => {
                for (sy, (&b, &lb)) in b_row.iter().zip(lb_row).enumerate() {
                    add(sy, b, T::from_f32(lb));
                }
            }
        }
        let dx = T::from_f32((sx as i32 - cx) as f32);
        total.mass += mass;
        total.w_log_w += w_log_w;
        total.first.0 += dx * mass;
        total.first.1 += y1;
        total.second.0 += dx * dx * mass;
        total.second.1 += y2;
        total.manhattan += dx.abs() * mass + y_abs;
        if dx < T::ZERO {
            total.upwind += dx.abs() * mass;
        } else {
            total.downwind += dx * mass;
        }
        total.across += y_abs;
    }
    total
}

/// The features of `w / Σ w` in `set` from its sums and its mass one move away.
fn finish<T: Real>(s: &Sums<T>, adjacent: T, set: FeatureSet) -> Features {
    let z = s.mass;
    let entropy = (z.ln() - s.w_log_w / z) / T::from_f64(core::f64::consts::LN_2);
    let (mx, my) = (s.first.0 / z, s.first.1 / z);
    let var = |second: T, mean: T| {
        let v = second / z - mean * mean;
        // Rounding may leave a zero variance slightly negative.
        if v > T::ZERO { v } else { T::ZERO }
    };
    let mut f = [0.0f32; MAX_FEATURES];
    f[ENTROPY] = entropy.to_f32();
    f[1] = (s.manhattan / z).to_f32();
    f[2] = mx.to_f32();
    f[3] = my.abs().to_f32();
    f[4] = var(s.second.0, mx).to_f32();
    f[5] = var(s.second.1, my).to_f32();
    f[6] = (adjacent / z).to_f32();
    f[SPACE_AWARE_VALUE] = match set {
        // The paper's value from the total distance, as the heuristic sums it.
        FeatureSet::Moments => space_aware_value(s.manhattan / z, entropy),
        FeatureSet::WeightedMoments(w) => {
            w.value(s.upwind / z, s.downwind / z, s.across / z, entropy)
        }
    }
    .to_f32();
    f
}

/// Writes `ln b` (0 where `b = 0`) in `f32` into `out`: the per-decision input of
/// [`successor_features`] and [`belief_features`].
pub fn log_into<T: Real>(belief: &Belief<'_, T>, out: &mut [f32]) -> Result<(), BeliefError> {
    let p = belief.probabilities();
    let given = out.len();
    let out = out.get_mut(..p.len()).ok_or(BeliefError::StorageTooSmall {
        needed: p.len(),
        given,
    })?;
    for (o, &v) in out.iter_mut().zip(p) {
        let ln = v.ln_positive();
        *o = if v > T::ZERO { ln.to_f32() } else { 0.0 };
    }
    Ok(())
}

fn check_log(belief: &Belief<'_, impl Real>, log_b: &[f32]) -> Result<(), BeliefError> {
    let cells = belief.grid().cells();
    if log_b.len() < cells {
        return Err(BeliefError::StorageTooSmall {
            needed: cells,
            given: log_b.len(),
        });
    }
    Ok(())
}

/// The features in `set` of `belief` seen from its agent, `log_b` from [`log_into`].
pub fn belief_features<T: Real>(
    belief: &Belief<'_, T>,
    log_b: &[f32],
    set: FeatureSet,
) -> Result<Features, BeliefError> {
    check_log(belief, log_b)?;
    let grid = belief.grid();
    let b = belief.probabilities();
    let agent = belief.agent();
    let s = sums(b, log_b, usize::from(grid.ny()), agent, |_| None);
    let adjacent = Action::ALL
        .into_iter()
        .filter_map(|a| grid.step(agent, a))
        .fold(T::ZERO, |sum, n| sum + b[grid.index(n)]);
    // Not `<= 0`: a NaN mass is refused too.
    if s.mass.partial_cmp(&T::ZERO) != Some(core::cmp::Ordering::Greater) {
        return Err(BeliefError::NonFinite);
    }
    Ok(finish(&s, adjacent, set))
}

/// The features in `set` of every successor of a move to `cell`, `log_b` from [`log_into`];
/// `lik` needs its log plane.
pub fn successor_features<T: Real>(
    belief: &Belief<'_, T>,
    lik: &Likelihood<'_, T>,
    cell: Cell,
    log_b: &[f32],
    set: FeatureSet,
) -> Result<SuccessorFeatures<T>, BeliefError> {
    let grid = belief.grid();
    if lik.grid() != grid {
        return Err(BeliefError::GridMismatch);
    }
    if !grid.contains(cell) {
        return Err(BeliefError::CellOffGrid);
    }
    if !lik.has_log() {
        return Err(BeliefError::MissingLogTable);
    }
    check_log(belief, log_b)?;
    let ny = usize::from(grid.ny());
    let b = belief.probabilities();
    let (table, log_table) = lik.tables();
    let stride = lik.row_stride();
    let floor = T::from_f64(PROBABILITY_FLOOR);
    let mut out = SuccessorFeatures {
        p_end: b[grid.index(cell)],
        hit_values: lik.hit_values(),
        joint: [T::ZERO; MAX_HIT_VALUES],
        features: [[0.0; MAX_FEATURES]; MAX_HIT_VALUES],
    };
    for h in 0..lik.hit_values() {
        let origin = lik.row_origin(h, cell);
        // The rows are in the table for a likelihood of this grid; were one not, it would
        // contribute nothing (an empty row), never a likelihood of 1.
        let s = sums(b, log_b, ny, cell, |sx| {
            let start = origin + stride * sx;
            let l = table.get(start..start + ny).unwrap_or(&[]);
            let ll = log_table.get(start..start + ny).unwrap_or(&[]);
            Some((l, ll))
        });
        let adjacent = Action::ALL
            .into_iter()
            .filter_map(|a| grid.step(cell, a))
            .fold(T::ZERO, |sum, n| {
                let at = origin + stride * usize::from(n.x) + usize::from(n.y);
                sum + b[grid.index(n)] * table.get(at).copied().unwrap_or(T::ZERO)
            });
        if !s.mass.is_finite() {
            return Err(BeliefError::NonFinite);
        }
        out.joint[h] = s.mass;
        if s.mass > floor {
            out.features[h] = finish(&s, adjacent, set);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::case::NamedCase;
    use crate::prior;

    /// The features of `w` in `set` computed cell by cell from their definitions.
    fn direct(grid: crate::grid::Grid, w: &[f64], c: Cell, set: FeatureSet) -> [f64; MAX_FEATURES] {
        let z: f64 = w.iter().sum();
        let mut f = [0.0; MAX_FEATURES];
        let (mut mx, mut my, mut mxx, mut myy) = (0.0, 0.0, 0.0, 0.0);
        let (mut upwind, mut downwind, mut across) = (0.0, 0.0, 0.0);
        for (i, &v) in w.iter().enumerate() {
            let p = v / z;
            let s = grid.cell(i);
            let (dx, dy) = (
                f64::from(s.x) - f64::from(c.x),
                f64::from(s.y) - f64::from(c.y),
            );
            if p > 0.0 {
                f[0] -= p * p.log2();
            }
            f[1] += p * (dx.abs() + dy.abs());
            if dx < 0.0 {
                upwind += p * -dx;
            } else {
                downwind += p * dx;
            }
            across += p * dy.abs();
            mx += p * dx;
            my += p * dy;
            mxx += p * dx * dx;
            myy += p * dy * dy;
            if dx.abs() + dy.abs() == 1.0 {
                f[6] += p;
            }
        }
        f[2] = mx;
        f[3] = my.abs();
        f[4] = mxx - mx * mx;
        f[5] = myy - my * my;
        let k = set.space_aware_weights();
        let (wu, wd, a, offset) = (
            f64::from(k.upwind),
            f64::from(k.downwind),
            f64::from(k.entropy),
            f64::from(k.offset),
        );
        f[7] = (wu * upwind + wd * downwind + across + a * (f[0] - 1.0).exp2() + offset).log2();
        f
    }

    /// Weights far from the paper's, every one of them in play.
    const WEIGHTED: FeatureSet = FeatureSet::WeightedMoments(SpaceAwareWeights {
        upwind: 1.5,
        downwind: 0.75,
        entropy: 0.5,
        offset: 0.25,
    });

    #[test]
    fn features_are_their_definitions() {
        let case = NamedCase::Windy21x11.case();
        let grid = case.grid();
        let n = Likelihood::<f64>::table_len(&case);
        let (mut table, mut logs) = (std::vec![0.0; n], std::vec![0.0; n]);
        let lik = Likelihood::build_with_log(&case, &mut table, &mut logs).unwrap();
        let mut storage = std::vec![0.0; grid.cells()];
        let mut belief = prior::initial_belief(&case, &lik, 1, &mut storage).unwrap();
        belief.observe(&lik, Cell::new(14, 5), 0).unwrap();
        belief.observe(&lik, Cell::new(14, 4), 1).unwrap();
        let mut log_b = std::vec![0.0f32; grid.cells()];
        log_into(&belief, &mut log_b).unwrap();
        let close = |got: &Features, want: &[f64; MAX_FEATURES]| {
            for (k, (&g, &w)) in got.iter().zip(want).enumerate() {
                assert!(
                    (f64::from(g) - w).abs() <= 1e-5 * w.abs().max(1.0),
                    "feature {k}: {g} against {w}"
                );
            }
        };
        for set in [FeatureSet::Moments, WEIGHTED] {
            let own = belief_features(&belief, &log_b, set).unwrap();
            close(
                &own,
                &direct(grid, belief.probabilities(), belief.agent(), set),
            );
            for cell in [Cell::new(13, 4), Cell::new(14, 3), Cell::new(0, 0)] {
                let succ = successor_features(&belief, &lik, cell, &log_b, set).unwrap();
                assert_eq!(succ.hit_values, 2);
                let joint = belief.joint_probabilities(&lik, cell).unwrap();
                for (h, &z) in joint.iter().enumerate().take(2) {
                    let w: std::vec::Vec<f64> = belief
                        .probabilities()
                        .iter()
                        .enumerate()
                        .map(|(i, &b)| b * lik.get(h, cell, grid.cell(i)).unwrap())
                        .collect();
                    assert!((succ.joint[h] - z).abs() <= 1e-15);
                    close(&succ.features[h], &direct(grid, &w, cell, set));
                }
            }
        }
        // The paper's weights give the moments set's features; other weights change x_7 only.
        let paper = FeatureSet::WeightedMoments(SpaceAwareWeights::PAPER);
        let moments = belief_features(&belief, &log_b, FeatureSet::Moments).unwrap();
        let same = belief_features(&belief, &log_b, paper).unwrap();
        let other = belief_features(&belief, &log_b, WEIGHTED).unwrap();
        close(&same, &moments.map(f64::from));
        assert_eq!(other[..SPACE_AWARE_VALUE], moments[..SPACE_AWARE_VALUE]);
        assert!((other[SPACE_AWARE_VALUE] - moments[SPACE_AWARE_VALUE]).abs() > 1e-2);
    }

    #[test]
    fn weights_that_cannot_make_a_value_are_refused() {
        assert_eq!(FeatureSet::Moments.check(), Ok(()));
        assert_eq!(WEIGHTED.check(), Ok(()));
        let bad = |change: fn(&mut SpaceAwareWeights)| {
            let mut w = SpaceAwareWeights::PAPER;
            change(&mut w);
            FeatureSet::WeightedMoments(w).check()
        };
        assert!(bad(|w| w.upwind = 0.0).is_err());
        assert!(bad(|w| w.downwind = -1.0).is_err());
        assert!(bad(|w| w.entropy = f32::NAN).is_err());
        assert!(bad(|w| w.upwind = 2e3).is_err());
        assert!(bad(|w| w.offset = f32::INFINITY).is_err());
        assert!(bad(|w| w.offset = f32::NAN).is_err());
        assert_eq!(bad(|w| w.offset = -999.0), Ok(()));
    }

    #[test]
    fn features_in_f32_match_f64() {
        let case = NamedCase::Windy21x11.case();
        let grid = case.grid();
        let n = Likelihood::<f64>::table_len(&case);
        let (mut t64, mut l64) = (std::vec![0.0f64; n], std::vec![0.0f64; n]);
        let (mut t32, mut l32) = (std::vec![0.0f32; n], std::vec![0.0f32; n]);
        let lik64 = Likelihood::build_with_log(&case, &mut t64, &mut l64).unwrap();
        let lik32 = Likelihood::build_with_log(&case, &mut t32, &mut l32).unwrap();
        let mut s64 = std::vec![0.0f64; grid.cells()];
        let mut s32 = std::vec![0.0f32; grid.cells()];
        let b64 = prior::initial_belief(&case, &lik64, 1, &mut s64).unwrap();
        let b32 = prior::initial_belief(&case, &lik32, 1, &mut s32).unwrap();
        let (mut lb64, mut lb32) = (
            std::vec![0.0f32; grid.cells()],
            std::vec![0.0f32; grid.cells()],
        );
        log_into(&b64, &mut lb64).unwrap();
        log_into(&b32, &mut lb32).unwrap();
        let cell = Cell::new(15, 5);
        let f64s = successor_features(&b64, &lik64, cell, &lb64, FeatureSet::Moments).unwrap();
        let f32s = successor_features(&b32, &lik32, cell, &lb32, FeatureSet::Moments).unwrap();
        for h in 0..2 {
            for k in 0..FeatureSet::Moments.len() {
                let (a, b) = (f64s.features[h][k], f32s.features[h][k]);
                assert!((a - b).abs() <= 1e-4 * a.abs().max(1.0), "{h} {k}: {a} {b}");
            }
        }
    }

    #[test]
    fn bad_inputs_are_refused() {
        let case = NamedCase::Windy21x11.case();
        let grid = case.grid();
        let n = Likelihood::<f64>::table_len(&case);
        let mut table = std::vec![0.0; n];
        let lik = Likelihood::build(&case, &mut table).unwrap();
        let mut storage = std::vec![0.0; grid.cells()];
        let belief = prior::initial_belief(&case, &lik, 1, &mut storage).unwrap();
        let mut log_b = std::vec![0.0f32; grid.cells()];
        assert!(log_into(&belief, &mut log_b[..3]).is_err());
        log_into(&belief, &mut log_b).unwrap();
        assert_eq!(
            successor_features(&belief, &lik, Cell::new(1, 1), &log_b, FeatureSet::Moments),
            Err(BeliefError::MissingLogTable)
        );
        assert!(belief_features(&belief, &log_b[..5], FeatureSet::Moments).is_err());
    }
}
