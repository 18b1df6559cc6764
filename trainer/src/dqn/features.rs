//! Fitted value iteration over belief features (`plume train features`).
//!
//! A feature network ([`plume_runtime::policy::FeatureNetwork`]) decides by the one-step
//! lookahead `Q(m) = 1 + Σ_h P(m,h) V(x(b'_{m,h}))` on a small network `V` of a few
//! [`features`] `x` per belief. Its input is so small that every
//! belief's lookahead can be tabulated once: for each collected belief `b`, its own features
//! `x(b)`, and for each move and hit value the successor's probability `P(m,h)` and features,
//! all computed by the runtime. Fitting is then plain regression:
//!
//! 1. Round 0 collects beliefs along a heuristic's searches (as `train api` does), with each
//!    belief's measured steps to go `y(b_t) = Σ_{t'≥t} p_nf(t') / p_nf(t)`, and fits `V` to them
//!    (Monte Carlo policy evaluation of the heuristic).
//! 2. Sweeps of value iteration over every belief so far: the targets
//!    `y(b) = min_m 1 + Σ_h P(m,h) V⁻(x(b'_{m,h}))` are computed with the network frozen
//!    (`V⁻`), then `V` is fitted to them for a number of minibatch steps; `m` ranges over the
//!    moves that stay on the grid, the ones the runtime's lookahead chooses among.
//! 3. Every round's network is evaluated by the runtime on fixed searches; later rounds collect
//!    along the last round's policy, so that the beliefs follow where the policy goes.
//!
//! The best round (fewer failures first, then the shorter Mean T) is the output. Features are
//! standardised with the first round's means and deviations, and the standardisation is folded
//! into the first layer of the written file, so the runtime reads raw features.

use crate::error::{Context, Result, bail, ensure};
use plume_runtime::belief::{Belief, PROBABILITY_FLOOR};
use plume_runtime::case::Case;
use plume_runtime::features::{self, FeatureSet, MAX_FEATURES};
use plume_runtime::file::WeightType;
use plume_runtime::grid::{Action, Symmetry};
use plume_runtime::model::Likelihood;
use plume_runtime::policy::{VALUE_TIE_TOLERANCE, first_within, legal_moves};
use rand_core::RngCore;
use rayon::prelude::*;
use serde::Serialize;

use super::api::{Collected, Collection, collect};
use super::lookahead::State;
use super::mlp::{Activations, Adam, Inputs, Mlp};
use crate::eval::selection::{Evaluation, FileEvaluator};
use crate::io::policy_file::{Network, write_feature_network};
use plume_host::policy::{LoadedFile, PolicySpec, Tables};
use plume_host::rng::{SimRng, Stream, stream};

/// The feature set this trainer fits (`train search` may weigh its `x_7` otherwise).
pub const SET: FeatureSet = FeatureSet::Moments;
/// Rows per forward pass when targets are computed.
const CHUNK: usize = 4096;

/// Every collected belief's features and tabulated lookahead, standardised or raw.
#[derive(Clone, Debug, Default)]
pub struct Pool {
    /// Successor slots per belief: 4 moves × hit values.
    slots: usize,
    /// Each belief's features, `F` per belief.
    x: Vec<f32>,
    /// `P(m,h)` per slot, floored at `1e-10` as the runtime's lookahead.
    p: Vec<f32>,
    /// The successors' features, `slots × F` per belief.
    successors: Vec<f32>,
    /// The base policy's measured steps to go, NaN where there is none.
    measured: Vec<f32>,
    /// Which of the 4 moves stay on the grid (bit `m`), per belief: the runtime's lookahead
    /// decides among those only, so the targets' `min` and the greedy moves do too.
    legal: Vec<u8>,
}

impl Pool {
    /// Beliefs in the pool.
    pub fn len(&self) -> usize {
        self.measured.len()
    }

    /// True if there are none.
    pub fn is_empty(&self) -> bool {
        self.measured.is_empty()
    }

