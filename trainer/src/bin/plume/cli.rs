//! The command line: every subcommand's flags, parsed and resolved by clap (`--case` and
//! `--policy` become values here, not in the handlers).

use std::path::{Path, PathBuf};

use anyhow::{Result, bail};
use clap::{Args, Parser, Subcommand, ValueEnum};
use plume_host::case::GivenCase;
use plume_host::cli::{CaseParser, HeuristicParser};
use plume_host::policy::PolicySpec;
use plume_runtime::case::Case;
use plume_runtime::policy::Heuristic;
use plume_trainer::eval::shard::Shard;
use plume_trainer::eval::{Mode, Precision};
use plume_trainer::sweep::Axis;

#[derive(Parser)]
#[command(
    name = "plume",
    version,
    about = "Olfactory search: evaluate policies, plot searches"
)]
pub(crate) struct Cli {
    #[command(subcommand)]
    pub(crate) command: Command,
}

#[derive(Subcommand)]
pub(crate) enum Command {
    /// Evaluate a policy: Mean T, P(failure), percentiles, over many episodes.
    Eval(EvalArgs),
    /// Merge the part files of a sharded evaluation into the whole run's report, exactly.
    Merge(MergeArgs),
    /// Training sweeps: plan a grid of runs, run one (an array task), rank the finished ones.
    #[command(subcommand)]
    Sweep(SweepCommand),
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
    /// Store an alpha-vector policy file's vectors in low rank (a truncated SVD): every vector
    /// kept, in fewer numbers.
    Compress(CompressArgs),
}

#[derive(Args)]
#[command(group(clap::ArgGroup::new("size").required(true).args(["rank", "max_numbers"])))]
pub(crate) struct CompressArgs {
    /// The alpha-vector policy file (dense, or in low rank already).
    pub(crate) file: PathBuf,
    /// Number of basis vectors.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub(crate) rank: Option<u64>,
    /// The largest rank whose file stores at most this many numbers (basis and coefficients).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub(crate) max_numbers: Option<u64>,
    /// Fit the values on this many beliefs sampled along the input policy's own searches
    /// (physical, source drawn from the prior) instead of every entry alike.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub(crate) beliefs: Option<u64>,
    #[command(flatten)]
    pub(crate) sampling: OwnSearchSampling,
    /// Rounds of sampling as many beliefs again along the last round's low-rank policy and
    /// fitting anew on every sample so far (with --beliefs); every round's file is evaluated
    /// and the best kept.
    #[arg(long, default_value_t = 0)]
    pub(crate) resample_rounds: u32,
    /// How the resampling searches are simulated (as for `prune`).
    #[arg(long, value_enum, default_value_t = Mode::Physical)]
    pub(crate) resample_mode: Mode,
    #[command(flatten)]
    pub(crate) candidates: CandidateEvalFlags,
    /// Worker threads (default: one per core).
    #[arg(long, value_parser = parse_threads)]
    pub(crate) threads: Option<usize>,
    /// Decide by one-step lookahead (default: as the input file).
    #[arg(long)]
    pub(crate) lookahead: bool,
    /// Output policy file.
    #[arg(long)]
    pub(crate) out: PathBuf,
}

#[derive(Subcommand)]
pub(crate) enum BenchCommand {
    /// DQN training speed (GD steps/s, transitions/s, s/iteration) per network size, with
    /// epsilon at its floor, against a plain gemm product measured in the same process.
    Train(BenchTrainArgs),
}

#[derive(Args)]
pub(crate) struct BenchTrainArgs {
    /// Case (as for `eval`).
    #[arg(long, default_value = "isotropic-small", value_parser = CaseParser)]
    pub(crate) case: GivenCase,
    /// Hidden widths of a network to time (repeatable; default: 512,512,512, the paper's on
    /// isotropic-small, and the compact 64,64).
    #[arg(long = "hidden", value_parser = parse_widths)]
    pub(crate) hidden: Vec<Widths>,
    /// Iterations timed per network.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..))]
    pub(crate) iterations: u64,
    /// Worker threads (default: one per core).
    #[arg(long, value_parser = parse_threads)]
    pub(crate) threads: Option<usize>,
}

#[derive(Subcommand)]
pub(crate) enum TrainCommand {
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
    /// Fitted value iteration of a small network over belief features (entropy, distance,
    /// moments), seeded by a heuristic's searches; writes the best evaluated round's feature
    /// network in f32 and i8, and says whether it beats the heuristic.
    Features(FeaturesArgs),
    /// Direct policy search over a linear value of belief features (the cross-entropy method
    /// on evaluated searches), from space-aware infotaxis' own value; writes the best
    /// candidate's feature network in f32 and i8, and says whether it beats the heuristic.
    Search(SearchArgs),
}

