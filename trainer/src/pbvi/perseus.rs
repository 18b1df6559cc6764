//! Perseus (Spaan & Vlassis 2005): randomised point-based value iteration over a fixed belief
//! set, backing beliefs up in order of decreasing Bellman error (Shani et al. 2008) or in a
//! random order (the original; [`BackupOrder`]).
//!
//! A stage turns the set `Γ_n` into `Γ_{n+1}` so that no belief's value drops:
//! `V_{n+1}(b) >= V_n(b)` for every `b` in the set. It takes the next not yet improved belief
//! (the one of largest Bellman error, or the next of a random order), backs it up, keeps the
//! new vector if it does not lower that belief's value (otherwise the old vector best at it),
//! and marks improved every belief the vector lifts to at least its old value; until none is
//! left. Usually a fraction of the beliefs need their own vector, so a random order, which
//! backs up only the beliefs it takes, costs a fraction of ranking them all.
//!
//! The backup of `b` with `Γ_n` is, for each action `a` and hit `h`, the vector of `Γ_n` best
//! on the successor `x_{a,h} = Pr(h | ·) ⊙ T_a b` (a shift, then an element-wise product;
//! [`super::RelativeModel`]), and the vector of the best action:
//! `α(u) = r_a(u) + γ Σ_h Pr(h | u') α_{i*(a,h)}(u')` with `u' = T_a u`, 0 at the centre.
//! Every `α_i · x_{a,h}` of a block of beliefs is one matrix product with the whole set, so
//! a stage computes all the backups it may need at once, on both cores; the chosen
//! `(a, i*(a, h))` of each belief is kept, and a vector is built only when it is added.

use plume_runtime::model::MAX_HIT_VALUES;
use rayon::prelude::*;
use std::collections::HashMap;
use std::hash::{Hash, Hasher};

use super::alpha_set::{AlphaSet, argmax};
use super::basis::Basis;
use super::beliefs::BeliefSet;
use super::model::RelativeModel;
use crate::linalg::{matmul_transposed, matmul_transposed_strided};
use plume_host::rng::SimRng;
use rand_core::{RngCore, SeedableRng};

/// The backup of one belief: its best action, the vector of the current set chosen for each
/// hit after it, and the backed-up value `Q(b, a)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Backup {
    /// The best action.
    pub action: u8,
    /// Per hit value, the index in the set of the vector best on the successor.
    pub next: [u32; MAX_HIT_VALUES],
    /// `max_a Q(b, a)`.
    pub value: f32,
}

/// Beliefs per parallel block of backups: `BLOCK · 4 · H` successor rows per product.
const BLOCK: usize = 32;

/// Backs every belief up with `set`.
pub fn backup_all(model: &RelativeModel, set: &AlphaSet, beliefs: &BeliefSet) -> Vec<Backup> {
    backup_every(model, set, beliefs, None)
}

/// [`backup_all`], with the products in a subspace's coordinates when `projected` is given.
fn backup_every(
    model: &RelativeModel,
    set: &AlphaSet,
    beliefs: &BeliefSet,
    projected: Option<&Projected<'_>>,
) -> Vec<Backup> {
    let all: Vec<usize> = (0..beliefs.len()).collect();
    let mut out = vec![
        Backup {
            action: 0,
            next: [0; MAX_HIT_VALUES],
            value: f32::NEG_INFINITY,
        };
        beliefs.len()
    ];
    for (index, backup) in backup_some(model, set, beliefs, &all, projected) {
        out[index] = backup;
    }
    out
}

