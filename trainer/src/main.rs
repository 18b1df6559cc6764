//! `plume`: evaluate odor-search policies, carry them in policy files, plot searches. A thin
//! command line over `plume_trainer`; every subcommand parses its flags and calls the library.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand, ValueEnum};
use plume_host::case::GivenCase;
use plume_host::cli::{CaseParser, HeuristicParser};
use plume_host::policy::LoadedFile;
use plume_host::policy::PolicySpec;
use plume_runtime::case::Case;
use plume_runtime::file::{PolicyFile, WeightType};
use plume_runtime::grid::Symmetry;
use plume_runtime::policy::Heuristic;
use plume_trainer::dqn::{
    self,
    lookahead::Lookahead,
    train::{Hyperparameters, Schedule, Trainer},
};
use plume_trainer::eval::selection::FileEvaluator;
use plume_trainer::eval::{self, EvalConfig, Mode, Precision};
use plume_trainer::io::{otto_keras, policy_file, pomdp_export, sarsop_policy};
use plume_trainer::pbvi::solve::{Evaluator, PerseusConfig, write_log};
use plume_trainer::pbvi::{self, AlphaSet, Collection};
use plume_trainer::plot;

#[derive(Parser)]
#[command(
    name = "plume",
    version,
    about = "Olfactory search: evaluate policies, plot searches"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Evaluate a policy: Mean T, P(failure), percentiles, over many episodes.
    Eval(EvalArgs),
    /// Draw things.
    #[command(subcommand)]
    Plot(PlotCommand),
    /// Bring a policy made by another tool in, as a plume policy file.
    #[command(subcommand)]
    Import(ImportCommand),
    /// Write a case in another tool's format.
    #[command(subcommand)]
    Export(ExportCommand),
    /// Print a policy file's header, size, and the flash and RAM it needs on a robot.
    Inspect(InspectArgs),
    /// Compute a policy with a solver.
    #[command(subcommand)]
    Train(Box<TrainCommand>),
    /// Measure how fast things run on this machine (prints figures).
    #[command(subcommand)]
    Bench(BenchCommand),
    /// Shrink an alpha-vector policy file to a vector budget (greedy coverage of beliefs its
    /// own searches visit).
    Prune(PruneArgs),
}

#[derive(Subcommand)]
enum BenchCommand {
    /// DQN training speed (GD steps/s, transitions/s, s/iteration) per network size, with
    /// epsilon at its floor, against a plain gemm product measured in the same process.
    Train(BenchTrainArgs),
}

#[derive(Args)]
struct BenchTrainArgs {
    /// Case (as for `eval`).
    #[arg(long, default_value = "isotropic-small", value_parser = CaseParser)]
    case: GivenCase,
    /// Hidden widths of a network to time (repeatable; default: 512,512,512, the paper's on
    /// isotropic-small, and the compact 64,64).
    #[arg(long = "hidden", value_parser = parse_widths)]
    hidden: Vec<Widths>,
    /// Iterations timed per network.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..))]
    iterations: u64,
    /// Worker threads (default: one per core).
    #[arg(long)]
    threads: Option<usize>,
}

#[derive(Subcommand)]
enum TrainCommand {
    /// Point-based value iteration (Perseus) over beliefs collected by a heuristic, with
    /// reward shaping; writes the alpha-vector policy of the best evaluated stage.
    Perseus(PerseusArgs),
    /// Model-based DQN (the paper's Algorithm 1): a value network trained on its own
    /// searches; writes the best evaluated network in f32 and i8.
    Dqn(DqnArgs),
    /// Approximate policy iteration seeded by a heuristic: a value network fitted to the
    /// heuristic's own measured steps to go, then to its own lookahead policy's, round after
    /// round; writes the best evaluated round's network in f32 and i8, and says whether it
    /// beats the heuristic.
    Api(ApiArgs),
}

#[derive(Args)]
struct ApiArgs {
    /// Case (as for `eval`).
    #[arg(long, value_parser = CaseParser)]
    case: GivenCase,
    /// The heuristic whose searches the first round fits.
    #[arg(long, default_value = "space-aware-infotaxis", value_parser = HeuristicParser)]
    base: Heuristic,
    /// Hidden layer widths, comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = [64, 64])]
    hidden: Vec<usize>,
    /// Rounds of collection and fitting.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u64).range(1..))]
    rounds: u64,
    /// Searches collected per round.
    #[arg(long, default_value_t = 400, value_parser = clap::value_parser!(u64).range(1..))]
    episodes: u64,
    /// Share of the visited beliefs kept for fitting.
    #[arg(long, default_value_t = 0.25)]
    keep: f64,
    /// Beliefs whose probability of not having found the source is below this are left out
    /// (their measured steps to go are truncated by the end of the search).
    #[arg(long, default_value_t = 1e-4)]
    min_p_not_found: f64,
    /// How the collected searches are simulated (marginal: lower-variance targets).
    #[arg(long, value_enum, default_value_t = Mode::Marginal)]
    collect_mode: Mode,
    /// Gradient steps per round on the measured steps to go.
    #[arg(long, default_value_t = 5000)]
    measured_steps: usize,
    /// Then gradient steps per round on Bellman targets over the same beliefs.
    #[arg(long, default_value_t = 5000)]
    bellman_steps: usize,
    /// Copy the network to the Bellman targets' delayed network every this many steps.
    #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u64).range(1..))]
    target_sync: u64,
    /// Minibatch size.
    #[arg(long, default_value_t = 64)]
    minibatch: usize,
    /// Adam's learning rate.
    #[arg(long, default_value_t = 1e-3)]
    learning_rate: f32,
    /// Seed of the collection, the initial weights and the minibatches.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Episodes per evaluation (the base heuristic is evaluated on the same ones).
    #[arg(long, default_value_t = 500, value_parser = clap::value_parser!(u64).range(1..))]
    eval_episodes: u64,
    /// Seed of every evaluation; keep it apart from the seed of the final `plume eval`.
    #[arg(long, default_value_t = 1)]
    eval_seed: u64,
    /// How evaluation episodes are simulated.
    #[arg(long, value_enum, default_value_t = Mode::Marginal)]
    eval_mode: Mode,
    /// Step budget of those evaluations, below the case's Tmax (searches still going count
    /// as failures).
    #[arg(long)]
    eval_t_max: Option<u32>,
    /// Start from this value-network policy file (e.g. an earlier run's output, to go on
    /// with it; its hidden widths replace --hidden) instead of a random network.
    #[arg(long, conflicts_with = "hidden")]
    init: Option<PathBuf>,
    /// Also measure the base policy from every successor of every kept belief (rollouts), so
    /// that `V` approaches `V^base` where the lookahead queries it (4 x hit values searches
    /// per kept belief).
    #[arg(long)]
    rollouts: bool,
    /// Worker threads (default: one per core). The result does not depend on it.
    #[arg(long)]
    threads: Option<usize>,
    /// Output policy file (f32 weights); also OUT.json (every round) and the i8 copy.
    #[arg(long)]
    out: PathBuf,
    /// The i8 (post-training quantised) copy; default: the output's name with `-i8`.
    #[arg(long)]
    out_i8: Option<PathBuf>,
}

