//! Approximate policy iteration seeded by a heuristic.
//!
//! Where DQN's own ε-greedy searches rarely reach the source (the windy cases: 81×41 cells,
//! searches of hundreds of steps), a value network can instead start from a policy that
//! already finds it. Round 0 runs the base policy `π_0` (a heuristic such as space-aware
//! infotaxis) on searches simulated as the evaluator does, and fits `V` to what it measured
//! from each belief it stood on:
//!
//! `y(b_t) = Σ_{t' ≥ t} p_nf(t') / p_nf(t)`,
//!
//! with `p_nf(t)` the probability of not having found the source before move `t` (marginal
//! searches, where the source is marginalised and hits are drawn from the belief, so that the
//! future of `b_t` is drawn from its own law: `y` is an unbiased sample of `V^{π_0}(b_t)`; in
//! a physical search `p_nf = 1` and `y` counts the steps left). Optionally (`rollouts`) the base
//! policy is also run from every successor `b'_{m,h}` of every kept belief, where the lookahead
//! queries `V`. The fit then goes on with Bellman targets `min_m 1 + Σ_h P(m, h) V⁻(b'_{m,h})`
//! over the beliefs. The next policy is the runtime's one-step lookahead on `V`: policy
//! improvement, exact if `V` were. Each later round collects along the last round's network,
//! kept or not (its own mistakes are where its values are wrong), and refits on every belief
//! so far. Every round's network is evaluated on the same searches as the base policy, and the
//! best round is the output (fewer failures first, then the shorter Mean T, as every solver
//! here selects).
//!
//! Measured (README): on `windy-21x11` the rounds come back to the heuristic's level but not
//! below it, the noise of single search times being too large for a lookahead that compares
//! moves a fraction of a step apart; the output is a network that finds the source, from which
//! DQN (`Trainer::starting_from`) with a low ε goes below the heuristic quickly.
//!
//! **Distillation** ([`Teacher`]): the same rounds fit `V` to a trained network's values
//! instead of measured steps to go, `y(b) = V^teacher(b)` averaged over the teacher's symmetry
//! group, on every belief collected so far (and optionally on their successors, where the
//! lookahead queries `V`): round 0 along the teacher's searches, later rounds along the
//! student's own, whose mistakes take it where the teacher never goes (DAgger, Ross et al.
//! 2011). A small network can so learn a large one's values without its search times' noise.
//!
//! Beliefs are kept with probability `keep` (consecutive beliefs of a search are alike) and
//! only while `p_nf(t) >= min_p_not_found`: a marginal search stops once `p_nf < 1e-6`, which
//! leaves out `(p_nf(end) / p_nf(t)) V(b_end)` of `y`, small for beliefs far from the end.
//! Searches that fail (`Tmax`, stuck) give no measured targets, only beliefs for the Bellman
//! targets, and neither do rollouts that fail. Each minibatch sees every
//! belief through a random element of the case's symmetry group, as DQN's experience does.

use crate::error::{Context, Result, bail, ensure};
use plume_runtime::belief::{Belief, PROBABILITY_FLOOR};
use plume_runtime::case::Case;
use plume_runtime::file::WeightType;
use plume_runtime::grid::{Action, Cell, Symmetry};
use plume_runtime::model::Likelihood;
use plume_runtime::prior::InitialHits;
use rand_core::RngCore;
use rayon::prelude::*;
use serde::Serialize;

use super::lookahead::{Lookahead, State};
use super::mlp::{Activations, Adam, Inputs, Mlp};
use super::train::{Trainer, part_gradient, sample_indices};
use crate::eval::episode::{self, Buffers, End, Mode, NEAR_CERTAIN, Setup};
use crate::eval::selection::{Evaluation, FileEvaluator};
use crate::io::policy_file::default_symmetry;
use plume_host::policy::{LoadedFile, PolicySpec, Tables};
use plume_host::rng::{SimRng, Stream, derived_seed, stream, uniform};

/// Parts each minibatch is split into (one per core of the machines this is made for).
const PARTS: usize = 2;
/// Family tag of the collection seeds (apart from evaluation seeds, which are small).
const COLLECTION_TAG: u64 = 0x4150_495f_434f_4c4c; // "API_COLL"
/// Family tag of the failure-mining seeds.
const FAILURE_TAG: u64 = 0x4150_495f_4641_494c; // "API_FAIL"
/// Family tag of the rollout seeds.
const ROLLOUT_TAG: u64 = 0x4150_495f_524f_4c4c; // "API_ROLL"