#[derive(Args)]
pub(crate) struct SearchArgs {
    /// Case (as for `eval`).
    #[arg(long, value_parser = CaseParser)]
    pub(crate) case: GivenCase,
    /// The heuristic whose value the search starts from (infotaxis: the entropy; space-aware
    /// infotaxis: its value), whose beliefs scale the weights and which the output must beat.
    #[arg(long, default_value = "space-aware-infotaxis", value_parser = HeuristicParser)]
    pub(crate) base: Heuristic,
    /// Generations of the cross-entropy method.
    #[arg(long, default_value_t = 8, value_parser = clap::value_parser!(u64).range(1..))]
    pub(crate) generations: u64,
    /// Candidates drawn per generation (its mean is evaluated too).
    #[arg(long, default_value_t = 12, value_parser = clap::value_parser!(u64).range(1..))]
    pub(crate) population: u64,
    /// Best candidates the next generation is drawn around.
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u64).range(1..))]
    pub(crate) elite: u64,
    /// First deviation of each feature's weight, in units of its action gap relative to the
    /// heuristic's value (whose weight is 1). Small: weights of a tenth of the heuristic's gap
    /// already lose most searches on the windy cases.
    #[arg(long, default_value_t = 0.05)]
    pub(crate) sigma: f64,
    /// First deviation of the bias, in the same units.
    #[arg(long, default_value_t = 0.2)]
    pub(crate) sigma_bias: f64,
    /// Screen every candidate on this many searches first (seed 2, the same budget as
    /// --eval-t-max): one that fails more than the heuristic there, by more than
    /// --screen-margin, is not evaluated in full. 0: no screen.
    #[arg(long, default_value_t = 0)]
    pub(crate) screen_episodes: u64,
    /// The failures a candidate may add on the screen.
    #[arg(long, default_value_t = 0.01)]
    pub(crate) screen_margin: f64,
    /// Start from space-aware infotaxis' value with its distance upwind, distance downwind and
    /// `2^(H-1)` weighed by U, D, A and its offset C instead of 1, 1, 1 and -1/2:
    /// `log2(U·D_up + D·D_down + D_across + A·2^(H-1) + C)` (the candidates read it as their
    /// `x_7`, and the file carries the weights).
    #[arg(
        long,
        value_name = "U,D,A,C",
        value_delimiter = ',',
        num_args = 1,
        allow_hyphen_values = true
    )]
    pub(crate) space_aware_weights: Option<Vec<f32>>,
    /// Search `x_7`'s weights too (space-aware infotaxis' value; from --space-aware-weights, or
    /// the paper's 1, 1, 1, -1/2): the first deviation of the logarithms of U, D and A (0: not
    /// searched unless --sigma-offset is given).
    #[arg(long, default_value_t = 0.0)]
    pub(crate) sigma_weights: f64,
    /// With --sigma-weights: the first deviation of the offset C.
    #[arg(long, default_value_t = 0.0)]
    pub(crate) sigma_offset: f64,
    /// Evaluate the best N candidates again on --final-episodes other searches (seed 3, the
    /// same mode and budget) and output the best there: the search's own figures favour its
    /// luckiest candidate. 0: no final selection.
    #[arg(long, default_value_t = 0)]
    pub(crate) final_candidates: u64,
    /// Searches of the final selection.
    #[arg(long, default_value_t = 2000, value_parser = clap::value_parser!(u64).range(1..))]
    pub(crate) final_episodes: u64,
    /// Collection of the beliefs that scale the weights.
    #[command(flatten)]
    pub(crate) collection: CollectionFlags,
    /// Every candidate's evaluation, and the output.
    #[command(flatten)]
    pub(crate) output: RoundOutputFlags,
}

/// `plume train features --start`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub(crate) enum FeatureStart {
    /// Space-aware infotaxis' value, scaled by its Bellman equation.
    Heuristic,
    /// Fitted to the measured steps to go.
    Measured,
}

#[derive(Args)]
pub(crate) struct FeaturesArgs {
    /// Case (as for `eval`).
    #[arg(long, value_parser = CaseParser)]
    pub(crate) case: GivenCase,
    /// The heuristic whose searches the first round collects and measures.
    #[arg(long, default_value = "space-aware-infotaxis", value_parser = HeuristicParser)]
    pub(crate) base: Heuristic,
    /// Hidden layer widths, comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = [32, 32])]
    pub(crate) hidden: Vec<usize>,
    /// Rounds of collection and fitting.
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u64).range(1..))]
    pub(crate) rounds: u64,
    /// Where the network starts: `heuristic`, exactly space-aware infotaxis' value `a·x_7 + c`
    /// (`a`, `c` the least-squares solution of its Bellman equation on the first beliefs; its
    /// lookahead decides as the heuristic does), or `measured`, fitted to the measured steps
    /// to go.
    #[arg(long, value_enum, default_value_t = FeatureStart::Heuristic)]
    pub(crate) start: FeatureStart,
    /// Minibatch steps on the base policy's measured steps to go (round 0, `--start measured`).
    #[arg(long, default_value_t = 4000)]
    pub(crate) measured_steps: usize,
    /// Sweeps of value iteration per round (targets recomputed with the network frozen).
    #[arg(long, default_value_t = 20)]
    pub(crate) sweeps: usize,
    /// Minibatch steps per sweep.
    #[arg(long, default_value_t = 500)]
    pub(crate) sweep_steps: usize,
    /// Every successor of every collected belief is a belief of the pool too (4 x hit values
    /// per belief), so that value iteration fits V where the lookahead queries it.
    #[arg(long)]
    pub(crate) successors: bool,
    /// Sweeps evaluate the round's starting policy (its moves fixed, targets `Q(move)`:
    /// approximate policy iteration) instead of value iteration's `min Q`.
    #[arg(long)]
    pub(crate) evaluate_policy: bool,
    /// Minibatch size.
    #[arg(long, default_value_t = 64, value_parser = clap::value_parser!(u64).range(1..))]
    pub(crate) minibatch: u64,
    /// Adam's learning rate.
    #[arg(long, default_value_t = 1e-3)]
    pub(crate) learning_rate: f32,
    /// Collection along each round's policy.
    #[command(flatten)]
    pub(crate) collection: CollectionFlags,
    /// Each round's evaluation, and the output.
    #[command(flatten)]
    pub(crate) output: RoundOutputFlags,
}

/// How `train api` and `train features` collect beliefs along a policy's searches.
#[derive(Args)]
pub(crate) struct CollectionFlags {
    /// Searches collected per round.
    #[arg(long, default_value_t = 400, value_parser = clap::value_parser!(u64).range(1..))]
    pub(crate) episodes: u64,
    /// Share of the visited beliefs kept.
    #[arg(long, default_value_t = 0.25)]
    pub(crate) keep: f64,
    /// Beliefs whose probability of not having found the source is below this are left out
    /// (their measured steps to go are truncated by the end of the search).
    #[arg(long, default_value_t = 1e-4)]
    pub(crate) min_p_not_found: f64,
    /// How the collected searches are simulated (marginal: lower-variance targets).
    #[arg(long, value_enum, default_value_t = Mode::Marginal)]
    pub(crate) collect_mode: Mode,
    /// Seed of the collection, the initial weights and the minibatches.
    #[arg(long, default_value_t = 0)]
    pub(crate) seed: u64,
}