#[derive(Args)]
struct DqnArgs {
    /// Case (as for `eval`).
    #[arg(long, value_parser = CaseParser)]
    case: GivenCase,
    /// Hidden layer widths, comma-separated (default: the paper's, 512,512,512 on
    /// isotropic-small, 1024,1024,1024 on the other presets).
    #[arg(long, value_delimiter = ',')]
    hidden: Option<Vec<usize>>,
    /// Train until this many iterations are done (a resumed run continues to it).
    #[arg(long, default_value_t = 20_000)]
    iterations: u64,
    /// Seed of the initial weights, the searches and the minibatches.
    #[arg(long)]
    seed: Option<u64>,
    /// Adam's learning rate (default: 1e-3, 5e-4 on windy cases).
    #[arg(long)]
    learning_rate: Option<f32>,
    /// Minibatch size [default: 64].
    #[arg(long)]
    minibatch: Option<usize>,
    /// Gradient steps per iteration [default: 12].
    #[arg(long)]
    gd_steps: Option<usize>,
    /// New transitions per iteration [default: 192].
    #[arg(long)]
    transitions: Option<usize>,
    /// Replay memory, in beliefs (default: 1000, 2000 on windy-rare).
    #[arg(long)]
    memory: Option<usize>,
    /// Copy the network to the target network every this many iterations [default: 1].
    #[arg(long)]
    target_sync: Option<u64>,
    /// Time scale of epsilon's decay, in iterations (default: 10000 on isotropic-small,
    /// 20000 on isotropic-large and windy-detections, 40000 on windy-rare).
    #[arg(long)]
    epsilon_decay: Option<f64>,
    /// Epsilon at iteration 0 [default: 1].
    #[arg(long)]
    epsilon_init: Option<f64>,
    /// The lowest epsilon [default: 0.1].
    #[arg(long)]
    epsilon_floor: Option<f64>,
    /// Evaluate the network (and checkpoint) every this many iterations, and after the last.
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(1..))]
    eval_every: u64,
    /// Episodes per evaluation (marginal estimator).
    #[arg(long, default_value_t = 500, value_parser = clap::value_parser!(u64).range(1..))]
    eval_episodes: u64,
    /// Seed of every evaluation; keep it apart from the seed of the final `plume eval`.
    #[arg(long, default_value_t = 1)]
    eval_seed: u64,
    /// Write a checkpoint here at every evaluation.
    #[arg(long)]
    checkpoint_dir: Option<PathBuf>,
    /// Continue the run checkpointed in this directory, with its hyperparameters (and keep
    /// checkpointing there unless --checkpoint-dir says otherwise).
    #[arg(long, conflicts_with = "hidden")]
    resume: Option<PathBuf>,
    /// Stop after about this many minutes of this session: the network is evaluated and the
    /// run checkpointed early enough for that and the final evaluation of the i8 copy to fit,
    /// judged by the session's last evaluation (resume it with --resume).
    #[arg(long)]
    max_minutes: Option<f64>,
    /// Write checkpoints without the replay memory (small enough to commit; resuming from one
    /// refills the memory and is no longer bit-exact). With --resume and --iterations at or
    /// below the run's, rewrites its checkpoint so.
    #[arg(long)]
    compact_checkpoint: bool,
    /// Start from this value-network policy file (e.g. `train api`'s output) instead of a
    /// random network; its hidden widths replace --hidden.
    #[arg(long, conflicts_with_all = ["hidden", "resume"])]
    init: Option<PathBuf>,
    /// Worker threads (default: one per core). The result does not depend on it.
    #[arg(long)]
    threads: Option<usize>,
    /// Output policy file (f32 weights).
    #[arg(long)]
    out: PathBuf,
    /// The i8 (post-training quantised) copy; default: the output's name with `-i8`.
    #[arg(long)]
    out_i8: Option<PathBuf>,
    #[command(flatten)]
    report: SolverReport,
}

#[derive(Args)]
struct PerseusArgs {
    /// Case (as for `eval`).
    #[arg(long, value_parser = CaseParser)]
    case: GivenCase,
    /// Beliefs in the fixed set the stages back up.
    #[arg(long, default_value_t = 10_000, value_parser = clap::value_parser!(u64).range(1..))]
    beliefs: u64,
    /// Discount in (0, 1) (the paper used 0.95 to 0.98 for Perseus).
    #[arg(long, default_value_t = 0.95)]
    gamma: f64,
    /// Shaping constant c of the potential phi = -c |source - agent|_1 (0: no shaping).
    #[arg(long, default_value_t = 0.5)]
    shaping: f64,
    /// At most this many stages.
    #[arg(long, default_value_t = 300)]
    stages: usize,
    /// Stop after this many evaluations without a better Mean T.
    #[arg(long, default_value_t = 15)]
    patience: usize,
    /// Evaluate the policy every this many stages.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    eval_every: u64,
    /// Episodes per evaluation.
    #[arg(long, default_value_t = 2000, value_parser = clap::value_parser!(u64).range(1..))]
    eval_episodes: u64,
    /// Seed of every evaluation; keep it apart from the seed of the final `plume eval`, so
    /// that the stage is not chosen on the searches it is reported on.
    #[arg(long, default_value_t = 1)]
    eval_seed: u64,
    /// How evaluation episodes are simulated: marginal (the paper's estimator) or physical
    /// (a true source; far cheaper where searches are long and still often fail).
    #[arg(long, value_enum, default_value_t = Mode::Marginal)]
    eval_mode: Mode,
    /// Step budget of those evaluations, below the case's Tmax (searches still going count
    /// as failures): caps what a poor early stage costs to evaluate on the windy cases.
    #[arg(long)]
    eval_t_max: Option<u32>,
    /// The heuristic whose searches collect the beliefs.
    #[arg(long, default_value = "infotaxis", value_parser = HeuristicParser)]
    collect_policy: Heuristic,
    /// Probability of a random move during collection.
    #[arg(long, default_value_t = 0.1)]
    epsilon: f64,
    /// Probability that a visited belief is kept (below 1 for long searches, so that the set
    /// spans more episodes).
    #[arg(long, default_value_t = 1.0)]
    keep: f64,
    /// How the collecting searches are simulated: physical (a true source, the beliefs a
    /// robot meets) or marginal (as the evaluator, through the late beliefs of searches that
    /// have not found the source yet).
    #[arg(long, value_enum, default_value_t = Mode::Physical)]
    collect_mode: Mode,
    /// Seed of the collection.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Stop before the first stage with more vectors than this (the paper's "Sarsop-Light":
    /// a solver stopped early to fit a size).
    #[arg(long)]
    max_vectors: Option<usize>,
    /// Write a policy that decides by one-step lookahead over the successor beliefs.
    #[arg(long)]
    lookahead: bool,
    /// Stop when the largest Bellman error on the beliefs falls below this.
    #[arg(long, default_value_t = 1e-4)]
    tolerance: f64,
    /// Worker threads (default: one per core). The result does not depend on it.
    #[arg(long)]
    threads: Option<usize>,
    /// Output policy file.
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    report: SolverReport,
}

