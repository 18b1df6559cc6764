//! Feature-network policy: a small dense ReLU network `V(x)` estimates the expected number of
//! steps left from the [`features`](crate::features) `x(b)` of belief `b`, and the agent takes
//! the move that minimises the one-step lookahead, as a value network does:
//!
//! `Q(a) = 1 + Σ_h P(a,h) V(x(b'_{a,h}))`, `P(a,h) = Σ_s b(s) Pr(h | s; agent_a)` floored at
//! `1e-10`.
//!
//! The agent decides among the legal moves, as the heuristics whose values the features
//! generalise do: against a wall, staying put to sniff again can look best at every step, and
//! a search would end there. Ties within [`VALUE_TIE_TOLERANCE`] go to the first action and
//! the found branch has value 0, as for [`ValueNetwork`](super::ValueNetwork) (which, as the
//! reference's networks, also weighs staying put against the wall). The network sees `4·H`
//! rows of a few features instead of `4·H` beliefs: a decision costs about what space-aware
//! infotaxis' does (one pass over the belief per successor), whatever the network's width,
//! and the file is kilobytes.
//!
//! Scratch (`f32`): `ln b` over the grid, the `4·H` feature rows, two activation planes and
//! the outputs ([`FeatureNetwork::scratch_len_for`]).

use super::value_net::{dense_layer, lookahead_q};
use super::{
    ActionScores, Policy, PolicyError, VALUE_TIE_TOLERANCE, check_grid, check_scratch, legal_moves,
};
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
        let x = features::belief_features(belief, log_b, self.features)?;
        rest[..MAX_FEATURES].copy_from_slice(&x);
        let values = run(&self.net, rest, 1)?;
        Ok(values[0])
    }

    /// `Q(a)` for every action (see the module docs), lowest is best.
    pub fn q_values(&mut self, belief: &Belief<'_, T>) -> Result<[f64; 4], PolicyError> {
        Ok(self.q_values_in(belief)?.map(Real::to_f64))
    }

    /// [`Self::q_values`] in the belief's precision, as the decision uses them.
    pub(crate) fn q_values_in(&mut self, belief: &Belief<'_, T>) -> Result<[T; 4], PolicyError> {
        check_grid(belief, &self.lik)?;
        let grid = belief.grid();
        let hit_values = self.lik.hit_values();
        let floor = T::from_f64(PROBABILITY_FLOOR);
        let (log_b, rest) = self.scratch.split_at_mut(grid.cells());
        features::log_into(belief, log_b)?;
        let mut probability = [[T::ZERO; MAX_HIT_VALUES]; 4];
        for ((a, action), probability) in Action::ALL.into_iter().enumerate().zip(&mut probability)
        {
            let cell = grid.step_or_stay(belief.agent(), action);
            let successors =
                features::successor_features(belief, &self.lik, cell, log_b, self.features)?;
            for (h, p) in probability.iter_mut().enumerate().take(hit_values) {
                let z = successors.joint[h];
                // Not below the floor, and the floor for a NaN (as `f64::max` would).
                *p = if z >= floor { z } else { floor };
                let row = a * hit_values + h;
                rest[row * MAX_FEATURES..(row + 1) * MAX_FEATURES]
                    .copy_from_slice(&successors.features[h]);
            }
        }
        let values = run(&self.net, rest, 4 * hit_values)?;
        let q = lookahead_q(&probability, values, hit_values)?;
        self.last_q = q;
        Ok(q)
    }
}