/// How `train api` and `train features` evaluate every round, and where the best goes.
#[derive(Args)]
pub(crate) struct RoundOutputFlags {
    /// Episodes per evaluation (the base heuristic is evaluated on the same ones).
    #[arg(long, default_value_t = 500, value_parser = clap::value_parser!(u64).range(1..))]
    pub(crate) eval_episodes: u64,
    /// Seed of every evaluation; keep it apart from the seed of the final `plume eval`.
    #[arg(long, default_value_t = 1)]
    pub(crate) eval_seed: u64,
    /// How evaluation episodes are simulated.
    #[arg(long, value_enum, default_value_t = Mode::Marginal)]
    pub(crate) eval_mode: Mode,
    /// Step budget of those evaluations, below the case's Tmax (searches still going count
    /// as failures).
    #[arg(long)]
    pub(crate) eval_t_max: Option<u32>,
    /// Worker threads (default: one per core). The result does not depend on it.
    #[arg(long, value_parser = parse_threads)]
    pub(crate) threads: Option<usize>,
    /// Output policy file (f32 weights); also OUT.json (every round) and the i8 copy.
    #[arg(long)]
    pub(crate) out: PathBuf,
    /// The i8 (post-training quantised) copy; default: the output's name with `-i8`.
    #[arg(long)]
    pub(crate) out_i8: Option<PathBuf>,
}

#[derive(Args)]
pub(crate) struct ApiArgs {
    /// Case (as for `eval`).
    #[arg(long, value_parser = CaseParser)]
    pub(crate) case: GivenCase,
    /// The heuristic whose searches the first round fits.
    #[arg(long, default_value = "space-aware-infotaxis", value_parser = HeuristicParser)]
    pub(crate) base: Heuristic,
    /// Hidden layer widths, comma-separated.
    #[arg(long, value_delimiter = ',', default_values_t = [64, 64])]
    pub(crate) hidden: Vec<usize>,
    /// Rounds of collection and fitting.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u64).range(1..))]
    pub(crate) rounds: u64,
    /// Gradient steps per round on the measured steps to go.
    #[arg(long, default_value_t = 5000)]
    pub(crate) measured_steps: usize,
    /// Then gradient steps per round on Bellman targets over the same beliefs.
    #[arg(long, default_value_t = 5000)]
    pub(crate) bellman_steps: usize,
    /// Copy the network to the Bellman targets' delayed network every this many steps.
    #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u64).range(1..))]
    pub(crate) target_sync: u64,
    /// Minibatch size.
    #[arg(long, default_value_t = 64)]
    pub(crate) minibatch: usize,
    /// Adam's learning rate.
    #[arg(long, default_value_t = 1e-3)]
    pub(crate) learning_rate: f32,
    /// Start from this value-network policy file (e.g. an earlier run's output, to go on
    /// with it; its hidden widths replace --hidden) instead of a random network.
    #[arg(long, conflicts_with = "hidden")]
    pub(crate) init: Option<PathBuf>,
    /// Also measure the base policy from every successor of every kept belief (rollouts), so
    /// that `V` approaches `V^base` where the lookahead queries it (4 x hit values searches
    /// per kept belief).
    #[arg(long)]
    pub(crate) rollouts: bool,
    /// Distil this value-network policy file (made for the case) instead: round 0 collects
    /// along its searches rather than --base's, and every round fits V to its values
    /// (averaged over its symmetry group) on every belief collected so far, along the
    /// teacher's searches and then along the student's own.
    #[arg(long, conflicts_with = "rollouts")]
    pub(crate) teacher: Option<PathBuf>,
    /// With --teacher: label every successor of every collected belief with the teacher's
    /// value too (where the student's lookahead queries V: 4 x hit values per belief).
    #[arg(long, requires = "teacher")]
    pub(crate) successors: bool,
    /// Failure mining: each round also runs this many searches of the policy it collects
    /// along and adds the beliefs of those that fail (with the --keep share).
    #[arg(long, default_value_t = 0)]
    pub(crate) failure_searches: u64,
    /// Rounds failing at most this often are compared on Mean T alone; above it, the one
    /// failing less is kept. Resolve it with enough --eval-episodes (3e-4 wants 10,000).
    #[arg(long, default_value_t = plume_trainer::eval::selection::ACCEPTABLE_P_FAIL)]
    pub(crate) acceptable_failures: f64,
    /// Do not evaluate the base policy or teacher (it is only reported; a paper-size
    /// teacher's evaluation can cost more than the rounds).
    #[arg(long)]
    pub(crate) no_base_eval: bool,
    /// Quantisation-aware: fit through the i8 copy's rounded kernels (each step's forward
    /// pass and gradient there, applied to the f32 weights), and collect along, evaluate
    /// and select each round's i8 copy: the i8 output is then the policy to ship (e.g.
    /// from --init an f32 network whose i8 copy falls short).
    #[arg(long)]
    pub(crate) quantisation_aware: bool,
    /// Collection along each round's policy.
    #[command(flatten)]
    pub(crate) collection: CollectionFlags,
    /// Each round's evaluation, and the output.
    #[command(flatten)]
    pub(crate) output: RoundOutputFlags,
}