    /// Beliefs with a measured target.
    pub fn measured(&self) -> usize {
        self.measured.iter().filter(|t| !t.is_nan()).count()
    }

    /// Successor slots per belief, the successors' features (`slots × F` per belief) and their
    /// probabilities (`slots` per belief).
    pub fn lookahead_rows(&self) -> (usize, &[f32], &[f32]) {
        (self.slots, &self.successors, &self.p)
    }

    fn extend(&mut self, other: Pool) {
        self.slots = other.slots;
        self.x.extend(other.x);
        self.p.extend(other.p);
        self.successors.extend(other.successors);
        self.measured.extend(other.measured);
        self.legal.extend(other.legal);
    }
}

/// `F` features of the moments set.
const F: usize = SET.len();

/// Successor branches of at most this probability are not tabulated as beliefs of their own.
const MIN_BRANCH: f64 = 1e-3;

/// One belief's row: its features, and its lookahead's probabilities and successor features.
fn row(
    belief: &Belief<'_, f64>,
    lik: &Likelihood<'_, f64>,
    log_b: &mut [f32],
    slots: usize,
    set: FeatureSet,
) -> Result<Row> {
    let grid = belief.grid();
    let hits = slots / 4;
    let bad = |e| crate::error::invalid!("features: {e}");
    features::log_into(belief, log_b).map_err(bad)?;
    let own = features::belief_features(belief, log_b, set).map_err(bad)?;
    let mut p = Vec::with_capacity(slots);
    let mut succ = Vec::with_capacity(slots * F);
    for action in Action::ALL {
        let cell = grid.step_or_stay(belief.agent(), action);
        let s = features::successor_features(belief, lik, cell, log_b, set).map_err(bad)?;
        for h in 0..hits {
            p.push(s.joint[h].max(PROBABILITY_FLOOR) as f32);
            succ.extend_from_slice(&s.features[h][..F]);
        }
    }
    // A move off the grid is tabulated (as staying put, the lookahead's convention) but is
    // not one the runtime chooses.
    let legal = legal_moves(grid, belief.agent())
        .iter()
        .enumerate()
        .filter(|(_, cell)| cell.is_some())
        .fold(0u8, |mask, (m, _)| mask | 1 << m);
    Ok(Row {
        x: own[..F].to_vec(),
        p,
        successors: succ,
        legal,
        measured: f32::NAN,
    })
}

/// One belief's entries of a [`Pool`].
struct Row {
    x: Vec<f32>,
    p: Vec<f32>,
    successors: Vec<f32>,
    legal: u8,
    measured: f32,
}

/// The runtime's features in `set` of `states` and of their successors (`targets[i]` the measured steps
/// to go of state `i`, or NaN). With `successors`, every successor `b'_{m,h}` of every state
/// (of probability above `1e-3`) is a belief of the pool too, with no measured target: the
/// lookahead queries `V` there, on moves the collected searches did not take, and value
/// iteration then fits `V` where it is queried.
pub fn tabulate(
    case: &Case,
    lik: &Likelihood<'_, f64>,
    states: &[State],
    targets: &[f32],
    successors: bool,
    set: FeatureSet,
) -> Result<Pool> {
    let grid = case.grid();
    let hits = case.hit_values();
    let slots = 4 * hits;
    let rows: Vec<Result<Vec<Row>>> = states
        .par_iter()
        .zip(targets)
        .map_init(
            || {
                (
                    vec![0.0f64; grid.cells()],
                    vec![0.0f64; grid.cells()],
                    vec![0.0f32; grid.cells()],
                )
            },
            |(storage, next, log_b), (state, &target)| {
                storage.copy_from_slice(&state.probs);
                let belief = Belief::from_storage_checked(grid, state.agent, storage)
                    .map_err(|e| crate::error::invalid!("a collected belief: {e}"))?;
                let mut out = vec![Row {
                    measured: target,
                    ..row(&belief, lik, log_b, slots, set)?
                }];
                if !successors {
                    return Ok(out);
                }
                for action in Action::ALL {
                    let cell = grid.step_or_stay(state.agent, action);
                    let joint = belief
                        .joint_probabilities(lik, cell)
                        .map_err(|e| crate::error::invalid!("features: {e}"))?;
                    for (h, &z) in joint.iter().enumerate().take(hits) {
                        if z <= MIN_BRANCH {
                            continue;
                        }
                        next.copy_from_slice(belief.probabilities());
                        let mut b = Belief::from_storage_checked(grid, state.agent, next)
                            .map_err(|e| crate::error::invalid!("a successor: {e}"))?;
                        if b.observe(lik, cell, h).is_err() {
                            continue;
                        }
                        out.push(row(&b, lik, log_b, slots, set)?);
                    }
                }
                Ok(out)
            },
        )
        .collect();
    let mut pool = Pool {
        slots,
        ..Pool::default()
    };
    for rows in rows {
        for row in rows? {
            pool.x.extend(row.x);
            pool.p.extend(row.p);
            pool.successors.extend(row.successors);
            pool.measured.push(row.measured);
            pool.legal.push(row.legal);
        }
    }
    Ok(pool)
}

