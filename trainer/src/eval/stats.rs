//! Statistics of a set of episodes, computed as the reference does.
//!
//! From the episode-averaged pdf `f(t)`: `P(failure) = 1 - Σ f(t)` (0 if below 1e-6);
//! `Mean T = Σ t f(t) / Σ f(t)` (conditional on success); `P50`, `P99`: where the
//! (unconditional) CDF crosses 0.5 / 0.99, interpolated linearly between integer steps (none
//! if it never does); mean cumulative hits from the hits pdf, conditional on success. The
//! standard error of Mean T is the population standard deviation of the per-episode expected
//! times over √N.

use super::episode::{End, Outcome};

/// Failure probabilities at or below this are reported as 0 (estimator noise).
pub const P_FAIL_FLOOR: f64 = 1e-6;

/// Sums of episode outcomes, kept exact: every probability and search time is added as a
/// fixed-point integer (units of 2^-64, far below any figure's precision), so the sums do not
/// depend on the order episodes are added in. A report therefore depends neither on how
/// episodes were spread over threads nor on how a run was split into shards
/// ([`Accumulator::merge`] of the shards' sums is the whole run's, bit for bit).
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Accumulator {
    /// `Σ f_i(t)` over episodes, per step `t`.
    pdf_t: Vec<u128>,
    /// `Σ` of the episodes' hits pdfs, per cumulative hit count.
    pdf_hits: Vec<u128>,
    /// Episodes.
    episodes: u64,
    /// `Σ t_i` and `Σ t_i²` of the episodes' expected times.
    t_sum: u128,
    t_square_sum: u128,
    /// The same over episodes with a positive time (physical mode's successes).
    found: u64,
    found_t_sum: u128,
    found_t_square_sum: u128,
    successes: u64,
    max_steps: u64,
    stuck: u64,
    runtime_errors: u64,
    steps: u64,
    compared: (u64, u64),
}

/// The fixed-point unit, `2^64`: a value `v` is kept as `round(v 2^64)`.
const UNIT: f64 = 18_446_744_073_709_551_616.0;

/// The most episodes one accumulator counts: the sums of squared times (below `2^92` each)
/// stay within `u128`.
pub const MAX_EPISODES: u64 = 1 << 32;

/// `v >= 0` in fixed point (the product with a power of two is exact, the rounding loses only
/// what is below `2^-65`).
fn fixed(v: f64) -> u128 {
    (v * UNIT).round() as u128
}

fn real(v: u128) -> f64 {
    v as f64 / UNIT
}

fn add_into(total: &mut Vec<u128>, part: impl ExactSizeIterator<Item = u128>) {
    if total.len() < part.len() {
        total.resize(part.len(), 0);
    }
    for (t, p) in total.iter_mut().zip(part) {
        *t += p;
    }
}

/// The figures of a set of episodes.
#[derive(Clone, Debug, PartialEq)]
pub struct Summary {
    /// Episodes.
    pub episodes: u64,
    /// Mean search time, conditional on success.
    pub mean_t: f64,
    /// Its standard error.
    pub mean_t_stderr: f64,
    /// Probability of never finding the source.
    pub p_fail: f64,
    /// Median search time (unconditional CDF), if the CDF reaches 0.5.
    pub p50_t: Option<f64>,
    /// 99th percentile of the search time, if the CDF reaches 0.99.
    pub p99_t: Option<f64>,
    /// Mean cumulative hits at the time the source is found.
    pub mean_hits: f64,
    /// Episode-averaged `f(t)`.
    pub pdf_t: Vec<f64>,
    /// Episodes that ended on `Tmax`, stuck, or a runtime error.
    pub failed_episodes: u64,
    /// Episodes ended by a runtime error (a refused decision or update).
    pub runtime_errors: u64,
    /// Mean number of steps simulated per episode.
    pub mean_steps: f64,
    /// Decisions asked of the comparison policy, and how many agreed.
    pub compared: (u64, u64),
}

impl Summary {
    /// The fraction of decisions on which the comparison policy agreed, if it was asked.
    pub fn agreement(&self) -> Option<f64> {
        (self.compared.0 > 0).then(|| self.compared.1 as f64 / self.compared.0 as f64)
    }
}

impl Accumulator {
    /// Adds one episode.
    pub fn push(&mut self, outcome: &Outcome) {
        add_into(&mut self.pdf_t, outcome.pdf_t.iter().map(|&p| fixed(p)));
        add_into(
            &mut self.pdf_hits,
            outcome.pdf_hits.iter().map(|&p| fixed(p)),
        );
        let t = outcome.t_mean;
        self.episodes += 1;
        self.t_sum += fixed(t);
        self.t_square_sum += fixed(t * t);
        if t > 0.0 {
            self.found += 1;
            self.found_t_sum += fixed(t);
            self.found_t_square_sum += fixed(t * t);
        }
        self.steps += u64::from(outcome.steps);
        self.compared.0 += u64::from(outcome.compared.0);
        self.compared.1 += u64::from(outcome.compared.1);
        match outcome.end {
            End::Success => self.successes += 1,
            End::MaxSteps => self.max_steps += 1,
            End::Stuck => self.stuck += 1,
            End::RuntimeError => self.runtime_errors += 1,
        }
    }

    /// Adds every episode of `other` (another shard of the same run).
    pub fn merge(&mut self, other: &Accumulator) {
        add_into(&mut self.pdf_t, other.pdf_t.iter().copied());
        add_into(&mut self.pdf_hits, other.pdf_hits.iter().copied());
        self.episodes += other.episodes;
        self.t_sum += other.t_sum;
        self.t_square_sum += other.t_square_sum;
        self.found += other.found;
        self.found_t_sum += other.found_t_sum;
        self.found_t_square_sum += other.found_t_square_sum;
        self.successes += other.successes;
        self.max_steps += other.max_steps;
        self.stuck += other.stuck;
        self.runtime_errors += other.runtime_errors;
        self.steps += other.steps;
        self.compared.0 += other.compared.0;
        self.compared.1 += other.compared.1;
    }

