//! The fixed set of beliefs a point-based solver backs up, collected along simulated searches.
//!
//! The paper (appendix C.2) collects Perseus's beliefs along episodes of a good heuristic,
//! infotaxis, made epsilon-greedy so that the set also holds beliefs just off its path. An
//! episode is simulated in one of the evaluator's two modes ([`Mode`]), and every belief the
//! agent decides on (from `b0` on) is kept with probability `keep`, in the relative layout of
//! [`super::RelativeModel`]:
//!
//! - **physical**: `h0` from `Pr(h0)`, the source from `b0`, hits from the runtime's
//!   likelihood, until the agent reaches the source: the beliefs a robot meets. Unlike the
//!   evaluator these searches do not stop when stuck: a policy going back and forth keeps
//!   adding those beliefs until a random move breaks the loop, which weighs a pruned
//!   policy's sample toward where it goes wrong;
//! - **marginal**: no source (one is drawn all the same, so that both modes share `h0` and
//!   the order of draws); hits from the belief's own `Pr(h)`, until the evaluator's stopping
//!   rule (the source almost surely found, `Tmax`, or stuck). These episodes go on through
//!   the unlikely late beliefs, the source still not found after many steps, that decide
//!   whether a policy ever fails, and that physical searches seldom reach.
//!
//! Episodes are simulated in parallel and kept in episode order, so a set depends only on its
//! parameters and seed. An episode keeps at most the beliefs still wanted (the later ones
//! would be cut), per cell of the grid until they are placed, and a parallel batch is as
//! small as it must be for its episodes' beliefs to fit in 4 GiB: a set that loops runs its
//! searches to `Tmax`, and one such search on an 81x41 grid keeps 10,000 beliefs.

use crate::error::{Result, ensure};
use plume_runtime::grid::Action;
use plume_runtime::prior::{InitialHits, initial_belief};
use rayon::prelude::*;

use plume_runtime::case::Case;
use plume_runtime::grid::{Cell, Grid};

use crate::eval::episode::{Mode, StuckDetector, found_almost_surely};
use plume_host::policy::{LoadedFile, PolicySpec, Tables};

use super::alpha_set::AlphaSet;
use plume_host::rng::{Stream, pick, stream, uniform};
use plume_runtime::policy::Policy;

/// Beliefs over the relative states, one row of `(2nx-1)(2ny-1)` `f32` each.
#[derive(Clone, Debug, PartialEq)]
pub struct BeliefSet {
    states: usize,
    data: Vec<f32>,
}

impl BeliefSet {
    /// A set from rows of `states` entries.
    pub fn from_rows(states: usize, data: Vec<f32>) -> Result<BeliefSet> {
        ensure!(
            states > 0 && data.len().is_multiple_of(states),
            "belief data of {} entries is not rows of {states}",
            data.len()
        );
        Ok(BeliefSet { states, data })
    }

    /// Number of beliefs.
    pub fn len(&self) -> usize {
        self.data.len() / self.states
    }

    /// True if there is none.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// Entries per belief.
    pub fn states(&self) -> usize {
        self.states
    }

    /// Belief `i`.
    pub fn row(&self, i: usize) -> &[f32] {
        &self.data[i * self.states..(i + 1) * self.states]
    }

    /// Every belief, row after row.
    pub fn data(&self) -> &[f32] {
        &self.data
    }

    /// Appends the beliefs of `other` (of the same case).
    pub fn extend(&mut self, other: &BeliefSet) -> Result<()> {
        ensure!(other.states == self.states, "beliefs of another case");
        // Exactly: the set may be gigabytes, and an amortised reserve would double it.
        self.data.reserve_exact(other.data.len());
        self.data.extend_from_slice(&other.data);
        Ok(())
    }
}

/// How beliefs are collected.
#[derive(Clone, Copy, Debug)]
pub struct Collection<'f> {
    /// Beliefs wanted.
    pub beliefs: usize,
    /// The policy that drives the searches.
    pub policy: PolicySpec<'f>,
    /// Probability of a uniformly random legal move instead of the policy's.
    pub epsilon: f64,
    /// Probability that a visited belief is kept (below 1 spreads a set over more episodes,
    /// for cases whose searches are long).
    pub keep: f64,
    /// Seed of the episodes.
    pub seed: u64,
    /// How the episodes are simulated.
    pub mode: Mode,
}

/// Episodes simulated per parallel batch, at most.
const BATCH: usize = 64;

/// What a parallel batch's episodes may keep at most, in bytes, before their beliefs join the
/// set: 64 searches that run to `Tmax` on a windy grid would keep 8.5 GB (34 GB in the
/// relative layout).
const BATCH_BYTES: usize = 4 << 30;

/// Episodes per parallel batch where each may keep `cap` beliefs of `bytes_per_belief`:
/// as many as fit `batch_bytes`, from 1 to [`BATCH`]. The set does not depend on it
/// (episodes are kept in order), only the memory and the load balance do.
fn batch_size(cap: usize, bytes_per_belief: usize, batch_bytes: usize) -> usize {
    (batch_bytes / cap.max(1).saturating_mul(bytes_per_belief).max(1)).clamp(1, BATCH)
}

