//! `plume export pomdp`: a case in the `.pomdp` format of SARSOP and other solvers.

use anyhow::{Context, Result};
use plume_trainer::io::pomdp_export;

use crate::cli::*;

pub(crate) fn run_export_pomdp(args: ExportPomdpArgs) -> Result<()> {
    let case = *args.case.case();
    let mut out = plume_host::fs::AtomicFile::create(&args.out)?;
    pomdp_export::write_pomdp(&case, args.discount, &mut out)
        .with_context(|| format!("writing {}", args.out.display()))?;
    Ok(out.commit()?)
}