/// Where a solver reports as it goes.
#[derive(Args)]
struct SolverReport {
    /// The log (CSV, a line per stage or iteration); default: the output with extension `.csv`.
    #[arg(long)]
    log: Option<PathBuf>,
    /// The learning curve (PNG); default: the output with extension `.png`.
    #[arg(long)]
    plot: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

impl SolverReport {
    /// The log's and the curve's paths for the output `out`.
    fn paths(&self, out: &Path) -> (PathBuf, PathBuf) {
        (
            self.log
                .clone()
                .unwrap_or_else(|| out.with_extension("csv")),
            self.plot
                .clone()
                .unwrap_or_else(|| out.with_extension("png")),
        )
    }
}

#[derive(Args)]
struct PruneArgs {
    /// The alpha-vector policy file.
    file: PathBuf,
    /// At most this many vectors.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    budget: u64,
    /// Beliefs sampled along the input policy's own searches (and as many per resampling
    /// round).
    #[arg(long, default_value_t = 10_000, value_parser = clap::value_parser!(u64).range(1..))]
    beliefs: u64,
    /// Probability of a random move while sampling.
    #[arg(long, default_value_t = 0.1)]
    epsilon: f64,
    /// Probability that a visited belief is kept (below 1 for long searches, so that a sample
    /// spans more of them).
    #[arg(long, default_value_t = 1.0)]
    keep: f64,
    /// Seed of the sampling.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Write a policy that decides by one-step lookahead (default: as the input file).
    #[arg(long)]
    lookahead: bool,
    /// Rounds of sampling as many beliefs again along the pruned policy's own searches and
    /// pruning anew on every sample so far; every round's set is evaluated and the best kept.
    #[arg(long, default_value_t = 8)]
    resample_rounds: usize,
    /// How the resampling searches are simulated: physical (a true source; a search stuck
    /// going back and forth keeps adding those beliefs until a random move breaks the loop)
    /// or marginal (the evaluator's stopping rule: searches go on where a physical one would
    /// have found the source, through the late beliefs).
    #[arg(long, value_enum, default_value_t = Mode::Physical)]
    resample_mode: Mode,
    /// Then run this many Perseus stages restricted to the budget from the best round (each
    /// backs the pruned set up and prunes old and new vectors back to the budget); every set
    /// is evaluated and the best written.
    #[arg(long, default_value_t = 0)]
    refine_stages: usize,
    /// Discount of the refining stages (that of the solve which made the file).
    #[arg(long, default_value_t = 0.95)]
    gamma: f64,
    /// Episodes per evaluation of a candidate set (a round's or a refinement's).
    #[arg(long, default_value_t = 2000, value_parser = clap::value_parser!(u64).range(1..))]
    eval_episodes: u64,
    /// Seed of those evaluations; keep it apart from that of the final `plume eval`.
    #[arg(long, default_value_t = 1)]
    eval_seed: u64,
    /// How those evaluations are simulated.
    #[arg(long, value_enum, default_value_t = Mode::Marginal)]
    eval_mode: Mode,
    /// Step budget of those evaluations, below the case's Tmax (as for `train perseus`).
    #[arg(long)]
    eval_t_max: Option<u32>,
    /// Worker threads (default: one per core).
    #[arg(long)]
    threads: Option<usize>,
    /// Output policy file.
    #[arg(long)]
    out: PathBuf,
}

#[derive(Subcommand)]
enum ImportCommand {
    /// An OTTO Keras HDF5 weight file (`save_weights`) as a value-network policy file.
    OttoKeras(ImportKerasArgs),
    /// An APPL SARSOP `.policy` (for the state ordering of `plume export pomdp`) as an
    /// alpha-vector policy file.
    Sarsop(ImportSarsopArgs),
}

#[derive(Subcommand)]
enum ExportCommand {
    /// The case as a Cassandra `.pomdp` file, as APPL SARSOP reads it.
    Pomdp(ExportPomdpArgs),
}

/// Kernel storage in a written file.
#[derive(Clone, Copy, ValueEnum)]
enum WeightsArg {
    F32,
    I8,
}

/// The group a network's value is averaged over.
#[derive(Clone, Copy, ValueEnum)]
enum SymmetryArg {
    /// Per case, as the reference evaluates: d4 on isotropic square cases, y-flip otherwise.
    Auto,
    None,
    YFlip,
    D4,
}

#[derive(Args)]
struct ImportKerasArgs {
    /// The `.h5` weight file.
    file: PathBuf,
    /// The case the network was trained for.
    #[arg(long, value_parser = CaseParser)]
    case: GivenCase,
    /// Output policy file.
    #[arg(long)]
    out: PathBuf,
    /// Kernel storage: f32, or i8 with one scale per output channel.
    #[arg(long, value_enum, default_value_t = WeightsArg::F32)]
    weights: WeightsArg,
    /// Symmetry averaging at decision time.
    #[arg(long, value_enum, default_value_t = SymmetryArg::Auto)]
    symmetry: SymmetryArg,
}

#[derive(Args)]
struct ImportSarsopArgs {
    /// The `.policy` XML file.
    file: PathBuf,
    /// The case the `.pomdp` was exported for.
    #[arg(long, value_parser = CaseParser)]
    case: GivenCase,
    /// Output policy file.
    #[arg(long)]
    out: PathBuf,
    /// Decide by one-step lookahead over the successor beliefs, not by the best vector.
    #[arg(long)]
    lookahead: bool,
}

#[derive(Args)]
struct ExportPomdpArgs {
    /// The case.
    #[arg(long, value_parser = CaseParser)]
    case: GivenCase,
    /// Output `.pomdp` file.
    #[arg(long)]
    out: PathBuf,
    /// Discount factor in (0, 1] (the paper solved with 0.98).
    #[arg(long, default_value_t = 0.98)]
    discount: f64,
}

#[derive(Args)]
struct InspectArgs {
    /// The policy file.
    file: PathBuf,
}

#[derive(Subcommand)]
enum PlotCommand {
    /// One search drawn on the grid: hit-likelihood shading, path, hits, start and source.
    Trajectory(TrajectoryArgs),
}

/// The policy to run: a heuristic by name, or a policy file.
#[derive(Args)]
struct PolicyChoice {
    /// Policy: a heuristic.
    #[arg(
        long,
        required_unless_present = "policy_file",
        conflicts_with = "policy_file",
        value_parser = HeuristicParser
    )]
    policy: Option<Heuristic>,
    /// A policy file (value network or alpha vectors) made for the case.
    #[arg(long)]
    policy_file: Option<PathBuf>,
}

