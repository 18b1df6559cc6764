//! `plume plot trajectory`: one search, drawn.

use anyhow::{Context, Result};
use plume_trainer::eval::{self, Precision};
use plume_trainer::plot;

use crate::cli::*;

pub(crate) fn run_trajectory(args: TrajectoryArgs) -> Result<()> {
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
