//! `plume train dqn`: a value network by model-based DQN, with checkpoints and budgets.

use std::path::Path;

use anyhow::{Context, Result, bail};
use plume_runtime::file::WeightType;
use plume_trainer::dqn::{
    self,
    lookahead::Lookahead,
    train::{Hyperparameters, Schedule, Smoothing, Trainer},
};
use plume_trainer::eval::Mode;
use plume_trainer::eval::selection::FileEvaluator;

use crate::cli::*;
use crate::{i8_path, read_value_network, write_file};

/// The hyperparameters of a new DQN run: the paper's for the case, overridden by the flags.
fn dqn_hyperparameters(args: &DqnArgs) -> Hyperparameters {
    let mut h = Hyperparameters::paper(&args.case);
    if let Some(hidden) = &args.hidden {
        h.hidden.clone_from(hidden);
    }
    h.seed = args.seed.unwrap_or(h.seed);
    h.learning_rate = args.learning_rate.unwrap_or(h.learning_rate);
    h.minibatch = args.minibatch.unwrap_or(h.minibatch);
    h.gd_steps = args.gd_steps.unwrap_or(h.gd_steps);
    h.transitions = args.transitions.unwrap_or(h.transitions);
    h.memory = args.memory.unwrap_or(h.memory);
    h.target_sync = args.target_sync.unwrap_or(h.target_sync);
    h.epsilon_decay = args.epsilon_decay.unwrap_or(h.epsilon_decay);
    h.epsilon_init = args.epsilon_init.unwrap_or(h.epsilon_init);
    h.epsilon_floor = args.epsilon_floor.unwrap_or(h.epsilon_floor);
    h
}

/// The learning-rate schedule and weight averaging of a new run, for its `learning_rate`.
fn dqn_smoothing(args: &DqnArgs, learning_rate: f32) -> Smoothing {
    Smoothing {
        learning_rate_decay: args.learning_rate_decay,
        // Meaningless without a decay: 0 there, so that OUT.json does not show one.
        learning_rate_floor: match args.learning_rate_decay {
            Some(_) => args.learning_rate_floor.unwrap_or(learning_rate / 10.0),
            None => 0.0,
        },
        average_over: args.average_over,
    }
}