/// An affine map of the features to zero mean and unit deviation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Standardisation {
    /// Each feature's mean.
    pub mean: [f32; MAX_FEATURES],
    /// Each feature's deviation (1 where it is 0).
    pub scale: [f32; MAX_FEATURES],
}

impl Standardisation {
    /// From the beliefs' and successors' features of `pool`.
    pub fn of(pool: &Pool) -> Standardisation {
        let rows = pool
            .x
            .chunks_exact(F)
            .chain(pool.successors.chunks_exact(F));
        let (mut sum, mut sq, mut n) = ([0.0f64; MAX_FEATURES], [0.0f64; MAX_FEATURES], 0.0f64);
        for row in rows {
            for (k, &v) in row.iter().enumerate() {
                sum[k] += f64::from(v);
                sq[k] += f64::from(v) * f64::from(v);
            }
            n += 1.0;
        }
        let mut out = Standardisation {
            mean: [0.0; MAX_FEATURES],
            scale: [1.0; MAX_FEATURES],
        };
        for k in 0..F {
            let mean = sum[k] / n.max(1.0);
            let var = (sq[k] / n.max(1.0) - mean * mean).max(0.0);
            out.mean[k] = mean as f32;
            out.scale[k] = if var > 1e-12 { var.sqrt() as f32 } else { 1.0 };
        }
        out
    }

    fn apply(&self, rows: &mut [f32]) {
        for row in rows.chunks_exact_mut(F) {
            for (k, v) in row.iter_mut().enumerate() {
                *v = (*v - self.mean[k]) / self.scale[k];
            }
        }
    }

    /// `net` (on standardised features) as a network on raw features: the first layer's
    /// kernel divided by the deviations, its bias shifted by the means.
    pub fn fold(&self, mut net: Network) -> Network {
        let first = &mut net.layers[0];
        let outputs = first.outputs;
        for i in 0..first.inputs {
            for o in 0..outputs {
                let w = first.kernel[i * outputs + o] / self.scale[i];
                first.kernel[i * outputs + o] = w;
                first.bias[o] -= self.mean[i] * w;
            }
        }
        net
    }
}

/// A pool's rows standardised, as the network sees them.
fn standardised(pool: &Pool, s: &Standardisation) -> Pool {
    let mut out = pool.clone();
    s.apply(&mut out.x);
    s.apply(&mut out.successors);
    out
}

fn inputs<'a>(values: &'a [f32], starts: &'a [usize]) -> Inputs<'a> {
    Inputs {
        values,
        width: F,
        starts: &starts[..values.len() / F],
    }
}