#[derive(Args)]
pub(crate) struct DqnArgs {
    /// Case (as for `eval`).
    #[arg(long, value_parser = CaseParser)]
    pub(crate) case: GivenCase,
    /// Hidden layer widths, comma-separated (default: the paper's, 512,512,512 on
    /// isotropic-small, 1024,1024,1024 on the other presets).
    #[arg(long, value_delimiter = ',')]
    pub(crate) hidden: Option<Vec<usize>>,
    /// Train until this many iterations are done (a resumed run continues to it).
    #[arg(long, default_value_t = 20_000)]
    pub(crate) iterations: u64,
    /// Seed of the initial weights, the searches and the minibatches.
    #[arg(long)]
    pub(crate) seed: Option<u64>,
    /// Adam's learning rate (default: 1e-3, 5e-4 on windy cases).
    #[arg(long)]
    pub(crate) learning_rate: Option<f32>,
    /// Minibatch size [default: 64].
    #[arg(long)]
    pub(crate) minibatch: Option<usize>,
    /// Gradient steps per iteration [default: 12].
    #[arg(long)]
    pub(crate) gd_steps: Option<usize>,
    /// New transitions per iteration [default: 192].
    #[arg(long)]
    pub(crate) transitions: Option<usize>,
    /// Replay memory, in beliefs (default: 1000, 2000 on windy-rare).
    #[arg(long)]
    pub(crate) memory: Option<usize>,
    /// Copy the network to the target network every this many iterations [default: 1].
    #[arg(long)]
    pub(crate) target_sync: Option<u64>,
    /// Time scale of epsilon's decay, in iterations (default: 10000 on isotropic-small,
    /// 20000 on isotropic-large and windy-detections, 40000 on windy-rare).
    #[arg(long)]
    pub(crate) epsilon_decay: Option<f64>,
    /// Epsilon at iteration 0 [default: 1].
    #[arg(long)]
    pub(crate) epsilon_init: Option<f64>,
    /// The lowest epsilon [default: 0.1].
    #[arg(long)]
    pub(crate) epsilon_floor: Option<f64>,
    /// Decay the learning rate exponentially on this time scale, in iterations, down to
    /// --learning-rate-floor (default: constant, as the paper's runs).
    #[arg(long)]
    pub(crate) learning_rate_decay: Option<f64>,
    /// The lowest learning rate of a decaying one (default: a tenth of the learning rate).
    #[arg(long, requires = "learning_rate_decay")]
    pub(crate) learning_rate_floor: Option<f32>,
    /// Average the weights over about this many iterations (the plain mean of the first N,
    /// then an exponential average) and evaluate, select and write the average; experience
    /// and Bellman targets still use the learning network.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub(crate) average_over: Option<u64>,
    /// Evaluate the network (and checkpoint) every this many iterations, and after the last.
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(1..))]
    pub(crate) eval_every: u64,
    /// Episodes per evaluation (marginal estimator).
    #[arg(long, default_value_t = 500, value_parser = clap::value_parser!(u64).range(1..))]
    pub(crate) eval_episodes: u64,
    /// Seed of every evaluation; keep it apart from the seed of the final `plume eval`.
    #[arg(long, default_value_t = 1)]
    pub(crate) eval_seed: u64,
    /// Step budget of those evaluations, below the case's Tmax (searches still going count
    /// as failures): an early network that loops costs Tmax steps per failed search.
    #[arg(long)]
    pub(crate) eval_t_max: Option<u32>,
    /// Write a checkpoint here at every evaluation.
    #[arg(long)]
    pub(crate) checkpoint_dir: Option<PathBuf>,
    /// Continue the run checkpointed in this directory, with its hyperparameters (and keep
    /// checkpointing there unless --checkpoint-dir says otherwise).
    #[arg(long, conflicts_with = "hidden")]
    pub(crate) resume: Option<PathBuf>,
    /// Stop after about this many minutes of this session: the network is evaluated and the
    /// run checkpointed early enough for that and the final evaluation of the i8 copy to fit,
    /// judged by the session's last evaluation (resume it with --resume).
    #[arg(long)]
    pub(crate) max_minutes: Option<f64>,
    /// Write checkpoints without the replay memory (small enough to commit; resuming from one
    /// refills the memory and is no longer bit-exact). With --resume and --iterations at or
    /// below the run's, rewrites its checkpoint so.
    #[arg(long)]
    pub(crate) compact_checkpoint: bool,
    /// Start from this value-network policy file (e.g. `train api`'s output) instead of a
    /// random network; its hidden widths replace --hidden.
    #[arg(long, conflicts_with_all = ["hidden", "resume"])]
    pub(crate) init: Option<PathBuf>,
    /// Worker threads (default: one per core). The result does not depend on it.
    #[arg(long, value_parser = parse_threads)]
    pub(crate) threads: Option<usize>,
    /// Output policy file (f32 weights).
    #[arg(long)]
    pub(crate) out: PathBuf,
    /// The i8 (post-training quantised) copy; default: the output's name with `-i8`.
    #[arg(long)]
    pub(crate) out_i8: Option<PathBuf>,
    #[command(flatten)]
    pub(crate) report: SolverReport,
}

