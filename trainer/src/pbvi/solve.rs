//! `plume train perseus`: collect beliefs, run Perseus stages, evaluate each stage's policy
//! with the evaluator, keep the best.
//!
//! Perseus's values do not translate monotonically into search times (the paper, appendix
//! C.2), so every `eval_every` stages the policy is written as a policy file, loaded by the
//! runtime and evaluated on a fixed seed; the solve stops when no evaluation has improved for
//! `patience` evaluations, after `stages` stages, or when the Bellman error vanishes. With a
//! vector budget it stops before the first stage whose set exceeds it: the paper's
//! "Sarsop-Light", a solver stopped early to fit a size; or, cutting to the budget, it keeps
//! each stage's vectors that are best on the most beliefs and goes on. With
//! [`StageResampling`] the belief set grows as it goes, by beliefs met along the solve's own
//! policy.

use std::io::Write;
use std::path::Path;
use std::time::Instant;

use crate::error::Result;
use indicatif::{ProgressBar, ProgressStyle};
use plume_host::case::GivenCase;
use plume_host::rng::derived_seed;

use super::alpha_set::AlphaSet;
use super::basis::Basis;
use super::beliefs::{BeliefSet, Collection, collect, collect_along};
use super::model::RelativeModel;
pub use super::perseus::{BackupOrder, Start};
use super::perseus::{
    StageStats, SubspaceBeliefs, ValueFunction, keep_most_used, mean_value, stage,
};
use crate::eval::Mode;
use crate::eval::selection::FileEvaluator;
pub use crate::eval::selection::{ACCEPTABLE_P_FAIL, Evaluation};
use crate::plot::{Series, learning_curve};

/// The family of the seeds of a random backup order, one per stage.
const ORDER_SEEDS: u64 = 0x5045_5253_4555_5321;
/// The family of the seeds of the searches that resample beliefs, one per resampling.
const RESAMPLE_SEEDS: u64 = 0x5045_5253_5245_5341;

/// What to solve and how.
#[derive(Clone, Debug)]
pub struct PerseusConfig<'f> {
    /// The case, and its name for reports.
    pub case: GivenCase,
    /// Discount, in (0, 1).
    pub gamma: f64,
    /// Shaping constant `c` of `φ = -c |u|₁`.
    pub shaping: f64,
    /// How the belief set is collected.
    pub collection: Collection<'f>,
    /// At most this many stages.
    pub stages: usize,
    /// Stop after this many evaluations without improvement.
    pub patience: usize,
    /// Evaluate every this many stages.
    pub eval_every: usize,
    /// Episodes per evaluation.
    pub eval_episodes: u64,
    /// Seed of every evaluation (the same one, so stages are compared on the same searches).
    pub eval_seed: u64,
    /// How evaluation episodes are simulated.
    pub eval_mode: Mode,
    /// Step budget of the evaluations (`None`: the case's `Tmax`).
    pub eval_t_max: Option<u32>,
    /// Stop before a stage whose set exceeds this many vectors (or, with `cut_to_budget`,
    /// cut it to that many).
    pub max_vectors: Option<usize>,
    /// Cut each stage's set that exceeds `max_vectors` to the vectors best on the most
    /// beliefs and go on, instead of stopping.
    pub cut_to_budget: bool,
    /// Whether the written policy decides by one-step lookahead.
    pub lookahead: bool,
    /// Stop when the largest Bellman error falls below this.
    pub tolerance: f64,
    /// The order in which each stage backs beliefs up; a random order's seed is the solve's,
    /// from which each stage derives its own.
    pub order: BackupOrder,
    /// The lower bound the first stage backs up.
    pub start: Start,
    /// Beliefs added along the solve's own policy during the solve (`None`: the set stays
    /// the one collected by the heuristic).
    pub resampling: Option<StageResampling>,
    /// Keep every vector in a subspace of this rank around a reference set, and write the
    /// policy in low rank (`None`: vectors are free, written dense).
    pub subspace: Option<Subspace<'f>>,
    /// Worker threads (`None`: one per core).
    pub threads: Option<usize>,
    /// Show a progress bar.
    pub progress: bool,
}

