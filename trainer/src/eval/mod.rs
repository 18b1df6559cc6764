//! The evaluator: many episodes of a policy on a case, in parallel, and their statistics.
//!
//! Episode `i` of a run draws all its randomness from streams seeded by `(seed, i)`, and
//! outcomes are summed in episode order, so a report depends only on the case, policy, mode,
//! precision, seed and episode count — never on the number of threads.

pub mod episode;
pub mod selection;
pub mod shard;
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
pub use stats::{Accumulator, Summary};

use plume_host::policy::{PolicySpec, Tables};

/// Floating-point type the runtime computes in.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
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
    /// The exact sums they come from (what a shard's part file keeps).
    pub sums: Accumulator,
    /// Wall-clock seconds.
    pub wall_s: f64,
}

impl EvalReport<'_> {
    /// What the report is about, as its tables and JSON name it.
    pub fn labels(&self) -> RunLabels {
        RunLabels {
            case: self.config.case.name().to_owned(),
            policy: self.config.policy.name().to_owned(),
            compare: self.config.compare.as_ref().map(|c| c.name().to_owned()),
            mode: self.config.mode,
            precision: self.config.precision,
            seed: self.config.seed,
        }
    }

    /// The one-object JSON report (`--json`): see [`RunLabels::json`].
    pub fn to_json(&self) -> serde_json::Value {
        self.labels().json(&self.summary, self.wall_s)
    }

    /// A readable table.
    pub fn to_table(&self) -> String {
        self.labels().table(&self.summary, self.wall_s)
    }
}

/// The names and settings a report shows beside its figures.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RunLabels {
    /// The case's name.
    pub case: String,
    /// The policy's name (a heuristic's, or the policy file's name).
    pub policy: String,
    /// The comparison policy's name, if one was asked.
    pub compare: Option<String>,
    /// The mode.
    pub mode: Mode,
    /// The precision.
    pub precision: Precision,
    /// The run's seed.
    pub seed: u64,
}

impl RunLabels {
    /// The one-object JSON report (`--json`) of `s`, over `wall_s` seconds, with exactly the
    /// documented keys (and `agreement` after them when a comparison policy was given).
    pub fn json(&self, s: &Summary, wall_s: f64) -> serde_json::Value {
        let mut report = json!({
            "case": self.case,
            "policy": self.policy,
            "episodes": s.episodes,
            "seed": self.seed,
            "mean_t": finite(s.mean_t),
            "mean_t_stderr": finite(s.mean_t_stderr),
            "p_fail": s.p_fail,
            "p50_t": s.p50_t,
            "p99_t": s.p99_t,
            "mean_hits": finite(s.mean_hits),
            "episodes_per_s": s.episodes as f64 / wall_s,
            "wall_s": wall_s,
        });
        if let Some(compare) = &self.compare {
            report["agreement"] = json!({
                "policy": compare,
                "decisions": s.compared.0,
                "agreed": s.compared.1,
                "fraction": s.agreement(),
            });
        }
        report
    }

    /// A readable table of `s`, over `wall_s` seconds.
    pub fn table(&self, s: &Summary, wall_s: f64) -> String {
        let c = self;
        let opt = |v: Option<f64>| v.map_or("n/a".to_string(), |v| format!("{v:.2}"));
        let rows = [
            ("case", c.case.clone()),
            ("policy", c.policy.clone()),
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
            ("episodes / s", format!("{:.1}", s.episodes as f64 / wall_s)),
            ("wall time", format!("{wall_s:.2} s")),
        ];
        let mut table: String = rows.iter().map(|(k, v)| format!("{k:<22} {v}\n")).collect();
        if let Some(compare) = &c.compare {
            table += &format!(
                "{:<22} {:.4} of {} decisions ({compare})\n",
                "agreement",
                s.agreement().unwrap_or(f64::NAN),
                s.compared.0,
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
    evaluate_episodes(config, 0..config.episodes)
}

/// Runs episodes `range` of the evaluation `config` (a shard of it: episode `i` is the same
/// search as in the whole run); the report's summary is of these episodes only.
pub fn evaluate_episodes<'f>(
    config: &EvalConfig<'f>,
    range: std::ops::Range<u64>,
) -> Result<EvalReport<'f>> {
    crate::error::ensure!(
        config.episodes <= stats::MAX_EPISODES,
        "at most {} episodes in one evaluation, {} asked",
        stats::MAX_EPISODES,
        config.episodes
    );
    crate::error::ensure!(
        range.start <= range.end && range.end <= config.episodes,
        "episodes {range:?} are not a part of a {}-episode run",
        config.episodes
    );
    evaluate_recording(config, range, None)
}

/// [`evaluate_episodes`], also writing each episode's expected search time into `times` (in
/// episode order) when it is given.
fn evaluate_recording<'f>(
    config: &EvalConfig<'f>,
    range: std::ops::Range<u64>,
    times: Option<&mut Vec<f64>>,
) -> Result<EvalReport<'f>> {
    let pool = crate::thread_pool(config.threads)?;
    let start = Instant::now();
    let sums = pool.install(|| match config.precision {
        Precision::F32 => run_all::<f32>(config, range, times),
        Precision::F64 => run_all::<f64>(config, range, times),
    })?;
    Ok(EvalReport {
        config: config.clone(),
        summary: sums.summary(config.mode == Mode::Physical),
        sums,
        wall_s: start.elapsed().as_secs_f64(),
    })
}

