//! An alpha-vector set in memory, its values on a belief set, and its policy file.

use crate::error::{Result, ensure};
use plume_runtime::case::Case;
use plume_runtime::file::PolicyFile;
use rayon::prelude::*;

use super::beliefs::BeliefSet;
use crate::io::policy_file::{read_alpha_vectors, write_alpha_vectors};
use crate::linalg::matmul_transposed;

/// Vectors over the relative states, each with the action it stands for.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct AlphaSet {
    states: usize,
    actions: Vec<u8>,
    vectors: Vec<f32>,
}

/// The largest entry and its first index (`0` for an empty or all-NaN slice).
pub(super) fn argmax(values: &[f32]) -> (f32, u32) {
    values
        .iter()
        .enumerate()
        .fold((f32::NEG_INFINITY, 0), |acc, (i, &v)| {
            if v > acc.0 { (v, i as u32) } else { acc }
        })
}

/// Beliefs per parallel block of a product with a vector set.
const BLOCK: usize = 256;

impl AlphaSet {
    /// An empty set over `states` states.
    pub fn new(states: usize) -> AlphaSet {
        AlphaSet {
            states,
            actions: Vec::new(),
            vectors: Vec::new(),
        }
    }

    /// The set in a validated alpha-vector policy file, and the file's lookahead setting; a
    /// set closed under the `y`-flip as its vectors and their mirrors, the set its policy
    /// maximises over ([`read_alpha_vectors`]).
    pub fn from_file(file: &PolicyFile<'_>) -> Result<(AlphaSet, bool)> {
        let lookahead = file.alpha_vectors()?.lookahead();
        let (actions, vectors) = read_alpha_vectors(file)?;
        Ok((
            AlphaSet {
                states: file.case().grid().offsets(),
                actions,
                vectors,
            },
            lookahead,
        ))
    }

    /// The policy file of this set for `case` (whose relative states it is over).
    pub fn to_file(&self, case: &Case, lookahead: bool) -> Result<Vec<u8>> {
        ensure!(
            !self.is_empty(),
            "an alpha-vector policy needs at least one vector"
        );
        write_alpha_vectors(case, &self.actions, &self.vectors, lookahead)
    }

    /// Number of vectors.
    pub fn len(&self) -> usize {
        self.actions.len()
    }

    /// True if there is none.
    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }

    /// Entries per vector.
    pub fn states(&self) -> usize {
        self.states
    }

    /// Vector `i`.
    pub fn vector(&self, i: usize) -> &[f32] {
        &self.vectors[i * self.states..(i + 1) * self.states]
    }

    /// The action of vector `i` (0..4, as [`plume_runtime::grid::Action`]).
    pub fn action(&self, i: usize) -> u8 {
        self.actions[i]
    }

    /// Every vector, row after row.
    pub fn vectors(&self) -> &[f32] {
        &self.vectors
    }

    /// Appends a vector.
    pub fn push(&mut self, action: u8, vector: &[f32]) {
        assert_eq!(vector.len(), self.states, "vector of the wrong length");
        self.actions.push(action);
        self.vectors.extend_from_slice(vector);
    }

    /// The subset of the vectors at `indices`, in that order.
    pub fn select(&self, indices: &[usize]) -> AlphaSet {
        let mut out = AlphaSet::new(self.states);
        for &i in indices {
            out.push(self.actions[i], self.vector(i));
        }
        out
    }

    /// Applies `f` to every vector.
    pub fn map_vectors(&mut self, mut f: impl FnMut(&mut [f32])) {
        for v in self.vectors.chunks_exact_mut(self.states) {
            f(v);
        }
    }

    /// `max_i α_i · b` for every belief, and the first maximising vector (sets must not be
    /// empty).
    pub fn values(&self, beliefs: &BeliefSet) -> (Vec<f32>, Vec<u32>) {
        assert!(!self.is_empty(), "values of an empty set");
        let best: Vec<(f32, u32)> = self.blocks(beliefs, |out, rows| {
            out.chunks_exact(self.len())
                .take(rows)
                .map(argmax)
                .collect()
        });
        best.into_iter().unzip()
    }

    /// Every `α_i · b`: `len()` rows of one value per belief.
    pub fn value_matrix(&self, beliefs: &BeliefSet) -> Vec<f32> {
        let n = beliefs.len();
        let rows: Vec<Vec<f32>> = self
            .vectors
            .par_chunks(BLOCK * self.states)
            .map(|block| {
                let count = block.len() / self.states;
                let mut out = vec![0.0f32; count * n];
                matmul_transposed(block, beliefs.data(), count, n, self.states, &mut out);
                out
            })
            .collect();
        rows.concat()
    }

    /// Runs `per_block` on the belief × vector products of each block of beliefs, in parallel,
    /// and concatenates what it returns in belief order.
    fn blocks<R: Send>(
        &self,
        beliefs: &BeliefSet,
        per_block: impl Fn(&[f32], usize) -> Vec<R> + Sync,
    ) -> Vec<R> {
        assert_eq!(beliefs.states(), self.states, "beliefs of another case");
        let k = self.len();
        let parts: Vec<Vec<R>> = beliefs
            .data()
            .par_chunks(BLOCK * self.states)
            .map(|block| {
                let rows = block.len() / self.states;
                let mut out = vec![0.0f32; rows * k];
                matmul_transposed(block, &self.vectors, rows, k, self.states, &mut out);
                per_block(&out, rows)
            })
            .collect();
        parts.into_iter().flatten().collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_take_the_best_vector() {
        let beliefs = BeliefSet::from_rows(3, vec![1.0, 0.0, 0.0, 0.0, 0.5, 0.5]).unwrap();
        let mut set = AlphaSet::new(3);
        set.push(0, &[-1.0, -5.0, -5.0]);
        set.push(2, &[-3.0, -2.0, -2.0]);
        let (values, best) = set.values(&beliefs);
        assert_eq!(values, [-1.0, -2.0]);
        assert_eq!(best, [0, 1]);
        assert_eq!(set.value_matrix(&beliefs), [-1.0, -5.0, -3.0, -2.0]);
        let picked = set.select(&[1]);
        assert_eq!(picked.len(), 1);
        assert_eq!(picked.action(0), 2);
    }
}
