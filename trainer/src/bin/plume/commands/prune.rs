//! `plume prune`: an alpha-vector policy shrunk to a vector budget.

use anyhow::Result;
use plume_host::policy::LoadedFile;
use plume_trainer::pbvi;
use plume_trainer::pbvi::solve::Evaluator;

use crate::cli::*;
use crate::{alpha_set_in, parse_policy_file, write_file};

pub(crate) fn run_prune(args: PruneArgs) -> Result<()> {
    // Refuse an output that cannot be written now, not after the rounds.
    plume_host::fs::check_output(&args.out)?;
    let bytes = plume_host::fs::read_bounded(&args.file)?;
    let file = parse_policy_file(&args.file, &bytes)?;
    let case = *file.case();
    let (set, lookahead) = alpha_set_in(&args.file, &file)?;
    let name = args.file.display().to_string();
    let loaded = LoadedFile::new(&bytes, name, &case)?;
    let collection = args.sampling.collection(args.beliefs, &loaded)?;
    let pool = plume_trainer::thread_pool(args.threads)?;
    let lookahead = lookahead || args.lookahead;
    let evaluator = Evaluator {
        searches: args.candidates.evaluator(&args.file, case, args.threads),
        lookahead,
        subspace: None,
    };
    let (kept, beliefs) = pool.install(|| {
        pbvi::prune::prune_and_select(
            &case,
            &set,
            &collection,
            &pbvi::prune::PrunePlan {
                budget: usize::try_from(args.budget)?,
                resampling: pbvi::prune::Resampling {
                    rounds: args.resample_rounds,
                    mode: args.resample_mode,
                },
                refine_stages: args.refine_stages,
                gamma: args.gamma,
            },
            &evaluator,
            |choice, pruned| {
                if let Some(p) = pruned {
                    eprintln!(
                        "{}: greedy coverage kept {} of {} vectors; their value is {:.4} lower \
                         on average than with every vector",
                        choice.name,
                        p.chosen.len(),
                        set.len(),
                        p.mean_loss
                    );
                }
                if let Some(e) = choice.evaluation {
                    eprintln!(
                        "{}: {} vectors, Mean T {:.3} ± {:.3}, P(failure) {:.2e}",
                        choice.name,
                        choice.set.len(),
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
            "kept {} (Mean T {:.3}, P(failure) {:.2e}; {} episodes, seed {}), over {beliefs} \
             sampled beliefs",
            kept.name, e.mean_t, e.p_fail, args.candidates.eval_episodes, args.candidates.eval_seed
        );
    }
    let kept = kept.set;
    let out = kept.to_file(&case, lookahead)?;
    write_file(&args.out, &out)?;
    eprintln!(
        "wrote {} ({} vectors, {} bytes)",
        args.out.display(),
        kept.len(),
        out.len()
    );
    Ok(())
}