/// The subspace of a solve in low rank ([`Basis::around`]): the solve's start vectors and
/// shaping potential, then the leading directions of `reference`, `rank` in all.
#[derive(Clone, Copy, Debug)]
pub struct Subspace<'f> {
    /// A set of the same case (a dense solve) whose leading directions complete the basis.
    pub reference: &'f AlphaSet,
    /// Directions in all (fewer where fewer are independent).
    pub rank: usize,
}

/// Beliefs collected along the policy of the solve's current set, added to the set as it
/// goes: a policy that leaves the heuristic's paths meets beliefs the heuristic never
/// visited, where its vectors say nothing yet (on `windy-rare` such searches circle an
/// explored region).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StageResampling {
    /// After every this many stages.
    pub every: usize,
    /// Beliefs added each time (with the collection's exploration, keep probability and
    /// mode).
    pub beliefs: usize,
}

impl PerseusConfig<'_> {
    /// Refuses parameters a solve cannot run with, before anything is computed or written.
    pub fn validate(&self) -> Result<()> {
        RelativeModel::new(self.case.case(), self.gamma, self.shaping)?;
        crate::error::ensure!(self.stages >= 1, "at least one stage");
        crate::error::ensure!(
            !self.cut_to_budget || self.max_vectors.is_some_and(|k| k >= 1),
            "cutting to the budget needs a budget of at least one vector (--max-vectors or \
             --max-numbers)"
        );
        if let Some(r) = self.resampling {
            crate::error::ensure!(
                r.every >= 1 && r.beliefs >= 1,
                "resampling needs at least one stage between and one belief each time"
            );
        }
        crate::error::ensure!(
            (0.0..=1.0).contains(&self.collection.epsilon),
            "epsilon must be in [0, 1], not {}",
            self.collection.epsilon
        );
        crate::error::ensure!(
            self.collection.keep > 0.0 && self.collection.keep <= 1.0,
            "the keep probability must be in (0, 1], not {}",
            self.collection.keep
        );
        if let Some(s) = self.subspace {
            crate::error::ensure!(s.rank >= 1, "a subspace of rank at least 1");
            crate::error::ensure!(
                s.reference.states() == self.case.case().grid().offsets()
                    && !s.reference.is_empty(),
                "the reference set of the subspace is not a set of this case"
            );
        }
        Ok(())
    }
}

/// One line of the solve's log.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StageRecord {
    /// Stage number (1 is the first backup of the lower bound).
    pub stage: usize,
    /// What the stage did.
    pub stats: StageStats,
    /// Its policy's evaluation, if it was evaluated.
    pub evaluation: Option<Evaluation>,
    /// Seconds since the solve started.
    pub elapsed_s: f64,
    /// Beliefs in the set after the stage (with the ones resampled after it).
    pub beliefs: usize,
}

/// The policy file of an evaluated stage, as [`solve`] hands it to its caller.
#[derive(Clone, Copy, Debug)]
pub struct StageFile<'a> {
    /// The file's bytes (the set in the values of the unshaped problem).
    pub bytes: &'a [u8],
    /// Whether the stage is the best so far (the one the solve would write now).
    pub best: bool,
}

/// Why a solve stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StopReason {
    /// `stages` stages were run.
    Stages,
    /// `patience` evaluations without improvement.
    Patience,
    /// The Bellman error fell below the tolerance.
    Converged,
    /// The next stage would exceed the vector budget.
    Budget,
}

/// The result of a solve.
#[derive(Clone, Debug)]
pub struct PerseusRun {
    /// Every stage.
    pub records: Vec<StageRecord>,
    /// The best evaluated stage: its number, its set (values of the original, unshaped
    /// problem) and its evaluation.
    pub best: Option<(usize, AlphaSet, Evaluation)>,
    /// The best stage's policy file, as evaluated (in low rank in a subspace).
    pub best_file: Option<Vec<u8>>,
    /// The rank of the subspace the vectors were kept in (`None`: dense).
    pub rank: Option<usize>,
    /// Why the solve stopped.
    pub stop: StopReason,
    /// Beliefs in the set.
    pub beliefs: usize,
    /// Seconds spent collecting them.
    pub collection_s: f64,
    /// Seconds of the whole solve.
    pub total_s: f64,
}