/// Beliefs a policy stood on and the steps it then took to find the source.
#[derive(Clone, Debug, Default)]
pub struct Samples {
    /// The beliefs.
    pub states: Vec<State>,
    /// For each, `Σ_{t' >= t} p_nf(t') / p_nf(t)`: the policy's measured steps to go.
    pub targets: Vec<f32>,
    /// Beliefs of searches that did not succeed (`Tmax` or stuck): their sums are cut short,
    /// so they carry no measured target, but Bellman targets can be fitted on them.
    pub unmeasured: Vec<State>,
}

impl Samples {
    /// Number of beliefs with a measured target.
    pub fn len(&self) -> usize {
        self.states.len()
    }

    /// True if there are none with a measured target.
    pub fn is_empty(&self) -> bool {
        self.states.is_empty()
    }

    /// Appends `other`.
    pub fn extend(&mut self, other: Samples) {
        self.states.extend(other.states);
        self.targets.extend(other.targets);
        self.unmeasured.extend(other.unmeasured);
    }

    /// The targets' mean.
    pub fn mean_target(&self) -> f64 {
        self.targets.iter().map(|&t| f64::from(t)).sum::<f64>() / self.len().max(1) as f64
    }
}

/// How beliefs are collected along a policy's searches.
#[derive(Clone, Debug)]
pub struct Collection {
    /// Searches per round.
    pub episodes: u64,
    /// Probability of keeping each visited belief.
    pub keep: f64,
    /// Beliefs with a lower probability of not having found the source are left out.
    pub min_p_not_found: f64,
    /// How searches are simulated.
    pub mode: Mode,
    /// Seed of the run (each round derives its searches' seed from it).
    pub seed: u64,
}

/// What one collection measured.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct Collected {
    /// Searches run.
    pub episodes: u64,
    /// Of which ended without success (their beliefs have no measured target).
    pub failed: u64,
    /// Beliefs visited.
    pub visited: u64,
    /// Beliefs kept (with or without a measured target).
    pub kept: u64,
    /// The searches' mean `Σ_t p_nf(t)` (failed ones cut at their end): the policy's Mean T
    /// on them, failures included.
    pub mean_t: f64,
    /// Failed searches among the failure-mining ones ([`Plan::failure_searches`]), whose
    /// beliefs were added.
    pub mined_failures: u64,
}

/// The seed of round `round`'s searches in a run seeded with `seed` (episode `i` of the
/// collection is episode `i` of an evaluation with this seed).
pub const fn collection_seed(seed: u64, round: u64) -> u64 {
    derived_seed(seed, COLLECTION_TAG, round)
}

/// Beliefs along `collection.episodes` searches of `policy` on `case`, with their targets;
/// round `round` of a run draws its own searches. The result depends on the seed and round
/// only, not on the threads.
pub fn collect(
    case: &Case,
    policy: PolicySpec<'_>,
    collection: &Collection,
    round: u64,
) -> Result<(Samples, Collected)> {
    collect_along(
        case,
        policy,
        collection,
        collection_seed(collection.seed, round),
        false,
    )
}

/// The seed of round `round`'s failure-mining searches in a run seeded with `seed`.
pub const fn failure_seed(seed: u64, round: u64) -> u64 {
    derived_seed(seed, FAILURE_TAG, round)
}

/// The beliefs of the searches of `policy` among `episodes` (drawn apart from the regular
/// collection's) that fail: failure mining for round `round`. Only `unmeasured` is filled.
pub fn collect_failures(
    case: &Case,
    policy: PolicySpec<'_>,
    collection: &Collection,
    episodes: u64,
    round: u64,
) -> Result<(Samples, Collected)> {
    let mining = Collection {
        episodes,
        ..collection.clone()
    };
    collect_along(
        case,
        policy,
        &mining,
        failure_seed(collection.seed, round),
        true,
    )
}

