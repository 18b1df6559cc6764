//! Feature-network policy: a small dense ReLU network `V(x)` estimates the expected number of
//! steps left from the [`features`](crate::features) `x(b)` of belief `b`, and the agent takes
//! the move that minimises the one-step lookahead, as a value network does:
//!
//! `Q(a) = 1 + Σ_h P(a,h) V(x(b'_{a,h}))`, `P(a,h) = Σ_s b(s) Pr(h | s; agent_a)` floored at
//! `1e-10`.
//!
//! A move off the grid is not excluded (the agent stays), ties within
//! [`VALUE_TIE_TOLERANCE`] go to the first action, and the found branch has value 0, all as
//! for [`ValueNetwork`](super::ValueNetwork). The network sees `4·H` rows of a few features
//! instead of `4·H` beliefs: a decision costs about what space-aware infotaxis' does (one pass
//! over the belief per successor), whatever the network's width, and the file is kilobytes.
//!
//! Scratch (`f32`): `ln b` over the grid, the `4·H` feature rows, two activation planes and
//! the outputs ([`FeatureNetwork::scratch_len_for`]).

use super::value_net::dense_layer;
use super::{Policy, PolicyError, VALUE_TIE_TOLERANCE, check_grid, check_scratch};
use crate::belief::{Belief, BeliefError, PROBABILITY_FLOOR};
use crate::features::{self, FeatureSet, MAX_FEATURES};
use crate::file::{FileError, NetworkView, PolicyFile};
use crate::grid::Action;
use crate::model::{Likelihood, MAX_HIT_VALUES};
use crate::real::Real;

/// A feature-network policy over a validated [`PolicyFile`].
#[derive(Debug)]
pub struct FeatureNetwork<'a, T: Real> {
    net: NetworkView<'a>,
    features: FeatureSet,
    lik: Likelihood<'a, T>,
    scratch: &'a mut [f32],
    last_q: [T; 4],
}

impl<'a, T: Real> FeatureNetwork<'a, T> {
    /// `f32` scratch elements a decision needs, for `cells` grid cells, `hit_values` and the
    /// widest hidden layer. A `const fn`, so firmware can size a static buffer; saturates
    /// instead of overflowing.
    pub const fn scratch_len_for(
        cells: usize,
        hit_values: usize,
        max_hidden_width: usize,
    ) -> usize {
        let batch = 4 * hit_values;
        let rows = batch.saturating_mul(MAX_FEATURES);
        let planes = batch.saturating_mul(max_hidden_width).saturating_mul(2);
        cells
            .saturating_add(rows)
            .saturating_add(planes)
            .saturating_add(batch)
    }

    /// `f32` scratch elements the network in `file` needs.
    pub fn scratch_len(file: &PolicyFile<'_>) -> Result<usize, FileError> {
        let (_, net) = file.feature_network()?;
        let case = file.case();
        Ok(Self::scratch_len_for(
            case.grid().cells(),
            case.hit_values(),
            net.max_hidden_width(),
        ))
    }

    /// The policy of `file`, deciding with `lik` (built for the file's case, with its log
    /// plane) and `scratch` of at least [`Self::scratch_len`] elements.
    pub fn new(
        file: &PolicyFile<'a>,
        lik: Likelihood<'a, T>,
        scratch: &'a mut [f32],
    ) -> Result<Self, PolicyError> {
        let (features, net) = file.feature_network()?;
        let case = file.case();
        if lik.grid() != case.grid() || lik.hit_values() != case.hit_values() {
            return Err(PolicyError::File(FileError::CaseMismatch));
        }
        if !lik.has_log() {
            return Err(PolicyError::Belief(BeliefError::MissingLogTable));
        }
        check_scratch(scratch, Self::scratch_len(file)?)?;
        Ok(FeatureNetwork {
            net,
            features,
            lik,
            scratch,
            last_q: [T::ZERO; 4],
        })
    }

