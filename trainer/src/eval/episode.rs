//! One evaluated episode, in the reference's two ways.
//!
//! - **Marginal** (the paper's estimator): no source is drawn. Each step the policy moves the
//!   agent to `c`, `p_end = b(c)` is booked as `f(t) += p_nf p_end`, `T_mean += p_nf`,
//!   `p_nf *= 1 - p_end`; a hit is drawn from `Σ_s b~(s) Pr(h | s)` (`b~`: `b` without `c`,
//!   renormalised) and the belief updated. The episode ends when `p_nf < 1e-6` or
//!   `p_end > 1 - 1e-10` (success), at `Tmax` steps or when stuck (failure).
//! - **Physical** (what a robot lives): a true source is drawn from `b0`, hits are drawn from
//!   `Pr(h | agent - source)`, and the episode ends when the agent reaches the source.
//!
//! In both, cumulative hits are credited before the step's own hit, and the initial hit `h0`
//! is not counted.

use plume_runtime::Real;
use plume_runtime::belief::Belief;
use plume_runtime::case::{Case, STUCK_STEPS};
use plume_runtime::grid::Cell;
use plume_runtime::model::Likelihood;
use plume_runtime::prior::{InitialHits, initial_belief};

use plume_host::policy::PolicySpec;
use plume_host::rng::{SimRng, Stream, pick, stream, uniform};
use plume_runtime::policy::Policy;

/// The episode ends with success once the probability of not having found the source is
/// below this.
pub const STOP_P_NOT_FOUND: f64 = 1e-6;
/// A move with `p_end` above `1 - this` ends the episode (the source is there).
pub const NEAR_CERTAIN: f64 = 1e-10;

/// How an episode is simulated.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Source marginalised exactly, hits drawn from the belief (the paper's estimator).
    Marginal,
    /// A true source drawn from `b0`, hits drawn from it.
    Physical,
}

/// Why an episode stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum End {
    /// Found (physical) or almost surely found (marginal).
    Success,
    /// `Tmax` steps without success.
    MaxSteps,
    /// Oscillating between two cells for more than `STUCK_STEPS` steps (isotropic cases).
    Stuck,
    /// The runtime refused a decision or an update (reported, counted as a failure).
    RuntimeError,
}

/// What one episode contributes to the statistics.
#[derive(Clone, Debug)]
pub struct Outcome {
    /// `f(t)`, the probability of finding the source at step `t` (index `t`).
    pub pdf_t: Vec<f64>,
    /// The probability of finding the source with `h` cumulative hits (index `h`).
    pub pdf_hits: Vec<f64>,
    /// This episode's expected search time `Σ_t p_nf(t)` (marginal) or `T` (physical).
    pub t_mean: f64,
    /// Steps simulated.
    pub steps: u32,
    /// Why it stopped.
    pub end: End,
    /// The initial hit.
    pub h0: usize,
    /// Decisions the comparison policy was asked for, and how many it made like the policy.
    pub compared: (u32, u32),
}

/// One step of a recorded physical episode.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct TrajectoryStep {
    /// Cell after the move.
    pub cell: Cell,
    /// Hits observed there (0 on the final, source-finding step).
    pub hits: u8,
}

/// A recorded physical episode (for `plume plot trajectory`).
#[derive(Clone, Debug, serde::Serialize)]
pub struct Trajectory {
    /// The true source.
    pub source: Cell,
    /// Start cell.
    pub start: Cell,
    /// The initial hit.
    pub h0: usize,
    /// Every step.
    pub steps: Vec<TrajectoryStep>,
    /// True if the source was reached.
    pub found: bool,
}

/// Per-thread storage reused across episodes (fully overwritten by each one).
pub struct Buffers<T: Real> {
    belief: Vec<T>,
    scratch: Vec<T>,
    scratch_f32: Vec<f32>,
    compare_scratch: Vec<T>,
    compare_scratch_f32: Vec<f32>,
}

impl<T: Real> Buffers<T> {
    /// Buffers for `policy` on `case`.
    pub fn new(case: &Case, policy: &PolicySpec<'_>, compare: Option<&PolicySpec<'_>>) -> Self {
        Buffers {
            belief: vec![T::ZERO; case.grid().cells()],
            scratch: vec![T::ZERO; policy.scratch_len(case)],
            scratch_f32: vec![0.0; policy.scratch_f32_len()],
            compare_scratch: vec![T::ZERO; compare.map_or(0, |c| c.scratch_len(case))],
            compare_scratch_f32: vec![0.0; compare.map_or(0, PolicySpec::scratch_f32_len)],
        }
    }
}

/// Everything episodes share: the case, its tables, the policy and the seed.
#[derive(Clone, Copy)]
pub struct Setup<'a, T: Real> {
    /// The case.
    pub case: &'a Case,
    /// Its likelihood tables.
    pub lik: Likelihood<'a, T>,
    /// `Pr(h0)`.
    pub initial_hits: &'a InitialHits,
    /// The policy.
    pub policy: PolicySpec<'a>,
    /// A policy asked for its decision on the same beliefs, to measure agreement (it does not
    /// steer).
    pub compare: Option<PolicySpec<'a>>,
    /// The run's seed.
    pub seed: u64,
}