/// `V` on every row of `rows` (`F` features each).
fn values(net: &Mlp, rows: &[f32]) -> Vec<f32> {
    let zeros = vec![0usize; CHUNK];
    rows.par_chunks(CHUNK * F)
        .map_init(Activations::default, |acts, chunk| {
            net.forward(inputs(chunk, &zeros), acts).to_vec()
        })
        .flatten_iter()
        .collect()
}

/// Every belief's lookahead `Q(m) = 1 + Σ_h P(m,h) V(x'_{m,h})` on `pool` (standardised).
/// Each belief's `Q(m)` under `net`, infinite for a move off the grid (never the minimum:
/// every belief has a legal move).
fn lookahead(net: &Mlp, pool: &Pool) -> Vec<[f32; 4]> {
    let v = values(net, &pool.successors);
    let hits = pool.slots / 4;
    v.chunks_exact(pool.slots)
        .zip(pool.p.chunks_exact(pool.slots))
        .zip(&pool.legal)
        .map(|((v, p), &legal)| {
            core::array::from_fn(|m| {
                if legal & (1 << m) == 0 {
                    return f32::INFINITY;
                }
                1.0 + (0..hits)
                    .map(|h| p[m * hits + h] * v[m * hits + h])
                    .sum::<f32>()
            })
        })
        .collect()
}

/// The targets of one sweep: with `moves` (the policy being evaluated: each belief's move),
/// `Q(move)` of `net`; without, `min_m Q(m)` (value iteration).
fn bellman_targets(net: &Mlp, pool: &Pool, moves: Option<&[usize]>) -> Vec<f32> {
    let q = lookahead(net, pool);
    match moves {
        Some(moves) => q.iter().zip(moves).map(|(q, &m)| q[m]).collect(),
        None => q
            .iter()
            .map(|q| q.iter().copied().fold(f32::INFINITY, f32::min))
            .collect(),
    }
}

/// Each belief's move under the lookahead policy of `net` (lowest `Q`, the first on a tie
/// within the runtime's tolerance).
fn greedy_moves(net: &Mlp, pool: &Pool) -> Vec<usize> {
    lookahead(net, pool)
        .iter()
        .map(|q| first_within(q, VALUE_TIE_TOLERANCE as f32, false).index())
        .collect()
}

/// Minibatch Adam on the mean squared error of `V(x_i)` against `targets[i]` over `rows`;
/// returns the mean loss of each tenth of the steps.
fn regress(
    net: &mut Mlp,
    adam: &mut Adam,
    x: &[f32],
    targets: &[f32],
    steps: usize,
    minibatch: usize,
    rng: &mut SimRng,
) -> Result<Vec<f64>> {
    ensure!(!targets.is_empty(), "no beliefs to fit on");
    let zeros = vec![0usize; minibatch];
    let mut acts = Activations::default();
    let mut grad = vec![0.0f32; net.parameters()];
    let mut batch_x = Vec::with_capacity(minibatch * F);
    let mut batch_y = Vec::with_capacity(minibatch);
    let mut losses = Vec::with_capacity(steps);
    for step in 0..steps {
        batch_x.clear();
        batch_y.clear();
        for _ in 0..minibatch {
            let i = (rng.next_u64() % targets.len() as u64) as usize;
            batch_x.extend_from_slice(&x[i * F..(i + 1) * F]);
            batch_y.push(targets[i]);
        }
        grad.fill(0.0);
        let loss = net.mse_gradient(
            inputs(&batch_x, &zeros),
            &batch_y,
            1.0,
            &mut acts,
            &mut grad,
        );
        adam.step(net, &grad);
        ensure!(
            loss.is_finite() && net.params().iter().all(|w| w.is_finite()),
            "fitting diverged at step {} (loss {loss}); try a lower --learning-rate",
            step + 1
        );
        losses.push(loss);
    }
    let span = losses.len().div_ceil(10).max(1);
    Ok(losses
        .chunks(span)
        .map(|c| c.iter().sum::<f64>() / c.len() as f64)
        .collect())
}