#[derive(Args)]
pub(crate) struct PerseusArgs {
    /// Case (as for `eval`).
    #[arg(long, value_parser = CaseParser)]
    pub(crate) case: GivenCase,
    /// Beliefs in the fixed set the stages back up.
    #[arg(long, default_value_t = 10_000, value_parser = clap::value_parser!(u64).range(1..))]
    pub(crate) beliefs: u64,
    /// Discount in (0, 1) (the paper used 0.95 to 0.98 for Perseus).
    #[arg(long, default_value_t = 0.95)]
    pub(crate) gamma: f64,
    /// Shaping constant c of the potential phi = -c |source - agent|_1 (0: no shaping).
    #[arg(long, default_value_t = 0.5)]
    pub(crate) shaping: f64,
    /// At most this many stages.
    #[arg(long, default_value_t = 300)]
    pub(crate) stages: usize,
    /// Stop after this many evaluations without a better Mean T.
    #[arg(long, default_value_t = 15)]
    pub(crate) patience: usize,
    /// Evaluate the policy every this many stages.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    pub(crate) eval_every: u64,
    /// Episodes per evaluation.
    #[arg(long, default_value_t = 2000, value_parser = clap::value_parser!(u64).range(1..))]
    pub(crate) eval_episodes: u64,
    /// Seed of every evaluation; keep it apart from the seed of the final `plume eval`, so
    /// that the stage is not chosen on the searches it is reported on.
    #[arg(long, default_value_t = 1)]
    pub(crate) eval_seed: u64,
    /// How evaluation episodes are simulated: marginal (the paper's estimator) or physical
    /// (a true source; far cheaper where searches are long and still often fail).
    #[arg(long, value_enum, default_value_t = Mode::Marginal)]
    pub(crate) eval_mode: Mode,
    /// Step budget of those evaluations, below the case's Tmax (searches still going count
    /// as failures): caps what a poor early stage costs to evaluate on the windy cases.
    #[arg(long)]
    pub(crate) eval_t_max: Option<u32>,
    /// The heuristic whose searches collect the beliefs.
    #[arg(long, default_value = "infotaxis", value_parser = HeuristicParser)]
    pub(crate) collect_policy: Heuristic,
    /// Collect along the two-step lookahead over `--collect-policy` (infotaxis or
    /// space-aware infotaxis) instead: a better heuristic visits beliefs nearer to those a
    /// good policy visits, at about `4·H + 1` times the cost per step.
    #[arg(long, conflicts_with = "collect_policy_file")]
    pub(crate) collect_two_step: bool,
    /// Collect along the policy in this file (made for the case) instead of a heuristic:
    /// e.g. an earlier solve, so that the beliefs are those its own searches visit.
    #[arg(long)]
    pub(crate) collect_policy_file: Option<PathBuf>,
    /// Probability of a random move during collection.
    #[arg(long, default_value_t = 0.1)]
    pub(crate) epsilon: f64,
    /// Probability that a visited belief is kept (below 1 for long searches, so that the set
    /// spans more episodes).
    #[arg(long, default_value_t = 1.0)]
    pub(crate) keep: f64,
    /// How the collecting searches are simulated: physical (a true source, the beliefs a
    /// robot meets) or marginal (as the evaluator, through the late beliefs of searches that
    /// have not found the source yet).
    #[arg(long, value_enum, default_value_t = Mode::Physical)]
    pub(crate) collect_mode: Mode,
    /// Seed of the collection.
    #[arg(long, default_value_t = 0)]
    pub(crate) seed: u64,
    /// Stop before the first stage with more vectors than this (the paper's "Sarsop-Light":
    /// a solver stopped early to fit a size).
    #[arg(long)]
    pub(crate) max_vectors: Option<usize>,
    /// With `--max-vectors` or `--max-numbers`: cut each stage's set that exceeds the budget
    /// to the vectors that are best on the most beliefs and go on, instead of stopping.
    #[arg(long)]
    pub(crate) cut_to_budget: bool,
    /// Write a policy that decides by one-step lookahead over the successor beliefs.
    #[arg(long)]
    pub(crate) lookahead: bool,
    /// Stop when the largest Bellman error on the beliefs falls below this (with a random
    /// order: on the beliefs the stage backed up).
    #[arg(long, default_value_t = 1e-4)]
    pub(crate) tolerance: f64,
    /// The order in which a stage backs beliefs up.
    #[arg(long, value_enum, default_value_t = BackupOrderArg::BellmanError)]
    pub(crate) backup_order: BackupOrderArg,
    /// The lower bound the solve starts from.
    #[arg(long, value_enum, default_value_t = StartArg::Worst)]
    pub(crate) start: StartArg,
    /// Every this many stages, collect more beliefs along the current set's own policy and
    /// add them to the set (0: never): beliefs where the solved policy goes and the
    /// heuristic did not.
    #[arg(long, default_value_t = 0)]
    pub(crate) resample_every: usize,
    /// Beliefs added each time (default: a quarter of `--beliefs`), with the collection's
    /// `--epsilon`, `--keep` and `--collect-mode`.
    #[arg(long)]
    pub(crate) resample_beliefs: Option<u64>,
    /// Keep every vector in a subspace of this many directions (the start vectors, the
    /// shaping potential, then the leading directions of `--subspace-of`) and write the
    /// policy in low rank: `rank × (entries + vectors)` numbers instead of `entries ×
    /// vectors`.
    #[arg(long, requires = "subspace_of", value_parser = clap::value_parser!(u32).range(1..))]
    pub(crate) rank: Option<u32>,
    /// The alpha-vector policy file of the same case (a dense solve) whose leading directions
    /// complete the subspace of `--rank`.
    #[arg(long, requires = "rank")]
    pub(crate) subspace_of: Option<PathBuf>,
    /// With `--rank`: stop before the first stage whose set stores more numbers than this,
    /// `rank × (entries + vectors)` (a vector budget, as `--max-vectors`, in numbers).
    #[arg(long, requires = "rank", conflicts_with = "max_vectors")]
    pub(crate) max_numbers: Option<u64>,
    /// Worker threads (default: one per core). The result does not depend on it.
    #[arg(long, value_parser = parse_threads)]
    pub(crate) threads: Option<usize>,
    /// Output policy file.
    #[arg(long)]
    pub(crate) out: PathBuf,
    /// Also write every evaluated stage's policy into this directory (created if missing) as
    /// `stage-NNN.plume`: a selection on more searches than the solve's own evaluations, whose
    /// few hundred searches choose a stage partly by luck.
    #[arg(long)]
    pub(crate) save_stages: Option<PathBuf>,
    #[command(flatten)]
    pub(crate) report: SolverReport,
}

/// Where a solver reports as it goes.
#[derive(Args)]
pub(crate) struct SolverReport {
    /// The log (CSV, a line per stage or iteration); default: the output with extension `.csv`.
    #[arg(long)]
    pub(crate) log: Option<PathBuf>,
    /// The learning curve (PNG); default: the output with extension `.png`.
    #[arg(long)]
    pub(crate) plot: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    pub(crate) quiet: bool,
}