impl PolicyChoice {
    /// The chosen policy, for `case` (a policy file must have been made for it).
    fn resolve(&self, case: &Case) -> Result<PolicySpec<'static>> {
        match (&self.policy, &self.policy_file) {
            (_, Some(path)) => Ok(PolicySpec::from_file(path, case)?),
            (Some(heuristic), None) => Ok(PolicySpec::Heuristic(*heuristic)),
            (None, None) => bail!("give --policy or --policy-file"),
        }
    }
}

#[derive(Args)]
struct EvalArgs {
    /// Case: one of the paper's four, or a small one for tests and trials.
    #[arg(long, value_parser = CaseParser)]
    case: GivenCase,
    #[command(flatten)]
    policy: PolicyChoice,
    /// Also ask this policy file on every belief, and report how often it chooses the same
    /// move (it does not steer; e.g. an i8 copy of an f32 network).
    #[arg(long)]
    compare_file: Option<PathBuf>,
    /// Number of episodes (at least 1).
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(1..))]
    episodes: u64,
    /// Seed of the run (episode i draws from streams seeded by (seed, i)).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Worker threads (default: one per core). The result does not depend on it.
    #[arg(long)]
    threads: Option<usize>,
    /// marginal: the paper's estimator (source marginalised, hits drawn from the belief);
    /// physical: a true source drawn from b0, hits drawn from it.
    #[arg(long, value_enum, default_value_t = Mode::Marginal)]
    mode: Mode,
    /// Precision of the runtime: f64 (reference agreement) or f32 (what a Cortex-M4F runs).
    #[arg(long, value_enum, default_value_t = Precision::F64)]
    precision: Precision,
    /// Print one JSON object on stdout instead of a table.
    #[arg(long)]
    json: bool,
    /// Write the search-time distribution to this PNG.
    #[arg(long)]
    plot: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

#[derive(Args)]
struct TrajectoryArgs {
    /// Case (as for `eval`).
    #[arg(long, value_parser = CaseParser)]
    case: GivenCase,
    #[command(flatten)]
    policy: PolicyChoice,
    /// Seed: draws the initial hit, the true source and the hits.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Precision of the runtime.
    #[arg(long, value_enum, default_value_t = Precision::F64)]
    precision: Precision,
    /// Output PNG.
    #[arg(long)]
    out: PathBuf,
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::Eval(args) => run_eval(args),
        Command::Plot(PlotCommand::Trajectory(args)) => run_trajectory(args),
        Command::Import(ImportCommand::OttoKeras(args)) => run_import_keras(args),
        Command::Import(ImportCommand::Sarsop(args)) => run_import_sarsop(args),
        Command::Export(ExportCommand::Pomdp(args)) => run_export_pomdp(args),
        Command::Inspect(args) => run_inspect(args),
        Command::Bench(BenchCommand::Train(args)) => run_bench_train(args),
        Command::Train(train) => match *train {
            TrainCommand::Perseus(args) => run_perseus(args),
            TrainCommand::Dqn(args) => run_dqn(args),
            TrainCommand::Api(args) => run_api(args),
        },
        Command::Prune(args) => run_prune(args),
    }
}

/// Every file a command writes goes through the one atomic, synced write: a reader (or a
/// crash, or a full disk) sees the old file or the new one, never half of one.
fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    Ok(plume_host::fs::write_atomic(path, bytes)?)
}

fn run_import_keras(args: ImportKerasArgs) -> Result<()> {
    let case = *args.case.case();
    let symmetry = match args.symmetry {
        SymmetryArg::Auto => policy_file::default_symmetry(&case),
        SymmetryArg::None => Symmetry::None,
        SymmetryArg::YFlip => Symmetry::YFlip,
        SymmetryArg::D4 => Symmetry::D4,
    };
    let net = otto_keras::read_network(&args.file, symmetry)
        .with_context(|| format!("reading {}", args.file.display()))?;
    if net.layers.first().map(|l| l.inputs) != Some(case.grid().offsets()) {
        bail!(
            "the network takes {} inputs; case {} needs (2nx-1)(2ny-1) = {}",
            net.layers.first().map_or(0, |l| l.inputs),
            args.case,
            case.grid().offsets()
        );
    }
    let weights = match args.weights {
        WeightsArg::F32 => WeightType::F32,
        WeightsArg::I8 => WeightType::I8,
    };
    let bytes = policy_file::write_network(&case, &net, weights)?;
    write_file(&args.out, &bytes)?;
    eprintln!(
        "wrote {} ({} bytes, {} parameters)",
        args.out.display(),
        bytes.len(),
        net.parameters()
    );
    Ok(())
}

