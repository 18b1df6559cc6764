//! `plume export pomdp`: a case in the `.pomdp` format of SARSOP and other solvers; `plume
//! export tables`: its likelihood tables, for a robot's flash; `plume export i8`: the i8 copy
//! of a network or of a low-rank alpha-vector set; `plume export symmetric`: an alpha-vector
//! set closed under the `y`-flip.

use anyhow::{Context, Result, bail};
use plume_runtime::Real;
use plume_runtime::case::Case;
use plume_runtime::file::{PolicyFile, PolicySpec, WeightType};
use plume_runtime::grid::Symmetry;
use plume_runtime::model::Likelihood;
use plume_runtime::model::table_file::{table_file_len, write_table_file};
use plume_trainer::eval::Precision;
use plume_trainer::io::{policy_file, pomdp_export};

use crate::cli::*;
use crate::parse_policy_file;

pub(crate) fn run_export_pomdp(args: ExportPomdpArgs) -> Result<()> {
    let case = *args.case.case();
    let mut out = plume_host::fs::AtomicFile::create(&args.out)?;
    pomdp_export::write_pomdp(&case, args.discount, &mut out)
        .with_context(|| format!("writing {}", args.out.display()))?;
    Ok(out.commit()?)
}

pub(crate) fn run_export_tables(args: ExportTablesArgs) -> Result<()> {
    let case = *args.case.case();
    let bytes = match args.precision {
        Precision::F32 => table_file::<f32>(&case, args.log)?,
        Precision::F64 => table_file::<f64>(&case, args.log)?,
    };
    plume_host::fs::write_atomic(&args.out, &bytes)?;
    eprintln!("wrote {} ({} bytes)", args.out.display(), bytes.len());
    Ok(())
}

pub(crate) fn run_export_i8(args: ExportI8Args) -> Result<()> {
    let bytes = plume_host::fs::read_bounded(&args.file)?;
    let file = parse_policy_file(&args.file, &bytes)?;
    let case = file.case();
    let weights = match &file.header().policy {
        PolicySpec::ValueNetwork(spec) => spec.weights,
        PolicySpec::FeatureNetwork(spec) => spec.network.weights,
        PolicySpec::LowRankAlphaVectors(_) => WeightType::F32,
        PolicySpec::LowRankAlphaVectorsI8(_) => WeightType::I8,
        PolicySpec::AlphaVectors(_) => bail!(
            "{}: a dense alpha-vector set has no i8 copy (store it in low rank first: `plume \
             compress`, or `train perseus --subspace-of`)",
            args.file.display()
        ),
    };
    if weights == WeightType::I8 {
        // Its copy would be the file itself (dequantised weights quantise back to the same
        // integers): say so rather than write a duplicate under another name.
        bail!("{}: its numbers are already i8", args.file.display());
    }
    let i8_bytes = match &file.header().policy {
        PolicySpec::LowRankAlphaVectors(_) => {
            let set = policy_file::read_low_rank_alpha_vectors(&file)?;
            let copy = policy_file::write_low_rank_alpha_vectors_i8(
                case,
                &set.actions,
                &set.basis,
                &set.coefficients,
                set.lookahead,
            )?;
            if set.symmetry == Symmetry::None {
                copy
            } else {
                let copy = PolicyFile::parse(&copy)?;
                policy_file::with_alpha_symmetry(&copy, set.symmetry)?
            }
        }
        PolicySpec::FeatureNetwork(_) => {
            let (features, net, _) = policy_file::read_feature_network(&file)?;
            policy_file::write_feature_network(case, features, &net, WeightType::I8)?
        }
        _ => {
            let (net, _) = policy_file::read_network(&file)?;
            policy_file::write_network(case, &net, WeightType::I8)?
        }
    };
    plume_host::fs::write_atomic(&args.out, &i8_bytes)?;
    eprintln!(
        "wrote {} ({} bytes; {} bytes in f32)",
        args.out.display(),
        i8_bytes.len(),
        bytes.len()
    );
    Ok(())
}

pub(crate) fn run_export_symmetric(args: ExportSymmetricArgs) -> Result<()> {
    let bytes = plume_host::fs::read_bounded(&args.file)?;
    let file = parse_policy_file(&args.file, &bytes)?;
    let symmetry = if args.none {
        Symmetry::None
    } else {
        Symmetry::YFlip
    };
    let out = policy_file::with_alpha_symmetry(&file, symmetry)
        .with_context(|| format!("{}", args.file.display()))?;
    plume_host::fs::write_atomic(&args.out, &out)?;
    eprintln!(
        "wrote {} ({} bytes, format version {})",
        args.out.display(),
        out.len(),
        PolicyFile::parse(&out)?.version()
    );
    Ok(())
}

fn table_file<T: Real>(case: &Case, log: bool) -> Result<Vec<u8>> {
    let n = Likelihood::<T>::table_len(case);
    let (mut table, mut log_table) = (vec![T::ZERO; n], vec![T::ZERO; n]);
    let lik = if log {
        Likelihood::build_with_log(case, &mut table, &mut log_table)?
    } else {
        Likelihood::build(case, &mut table)?
    };
    let mut bytes = vec![0; table_file_len(&lik, case)];
    let len = write_table_file(&lik, case, &mut bytes)?;
    bytes.truncate(len);
    Ok(bytes)
}