/// Detects the reference's "stuck" condition: the position two steps ago equals the current
/// one for more than `STUCK_STEPS` consecutive steps.
pub(crate) struct StuckDetector {
    previous: [Option<Cell>; 2],
    repeats: u32,
}

impl StuckDetector {
    pub(crate) fn new(start: Cell) -> Self {
        StuckDetector {
            previous: [None, Some(start)],
            repeats: 0,
        }
    }

    /// Records a move to `cell`; true once the agent is stuck.
    pub(crate) fn push(&mut self, cell: Cell) -> bool {
        if self.previous[0] == Some(cell) {
            self.repeats += 1;
        } else {
            self.repeats = 0;
        }
        self.previous = [self.previous[1], Some(cell)];
        self.repeats > STUCK_STEPS
    }
}

/// Whether a marginal search is over after a move whose cell holds the source with
/// probability `p_end`, `p_not_found` being the probability of not having found it, this
/// move included: the source is almost surely found, or it is in that cell.
pub(crate) fn found_almost_surely(p_not_found: f64, p_end: f64) -> bool {
    p_not_found < STOP_P_NOT_FOUND || p_end > 1.0 - NEAR_CERTAIN
}

fn add_at(v: &mut Vec<f64>, index: usize, value: f64) {
    if v.len() <= index {
        v.resize(index + 1, 0.0);
    }
    v[index] += value;
}

/// Episode `index` of the run, in `mode`.
pub fn run<T: Real>(
    setup: &Setup<'_, T>,
    index: u64,
    mode: Mode,
    buffers: &mut Buffers<T>,
) -> Outcome {
    run_recorded(setup, index, mode, buffers, None)
}

/// Episode `index` of the run, in `mode`; a physical episode's steps are written to `record`
/// when one is given.
pub fn run_recorded<T: Real>(
    setup: &Setup<'_, T>,
    index: u64,
    mode: Mode,
    buffers: &mut Buffers<T>,
    record: Option<&mut Trajectory>,
) -> Outcome {
    run_visiting(setup, index, mode, buffers, None, record, &mut |_, _| {})
}

/// A search that starts from a belief of its own rather than from `b0`: the probabilities
/// (grid layout, normalised again by the runtime) and the agent's cell.
pub type StartBelief<'a> = (&'a [f64], Cell);

