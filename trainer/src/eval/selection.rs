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
        if self.p_fail > ACCEPTABLE_P_FAIL || other.p_fail > ACCEPTABLE_P_FAIL {
            self.p_fail < other.p_fail
                || (self.p_fail == other.p_fail && self.mean_t < other.mean_t)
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