fn collect_along(
    case: &Case,
    policy: PolicySpec<'_>,
    collection: &Collection,
    seed: u64,
    failures_only: bool,
) -> Result<(Samples, Collected)> {
    ensure!(
        collection.keep > 0.0 && collection.keep <= 1.0,
        "the share of beliefs kept must be in (0, 1]"
    );
    let tables = Tables::<f64>::new(case)?;
    let initial_hits = InitialHits::of(case);
    let setup = Setup {
        case,
        lik: tables.likelihood(),
        initial_hits: &initial_hits,
        policy,
        compare: None,
        seed,
    };
    let per_episode: Vec<(Samples, u64, bool, Option<f64>)> = (0..collection.episodes)
        .into_par_iter()
        .map_init(
            || Buffers::<f64>::new(case, &policy, None),
            |buffers, i| {
                let mut keep_rng = stream(seed, i, Stream::Exploration);
                // (p_nf, the belief if kept) for every decision.
                let mut visits: Vec<(f64, Option<State>)> = Vec::new();
                let outcome = episode::run_visiting(
                    &setup,
                    i,
                    collection.mode,
                    buffers,
                    None,
                    None,
                    &mut |belief, p_not_found| {
                        let kept = uniform(&mut keep_rng) < collection.keep
                            && p_not_found >= collection.min_p_not_found;
                        let state = kept.then(|| State {
                            probs: belief.probabilities().to_vec(),
                            agent: belief.agent(),
                        });
                        visits.push((p_not_found, state));
                    },
                );
                let visited = visits.len() as u64;
                let mut samples = Samples::default();
                match outcome.end {
                    End::RuntimeError => return (samples, visited, true, None),
                    End::Success if failures_only => {
                        return (samples, visited, false, Some(outcome.t_mean));
                    }
                    End::Success => {}
                    End::MaxSteps | End::Stuck => {
                        samples.unmeasured = visits.into_iter().filter_map(|(_, s)| s).collect();
                        return (samples, visited, true, Some(outcome.t_mean));
                    }
                }
                // Suffix sums of p_nf: the expected steps left from each belief, times its p_nf.
                let mut to_go = 0.0;
                for (p_nf, state) in visits.into_iter().rev() {
                    to_go += p_nf;
                    if let Some(state) = state {
                        samples.states.push(state);
                        samples.targets.push((to_go / p_nf) as f32);
                    }
                }
                samples.states.reverse();
                samples.targets.reverse();
                (samples, visited, false, Some(to_go))
            },
        )
        .collect();
    let mut stats = Collected {
        episodes: collection.episodes,
        ..Collected::default()
    };
    let mut samples = Samples::default();
    let (mut t_sum, mut simulated) = (0.0, 0u64);
    for (s, visited, failed, t_mean) in per_episode {
        stats.visited += visited;
        stats.failed += u64::from(failed);
        // A search the runtime refused has no search time.
        if let Some(t) = t_mean {
            t_sum += t;
            simulated += 1;
        }
        samples.extend(s);
    }
    stats.mean_t = t_sum / simulated.max(1) as f64;
    stats.kept = (samples.len() + samples.unmeasured.len()) as u64;
    Ok((samples, stats))
}

/// The successors `b'_{m,h}` of every belief of `from`, each with the steps `policy` then took
/// to find the source in one search from it (a rollout): samples of `V^policy` exactly where
/// the one-step lookahead of a network queries it. Successors of probability at most the
/// runtime's floor, or where the move surely finds the source, are left out. Round `round` of
/// a run seeded with `seed` draws its own rollouts; threads do not change the result.
pub fn rollouts(
    case: &Case,
    policy: PolicySpec<'_>,
    from: &[State],
    mode: Mode,
    seed: u64,
    round: u64,
) -> Result<Samples> {
    let tables = Tables::<f64>::new(case)?;
    let lik = tables.likelihood();
    let initial_hits = InitialHits::of(case);
    let setup = Setup {
        case,
        lik,
        initial_hits: &initial_hits,
        policy,
        compare: None,
        seed: derived_seed(seed, ROLLOUT_TAG, round),
    };
    let hits = case.hit_values();
    let slots = 4 * hits as u64;
    let per_state: Vec<Result<Samples>> = from
        .par_iter()
        .enumerate()
        .map_init(
            || (Buffers::<f64>::new(case, &policy, None), Vec::new()),
            |(buffers, storage), (j, state)| {
                let mut out = Samples::default();
                for_each_successor(case, &lik, state, storage, |slot, cell, belief| {
                    let index = j as u64 * slots + slot as u64;
                    let outcome = episode::run_visiting(
                        &setup,
                        index,
                        mode,
                        buffers,
                        Some((belief.probabilities(), cell)),
                        None,
                        &mut |_, _| {},
                    );
                    // A rollout that did not succeed has no search time to learn from.
                    if outcome.end == End::Success {
                        out.states.push(State {
                            probs: belief.probabilities().to_vec(),
                            agent: cell,
                        });
                        out.targets.push(outcome.t_mean as f32);
                    }
                })?;
                Ok(out)
            },
        )
        .collect();
    let mut samples = Samples::default();
    for s in per_state {
        samples.extend(s?);
    }
    Ok(samples)
}