impl SolverReport {
    /// The log's and the curve's paths for the output `out`.
    pub(crate) fn paths(&self, out: &Path) -> (PathBuf, PathBuf) {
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
pub(crate) struct PruneArgs {
    /// The alpha-vector policy file.
    pub(crate) file: PathBuf,
    /// At most this many vectors.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub(crate) budget: u64,
    /// Beliefs sampled along the input policy's own searches (and as many per resampling
    /// round).
    #[arg(long, default_value_t = 10_000, value_parser = clap::value_parser!(u64).range(1..))]
    pub(crate) beliefs: u64,
    #[command(flatten)]
    pub(crate) sampling: OwnSearchSampling,
    /// Write a policy that decides by one-step lookahead (default: as the input file).
    #[arg(long)]
    pub(crate) lookahead: bool,
    /// Rounds of sampling as many beliefs again along the pruned policy's own searches and
    /// pruning anew on every sample so far; every round's set is evaluated and the best kept.
    #[arg(long, default_value_t = 8)]
    pub(crate) resample_rounds: usize,
    /// How the resampling searches are simulated: physical (a true source; a search stuck
    /// going back and forth keeps adding those beliefs until a random move breaks the loop)
    /// or marginal (the evaluator's stopping rule: searches go on where a physical one would
    /// have found the source, through the late beliefs).
    #[arg(long, value_enum, default_value_t = Mode::Physical)]
    pub(crate) resample_mode: Mode,
    /// Then run this many Perseus stages restricted to the budget from the best round (each
    /// backs the pruned set up and prunes old and new vectors back to the budget); every set
    /// is evaluated and the best written.
    #[arg(long, default_value_t = 0)]
    pub(crate) refine_stages: usize,
    /// Discount of the refining stages (that of the solve which made the file).
    #[arg(long, default_value_t = 0.95)]
    pub(crate) gamma: f64,
    #[command(flatten)]
    pub(crate) candidates: CandidateEvalFlags,
    /// Worker threads (default: one per core).
    #[arg(long, value_parser = parse_threads)]
    pub(crate) threads: Option<usize>,
    /// Output policy file.
    #[arg(long)]
    pub(crate) out: PathBuf,
}

/// How `prune` and `compress` sample beliefs along the input policy's own searches.
#[derive(Args)]
pub(crate) struct OwnSearchSampling {
    /// Probability of a random move while sampling.
    #[arg(long, default_value_t = 0.1)]
    pub(crate) epsilon: f64,
    /// Probability that a visited belief is kept (below 1 for long searches, so that a sample
    /// spans more of them).
    #[arg(long, default_value_t = 1.0)]
    pub(crate) keep: f64,
    /// Seed of the sampling.
    #[arg(long, default_value_t = 0)]
    pub(crate) seed: u64,
}

impl OwnSearchSampling {
    /// `beliefs` beliefs along the physical searches of the policy in `loaded`.
    pub(crate) fn collection<'f>(
        &self,
        beliefs: u64,
        loaded: &'f plume_host::policy::LoadedFile<'f>,
    ) -> Result<plume_trainer::pbvi::Collection<'f>> {
        Ok(plume_trainer::pbvi::Collection {
            beliefs: usize::try_from(beliefs)?,
            policy: plume_host::policy::PolicySpec::File(loaded),
            epsilon: self.epsilon,
            keep: self.keep,
            seed: self.seed,
            mode: Mode::Physical,
        })
    }
}

/// How `prune` and `compress` evaluate each candidate set (a round's or a refinement's) to
/// keep the best.
#[derive(Args)]
pub(crate) struct CandidateEvalFlags {
    /// Episodes per evaluation of a candidate set (a round's or a refinement's).
    #[arg(long, default_value_t = 2000, value_parser = clap::value_parser!(u64).range(1..))]
    pub(crate) eval_episodes: u64,
    /// Seed of those evaluations; keep it apart from that of the final `plume eval`.
    #[arg(long, default_value_t = 1)]
    pub(crate) eval_seed: u64,
    /// How those evaluations are simulated.
    #[arg(long, value_enum, default_value_t = Mode::Marginal)]
    pub(crate) eval_mode: Mode,
    /// Step budget of those evaluations, below the case's Tmax (as for `train perseus`).
    #[arg(long)]
    pub(crate) eval_t_max: Option<u32>,
}

impl CandidateEvalFlags {
    /// The evaluator of candidates for `case` (named after the input `file`).
    pub(crate) fn evaluator(
        &self,
        file: &Path,
        case: Case,
        threads: Option<usize>,
    ) -> plume_trainer::eval::selection::FileEvaluator {
        plume_trainer::eval::selection::FileEvaluator {
            case: GivenCase::unnamed(file.display().to_string(), case),
            episodes: self.eval_episodes,
            seed: self.eval_seed,
            mode: self.eval_mode,
            t_max: self.eval_t_max,
            threads,
        }
    }
}

#[derive(Subcommand)]
pub(crate) enum ImportCommand {
    /// An OTTO Keras HDF5 weight file (`save_weights`) as a value-network policy file.
    OttoKeras(ImportKerasArgs),
    /// An APPL SARSOP `.policy` (for the state ordering of `plume export pomdp`) as an
    /// alpha-vector policy file.
    Sarsop(ImportSarsopArgs),
}

#[derive(Subcommand)]
pub(crate) enum ExportCommand {
    /// The case as a Cassandra `.pomdp` file, as APPL SARSOP reads it.
    Pomdp(ExportPomdpArgs),
    /// The case's likelihood tables as a file a robot reads at boot instead of building them
    /// (on a Cortex-M4F, about 140 M instructions of software double precision).
    Tables(ExportTablesArgs),
    /// A network's i8 copy (one scale per output channel), as training writes it beside its
    /// f32 network: a quarter of the kernels' flash, for a network trained elsewhere or a
    /// run whose i8 copy was lost; or a low-rank alpha-vector set's (the basis in blocks of
    /// 64 entries with a scale each, the coefficients with an offset and a scale per basis vector).
    I8(ExportI8Args),
    /// An alpha-vector set closed under the y-flip: the same numbers, each vector counted
    /// with its mirror (moves y-1 and y+1 swapped), so the policy's value is the larger of a
    /// vector's at the belief and at the belief flipped; a decision does twice the work.
    Symmetric(ExportSymmetricArgs),
}

#[derive(Args)]
pub(crate) struct ExportSymmetricArgs {
    /// An alpha-vector policy file (dense or low-rank, f32 or i8).
    pub(crate) file: PathBuf,
    /// Write the set without the flip instead (its vectors alone).
    #[arg(long)]
    pub(crate) none: bool,
    /// Output policy file.
    #[arg(long)]
    pub(crate) out: PathBuf,
}

#[derive(Args)]
pub(crate) struct ExportI8Args {
    /// A value-network or feature-network policy file with f32 kernels, or a low-rank
    /// alpha-vector set in f32.
    pub(crate) file: PathBuf,
    /// Output policy file.
    #[arg(long)]
    pub(crate) out: PathBuf,
}

#[derive(Args)]
pub(crate) struct ExportTablesArgs {
    /// The case.
    #[arg(long, value_parser = CaseParser)]
    pub(crate) case: GivenCase,
    /// The precision the robot runs (the tables are computed in f64 and stored at it).
    #[arg(long, value_enum, default_value_t = Precision::F32)]
    pub(crate) precision: Precision,
    /// Also store the ln Pr table (infotaxis and space-aware infotaxis need it).
    #[arg(long)]
    pub(crate) log: bool,
    /// Output file.
    #[arg(long)]
    pub(crate) out: PathBuf,
}

