//! `plume train api`: approximate policy iteration seeded by a heuristic's searches.

use anyhow::{Result, bail};
use plume_host::policy::PolicySpec;
use plume_runtime::file::WeightType;
use plume_trainer::dqn::train::Trainer;

use crate::cli::*;
use crate::{read_value_network, read_value_network_and_group, write_file};

pub(crate) fn run_api(args: ApiArgs) -> Result<()> {
    // Refuse an output that cannot be written now, not after the rounds.
    plume_host::fs::check_output(&args.output.out)?;
    use plume_trainer::dqn::api;
    let case = *args.case.case();
    // A teacher's searches replace the heuristic's, and its evaluation is the one to beat.
    let (base, base_name) = match &args.teacher {
        Some(path) => (
            PolicySpec::from_file(path, &case)?,
            format!("the teacher ({})", path.display()),
        ),
        None => (PolicySpec::Heuristic(args.base), args.base.to_string()),
    };
    let out_i8 = args.output.out_i8();
    let weights = if args.quantisation_aware {
        WeightType::I8
    } else {
        WeightType::F32
    };
    let evaluator = args.output.evaluator(&args.case);
    let plan = api::Plan {
        hidden: args.hidden.clone(),
        rounds: usize::try_from(args.rounds)?,
        collection: args.collection.collection()?,
        fit: api::Fit {
            measured_steps: args.measured_steps,
            bellman_steps: args.bellman_steps,
            target_sync: usize::try_from(args.target_sync)?,
            minibatch: args.minibatch,
            learning_rate: args.learning_rate,
            weights,
        },
        rollouts: args.rollouts,
        failure_searches: args.failure_searches,
        acceptable_p_fail: args.acceptable_failures,
        evaluate_base: !args.no_base_eval,
        init: match &args.init {
            Some(path) => Some(read_value_network(path, &args.case)?),
            None => None,
        },
        teacher: match &args.teacher {
            Some(path) => {
                let (net, group) = read_value_network_and_group(path, &args.case)?;
                Some(api::Teacher {
                    net,
                    group,
                    successors: args.successors,
                })
            }
            None => None,
        },
    };
    let pool = plume_trainer::thread_pool(args.output.threads)?;
    let start = std::time::Instant::now();
    let outcome = pool.install(|| {
        api::iterate(&case, base, &plan, &evaluator, |round, best| {
            let e = round.evaluation;
            eprintln!(
                "round {} (along {}: {} searches, Mean T {:.3} on them, {} mined failures, {} beliefs, \
                 {} measured{}{}): {}Mean T {:.3} ± {:.3}, P(failure) {:.2e}{} [{:.0} s]",
                round.round,
                round.collected_along,
                round.collected.episodes,
                round.collected.mean_t,
                round.collected.mined_failures,
                round.samples,
                round.measured,
                loss_span("loss", &round.losses.measured, 2),
                loss_span("Bellman", &round.losses.bellman, 3),
                if weights == WeightType::I8 { "i8 copy " } else { "" },
                e.mean_t,
                e.mean_t_stderr,
                e.p_fail,
                if round.kept { ", kept" } else { "" },
                round.seconds
            );
            // The best network is on disk as the run goes (with the copy it was selected as).
            if let Some(net) = best {
                let bytes = Trainer::policy_file(net, &case, WeightType::F32)?;
                write_file(&args.output.out, &bytes)?;
                if weights == WeightType::I8 {
                    let bytes = Trainer::policy_file(net, &case, WeightType::I8)?;
                    write_file(&out_i8, &bytes)?;
                }
            }
            Ok(())
        })
    })?;
    if let Some(base) = &outcome.base {
        args.output.report_base(&base_name, base);
    }
    let training_s = start.elapsed().as_secs_f64();
    let mut summary = serde_json::json!({
        "case": args.case.name(),
        "base": base_name,
        "base_evaluation": outcome.base,
        "rounds": outcome.rounds,
        "seed": args.collection.seed,
        "eval_episodes": args.output.eval_episodes,
        "eval_seed": args.output.eval_seed,
        "eval_mode": args.output.eval_mode,
        "training_s": training_s,
    });
    let summary_path = args.output.out.with_extension("json");
    let widths = outcome
        .best
        .as_ref()
        .map(|(_, n)| n.widths().to_vec())
        .unwrap_or_default();
    summary["widths"] = serde_json::json!(widths);
    let beats_base = outcome.beats_base();
    summary["beats_base"] = serde_json::json!(beats_base);
    summary["acceptable_p_fail"] = serde_json::json!(args.acceptable_failures);
    summary["failure_searches"] = serde_json::json!(args.failure_searches);
    let Some((round, net)) = outcome.best else {
        bail!("no round was run");
    };
    let f32_bytes = Trainer::policy_file(&net, &case, WeightType::F32)?;
    let i8_bytes = Trainer::policy_file(&net, &case, WeightType::I8)?;
    let selected = outcome.rounds[round].evaluation;
    // The rounds evaluated the copy they were fitted for; the other one is evaluated on the
    // same searches.
    let other_eval = args
        .output
        .write_outputs(&args.case, &f32_bytes, &i8_bytes, weights, &pool)?;
    let (f32_eval, i8_eval) = match weights {
        WeightType::F32 => (selected, other_eval),
        WeightType::I8 => (other_eval, selected),
    };
    summary["best_round"] = serde_json::json!(round);
    summary["parameters"] = serde_json::json!(net.parameters());
    summary["quantisation_aware"] = serde_json::json!(args.quantisation_aware);
    summary["f32"] = serde_json::json!({
        "file": args.output.out, "bytes": f32_bytes.len(),
        "evaluation": f32_eval,
    });
    summary["i8"] =
        serde_json::json!({"file": out_i8, "bytes": i8_bytes.len(), "evaluation": i8_eval});
    write_file(&summary_path, format!("{summary:#}\n").as_bytes())?;
    // The rounds' lines gave the selected copy's figures; this is the other's.
    let other = match weights {
        WeightType::F32 => ("i8 copy", i8_eval),
        WeightType::I8 => ("its f32 weights", f32_eval),
    };
    eprintln!(
        "best: round {round} ({} {}), {} parameters; {} Mean T {:.3} ± {:.3}, P(failure) {:.2e}; \
         {training_s:.0} s; wrote {}, {}, {}",
        match beats_base {
            Some(true) => "better than",
            Some(false) => "not better than",
            None => "not compared with",
        },
        base_name,
        net.parameters(),
        other.0,
        other.1.mean_t,
        other.1.mean_t_stderr,
        other.1.p_fail,
        args.output.out.display(),
        out_i8.display(),
        summary_path.display()
    );
    Ok(())
}

/// `, LABEL first -> last` of a round's losses, or nothing for a fit that took no steps.
fn loss_span(label: &str, losses: &[f64], digits: usize) -> String {
    match (losses.first(), losses.last()) {
        (Some(first), Some(last)) => format!(", {label} {first:.digits$} -> {last:.digits$}"),
        _ => String::new(),
    }
}
