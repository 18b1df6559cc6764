//! A fixed subspace of the vectors over the relative states, for a Perseus solve whose every
//! vector lies in it: an orthonormal basis `B` (`r × S`, `B Bᵀ = I`), each backed-up vector
//! replaced by its orthogonal projection `Bᵀ (B α)` before it is kept.
//!
//! A set solved this way is its own solution within the subspace, written exactly as a
//! low-rank file of rank `r` ([`super::LowRankSet`]); a set factored after the solve
//! ([`super::LowRankSet::factor`]) only approximates another set's values, and where a
//! policy's decisions rest on small differences of value (late in a long search) those
//! approximations are what goes wrong. Projection keeps Perseus's rule: a projected backup
//! that would lower its belief's value is not kept (the old vector best there is), so no
//! belief of the set loses value from one stage to the next.
//!
//! The basis spans the solve's own fixed directions first (its start vectors, and the
//! shaping potential `|u|₁` so that shaped and unshaped vectors both lie in it), then the
//! leading right singular vectors of a reference set (a dense solve of the same case), by
//! Gram-Schmidt in `f64`.

use super::{AlphaSet, LowRankSet};
use crate::error::{Result, ensure};

/// Directions whose part outside the span so far is below this fraction of their norm are
/// dependent on it and skipped.
const DEPENDENT: f64 = 1e-6;

/// An orthonormal basis of a subspace of the vectors over `states` relative states.
#[derive(Clone, Debug, PartialEq)]
pub struct Basis {
    states: usize,
    /// `rank` orthonormal rows of `states` entries.
    rows: Vec<f64>,
    /// The same in `f32`, for products with beliefs and vectors.
    rows_f32: Vec<f32>,
}

