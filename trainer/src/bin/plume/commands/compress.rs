//! `plume compress`: an alpha-vector policy's vectors stored in low rank.

use anyhow::{Result, bail};
use plume_host::policy::LoadedFile;
use plume_trainer::pbvi::{self, LowRankSet};

use crate::cli::*;
use crate::{alpha_set_in, parse_policy_file, write_file};

pub(crate) fn run_compress(args: CompressArgs) -> Result<()> {
    plume_host::fs::check_output(&args.out)?;
    let bytes = plume_host::fs::read_bounded(&args.file)?;
    let file = parse_policy_file(&args.file, &bytes)?;
    let case = *file.case();
    let (set, lookahead) = alpha_set_in(&args.file, &file)?;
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
            // A budget that holds more than every vector's own direction needs no more.
            rank.min(count)
        }
        (None, None) => unreachable!("clap requires --rank or --max-numbers"),
    };
    if rank > count {
        bail!("rank {rank} is above the set's {count} vectors: the set is smaller as it is");
    }
    if args.resample_rounds > 0 && args.beliefs.is_none() {
        bail!("--resample-rounds fits on sampled beliefs: give --beliefs too");
    }
    let lookahead = lookahead || args.lookahead;
    let pool = plume_trainer::thread_pool(args.threads)?;
    let (low, fitted_on) = match args.beliefs {
        Some(beliefs) => {
            let loaded = LoadedFile::new(&bytes, args.file.display().to_string(), &case)?;
            let collection = args.sampling.collection(beliefs, &loaded)?;
            let evaluator = args.candidates.evaluator(&args.file, case, args.threads);
            let kept = pool.install(|| {
                pbvi::low_rank::compress_on_policy(
                    &case,
                    &set,
                    rank,
                    lookahead,
                    &collection,
                    args.resample_rounds,
                    args.resample_mode,
                    &evaluator,
                    |c| {
                        if let Some(e) = c.evaluation {
                            eprintln!(
                                "round {}: fitted on {} beliefs, value error {:.3e}; Mean T \
                                 {:.3} ± {:.3}, P(failure) {:.2e}",
                                c.round,
                                c.beliefs,
                                c.set.belief_error().unwrap_or(f64::NAN),
                                e.mean_t,
                                e.mean_t_stderr,
                                e.p_fail
                            );
                        }
                    },
                )
            })?;
            if let Some(e) = kept.evaluation {
                eprintln!(
                    "kept round {} (Mean T {:.3}, P(failure) {:.2e}; {} episodes, seed {})",
                    kept.round,
                    e.mean_t,
                    e.p_fail,
                    args.candidates.eval_episodes,
                    args.candidates.eval_seed
                );
            }
            (kept.set, Some(kept.beliefs))
        }
        None => (pool.install(|| LowRankSet::factor(&set, rank, None))?, None),
    };
    let out = low.to_file(&case, lookahead)?;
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
    if let (Some(error), Some(beliefs)) = (low.belief_error(), fitted_on) {
        eprintln!("relative error of the values on the {beliefs} sampled beliefs {error:.3e}");
    }
    eprintln!("wrote {} ({} bytes)", args.out.display(), out.len());
    Ok(())
}
