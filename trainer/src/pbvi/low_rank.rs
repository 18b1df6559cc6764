//! An alpha-vector set in low rank: the `n` vectors of `S` entries as the rows of a matrix
//! `A` (`n × S`), approximated by `A ≈ C B`, `B` spanning the `r` leading right singular
//! vectors and `C` each vector's coordinates in them: the truncated SVD `U_r Σ_r V_rᵀ`, the
//! best rank-`r` approximation in the Frobenius norm (Eckart–Young). Which factor holds `Σ_r`
//! depends on the side factored (`B = V_rᵀ` and `C = A V_r`, or `C = U_r` and `B = U_rᵀ A`);
//! the product, which is all the runtime uses, is the same. The runtime decides by the same
//! rule, `max_k α_k · b`, computed as `r` projections of the belief followed by `n` products
//! of `r` numbers ([`plume_runtime::policy::AlphaVectors`]), so a set costs `r (S + n)`
//! numbers instead of `n S` in its file and in each decision.
//!
//! The vectors of a Perseus solve on a windy grid are far from independent (2,318 vectors of
//! 13,041 entries keep all but 2e-4 of their energy in rank 64), but what a decision needs is
//! the order of the values of nearby vectors, so a rank is only as good as its evaluation.

use nalgebra::{DMatrix, SymmetricEigen};
use plume_runtime::case::Case;
use rayon::prelude::*;

use super::beliefs::{Collection, collect};
use super::{AlphaSet, BeliefSet};
use crate::error::{Result, bail, ensure};
use crate::eval::episode::Mode;
use crate::eval::selection::{Evaluation, FileEvaluator};
use crate::io::policy_file::write_low_rank_alpha_vectors;
use plume_host::policy::{LoadedFile, PolicySpec};
use plume_host::rng::derived_seed;

/// The largest `min(vectors, entries)` factored: the eigensolver's work grows as its cube.
pub const MAX_FACTORED_SIDE: usize = 6_000;

/// A set of alpha vectors stored as a basis and coordinates.
#[derive(Clone, Debug, PartialEq)]
pub struct LowRankSet {
    states: usize,
    actions: Vec<u8>,
    /// `rank` rows of `states` entries (orthonormal when the states' side was factored).
    basis: Vec<f32>,
    /// `count` rows of `rank` entries (orthonormal columns when the vectors' side was).
    coefficients: Vec<f32>,
    /// The squared Frobenius norm of the set, and of what the rank leaves out.
    energy: f64,
    residual_energy: f64,
    /// `‖(A - Â) Wᵀ‖ / ‖A Wᵀ‖` on the beliefs the factorisation was weighted by.
    belief_error: Option<f64>,
}

