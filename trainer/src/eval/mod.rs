//! The evaluator: many episodes of a policy on a case, in parallel, and their statistics.
//!
//! Episode `i` of a run draws all its randomness from streams seeded by `(seed, i)`, and
//! outcomes are summed in episode order, so a report depends only on the case, policy, mode,
//! precision, seed and episode count — never on the number of threads.

pub mod episode;
pub mod selection;
pub mod stats;

use std::time::Instant;

use crate::error::Result;
use indicatif::{ProgressBar, ProgressStyle};
use plume_host::case::GivenCase;
use plume_runtime::Real;
use plume_runtime::case::Case;
use plume_runtime::prior::InitialHits;
use rayon::prelude::*;
use serde_json::json;

use episode::{Buffers, Setup};
pub use episode::{Mode, Trajectory};
use stats::{Accumulator, Summary};

use plume_host::policy::{PolicySpec, Tables};

/// Floating-point type the runtime computes in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Precision {
    /// What a Cortex-M4F runs.
    F32,
    /// What agreement with the reference needs (default).
    F64,
}

/// What to evaluate.
#[derive(Clone, Debug)]
pub struct EvalConfig<'f> {
    /// The case, and its name for the report.
    pub case: GivenCase,
    /// The policy.
    pub policy: PolicySpec<'f>,
    /// A second policy asked on the same beliefs, to report how often it agrees (every
    /// decision counts once, so long episodes weigh more).
    pub compare: Option<PolicySpec<'f>>,
    /// Number of episodes.
    pub episodes: u64,
    /// Seed of the run.
    pub seed: u64,
    /// Marginal (the paper's estimator) or physical.
    pub mode: Mode,
    /// Precision of the runtime.
    pub precision: Precision,
    /// Worker threads (`None`: rayon's default, one per core).
    pub threads: Option<usize>,
    /// Show a progress bar on stderr.
    pub progress: bool,
}

/// The result of a run.
#[derive(Clone, Debug)]
pub struct EvalReport<'f> {
    /// What was run.
    pub config: EvalConfig<'f>,
    /// The statistics.
    pub summary: Summary,
    /// Wall-clock seconds.
    pub wall_s: f64,
}

impl EvalReport<'_> {
    /// Episodes per second of wall time.
    pub fn episodes_per_s(&self) -> f64 {
        self.summary.episodes as f64 / self.wall_s
    }

    /// The one-object JSON report (`--json`), with exactly the documented keys (and
    /// `agreement` after them when a comparison policy was given).
    pub fn to_json(&self) -> serde_json::Value {
        let s = &self.summary;
        let mut report = json!({
            "case": self.config.case.name(),
            "policy": self.config.policy.name(),
            "episodes": s.episodes,
            "seed": self.config.seed,
            "mean_t": finite(s.mean_t),
            "mean_t_stderr": finite(s.mean_t_stderr),
            "p_fail": s.p_fail,
            "p50_t": s.p50_t,
            "p99_t": s.p99_t,
            "mean_hits": finite(s.mean_hits),
            "episodes_per_s": self.episodes_per_s(),
            "wall_s": self.wall_s,
        });
        if let Some(compare) = &self.config.compare {
            report["agreement"] = json!({
                "policy": compare.name(),
                "decisions": s.compared.0,
                "agreed": s.compared.1,
                "fraction": s.agreement(),
            });
        }
        report
    }

    /// A readable table.
    pub fn to_table(&self) -> String {
        let s = &self.summary;
        let c = &self.config;
        let opt = |v: Option<f64>| v.map_or("n/a".to_string(), |v| format!("{v:.2}"));
        let rows = [
            ("case", c.case.name().to_owned()),
            ("policy", c.policy.name().to_string()),
            (
                "mode / precision",
                format!("{:?} / {:?}", c.mode, c.precision).to_lowercase(),
            ),
            ("episodes (seed)", format!("{} ({})", s.episodes, c.seed)),
            (
                "Mean T",
                format!("{:.4} ± {:.4} (s.e.)", s.mean_t, s.mean_t_stderr),
            ),
            ("P(failure)", format!("{:.3e}", s.p_fail)),
            ("P50 / P99", format!("{} / {}", opt(s.p50_t), opt(s.p99_t))),
            ("mean cumulative hits", format!("{:.3}", s.mean_hits)),
            (
                "failed episodes",
                format!(
                    "{} ({} runtime errors)",
                    s.failed_episodes, s.runtime_errors
                ),
            ),
            ("steps per episode", format!("{:.1}", s.mean_steps)),
            ("episodes / s", format!("{:.1}", self.episodes_per_s())),
            ("wall time", format!("{:.2} s", self.wall_s)),
        ];
        let mut table: String = rows.iter().map(|(k, v)| format!("{k:<22} {v}\n")).collect();
        if let Some(compare) = &c.compare {
            table += &format!(
                "{:<22} {:.4} of {} decisions ({})\n",
                "agreement",
                s.agreement().unwrap_or(f64::NAN),
                s.compared.0,
                compare.name()
            );
        }
        table
    }
}

fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

/// Episodes per parallel batch: bounds memory (per-episode pdfs) and paces the progress bar.
const BATCH: u64 = 512;

/// Runs the evaluation.
pub fn evaluate<'f>(config: &EvalConfig<'f>) -> Result<EvalReport<'f>> {
    let pool = crate::thread_pool(config.threads)?;
    let start = Instant::now();
    let summary = pool.install(|| match config.precision {
        Precision::F32 => run_all::<f32>(config),
        Precision::F64 => run_all::<f64>(config),
    })?;
    Ok(EvalReport {
        config: config.clone(),
        summary,
        wall_s: start.elapsed().as_secs_f64(),
    })
}

fn run_all<T: Real>(config: &EvalConfig<'_>) -> Result<Summary> {
    let tables = Tables::<T>::new(config.case.case())?;
    // An episode that cannot build its policy counts as a failure; say why before the run
    // rather than report a policy that never moved.
    for policy in std::iter::once(&config.policy).chain(&config.compare) {
        let mut scratch = vec![T::ZERO; policy.scratch_len(config.case.case())];
        let mut scratch_f32 = vec![0.0f32; policy.scratch_f32_len()];
        policy
            .instantiate(
                tables.likelihood(),
                &mut scratch,
                &mut scratch_f32,
                plume_host::rng::stream(config.seed, 0, plume_host::rng::Stream::Policy),
            )
            .map(drop)?;
    }
    let initial_hits = InitialHits::of(config.case.case());
    let setup = Setup {
        case: config.case.case(),
        lik: tables.likelihood(),
        initial_hits: &initial_hits,
        policy: config.policy,
        compare: config.compare,
        seed: config.seed,
    };
    let progress = if config.progress {
        let bar = ProgressBar::new(config.episodes);
        bar.set_style(
            ProgressStyle::with_template(
                "{elapsed_precise} [{bar:40}] {pos}/{len} episodes ({per_sec}, eta {eta})",
            )
            .expect("valid template")
            .progress_chars("=> "),
        );
        bar
    } else {
        ProgressBar::hidden()
    };
    let mut acc = Accumulator::default();
    let mut next = 0;
    while next < config.episodes {
        let end = (next + BATCH).min(config.episodes);
        let outcomes: Vec<_> = (next..end)
            .into_par_iter()
            .map_init(
                || Buffers::<T>::new(config.case.case(), &config.policy, config.compare.as_ref()),
                |buffers, i| episode::run(&setup, i, config.mode, buffers),
            )
            .collect();
        for o in &outcomes {
            acc.push(o);
        }
        progress.inc(end - next);
        next = end;
    }
    progress.finish_and_clear();
    Ok(acc.summary(config.mode == Mode::Physical))
}

/// One recorded physical episode (episode 0 of `seed`), for plotting.
pub fn record_trajectory<T: Real>(
    case: &Case,
    policy: PolicySpec<'_>,
    seed: u64,
) -> Result<(Trajectory, episode::Outcome)> {
    let tables = Tables::<T>::new(case)?;
    let initial_hits = InitialHits::of(case);
    let setup = Setup {
        case,
        lik: tables.likelihood(),
        initial_hits: &initial_hits,
        policy,
        compare: None,
        seed,
    };
    let mut buffers = Buffers::<T>::new(case, &policy, None);
    let mut trajectory = Trajectory {
        source: case.start(),
        start: case.start(),
        h0: 0,
        steps: Vec::new(),
        found: false,
    };
    let outcome = episode::run_recorded(
        &setup,
        0,
        Mode::Physical,
        &mut buffers,
        Some(&mut trajectory),
    );
    Ok((trajectory, outcome))
}
