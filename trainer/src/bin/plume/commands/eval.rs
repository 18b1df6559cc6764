//! `plume eval`: Mean T, P(failure) and percentiles of a policy over many episodes.

use anyhow::{Context, Result};
use plume_host::policy::PolicySpec;
use plume_trainer::eval::{self, EvalConfig};
use plume_trainer::plot;

use crate::cli::*;

pub(crate) fn run_eval(args: EvalArgs) -> Result<()> {
    // A plot that cannot be written is refused before the episodes, not after them.
    if let Some(path) = &args.plot {
        plume_host::fs::check_output(path)?;
    }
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