fn run_import_sarsop(args: ImportSarsopArgs) -> Result<()> {
    let case = *args.case.case();
    let xml = std::fs::read_to_string(&args.file)
        .with_context(|| format!("reading {}", args.file.display()))?;
    let set = sarsop_policy::read_sarsop_policy(&xml, &case)
        .with_context(|| format!("parsing {}", args.file.display()))?;
    let bytes =
        policy_file::write_alpha_vectors(&case, &set.actions, &set.vectors, args.lookahead)?;
    write_file(&args.out, &bytes)?;
    eprintln!(
        "wrote {} ({} bytes, {} vectors)",
        args.out.display(),
        bytes.len(),
        set.actions.len()
    );
    Ok(())
}

fn run_export_pomdp(args: ExportPomdpArgs) -> Result<()> {
    let case = *args.case.case();
    let mut out = plume_host::fs::AtomicFile::create(&args.out)?;
    pomdp_export::write_pomdp(&case, args.discount, &mut out)
        .with_context(|| format!("writing {}", args.out.display()))?;
    Ok(out.commit()?)
}

/// The validated policy file in `bytes`, read from `path` (named in the error).
fn parse_policy_file<'b>(path: &Path, bytes: &'b [u8]) -> Result<PolicyFile<'b>> {
    PolicyFile::parse(bytes)
        .map_err(anyhow::Error::msg)
        .with_context(|| format!("loading {}", path.display()))
}

fn run_inspect(args: InspectArgs) -> Result<()> {
    let bytes =
        std::fs::read(&args.file).with_context(|| format!("reading {}", args.file.display()))?;
    let file = parse_policy_file(&args.file, &bytes)?;
    print!("{}", policy_file::describe(&file));
    Ok(())
}