/// The order in which a Perseus stage backs beliefs up.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub(crate) enum BackupOrderArg {
    /// Largest Bellman error first (the paper's preference): every belief is backed up once
    /// per stage to rank them, most of a stage's time on a large set.
    BellmanError,
    /// A random order (the original Perseus), seeded by `--seed`: only the beliefs taken are
    /// backed up, several times cheaper per stage on large belief sets.
    Random,
}

/// The lower bound a Perseus solve starts from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub(crate) enum StartArg {
    /// One vector, the worst shaped reward forever (Perseus's usual start).
    Worst,
    /// The four blind policies, each repeating one move forever: far tighter where searches
    /// are long and the discount is near 1.
    Blind,
}

/// Kernel storage in a written file.
#[derive(Clone, Copy, ValueEnum)]
pub(crate) enum WeightsArg {
    F32,
    I8,
}

/// The group a network's value is averaged over.
#[derive(Clone, Copy, ValueEnum)]
pub(crate) enum SymmetryArg {
    /// Per case, as the reference evaluates: d4 on isotropic square cases, y-flip otherwise.
    Auto,
    None,
    YFlip,
    D4,
}

#[derive(Args)]
pub(crate) struct ImportKerasArgs {
    /// The `.h5` weight file.
    pub(crate) file: PathBuf,
    /// The case the network was trained for.
    #[arg(long, value_parser = CaseParser)]
    pub(crate) case: GivenCase,
    /// Output policy file.
    #[arg(long)]
    pub(crate) out: PathBuf,
    /// Kernel storage: f32, or i8 with one scale per output channel.
    #[arg(long, value_enum, default_value_t = WeightsArg::F32)]
    pub(crate) weights: WeightsArg,
    /// Symmetry averaging at decision time.
    #[arg(long, value_enum, default_value_t = SymmetryArg::Auto)]
    pub(crate) symmetry: SymmetryArg,
}

#[derive(Args)]
pub(crate) struct ImportSarsopArgs {
    /// The `.policy` XML file.
    pub(crate) file: PathBuf,
    /// The case the `.pomdp` was exported for.
    #[arg(long, value_parser = CaseParser)]
    pub(crate) case: GivenCase,
    /// Output policy file.
    #[arg(long)]
    pub(crate) out: PathBuf,
    /// Decide by one-step lookahead over the successor beliefs, not by the best vector.
    #[arg(long)]
    pub(crate) lookahead: bool,
}

#[derive(Args)]
pub(crate) struct ExportPomdpArgs {
    /// The case.
    #[arg(long, value_parser = CaseParser)]
    pub(crate) case: GivenCase,
    /// Output `.pomdp` file.
    #[arg(long)]
    pub(crate) out: PathBuf,
    /// Discount factor in (0, 1] (the paper solved with 0.98).
    #[arg(long, default_value_t = 0.98)]
    pub(crate) discount: f64,
}

#[derive(Args)]
pub(crate) struct InspectArgs {
    /// The policy file.
    pub(crate) file: PathBuf,
}

#[derive(Subcommand)]
pub(crate) enum PlotCommand {
    /// One search drawn on the grid: hit-likelihood shading, path, hits, start and source.
    Trajectory(TrajectoryArgs),
}

/// The policy to run: a heuristic by name, or a policy file.
#[derive(Args)]
pub(crate) struct PolicyChoice {
    /// Policy: a heuristic.
    #[arg(
        long,
        required_unless_present = "policy_file",
        conflicts_with = "policy_file",
        value_parser = HeuristicParser
    )]
    pub(crate) policy: Option<Heuristic>,
    /// A policy file (value network, alpha vectors or feature network) made for the case.
    #[arg(long)]
    pub(crate) policy_file: Option<PathBuf>,
    /// Decide by a two-step lookahead over the policy's own scores: the best expected score
    /// after each move and the next (infotaxis, space-aware infotaxis or a feature network;
    /// about `4·H + 1` times the cost of a decision).
    #[arg(long)]
    pub(crate) two_step: bool,
}

impl PolicyChoice {
    /// The chosen policy, for `case` (a policy file must have been made for it).
    pub(crate) fn resolve(&self, case: &Case) -> Result<PolicySpec<'static>> {
        let policy = match (&self.policy, &self.policy_file) {
            (_, Some(path)) => PolicySpec::from_file(path, case)?,
            (Some(heuristic), None) => PolicySpec::Heuristic(*heuristic),
            (None, None) => bail!("give --policy or --policy-file"),
        };
        Ok(if self.two_step {
            policy.two_step()?
        } else {
            policy
        })
    }
}

