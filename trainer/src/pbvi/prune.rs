//! Shrinking an alpha-vector set to a budget by greedy maximum coverage of sampled beliefs.
//!
//! Choose, one at a time, the vector that most increases `f(C) = Σ_b max_{i ∈ C} α_i · b`
//! over the sampled beliefs `b`. Measured from a floor below every value, `f` is monotone
//! and submodular (a facility-location objective), so the greedy choice is within `1 - 1/e`
//! of the best `K`-subset (Nemhauser, Wolsey & Fisher 1978), and gains only shrink as the
//! choice grows: each round re-scores only the vectors whose stale gain could still win
//! ("lazy greedy", Minoux 1978), which gives the same choice as scoring every vector. The
//! choice stops early once no vector raises any belief's value: every belief then has a
//! vector as good as the best of the whole set.
//!
//! A pruned policy leaves the searches of the full one, into beliefs the sample may lack;
//! [`prune_on_policy`] therefore samples again along the pruned policy's own searches and
//! prunes the full set anew on every sample so far (the idea of DAgger, Ross et al. 2011). What a
//! small set gets wrong is mostly late in a search, where the source is still not found and
//! beliefs are rare: a set that gets stuck there fails, and Mean T (conditional on success)
//! does not show it. Rounds mend some of those beliefs and spoil others, so
//! [`prune_and_select`] evaluates every round's set as the runtime loads it and keeps the
//! best (fewest failures while any fails too often, then the shortest Mean T).
//!
//! [`refine`] then runs Perseus stages restricted to the budget: a stage backs the pruned set
//! up on the sampled beliefs, and greedy coverage chooses the budget again among the old and
//! the new vectors. Backed-up vectors are one step of lookahead over the pruned set, so they
//! repair beliefs that pruning left badly valued.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use crate::error::Result;
use plume_runtime::case::Case;

use super::alpha_set::AlphaSet;
use super::beliefs::{BeliefSet, Collection, collect, collect_along};
use super::model::RelativeModel;
use super::perseus::{BackupOrder, ValueFunction, stage};
use super::solve::{Evaluation, Evaluator};
use crate::eval::episode::Mode;
use plume_host::rng::derived_seed;

/// What pruning did.
#[derive(Clone, Debug, PartialEq)]
pub struct Pruned {
    /// The chosen vectors' indices in the input set, in the order chosen.
    pub chosen: Vec<usize>,
    /// `f` after each choice, relative to the floor.
    pub coverage: Vec<f64>,
    /// `f` of the whole input set, relative to the floor.
    pub full_coverage: f64,
    /// Mean over the beliefs of how much lower their value is with the chosen vectors than
    /// with the whole set (0 when every belief keeps its best vector).
    pub mean_loss: f64,
}

/// A vector and an upper bound of its gain, ordered by the bound (then lower index first).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Candidate {
    gain: f64,
    index: usize,
}

impl Eq for Candidate {}