/// At most this many episodes per requested belief: a policy that never keeps anything ends
/// the collection with an error rather than a hang.
const MAX_EPISODES_PER_BELIEF: u64 = 1000;

/// The relative layout of the belief `probabilities` (over the grid's cells) of an agent at
/// `agent`, added into `out` (of `(2nx-1)(2ny-1)` entries): source `s` goes to the state of
/// `u = s - agent`.
pub fn place(grid: Grid, agent: Cell, probabilities: &[f32], out: &mut [f32]) {
    let (nx, ny) = (usize::from(grid.nx()), usize::from(grid.ny()));
    let wy = 2 * ny - 1;
    for sx in 0..nx {
        let row = &probabilities[sx * ny..(sx + 1) * ny];
        let start = (sx + nx - 1 - usize::from(agent.x)) * wy + ny - 1 - usize::from(agent.y);
        for (o, &p) in out[start..start + ny].iter_mut().zip(row) {
            *o += p;
        }
    }
}

/// The beliefs one episode kept, in order: the probabilities over the grid's cells (4 times
/// fewer numbers than the relative layout on a grid as wide as it is high) and the agent's
/// cell of each.
struct Kept {
    probabilities: Vec<f32>,
    agents: Vec<Cell>,
}

/// Collects `collection.beliefs` beliefs on `case`.
pub fn collect(case: &Case, collection: &Collection<'_>) -> Result<BeliefSet> {
    collect_within(case, collection, BATCH_BYTES)
}

/// [`collect`], with parallel batches whose episodes keep at most `batch_bytes`.
fn collect_within(
    case: &Case,
    collection: &Collection<'_>,
    batch_bytes: usize,
) -> Result<BeliefSet> {
    ensure!(
        collection.beliefs > 0,
        "at least one belief must be collected"
    );
    ensure!(
        (0.0..=1.0).contains(&collection.epsilon),
        "epsilon must be in [0, 1], not {}",
        collection.epsilon
    );
    ensure!(
        collection.keep > 0.0 && collection.keep <= 1.0,
        "the keep probability must be in (0, 1], not {}",
        collection.keep
    );
    let tables = Tables::<f64>::new(case)?;
    let initial_hits = InitialHits::of(case);
    let grid = case.grid();
    let states = grid.offsets();
    let wanted = collection.beliefs;
    let bytes_per_belief = grid.cells() * size_of::<f32>();
    let mut data = vec![0.0f32; wanted * states];
    let mut filled = 0;
    let mut next = 0u64;
    let limit = (wanted as u64).saturating_mul(MAX_EPISODES_PER_BELIEF);
    while filled < wanted {
        ensure!(
            next < limit,
            "{next} episodes kept only {filled} of {wanted} beliefs"
        );
        // No episode of this batch adds more than what is still wanted, nor more than `Tmax`
        // beliefs (one per decision).
        let cap = (wanted - filled).min(case.t_max() as usize);
        let batch = batch_size(cap, bytes_per_belief, batch_bytes) as u64;
        let episodes: Vec<Result<Kept>> = (next..next + batch)
            .into_par_iter()
            .map(|i| episode(case, &tables, &initial_hits, collection, i, cap))
            .collect();
        for kept in episodes {
            let kept = kept?;
            let cells = kept.probabilities.chunks_exact(grid.cells());
            for (probabilities, &agent) in cells.zip(&kept.agents).take(wanted - filled) {
                place(
                    grid,
                    agent,
                    probabilities,
                    &mut data[filled * states..(filled + 1) * states],
                );
                filled += 1;
            }
        }
        next += batch;
    }
    BeliefSet::from_rows(states, data)
}

/// Collects `collection.beliefs` beliefs along the policy of the alpha-vector `set` (values of
/// the unshaped problem), run as the runtime runs its policy file (deciding by lookahead or
/// not): the beliefs a solved or pruned policy meets where the heuristic never went.
/// `collection.policy` is not used; `name` is the policy's name in errors.
pub fn collect_along(
    case: &Case,
    set: &AlphaSet,
    lookahead: bool,
    name: String,
    collection: &Collection<'_>,
) -> Result<BeliefSet> {
    let bytes = set.to_file(case, lookahead)?;
    let loaded = LoadedFile::new(&bytes, name, case)?;
    collect(
        case,
        &Collection {
            policy: PolicySpec::File(&loaded),
            ..*collection
        },
    )
}