/// Backs the beliefs `indices` up with `set`: `(index, backup)` pairs, in no fixed order.
///
/// A belief and its successors are zero outside a band of rows of the relative layout (the
/// rows of the grid seen from the agent, one more on each side after a move), so beliefs are
/// taken in order of their band and each block's product runs over its band only: about half
/// of the states on the preset cases, fewer once a belief has narrowed.
fn backup_some(
    model: &RelativeModel,
    set: &AlphaSet,
    beliefs: &BeliefSet,
    indices: &[usize],
    projected: Option<&Projected<'_>>,
) -> Vec<(usize, Backup)> {
    let states = model.states();
    let hits = model.hit_values();
    let k = set.len();
    let rows_per_belief = 4 * hits;
    let grid = model.case().grid();
    let wy = 2 * usize::from(grid.ny()) - 1;
    let wx = states / wy;
    let mut order: Vec<((usize, usize), usize)> = indices
        .iter()
        .map(|&i| (support_rows(beliefs.row(i), wy), i))
        .collect();
    order.sort_unstable();
    let blocks: Vec<Vec<(usize, Backup)>> = order
        .par_chunks(BLOCK)
        .map(|block| {
            let count = block.len();
            // One row more on each side: where a move can shift the support.
            let lo = block
                .iter()
                .map(|&((first, _), _)| first)
                .min()
                .unwrap_or(0)
                .saturating_sub(1);
            let hi = (block.iter().map(|&((_, last), _)| last).max().unwrap_or(0) + 2).min(wx);
            let (from, inner) = (lo * wy, (hi - lo) * wy);
            let mut successors = vec![0.0f32; count * rows_per_belief * inner];
            let mut moved = vec![0.0f32; states];
            for (b, &(_, index)) in block.iter().enumerate() {
                let belief = beliefs.row(index);
                for a in 0..4 {
                    model.push_forward(a, belief, &mut moved);
                    for h in 0..hits {
                        let row = (b * rows_per_belief + a * hits + h) * inner;
                        let out = &mut successors[row..row + inner];
                        let window = &moved[from..from + inner];
                        let observation = &model.observation(h)[from..from + inner];
                        for ((o, &m), &p) in out.iter_mut().zip(window).zip(observation) {
                            *o = m * p;
                        }
                    }
                }
            }
            let mut products = vec![0.0f32; count * rows_per_belief * k];
            match projected {
                None => matmul_transposed_strided(
                    &successors,
                    inner,
                    &set.vectors()[from..],
                    states,
                    count * rows_per_belief,
                    k,
                    inner,
                    &mut products,
                ),
                Some(p) => {
                    // `α_i · x = c_i · (B x)`: the successors' coordinates, then the set's.
                    let r = p.basis.rank();
                    let mut coordinates = vec![0.0f32; count * rows_per_belief * r];
                    matmul_transposed_strided(
                        &successors,
                        inner,
                        &p.basis.rows()[from..],
                        states,
                        count * rows_per_belief,
                        r,
                        inner,
                        &mut coordinates,
                    );
                    matmul_transposed(
                        &coordinates,
                        &p.set_coordinates,
                        count * rows_per_belief,
                        k,
                        r,
                        &mut products,
                    );
                }
            }
            block
                .iter()
                .enumerate()
                .map(|(b, &(_, index))| {
                    let belief = beliefs.row(index);
                    let mut best: Option<Backup> = None;
                    for a in 0..4 {
                        let mut next = [0u32; MAX_HIT_VALUES];
                        let mut future = 0.0f32;
                        for (h, slot) in next.iter_mut().enumerate().take(hits) {
                            let row = (b * rows_per_belief + a * hits + h) * k;
                            let (v, i) = argmax(&products[row..row + k]);
                            *slot = i;
                            future += v;
                        }
                        let reward: f32 =
                            belief.iter().zip(model.reward(a)).map(|(p, r)| p * r).sum();
                        let value = reward + model.gamma() * future;
                        if best.is_none_or(|b| value > b.value) {
                            best = Some(Backup {
                                action: a as u8,
                                next,
                                value,
                            });
                        }
                    }
                    (index, best.expect("four actions were scored"))
                })
                .collect()
        })
        .collect();
    blocks.into_iter().flatten().collect()
}

/// The first and last rows (of `wy` states) of the relative layout where `belief` is not zero.
fn support_rows(belief: &[f32], wy: usize) -> (usize, usize) {
    let nonzero = |row: &[f32]| row.iter().any(|&p| p != 0.0);
    let rows: Vec<bool> = belief.chunks_exact(wy).map(nonzero).collect();
    let first = rows.iter().position(|&r| r).unwrap_or(0);
    let last = rows.iter().rposition(|&r| r).unwrap_or(first);
    (first, last)
}

