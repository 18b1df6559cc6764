//! `plume`: evaluate odor-search policies and plot searches. A thin command line over
//! `plume_trainer`; every subcommand parses its flags and calls one library function.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand};
use plume_trainer::cases::{case_by_name, case_names};
use plume_trainer::eval::{self, EvalConfig, Mode, Precision};
use plume_trainer::plot;
use plume_trainer::policies::PolicySpec;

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
}

#[derive(Subcommand)]
enum PlotCommand {
    /// One search drawn on the grid: hit-likelihood shading, path, hits, start and source.
    Trajectory(TrajectoryArgs),
}

#[derive(Args)]
struct EvalArgs {
    /// Case: isotropic-small, isotropic-large, windy-detections, windy-rare (or isotropic-zoo-r4).
    #[arg(long)]
    case: String,
    /// Policy: infotaxis, space-aware-infotaxis, greedy, mean-distance, most-likely-state,
    /// random-walk.
    #[arg(long)]
    policy: String,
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
    #[arg(long)]
    case: String,
    /// Policy (as for `eval`).
    #[arg(long)]
    policy: String,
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
    }
}

fn run_eval(args: EvalArgs) -> Result<()> {
    let case = case_by_name(&args.case)?;
    let config = EvalConfig {
        case_name: args.case.clone(),
        case,
        policy: PolicySpec::from_name(&args.policy)?,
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
            config.case_name,
            s.episodes
        );
        plot::search_time_distribution(&path, &title, &s.pdf_t, s.mean_t, s.p99_t)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

fn run_trajectory(args: TrajectoryArgs) -> Result<()> {
    let case = case_by_name(&args.case)
        .with_context(|| format!("known cases: {}", case_names().join(", ")))?;
    let policy = PolicySpec::from_name(&args.policy)?;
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