    /// The network's layers.
    pub fn network(&self) -> &NetworkView<'a> {
        &self.net
    }

    /// The features the network reads.
    pub fn features(&self) -> FeatureSet {
        self.features
    }

    /// `Q(a)` of every action at the last decision (expected steps to the source).
    pub fn last_q(&self) -> [f64; 4] {
        self.last_q.map(Real::to_f64)
    }

    /// `V(x(b))`: the network on the belief's own features.
    pub fn value(&mut self, belief: &Belief<'_, T>) -> Result<f32, PolicyError> {
        check_grid(belief, &self.lik)?;
        let cells = belief.grid().cells();
        let (log_b, rest) = self.scratch.split_at_mut(cells);
        features::log_into(belief, log_b)?;
        let x = features::belief_features(belief, log_b)?;
        rest[..MAX_FEATURES].copy_from_slice(&x);
        let values = run(&self.net, rest, 1)?;
        Ok(values[0])
    }

    /// `Q(a)` for every action (see the module docs), lowest is best.
    pub fn q_values(&mut self, belief: &Belief<'_, T>) -> Result<[f64; 4], PolicyError> {
        Ok(self.q_values_in(belief)?.map(Real::to_f64))
    }

    /// [`Self::q_values`] in the belief's precision, as the decision uses them.
    fn q_values_in(&mut self, belief: &Belief<'_, T>) -> Result<[T; 4], PolicyError> {
        check_grid(belief, &self.lik)?;
        let grid = belief.grid();
        let hit_values = self.lik.hit_values();
        let floor = T::from_f64(PROBABILITY_FLOOR);
        let (log_b, rest) = self.scratch.split_at_mut(grid.cells());
        features::log_into(belief, log_b)?;
        let mut probability = [[T::ZERO; MAX_HIT_VALUES]; 4];
        for (a, action) in Action::ALL.into_iter().enumerate() {
            let cell = grid.step_or_stay(belief.agent(), action);
            let successors = features::successor_features(belief, &self.lik, cell, log_b)?;
            for h in 0..hit_values {
                let z = successors.joint[h];
                // Not below the floor, and the floor for a NaN (as `f64::max` would).
                probability[a][h] = if z >= floor { z } else { floor };
                let row = a * hit_values + h;
                rest[row * MAX_FEATURES..(row + 1) * MAX_FEATURES]
                    .copy_from_slice(&successors.features[h]);
            }
        }
        let values = run(&self.net, rest, 4 * hit_values)?;
        let mut q = [T::ONE; 4];
        for (a, q) in q.iter_mut().enumerate() {
            for h in 0..hit_values {
                *q += probability[a][h] * T::from_f32(values[a * hit_values + h]);
            }
            if !q.is_finite() {
                return Err(PolicyError::NonFinite);
            }
        }
        self.last_q = q;
        Ok(q)
    }
}

/// The network on `batch` rows of features at the start of `scratch` (`MAX_FEATURES` apart);
/// returns the `batch` outputs, each finite.
fn run<'s>(
    net: &NetworkView<'_>,
    scratch: &'s mut [f32],
    batch: usize,
) -> Result<&'s [f32], PolicyError> {
    let width = net.max_hidden_width();
    let (inputs, rest) = scratch.split_at_mut(batch * MAX_FEATURES);
    let (ping, rest) = rest.split_at_mut(batch * width);
    let (pong, rest) = rest.split_at_mut(batch * width);
    let values = &mut rest[..batch];
    let layers = net.layers();
    let last = layers.len() - 1;
    for (l, layer) in layers.iter().enumerate() {
        // Layer 0 reads the features, layer l odd reads ping, l even pong; each writes the
        // other plane, or the values if it is the last.
        let (input, in_stride, output): (&[f32], usize, &mut [f32]) = match (l, l == last) {
            (0, true) => (&*inputs, MAX_FEATURES, &mut *values),
            (0, false) => (&*inputs, MAX_FEATURES, &mut *ping),
            (l, true) if l % 2 == 1 => (&*ping, width, &mut *values),
            (l, false) if l % 2 == 1 => (&*ping, width, &mut *pong),
            (_, true) => (&*pong, width, &mut *values),
            (_, false) => (&*pong, width, &mut *ping),
        };
        let out_stride = if l == last { 1 } else { width };
        dense_layer(
            layer,
            input,
            in_stride,
            batch,
            output,
            out_stride,
            l != last,
        );
    }
    if values.iter().all(|v| v.is_finite()) {
        Ok(values)
    } else {
        Err(PolicyError::NonFinite)
    }
}

impl<T: Real> Policy<T> for FeatureNetwork<'_, T> {
    fn choose(&mut self, belief: &Belief<'_, T>) -> Result<Action, PolicyError> {
        let q = self.q_values_in(belief)?;
        let tolerance = T::from_f64(VALUE_TIE_TOLERANCE);
        Ok(super::first_within(&q, tolerance, false))
    }
}