/// A belief set's coordinates `B b` in a subspace `B` (`r` directions), computed once for
/// every stage over that set (they change only when beliefs are added).
pub struct SubspaceBeliefs<'a> {
    basis: &'a Basis,
    /// `B b` per belief (`n × r`).
    coordinates: Vec<f32>,
}

impl<'a> SubspaceBeliefs<'a> {
    /// The coordinates of every belief of `beliefs` in `basis`.
    pub fn new(basis: &'a Basis, beliefs: &BeliefSet) -> SubspaceBeliefs<'a> {
        assert_eq!(beliefs.states(), basis.states(), "beliefs of another case");
        SubspaceBeliefs {
            basis,
            coordinates: coordinates(basis, beliefs.data()),
        }
    }

    /// The subspace.
    pub fn basis(&self) -> &'a Basis {
        self.basis
    }

    /// Number of beliefs.
    pub fn len(&self) -> usize {
        self.coordinates.len() / self.basis.rank()
    }

    /// True if there is none.
    pub fn is_empty(&self) -> bool {
        self.coordinates.is_empty()
    }
}

/// A stage's products in a subspace: every vector of the set and every candidate lies in it,
/// so `α · b = (B α) · (B b)` and a product over `S` states becomes one over `r`
/// coordinates, once the beliefs' and the set's coordinates are known.
struct Projected<'a> {
    basis: &'a Basis,
    beliefs: &'a SubspaceBeliefs<'a>,
    /// `B α` per vector of the current set (`k × r`).
    set_coordinates: Vec<f32>,
}

impl<'a> Projected<'a> {
    fn new(beliefs: &'a SubspaceBeliefs<'a>, set: &AlphaSet) -> Projected<'a> {
        Projected {
            basis: beliefs.basis,
            beliefs,
            set_coordinates: coordinates(beliefs.basis, set.vectors()),
        }
    }

    /// Row `j`: the value of vector `j` of `set` on every belief.
    fn value_matrix(&self, set: &AlphaSet) -> Vec<f32> {
        self.beliefs.value_matrix(set)
    }
}

impl SubspaceBeliefs<'_> {
    /// Row `j`: the value of vector `j` of `set` (in the subspace) on every belief, from
    /// coordinates.
    fn value_matrix(&self, set: &AlphaSet) -> Vec<f32> {
        let (r, n) = (self.basis.rank(), self.len());
        let c = coordinates(self.basis, set.vectors());
        let mut out = vec![0.0f32; set.len() * n];
        matmul_transposed(&c, &self.coordinates, set.len(), n, r, &mut out);
        out
    }
}

/// The mean of the values on the beliefs ([`StageStats::mean_value`]).
pub fn mean_value(values: &[f32]) -> f64 {
    values.iter().map(|&v| f64::from(v)).sum::<f64>() / values.len().max(1) as f64
}

/// `current` cut to the `cap` vectors that are the best on the most beliefs (ties: the
/// earlier vector), then valued again on `beliefs` (from the coordinates, with a subspace).
/// A solve that keeps to a vector budget this way goes on past the stage that first
/// exceeds it; the beliefs whose vector was cut fall back to the best kept one, below their
/// value before the cut, and the next stage backs them up again.
pub fn keep_most_used(
    current: ValueFunction,
    beliefs: &BeliefSet,
    subspace: Option<&SubspaceBeliefs<'_>>,
    cap: usize,
) -> ValueFunction {
    let count = current.set.len();
    if count <= cap {
        return current;
    }
    let mut uses = vec![0usize; count];
    for &b in &current.best {
        uses[b as usize] += 1;
    }
    let mut order: Vec<usize> = (0..count).collect();
    order.sort_by(|&i, &j| uses[j].cmp(&uses[i]).then(i.cmp(&j)));
    let mut kept = order[..cap].to_vec();
    kept.sort_unstable();
    ValueFunction::valued(current.set.select(&kept), beliefs, subspace)
}