impl Basis {
    /// The first `rank` independent directions of `fixed` then `candidates` (each row of
    /// `states` entries), orthonormalised in that order: fewer where fewer are independent.
    /// Fails if none is, or a row has the wrong length or is not finite.
    pub fn spanning<'a>(
        states: usize,
        fixed: impl IntoIterator<Item = &'a [f32]>,
        candidates: impl IntoIterator<Item = &'a [f32]>,
        rank: usize,
    ) -> Result<Basis> {
        ensure!(rank >= 1, "a subspace of rank at least 1");
        ensure!(
            rank <= states,
            "a rank of at most {states} (the number of relative states), not {rank}"
        );
        let mut rows: Vec<f64> = Vec::with_capacity(rank * states);
        let mut found = 0;
        for (k, row) in fixed.into_iter().chain(candidates).enumerate() {
            if found == rank {
                break;
            }
            ensure!(
                row.len() == states,
                "direction {k} has {} entries, not {states}",
                row.len()
            );
            let mut v: Vec<f64> = row.iter().map(|&x| f64::from(x)).collect();
            let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
            ensure!(norm.is_finite(), "direction {k} is not finite");
            if norm == 0.0 {
                continue;
            }
            // Twice, so that what is left is orthogonal to working precision (Kahan's "twice
            // is enough").
            for _ in 0..2 {
                for b in rows.chunks_exact(states) {
                    let c: f64 = b.iter().zip(&v).map(|(b, v)| b * v).sum();
                    for (v, b) in v.iter_mut().zip(b) {
                        *v -= c * b;
                    }
                }
            }
            let rest = v.iter().map(|x| x * x).sum::<f64>().sqrt();
            if rest <= DEPENDENT * norm {
                continue;
            }
            rows.extend(v.iter().map(|x| x / rest));
            found += 1;
        }
        ensure!(found > 0, "no nonzero direction to span a subspace with");
        let rows_f32 = rows.iter().map(|&b| b as f32).collect();
        Ok(Basis {
            states,
            rows,
            rows_f32,
        })
    }

    /// The subspace of the solve's `fixed` directions and the leading right singular vectors
    /// of `reference` ([`LowRankSet::factor`], plain), `rank` in all.
    pub fn around(fixed: &[Vec<f32>], reference: &AlphaSet, rank: usize) -> Result<Basis> {
        let states = reference.states();
        // The reference's leading directions, at most as many as could be needed.
        let factored = LowRankSet::factor(reference, rank.min(reference.len()), None)?;
        let candidates: Vec<&[f32]> = (0..factored.rank())
            .map(|j| factored.basis_row(j))
            .collect();
        Basis::spanning(
            states,
            fixed.iter().map(Vec::as_slice),
            candidates,
            rank.min(states),
        )
    }

    /// Number of directions.
    pub fn rank(&self) -> usize {
        self.rows.len() / self.states
    }

    /// Entries per direction.
    pub fn states(&self) -> usize {
        self.states
    }

    /// The rows in `f32`, row after row (`rank × states`).
    pub fn rows(&self) -> &[f32] {
        &self.rows_f32
    }

    /// The coordinates `B v` of `v`.
    pub fn coordinates(&self, v: &[f32]) -> Vec<f64> {
        assert_eq!(v.len(), self.states, "a vector of another case");
        self.rows
            .chunks_exact(self.states)
            .map(|b| b.iter().zip(v).map(|(b, &v)| b * f64::from(v)).sum())
            .collect()
    }

    /// Replaces `v` by its orthogonal projection `Bᵀ (B v)` on the subspace.
    pub fn project(&self, v: &mut [f32]) {
        let c = self.coordinates(v);
        let mut out = vec![0.0f64; self.states];
        for (b, &c) in self.rows.chunks_exact(self.states).zip(&c) {
            for (o, b) in out.iter_mut().zip(b) {
                *o += c * b;
            }
        }
        for (v, o) in v.iter_mut().zip(out) {
            *v = o as f32;
        }
    }

    /// `set`, whose vectors lie in the subspace, stored in it: the basis and each vector's
    /// coordinates. What is outside the subspace is dropped (and counted in
    /// [`LowRankSet::relative_error`]).
    pub fn low_rank(&self, set: &AlphaSet) -> Result<LowRankSet> {
        ensure!(
            set.states() == self.states,
            "a set of another case for this subspace"
        );
        ensure!(!set.is_empty(), "an empty alpha set");
        let mut coefficients = Vec::with_capacity(set.len() * self.rank());
        let mut energy = 0.0f64;
        let mut kept = 0.0f64;
        for k in 0..set.len() {
            let v = set.vector(k);
            energy += v.iter().map(|&x| f64::from(x).powi(2)).sum::<f64>();
            let c = self.coordinates(v);
            kept += c.iter().map(|c| c * c).sum::<f64>();
            coefficients.extend(c.iter().map(|&c| c as f32));
        }
        Ok(LowRankSet::from_parts(
            self.states,
            (0..set.len()).map(|k| set.action(k)).collect(),
            self.rows_f32.clone(),
            coefficients,
            energy,
            (energy - kept).max(0.0),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_are_orthonormal_and_span_fixed_directions_first() {
        let fixed = [vec![1.0f32, 1.0, 0.0, 0.0]];
        let candidates = [
            vec![2.0f32, 2.0, 0.0, 0.0], // dependent on the fixed one: skipped
            vec![1.0, 0.0, 1.0, 0.0],
            vec![0.0, 0.0, 0.0, 3.0],
        ];
        let basis = Basis::spanning(
            4,
            fixed.iter().map(Vec::as_slice),
            candidates.iter().map(Vec::as_slice),
            3,
        )
        .unwrap();
        assert_eq!(basis.rank(), 3);
        for i in 0..3 {
            for j in 0..3 {
                let dot: f64 = basis.rows[i * 4..(i + 1) * 4]
                    .iter()
                    .zip(&basis.rows[j * 4..(j + 1) * 4])
                    .map(|(a, b)| a * b)
                    .sum();
                let expected = if i == j { 1.0 } else { 0.0 };
                assert!((dot - expected).abs() < 1e-12, "({i}, {j}): {dot}");
            }
        }
        // Every direction given lies in the span; a vector outside loses its outside part.
        for v in fixed.iter().chain(&candidates) {
            let mut p = v.clone();
            basis.project(&mut p);
            for (a, b) in p.iter().zip(v) {
                assert!((a - b).abs() < 1e-6);
            }
        }
        let mut outside = vec![0.0f32, 1.0, 0.0, 0.0];
        basis.project(&mut outside);
        // The projection of (0,1,0,0) on span{(1,1,0,0), (1,0,1,0)}; nothing on (0,0,0,1).
        let expected = [1.0 / 3.0, 2.0 / 3.0, -1.0 / 3.0, 0.0];
        for (a, b) in outside.iter().zip(expected) {
            assert!((a - b).abs() < 1e-6, "{outside:?}");
        }
    }

    #[test]
    fn dependent_directions_give_a_lower_rank_and_bad_rows_are_refused() {
        let rows = [vec![1.0f32, 0.0], vec![2.0, 0.0]];
        let basis = Basis::spanning(2, [], rows.iter().map(Vec::as_slice), 2).unwrap();
        assert_eq!(basis.rank(), 1);
        let zero = [vec![0.0f32, 0.0]];
        assert!(Basis::spanning(2, [], zero.iter().map(Vec::as_slice), 1).is_err());
        let nan = [vec![f32::NAN, 0.0]];
        assert!(Basis::spanning(2, [], nan.iter().map(Vec::as_slice), 1).is_err());
        let short = [vec![1.0f32]];
        assert!(Basis::spanning(2, [], short.iter().map(Vec::as_slice), 1).is_err());
        assert!(Basis::spanning(2, [], rows.iter().map(Vec::as_slice), 0).is_err());
        assert!(Basis::spanning(2, [], rows.iter().map(Vec::as_slice), 3).is_err());
    }

    #[test]
    fn a_set_in_the_subspace_is_stored_exactly_in_low_rank() {
        let mut reference = AlphaSet::new(5);
        reference.push(0, &[1.0, 2.0, 0.0, 0.0, 1.0]);
        reference.push(1, &[0.0, 1.0, 3.0, 0.0, 0.0]);
        reference.push(2, &[1.0, 3.0, 3.0, 0.0, 1.0]); // the sum of the two
        let fixed = vec![vec![0.0f32, 0.0, 0.0, 1.0, 0.0]];
        let basis = Basis::around(&fixed, &reference, 8).unwrap();
        // One fixed direction and the reference's two.
        assert_eq!(basis.rank(), 3);
        let mut set = AlphaSet::new(5);
        set.push(3, &[2.0, 5.0, 3.0, -4.0, 2.0]); // in the span
        let low = basis.low_rank(&set).unwrap();
        assert_eq!(low.rank(), 3);
        assert!(low.relative_error() < 1e-6, "{}", low.relative_error());
        for (a, b) in low.vector(0).iter().zip(set.vector(0)) {
            assert!((a - b).abs() < 1e-5);
        }
    }
}
