//! How a solver judges the policies it produces: each candidate is written as a policy file,
//! loaded by the runtime and evaluated on the same fixed searches, and the better of two
//! evaluations is the one that fails less while either fails too often, otherwise the faster.
//!
//! Both solvers (`train perseus`, `train dqn`) select their output this way, so that what is
//! selected is exactly what a robot would run.

use crate::error::Result;
use plume_host::case::GivenCase;
use serde::{Deserialize, Serialize};

use super::{EvalConfig, Mode, Precision, evaluate};
use plume_host::policy::{LoadedFile, PolicySpec};

/// A policy whose failure probability is at most this is judged on its Mean T alone.
pub const ACCEPTABLE_P_FAIL: f64 = 1e-3;

/// Failure probabilities closer than this are the same: `1 - Σ pdf` carries the rounding of
/// its sum (two stages that each lose 2 of 500 searches give 4e-3 to within rounding, not
/// to the bit, and `==` then ranked them by that rounding), and one search more or less
/// moves it by at least `1/episodes`.
pub const SAME_P_FAIL: f64 = 1e-9;

/// An evaluation of a candidate policy.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// Mean search time, conditional on success.
    pub mean_t: f64,
    /// Its standard error.
    pub mean_t_stderr: f64,
    /// Probability of never finding the source.
    pub p_fail: f64,
}

impl Evaluation {
    /// Whether this is better than `other`: fewer failures while either fails too often,
    /// otherwise a shorter Mean T.
    pub fn better_than(&self, other: &Evaluation) -> bool {
        self.better_than_at(other, ACCEPTABLE_P_FAIL)
    }

    /// As [`Evaluation::better_than`], with failure probabilities up to `acceptable_p_fail`
    /// judged on Mean T alone: a run that must fail less than the default asks for it.
    pub fn better_than_at(&self, other: &Evaluation, acceptable_p_fail: f64) -> bool {
        let same_failures = (self.p_fail - other.p_fail).abs() <= SAME_P_FAIL;
        if !same_failures && (self.p_fail > acceptable_p_fail || other.p_fail > acceptable_p_fail) {
            self.p_fail < other.p_fail
        } else {
            self.mean_t < other.mean_t
        }
    }
}

/// Evaluates policy files on fixed searches in `f64`, so that two candidates are compared on
/// the same episodes: by default the paper's marginal estimator. Physical searches end at the
/// source, while marginal ones go on until the source is almost surely found; where searches
/// are long and policies still fail often (`windy-rare` early in a solve), physical ones
/// cost far less per episode.
#[derive(Clone, Debug)]
pub struct FileEvaluator {
    /// The case, and its name for reports.
    pub case: GivenCase,
    /// Episodes per evaluation.
    pub episodes: u64,
    /// Seed of every evaluation.
    pub seed: u64,
    /// How episodes are simulated.
    pub mode: Mode,
    /// A step budget below the case's `Tmax` (`None`: the case's): searches still going at
    /// it count as failures. It caps what a poor early candidate costs to evaluate where
    /// `Tmax` is long (10,000 steps on the windy cases); the reported figures of the chosen
    /// policy come from `plume eval`, with the case's own `Tmax`.
    pub t_max: Option<u32>,
    /// Worker threads (`None`: one per core).
    pub threads: Option<usize>,
}

impl FileEvaluator {
    /// Evaluates the policy file `bytes` (called `name` in errors), as the runtime loads it.
    pub fn evaluate(&self, bytes: &[u8], name: &str) -> Result<Evaluation> {
        let loaded = LoadedFile::new(bytes, name.to_string(), self.case.case())?;
        self.evaluate_policy(PolicySpec::File(&loaded))
    }

    /// Evaluates `policy` (a heuristic, or a file already loaded) on the same searches.
    pub fn evaluate_policy(&self, policy: PolicySpec<'_>) -> Result<Evaluation> {
        let case = match self.t_max {
            Some(t_max) => self.case.with_t_max(t_max.min(self.case.case().t_max()))?,
            None => self.case.clone(),
        };
        let report = evaluate(&EvalConfig {
            case,
            policy,
            compare: None,
            episodes: self.episodes,
            seed: self.seed,
            mode: self.mode,
            precision: Precision::F64,
            threads: self.threads,
            progress: false,
        })?;
        Ok(Evaluation {
            mean_t: report.summary.mean_t,
            mean_t_stderr: report.summary.mean_t_stderr,
            p_fail: report.summary.p_fail,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn evaluation(mean_t: f64, p_fail: f64) -> Evaluation {
        Evaluation {
            mean_t,
            mean_t_stderr: 0.1,
            p_fail,
        }
    }

    #[test]
    fn failures_decide_above_the_threshold_and_mean_t_below_it() {
        let (fast, safe) = (evaluation(13.0, 5e-4), evaluation(13.2, 1e-4));
        // Both acceptable at the default threshold: the faster wins.
        assert!(fast.better_than(&safe) && !safe.better_than(&fast));
        // At 3e-4 the faster one fails too often: the safer wins.
        assert!(safe.better_than_at(&fast, 3e-4) && !fast.better_than_at(&safe, 3e-4));
        // Equal failures above the threshold: the faster again.
        let (a, b) = (evaluation(13.0, 5e-3), evaluation(13.1, 5e-3));
        assert!(a.better_than(&b) && !b.better_than(&a));
        // Equal to within the rounding of `1 - Σ pdf`: the same, so the faster wins, whichever
        // rounded lower.
        let (a, b) = (
            evaluation(215.4, 4e-3 + 4e-16),
            evaluation(229.4, 4e-3 - 4e-16),
        );
        assert!(a.better_than(&b) && !b.better_than(&a));
        // One search of 500 apart is not rounding.
        let (a, b) = (evaluation(215.4, 4e-3), evaluation(229.4, 2e-3));
        assert!(b.better_than(&a) && !a.better_than(&b));
    }
}
