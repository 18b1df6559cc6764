//! The set `B0` of initial beliefs and their probabilities (paper, appendix B.1).
//!
//! A search starts when the agent, at its start cell, detects odor: `h0 >= 1` hits. Before
//! that the source is uniform, so `b0(h0)` is the uniform prior `1 / (cells - 1)` updated once
//! with `h0` at the start cell. On isotropic cases `h0` is drawn with
//! `Pr(h0) ∝ Σ_{r=1}^{1000λ/Δx - 1} Pr(h0 | mu(r)) 2πr` (a radial sum over an infinite domain
//! with a uniform source); on windy cases hits are binary and `h0 = 1`.
//!
//! ```
//! use plume_runtime::{case::Preset, prior::InitialHits};
//! let b0 = InitialHits::of(&Preset::IsotropicSmall.case());
//! assert!((b0.probability(1) - 0.8491874050807561).abs() < 1e-12);
//! assert!((b0.probability(2) - 0.15081259491924387).abs() < 1e-12);
//! ```

use crate::belief::{Belief, BeliefError};
use crate::case::Case;
use crate::model::{HitModel, Likelihood, MAX_HIT_VALUES, lumped_poisson};
use crate::real::Real;

/// The distribution of the initial hit `h0` that defines `B0`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InitialHits {
    probabilities: [f64; MAX_HIT_VALUES],
    hit_values: usize,
}

impl InitialHits {
    /// `Pr(h0)` for `case` (index `h0`; `Pr(0) = 0`).
    pub fn of(case: &Case) -> InitialHits {
        let n = case.hit_values();
        let mut probabilities = [0.0; MAX_HIT_VALUES];
        match *case.hit_model() {
            HitModel::Isotropic { lambda_over_dx, .. } => {
                let r_max = libm::round(1000.0 * lambda_over_dx) as i32 - 1;
                for r in 1..=r_max.max(1) {
                    let mu = case.hit_model().mean_hits(r, 0);
                    if mu == 0.0 {
                        break; // K0 has underflowed: no farther source can be detected
                    }
                    let pr = lumped_poisson(mu, n);
                    let weight = 2.0 * core::f64::consts::PI * f64::from(r);
                    for h in 1..n {
                        probabilities[h] += pr[h] * weight;
                    }
                }
                let total: f64 = probabilities.iter().sum();
                if total > 0.0 {
                    for p in probabilities.iter_mut() {
                        *p /= total;
                    }
                } else {
                    // A source too weak to ever be detected: start from one hit.
                    probabilities[1] = 1.0;
                }
            }
            HitModel::Windy { .. } => probabilities[1] = 1.0,
        }
        InitialHits {
            probabilities,
            hit_values: n,
        }
    }

    /// `Pr(h0 = hit)` (0 for `hit = 0` or out of range).
    pub fn probability(&self, hit: usize) -> f64 {
        self.probabilities.get(hit).copied().unwrap_or(0.0)
    }

    /// The `h0` values with non-zero probability, with their probabilities.
    pub fn iter(&self) -> impl Iterator<Item = (usize, f64)> + '_ {
        self.probabilities[..self.hit_values]
            .iter()
            .copied()
            .enumerate()
            .filter(|&(_, p)| p > 0.0)
    }

    /// The `h0` for a uniform draw `u` in `[0, 1)` (inverse CDF).
    pub fn sample(&self, u: f64) -> usize {
        let mut cumulative = 0.0;
        let mut last = 1;
        for (h, p) in self.iter() {
            cumulative += p;
            last = h;
            if u < cumulative {
                return h;
            }
        }
        last
    }
}

/// `b0(h0)`: the uniform prior updated with `h0` hits at the start cell, in `storage`.
pub fn initial_belief<'a, T: Real>(
    case: &Case,
    lik: &Likelihood<'_, T>,
    h0: usize,
    storage: &'a mut [T],
) -> Result<Belief<'a, T>, BeliefError> {
    let mut belief = Belief::uniform(case.grid(), case.start(), storage)?;
    belief.observe(lik, case.start(), h0)?;
    Ok(belief)
}