#[derive(Args)]
pub(crate) struct EvalArgs {
    /// Case: one of the paper's four, or a small one for tests and trials.
    #[arg(long, value_parser = CaseParser)]
    pub(crate) case: GivenCase,
    #[command(flatten)]
    pub(crate) policy: PolicyChoice,
    /// Also ask this policy file on every belief, and report how often it chooses the same
    /// move (it does not steer; e.g. an i8 copy of an f32 network).
    #[arg(long)]
    pub(crate) compare_file: Option<PathBuf>,
    /// A value network decides without averaging over its symmetry group: 8 times fewer
    /// network runs per decision with D4, for some loss in Mean T (what a firmware short of
    /// time would choose).
    #[arg(long)]
    pub(crate) no_averaging: bool,
    /// Number of episodes (at least 1).
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(1..))]
    pub(crate) episodes: u64,
    /// Seed of the run (episode i draws from streams seeded by (seed, i)).
    #[arg(long, default_value_t = 0)]
    pub(crate) seed: u64,
    /// Worker threads (default: one per core). The result does not depend on it.
    #[arg(long, value_parser = parse_threads)]
    pub(crate) threads: Option<usize>,
    /// marginal: the paper's estimator (source marginalised, hits drawn from the belief);
    /// physical: a true source drawn from b0, hits drawn from it.
    #[arg(long, value_enum, default_value_t = Mode::Marginal)]
    pub(crate) mode: Mode,
    /// Precision of the runtime: f64 (reference agreement) or f32 (what a Cortex-M4F runs).
    #[arg(long, value_enum, default_value_t = Precision::F64)]
    pub(crate) precision: Precision,
    /// Print one JSON object on stdout instead of a table.
    #[arg(long)]
    pub(crate) json: bool,
    /// Write the search-time distribution to this PNG.
    #[arg(long)]
    pub(crate) plot: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    pub(crate) quiet: bool,
    /// Run only shard I of N (from 0/N to N-1/N): the I-th of N disjoint ranges of the
    /// episodes, each the same search as in the whole run. Needs --out.
    #[arg(long, value_parser = Shard::parse, requires = "out", conflicts_with = "plot")]
    pub(crate) shard: Option<Shard>,
    /// Write what `plume merge` needs (the exact sums, and what the episodes depend on) to
    /// this part file, atomically.
    #[arg(long)]
    pub(crate) out: Option<PathBuf>,
    /// Also run this heuristic on the same searches, and report the difference of the two
    /// Mean T with its paired standard error (twice the episodes' time).
    #[arg(
        long,
        conflicts_with_all = ["baseline_file", "out", "plot"],
        value_parser = HeuristicParser
    )]
    pub(crate) baseline: Option<Heuristic>,
    /// The same with a policy file as the baseline.
    #[arg(long, conflicts_with_all = ["out", "plot"])]
    pub(crate) baseline_file: Option<PathBuf>,
}

#[derive(Subcommand)]
pub(crate) enum SweepCommand {
    /// Write DIR/sweep.json: the training command after `--`, run once per combination of the
    /// --vary values (task K is the K-th combination, the first axis slowest).
    Plan(SweepPlanArgs),
    /// Run task K of the sweep in DIR (a Slurm array task: --task $SLURM_ARRAY_TASK_ID): train
    /// into DIR/run-K, evaluate the policy for the ranking, write DIR/run-K/manifest.json.
    Run(SweepRunArgs),
    /// Rank the finished runs of the sweep in DIR by evaluated Mean T (Markdown on stdout).
    Collect(SweepCollectArgs),
}

#[derive(Args)]
pub(crate) struct SweepPlanArgs {
    /// The sweep's directory (created).
    #[arg(long)]
    pub(crate) dir: PathBuf,
    /// A flag of the training command and its values, FLAG=V1,V2,... (repeatable: the grid).
    #[arg(long, required = true, value_parser = Axis::parse)]
    pub(crate) vary: Vec<Axis>,
    /// Searches each run's policy is evaluated on for the ranking.
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(1..))]
    pub(crate) rank_episodes: u64,
    /// Their seed (keep it apart from the training's --eval-seed).
    #[arg(long, default_value_t = 100)]
    pub(crate) rank_seed: u64,
    /// The training command: `train dqn|perseus|api --case C ...`, without --out.
    #[arg(last = true, required = true)]
    pub(crate) command: Vec<String>,
}

#[derive(Args)]
pub(crate) struct SweepRunArgs {
    /// The sweep's directory.
    pub(crate) dir: PathBuf,
    /// Which run, from 0.
    #[arg(long)]
    pub(crate) task: usize,
}

#[derive(Args)]
pub(crate) struct SweepCollectArgs {
    /// The sweep's directory.
    pub(crate) dir: PathBuf,
    /// Also write the table as CSV here.
    #[arg(long)]
    pub(crate) csv: Option<PathBuf>,
    /// Also write the Markdown table here.
    #[arg(long)]
    pub(crate) markdown: Option<PathBuf>,
    /// Rank what finished even if some runs have not (their tasks are still named).
    #[arg(long)]
    pub(crate) partial: bool,
    /// Print only the tasks without a manifest, comma-separated (what to resubmit; empty
    /// when every run finished).
    #[arg(long, conflicts_with_all = ["csv", "markdown", "partial"])]
    pub(crate) missing: bool,
}

#[derive(Args)]
pub(crate) struct MergeArgs {
    /// The part files of every shard of one run (`plume eval --shard I/N --out PART`).
    #[arg(required = true)]
    pub(crate) parts: Vec<PathBuf>,
    /// Print one JSON object on stdout instead of a table (as `eval --json`).
    #[arg(long)]
    pub(crate) json: bool,
    /// Write the search-time distribution to this PNG.
    #[arg(long)]
    pub(crate) plot: Option<PathBuf>,
}

#[derive(Args)]
pub(crate) struct TrajectoryArgs {
    /// Case (as for `eval`).
    #[arg(long, value_parser = CaseParser)]
    pub(crate) case: GivenCase,
    #[command(flatten)]
    pub(crate) policy: PolicyChoice,
    /// Seed: draws the initial hit, the true source and the hits.
    #[arg(long, default_value_t = 0)]
    pub(crate) seed: u64,
    /// Precision of the runtime.
    #[arg(long, value_enum, default_value_t = Precision::F64)]
    pub(crate) precision: Precision,
    /// Output PNG.
    #[arg(long)]
    pub(crate) out: PathBuf,
}

/// Layer widths written `512,512,512`.
#[derive(Clone, Debug)]
pub(crate) struct Widths(pub(crate) Vec<usize>);

pub(crate) fn parse_widths(s: &str) -> Result<Widths, String> {
    s.split(',')
        .map(|w| w.trim().parse::<usize>().map_err(|e| format!("{w:?}: {e}")))
        .collect::<Result<Vec<_>, _>>()
        .map(Widths)
}

/// `--threads N`: 1 to 4 per core of this machine (more only adds overhead: no result depends
/// on the count).
pub(crate) fn parse_threads(s: &str) -> Result<usize, String> {
    let n: usize = s.parse().map_err(|e| format!("{s:?}: {e}"))?;
    let cores = std::thread::available_parallelism().map_or(1, std::num::NonZero::get);
    let max = 4 * cores;
    if (1..=max).contains(&n) {
        Ok(n)
    } else {
        Err(format!(
            "{n} threads: give 1 to {max} (4 per core of this machine)"
        ))
    }
}
