//! `plume import`: policies made by other tools (OTTO's Keras networks, SARSOP's alpha
//! vectors) as plume policy files.

use anyhow::{Context, Result, bail};
use plume_runtime::file::WeightType;
use plume_runtime::grid::Symmetry;
use plume_trainer::io::{otto_keras, policy_file, sarsop_policy};

use crate::cli::*;
use crate::write_file;

pub(crate) fn run_import_keras(args: ImportKerasArgs) -> Result<()> {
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

pub(crate) fn run_import_sarsop(args: ImportSarsopArgs) -> Result<()> {
    let case = *args.case.case();
    let xml = String::from_utf8(plume_host::fs::read_bounded(&args.file)?)
        .with_context(|| format!("{} is not UTF-8 text", args.file.display()))?;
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