    /// Episodes so far.
    pub fn episodes(&self) -> u64 {
        self.episodes
    }

    /// The statistics. In physical mode each successful episode's `t_mean` is its `T`, and the
    /// standard error is taken over successful episodes only.
    pub fn summary(&self, physical: bool) -> Summary {
        let n = self.episodes().max(1) as f64;
        let pdf_t: Vec<f64> = self.pdf_t.iter().map(|&p| real(p) / n).collect();
        let found: f64 = pdf_t.iter().sum();
        let mean_t = pdf_mean(&pdf_t);
        let raw_fail = 1.0 - found;
        let p_fail = if raw_fail <= P_FAIL_FLOOR {
            0.0
        } else {
            raw_fail
        };
        let pdf_hits: Vec<f64> = self.pdf_hits.iter().map(|&p| real(p)).collect();
        let mean_hits = pdf_mean(&pdf_hits);
        // Failed physical episodes have no search time; t_mean is 0 for them.
        let (count, sum, square_sum) = if physical {
            (self.found, self.found_t_sum, self.found_t_square_sum)
        } else {
            (self.episodes, self.t_sum, self.t_square_sum)
        };
        let mean_t_stderr = if count == 0 {
            f64::NAN
        } else {
            let k = count as f64;
            let m = real(sum) / k;
            let var = (real(square_sum) / k - m * m).max(0.0);
            var.sqrt() / k.sqrt()
        };
        Summary {
            episodes: self.episodes(),
            mean_t,
            mean_t_stderr,
            p_fail,
            p50_t: percentile(&pdf_t, 0.5),
            p99_t: percentile(&pdf_t, 0.99),
            mean_hits,
            pdf_t,
            failed_episodes: self.max_steps + self.stuck + self.runtime_errors,
            runtime_errors: self.runtime_errors,
            mean_steps: self.steps as f64 / n,
            compared: self.compared,
        }
    }
}

/// `Σ i p_i / Σ p_i` for a (not necessarily normalised) pdf indexed by value; NaN if empty.
fn pdf_mean(pdf: &[f64]) -> f64 {
    let total: f64 = pdf.iter().sum();
    if total > 0.0 {
        pdf.iter()
            .enumerate()
            .map(|(i, p)| i as f64 * p)
            .sum::<f64>()
            / total
    } else {
        f64::NAN
    }
}

/// The step at which the CDF of `pdf` (index = step) first reaches `level`, interpolated
/// linearly from the previous step; `None` if it never does.
pub fn percentile(pdf: &[f64], level: f64) -> Option<f64> {
    let mut cdf = 0.0;
    for (t, &p) in pdf.iter().enumerate() {
        let cdf_prev = cdf;
        cdf += p;
        if cdf >= level {
            if t == 0 || cdf == cdf_prev {
                return Some(t as f64);
            }
            return Some((t - 1) as f64 + (level - cdf_prev) / (cdf - cdf_prev));
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    fn outcome(pdf_t: Vec<f64>, t_mean: f64, end: End) -> Outcome {
        let total = pdf_t.iter().sum();
        Outcome {
            pdf_t,
            pdf_hits: vec![total],
            t_mean,
            steps: 3,
            end,
            h0: 1,
            compared: (0, 0),
        }
    }

    #[test]
    fn percentile_interpolates_between_steps() {
        // CDF 0, 0.25, 0.75, 1.0 at t = 0..=3: it crosses 0.5 halfway from t = 1 to t = 2.
        let pdf = [0.0, 0.25, 0.5, 0.25];
        assert_eq!(percentile(&pdf, 0.5), Some(1.5));
        assert_eq!(percentile(&pdf, 0.25), Some(1.0));
        assert_eq!(percentile(&[0.0, 0.5], 0.99), None);
    }

    #[test]
    fn standard_error_is_population_sd_over_root_n() {
        let mut acc = Accumulator::default();
        acc.push(&outcome(vec![0.0, 1.0], 1.0, End::Success));
        acc.push(&outcome(vec![0.0, 0.0, 0.0, 1.0], 3.0, End::Success));
        // Population SD of {1, 3} is 1 (the sample SD would be sqrt 2).
        assert!((acc.summary(false).mean_t_stderr - 1.0 / 2f64.sqrt()).abs() < 1e-15);
    }

    #[test]
    fn tiny_failure_probability_reports_as_zero() {
        let summary = |missing: f64| {
            let mut acc = Accumulator::default();
            acc.push(&outcome(vec![0.0, 1.0 - missing], 1.0, End::Success));
            acc.summary(false).p_fail
        };
        assert_eq!(summary(5e-7), 0.0);
        assert!((summary(2e-6) - 2e-6).abs() < 1e-15);
    }

    #[test]
    fn mean_is_conditional_on_success() {
        let mut acc = Accumulator::default();
        acc.push(&outcome(vec![0.0, 0.5, 0.0, 0.25], 2.0, End::MaxSteps));
        acc.push(&outcome(vec![0.0, 0.0, 1.0], 2.0, End::Success));
        let s = acc.summary(false);
        // f = (0, 0.25, 0.5, 0.125): found 0.875, mean (0.25 + 1 + 0.375) / 0.875.
        assert!((s.mean_t - 1.625 / 0.875).abs() < 1e-12);
        assert!((s.p_fail - 0.125).abs() < 1e-12);
        assert_eq!(s.failed_episodes, 1);
        assert_eq!(s.mean_t_stderr, 0.0);
    }
}