/// Where the network starts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum Start {
    /// Fitted to the base policy's measured steps to go (`measured_steps` minibatch steps).
    Measured,
    /// Exactly space-aware infotaxis' value `a·x_7 + c` ([`heuristic_start`]), `a` and `c`
    /// the least-squares solution of its own Bellman equation on the first round's beliefs:
    /// its lookahead decides as the heuristic does, and value iteration goes on from there.
    Heuristic,
}

/// The network of hidden widths `hidden` (on standardised features) whose output is exactly
/// `a·x_7 + c` on raw features: hidden unit 0 of every layer carries `x_7` shifted to be
/// positive, the output reads only it, and the other units (Glorot-initialised) start with no
/// weight on the output, free to learn a correction.
pub fn heuristic_start(
    hidden: &[usize],
    s: &Standardisation,
    (a, c): (f32, f32),
    rng: &mut impl RngCore,
) -> Result<Mlp> {
    /// Standardised values of `x_7` stay above minus this (it is bounded below by -1/2).
    const SHIFT: f32 = 10.0;
    let k = SAI_FEATURE;
    let mut widths = vec![F];
    widths.extend(hidden);
    widths.push(1);
    let mut net = Mlp::glorot(&widths, rng)?.to_network(Symmetry::None);
    let last = net.layers.len() - 1;
    for (l, layer) in net.layers.iter_mut().enumerate() {
        let outputs = layer.outputs;
        for i in 0..layer.inputs {
            let carried = if l == 0 { k } else { 0 };
            if l == last {
                layer.kernel[i * outputs] = if i == 0 { a * s.scale[k] } else { 0.0 };
            } else {
                layer.kernel[i * outputs] = if i == carried { 1.0 } else { 0.0 };
            }
        }
        if l == last {
            layer.bias[0] = a * s.mean[k] + c - a * s.scale[k] * SHIFT;
        } else if l == 0 {
            layer.bias[0] = SHIFT;
        }
    }
    Mlp::from_network(&net)
}

/// The index of space-aware infotaxis' value in the moments set.
const SAI_FEATURE: usize = plume_runtime::features::SPACE_AWARE_VALUE;

/// The `(a, c)` that make `V = a·x_7 + c` most nearly its own Bellman backup under the
/// heuristic's moves on the raw `pool`: least squares of `a·x_7 + c = 1 + Σ_h P(m,h) V(x'_{m,h})`,
/// `m` the legal move that minimises `Σ_h P(m,h) x'_7` (space-aware infotaxis' choice), which is
/// linear in `(a, c)`: `a (x_7 - Σ P x'_7) + c (1 - Σ P) = 1`.
fn bellman_fit(pool: &Pool) -> (f32, f32) {
    let hits = pool.slots / 4;
    let (mut uu, mut uw, mut ww, mut u1, mut w1) = (0.0f64, 0.0, 0.0, 0.0, 0.0);
    for i in 0..pool.len() {
        let p = &pool.p[i * pool.slots..(i + 1) * pool.slots];
        let succ = &pool.successors[i * pool.slots * F..(i + 1) * pool.slots * F];
        let score = |m: usize| -> (f64, f64) {
            (0..hits).fold((0.0, 0.0), |(px, sp), h| {
                let k = m * hits + h;
                let pk = f64::from(p[k]);
                (px + pk * f64::from(succ[k * F + SAI_FEATURE]), sp + pk)
            })
        };
        // The heuristic, as the runtime's, chooses among the moves that stay on the grid.
        let (px, sp) = (0..4)
            .filter(|m| pool.legal[i] & (1 << m) != 0)
            .map(score)
            .fold(
                (f64::INFINITY, 0.0),
                |best, s| if s.0 < best.0 { s } else { best },
            );
        let u = f64::from(pool.x[i * F + SAI_FEATURE]) - px;
        let w = 1.0 - sp;
        uu += u * u;
        uw += u * w;
        ww += w * w;
        u1 += u;
        w1 += w;
    }
    let det = uu * ww - uw * uw;
    if det.abs() <= f64::EPSILON * uu * ww {
        return (f32::NAN, f32::NAN);
    }
    (
        ((u1 * ww - w1 * uw) / det) as f32,
        ((w1 * uu - u1 * uw) / det) as f32,
    )
}