/// The beliefs kept along episode `index`, at most `cap` of them: the episode ends with its
/// `cap`-th (the set is full, or this episode fills it, and the later beliefs are cut).
fn episode(
    case: &Case,
    tables: &Tables<f64>,
    initial_hits: &InitialHits,
    collection: &Collection<'_>,
    index: u64,
    cap: usize,
) -> Result<Kept> {
    let grid = case.grid();
    let lik = tables.likelihood();
    let mut env = stream(collection.seed, index, Stream::Environment);
    let mut exploration = stream(collection.seed, index, Stream::Exploration);
    let mut storage = vec![0.0f64; grid.cells()];
    let h0 = initial_hits.sample(uniform(&mut env));
    let mut belief = initial_belief(case, &lik, h0, &mut storage)?;
    let source = grid.cell(pick(
        belief.probabilities().iter().copied(),
        uniform(&mut env),
    ));
    let mut scratch = vec![0.0f64; collection.policy.scratch_len(case)];
    let mut scratch_f32 = vec![0.0f32; collection.policy.scratch_f32_len()];
    let mut policy = collection.policy.instantiate(
        lik,
        &mut scratch,
        &mut scratch_f32,
        stream(collection.seed, index, Stream::Policy),
    )?;
    let source = match collection.mode {
        Mode::Physical => Some(source),
        Mode::Marginal => None,
    };
    let mut stuck = StuckDetector::new(case.start());
    let mut p_not_found = 1.0f64;
    let mut kept = Kept {
        probabilities: Vec::new(),
        agents: Vec::new(),
    };
    for _ in 0..case.t_max() {
        if uniform(&mut exploration) < collection.keep {
            kept.probabilities
                .extend(belief.probabilities().iter().map(|&p| p as f32));
            kept.agents.push(belief.agent());
            if kept.agents.len() >= cap {
                break;
            }
        }
        let action = if uniform(&mut exploration) < collection.epsilon {
            let legal: Vec<Action> = Action::ALL
                .into_iter()
                .filter(|&a| grid.step(belief.agent(), a).is_some())
                .collect();
            legal[(uniform(&mut exploration) * legal.len() as f64) as usize % legal.len()]
        } else {
            policy.choose(&belief)?
        };
        let cell = grid.step_or_stay(belief.agent(), action);
        let pr = match source {
            Some(source) if cell == source => break,
            Some(source) => lik
                .hit_probabilities(cell, source)
                .expect("both cells are on the grid"),
            None => {
                // The evaluator's stopping rule.
                let p_end = belief.p_end(cell);
                p_not_found *= 1.0 - p_end;
                if found_almost_surely(p_not_found, p_end) {
                    break;
                }
                belief.hit_probabilities(&lik, cell)?
            }
        };
        let hit = pick(
            pr.iter().take(case.hit_values()).copied(),
            uniform(&mut env),
        );
        belief.observe(&lik, cell, hit)?;
        if source.is_none() && case.detects_stuck() && stuck.push(cell) {
            break;
        }
    }
    Ok(kept)
}

#[cfg(test)]
mod tests {
    use super::*;
    use plume_runtime::case::Preset;

    #[test]
    fn collection_is_reproducible_and_normalised_in_both_modes() {
        let case = Preset::IsotropicSmall.case();
        let centre = 18 * 37 + 18;
        let mut sets = Vec::new();
        for mode in [Mode::Physical, Mode::Marginal] {
            let collection = Collection {
                beliefs: 200,
                policy: PolicySpec::from_name("infotaxis").unwrap(),
                epsilon: 0.2,
                keep: 1.0,
                seed: 3,
                mode,
            };
            let a = collect(&case, &collection).unwrap();
            assert_eq!(a.len(), 200);
            assert_eq!(a, collect(&case, &collection).unwrap());
            for i in 0..a.len() {
                let row = a.row(i);
                let total: f32 = row.iter().sum();
                assert!((total - 1.0).abs() < 1e-4);
                assert_eq!(row[centre], 0.0, "the agent's own cell is excluded");
            }
            let other = collect(
                &case,
                &Collection {
                    seed: 4,
                    ..collection
                },
            )
            .unwrap();
            assert_ne!(a, other);
            sets.push(a);
        }
        // Same b0, then other searches: marginal hits come from the belief, not a source.
        assert_eq!(sets[0].row(0), sets[1].row(0), "both start from b0");
        assert_ne!(sets[0], sets[1]);
    }

    #[test]
    fn a_collection_does_not_depend_on_how_its_episodes_are_batched() {
        let case = Preset::IsotropicSmall.case();
        let bytes_per_belief = case.grid().cells() * size_of::<f32>();
        let collection = Collection {
            beliefs: 700,
            policy: PolicySpec::from_name("infotaxis").unwrap(),
            epsilon: 0.3,
            keep: 0.7,
            seed: 5,
            mode: Mode::Marginal,
        };
        let batched = collect(&case, &collection).unwrap();
        assert_eq!(batch_size(700, bytes_per_belief, BATCH_BYTES), BATCH);
        // One episode at a time, then a few: the first batches hold fewer episodes than the
        // set needs, the last one more, and each episode ends at the beliefs still wanted.
        for batch_bytes in [1, 700 * bytes_per_belief * 5] {
            assert_eq!(
                collect_within(&case, &collection, batch_bytes).unwrap(),
                batched
            );
        }
        assert_eq!(batch_size(700, bytes_per_belief, 1), 1);
        assert_eq!(
            batch_size(700, bytes_per_belief, 700 * bytes_per_belief * 5),
            5
        );
        // A windy search that runs to `Tmax` keeps 10,000 beliefs of 3,321 cells: 32 fit.
        assert_eq!(batch_size(10_000, 3_321 * 4, BATCH_BYTES), 32);
    }
}
