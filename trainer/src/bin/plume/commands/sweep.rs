//! `plume sweep plan|run|collect`: a training command over a grid of flag values, one run per
//! array task (`plume_trainer::sweep` has the files and the ranking).
//!
//! A run trains and evaluates by running this same `plume` binary (`train ...`, then `eval
//! --json` of its policy), so a run is exactly the command a user would type, and its output
//! goes to the run's `train.log`.

use std::path::Path;
use std::process::Command;
use std::time::Instant;

use anyhow::{Context, Result, bail, ensure};
use plume_trainer::sweep::{Manifest, Ranking, Sweep, collect};

use crate::cli::*;

/// The policy file each run writes, in its directory.
const POLICY: &str = "policy.plume";

pub(crate) fn run_sweep(command: SweepCommand) -> Result<()> {
    match command {
        SweepCommand::Plan(args) => plan(args),
        SweepCommand::Run(args) => run(args),
        SweepCommand::Collect(args) => collect_runs(args),
    }
}

fn plan(args: SweepPlanArgs) -> Result<()> {
    let sweep = Sweep::plan(
        args.command,
        args.vary,
        Ranking {
            episodes: args.rank_episodes,
            seed: args.rank_seed,
        },
    )?;
    sweep.write(&args.dir)?;
    eprintln!(
        "wrote {}: {} runs (tasks 0 to {}; sbatch --array=0-{})",
        Sweep::file(&args.dir).display(),
        sweep.runs.len(),
        sweep.runs.len() - 1,
        sweep.runs.len() - 1
    );
    Ok(())
}

/// Runs `plume args`, its output appended to `log`; its wall time.
fn plume(args: &[String], log: &Path) -> Result<f64> {
    let out = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(log)
        .with_context(|| format!("opening {}", log.display()))?;
    let start = Instant::now();
    let status = Command::new(std::env::current_exe().context("finding the plume binary")?)
        .args(args)
        .stdout(out.try_clone()?)
        .stderr(out)
        .status()
        .context("starting plume")?;
    ensure!(
        status.success(),
        "`plume {}` failed ({status}); its output is in {}",
        args.join(" "),
        log.display()
    );
    Ok(start.elapsed().as_secs_f64())
}

fn run(args: SweepRunArgs) -> Result<()> {
    let sweep = Sweep::read(&args.dir)?;
    let run = sweep.run(args.task)?.clone();
    let dir = Sweep::run_dir(&args.dir, run.task);
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    // A rerun starts over: an old manifest must not outlive a failed retry.
    let manifest_path = Manifest::file(&dir);
    if manifest_path.exists() {
        std::fs::remove_file(&manifest_path)
            .with_context(|| format!("removing {}", manifest_path.display()))?;
    }
    let log = dir.join("train.log");
    let policy = dir.join(POLICY);
    let mut command = sweep.base.clone();
    command.extend(run.args());
    command.extend([
        "--out".to_owned(),
        policy.display().to_string(),
        "--quiet".to_owned(),
    ]);
    let training_s = plume(&command, &log)?;
    // The ranking: the same searches for every run, printed as `eval --json` prints them.
    let evaluation = dir.join("evaluation.json");
    let eval = [
        "eval",
        "--case",
        &sweep.case,
        "--policy-file",
        &policy.display().to_string(),
        "--episodes",
        &sweep.rank.episodes.to_string(),
        "--seed",
        &sweep.rank.seed.to_string(),
        "--quiet",
        "--json",
    ]
    .map(str::to_owned);
    let output = Command::new(std::env::current_exe()?)
        .args(&eval)
        .output()
        .context("starting plume eval")?;
    if !output.status.success() {
        bail!(
            "evaluating {}: {}",
            policy.display(),
            String::from_utf8_lossy(&output.stderr).trim()
        );
    }
    plume_host::fs::write_atomic(&evaluation, &output.stdout)?;
    let evaluation: serde_json::Value =
        serde_json::from_slice(&output.stdout).context("reading plume eval's JSON")?;
    let manifest = Manifest {
        format: plume_trainer::sweep::MANIFEST_FORMAT.to_owned(),
        run,
        command,
        policy: POLICY.to_owned(),
        training_s,
        evaluation,
    };
    manifest.write(&dir)?;
    eprintln!(
        "task {}: trained in {training_s:.1} s, Mean T {} ({}); wrote {}",
        manifest.run.task,
        manifest.evaluation["mean_t"],
        dir.display(),
        manifest_path.display()
    );
    Ok(())
}

fn collect_runs(args: SweepCollectArgs) -> Result<()> {
    for path in args.csv.iter().chain(&args.markdown) {
        plume_host::fs::check_output(path)?;
    }
    let ranked = collect(&args.dir)?;
    let tasks: Vec<String> = ranked.missing.iter().map(ToString::to_string).collect();
    if args.missing {
        println!("{}", tasks.join(","));
        return Ok(());
    }
    if !ranked.missing.is_empty() {
        let message = format!(
            "{} of {} runs have no manifest (failed, cancelled or not run): tasks {} (rerun them: sbatch --array={})",
            ranked.missing.len(),
            ranked.sweep.runs.len(),
            tasks.join(", "),
            tasks.join(",")
        );
        ensure!(args.partial, "{message}");
        eprintln!("plume: warning: {message}");
    }
    if let Some(path) = &args.csv {
        plume_host::fs::write_atomic(path, ranked.csv().as_bytes())?;
    }
    let markdown = ranked.markdown();
    if let Some(path) = &args.markdown {
        plume_host::fs::write_atomic(path, markdown.as_bytes())?;
    }
    print!("{markdown}");
    Ok(())
}