/// How a solver evaluates its alpha-vector sets: written as policy files (deciding by
/// lookahead or not), always on the same searches.
#[derive(Clone, Debug)]
pub struct Evaluator {
    /// The searches and how they are run.
    pub searches: FileEvaluator,
    /// Whether the policy decides by one-step lookahead.
    pub lookahead: bool,
    /// The subspace the sets lie in, which their files are written in (`None`: dense).
    pub subspace: Option<Basis>,
}

impl Evaluator {
    /// Evaluates the policy of `set` (values of the unshaped problem), loaded by the runtime
    /// from its policy file.
    pub fn evaluate(&self, set: &AlphaSet, name: &str) -> Result<Evaluation> {
        self.evaluate_file(&self.policy_file(set)?, name)
    }

    /// The policy file of `set`: in the subspace's low rank ([`stored_in_low_rank`]), or
    /// dense.
    pub fn policy_file(&self, set: &AlphaSet) -> Result<Vec<u8>> {
        let case = self.searches.case.case();
        match &self.subspace {
            Some(basis) if stored_in_low_rank(set.len(), basis.rank()) => {
                basis.low_rank(set)?.to_file(case, self.lookahead)
            }
            _ => set.to_file(case, self.lookahead),
        }
    }

    /// Evaluates the policy of a policy file of this case.
    pub fn evaluate_file(&self, bytes: &[u8], name: &str) -> Result<Evaluation> {
        self.searches.evaluate(bytes, name)
    }
}

/// Whether a set of `vectors` in a subspace of `rank` directions is written in low rank: not
/// while it has fewer vectors than directions (a low-rank file's rank is at most its count,
/// and below that the dense file is smaller).
pub fn stored_in_low_rank(vectors: usize, rank: usize) -> bool {
    vectors >= rank
}

impl PerseusConfig<'_> {
    /// The evaluator of this solve's stages.
    pub fn evaluator(&self) -> Evaluator {
        Evaluator {
            searches: FileEvaluator {
                case: self.case.clone(),
                episodes: self.eval_episodes,
                seed: self.eval_seed,
                mode: self.eval_mode,
                t_max: self.eval_t_max,
                threads: self.threads,
            },
            lookahead: self.lookahead,
            subspace: None,
        }
    }
}