/// How a network is fitted to collected beliefs.
#[derive(Clone, Debug)]
pub struct Fit {
    /// Gradient steps on the measured steps to go (Monte Carlo targets).
    pub measured_steps: usize,
    /// Then gradient steps on Bellman targets `min_m 1 + Σ_h P(m, h) V⁻(b'_{m,h})` over the
    /// same beliefs, `V⁻` a delayed copy of the network (DQN's target, on a fixed set).
    pub bellman_steps: usize,
    /// Copy the network to `V⁻` every this many Bellman steps.
    pub target_sync: usize,
    /// Minibatch size.
    pub minibatch: usize,
    /// Adam's learning rate.
    pub learning_rate: f32,
    /// The weights the network is shipped with. [`WeightType::I8`]: quantisation-aware,
    /// each step's forward pass and gradient at [`Mlp::quantised`] (the Bellman targets'
    /// delayed network too), the gradient applied to the `f32` weights; and [`iterate`]
    /// collects along, evaluates and selects each round's `i8` copy.
    pub weights: WeightType,
}

/// What fitting measured: the mean loss over each tenth of each phase.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Losses {
    /// On measured targets.
    pub measured: Vec<f64>,
    /// On Bellman targets.
    pub bellman: Vec<f64>,
}

/// The gradient (scaled by `weight`) and weighted loss of one part of a minibatch on the
/// measured targets, each belief seen through element `k` of the group.
fn measured_part_gradient(
    net: &Mlp,
    look: &Lookahead<'_>,
    group: Symmetry,
    samples: &Samples,
    part: &[(usize, usize)],
    weight: f32,
) -> (Vec<f32>, f64) {
    let grid = look.case().grid();
    let n = look.window_len();
    let mut x = vec![0.0f32; part.len() * n];
    let mut starts = Vec::with_capacity(part.len());
    let mut targets = Vec::with_capacity(part.len());
    for (row, &(i, k)) in part.iter().enumerate() {
        let seen = samples.states[i].transformed(grid, group, k);
        starts.push(look.write_input(&seen, &mut x[row * n..(row + 1) * n]));
        targets.push(samples.targets[i]);
    }
    let inputs = Inputs {
        values: &x,
        width: n,
        starts: &starts,
    };
    let mut grad = vec![0.0f32; net.parameters()];
    let mut acts = Activations::default();
    let loss = net.mse_gradient(inputs, &targets, weight, &mut acts, &mut grad);
    (grad, loss * f64::from(weight))
}

/// Sums the parts' gradients and losses.
fn sum_parts(
    parameters: usize,
    parts: impl IntoIterator<Item = (Vec<f32>, f64)>,
) -> (Vec<f32>, f64) {
    let mut grad = vec![0.0f32; parameters];
    let mut loss = 0.0;
    for (g, l) in parts {
        for (a, b) in grad.iter_mut().zip(&g) {
            *a += b;
        }
        loss += l;
    }
    (grad, loss)
}

/// Means over ten equal spans of `losses` (fewer if there are fewer losses).
fn tenths(losses: &[f64]) -> Vec<f64> {
    let span = losses.len().div_ceil(10).max(1);
    losses
        .chunks(span)
        .map(|c| c.iter().sum::<f64>() / c.len() as f64)
        .collect()
}

/// The network as `weights` compute with it: `net` itself for `f32`, its rounded copy for
/// `i8` (where a quantisation-aware step takes its gradient).
fn shipped(net: &Mlp, weights: WeightType) -> std::borrow::Cow<'_, Mlp> {
    match weights {
        WeightType::F32 => std::borrow::Cow::Borrowed(net),
        WeightType::I8 => std::borrow::Cow::Owned(net.quantised()),
    }
}