/// `B x` for every row `x` of `rows` (rows of `basis.states()`), row after row.
fn coordinates(basis: &Basis, rows: &[f32]) -> Vec<f32> {
    let (s, r) = (basis.states(), basis.rank());
    let parts: Vec<Vec<f32>> = rows
        .par_chunks(COORDINATE_BLOCK * s)
        .map(|block| {
            let count = block.len() / s;
            let mut out = vec![0.0f32; count * r];
            matmul_transposed(block, basis.rows(), count, r, s, &mut out);
            out
        })
        .collect();
    parts.concat()
}

/// Rows per parallel block of [`coordinates`].
const COORDINATE_BLOCK: usize = 256;

/// The vector of `backup` over `set`.
pub fn backup_vector(model: &RelativeModel, set: &AlphaSet, backup: &Backup, out: &mut [f32]) {
    let a = usize::from(backup.action);
    let successor = model.successor(a);
    let reward = model.reward(a);
    let gamma = model.gamma();
    for (u, o) in out.iter_mut().enumerate() {
        let next = successor[u] as usize;
        let mut future = 0.0f32;
        for h in 0..model.hit_values() {
            future += model.observation(h)[next] * set.vector(backup.next[h] as usize)[next];
        }
        *o = reward[u] + gamma * future;
    }
    out[model.centre()] = 0.0;
}

/// What a stage did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StageStats {
    /// Vectors in the new set.
    pub vectors: usize,
    /// Of which new backups (the others are vectors of the old set kept for their belief).
    pub backed_up: usize,
    /// Mean over beliefs of `max(0, backup value - old value)`.
    pub mean_bellman_error: f64,
    /// Largest Bellman error.
    pub max_bellman_error: f64,
    /// Mean new value over the beliefs (shaped).
    pub mean_value: f64,
}

/// The state of a solve between stages: the set and its values on the beliefs.
#[derive(Clone, Debug)]
pub struct ValueFunction {
    /// The vectors.
    pub set: AlphaSet,
    /// `max_i α_i · b` per belief.
    pub values: Vec<f32>,
    /// The maximising vector per belief.
    pub best: Vec<u32>,
}

impl ValueFunction {
    /// `set` with its values on `beliefs`.
    pub fn new(set: AlphaSet, beliefs: &BeliefSet) -> ValueFunction {
        let (values, best) = set.values(beliefs);
        ValueFunction { set, values, best }
    }

    /// `set` with its values on `beliefs`, from the beliefs' coordinates with a `subspace`
    /// (where the set must lie), as a stage in it values its vectors: a vector a stage keeps
    /// then has the value it had, but for the rounding of coordinates computed in another
    /// batch (a stage valued against dense start values lost up to 1e-5 on every belief).
    pub fn valued(
        set: AlphaSet,
        beliefs: &BeliefSet,
        subspace: Option<&SubspaceBeliefs<'_>>,
    ) -> ValueFunction {
        let Some(subspace) = subspace else {
            return ValueFunction::new(set, beliefs);
        };
        let n = beliefs.len();
        let matrix = subspace.value_matrix(&set);
        let mut values = vec![f32::NEG_INFINITY; n];
        let mut best = vec![0u32; n];
        for (j, row) in matrix.chunks_exact(n).enumerate() {
            for ((v, b), &new) in values.iter_mut().zip(best.iter_mut()).zip(row) {
                // Strictly greater: the first maximising vector, as `AlphaSet::values`.
                if new > *v {
                    *v = new;
                    *b = j as u32;
                }
            }
        }
        ValueFunction { set, values, best }
    }

    /// The one-vector lower bound Perseus starts from.
    pub fn lower_bound(model: &RelativeModel, beliefs: &BeliefSet) -> ValueFunction {
        let mut set = AlphaSet::new(model.states());
        set.push(0, &model.lower_bound());
        ValueFunction::new(set, beliefs)
    }

    /// The four blind policies' vectors ([`RelativeModel::blind_vectors`]), each with its
    /// action: a lower bound far closer to the solution where searches are long.
    pub fn blind(model: &RelativeModel, beliefs: &BeliefSet) -> ValueFunction {
        let mut set = AlphaSet::new(model.states());
        for (action, vector) in model.blind_vectors().iter().enumerate() {
            set.push(action as u8, vector);
        }
        ValueFunction::new(set, beliefs)
    }