/// How a run fits.
#[derive(Clone, Debug)]
pub struct Plan {
    /// Where the network starts.
    pub start: Start,
    /// Hidden layer widths.
    pub hidden: Vec<usize>,
    /// Rounds of collection and fitting.
    pub rounds: usize,
    /// Collection along each round's policy.
    pub collection: Collection,
    /// Minibatch steps on the base policy's measured steps to go (round 0).
    pub measured_steps: usize,
    /// Tabulate every successor of every collected belief as a belief of its own
    /// ([`tabulate`]).
    pub successors: bool,
    /// Sweeps per round.
    pub sweeps: usize,
    /// Each round evaluates the policy it collected along (its lookahead moves fixed at the
    /// round's start, `Q(move)` targets: approximate policy iteration) instead of value
    /// iteration's `min_m Q(m)`.
    pub evaluate_policy: bool,
    /// Minibatch steps per sweep.
    pub sweep_steps: usize,
    /// Minibatch size.
    pub minibatch: usize,
    /// Adam's learning rate.
    pub learning_rate: f32,
}

/// One round's record.
#[derive(Clone, Debug, Serialize)]
pub struct Round {
    /// Its index (0: collected along the base policy).
    pub round: usize,
    /// The policy its beliefs were collected along.
    pub collected_along: String,
    /// What the collection measured.
    pub collected: Collected,
    /// Beliefs in the pool after it.
    pub beliefs: usize,
    /// Of which with measured steps to go.
    pub measured: usize,
    /// Losses on the measured targets (tenths; round 0 only).
    pub measured_loss: Vec<f64>,
    /// Each sweep's last tenth of loss on its Bellman targets.
    pub sweep_loss: Vec<f64>,
    /// The mean Bellman target of the pool after the last sweep (the pool's mean `V`).
    pub mean_target: f64,
    /// The round's evaluation.
    pub evaluation: Evaluation,
    /// Whether it is the best so far.
    pub kept: bool,
    /// Seconds the round took, evaluation included.
    pub seconds: f64,
}

/// What a run gave.
#[derive(Clone, Debug)]
pub struct Outcome {
    /// The base policy's evaluation on the evaluator's searches.
    pub base: Evaluation,
    /// Every round.
    pub rounds: Vec<Round>,
    /// The best round and its network on raw features.
    pub best: Option<(usize, Network)>,
    /// The standardisation folded into it.
    pub standardisation: Option<Standardisation>,
}

impl Outcome {
    /// Whether the best round evaluated better than the base policy.
    pub fn beats_base(&self) -> bool {
        self.best
            .as_ref()
            .is_some_and(|(r, _)| self.rounds[*r].evaluation.better_than(&self.base))
    }
}

/// The policy file of a feature network on raw features.
pub fn policy_file(
    case: &Case,
    set: FeatureSet,
    net: &Network,
    weights: WeightType,
) -> Result<Vec<u8>> {
    write_feature_network(case, set, net, weights)
}