impl<T: Real> FeatureNetwork<'_, T> {
    /// [`Self::q_values_in`] of the legal moves, `None` for a move off the grid (the lookahead
    /// scores it as staying put): what a decision, one step or two ahead, chooses among.
    pub(crate) fn legal_q_values(
        &mut self,
        belief: &Belief<'_, T>,
    ) -> Result<ActionScores<T>, PolicyError> {
        let q = self.q_values_in(belief)?;
        let legal = legal_moves(belief.grid(), belief.agent());
        Ok(core::array::from_fn(|a| legal[a].map(|_| q[a])))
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
        let infinity = T::from_f64(f64::INFINITY);
        let q = self.legal_q_values(belief)?.map(|q| q.unwrap_or(infinity));
        let tolerance = T::from_f64(VALUE_TIE_TOLERANCE);
        Ok(super::first_within(&q, tolerance, false))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::case::{Case, NamedCase};
    use crate::file::{CaseSpec, FeatureNetworkSpec, FileLayout, Header, NetworkSpec, PolicySpec};
    use crate::file::{Section, WeightType, write_file};
    use crate::grid::{Cell, Symmetry};
    use crate::prior;

    /// A feature network `F-3-1` over the moments with fixed weights: `V = relu(x·K + b)·w + c`.
    fn file(case: &Case, symmetry: Symmetry, inputs: u32) -> Result<std::vec::Vec<u8>, FileError> {
        file_over(case, symmetry, inputs, FeatureSet::Moments)
    }

    /// [`file`] over `features`.
    fn file_over(
        case: &Case,
        symmetry: Symmetry,
        inputs: u32,
        features: FeatureSet,
    ) -> Result<std::vec::Vec<u8>, FileError> {
        let header = Header {
            case: CaseSpec::of(case),
            policy: PolicySpec::FeatureNetwork(FeatureNetworkSpec {
                features,
                network: NetworkSpec {
                    widths: heapless::Vec::from_slice(&[inputs, 3, 1]).unwrap(),
                    weights: WeightType::F32,
                    symmetry,
                },
            }),
        };
        let mut bytes = std::vec![0u8; FileLayout::for_header(&header)?.total_len()];
        write_file(&header, &mut bytes, |section, out| {
            let values: std::vec::Vec<f32> = match section {
                // Distance, entropy and the mass one move away weigh on the hidden units.
                Section::Kernel(0) => (0..out.len() / 4)
                    .map(|i| {
                        [0.5, 1.0, 0.1, 0.2, 0.01, 0.02, -3.0, 0.7][(i / 3) % 8]
                            * (1 + i % 3) as f32
                    })
                    .collect(),
                Section::Bias(0) => std::vec![1.0, 0.5, 0.25],
                Section::Kernel(1) => std::vec![1.0, 0.5, 0.25],
                Section::Bias(1) => std::vec![2.0],
                _ => std::vec![],
            };
            for (chunk, v) in out.chunks_exact_mut(4).zip(values) {
                chunk.copy_from_slice(&v.to_le_bytes());
            }
        })?;
        Ok(bytes)
    }

    /// `V` of one feature row, computed directly.
    fn v(x: &[f32]) -> f64 {
        let k = |i: usize, o: usize| {
            f64::from([0.5f32, 1.0, 0.1, 0.2, 0.01, 0.02, -3.0, 0.7][i]) * (1 + o) as f64
        };
        let (bias, w) = ([1.0f64, 0.5, 0.25], [1.0f64, 0.5, 0.25]);
        2.0 + (0..3)
            .map(|o| {
                let z: f64 = bias[o] + (0..8).map(|i| f64::from(x[i]) * k(i, o)).sum::<f64>();
                w[o] * z.max(0.0)
            })
            .sum::<f64>()
    }

    /// Weights of `x_7` far from the paper's.
    const WEIGHTED: FeatureSet = FeatureSet::WeightedMoments(crate::policy::SpaceAwareWeights {
        upwind: 1.5,
        downwind: 0.75,
        entropy: 0.5,
        offset: 0.25,
    });

    #[test]
    fn decides_by_the_lookahead_on_its_features() {
        for set in [FeatureSet::Moments, WEIGHTED] {
            decides_by_the_lookahead_on(set);
        }
    }

    fn decides_by_the_lookahead_on(set: FeatureSet) {
        let case = NamedCase::Windy21x11.case();
        let grid = case.grid();
        let bytes = file_over(&case, Symmetry::None, 8, set).unwrap();
        let policy_file = PolicyFile::load(&bytes, &case).unwrap();
        let n = Likelihood::<f64>::table_len(&case);
        let (mut table, mut logs) = (std::vec![0.0; n], std::vec![0.0; n]);
        let lik = Likelihood::build_with_log(&case, &mut table, &mut logs).unwrap();
        let mut storage = std::vec![0.0; grid.cells()];
        let mut belief = prior::initial_belief(&case, &lik, 1, &mut storage).unwrap();
        belief.observe(&lik, Cell::new(15, 5), 0).unwrap();
        let mut scratch =
            std::vec![0.0f32; FeatureNetwork::<f64>::scratch_len(&policy_file).unwrap()];
        let mut policy = FeatureNetwork::new(&policy_file, lik, &mut scratch).unwrap();
        let q = policy.q_values(&belief).unwrap();
        let mut log_b = std::vec![0.0f32; grid.cells()];
        features::log_into(&belief, &mut log_b).unwrap();
        for (a, action) in Action::ALL.into_iter().enumerate() {
            let cell = grid.step_or_stay(belief.agent(), action);
            let s = features::successor_features(&belief, &lik, cell, &log_b, set).unwrap();
            let want = 1.0
                + (0..2)
                    .map(|h: usize| f64::max(s.joint[h], PROBABILITY_FLOOR) * v(&s.features[h]))
                    .sum::<f64>();
            assert!(
                (q[a] - want).abs() <= 1e-5 * want,
                "{a}: {} against {want}",
                q[a]
            );
        }
        let best = (0..4).fold(0, |b, a| if q[a] < q[b] { a } else { b });
        assert_eq!(policy.choose(&belief).unwrap(), Action::ALL[best]);
        let own = features::belief_features(&belief, &log_b, set).unwrap();
        let value = f64::from(policy.value(&belief).unwrap());
        assert!((value - v(&own)).abs() <= 1e-5 * value);
    }

    /// Against a wall the network's lookahead also scores staying put; the decision is the
    /// best legal move all the same.
    #[test]
    fn a_decision_at_a_wall_is_a_legal_move() {
        use crate::policy::legal_moves;
        let case = NamedCase::Windy21x11.case();
        let grid = case.grid();
        let bytes = file(&case, Symmetry::None, 8).unwrap();
        let policy_file = PolicyFile::load(&bytes, &case).unwrap();
        let n = Likelihood::<f64>::table_len(&case);
        let (mut table, mut logs) = (std::vec![0.0; n], std::vec![0.0; n]);
        let lik = Likelihood::build_with_log(&case, &mut table, &mut logs).unwrap();
        let mut scratch =
            std::vec![0.0f32; FeatureNetwork::<f64>::scratch_len(&policy_file).unwrap()];
        let mut policy = FeatureNetwork::new(&policy_file, lik, &mut scratch).unwrap();
        let mut staying_looked_best = 0;
        for cell in [
            Cell::new(0, 0),
            Cell::new(20, 10),
            Cell::new(0, 10),
            Cell::new(20, 0),
            Cell::new(10, 0),
            Cell::new(10, 10),
            Cell::new(0, 5),
            Cell::new(20, 5),
        ] {
            for hit in 0..2 {
                let mut storage = std::vec![0.0; grid.cells()];
                let mut belief = prior::initial_belief(&case, &lik, 1, &mut storage).unwrap();
                belief.observe(&lik, cell, hit).unwrap();
                let q = policy.q_values(&belief).unwrap();
                let legal = legal_moves(grid, cell);
                let best_of = |keep: &dyn Fn(usize) -> bool| {
                    (0..4)
                        .filter(|&a| keep(a))
                        .fold(None, |b: Option<usize>, a| match b {
                            Some(b) if q[b] <= q[a] => Some(b),
                            _ => Some(a),
                        })
                        .unwrap()
                };
                let best_legal = best_of(&|a| legal[a].is_some());
                if legal[best_of(&|_| true)].is_none() {
                    staying_looked_best += 1;
                }
                assert_eq!(
                    policy.choose(&belief).unwrap(),
                    Action::ALL[best_legal],
                    "{cell:?}"
                );
            }
        }
        assert!(staying_looked_best > 0, "no belief tried the rule");
    }

    #[test]
    fn weights_that_cannot_make_a_value_are_refused() {
        let case = NamedCase::Windy21x11.case();
        let mut weights = crate::policy::SpaceAwareWeights::PAPER;
        weights.entropy = -1.0;
        assert!(matches!(
            file_over(
                &case,
                Symmetry::None,
                8,
                FeatureSet::WeightedMoments(weights)
            ),
            Err(FileError::BadFeatures(_))
        ));
        let bytes = file_over(&case, Symmetry::None, 8, WEIGHTED).unwrap();
        let loaded = PolicyFile::load(&bytes, &case).unwrap();
        assert_eq!(loaded.feature_network().unwrap().0, WEIGHTED);
    }

    /// A two-step lookahead over the network: `S2(a) = 1 + Σ_h P(a,h) min_a' Q(b'_{a,h}, a')`,
    /// reported relative to `V(b)`, with `Q` the network's own lookahead on successors built by
    /// Bayes' rule here.
    #[test]
    fn two_steps_ahead_is_one_step_plus_the_best_q_of_each_successor() {
        use crate::policy::{AnyPolicy, ZeroRng as Zero, legal_moves};
        let case = NamedCase::Windy21x11.case();
        let grid = case.grid();
        let bytes = file(&case, Symmetry::None, 8).unwrap();
        let policy_file = PolicyFile::load(&bytes, &case).unwrap();
        let n = Likelihood::<f64>::table_len(&case);
        let (mut table, mut logs) = (std::vec![0.0; n], std::vec![0.0; n]);
        let lik = Likelihood::build_with_log(&case, &mut table, &mut logs).unwrap();
        let mut storage = std::vec![0.0; grid.cells()];
        let mut belief = prior::initial_belief(&case, &lik, 1, &mut storage).unwrap();
        belief.observe(&lik, Cell::new(15, 5), 0).unwrap();
        let scratch_len = FeatureNetwork::<f64>::scratch_len(&policy_file).unwrap();
        let mut scratch = std::vec![0.0f32; scratch_len];
        let mut network = FeatureNetwork::new(&policy_file, lik, &mut scratch).unwrap();
        let own = f64::from(network.value(&belief).unwrap());
        let mut want = [None; 4];
        for (want, cell) in want.iter_mut().zip(legal_moves(grid, belief.agent())) {
            let Some(cell) = cell else { continue };
            let mut s2 = 1.0;
            for h in 0..2 {
                let mut next = belief.probabilities().to_vec();
                let mut next =
                    Belief::from_storage_checked(grid, belief.agent(), &mut next).unwrap();
                let joint = next.observe(&lik, cell, h).unwrap();
                let q = network.q_values(&next).unwrap();
                let best = legal_moves(grid, cell)
                    .iter()
                    .zip(q)
                    .filter(|(c, _)| c.is_some())
                    .map(|(_, q)| q)
                    .fold(f64::INFINITY, f64::min);
                s2 += joint * best;
            }
            *want = Some(s2 - own);
        }
        let mut successor = std::vec![0.0; grid.cells()];
        let mut scratch = std::vec![0.0f32; scratch_len];
        let AnyPolicy::<f64, Zero>::TwoStep(mut two_step) =
            AnyPolicy::two_step_from_file(&policy_file, lik, &mut successor, &mut scratch).unwrap()
        else {
            panic!("not a two-step lookahead");
        };
        let got = two_step.scores(&belief).unwrap();
        for (got, want) in got.iter().zip(want) {
            let (got, want) = (got.unwrap(), want.unwrap());
            assert!(
                (got - want).abs() <= 1e-4 * want.abs().max(1.0),
                "{got} {want}"
            );
        }
    }

    #[test]
    fn a_file_that_does_not_fit_is_refused() {
        let case = NamedCase::Windy21x11.case();
        assert!(matches!(
            file(&case, Symmetry::YFlip, 8),
            Err(FileError::InconsistentShapes(_))
        ));
        assert!(matches!(
            file(&case, Symmetry::None, 7),
            Err(FileError::InconsistentShapes(_))
        ));
        let bytes = file(&case, Symmetry::None, 8).unwrap();
        let policy_file = PolicyFile::load(&bytes, &case).unwrap();
        let n = Likelihood::<f32>::table_len(&case);
        let mut table = std::vec![0.0f32; n];
        let lik = Likelihood::build(&case, &mut table).unwrap();
        let mut scratch = std::vec![0.0f32; 1 << 16];
        // Entropies need the log plane.
        assert!(matches!(
            FeatureNetwork::new(&policy_file, lik, &mut scratch),
            Err(PolicyError::Belief(BeliefError::MissingLogTable))
        ));
        assert!(matches!(
            super::super::ValueNetwork::new(&policy_file, lik, &mut scratch),
            Err(PolicyError::File(FileError::WrongKind))
        ));
    }
}