/// Runs the solve; `on_stage` sees every record as it is made (for logs), with the stage's
/// policy file when it was evaluated (so that a long solve can save the best as it goes, or
/// every evaluated stage for a selection on more searches than its own).
pub fn solve(
    config: &PerseusConfig<'_>,
    mut on_stage: impl FnMut(&StageRecord, Option<StageFile<'_>>) + Send,
) -> Result<PerseusRun> {
    let pool = crate::thread_pool(config.threads)?;
    pool.install(|| solve_in_pool(config, &mut on_stage))
}

fn solve_in_pool(
    config: &PerseusConfig<'_>,
    on_stage: &mut (dyn FnMut(&StageRecord, Option<StageFile<'_>>) + Send),
) -> Result<PerseusRun> {
    let start = Instant::now();
    config.validate()?;
    let model = RelativeModel::new(config.case.case(), config.gamma, config.shaping)?;
    let bar = if config.progress {
        ProgressBar::new_spinner()
    } else {
        ProgressBar::hidden()
    };
    bar.set_message(format!(
        "collecting {} beliefs with {}",
        config.collection.beliefs,
        config.collection.policy.name()
    ));
    let mut beliefs: BeliefSet = collect(config.case.case(), &config.collection)?;
    let collection_s = start.elapsed().as_secs_f64();
    bar.finish_and_clear();
    let bar = if config.progress {
        let bar = ProgressBar::new(config.stages as u64);
        bar.set_style(
            ProgressStyle::with_template("{elapsed_precise} [{bar:30}] stage {pos}/{len} {msg}")
                .expect("valid template")
                .progress_chars("=> "),
        );
        bar
    } else {
        ProgressBar::hidden()
    };
    let mut evaluator = config.evaluator();
    let mut current = ValueFunction::start(&model, &beliefs, config.start);
    if let Some(s) = config.subspace {
        // The start vectors, and the potential that unshaping adds, lie in the subspace, so
        // that every vector of the solve (shaped or not) is in it exactly.
        let mut fixed: Vec<Vec<f32>> = (0..current.set.len())
            .map(|k| current.set.vector(k).to_vec())
            .collect();
        if config.shaping != 0.0 {
            fixed.push(model.distance().to_vec());
        }
        evaluator.subspace = Some(Basis::around(&fixed, s.reference, s.rank)?);
    }
    let subspace = evaluator.subspace.as_ref();
    // The beliefs' coordinates in the subspace: once, and again when beliefs are added.
    let mut in_subspace = subspace.map(|basis| SubspaceBeliefs::new(basis, &beliefs));
    current = ValueFunction::valued(current.set, &beliefs, in_subspace.as_ref());
    let mut records = Vec::new();
    let mut best: Option<(usize, AlphaSet, Evaluation)> = None;
    let mut best_file: Option<Vec<u8>> = None;
    let mut since_best = 0;
    let mut evaluations = 0;
    let mut stop = StopReason::Stages;
    let mut last = String::from("-");
    for number in 1..=config.stages {
        let order = match config.order {
            BackupOrder::BellmanError => BackupOrder::BellmanError,
            BackupOrder::Random { seed } => BackupOrder::Random {
                seed: derived_seed(seed, ORDER_SEEDS, number as u64),
            },
        };
        let (mut next, mut stats) = stage(&model, &current, &beliefs, order, in_subspace.as_ref());
        let converged = stats.max_bellman_error < config.tolerance;
        if let Some(cap) = config.max_vectors.filter(|&k| next.set.len() > k) {
            if !config.cut_to_budget {
                stop = StopReason::Budget;
                break;
            }
            next = keep_most_used(next, &beliefs, in_subspace.as_ref(), cap);
            stats.vectors = next.set.len();
            stats.mean_value = mean_value(&next.values);
        }
        current = next;
        // The last stage is always evaluated, so that a solve always has a policy to write.
        let last_stage = number == config.stages || converged;
        let mut improved = false;
        // This stage's set in the values of the unshaped problem and its file, when it was
        // evaluated and not kept as the best (then they are the best's).
        let mut evaluated: Option<(AlphaSet, Vec<u8>)> = None;
        let evaluation = if number.is_multiple_of(config.eval_every.max(1)) || last_stage {
            let set = unshaped_set(&model, &current.set);
            let file = evaluator.policy_file(&set)?;
            let e = evaluator.evaluate_file(&file, &format!("perseus stage {number}"))?;
            evaluations += 1;
            last = format!("{:.3}", e.mean_t);
            if best.as_ref().is_none_or(|(_, _, b)| e.better_than(b)) {
                best = Some((number, set, e));
                best_file = Some(file);
                since_best = 0;
                improved = true;
            } else {
                evaluated = Some((set, file));
                since_best += 1;
            }
            Some(e)
        } else {
            None
        };
        if let Some(r) = config.resampling
            && number.is_multiple_of(r.every)
            && !last_stage
        {
            // The policy of this stage's set, as the runtime runs it, collects the beliefs it
            // meets; they join the set at the values the set gives them.
            let computed;
            let set = match (&best, &evaluated) {
                (Some((_, set, _)), _) if improved => set,
                (_, Some((set, _))) => set,
                _ => {
                    computed = unshaped_set(&model, &current.set);
                    &computed
                }
            };
            let more = collect_along(
                config.case.case(),
                set,
                config.lookahead,
                format!("perseus stage {number}"),
                &Collection {
                    beliefs: r.beliefs,
                    seed: derived_seed(config.collection.seed, RESAMPLE_SEEDS, number as u64),
                    ..config.collection
                },
            )?;
            beliefs.extend(&more)?;
            in_subspace = subspace.map(|basis| SubspaceBeliefs::new(basis, &beliefs));
            current = ValueFunction::valued(current.set, &beliefs, in_subspace.as_ref());
        }
        let record = StageRecord {
            stage: number,
            stats,
            evaluation,
            elapsed_s: start.elapsed().as_secs_f64(),
            beliefs: beliefs.len(),
        };
        let file = match (&best_file, &evaluated) {
            (Some(bytes), _) if improved => Some(StageFile { bytes, best: true }),
            (_, Some((_, bytes))) => Some(StageFile { bytes, best: false }),
            _ => None,
        };
        on_stage(&record, file);
        records.push(record);
        bar.set_position(number as u64);
        bar.set_message(format!(
            "{} vectors, Bellman error {:.2e}, Mean T {last} (best {})",
            stats.vectors,
            stats.max_bellman_error,
            best.as_ref().map_or("-".to_string(), |(s, _, e)| format!(
                "{:.3} at {s}",
                e.mean_t
            ))
        ));
        if evaluations > 0 && since_best >= config.patience {
            stop = StopReason::Patience;
            break;
        }
        if converged {
            stop = StopReason::Converged;
            break;
        }
    }
    bar.finish_and_clear();
    Ok(PerseusRun {
        records,
        best,
        best_file,
        rank: subspace.map(Basis::rank),
        stop,
        beliefs: beliefs.len(),
        collection_s,
        total_s: start.elapsed().as_secs_f64(),
    })
}

/// `set` with the values of the unshaped problem: what a written policy file holds.
fn unshaped_set(model: &RelativeModel, set: &AlphaSet) -> AlphaSet {
    let mut set = set.clone();
    set.map_vectors(|v| model.unshape(v));
    set
}

/// The header of the per-stage CSV log.
pub const LOG_HEADER: &str = "stage,vectors,backed_up,mean_bellman_error,max_bellman_error,\
mean_value,mean_t,mean_t_stderr,p_fail,elapsed_s,beliefs";

/// Appends `record` to a CSV log (the header first, with stage 1); columns of a stage that was
/// not evaluated are empty.
pub fn write_log(out: &mut impl Write, record: &StageRecord) -> Result<()> {
    if record.stage == 1 {
        writeln!(out, "{LOG_HEADER}")?;
    }
    let s = &record.stats;
    let (mean_t, stderr, p_fail) = record.evaluation.map_or_else(
        || (String::new(), String::new(), String::new()),
        |e| {
            (
                format!("{:.4}", e.mean_t),
                format!("{:.4}", e.mean_t_stderr),
                format!("{:.3e}", e.p_fail),
            )
        },
    );
    writeln!(
        out,
        "{},{},{},{:.6e},{:.6e},{:.6},{mean_t},{stderr},{p_fail},{:.2},{}",
        record.stage,
        s.vectors,
        s.backed_up,
        s.mean_bellman_error,
        s.max_bellman_error,
        s.mean_value,
        record.elapsed_s,
        record.beliefs
    )?;
    Ok(())
}

/// The learning curve of a solve: Mean T of each evaluated stage.
pub fn plot_run(path: &Path, config: &PerseusConfig<'_>, run: &PerseusRun) -> Result<()> {
    let points: Vec<(f64, f64)> = run
        .records
        .iter()
        .filter_map(|r| r.evaluation.map(|e| (r.stage as f64, e.mean_t)))
        .collect();
    let title = format!(
        "Perseus on {}: {} beliefs, gamma {}, shaping {}",
        config.case.name(),
        run.beliefs,
        config.gamma,
        config.shaping
    );
    let label = format!(
        "Mean T, {} {} episodes (seed {}){}",
        config.eval_episodes,
        format!("{:?}", config.eval_mode).to_lowercase(),
        config.eval_seed,
        config
            .eval_t_max
            .map_or(String::new(), |t| format!(", capped at {t} steps"))
    );
    learning_curve(
        path,
        &title,
        "stage",
        "Mean T (steps)",
        &[Series {
            label: &label,
            points: &points,
        }],
    )
}