    /// The set a solve starts from.
    pub fn start(model: &RelativeModel, beliefs: &BeliefSet, start: Start) -> ValueFunction {
        match start {
            Start::Worst => ValueFunction::lower_bound(model, beliefs),
            Start::Blind => ValueFunction::blind(model, beliefs),
        }
    }
}

/// The lower bound a solve starts from. Perseus lifts every belief's value by at most one
/// backup a stage, and with `γ` near 1 a loose start costs hundreds of stages: on
/// `windy-rare` at `γ = 0.995` with shaping 5 the beliefs' mean shaped value is -1,178 from the
/// worst reward forever and -50 from the blind policies.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Start {
    /// One vector, the worst shaped reward forever (Perseus's usual start).
    #[default]
    Worst,
    /// The four blind policies' vectors (Hauskrecht 2000).
    Blind,
}

/// Candidate vectors valued against every belief at once (one product each time).
const CHUNK: usize = 32;

/// The order in which a stage takes the beliefs it has not yet improved.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BackupOrder {
    /// Largest Bellman error first (Shani et al. 2008; the paper's preference). Ranking needs
    /// the backup of every belief: one product of all of them with the whole set per stage,
    /// most of a stage's time once the set has hundreds of vectors.
    BellmanError,
    /// A uniformly random order drawn from `seed` (Spaan & Vlassis' Perseus). Only the beliefs
    /// taken are backed up, a chunk at a time, so that a stage costs about what valuing its
    /// new vectors on every belief costs.
    Random {
        /// Seed of the order (a solve derives one per stage).
        seed: u64,
    },
}

/// A hash of a vector's action and entries' bits, to find copies.
fn vector_key(action: u8, vector: &[f32]) -> u64 {
    let mut hasher = std::hash::DefaultHasher::new();
    action.hash(&mut hasher);
    for x in vector {
        x.to_bits().hash(&mut hasher);
    }
    hasher.finish()
}