pub(crate) fn run_dqn(args: DqnArgs) -> Result<()> {
    // Refuse an output that cannot be written now, not after hours of training.
    plume_host::fs::check_output(&args.out)?;
    let case = *args.case.case();
    let mut trainer = match &args.resume {
        Some(dir) => {
            let overridden = args.seed.is_some()
                || args.learning_rate.is_some()
                || args.minibatch.is_some()
                || args.gd_steps.is_some()
                || args.transitions.is_some()
                || args.memory.is_some()
                || args.target_sync.is_some()
                || args.epsilon_decay.is_some()
                || args.epsilon_init.is_some()
                || args.epsilon_floor.is_some()
                || args.learning_rate_decay.is_some()
                || args.average_over.is_some();
            if overridden {
                bail!("--resume continues with the checkpoint's hyperparameters; drop the others");
            }
            let trainer = Trainer::load(dir, &case)?;
            if trainer.case_name() != args.case.name() {
                bail!(
                    "{} holds a run on {}, not {}",
                    dir.display(),
                    trainer.case_name(),
                    args.case
                );
            }
            trainer
        }
        None => match &args.init {
            Some(path) => {
                let net = read_value_network(path, &args.case)?;
                let mut hyper = dqn_hyperparameters(&args);
                hyper.hidden = net.widths()[1..net.widths().len() - 1].to_vec();
                let smoothing = dqn_smoothing(&args, hyper.learning_rate);
                Trainer::starting_from(&args.case, hyper, net)?.smoothed(smoothing)?
            }
            None => {
                let hyper = dqn_hyperparameters(&args);
                let smoothing = dqn_smoothing(&args, hyper.learning_rate);
                Trainer::new(&args.case, hyper)?.smoothed(smoothing)?
            }
        },
    };
    let checkpoint_dir = args.checkpoint_dir.clone().or_else(|| args.resume.clone());
    if args.compact_checkpoint && checkpoint_dir.is_none() {
        bail!("--compact-checkpoint needs --checkpoint-dir (or --resume)");
    }
    let out_i8 = i8_path(&args.out, args.out_i8.as_ref());
    let (log_path, plot_path) = args.report.paths(&args.out);
    let evaluator = FileEvaluator {
        case: args.case.clone(),
        episodes: args.eval_episodes,
        seed: args.eval_seed,
        mode: Mode::Marginal,
        t_max: args.eval_t_max,
        threads: args.threads,
    };
    let tables = plume_host::policy::Tables::<f64>::new(&case)?;
    let look = Lookahead::new(case, tables.likelihood());
    let budget = match args.max_minutes {
        Some(m) if m.is_finite() && m > 0.0 => Some(std::time::Duration::from_secs_f64(m * 60.0)),
        Some(m) => bail!("--max-minutes must be positive, not {m}"),
        None => None,
    };
    let schedule = Schedule {
        iterations: args.iterations,
        eval_every: args.eval_every,
        progress: !args.report.quiet,
        budget,
    };
    let save = |t: &Trainer, dir: &Path| {
        if args.compact_checkpoint {
            t.compact().save(dir)
        } else {
            t.save(dir)
        }
    };
    let pool = plume_trainer::thread_pool(args.threads)?;
    let start = std::time::Instant::now();
    pool.install(|| {
        dqn::train::train(&mut trainer, &look, &evaluator, &schedule, |t, improved| {
            // The best network and the run so far are on disk at every evaluation, so an
            // interrupted run loses at most `eval_every` iterations.
            if improved && let Some(best) = t.best() {
                let bytes = Trainer::policy_file(&best.net, &case, WeightType::F32)?;
                write_file(&args.out, &bytes)?;
            }
            if let Some(dir) = &checkpoint_dir {
                save(t, dir)?;
            }
            dqn::train::write_log(&log_path, t.records())
        })
    })?;
    if trainer.iteration() >= args.iterations
        && let Some(dir) = &checkpoint_dir
    {
        // Also when nothing was left to train: --compact-checkpoint rewrites a full one.
        save(&trainer, dir)?;
    }
    if trainer.iteration() < args.iterations {
        eprintln!(
            "stopped at iteration {} of {} (--max-minutes); go on with --resume",
            trainer.iteration(),
            args.iterations
        );
    }
    dqn::train::plot_curve(
        &plot_path,
        args.case.name(),
        trainer.records(),
        args.eval_episodes,
    )
    .with_context(|| format!("writing {}", plot_path.display()))?;
    let Some(best) = trainer.best() else {
        bail!("no network was evaluated; nothing written");
    };
    let f32_bytes = Trainer::policy_file(&best.net, &case, WeightType::F32)?;
    write_file(&args.out, &f32_bytes)?;
    let i8_bytes = Trainer::policy_file(&best.net, &case, WeightType::I8)?;
    let i8_eval = pool.install(|| evaluator.evaluate(&i8_bytes, "dqn i8"))?;
    write_file(&out_i8, &i8_bytes)?;
    let training_s = trainer.records().last().map_or(0.0, |r| r.elapsed_s);
    let summary = serde_json::json!({
        "case": args.case.name(),
        "widths": best.net.widths(),
        "parameters": best.net.parameters(),
        "hyperparameters": trainer.hyperparameters(),
        "smoothing": trainer.smoothing(),
        "iterations": trainer.iteration(),
        "best_iteration": best.iteration,
        "training_s": training_s,
        "eval_episodes": args.eval_episodes,
        "eval_seed": args.eval_seed,
        "eval_t_max": args.eval_t_max,
        "f32": {"file": args.out, "bytes": f32_bytes.len(), "evaluation": best.evaluation},
        "i8": {"file": out_i8, "bytes": i8_bytes.len(), "evaluation": i8_eval},
    });
    let summary_path = args.out.with_extension("json");
    write_file(&summary_path, format!("{summary:#}\n").as_bytes())?;
    eprintln!(
        "{} iterations ({:.0} s of training, {:.0} s this session); best at iteration {}",
        trainer.iteration(),
        training_s,
        start.elapsed().as_secs_f64(),
        best.iteration
    );
    for (name, bytes, e) in [
        ("f32", f32_bytes.len(), best.evaluation),
        ("i8", i8_bytes.len(), i8_eval),
    ] {
        eprintln!(
            "{name}: {} parameters, {bytes} bytes, Mean T {:.3} ± {:.3}, P(failure) {:.2e} ({} episodes, seed {})",
            best.net.parameters(),
            e.mean_t,
            e.mean_t_stderr,
            e.p_fail,
            args.eval_episodes,
            args.eval_seed
        );
    }
    eprintln!(
        "wrote {}, {}, {}, {}, {}",
        args.out.display(),
        out_i8.display(),
        summary_path.display(),
        log_path.display(),
        plot_path.display()
    );
    Ok(())
}
