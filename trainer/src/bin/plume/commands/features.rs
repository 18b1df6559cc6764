//! `plume train features`: fitted value iteration of a feature network, seeded by a
//! heuristic's searches.

use anyhow::{Result, bail};
use plume_host::policy::PolicySpec;
use plume_runtime::file::WeightType;
use plume_trainer::dqn::features;

use crate::cli::*;
use crate::write_file;

pub(crate) fn run_features(args: FeaturesArgs) -> Result<()> {
    // Refuse an output that cannot be written now, not after the rounds.
    plume_host::fs::check_output(&args.output.out)?;
    let case = *args.case.case();
    let base = PolicySpec::Heuristic(args.base);
    let out_i8 = args.output.out_i8();
    let evaluator = args.output.evaluator(&args.case);
    let plan = features::Plan {
        start: match args.start {
            FeatureStart::Heuristic => features::Start::Heuristic,
            FeatureStart::Measured => features::Start::Measured,
        },
        hidden: args.hidden.clone(),
        rounds: usize::try_from(args.rounds)?,
        collection: args.collection.collection()?,
        measured_steps: args.measured_steps,
        successors: args.successors,
        sweeps: args.sweeps,
        evaluate_policy: args.evaluate_policy,
        sweep_steps: args.sweep_steps,
        minibatch: usize::try_from(args.minibatch)?,
        learning_rate: args.learning_rate,
    };
    let pool = plume_trainer::thread_pool(args.output.threads)?;
    let start = std::time::Instant::now();
    let outcome = pool.install(|| {
        features::iterate(&case, base, &plan, &evaluator, |round, best| {
            let e = round.evaluation;
            eprintln!(
                "round {} (along {}: {} searches, Mean T {:.3} on them; {} beliefs, {} measured; \
                 Bellman loss {:.3} -> {:.3}, mean target {:.2}): Mean T {:.3} ± {:.3}, \
                 P(failure) {:.2e}{} [{:.0} s]",
                round.round,
                round.collected_along,
                round.collected.episodes,
                round.collected.mean_t,
                round.beliefs,
                round.measured,
                round.sweep_loss.first().copied().unwrap_or(f64::NAN),
                round.sweep_loss.last().copied().unwrap_or(f64::NAN),
                round.mean_target,
                e.mean_t,
                e.mean_t_stderr,
                e.p_fail,
                if round.kept { ", kept" } else { "" },
                round.seconds
            );
            // The best network is on disk as the run goes.
            if let Some(net) = best {
                write_file(
                    &args.output.out,
                    &features::policy_file(&case, features::SET, net, WeightType::F32)?,
                )?;
            }
            Ok(())
        })
    })?;
    args.output.report_base(args.base, &outcome.base);
    let training_s = start.elapsed().as_secs_f64();
    let beats_base = outcome.beats_base();
    let Some((round, net)) = outcome.best else {
        bail!("no round was run");
    };
    let f32_bytes = features::policy_file(&case, features::SET, &net, WeightType::F32)?;
    let i8_bytes = features::policy_file(&case, features::SET, &net, WeightType::I8)?;
    let i8_eval =
        args.output
            .write_outputs(&args.case, &f32_bytes, &i8_bytes, WeightType::F32, &pool)?;
    let summary = serde_json::json!({
        "case": args.case.name(),
        "base": args.base.name(),
        "base_evaluation": outcome.base,
        "features": features::SET.name(),
        "standardisation": outcome.standardisation,
        "rounds": outcome.rounds,
        "seed": args.collection.seed,
        "eval_episodes": args.output.eval_episodes,
        "eval_seed": args.output.eval_seed,
        "eval_mode": args.output.eval_mode,
        "training_s": training_s,
        "beats_base": beats_base,
        "best_round": round,
        "parameters": net.parameters(),
        "f32": {"file": args.output.out, "bytes": f32_bytes.len(),
                "evaluation": outcome.rounds[round].evaluation},
        "i8": {"file": out_i8, "bytes": i8_bytes.len(), "evaluation": i8_eval},
    });
    let summary_path = args.output.out.with_extension("json");
    write_file(&summary_path, format!("{summary:#}\n").as_bytes())?;
    eprintln!(
        "best: round {round} ({} {}), {} parameters; i8 copy Mean T {:.3} ± {:.3}, P(failure) {:.2e}; \
         {training_s:.0} s; wrote {}, {}, {}",
        if beats_base {
            "better than"
        } else {
            "not better than"
        },
        args.base,
        net.parameters(),
        i8_eval.mean_t,
        i8_eval.mean_t_stderr,
        i8_eval.p_fail,
        args.output.out.display(),
        out_i8.display(),
        summary_path.display()
    );
    Ok(())
}