/// One Perseus stage, taking beliefs in `order`. With [`BackupOrder::Random`] the Bellman
/// errors of the statistics are those of the beliefs the stage backed up (a sample; the
/// others were improved by their vectors before their turn). With a `subspace` (the
/// beliefs' coordinates in it), each backed-up vector is projected on it before it is valued
/// and kept (the current set must lie in it): the new set lies in it too.
pub fn stage(
    model: &RelativeModel,
    current: &ValueFunction,
    beliefs: &BeliefSet,
    order: BackupOrder,
    subspace: Option<&SubspaceBeliefs<'_>>,
) -> (ValueFunction, StageStats) {
    let n = beliefs.len();
    let states = model.states();
    if let Some(s) = subspace {
        assert_eq!(s.len(), n, "coordinates of another belief set");
    }
    let projected = subspace.map(|s| Projected::new(s, &current.set));
    // The backups known so far: all of them when ranking, the ones taken with a random order.
    let (order, mut backups): (Vec<usize>, Vec<Option<Backup>>) = match order {
        BackupOrder::BellmanError => {
            let all = backup_every(model, &current.set, beliefs, projected.as_ref());
            let errors: Vec<f32> = all
                .iter()
                .zip(&current.values)
                .map(|(b, &v)| b.value - v)
                .collect();
            let mut order: Vec<usize> = (0..n).collect();
            // Largest error first; ties (and NaN, which cannot arise from finite vectors) by
            // index.
            order.sort_by(|&i, &j| errors[j].total_cmp(&errors[i]).then(i.cmp(&j)));
            (order, all.into_iter().map(Some).collect())
        }
        BackupOrder::Random { seed } => {
            let mut order: Vec<usize> = (0..n).collect();
            let mut rng = SimRng::seed_from_u64(seed);
            // Fisher-Yates.
            for i in (1..n).rev() {
                let j = (rng.next_u64() % (i as u64 + 1)) as usize;
                order.swap(i, j);
            }
            (order, vec![None; n])
        }
    };
    let mut next = ValueFunction {
        set: AlphaSet::new(states),
        values: vec![f32::NEG_INFINITY; n],
        best: vec![0; n],
    };
    let mut backed_up = 0;
    let mut position = 0;
    let mut vector = vec![0.0f32; states];
    let mut from_backup = Vec::with_capacity(CHUNK);
    let mut chunk = Vec::with_capacity(CHUNK);
    let mut kept = Vec::with_capacity(CHUNK);
    // Whether each old vector is already in `next` (or a candidate of the chunk): a belief
    // that no backup lifts keeps its old vector, once, and the other beliefs of that vector
    // are done. Its value recomputed in `next` can come out an ulp below the old one
    // (another summation order, or coordinates computed in another batch), which must not
    // make every such belief add a copy of its own.
    let mut copied = vec![false; current.set.len()];
    // The vectors of `next` by [`vector_key`], to find a candidate that is one of them.
    let mut stored: HashMap<u64, Vec<u32>> = HashMap::new();
    while position < n {
        chunk.clear();
        while chunk.len() < CHUNK && position < n {
            let b = order[position];
            position += 1;
            if next.values[b] < current.values[b] && !copied[current.best[b] as usize] {
                chunk.push(b);
            }
        }
        if chunk.is_empty() {
            break;
        }
        let missing: Vec<usize> = chunk
            .iter()
            .copied()
            .filter(|&b| backups[b].is_none())
            .collect();
        for (b, backup) in backup_some(model, &current.set, beliefs, &missing, projected.as_ref()) {
            backups[b] = Some(backup);
        }
        let mut candidates = AlphaSet::new(states);
        from_backup.clear();
        kept.clear();
        for &b in &chunk {
            let backup = backups[b].expect("every belief of the chunk is backed up");
            let mut lifts = backup.value >= current.values[b];
            if lifts {
                backup_vector(model, &current.set, &backup, &mut vector);
                if let Some(s) = subspace {
                    s.basis().project(&mut vector);
                    // The projection may lose what the backup gained at `b`.
                    let value: f32 = vector.iter().zip(beliefs.row(b)).map(|(a, p)| a * p).sum();
                    lifts = value >= current.values[b];
                }
            }
            if lifts {
                candidates.push(backup.action, &vector);
                from_backup.push(true);
                kept.push(b);
            } else {
                let old = current.best[b] as usize;
                if !copied[old] {
                    copied[old] = true;
                    candidates.push(current.set.action(old), current.set.vector(old));
                    from_backup.push(false);
                    kept.push(b);
                }
            }
        }
        // Row j: candidate j's value on every belief.
        let values = match &projected {
            None => candidates.value_matrix(beliefs),
            Some(p) => p.value_matrix(&candidates),
        };
        for (j, &b) in kept.iter().enumerate() {
            // An earlier candidate of this chunk may have improved it already. A copy is
            // kept all the same: the beliefs of this chunk that share its old vector were
            // left to it.
            if next.values[b] >= current.values[b] && from_backup[j] {
                continue;
            }
            // A backup that changes nothing is its belief's old vector, bit for bit, which
            // another belief may have kept already: a set holds each vector once.
            let key = vector_key(candidates.action(j), candidates.vector(j));
            let same = |&k: &u32| {
                next.set.action(k as usize) == candidates.action(j)
                    && next.set.vector(k as usize) == candidates.vector(j)
            };
            if stored.get(&key).is_some_and(|ks| ks.iter().any(same)) {
                continue;
            }
            let index = next.set.len() as u32;
            stored.entry(key).or_default().push(index);
            next.set.push(candidates.action(j), candidates.vector(j));
            backed_up += usize::from(from_backup[j]);
            for ((v, best), &new) in next
                .values
                .iter_mut()
                .zip(next.best.iter_mut())
                .zip(&values[j * n..(j + 1) * n])
            {
                if new > *v {
                    *v = new;
                    *best = index;
                }
            }
        }
    }
    let positive: Vec<f64> = backups
        .iter()
        .zip(&current.values)
        .filter_map(|(b, &v)| b.map(|b| f64::from((b.value - v).max(0.0))))
        .collect();
    let stats = StageStats {
        vectors: next.set.len(),
        backed_up,
        mean_bellman_error: positive.iter().sum::<f64>() / positive.len().max(1) as f64,
        max_bellman_error: positive.iter().copied().fold(0.0, f64::max),
        mean_value: mean_value(&next.values),
    };
    (next, stats)
}
