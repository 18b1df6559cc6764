//! `plume eval`: Mean T, P(failure) and percentiles of a policy over many episodes; and
//! `plume merge`: the report of a sharded evaluation from its parts.

use anyhow::{Context, Result};
use plume_host::policy::PolicySpec;
use plume_trainer::eval::shard::{self, Part, Shard};
use plume_trainer::eval::{self, EvalConfig, RunLabels, Summary};
use plume_trainer::plot;

use crate::cli::*;

pub(crate) fn run_eval(args: EvalArgs) -> Result<()> {
    // Outputs that cannot be written are refused before the episodes, not after them.
    for path in args.plot.iter().chain(&args.out) {
        plume_host::fs::check_output(path)?;
    }
    let case = *args.case.case();
    let config = EvalConfig {
        case: args.case.clone(),
        policy: match args.policy.resolve(&case)? {
            policy if args.no_averaging => policy.without_averaging().with_context(|| {
                format!("--no-averaging: {} is not a value network", policy.name())
            })?,
            policy => policy,
        },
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
    let baseline = match (args.baseline, &args.baseline_file) {
        (Some(heuristic), _) => Some(PolicySpec::Heuristic(heuristic)),
        (None, Some(path)) => Some(PolicySpec::from_file(path, &case)?),
        (None, None) => None,
    };
    if let Some(baseline) = baseline {
        let paired = eval::evaluate_paired(&config, baseline)?;
        if args.json {
            println!("{}", paired.to_json());
        } else {
            print!("{}", paired.to_table());
        }
        return Ok(());
    }
    let shard = args.shard.unwrap_or(Shard::WHOLE);
    let report = eval::evaluate_episodes(&config, shard.episodes(config.episodes))?;
    if let Some(path) = &args.out {
        let part = Part::of(&report, shard)?;
        part.write(path)?;
        eprintln!(
            "wrote shard {shard} (episodes {:?} of {}) to {}",
            part.range,
            config.episodes,
            path.display()
        );
    }
    print_report(&report.labels(), &report.summary, report.wall_s, args.json);
    if let Some(path) = args.plot {
        plot_report(&path, &report.labels(), &report.summary)?;
    }
    Ok(())
}

pub(crate) fn run_merge(args: MergeArgs) -> Result<()> {
    if let Some(path) = &args.plot {
        plume_host::fs::check_output(path)?;
    }
    let parts = args
        .parts
        .iter()
        .map(|path| Ok((path.display().to_string(), Part::read(path)?)))
        .collect::<Result<Vec<_>>>()?;
    let merged = shard::merge(&parts)?;
    print_report(&merged.labels, &merged.summary, merged.wall_s, args.json);
    if let Some(path) = args.plot {
        plot_report(&path, &merged.labels, &merged.summary)?;
    }
    Ok(())
}

fn print_report(labels: &RunLabels, summary: &Summary, wall_s: f64, json: bool) {
    if json {
        println!("{}", labels.json(summary, wall_s));
    } else {
        print!("{}", labels.table(summary, wall_s));
    }
}

fn plot_report(path: &std::path::Path, labels: &RunLabels, s: &Summary) -> Result<()> {
    let title = format!(
        "{} on {}: {} episodes",
        labels.policy, labels.case, s.episodes
    );
    plot::search_time_distribution(path, &title, &s.pdf_t, s.mean_t, s.p99_t)
        .with_context(|| format!("writing {}", path.display()))
}