/// Episode `index` of the run, in `mode`, calling `visit` with every belief the policy decides
/// on and the probability of not having found the source before that move (always 1 in a
/// physical episode): what a learner that fits the policy's own steps-to-go needs. Without
/// `start` the episode is the same, draw for draw, as [`run`]'s; with it, the search goes on
/// from that belief (the initial hit is still drawn, so that the streams stay aligned, but not
/// used), a physical one with a source drawn from it.
pub fn run_visiting<T: Real>(
    setup: &Setup<'_, T>,
    index: u64,
    mode: Mode,
    buffers: &mut Buffers<T>,
    start: Option<StartBelief<'_>>,
    mut record: Option<&mut Trajectory>,
    visit: &mut dyn FnMut(&Belief<'_, T>, f64),
) -> Outcome {
    let Setup {
        case,
        lik,
        initial_hits,
        policy,
        compare,
        seed,
    } = *setup;
    let grid = case.grid();
    let mut env = stream(seed, index, Stream::Environment);
    let h0 = initial_hits.sample(uniform(&mut env));
    let mut outcome = Outcome {
        pdf_t: vec![0.0],
        pdf_hits: vec![0.0],
        t_mean: 0.0,
        steps: 0,
        end: End::RuntimeError,
        h0,
        compared: (0, 0),
    };
    let belief = match start {
        None => initial_belief(case, &lik, h0, &mut buffers.belief),
        Some((probs, agent)) => {
            for (b, &p) in buffers.belief.iter_mut().zip(probs) {
                *b = T::from_f64(p);
            }
            Belief::from_storage_checked(grid, agent, &mut buffers.belief)
        }
    };
    let Ok(mut belief) = belief else {
        return outcome;
    };
    let start_cell = belief.agent();
    // A physical episode hides a true source, drawn from b0, before the search starts.
    let source = match mode {
        Mode::Marginal => None,
        Mode::Physical => {
            let weights = belief.probabilities().iter().map(|p| p.to_f64());
            Some(grid.cell(pick(weights, uniform(&mut env))))
        }
    };
    if let (Some(r), Some(source)) = (record.as_deref_mut(), source) {
        *r = Trajectory {
            source,
            start: start_cell,
            h0,
            steps: Vec::new(),
            found: false,
        };
    }
    let Ok(mut policy) = policy.instantiate(
        lik,
        &mut buffers.scratch,
        &mut buffers.scratch_f32,
        stream(seed, index, Stream::Policy),
    ) else {
        return outcome;
    };
    let mut compare = match compare {
        Some(spec) => match spec.instantiate(
            lik,
            &mut buffers.compare_scratch,
            &mut buffers.compare_scratch_f32,
            stream(seed, index, Stream::Policy),
        ) {
            Ok(p) => Some(p),
            Err(_) => return outcome,
        },
        None => None,
    };
    let mut stuck = StuckDetector::new(start_cell);
    let (mut p_not_found, mut hits) = (1.0f64, 0usize);
    for t in 1..=case.t_max() {
        visit(&belief, p_not_found);
        let Ok(action) = policy.choose(&belief) else {
            return outcome;
        };
        if let Some(other) = compare.as_mut() {
            outcome.compared.0 += 1;
            outcome.compared.1 += u32::from(other.choose(&belief) == Ok(action));
        }
        let cell = grid.step_or_stay(belief.agent(), action);
        outcome.steps = t;
        // Marginal: the hit is drawn from the belief's prediction, which then observes it
        // (one pass for both). Physical: from the true source's likelihood.
        let observed = match source {
            None => {
                // The source is marginalised: book the chance of finding it on this move.
                let p_end = belief.p_end(cell).to_f64();
                outcome.t_mean += p_not_found;
                add_at(&mut outcome.pdf_t, t as usize, p_not_found * p_end);
                add_at(&mut outcome.pdf_hits, hits, p_not_found * p_end);
                p_not_found *= 1.0 - p_end;
                if found_almost_surely(p_not_found, p_end) {
                    outcome.end = End::Success;
                    return outcome;
                }
                let Ok(prediction) = belief.predict(&lik, cell) else {
                    return outcome;
                };
                let Ok(pr) = prediction.hit_probabilities() else {
                    return outcome;
                };
                let hit = pick_hit(&pr, case.hit_values(), &mut env);
                record_step(record.as_deref_mut(), cell, hit);
                prediction.observe(hit).map(|_| hit)
            }
            Some(source) if cell == source => {
                add_at(&mut outcome.pdf_t, t as usize, 1.0);
                add_at(&mut outcome.pdf_hits, hits, 1.0);
                outcome.t_mean = f64::from(t);
                outcome.end = End::Success;
                if let Some(r) = record.as_deref_mut() {
                    r.steps.push(TrajectoryStep { cell, hits: 0 });
                    r.found = true;
                }
                return outcome;
            }
            Some(source) => {
                let Some(pr) = lik.hit_probabilities(cell, source) else {
                    return outcome;
                };
                let hit = pick_hit(&pr, case.hit_values(), &mut env);
                record_step(record.as_deref_mut(), cell, hit);
                belief.observe(&lik, cell, hit).map(|_| hit)
            }
        };
        let Ok(hit) = observed else {
            return outcome;
        };
        hits += hit;
        if t >= case.t_max() {
            break;
        }
        if case.detects_stuck() && stuck.push(cell) {
            outcome.end = End::Stuck;
            return outcome;
        }
    }
    outcome.end = End::MaxSteps;
    outcome
}

/// The hit of a step, drawn from its probabilities `pr` (the first `hit_values`).
fn pick_hit<T: Real>(pr: &[T], hit_values: usize, env: &mut SimRng) -> usize {
    pick(pr.iter().take(hit_values).map(|p| p.to_f64()), uniform(env))
}

/// Books a step of the search in its trajectory, if one is recorded.
fn record_step(record: Option<&mut Trajectory>, cell: Cell, hit: usize) {
    if let Some(r) = record {
        r.steps.push(TrajectoryStep {
            cell,
            hits: hit as u8,
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stuck_after_more_than_eight_repeats() {
        // Oscillating A, B, A, B, ... from A: the position two steps ago equals the current one
        // from the second move on; the ninth such repeat makes the agent stuck.
        let (a, b) = (Cell::new(3, 3), Cell::new(3, 4));
        let mut detector = StuckDetector::new(a);
        let verdicts: Vec<bool> = (0..10)
            .map(|i| detector.push(if i % 2 == 0 { b } else { a }))
            .collect();
        assert_eq!(
            verdicts,
            [
                false, false, false, false, false, false, false, false, false, true
            ]
        );
    }

    #[test]
    fn moving_on_resets_the_count() {
        let (a, b, c) = (Cell::new(3, 3), Cell::new(3, 4), Cell::new(4, 4));
        let mut detector = StuckDetector::new(a);
        for i in 0..8 {
            assert!(!detector.push(if i % 2 == 0 { b } else { a }));
        }
        assert!(!detector.push(c)); // a new cell breaks the pattern
        // b, c, b, c, ...: repeats 0, 1, ..., 8 over nine moves, stuck on the tenth.
        for i in 0..9 {
            assert!(!detector.push(if i % 2 == 0 { b } else { c }));
        }
        assert!(detector.push(c));
    }
}