/// Fits `net` by minibatch Adam on the mean squared error: first to the measured steps to go
/// of `measured` (each belief seen through a random element of `group`), then to Bellman
/// targets over `states`.
pub fn fit(
    net: &mut Mlp,
    look: &Lookahead<'_>,
    group: Symmetry,
    measured: &Samples,
    states: &[State],
    settings: &Fit,
    rng: &mut SimRng,
) -> Result<Losses> {
    ensure!(
        (settings.measured_steps == 0 || !measured.is_empty())
            && (settings.bellman_steps == 0 || !states.is_empty()),
        "no beliefs to fit on"
    );
    ensure!(
        settings.minibatch >= PARTS && settings.target_sync >= 1,
        "a minibatch of at least {PARTS} and a target sync of at least 1"
    );
    let mut adam = Adam::new(net.parameters(), settings.learning_rate);
    let check = |net: &Mlp, loss: f64, phase: &str, step: usize| {
        ensure!(
            loss.is_finite() && net.params().iter().all(|w| w.is_finite()),
            "fitting diverged at {phase} step {step} (loss {loss}); try a lower --learning-rate"
        );
        Ok(())
    };
    let mut measured_losses = Vec::with_capacity(settings.measured_steps);
    for step in 0..settings.measured_steps {
        let batch: Vec<(usize, usize)> = sample_indices(measured.len(), settings.minibatch, rng)
            .into_iter()
            .map(|i| (i, (rng.next_u64() % group.copies() as u64) as usize))
            .collect();
        let part_len = batch.len().div_ceil(PARTS);
        let at = shipped(net, settings.weights);
        let parts: Vec<(Vec<f32>, f64)> = batch
            .par_chunks(part_len)
            .map(|part| {
                let weight = part.len() as f32 / batch.len() as f32;
                measured_part_gradient(&at, look, group, measured, part, weight)
            })
            .collect();
        drop(at);
        let (grad, loss) = sum_parts(net.parameters(), parts);
        adam.step(net, &grad);
        check(net, loss, "measured", step + 1)?;
        measured_losses.push(loss);
    }
    let mut bellman = Vec::with_capacity(settings.bellman_steps);
    let mut target = net.clone();
    for step in 0..settings.bellman_steps {
        let at = shipped(net, settings.weights);
        if step % settings.target_sync == 0 {
            target.clone_from(&at);
        }
        let batch = sample_indices(states.len(), settings.minibatch, rng);
        let part_len = batch.len().div_ceil(PARTS);
        let parts: Vec<Result<(Vec<f32>, f64)>> = batch
            .par_chunks(part_len)
            .map(|indices| {
                let weight = indices.len() as f32 / batch.len() as f32;
                part_gradient(&at, &target, look, states, indices, weight)
            })
            .collect();
        drop(at);
        let parts = parts.into_iter().collect::<Result<Vec<_>>>()?;
        let (grad, loss) = sum_parts(net.parameters(), parts);
        adam.step(net, &grad);
        check(net, loss, "Bellman", step + 1)?;
        bellman.push(loss);
    }
    Ok(Losses {
        measured: tenths(&measured_losses),
        bellman: tenths(&bellman),
    })
}

/// What a run of approximate policy iteration does.
#[derive(Clone, Debug)]
pub struct Plan {
    /// Hidden layer widths of the value network.
    pub hidden: Vec<usize>,
    /// Rounds of collection and fitting.
    pub rounds: usize,
    /// Collection along each round's policy.
    pub collection: Collection,
    /// Fitting of each round's network.
    pub fit: Fit,
    /// Measure the base policy from the successors of every kept belief (rollouts), so that
    /// `V` approaches `V^base` where the lookahead queries it, and the policy the run
    /// converges to is the base policy's one-step improvement.
    pub rollouts: bool,
    /// A network to start from (an earlier run's output, to go on with it) instead of one
    /// initialised at random; round 0 then collects along its policy.
    pub init: Option<Mlp>,
    /// Distillation: fit `V` to this network's values instead of measured steps to go.
    pub teacher: Option<Teacher>,
    /// Failure mining: each round also runs this many searches of the policy it collects
    /// along and keeps the beliefs of those that fail (`Tmax`, stuck), with the collection's
    /// share. Failures rare enough to matter (1e-3 and below) seldom occur among a round's
    /// collected searches, so without this the fit hardly ever sees where the policy loops.
    pub failure_searches: u64,
    /// Failure probability up to which rounds are compared on Mean T alone (the selection
    /// rule of [`Evaluation::better_than_at`]).
    pub acceptable_p_fail: f64,
    /// Evaluate the base policy (or teacher) on the evaluator's searches, to report whether
    /// the output beats it; a paper-size teacher's evaluation can cost more than the rounds.
    pub evaluate_base: bool,
}