/// Two policies on the same searches, and the difference of their Mean T.
#[derive(Clone, Debug)]
pub struct PairedReport<'f> {
    /// The policy's run.
    pub policy: EvalReport<'f>,
    /// The baseline's run: the same episodes (episode `i` draws from the same streams).
    pub baseline: EvalReport<'f>,
    /// The policy's Mean T minus the baseline's.
    pub difference: f64,
    /// Its standard error from the per-episode differences of the expected search times
    /// (paired: what the two runs share, the initial hit and the searches' first steps,
    /// cancels), over the episodes both runs count (physical mode: those both found).
    pub difference_stderr: f64,
}

impl PairedReport<'_> {
    /// The policy's report (`--json`) with a `baseline` object after its keys: the baseline's
    /// name, Mean T, its standard error and P(failure), and the difference with its paired
    /// standard error.
    pub fn to_json(&self) -> serde_json::Value {
        let mut report = self.policy.to_json();
        let b = &self.baseline.summary;
        report["baseline"] = json!({
            "policy": self.baseline.config.policy.name(),
            "mean_t": finite(b.mean_t),
            "mean_t_stderr": finite(b.mean_t_stderr),
            "p_fail": b.p_fail,
            "difference": finite(self.difference),
            "difference_stderr": finite(self.difference_stderr),
        });
        report
    }

    /// The policy's table, then the baseline's figures and the difference.
    pub fn to_table(&self) -> String {
        let b = &self.baseline.summary;
        let mut table = self.policy.to_table();
        let rows = [
            ("baseline", self.baseline.config.policy.name().to_owned()),
            (
                "baseline Mean T",
                format!("{:.4} ± {:.4} (s.e.)", b.mean_t, b.mean_t_stderr),
            ),
            ("baseline P(failure)", format!("{:.3e}", b.p_fail)),
            (
                "difference",
                format!(
                    "{:+.4} ± {:.4} (paired s.e.)",
                    self.difference, self.difference_stderr
                ),
            ),
        ];
        for (k, v) in rows {
            table += &format!("{k:<22} {v}\n");
        }
        table
    }
}

/// Runs `config` and the same evaluation of `baseline` on the same episodes, and estimates the
/// difference of their Mean T with its paired standard error (see [`PairedReport`]).
pub fn evaluate_paired<'f>(
    config: &EvalConfig<'f>,
    baseline: PolicySpec<'f>,
) -> Result<PairedReport<'f>> {
    let (mut times, mut baseline_times) = (Vec::new(), Vec::new());
    let policy = evaluate_recording(config, 0..config.episodes, Some(&mut times))?;
    let baseline_config = EvalConfig {
        policy: baseline,
        compare: None,
        ..config.clone()
    };
    let baseline = evaluate_recording(
        &baseline_config,
        0..config.episodes,
        Some(&mut baseline_times),
    )?;
    // A failed physical episode has no search time (0): only pairs both runs found count.
    let physical = config.mode == Mode::Physical;
    let differences: Vec<f64> = times
        .iter()
        .zip(&baseline_times)
        .filter(|&(&a, &b)| !physical || (a > 0.0 && b > 0.0))
        .map(|(a, b)| a - b)
        .collect();
    let n = differences.len() as f64;
    let mean = differences.iter().sum::<f64>() / n;
    let variance = differences.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / n;
    Ok(PairedReport {
        difference: policy.summary.mean_t - baseline.summary.mean_t,
        difference_stderr: (variance / n).sqrt(),
        policy,
        baseline,
    })
}

fn run_all<T: Real>(
    config: &EvalConfig<'_>,
    range: std::ops::Range<u64>,
    mut times: Option<&mut Vec<f64>>,
) -> Result<Accumulator> {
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
        let bar = ProgressBar::new(range.end - range.start);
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
    let mut next = range.start;
    while next < range.end {
        let end = (next + BATCH).min(range.end);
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
        if let Some(times) = times.as_deref_mut() {
            times.extend(outcomes.iter().map(|o| o.t_mean));
        }
        progress.inc(end - next);
        next = end;
    }
    progress.finish_and_clear();
    Ok(acc)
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