impl PartialOrd for Candidate {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for Candidate {
    fn cmp(&self, other: &Self) -> Ordering {
        self.gain
            .total_cmp(&other.gain)
            .then_with(|| other.index.cmp(&self.index))
    }
}

/// Chooses at most `budget` vectors of `set` by greedy coverage of `beliefs`.
pub fn greedy_coverage(set: &AlphaSet, beliefs: &BeliefSet, budget: usize) -> Pruned {
    let n = beliefs.len();
    let values = set.value_matrix(beliefs);
    let floor = values.iter().copied().fold(f32::INFINITY, f32::min) - 1.0;
    let row = |i: usize| &values[i * n..(i + 1) * n];
    let mut current = vec![floor; n];
    let gain = |i: usize, current: &[f32]| -> f64 {
        row(i)
            .iter()
            .zip(current)
            .map(|(&v, &c)| f64::from((v - c).max(0.0)))
            .sum()
    };
    let mut full = vec![floor; n];
    for i in 0..set.len() {
        for (b, &v) in full.iter_mut().zip(row(i)) {
            *b = b.max(v);
        }
    }
    let full_coverage = full.iter().map(|&b| f64::from(b - floor)).sum();
    let mut heap: BinaryHeap<Candidate> = (0..set.len())
        .map(|index| Candidate {
            gain: gain(index, &current),
            index,
        })
        .collect();
    let mut chosen = Vec::new();
    let mut coverage = Vec::new();
    let mut total = 0.0f64;
    while chosen.len() < budget {
        let Some(top) = heap.pop() else { break };
        let fresh = gain(top.index, &current);
        // Stale bounds only shrink: if the re-scored gain still beats every other bound, it
        // is the best gain.
        if heap.peek().is_some_and(|next| fresh < next.gain) {
            heap.push(Candidate {
                gain: fresh,
                index: top.index,
            });
            continue;
        }
        if fresh <= 0.0 {
            break;
        }
        for (c, &v) in current.iter_mut().zip(row(top.index)) {
            *c = c.max(v);
        }
        total += fresh;
        chosen.push(top.index);
        coverage.push(total);
    }
    let mean_loss = full
        .iter()
        .zip(&current)
        .map(|(&f, &c)| f64::from(f - c))
        .sum::<f64>()
        / n.max(1) as f64;
    Pruned {
        chosen,
        coverage,
        full_coverage,
        mean_loss,
    }
}

/// How a pruned policy is resampled along its own searches.
#[derive(Clone, Copy, Debug)]
pub struct Resampling {
    /// Rounds of resampling and pruning anew.
    pub rounds: usize,
    /// How the resampling searches are simulated.
    pub mode: Mode,
}

/// The family of the resampling rounds' seeds ([`derived_seed`]): a round's searches are
/// never those of an evaluation with a small seed, such as the selection's.
const RESAMPLE_SEEDS: u64 = 0x7265_7361_6d70_6c65;

/// Greedy coverage of beliefs sampled along `collection` (whose policy is normally `set`'s
/// own), then `resampling.rounds` times: sample as many beliefs again along the searches of
/// the last pruned policy (seeds derived from `collection.seed` and the round) and prune `set`
/// anew on every sample so far.
///
/// Returns every round's pruning, the first on the input policy's sample alone, and the
/// final sample. Rounds do not improve monotonically (a set that repairs the beliefs where
/// the last one went wrong can go wrong elsewhere), so the caller evaluates them all.
pub fn prune_on_policy(
    case: &Case,
    set: &AlphaSet,
    lookahead: bool,
    collection: &Collection<'_>,
    budget: usize,
    resampling: &Resampling,
) -> Result<(Vec<Pruned>, BeliefSet)> {
    let mut beliefs = collect(case, collection)?;
    let mut rounds = vec![greedy_coverage(set, &beliefs, budget)];
    for round in 1..=resampling.rounds {
        let last = rounds.last().expect("the first round");
        let more = collect_along(
            case,
            &set.select(&last.chosen),
            lookahead,
            format!("pruned, round {round}"),
            &Collection {
                seed: derived_seed(collection.seed, RESAMPLE_SEEDS, round as u64),
                mode: resampling.mode,
                ..*collection
            },
        )?;
        beliefs.extend(&more)?;
        rounds.push(greedy_coverage(set, &beliefs, budget));
    }
    Ok((rounds, beliefs))
}

/// `stages` Perseus stages of `set` on `beliefs`, each pruned back to `budget` vectors by
/// greedy coverage of the old and new vectors together; every intermediate set, in order
/// (the caller evaluates them and keeps the best).
pub fn refine(
    model: &RelativeModel,
    set: &AlphaSet,
    beliefs: &BeliefSet,
    budget: usize,
    stages: usize,
) -> Vec<AlphaSet> {
    let mut current = set.clone();
    let mut out = Vec::with_capacity(stages);
    for _ in 0..stages {
        let (next, _) = stage(
            model,
            &ValueFunction::new(current.clone(), beliefs),
            beliefs,
            BackupOrder::BellmanError,
            None,
        );
        let mut union = current.clone();
        for i in 0..next.set.len() {
            union.push(next.set.action(i), next.set.vector(i));
        }
        current = union.select(&greedy_coverage(&union, beliefs, budget).chosen);
        out.push(current.clone());
    }
    out
}

/// A pruned set offered for selection.
#[derive(Clone, Debug)]
pub struct Choice {
    /// What it is: `round R` or `refinement R`.
    pub name: String,
    /// The set.
    pub set: AlphaSet,
    /// Its evaluation (`None` when it was the only candidate, so there was nothing to choose).
    pub evaluation: Option<Evaluation>,
}

/// How [`prune_and_select`] prunes.
#[derive(Clone, Copy, Debug)]
pub struct PrunePlan {
    /// At most this many vectors.
    pub budget: usize,
    /// The rounds along the pruned policies' own searches.
    pub resampling: Resampling,
    /// Perseus stages restricted to the budget, from the best round.
    pub refine_stages: usize,
    /// Their discount (that of the solve which made the set).
    pub gamma: f64,
}

/// [`prune_on_policy`], then [`refine`] from the best round; every candidate is evaluated by
/// `evaluator` unless there is only one, and the best is returned with the number of beliefs
/// sampled. `on_choice` sees every candidate as it is judged, with its pruning for a round.
pub fn prune_and_select(
    case: &Case,
    set: &AlphaSet,
    collection: &Collection<'_>,
    plan: &PrunePlan,
    evaluator: &Evaluator,
    mut on_choice: impl FnMut(&Choice, Option<&Pruned>),
) -> Result<(Choice, usize)> {
    let PrunePlan {
        budget,
        resampling,
        refine_stages,
        gamma,
    } = *plan;
    let (rounds, beliefs) = prune_on_policy(
        case,
        set,
        evaluator.lookahead,
        collection,
        budget,
        &resampling,
    )?;
    let only = rounds.len() == 1 && refine_stages == 0;
    let mut offer =
        |name: String, candidate: AlphaSet, pruned: Option<&Pruned>| -> Result<Choice> {
            let evaluation = if only {
                None
            } else {
                Some(evaluator.evaluate(&candidate, &name)?)
            };
            let choice = Choice {
                name,
                set: candidate,
                evaluation,
            };
            on_choice(&choice, pruned);
            Ok(choice)
        };
    let mut best: Option<Choice> = None;
    for (round, pruned) in rounds.iter().enumerate() {
        let choice = offer(
            format!("round {round}"),
            set.select(&pruned.chosen),
            Some(pruned),
        )?;
        keep_better(&mut best, choice);
    }
    if refine_stages > 0 {
        let model = RelativeModel::new(case, gamma, 0.0)?;
        let start = best.as_ref().expect("at least one round").set.clone();
        for (r, candidate) in refine(&model, &start, &beliefs, budget, refine_stages)
            .into_iter()
            .enumerate()
        {
            let choice = offer(format!("refinement {}", r + 1), candidate, None)?;
            keep_better(&mut best, choice);
        }
    }
    Ok((best.expect("at least one candidate"), beliefs.len()))
}

/// Keeps `choice` if it is the first or evaluates better than the best so far. Candidates
/// come in a fixed order (rounds, then refinements), so the choice is reproducible even
/// though [`Evaluation::better_than`] is not transitive across the 1e-3 failure threshold.
fn keep_better(best: &mut Option<Choice>, choice: Choice) {
    let better = match (&*best, choice.evaluation) {
        (None, _) => true,
        (
            Some(Choice {
                evaluation: Some(b),
                ..
            }),
            Some(e),
        ) => e.better_than(b),
        _ => false,
    };
    if better {
        *best = Some(choice);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn greedy_picks_the_largest_gain_first_and_stops_when_nothing_improves() {
        // Three beliefs, point masses on states 0, 1, 2; vector 3 is dominated.
        let beliefs = BeliefSet::from_rows(3, vec![1., 0., 0., 0., 1., 0., 0., 0., 1.]).unwrap();
        let mut set = AlphaSet::new(3);
        set.push(0, &[-1.0, -9.0, -9.0]);
        set.push(1, &[-2.0, -2.0, -2.0]);
        set.push(2, &[-9.0, -9.0, -1.0]);
        set.push(3, &[-9.0, -9.0, -9.0]);
        let one = greedy_coverage(&set, &beliefs, 1);
        assert_eq!(one.chosen, [1]);
        let all = greedy_coverage(&set, &beliefs, 10);
        assert_eq!(all.chosen, [1, 0, 2]);
        assert!((all.coverage[2] - all.full_coverage).abs() < 1e-9);
        assert_eq!(all.mean_loss, 0.0);
        assert!((one.mean_loss - 1.0 / 3.0 * 2.0).abs() < 1e-6);
    }

    #[test]
    fn selection_keeps_the_first_then_only_a_better_candidate() {
        let choice = |name: &str, mean_t: f64, p_fail: f64| Choice {
            name: name.into(),
            set: AlphaSet::new(1),
            evaluation: Some(Evaluation {
                mean_t,
                mean_t_stderr: 0.1,
                p_fail,
            }),
        };
        let mut best = None;
        keep_better(&mut best, choice("round 0", 12.0, 2e-2));
        // Fewer failures win while either fails too often, even if slower.
        keep_better(&mut best, choice("round 1", 13.5, 1e-3));
        keep_better(&mut best, choice("round 2", 11.0, 5e-3));
        assert_eq!(best.as_ref().unwrap().name, "round 1");
        // Among acceptable ones, the faster.
        keep_better(&mut best, choice("round 3", 13.2, 5e-4));
        keep_better(&mut best, choice("round 4", 13.4, 0.0));
        assert_eq!(best.unwrap().name, "round 3");
        // A lone candidate is not evaluated, and is kept.
        let mut best = None;
        let lone = Choice {
            evaluation: None,
            ..choice("round 0", 0.0, 0.0)
        };
        keep_better(&mut best, lone);
        assert_eq!(best.unwrap().name, "round 0");
    }
}