impl LowRankSet {
    /// The rank-`rank` truncated SVD of `set` (a lower rank where the set has fewer
    /// independent directions: singular values below `1e-7` of the largest are dropped).
    ///
    /// With `beliefs`, the rank-`rank` set closest to `set` in its values on those beliefs
    /// instead, `min ‖(A - Â) Wᵀ‖` over the beliefs' rows `W`: the vectors projected on the
    /// leading left singular vectors `U_r` of the value matrix `Y = A Wᵀ`, `Â = U_r (U_rᵀ A)`
    /// (any rank-`r` `Â` leaves at least the part of `Y` outside its `r` leading directions).
    /// Where a policy decides by comparing values on the beliefs it visits, these are the
    /// errors that change decisions.
    pub fn factor(set: &AlphaSet, rank: usize, beliefs: Option<&BeliefSet>) -> Result<LowRankSet> {
        let (n, s) = (set.len(), set.states());
        ensure!(n > 0, "an empty alpha set has no factorisation");
        ensure!(rank >= 1, "a rank of at least 1");
        let a = DMatrix::<f64>::from_row_iterator(n, s, set.vectors().iter().map(|&v| v.into()));
        let energy = a.norm_squared();
        ensure!(energy.is_finite(), "the set's entries overflow in f64");
        // The eigenvectors of the smaller Gram matrix are the singular vectors on that side.
        let by_vectors = n <= s || beliefs.is_some();
        let side = if by_vectors { n } else { s };
        ensure!(
            side <= MAX_FACTORED_SIDE,
            "{n} vectors of {s} entries: factoring needs {} at most {MAX_FACTORED_SIDE} \
             (prune the set first)",
            if beliefs.is_some() || s > MAX_FACTORED_SIDE {
                "the vectors"
            } else {
                "one side"
            }
        );
        let gram = match beliefs {
            Some(beliefs) => {
                ensure!(!beliefs.is_empty(), "no beliefs to weigh the values on");
                ensure!(beliefs.states() == s, "beliefs of another case");
                let m = beliefs.len();
                let values = set.value_matrix(beliefs);
                let y = DMatrix::<f64>::from_row_iterator(n, m, values.iter().map(|&v| v.into()));
                &y * y.transpose()
            }
            None if by_vectors => &a * a.transpose(),
            None => a.transpose() * &a,
        };
        let eigen = SymmetricEigen::new(gram);
        let mut order: Vec<usize> = (0..eigen.eigenvalues.len()).collect();
        order.sort_by(|&i, &j| eigen.eigenvalues[j].total_cmp(&eigen.eigenvalues[i]));
        let largest = eigen.eigenvalues[order[0]].max(0.0);
        let total: f64 = eigen.eigenvalues.iter().map(|&v| v.max(0.0)).sum();
        let kept: Vec<usize> = order
            .into_iter()
            .take(rank)
            .take_while(|&i| eigen.eigenvalues[i] > largest * 1e-14)
            .collect();
        if kept.is_empty() {
            bail!("every vector of the set is zero: nothing to factor");
        }
        let kept_eigen: f64 = kept.iter().map(|&i| eigen.eigenvalues[i]).sum();
        let leading =
            DMatrix::<f64>::from_fn(side, kept.len(), |i, j| eigen.eigenvectors[(i, kept[j])]);
        // Â = U (Uᵀ A) on the vectors' side, Â = (A V) Vᵀ on the states' side; either way the
        // projection is orthogonal, so ‖A - Â‖² = ‖A‖² - ‖Â‖².
        let (coefficients, basis) = if by_vectors {
            let basis = leading.transpose() * &a;
            (leading, basis)
        } else {
            (&a * &leading, leading.transpose())
        };
        let kept_energy = if by_vectors {
            basis.norm_squared()
        } else {
            coefficients.norm_squared()
        };
        let to_f32 = |m: &DMatrix<f64>| -> Vec<f32> {
            // Row-major, as the file stores them.
            m.transpose().iter().map(|&v| v as f32).collect()
        };
        Ok(LowRankSet {
            states: s,
            actions: (0..n).map(|k| set.action(k)).collect(),
            basis: to_f32(&basis),
            coefficients: to_f32(&coefficients),
            energy,
            residual_energy: (energy - kept_energy).max(0.0),
            belief_error: beliefs.map(|_| ((total - kept_eigen).max(0.0) / total).sqrt()),
        })
    }

    /// A set from its parts: `basis` (`rank` rows of `states`), `coefficients` (a row of
    /// `rank` per action), the squared Frobenius norm of the vectors they stand for and what
    /// the basis leaves of it.
    pub(super) fn from_parts(
        states: usize,
        actions: Vec<u8>,
        basis: Vec<f32>,
        coefficients: Vec<f32>,
        energy: f64,
        residual_energy: f64,
    ) -> LowRankSet {
        debug_assert_eq!(basis.len() % states, 0);
        debug_assert_eq!(coefficients.len(), actions.len() * (basis.len() / states));
        LowRankSet {
            states,
            actions,
            basis,
            coefficients,
            energy,
            residual_energy,
            belief_error: None,
        }
    }

    /// Basis vector `j` (of `rank()`).
    pub fn basis_row(&self, j: usize) -> &[f32] {
        &self.basis[j * self.states..(j + 1) * self.states]
    }