/// A value network whose values are the targets (distillation): every belief every round
/// collects, along the teacher's searches in round 0 and along the student's own afterwards
/// (where its mistakes take it, as DAgger), is labelled with the teacher's `V`, averaged over
/// the group its policy averages over, so that the student learns the value the teacher's
/// decisions use. Bellman steps may follow as without a teacher.
#[derive(Clone, Debug)]
pub struct Teacher {
    /// The network.
    pub net: Mlp,
    /// The group its policy averages `V` over.
    pub group: Symmetry,
    /// Label every successor `b'_{m,h}` of every collected belief too: where the student's
    /// one-step lookahead queries `V`, so where its decisions are made.
    pub successors: bool,
}

/// Calls `visit(slot, cell, b')` for every successor `b'_{m,h}` of `state` that the lookahead
/// weighs (slot `m · hit_values + h`): of probability above the runtime's floor, where the
/// move does not surely find the source. `storage` holds each successor in turn.
fn for_each_successor(
    case: &Case,
    lik: &Likelihood<'_, f64>,
    state: &State,
    storage: &mut Vec<f64>,
    mut visit: impl FnMut(usize, Cell, &Belief<'_, f64>),
) -> Result<()> {
    let grid = case.grid();
    let hits = case.hit_values();
    for (m, action) in Action::ALL.into_iter().enumerate() {
        let cell = grid.step_or_stay(state.agent, action);
        for h in 0..hits {
            storage.clear();
            storage.extend_from_slice(&state.probs);
            let mut belief = Belief::from_storage_checked(grid, state.agent, storage)
                .map_err(|e| crate::error::invalid!("successor: {e}"))?;
            if belief.p_end(cell) > 1.0 - NEAR_CERTAIN {
                continue;
            }
            // An impossible or negligible branch: the lookahead gives it no weight.
            if matches!(belief.observe(lik, cell, h), Ok(z) if z > PROBABILITY_FLOOR) {
                visit(m * hits + h, cell, &belief);
            }
        }
    }
    Ok(())
}

/// The successors `b'_{m,h}` of every belief of `from` that the lookahead weighs: those of
/// probability above the runtime's floor, where the move does not surely find the source.
pub fn successor_states(case: &Case, from: &[State]) -> Result<Vec<State>> {
    let tables = Tables::<f64>::new(case)?;
    let lik = tables.likelihood();
    let per_state: Vec<Result<Vec<State>>> = from
        .par_iter()
        .map_init(Vec::new, |storage, state| {
            let mut out = Vec::new();
            for_each_successor(case, &lik, state, storage, |_, cell, belief| {
                out.push(State {
                    probs: belief.probabilities().to_vec(),
                    agent: cell,
                });
            })?;
            Ok(out)
        })
        .collect();
    let mut states = Vec::new();
    for s in per_state {
        states.extend(s?);
    }
    Ok(states)
}

/// `teacher`'s value of every state of `states`, averaged over its group: the targets of a
/// distillation. Batched, so that the teacher's weights stream once per batch.
pub fn teacher_values(teacher: &Teacher, look: &Lookahead<'_>, states: &[State]) -> Vec<f32> {
    const BATCH: usize = 32;
    let grid = look.case().grid();
    let n = look.window_len();
    let copies = teacher.group.copies();
    states
        .par_chunks(BATCH)
        .map_init(Activations::default, |acts, chunk| {
            let mut x = vec![0.0f32; chunk.len() * copies * n];
            let mut starts = Vec::with_capacity(chunk.len() * copies);
            for (row, (state, k)) in chunk
                .iter()
                .flat_map(|s| (0..copies).map(move |k| (s, k)))
                .enumerate()
            {
                let seen = state.transformed(grid, teacher.group, k);
                starts.push(look.write_input(&seen, &mut x[row * n..(row + 1) * n]));
            }
            let inputs = Inputs {
                values: &x,
                width: n,
                starts: &starts,
            };
            let v = teacher.net.forward(inputs, acts);
            v.chunks_exact(copies)
                .map(|c| c.iter().sum::<f32>() / copies as f32)
                .collect::<Vec<f32>>()
        })
        .flatten_iter()
        .collect()
}

/// One round's record.
#[derive(Clone, Debug, Serialize)]
pub struct Round {
    /// Its index (0: fitted to the base policy's searches).
    pub round: usize,
    /// The policy whose searches it collected beliefs along.
    pub collected_along: String,
    /// What the collection measured (this round's searches only).
    pub collected: Collected,
    /// Beliefs with measured steps to go of the base policy (every round's so far).
    pub measured: usize,
    /// Beliefs its Bellman targets were fitted on (this round's and every earlier round's).
    pub samples: usize,
    /// The fit's losses.
    pub losses: Losses,
    /// The network's evaluation.
    pub evaluation: Evaluation,
    /// Whether it is the best round so far.
    pub kept: bool,
    /// Seconds the round took, evaluation included.
    pub seconds: f64,
}

/// The outcome of a run.
#[derive(Clone, Debug)]
pub struct Outcome {
    /// The base policy's evaluation, on the evaluator's searches (`None`: not asked for).
    pub base: Option<Evaluation>,
    /// Every round.
    pub rounds: Vec<Round>,
    /// The best round's network (the output, whether or not it beats the base policy).
    pub best: Option<(usize, Mlp)>,
    /// The selection's failure threshold ([`Plan::acceptable_p_fail`]).
    pub acceptable_p_fail: f64,
}

impl Outcome {
    /// Whether the best round's network evaluated better than the base policy (`None`: the
    /// base was not evaluated).
    pub fn beats_base(&self) -> Option<bool> {
        let base = self.base.as_ref()?;
        Some(self.best.as_ref().is_some_and(|&(r, _)| {
            self.rounds[r]
                .evaluation
                .better_than_at(base, self.acceptable_p_fail)
        }))
    }
}

/// Runs `plan` from `base` on `case`, evaluating every round's network with `evaluator`;
/// `on_round` sees each round, and the network when it is the new best (to write it as the
/// run goes).
pub fn iterate(
    case: &Case,
    base: PolicySpec<'_>,
    plan: &Plan,
    evaluator: &FileEvaluator,
    mut on_round: impl FnMut(&Round, Option<&Mlp>) -> Result<()>,
) -> Result<Outcome> {
    if plan.hidden.is_empty() || plan.hidden.contains(&0) {
        bail!("at least one hidden layer, all of positive width");
    }
    ensure!(
        (0.0..1.0).contains(&plan.acceptable_p_fail),
        "the acceptable failure probability must be in [0, 1)"
    );
    ensure!(
        !(plan.rollouts && plan.teacher.is_some()),
        "rollouts measure the base policy; a teacher's values replace them"
    );
    let tables = Tables::<f64>::new(case)?;
    let look = Lookahead::new(*case, tables.likelihood());
    let group = default_symmetry(case);
    let mut widths = vec![look.input_len()];
    widths.extend(&plan.hidden);
    widths.push(1);
    let mut rng = stream(plan.collection.seed, 0, Stream::Training);
    let base_eval = if plan.evaluate_base {
        Some(evaluator.evaluate_policy(base)?)
    } else {
        None
    };
    let mut best: Option<(usize, Mlp)> = None;
    let mut best_eval: Option<Evaluation> = None;
    // The base policy's beliefs with their measured steps to go, and every belief so far.
    let (mut measured, mut states) = (Samples::default(), Vec::<State>::new());
    // The last round's network and its policy file.
    let mut last: Option<(Mlp, Vec<u8>)> = match &plan.init {
        Some(net) => {
            ensure!(
                net.widths().first() == Some(&look.input_len()) && net.widths().last() == Some(&1),
                "the initial network does not take this case's input"
            );
            Some((
                net.clone(),
                Trainer::policy_file(net, case, plan.fit.weights)?,
            ))
        }
        None => None,
    };
    let mut rounds = Vec::with_capacity(plan.rounds);
    for round in 0..plan.rounds {
        let clock = std::time::Instant::now();
        // Round 0 collects along the base policy (or the initial network's); every later
        // round along the last round's network, kept or not: its own mistakes are where the
        // lookahead needs better values.
        let loaded = match &last {
            Some((_, bytes)) => Some(LoadedFile::new(bytes, "api policy".into(), case)?),
            None => None,
        };
        let (policy, collected_along) = match &loaded {
            Some(file) if round == 0 => (PolicySpec::File(file), "the initial network".into()),
            Some(file) => (PolicySpec::File(file), format!("round {}", round - 1)),
            None => (base, base.name().to_string()),
        };
        let (mut new, mut collected) = collect(case, policy, &plan.collection, round as u64)
            .with_context(|| format!("round {round}: collecting beliefs"))?;
        if plan.failure_searches > 0 {
            let (failed, mined) = collect_failures(
                case,
                policy,
                &plan.collection,
                plan.failure_searches,
                round as u64,
            )
            .with_context(|| format!("round {round}: failure mining"))?;
            collected.mined_failures = mined.failed;
            new.unmeasured.extend(failed.unmeasured);
        }
        if plan.rollouts {
            let successors = rollouts(
                case,
                base,
                &new.states,
                plan.collection.mode,
                plan.collection.seed,
                round as u64,
            )
            .with_context(|| format!("round {round}: rollouts"))?;
            measured.extend(successors);
        }
        if let Some(teacher) = &plan.teacher {
            let mut labelled: Vec<State> =
                new.states.iter().chain(&new.unmeasured).cloned().collect();
            if teacher.successors {
                let successors = successor_states(case, &labelled)
                    .with_context(|| format!("round {round}: successors"))?;
                labelled.extend(successors);
            }
            let targets = teacher_values(teacher, &look, &labelled);
            measured.extend(Samples {
                states: labelled,
                targets,
                unmeasured: Vec::new(),
            });
        } else if round == 0 && plan.init.is_none() {
            // The beliefs' own steps to go are the base policy's values only along its own
            // searches.
            measured.extend(Samples {
                unmeasured: Vec::new(),
                ..new.clone()
            });
        }
        states.extend(new.states.iter().cloned());
        states.extend(new.unmeasured);
        let mut fitted = match last.take() {
            // Warm start: later rounds refine the value on every belief collected so far.
            Some((n, _)) => n,
            None => {
                let mut n = Mlp::glorot(&widths, &mut rng)?;
                n.set_output_bias(measured.mean_target() as f32);
                n
            }
        };
        let settings = Fit {
            // Without rollouts, measured steps to go are the base policy's values in round 0
            // only; later rounds refine with Bellman targets.
            measured_steps: if (round == 0 && plan.init.is_none())
                || plan.rollouts
                || plan.teacher.is_some()
            {
                plan.fit.measured_steps
            } else {
                0
            },
            ..plan.fit.clone()
        };
        let losses = fit(
            &mut fitted,
            &look,
            group,
            &measured,
            &states,
            &settings,
            &mut rng,
        )
        .with_context(|| format!("round {round}: fitting"))?;
        // What is collected along, evaluated and selected is the copy to be shipped.
        let bytes = Trainer::policy_file(&fitted, case, plan.fit.weights)?;
        let evaluation = evaluator.evaluate(&bytes, &format!("api round {round}"))?;
        let kept = best_eval.is_none_or(|b| evaluation.better_than_at(&b, plan.acceptable_p_fail));
        let record = Round {
            round,
            collected_along,
            collected,
            measured: measured.len(),
            samples: states.len(),
            losses,
            evaluation,
            kept,
            seconds: clock.elapsed().as_secs_f64(),
        };
        on_round(&record, kept.then_some(&fitted))?;
        rounds.push(record);
        if kept {
            best_eval = Some(evaluation);
            best = Some((round, fitted.clone()));
        }
        last = Some((fitted, bytes));
    }
    Ok(Outcome {
        base: base_eval,
        rounds,
        best,
        acceptable_p_fail: plan.acceptable_p_fail,
    })
}
