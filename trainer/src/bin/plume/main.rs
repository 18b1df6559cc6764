//! `plume`: evaluate odor-search policies, carry them in policy files, plot searches. A thin
//! command line over `plume_trainer`; every subcommand parses its flags and calls the library.
//!
//! One module per command ([`commands`]); [`cli`] holds their flags.

mod cli;
mod commands;

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Parser;
use plume_host::case::GivenCase;
use plume_runtime::file::PolicyFile;
use plume_trainer::io::policy_file;

use crate::cli::*;

/// Runs the command; an error is one line on stderr (the chain of what failed, outermost
/// first) and exit status 1, whatever `RUST_BACKTRACE` says.
fn main() -> std::process::ExitCode {
    match run(Cli::parse().command) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("plume: error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(command: Command) -> Result<()> {
    match command {
        Command::Eval(args) => commands::eval::run_eval(args),
        Command::Merge(args) => commands::eval::run_merge(args),
        Command::Sweep(command) => commands::sweep::run_sweep(command),
        Command::Plot(PlotCommand::Trajectory(args)) => commands::plot::run_trajectory(args),
        Command::Import(ImportCommand::OttoKeras(args)) => commands::import::run_import_keras(args),
        Command::Import(ImportCommand::Sarsop(args)) => commands::import::run_import_sarsop(args),
        Command::Export(ExportCommand::Pomdp(args)) => commands::export::run_export_pomdp(args),
        Command::Export(ExportCommand::Tables(args)) => commands::export::run_export_tables(args),
        Command::Export(ExportCommand::I8(args)) => commands::export::run_export_i8(args),
        Command::Export(ExportCommand::Symmetric(args)) => {
            commands::export::run_export_symmetric(args)
        }
        Command::Inspect(args) => commands::inspect::run_inspect(args),
        Command::Bench(BenchCommand::Train(args)) => commands::bench::run_bench_train(args),
        Command::Train(train) => match *train {
            TrainCommand::Perseus(args) => commands::perseus::run_perseus(args),
            TrainCommand::Dqn(args) => commands::dqn::run_dqn(args),
            TrainCommand::Api(args) => commands::api::run_api(args),
            TrainCommand::Features(args) => commands::features::run_features(args),
            TrainCommand::Search(args) => commands::search::run_search(args),
        },
        Command::Prune(args) => commands::prune::run_prune(args),
        Command::Compress(args) => commands::compress::run_compress(args),
    }
}

/// Every file a command writes goes through the one atomic, synced write: a reader (or a
/// crash, or a full disk) sees the old file or the new one, never half of one.
pub(crate) fn write_file(path: &Path, bytes: &[u8]) -> plume_trainer::error::Result<()> {
    Ok(plume_host::fs::write_atomic(path, bytes)?)
}

/// The validated policy file in `bytes`, read from `path` (named in the error).
pub(crate) fn parse_policy_file<'b>(path: &Path, bytes: &'b [u8]) -> Result<PolicyFile<'b>> {
    PolicyFile::parse(bytes).with_context(|| format!("loading {}", path.display()))
}

/// The alpha-vector set of `file` (read from `path`) and its lookahead setting; a file of
/// another kind is refused in one line.
pub(crate) fn alpha_set_in(
    path: &Path,
    file: &PolicyFile<'_>,
) -> Result<(plume_trainer::pbvi::AlphaSet, bool)> {
    plume_trainer::pbvi::AlphaSet::from_file(file)
        .with_context(|| format!("{} is not an alpha-vector policy", path.display()))
}

/// The i8 copy's path: `--out-i8`, or the output's name with `-i8`.
pub(crate) fn i8_path(out: &Path, out_i8: Option<&PathBuf>) -> PathBuf {
    out_i8.cloned().unwrap_or_else(|| {
        let stem = out.file_stem().map(|s| s.to_string_lossy().into_owned());
        out.with_file_name(format!(
            "{}-i8.plume",
            stem.unwrap_or_else(|| "policy".into())
        ))
    })
}

/// The network of the value-network policy file at `path`, which must be made for `case`.
pub(crate) fn read_value_network(
    path: &Path,
    case: &GivenCase,
) -> Result<plume_trainer::dqn::mlp::Mlp> {
    Ok(read_value_network_and_group(path, case)?.0)
}

/// A value-network policy file's network and the group its policy averages `V` over.
pub(crate) fn read_value_network_and_group(
    path: &Path,
    case: &GivenCase,
) -> Result<(plume_trainer::dqn::mlp::Mlp, plume_runtime::grid::Symmetry)> {
    let bytes = plume_host::fs::read_bounded(path)?;
    let file = parse_policy_file(path, &bytes)?;
    if !file.header().case.matches(case.case()) {
        bail!("{} was made for another case than {case}", path.display());
    }
    let (network, _) = policy_file::read_network(&file)
        .with_context(|| format!("{} is not a value network", path.display()))?;
    Ok((
        plume_trainer::dqn::mlp::Mlp::from_network(&network)?,
        network.symmetry,
    ))
}