    /// The largest rank whose set of `count` vectors of `states` entries stores at most
    /// `numbers` numbers (0 if none does).
    pub fn rank_within(count: usize, states: usize, numbers: usize) -> usize {
        numbers / (count + states)
    }

    /// The most vectors a set of rank `rank` over `states` entries stores within `numbers`
    /// numbers (0 if not even one fits): the same count, `rank (states + vectors)`, solved
    /// for the vectors.
    pub fn vectors_within(rank: usize, states: usize, numbers: usize) -> usize {
        (numbers / rank.max(1)).saturating_sub(states)
    }

    /// Number of vectors.
    pub fn len(&self) -> usize {
        self.actions.len()
    }

    /// Always false: a factored set has at least one vector.
    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }

    /// Number of basis vectors.
    pub fn rank(&self) -> usize {
        self.basis.len() / self.states
    }

    /// Numbers stored, basis and coefficients.
    pub fn numbers(&self) -> usize {
        self.basis.len() + self.coefficients.len()
    }

    /// `‖A - C B‖ / ‖A‖` (Frobenius), from the singular values left out.
    pub fn relative_error(&self) -> f64 {
        if self.energy > 0.0 {
            (self.residual_energy / self.energy).sqrt()
        } else {
            0.0
        }
    }

    /// `‖(A - Â) Wᵀ‖ / ‖A Wᵀ‖`, the relative error of the values on the beliefs `W` the
    /// factorisation was weighted by (`None` if it was not).
    pub fn belief_error(&self) -> Option<f64> {
        self.belief_error
    }

    /// Vector `k` recombined in `f32`, in the runtime's order of summation.
    pub fn vector(&self, k: usize) -> Vec<f32> {
        let r = self.rank();
        let c = &self.coefficients[k * r..(k + 1) * r];
        let mut out = vec![0.0f32; self.states];
        for (j, &c) in c.iter().enumerate() {
            let row = &self.basis[j * self.states..(j + 1) * self.states];
            for (o, &b) in out.iter_mut().zip(row) {
                *o += c * b;
            }
        }
        out
    }

    /// The largest `|α_k[i] - (C B)_k[i]|` over the entries of `set` (the set factored).
    pub fn max_entry_error(&self, set: &AlphaSet) -> f32 {
        (0..self.len())
            .into_par_iter()
            .map(|k| {
                self.vector(k)
                    .iter()
                    .zip(set.vector(k))
                    .fold(0.0f32, |m, (&a, &b)| m.max((a - b).abs()))
            })
            .reduce(|| 0.0, f32::max)
    }

    /// The policy file of this set for `case` (whose relative states it is over).
    pub fn to_file(&self, case: &Case, lookahead: bool) -> Result<Vec<u8>> {
        write_low_rank_alpha_vectors(
            case,
            &self.actions,
            &self.basis,
            &self.coefficients,
            lookahead,
        )
    }
}

/// The family of the resampling rounds' seeds ([`derived_seed`]).
const RESAMPLE_SEEDS: u64 = 0x6c6f_7772_616e_6b30;

/// A factorisation of one round of [`compress_on_policy`], with its evaluation.
#[derive(Clone, Debug)]
pub struct Candidate {
    /// The round (0: beliefs along the input's searches only).
    pub round: u32,
    /// The factored set.
    pub set: LowRankSet,
    /// Beliefs it was fitted on.
    pub beliefs: usize,
    /// Its evaluation (none when there is a single round to choose from).
    pub evaluation: Option<Evaluation>,
}

