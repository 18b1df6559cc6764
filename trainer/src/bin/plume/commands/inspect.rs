//! `plume inspect`: a policy file's header, size, and what it needs on a robot.

use anyhow::Result;
use plume_trainer::io::policy_file;

use crate::cli::*;
use crate::parse_policy_file;

pub(crate) fn run_inspect(args: InspectArgs) -> Result<()> {
    let bytes = plume_host::fs::read_bounded(&args.file)?;
    let file = parse_policy_file(&args.file, &bytes)?;
    print!("{}", policy_file::describe(&file));
    Ok(())
}
