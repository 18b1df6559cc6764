//! `plume train search`: direct policy search over a linear value of belief features.

use anyhow::Result;
use plume_host::policy::PolicySpec;
use plume_runtime::file::WeightType;
use plume_trainer::dqn::features::policy_file;
use plume_trainer::dqn::search;

use crate::cli::*;
use crate::write_file;

pub(crate) fn run_search(args: SearchArgs) -> Result<()> {
    // Refuse an output that cannot be written now, not after the search.
    plume_host::fs::check_output(&args.output.out)?;
    let case = *args.case.case();
    let base = PolicySpec::Heuristic(args.base);
    let out_i8 = args.output.out_i8();
    let evaluator = args.output.evaluator(&args.case);
    let searches_weights = args.sigma_weights != 0.0 || args.sigma_offset != 0.0;
    if searches_weights && args.base != plume_runtime::policy::Heuristic::SpaceAwareInfotaxis {
        anyhow::bail!(
            "--sigma-weights and --sigma-offset search space-aware infotaxis' value's weights: \
             they need --base space-aware-infotaxis"
        );
    }
    let features = match &args.space_aware_weights {
        // Searched weights start from the paper's: the same x_7, in the set that carries them.
        None if searches_weights => plume_runtime::features::FeatureSet::WeightedMoments(
            plume_runtime::policy::SpaceAwareWeights::PAPER,
        ),
        None => plume_trainer::dqn::features::SET,
        Some(w) => {
            let &[upwind, downwind, entropy, offset] = w.as_slice() else {
                anyhow::bail!("--space-aware-weights takes four numbers, U,D,A,C");
            };
            if args.base != plume_runtime::policy::Heuristic::SpaceAwareInfotaxis {
                anyhow::bail!(
                    "--space-aware-weights weighs space-aware infotaxis' value: it needs \
                     --base space-aware-infotaxis"
                );
            }
            let weights = plume_runtime::policy::SpaceAwareWeights {
                upwind,
                downwind,
                entropy,
                offset,
            };
            weights
                .check()
                .map_err(|e| anyhow::anyhow!("--space-aware-weights: {e}"))?;
            plume_runtime::features::FeatureSet::WeightedMoments(weights)
        }
    };
    let plan = search::Plan {
        collection: args.collection.collection()?,
        generations: usize::try_from(args.generations)?,
        population: usize::try_from(args.population)?,
        elite: usize::try_from(args.elite)?,
        sigma: args.sigma,
        sigma_bias: args.sigma_bias,
        screen: (args.screen_episodes > 0).then(|| plume_trainer::eval::selection::FileEvaluator {
            episodes: args.screen_episodes,
            seed: 2,
            ..evaluator.clone()
        }),
        screen_margin: args.screen_margin,
        anchor: search::anchor_of(args.base).ok_or_else(|| {
            anyhow::anyhow!(
                "--base {}: the search starts from a heuristic's own value, infotaxis' or \
                 space-aware infotaxis'",
                args.base
            )
        })?,
        features,
        weight_search: searches_weights.then_some(search::WeightSearch {
            sigma_log: args.sigma_weights,
            sigma_offset: args.sigma_offset,
        }),
        final_selection: (args.final_candidates > 0).then(|| search::FinalSelection {
            candidates: usize::try_from(args.final_candidates).unwrap_or(usize::MAX),
            evaluator: plume_trainer::eval::selection::FileEvaluator {
                episodes: args.final_episodes,
                seed: 3,
                ..evaluator.clone()
            },
        }),
    };
    let pool = plume_trainer::thread_pool(args.output.threads)?;
    let start = std::time::Instant::now();
    let mut count = 0;
    let outcome = pool.install(|| {
        search::search(&case, base, &plan, &evaluator, |candidate, best| {
            let e = candidate.evaluation;
            let p: Vec<String> = candidate
                .parameters
                .iter()
                .map(|v| format!("{v:.3}"))
                .collect();
            let w = candidate.space_aware_weights.map_or(String::new(), |w| {
                format!(
                    " weights {:.3},{:.3},{:.3},{:.3}",
                    w.upwind, w.downwind, w.entropy, w.offset
                )
            });
            eprintln!(
                "generation {} candidate {count} [{}]{w}: {}Mean T {:.3} ± {:.3}, P(failure) {:.2e}{} [{:.0} s]",
                candidate.generation,
                p.join(" "),
                if candidate.evaluated { "" } else { "screened out: " },
                e.mean_t,
                e.mean_t_stderr,
                e.p_fail,
                if best.is_some() { ", best" } else { "" },
                start.elapsed().as_secs_f64()
            );
            count += 1;
            // The best candidate is on disk as the search goes.
            if let Some(bytes) = best {
                write_file(&args.output.out, bytes)?;
            }
            Ok(())
        })
    })?;
    args.output.report_base(args.base, &outcome.base);
    if let Some(f) = &outcome.final_selection {
        eprintln!(
            "final selection on {} other searches (seed 3): {} Mean T {:.3} ± {:.3}, P(failure) {:.2e}",
            args.final_episodes, args.base, f.base.mean_t, f.base.mean_t_stderr, f.base.p_fail
        );
        for (i, e) in &f.candidates {
            eprintln!(
                "  candidate {i} (on the search's own: {:.3}): Mean T {:.3} ± {:.3}, P(failure) {:.2e}",
                outcome.candidates[*i].evaluation.mean_t, e.mean_t, e.mean_t_stderr, e.p_fail
            );
        }
    }
    let training_s = start.elapsed().as_secs_f64();
    let features = outcome.features;
    let f32_bytes = policy_file(&case, features, &outcome.network, WeightType::F32)?;
    let i8_bytes = policy_file(&case, features, &outcome.network, WeightType::I8)?;
    let i8_eval =
        args.output
            .write_outputs(&args.case, &f32_bytes, &i8_bytes, WeightType::F32, &pool)?;
    let best = &outcome.candidates[outcome.best];
    let final_eval = outcome
        .final_selection
        .as_ref()
        .and_then(|f| f.candidates.first().map(|(_, e)| *e));
    let shown = final_eval.unwrap_or(best.evaluation);
    // The i8 copy on the searches its f32 figures are shown for.
    let i8_final = match &plan.final_selection {
        Some(f) => Some(pool.install(|| f.evaluator.evaluate(&i8_bytes, "i8 copy"))?),
        None => None,
    };
    let i8_shown = i8_final.unwrap_or(i8_eval);
    let summary = serde_json::json!({
        "case": args.case.name(),
        "base": args.base.name(),
        "features": features.name(),
        "space_aware_weights": features.space_aware_weights(),
        "base_evaluation": outcome.base,
        "action_gaps": outcome.gaps,
        "candidates": outcome.candidates,
        "final_selection": outcome.final_selection,
        "best": outcome.best,
        "beats_base": outcome.beats_base(),
        "seed": args.collection.seed,
        "eval_episodes": args.output.eval_episodes,
        "eval_seed": args.output.eval_seed,
        "eval_mode": args.output.eval_mode,
        "training_s": training_s,
        "parameters": outcome.network.parameters(),
        "f32": {
            "file": args.output.out,
            "bytes": f32_bytes.len(),
            "evaluation": best.evaluation,
            "final_evaluation": final_eval,
        },
        "i8": {
            "file": out_i8,
            "bytes": i8_bytes.len(),
            "evaluation": i8_eval,
            "final_evaluation": i8_final,
        },
    });
    let summary_path = args.output.out.with_extension("json");
    write_file(&summary_path, format!("{summary:#}\n").as_bytes())?;
    eprintln!(
        "best: candidate {} of generation {} ({} {} {}): Mean T {:.3} ± {:.3}, P(failure) {:.2e}; i8 copy \
         {:.3} ± {:.3}, {:.2e}; {training_s:.0} s; wrote {}, {}, {}",
        outcome.best,
        best.generation,
        if outcome.beats_base() {
            "better than"
        } else {
            "not better than"
        },
        args.base,
        if final_eval.is_some() {
            "on the final searches"
        } else {
            "on the search's own"
        },
        shown.mean_t,
        shown.mean_t_stderr,
        shown.p_fail,
        i8_shown.mean_t,
        i8_shown.mean_t_stderr,
        i8_shown.p_fail,
        args.output.out.display(),
        out_i8.display(),
        summary_path.display()
    );
    Ok(())
}