/// Round 0 fits rank `rank` to the values of `set` on the beliefs of `collection` (along the
/// input's searches); each of `rounds` more samples as many beliefs along the last round's
/// low-rank policy, simulated as `resample_mode` says (so that the beliefs where its
/// decisions go wrong, which the input's searches never reach, are fitted too), and fits
/// again on every belief so far. With rounds, each round's file is evaluated by `evaluator`
/// and the best kept ([`Evaluation::better_than`], the first of equals); `on_round` sees
/// every candidate.
#[allow(clippy::too_many_arguments)]
pub fn compress_on_policy(
    case: &Case,
    set: &AlphaSet,
    rank: usize,
    lookahead: bool,
    collection: &Collection<'_>,
    rounds: u32,
    resample_mode: Mode,
    evaluator: &FileEvaluator,
    mut on_round: impl FnMut(&Candidate),
) -> Result<Candidate> {
    let mut beliefs = collect(case, collection)?;
    let mut best: Option<Candidate> = None;
    let mut last: Option<Vec<u8>> = None;
    for round in 0..=rounds {
        if let Some(bytes) = &last {
            let loaded = LoadedFile::new(bytes, format!("low rank, round {}", round - 1), case)?;
            let more = collect(
                case,
                &Collection {
                    policy: PolicySpec::File(&loaded),
                    seed: derived_seed(collection.seed, RESAMPLE_SEEDS, u64::from(round)),
                    mode: resample_mode,
                    ..*collection
                },
            )?;
            beliefs.extend(&more)?;
        }
        let low = LowRankSet::factor(set, rank, Some(&beliefs))?;
        let bytes = low.to_file(case, lookahead)?;
        let evaluation = if rounds > 0 {
            Some(evaluator.evaluate(&bytes, &format!("low rank, round {round}"))?)
        } else {
            None
        };
        let candidate = Candidate {
            round,
            set: low,
            beliefs: beliefs.len(),
            evaluation,
        };
        on_round(&candidate);
        let better = match (&best, &candidate.evaluation) {
            (None, _) => true,
            (Some(b), Some(e)) => b.evaluation.is_some_and(|b| e.better_than(&b)),
            _ => false,
        };
        last = Some(bytes);
        if better {
            best = Some(candidate);
        }
    }
    Ok(best.expect("round 0"))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `count` vectors of `states` entries: `Σ_c scale^c · sin(...)` over `components`, plus
    /// `noise` of another shape, so that the set has `components` strong directions.
    fn set_of(count: usize, states: usize, components: usize, noise: f32) -> AlphaSet {
        let mut set = AlphaSet::new(states);
        for k in 0..count {
            let vector: Vec<f32> = (0..states)
                .map(|i| {
                    let (k, i) = (k as f32, i as f32);
                    let strong: f32 = (0..components)
                        .map(|c| {
                            let c = c as f32;
                            0.5f32.powf(c) * (0.3 * k * (c + 1.0) + 0.05 * i * (c + 2.0)).sin()
                        })
                        .sum();
                    -20.0 + 10.0 * strong + noise * (1.7 * k * i + 0.3 * i).cos()
                })
                .collect();
            set.push((k % 4) as u8, &vector);
        }
        set
    }

    #[test]
    fn full_rank_reproduces_the_set_on_either_side() {
        // 12 vectors of 169 entries (the vectors' side), 200 of 169 (the states' side).
        for (count, rank) in [(12, 12), (200, 169)] {
            let set = set_of(count, 169, 3, 0.1);
            let low = LowRankSet::factor(&set, rank, None).unwrap();
            assert_eq!((low.len(), low.rank()), (count, rank));
            assert_eq!(low.numbers(), rank * (169 + count));
            assert!(low.relative_error() < 1e-6, "{}", low.relative_error());
            assert!(
                low.max_entry_error(&set) < 1e-3,
                "{}",
                low.max_entry_error(&set)
            );
            assert_eq!(low.belief_error(), None);
        }
    }

    #[test]
    fn the_error_falls_with_the_rank_to_what_the_strong_directions_leave() {
        // Each component `sin(a k + b i)` spans two directions (its sine and cosine parts), and
        // the constant -20 one more: 7 strong directions.
        let set = set_of(40, 169, 3, 0.01);
        let errors: Vec<f64> = (1..=8)
            .map(|rank| {
                LowRankSet::factor(&set, rank, None)
                    .unwrap()
                    .relative_error()
            })
            .collect();
        assert!(
            errors.windows(2).all(|w| w[1] <= w[0] + 1e-12),
            "{errors:?}"
        );
        assert!(
            errors[6] < 1e-3 && errors[5] > 10.0 * errors[6],
            "{errors:?}"
        );
        // The error reported is the error of the vectors as stored, in f32.
        let low = LowRankSet::factor(&set, 2, None).unwrap();
        let direct: f64 = (0..set.len())
            .flat_map(|k| {
                let v = low.vector(k);
                let a = set.vector(k).to_vec();
                v.into_iter().zip(a).map(|(v, a)| f64::from(v - a).powi(2))
            })
            .sum::<f64>();
        let energy: f64 = set.vectors().iter().map(|&v| f64::from(v).powi(2)).sum();
        assert!(((direct / energy).sqrt() - low.relative_error()).abs() < 1e-4);
    }

    #[test]
    fn weighting_by_beliefs_fits_their_values_better_than_every_entry_alike() {
        let states = 169;
        let set = set_of(30, states, 6, 0.5);
        // Beliefs on the first 40 states only, as a search's beliefs sit on part of the grid.
        let rows: Vec<f32> = (0..60)
            .flat_map(|b| {
                let raw: Vec<f32> = (0..states)
                    .map(|i| {
                        if i < 40 {
                            1.0 + ((b * 7 + i * 3) % 11) as f32
                        } else {
                            0.0
                        }
                    })
                    .collect();
                let sum: f32 = raw.iter().sum();
                raw.into_iter().map(move |p| p / sum)
            })
            .collect();
        let beliefs = BeliefSet::from_rows(states, rows).unwrap();
        let value_error = |low: &LowRankSet| -> f64 {
            (0..set.len())
                .map(|k| {
                    let (v, a) = (low.vector(k), set.vector(k));
                    (0..beliefs.len())
                        .map(|b| {
                            let w = beliefs.row(b);
                            let d: f64 = (0..states)
                                .map(|i| f64::from(w[i]) * f64::from(v[i] - a[i]))
                                .sum();
                            d * d
                        })
                        .sum::<f64>()
                })
                .sum()
        };
        for rank in [1, 2, 4] {
            let plain = LowRankSet::factor(&set, rank, None).unwrap();
            let weighted = LowRankSet::factor(&set, rank, Some(&beliefs)).unwrap();
            assert!(
                weighted
                    .belief_error()
                    .is_some_and(|e| (0.0..1.0).contains(&e))
            );
            let (p, w) = (value_error(&plain), value_error(&weighted));
            assert!(w < 0.5 * p, "rank {rank}: weighted {w:.3e}, plain {p:.3e}");
        }
    }

    #[test]
    fn the_rank_within_a_budget_counts_basis_and_coefficients() {
        // windy-rare's 2,318-vector set in the 870,000 numbers; isotropic-small's
        // 2,614 vectors in the 90-vector set's 123,210.
        assert_eq!(LowRankSet::rank_within(2318, 13041, 870_000), 56);
        assert_eq!(LowRankSet::rank_within(2614, 1369, 123_210), 30);
        assert_eq!(LowRankSet::rank_within(10, 169, 100), 0);
        // And the other way: rank 56 in those 870,000 holds 2,494 vectors.
        assert_eq!(LowRankSet::vectors_within(56, 13041, 870_000), 2494);
        assert_eq!(LowRankSet::vectors_within(4, 169, 600), 0);
    }

    #[test]
    fn empty_zero_and_oversized_sets_are_refused() {
        assert!(LowRankSet::factor(&AlphaSet::new(169), 1, None).is_err());
        let mut zero = AlphaSet::new(169);
        zero.push(0, &[0.0; 169]);
        assert!(LowRankSet::factor(&zero, 1, None).is_err());
        assert!(LowRankSet::factor(&set_of(3, 169, 1, 0.0), 0, None).is_err());
    }
}
