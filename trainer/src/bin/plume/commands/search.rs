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
    let features = match &args.space_aware_weights {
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
            eprintln!(
                "generation {} candidate {count} [{}]: {}Mean T {:.3} ± {:.3}, P(failure) {:.2e}{} [{:.0} s]",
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
            if let Some(net) = best {
                write_file(
                    &args.output.out,
                    &policy_file(&case, features, net, WeightType::F32)?,
                )?;
            }
            Ok(())
        })
    })?;
    args.output.report_base(args.base, &outcome.base);
    let training_s = start.elapsed().as_secs_f64();
    let f32_bytes = policy_file(&case, features, &outcome.network, WeightType::F32)?;
    let i8_bytes = policy_file(&case, features, &outcome.network, WeightType::I8)?;
    let i8_eval =
        args.output
            .write_outputs(&args.case, &f32_bytes, &i8_bytes, WeightType::F32, &pool)?;
    let best = &outcome.candidates[outcome.best];
    let summary = serde_json::json!({
        "case": args.case.name(),
        "base": args.base.name(),
        "features": features.name(),
        "space_aware_weights": features.space_aware_weights(),
        "base_evaluation": outcome.base,
        "action_gaps": outcome.gaps,
        "candidates": outcome.candidates,
        "best": outcome.best,
        "beats_base": outcome.beats_base(),
        "seed": args.collection.seed,
        "eval_episodes": args.output.eval_episodes,
        "eval_seed": args.output.eval_seed,
        "eval_mode": args.output.eval_mode,
        "training_s": training_s,
        "parameters": outcome.network.parameters(),
        "f32": {"file": args.output.out, "bytes": f32_bytes.len(), "evaluation": best.evaluation},
        "i8": {"file": out_i8, "bytes": i8_bytes.len(), "evaluation": i8_eval},
    });
    let summary_path = args.output.out.with_extension("json");
    write_file(&summary_path, format!("{summary:#}\n").as_bytes())?;
    eprintln!(
        "best: candidate {} of generation {} ({} {}): Mean T {:.3} ± {:.3}, P(failure) {:.2e}; i8 copy \
         {:.3} ± {:.3}, {:.2e}; {training_s:.0} s; wrote {}, {}, {}",
        outcome.best,
        best.generation,
        if outcome.beats_base() {
            "better than"
        } else {
            "not better than"
        },
        args.base,
        best.evaluation.mean_t,
        best.evaluation.mean_t_stderr,
        best.evaluation.p_fail,
        i8_eval.mean_t,
        i8_eval.mean_t_stderr,
        i8_eval.p_fail,
        args.output.out.display(),
        out_i8.display(),
        summary_path.display()
    );
    Ok(())
}