fn run_eval(args: EvalArgs) -> Result<()> {
    let case = *args.case.case();
    let config = EvalConfig {
        case: args.case.clone(),
        policy: args.policy.resolve(&case)?,
        compare: args
            .compare_file
            .as_deref()
            .map(|path| PolicySpec::from_file(path, &case))
            .transpose()?,
        episodes: args.episodes,
        seed: args.seed,
        mode: args.mode,
        precision: args.precision,
        threads: args.threads,
        progress: !args.quiet,
    };
    let report = eval::evaluate(&config)?;
    if args.json {
        println!("{}", report.to_json());
    } else {
        print!("{}", report.to_table());
    }
    if let Some(path) = args.plot {
        let s = &report.summary;
        let title = format!(
            "{} on {}: {} episodes",
            config.policy.name(),
            config.case.name(),
            s.episodes
        );
        plot::search_time_distribution(&path, &title, &s.pdf_t, s.mean_t, s.p99_t)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

fn run_trajectory(args: TrajectoryArgs) -> Result<()> {
    let case = *args.case.case();
    let policy = args.policy.resolve(&case)?;
    let (trajectory, _) = match args.precision {
        Precision::F32 => eval::record_trajectory::<f32>(&case, policy, args.seed)?,
        Precision::F64 => eval::record_trajectory::<f64>(&case, policy, args.seed)?,
    };
    let hits: u32 = trajectory.steps.iter().map(|s| u32::from(s.hits)).sum();
    let title = format!("{} on {}, seed {}", policy.name(), args.case, args.seed);
    plot::trajectory(&args.out, &title, &case, &trajectory)
        .with_context(|| format!("writing {}", args.out.display()))?;
    eprintln!(
        "{} in {} steps, {} hits (h0 = {}), source at {}; wrote {}",
        if trajectory.found {
            "found"
        } else {
            "not found"
        },
        trajectory.steps.len(),
        hits,
        trajectory.h0,
        trajectory.source,
        args.out.display()
    );
    Ok(())
}

fn run_perseus(args: PerseusArgs) -> Result<()> {
    let case = *args.case.case();
    let config = PerseusConfig {
        case: args.case.clone(),
        gamma: args.gamma,
        shaping: args.shaping,
        collection: Collection {
            beliefs: usize::try_from(args.beliefs)?,
            policy: PolicySpec::Heuristic(args.collect_policy),
            epsilon: args.epsilon,
            keep: args.keep,
            seed: args.seed,
            mode: args.collect_mode,
        },
        stages: args.stages,
        patience: args.patience,
        eval_every: usize::try_from(args.eval_every)?,
        eval_episodes: args.eval_episodes,
        eval_seed: args.eval_seed,
        eval_mode: args.eval_mode,
        eval_t_max: args.eval_t_max,
        max_vectors: args.max_vectors,
        lookahead: args.lookahead,
        tolerance: args.tolerance,
        threads: args.threads,
        progress: !args.report.quiet,
    };
    config.validate()?;
    let (log_path, plot_path) = args.report.paths(&args.out);
    let mut log = std::io::BufWriter::new(
        std::fs::File::create(&log_path)
            .with_context(|| format!("creating {}", log_path.display()))?,
    );
    let mut failure = None;
    let run = pbvi::solve::solve(&config, |record, best| {
        if failure.is_some() {
            return;
        }
        let logged = write_log(&mut log, record)
            .and_then(|()| Ok(log.flush()?))
            .with_context(|| format!("writing {}", log_path.display()));
        // The best policy so far is on disk at every moment, so an interrupted solve keeps it.
        let saved = best.map_or(Ok(()), |set| {
            set.to_file(&case, args.lookahead)
                .and_then(|bytes| write_file(&args.out, &bytes))
        });
        failure = logged.and(saved).err();
    })?;
    if let Some(e) = failure {
        return Err(e);
    }
    pbvi::solve::plot_run(&plot_path, &config, &run)
        .with_context(|| format!("writing {}", plot_path.display()))?;
    let Some((stage, set, evaluation)) = &run.best else {
        bail!(
            "no stage was evaluated before the solve stopped ({:?}); nothing written",
            run.stop
        );
    };
    let bytes = set.to_file(&case, args.lookahead)?;
    write_file(&args.out, &bytes)?;
    eprintln!(
        "{} beliefs collected in {:.1} s; {} stages in {:.1} s (stopped: {:?})",
        run.beliefs,
        run.collection_s,
        run.records.len(),
        run.total_s,
        run.stop
    );
    eprintln!(
        "best: stage {stage}, {} vectors, Mean T {:.3} ± {:.3}, P(failure) {:.2e} ({} episodes, seed {})",
        set.len(),
        evaluation.mean_t,
        evaluation.mean_t_stderr,
        evaluation.p_fail,
        args.eval_episodes,
        args.eval_seed
    );
    eprintln!(
        "wrote {} ({} bytes), {}, {}",
        args.out.display(),
        bytes.len(),
        log_path.display(),
        plot_path.display()
    );
    Ok(())
}

/// Layer widths written `512,512,512`.
#[derive(Clone, Debug)]
struct Widths(Vec<usize>);

fn parse_widths(s: &str) -> Result<Widths, String> {
    s.split(',')
        .map(|w| w.trim().parse::<usize>().map_err(|e| format!("{w:?}: {e}")))
        .collect::<Result<Vec<_>, _>>()
        .map(Widths)
}

fn run_bench_train(args: BenchTrainArgs) -> Result<()> {
    let case = *args.case.case();
    let tables = plume_host::policy::Tables::<f64>::new(&case)?;
    let look = Lookahead::new(case, tables.likelihood());
    let sizes = if args.hidden.is_empty() {
        vec![vec![512, 512, 512], vec![64, 64]]
    } else {
        args.hidden.iter().map(|w| w.0.clone()).collect()
    };
    let pool = plume_trainer::thread_pool(args.threads)?;
    let hidden = Hyperparameters::paper(&args.case).hidden[0];
    let rows = 64 * look.slots();
    let baseline = dqn::bench::gemm_baseline(rows, look.input_len(), hidden, 5);
    println!(
        "case {}, {} thread(s); baseline: one-thread gemm ({rows}x{}) . ({}x{hidden}) at {baseline:.1} GFLOP/s",
        args.case,
        pool.current_num_threads(),
        look.input_len(),
        look.input_len()
    );
    println!(
        "{:<16} {:>10} {:>10} {:>10} {:>14} {:>9} {:>12}",
        "hidden", "params", "s/iter", "GD steps/s", "transitions/s", "GFLOP/s", "x baseline"
    );
    for hidden in &sizes {
        let s = pool.install(|| dqn::bench::measure(&args.case, &look, hidden, args.iterations))?;
        let name = hidden
            .iter()
            .map(|w| w.to_string())
            .collect::<Vec<_>>()
            .join(",");
        println!(
            "{name:<16} {:>10} {:>10.4} {:>10.1} {:>14.0} {:>9.1} {:>12.2}",
            s.parameters,
            s.s_per_iteration,
            s.gd_steps_per_s,
            s.transitions_per_s,
            s.gflops,
            s.gflops / baseline
        );
    }
    Ok(())
}

/// The hyperparameters of a new DQN run: the paper's for the case, overridden by the flags.
fn dqn_hyperparameters(args: &DqnArgs) -> Hyperparameters {
    let mut h = Hyperparameters::paper(&args.case);
    if let Some(hidden) = &args.hidden {
        h.hidden.clone_from(hidden);
    }
    h.seed = args.seed.unwrap_or(h.seed);
    h.learning_rate = args.learning_rate.unwrap_or(h.learning_rate);
    h.minibatch = args.minibatch.unwrap_or(h.minibatch);
    h.gd_steps = args.gd_steps.unwrap_or(h.gd_steps);
    h.transitions = args.transitions.unwrap_or(h.transitions);
    h.memory = args.memory.unwrap_or(h.memory);
    h.target_sync = args.target_sync.unwrap_or(h.target_sync);
    h.epsilon_decay = args.epsilon_decay.unwrap_or(h.epsilon_decay);
    h.epsilon_init = args.epsilon_init.unwrap_or(h.epsilon_init);
    h.epsilon_floor = args.epsilon_floor.unwrap_or(h.epsilon_floor);
    h
}

fn run_dqn(args: DqnArgs) -> Result<()> {
    let case = *args.case.case();
    let mut trainer = match &args.resume {
        Some(dir) => {
            let overridden = args.seed.is_some()
                || args.learning_rate.is_some()
                || args.minibatch.is_some()
                || args.gd_steps.is_some()
                || args.transitions.is_some()
                || args.memory.is_some()
                || args.target_sync.is_some()
                || args.epsilon_decay.is_some()
                || args.epsilon_init.is_some()
                || args.epsilon_floor.is_some();
            if overridden {
                bail!("--resume continues with the checkpoint's hyperparameters; drop the others");
            }
            let trainer = Trainer::load(dir, &case)?;
            if trainer.case_name() != args.case.name() {
                bail!(
                    "{} holds a run on {}, not {}",
                    dir.display(),
                    trainer.case_name(),
                    args.case
                );
            }
            trainer
        }
        None => match &args.init {
            Some(path) => {
                let net = read_value_network(path, &args.case)?;
                let mut hyper = dqn_hyperparameters(&args);
                hyper.hidden = net.widths()[1..net.widths().len() - 1].to_vec();
                Trainer::starting_from(&args.case, hyper, net)?
            }
            None => Trainer::new(&args.case, dqn_hyperparameters(&args))?,
        },
    };
    let checkpoint_dir = args.checkpoint_dir.clone().or_else(|| args.resume.clone());
    if args.compact_checkpoint && checkpoint_dir.is_none() {
        bail!("--compact-checkpoint needs --checkpoint-dir (or --resume)");
    }
    let out_i8 = i8_path(&args.out, args.out_i8.as_ref());
    let (log_path, plot_path) = args.report.paths(&args.out);
    let evaluator = FileEvaluator {
        case: args.case.clone(),
        episodes: args.eval_episodes,
        seed: args.eval_seed,
        mode: Mode::Marginal,
        t_max: None,
        threads: args.threads,
    };
    let tables = plume_host::policy::Tables::<f64>::new(&case)?;
    let look = Lookahead::new(case, tables.likelihood());
    let budget = match args.max_minutes {
        Some(m) if m.is_finite() && m > 0.0 => Some(std::time::Duration::from_secs_f64(m * 60.0)),
        Some(m) => bail!("--max-minutes must be positive, not {m}"),
        None => None,
    };
    let schedule = Schedule {
        iterations: args.iterations,
        eval_every: args.eval_every,
        progress: !args.report.quiet,
        budget,
    };
    let save = |t: &Trainer, dir: &Path| {
        if args.compact_checkpoint {
            t.compact().save(dir)
        } else {
            t.save(dir)
        }
    };
    let pool = plume_trainer::thread_pool(args.threads)?;
    let start = std::time::Instant::now();
    pool.install(|| {
        dqn::train::train(&mut trainer, &look, &evaluator, &schedule, |t, improved| {
            // The best network and the run so far are on disk at every evaluation, so an
            // interrupted run loses at most `eval_every` iterations.
            if improved && let Some(best) = t.best() {
                let bytes = Trainer::policy_file(&best.net, &case, WeightType::F32)?;
                write_file(&args.out, &bytes)?;
            }
            if let Some(dir) = &checkpoint_dir {
                save(t, dir)?;
            }
            dqn::train::write_log(&log_path, t.records())
        })
    })?;
    if trainer.iteration() >= args.iterations
        && let Some(dir) = &checkpoint_dir
    {
        // Also when nothing was left to train: --compact-checkpoint rewrites a full one.
        save(&trainer, dir)?;
    }
    if trainer.iteration() < args.iterations {
        eprintln!(
            "stopped at iteration {} of {} (--max-minutes); go on with --resume",
            trainer.iteration(),
            args.iterations
        );
    }
    dqn::train::plot_curve(
        &plot_path,
        args.case.name(),
        trainer.records(),
        args.eval_episodes,
    )
    .with_context(|| format!("writing {}", plot_path.display()))?;
    let Some(best) = trainer.best() else {
        bail!("no network was evaluated; nothing written");
    };
    let f32_bytes = Trainer::policy_file(&best.net, &case, WeightType::F32)?;
    write_file(&args.out, &f32_bytes)?;
    let i8_bytes = Trainer::policy_file(&best.net, &case, WeightType::I8)?;
    let i8_eval = pool.install(|| evaluator.evaluate(&i8_bytes, "dqn i8"))?;
    write_file(&out_i8, &i8_bytes)?;
    let training_s = trainer.records().last().map_or(0.0, |r| r.elapsed_s);
    let summary = serde_json::json!({
        "case": args.case.name(),
        "widths": best.net.widths(),
        "parameters": best.net.parameters(),
        "hyperparameters": trainer.hyperparameters(),
        "iterations": trainer.iteration(),
        "best_iteration": best.iteration,
        "training_s": training_s,
        "eval_episodes": args.eval_episodes,
        "eval_seed": args.eval_seed,
        "f32": {"file": args.out, "bytes": f32_bytes.len(), "evaluation": best.evaluation},
        "i8": {"file": out_i8, "bytes": i8_bytes.len(), "evaluation": i8_eval},
    });
    let summary_path = args.out.with_extension("json");
    write_file(&summary_path, format!("{summary:#}\n").as_bytes())?;
    eprintln!(
        "{} iterations ({:.0} s of training, {:.0} s this session); best at iteration {}",
        trainer.iteration(),
        training_s,
        start.elapsed().as_secs_f64(),
        best.iteration
    );
    for (name, bytes, e) in [
        ("f32", f32_bytes.len(), best.evaluation),
        ("i8", i8_bytes.len(), i8_eval),
    ] {
        eprintln!(
            "{name}: {} parameters, {bytes} bytes, Mean T {:.3} ± {:.3}, P(failure) {:.2e} ({} episodes, seed {})",
            best.net.parameters(),
            e.mean_t,
            e.mean_t_stderr,
            e.p_fail,
            args.eval_episodes,
            args.eval_seed
        );
    }
    eprintln!(
        "wrote {}, {}, {}, {}, {}",
        args.out.display(),
        out_i8.display(),
        summary_path.display(),
        log_path.display(),
        plot_path.display()
    );
    Ok(())
}

/// The i8 copy's path: `--out-i8`, or the output's name with `-i8`.
fn i8_path(out: &Path, out_i8: Option<&PathBuf>) -> PathBuf {
    out_i8.cloned().unwrap_or_else(|| {
        let stem = out.file_stem().map(|s| s.to_string_lossy().into_owned());
        out.with_file_name(format!(
            "{}-i8.plume",
            stem.unwrap_or_else(|| "policy".into())
        ))
    })
}

/// The network of the value-network policy file at `path`, which must be made for `case`.
fn read_value_network(path: &Path, case: &GivenCase) -> Result<plume_trainer::dqn::mlp::Mlp> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let file = parse_policy_file(path, &bytes)?;
    if !file.header().case.matches(case.case()) {
        bail!("{} was made for another case than {case}", path.display());
    }
    let (network, _) = policy_file::read_network(&file)
        .with_context(|| format!("{} is not a value network", path.display()))?;
    plume_trainer::dqn::mlp::Mlp::from_network(&network)
}

fn run_api(args: ApiArgs) -> Result<()> {
    use plume_trainer::dqn::api;
    let case = *args.case.case();
    let base = PolicySpec::Heuristic(args.base);
    if matches!(base, PolicySpec::File(_)) {
        bail!("--base takes a heuristic's name");
    }
    if !(args.keep > 0.0 && args.keep <= 1.0) {
        bail!("--keep must be in (0, 1]");
    }
    let out_i8 = i8_path(&args.out, args.out_i8.as_ref());
    let evaluator = FileEvaluator {
        case: args.case.clone(),
        episodes: args.eval_episodes,
        seed: args.eval_seed,
        mode: args.eval_mode,
        t_max: args.eval_t_max,
        threads: args.threads,
    };
    let plan = api::Plan {
        hidden: args.hidden.clone(),
        rounds: usize::try_from(args.rounds)?,
        collection: api::Collection {
            episodes: args.episodes,
            keep: args.keep,
            min_p_not_found: args.min_p_not_found,
            mode: args.collect_mode,
            seed: args.seed,
        },
        fit: api::Fit {
            measured_steps: args.measured_steps,
            bellman_steps: args.bellman_steps,
            target_sync: usize::try_from(args.target_sync)?,
            minibatch: args.minibatch,
            learning_rate: args.learning_rate,
        },
        rollouts: args.rollouts,
        init: match &args.init {
            Some(path) => Some(read_value_network(path, &args.case)?),
            None => None,
        },
    };
    let pool = plume_trainer::thread_pool(args.threads)?;
    let start = std::time::Instant::now();
    let outcome = pool.install(|| {
        api::iterate(&case, base, &plan, &evaluator, |round, best| {
            let e = round.evaluation;
            eprintln!(
                "round {} (along {}: {} searches, Mean T {:.3} on them, {} beliefs, {} measured; loss \
                 {:.2} -> {:.2}, Bellman {:.3} -> {:.3}): Mean T {:.3} ± {:.3}, P(failure) {:.2e}{} \
                 [{:.0} s]",
                round.round,
                round.collected_along,
                round.collected.episodes,
                round.collected.mean_t,
                round.samples,
                round.measured,
                round.losses.measured.first().copied().unwrap_or(f64::NAN),
                round.losses.measured.last().copied().unwrap_or(f64::NAN),
                round.losses.bellman.first().copied().unwrap_or(f64::NAN),
                round.losses.bellman.last().copied().unwrap_or(f64::NAN),
                e.mean_t,
                e.mean_t_stderr,
                e.p_fail,
                if round.kept { ", kept" } else { "" },
                round.seconds
            );
            // The best network is on disk as the run goes.
            if let Some(net) = best {
                let bytes = Trainer::policy_file(net, &case, WeightType::F32)?;
                write_file(&args.out, &bytes)?;
            }
            Ok(())
        })
    })?;
    let b = outcome.base;
    eprintln!(
        "{}: Mean T {:.3} ± {:.3}, P(failure) {:.2e} ({} episodes, seed {})",
        args.base, b.mean_t, b.mean_t_stderr, b.p_fail, args.eval_episodes, args.eval_seed
    );
    let training_s = start.elapsed().as_secs_f64();
    let mut summary = serde_json::json!({
        "case": args.case.name(),
        "base": args.base.name(),
        "base_evaluation": outcome.base,
        "rounds": outcome.rounds,
        "seed": args.seed,
        "eval_episodes": args.eval_episodes,
        "eval_seed": args.eval_seed,
        "eval_mode": args.eval_mode,
        "training_s": training_s,
    });
    let summary_path = args.out.with_extension("json");
    let widths = outcome
        .best
        .as_ref()
        .map(|(_, n)| n.widths().to_vec())
        .unwrap_or_default();
    summary["widths"] = serde_json::json!(widths);
    let beats_base = outcome.beats_base();
    summary["beats_base"] = serde_json::json!(beats_base);
    let Some((round, net)) = outcome.best else {
        bail!("no round was run");
    };
    let f32_bytes = Trainer::policy_file(&net, &case, WeightType::F32)?;
    write_file(&args.out, &f32_bytes)?;
    let i8_bytes = Trainer::policy_file(&net, &case, WeightType::I8)?;
    let i8_eval = pool.install(|| evaluator.evaluate(&i8_bytes, "api i8"))?;
    write_file(&out_i8, &i8_bytes)?;
    summary["best_round"] = serde_json::json!(round);
    summary["parameters"] = serde_json::json!(net.parameters());
    summary["f32"] = serde_json::json!({
        "file": args.out, "bytes": f32_bytes.len(),
        "evaluation": outcome.rounds[round].evaluation,
    });
    summary["i8"] =
        serde_json::json!({"file": out_i8, "bytes": i8_bytes.len(), "evaluation": i8_eval});
    write_file(&summary_path, format!("{summary:#}\n").as_bytes())?;
    eprintln!(
        "best: round {round} ({} {}), {} parameters; i8 copy Mean T {:.3} ± {:.3}, P(failure) {:.2e}; \
         {training_s:.0} s; wrote {}, {}, {}",
        if beats_base {
            "better than"
        } else {
            "not better than"
        },
        args.base,
        net.parameters(),
        i8_eval.mean_t,
        i8_eval.mean_t_stderr,
        i8_eval.p_fail,
        args.out.display(),
        out_i8.display(),
        summary_path.display()
    );
    Ok(())
}

fn run_prune(args: PruneArgs) -> Result<()> {
    let bytes =
        std::fs::read(&args.file).with_context(|| format!("reading {}", args.file.display()))?;
    let file = parse_policy_file(&args.file, &bytes)?;
    let case = *file.case();
    let (set, lookahead) = AlphaSet::from_file(&file)
        .with_context(|| format!("{} is not an alpha-vector policy", args.file.display()))?;
    let name = args.file.display().to_string();
    let loaded = LoadedFile::new(&bytes, name, &case)?;
    let collection = Collection {
        beliefs: usize::try_from(args.beliefs)?,
        policy: PolicySpec::File(&loaded),
        epsilon: args.epsilon,
        keep: args.keep,
        seed: args.seed,
        mode: Mode::Physical,
    };
    let pool = plume_trainer::thread_pool(args.threads)?;
    let lookahead = lookahead || args.lookahead;
    let evaluator = Evaluator {
        searches: FileEvaluator {
            case: GivenCase::unnamed(args.file.display().to_string(), case),
            episodes: args.eval_episodes,
            seed: args.eval_seed,
            mode: args.eval_mode,
            t_max: args.eval_t_max,
            threads: args.threads,
        },
        lookahead,
    };
    let (kept, beliefs) = pool.install(|| {
        pbvi::prune::prune_and_select(
            &case,
            &set,
            &collection,
            &pbvi::prune::PrunePlan {
                budget: usize::try_from(args.budget)?,
                resampling: pbvi::prune::Resampling {
                    rounds: args.resample_rounds,
                    mode: args.resample_mode,
                },
                refine_stages: args.refine_stages,
                gamma: args.gamma,
            },
            &evaluator,
            |choice, pruned| {
                if let Some(p) = pruned {
                    eprintln!(
                        "{}: greedy coverage kept {} of {} vectors; their value is {:.4} lower \
                         on average than with every vector",
                        choice.name,
                        p.chosen.len(),
                        set.len(),
                        p.mean_loss
                    );
                }
                if let Some(e) = choice.evaluation {
                    eprintln!(
                        "{}: {} vectors, Mean T {:.3} ± {:.3}, P(failure) {:.2e}",
                        choice.name,
                        choice.set.len(),
                        e.mean_t,
                        e.mean_t_stderr,
                        e.p_fail
                    );
                }
            },
        )
    })?;
    if let Some(e) = kept.evaluation {
        eprintln!(
            "kept {} (Mean T {:.3}, P(failure) {:.2e}; {} episodes, seed {}), over {beliefs} \
             sampled beliefs",
            kept.name, e.mean_t, e.p_fail, args.eval_episodes, args.eval_seed
        );
    }
    let kept = kept.set;
    let out = kept.to_file(&case, lookahead)?;
    write_file(&args.out, &out)?;
    eprintln!(
        "wrote {} ({} vectors, {} bytes)",
        args.out.display(),
        kept.len(),
        out.len()
    );
    Ok(())
}