/// Runs `plan` from `base` on `case`, evaluating every round's network with `evaluator`;
/// `on_round` sees each round, and the network when it is the new best.
pub fn iterate(
    case: &Case,
    base: PolicySpec<'_>,
    plan: &Plan,
    evaluator: &FileEvaluator,
    mut on_round: impl FnMut(&Round, Option<&Network>) -> Result<()>,
) -> Result<Outcome> {
    if plan.hidden.is_empty() || plan.hidden.contains(&0) {
        bail!("at least one hidden layer, all of positive width");
    }
    ensure!(plan.minibatch >= 1, "a minibatch of at least 1");
    let tables = Tables::<f64>::new(case)?;
    let lik = tables.likelihood();
    let mut widths = vec![F];
    widths.extend(&plan.hidden);
    widths.push(1);
    let mut rng = stream(plan.collection.seed, 0, Stream::Training);
    let base_eval = evaluator.evaluate_policy(base)?;
    let mut raw = Pool::default();
    let mut scaled = Pool::default();
    let mut standardisation: Option<Standardisation> = None;
    let mut net: Option<Mlp> = None;
    let mut last_file: Option<Vec<u8>> = None;
    let mut best: Option<(usize, Network)> = None;
    let mut best_eval: Option<Evaluation> = None;
    let mut rounds = Vec::with_capacity(plan.rounds);
    for round in 0..plan.rounds {
        let clock = std::time::Instant::now();
        let loaded = match &last_file {
            Some(bytes) => Some(LoadedFile::new(bytes, "feature network".into(), case)?),
            None => None,
        };
        let (policy, collected_along) = match &loaded {
            Some(file) => (PolicySpec::File(file), format!("round {}", round - 1)),
            None => (base, base.name().to_string()),
        };
        let (samples, collected) = collect(case, policy, &plan.collection, round as u64)
            .with_context(|| format!("round {round}: collecting beliefs"))?;
        // Only the base policy's own searches measure its values.
        let mut states = samples.states;
        let mut targets: Vec<f32> = if round == 0 {
            samples.targets
        } else {
            vec![f32::NAN; states.len()]
        };
        targets.extend(std::iter::repeat_n(f32::NAN, samples.unmeasured.len()));
        states.extend(samples.unmeasured);
        let new = tabulate(case, &lik, &states, &targets, plan.successors, SET)
            .with_context(|| format!("round {round}: features"))?;
        raw.extend(new.clone());
        let s = *standardisation.get_or_insert_with(|| Standardisation::of(&raw));
        scaled.extend(standardised(&new, &s));
        ensure!(
            !scaled.is_empty(),
            "round {round}: no beliefs were collected"
        );

        let mut fitted = match (net.take(), plan.start) {
            (Some(n), _) => n,
            (None, Start::Heuristic) => {
                let (a, c) = bellman_fit(&raw);
                ensure!(
                    a > 0.0 && a.is_finite() && c.is_finite(),
                    "the heuristic's value does not fit these searches (a {a}, c {c})"
                );
                heuristic_start(&plan.hidden, &s, (a, c), &mut rng)?
            }
            (None, Start::Measured) => {
                let mut n = Mlp::glorot(&widths, &mut rng)?;
                let measured: Vec<f32> = scaled
                    .measured
                    .iter()
                    .copied()
                    .filter(|t| !t.is_nan())
                    .collect();
                let mean = measured.iter().map(|&t| f64::from(t)).sum::<f64>()
                    / measured.len().max(1) as f64;
                n.set_output_bias(mean as f32);
                n
            }
        };
        let mut adam = Adam::new(fitted.parameters(), plan.learning_rate);
        let mut measured_loss = Vec::new();
        if round == 0 && plan.start == Start::Measured && plan.measured_steps > 0 {
            let (x, y): (Vec<f32>, Vec<f32>) = {
                let mut x = Vec::new();
                let mut y = Vec::new();
                for (i, &t) in scaled.measured.iter().enumerate() {
                    if !t.is_nan() {
                        x.extend_from_slice(&scaled.x[i * F..(i + 1) * F]);
                        y.push(t);
                    }
                }
                (x, y)
            };
            measured_loss = regress(
                &mut fitted,
                &mut adam,
                &x,
                &y,
                plan.measured_steps,
                plan.minibatch,
                &mut rng,
            )
            .with_context(|| format!("round {round}: fitting the measured steps to go"))?;
        }
        let mut sweep_loss = Vec::with_capacity(plan.sweeps);
        let mut mean_target = f64::NAN;
        let moves = plan.evaluate_policy.then(|| greedy_moves(&fitted, &scaled));
        for sweep in 0..plan.sweeps {
            let targets = bellman_targets(&fitted, &scaled, moves.as_deref());
            mean_target = targets.iter().map(|&t| f64::from(t)).sum::<f64>() / targets.len() as f64;
            let losses = regress(
                &mut fitted,
                &mut adam,
                &scaled.x,
                &targets,
                plan.sweep_steps,
                plan.minibatch,
                &mut rng,
            )
            .with_context(|| format!("round {round}: sweep {sweep}"))?;
            sweep_loss.push(losses.last().copied().unwrap_or(f64::NAN));
        }
        let network = s.fold(fitted.to_network(Symmetry::None));
        let bytes = policy_file(case, SET, &network, WeightType::F32)?;
        let evaluation = evaluator.evaluate(&bytes, &format!("feature network round {round}"))?;
        let kept = best_eval.is_none_or(|b| evaluation.better_than(&b));
        let record = Round {
            round,
            collected_along,
            collected,
            beliefs: scaled.len(),
            measured: scaled.measured(),
            measured_loss,
            sweep_loss,
            mean_target,
            evaluation,
            kept,
            seconds: clock.elapsed().as_secs_f64(),
        };
        on_round(&record, kept.then_some(&network))?;
        rounds.push(record);
        if kept {
            best_eval = Some(evaluation);
            best = Some((round, network));
        }
        net = Some(fitted);
        last_file = Some(bytes);
    }
    Ok(Outcome {
        base: base_eval,
        rounds,
        best,
        standardisation,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::policy_file::{Dense, Network};
    use plume_host::policy::Tables;
    use plume_runtime::case::NamedCase;
    use plume_runtime::grid::Cell;

    /// At a wall the lookahead still tabulates the move off the grid (as staying put), but the
    /// targets' `min` and the greedy move leave it out, as the runtime's decision does.
    #[test]
    fn targets_and_moves_leave_moves_off_the_grid_out() {
        let case = NamedCase::Windy21x11.case();
        let grid = case.grid();
        let tables = Tables::<f64>::new(&case).unwrap();
        let corner = Cell::new(0, 0);
        let mut probs = vec![1.0 / (grid.cells() - 1) as f64; grid.cells()];
        probs[grid.index(corner)] = 0.0;
        let state = State {
            probs,
            agent: corner,
        };
        let pool = tabulate(
            &case,
            &tables.likelihood(),
            &[state],
            &[f32::NAN],
            false,
            SET,
        )
        .unwrap();
        let legal: Vec<usize> = (0..4)
            .filter(|&m| legal_moves(grid, corner)[m].is_some())
            .collect();
        assert_eq!(legal.len(), 2);
        // `V = -E|d|_1`: staying in the corner keeps the mass as far as it is, every move onto
        // the grid brings it nearer, so staying put scores best unless it is left out.
        let mut kernel = vec![0.0f32; F];
        kernel[1] = -1.0;
        let net = Mlp::from_network(&Network {
            layers: vec![Dense {
                inputs: F,
                outputs: 1,
                kernel,
                bias: vec![0.0],
            }],
            symmetry: Symmetry::None,
        })
        .unwrap();
        let hits = pool.slots / 4;
        let v = values(&net, &pool.successors);
        let unmasked: Vec<f32> = (0..4)
            .map(|m| {
                1.0 + (0..hits)
                    .map(|h| pool.p[m * hits + h] * v[m * hits + h])
                    .sum::<f32>()
            })
            .collect();
        let best_any = (0..4)
            .min_by(|&a, &b| unmasked[a].total_cmp(&unmasked[b]))
            .unwrap();
        assert!(!legal.contains(&best_any), "{unmasked:?}");
        let best_legal = legal
            .iter()
            .map(|&m| unmasked[m])
            .fold(f32::INFINITY, f32::min);
        assert_eq!(bellman_targets(&net, &pool, None), vec![best_legal]);
        assert!(legal.contains(&greedy_moves(&net, &pool)[0]));
    }
}
