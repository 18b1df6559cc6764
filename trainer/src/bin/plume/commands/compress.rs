//! `plume compress`: an alpha-vector policy's vectors stored in low rank.

use anyhow::{Context, Result, bail};
use plume_host::policy::{LoadedFile, PolicySpec};
use plume_trainer::eval::Mode;
use plume_trainer::pbvi::{self, AlphaSet, Collection, LowRankSet};

use crate::cli::*;
use crate::{parse_policy_file, write_file};

pub(crate) fn run_compress(args: CompressArgs) -> Result<()> {
    plume_host::fs::check_output(&args.out)?;
    let bytes = plume_host::fs::read_bounded(&args.file)?;
    let file = parse_policy_file(&args.file, &bytes)?;
    let case = *file.case();
    let (set, lookahead) = AlphaSet::from_file(&file)
        .with_context(|| format!("{} is not an alpha-vector policy", args.file.display()))?;
    let (count, states) = (set.len(), set.states());
    let rank = match (args.rank, args.max_numbers) {
        (Some(rank), _) => usize::try_from(rank)?,
        (None, Some(numbers)) => {
            let rank = LowRankSet::rank_within(count, states, usize::try_from(numbers)?);
            if rank == 0 {
                bail!(
                    "{numbers} numbers do not hold even rank 1 for {count} vectors of {states} \
                     entries ({} numbers)",
                    count + states
                );
            }
            rank
        }
        (None, None) => unreachable!("clap requires --rank or --max-numbers"),
    };
    if rank > count {
        bail!("rank {rank} is above the set's {count} vectors: the set is smaller as it is");
    }
    let pool = plume_trainer::thread_pool(args.threads)?;
    let beliefs = match args.beliefs {
        Some(beliefs) => {
            let loaded = LoadedFile::new(&bytes, args.file.display().to_string(), &case)?;
            let collection = Collection {
                beliefs: usize::try_from(beliefs)?,
                policy: PolicySpec::File(&loaded),
                epsilon: args.epsilon,
                keep: args.keep,
                seed: args.seed,
                mode: Mode::Physical,
            };
            Some(pool.install(|| pbvi::beliefs::collect(&case, &collection))?)
        }
        None => None,
    };
    let low = pool.install(|| LowRankSet::factor(&set, rank, beliefs.as_ref()))?;
    let out = low.to_file(&case, lookahead || args.lookahead)?;
    write_file(&args.out, &out)?;
    let dense = count * states;
    eprintln!(
        "{count} vectors of {states} entries ({dense} numbers) in rank {}: {} numbers, {:.1}x \
         fewer; relative error {:.3e} (Frobenius), largest entry error {:.4}",
        low.rank(),
        low.numbers(),
        dense as f64 / low.numbers() as f64,
        low.relative_error(),
        low.max_entry_error(&set),
    );
    if let Some(error) = low.belief_error() {
        eprintln!(
            "relative error of the values on the {} sampled beliefs {error:.3e}",
            beliefs.as_ref().map_or(0, |b| b.len())
        );
    }
    eprintln!("wrote {} ({} bytes)", args.out.display(), out.len());
    Ok(())
}
