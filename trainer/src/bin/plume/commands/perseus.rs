//! `plume train perseus`: an alpha-vector policy by point-based value iteration.

use std::io::Write;

use anyhow::{Context, Result, bail};
use plume_host::policy::PolicySpec;
use plume_trainer::pbvi::solve::{
    BackupOrder, PerseusConfig, StageResampling, Start, Subspace, stored_in_low_rank, write_log,
};
use plume_trainer::pbvi::{self, Collection, LowRankSet};

use crate::cli::*;
use crate::{alpha_set_in, parse_policy_file, write_file};

pub(crate) fn run_perseus(args: PerseusArgs) -> Result<()> {
    // Refuse an output that cannot be written now, not after the solve.
    plume_host::fs::check_output(&args.out)?;
    let case = *args.case.case();
    let reference = match &args.subspace_of {
        None => None,
        Some(path) => {
            let bytes = plume_host::fs::read_bounded(path)?;
            let file = parse_policy_file(path, &bytes)?;
            let (set, _) = alpha_set_in(path, &file)?;
            if file.case() != &case {
                bail!(
                    "{} is a policy of another case than {}",
                    path.display(),
                    args.case.name()
                );
            }
            Some(set)
        }
    };
    let collect_policy = match &args.collect_policy_file {
        Some(path) => PolicySpec::from_file(path, &case)?,
        None if args.collect_two_step => PolicySpec::Heuristic(args.collect_policy)
            .two_step()
            .context("--collect-two-step")?,
        None => PolicySpec::Heuristic(args.collect_policy),
    };
    let config = PerseusConfig {
        case: args.case.clone(),
        gamma: args.gamma,
        shaping: args.shaping,
        collection: Collection {
            beliefs: usize::try_from(args.beliefs)?,
            policy: collect_policy,
            epsilon: args.epsilon,
            keep: args.keep,
            seed: args.seed,
            mode: args.collect_mode,
        },
        stages: args.stages,
        patience: args.patience,
        eval_every: usize::try_from(args.eval_every)?,
        eval_episodes: args.eval_episodes,
        eval_seed: args.eval_seed,
        eval_mode: args.eval_mode,
        eval_t_max: args.eval_t_max,
        max_vectors: match (args.max_numbers, args.rank) {
            (Some(numbers), Some(rank)) => {
                let (rank, entries) = (usize::try_from(rank)?, case.grid().offsets());
                match LowRankSet::vectors_within(rank, entries, usize::try_from(numbers)?) {
                    0 => bail!(
                        "{numbers} numbers do not hold rank {rank} over {entries} entries with \
                         even one vector ({} numbers)",
                        rank * (entries + 1)
                    ),
                    vectors => Some(vectors),
                }
            }
            _ => args.max_vectors,
        },
        cut_to_budget: args.cut_to_budget,
        lookahead: args.lookahead,
        tolerance: args.tolerance,
        resampling: match args.resample_every {
            0 => None,
            every => Some(StageResampling {
                every,
                beliefs: usize::try_from(
                    args.resample_beliefs.unwrap_or((args.beliefs / 4).max(1)),
                )?,
            }),
        },
        order: match args.backup_order {
            BackupOrderArg::BellmanError => BackupOrder::BellmanError,
            BackupOrderArg::Random => BackupOrder::Random { seed: args.seed },
        },
        start: match args.start {
            StartArg::Worst => Start::Worst,
            StartArg::Blind => Start::Blind,
        },
        subspace: match (&reference, args.rank) {
            (Some(reference), Some(rank)) => Some(Subspace {
                reference,
                rank: usize::try_from(rank)?,
            }),
            _ => None,
        },
        threads: args.threads,
        progress: !args.report.quiet,
    };
    config.validate()?;
    let (log_path, plot_path) = args.report.paths(&args.out);
    let mut log = std::io::BufWriter::new(
        std::fs::File::create(&log_path)
            .with_context(|| format!("creating {}", log_path.display()))?,
    );
    if let Some(dir) = &args.save_stages {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let mut failure = None;
    let run = pbvi::solve::solve(&config, |record, file| {
        if failure.is_some() {
            return;
        }
        let logged = write_log(&mut log, record)
            .and_then(|()| Ok(log.flush()?))
            .with_context(|| format!("writing {}", log_path.display()));
        // The best policy so far is on disk at every moment, so an interrupted solve keeps it.
        let saved = file.filter(|f| f.best).map_or(Ok(()), |f| {
            write_file(&args.out, f.bytes).map_err(anyhow::Error::from)
        });
        let stage_saved = match (&args.save_stages, file) {
            (Some(dir), Some(f)) => {
                let path = dir.join(format!("stage-{:03}.plume", record.stage));
                write_file(&path, f.bytes).with_context(|| format!("writing {}", path.display()))
            }
            _ => Ok(()),
        };
        failure = logged.and(saved).and(stage_saved).err();
    })?;
    if let Some(e) = failure {
        return Err(e);
    }
    pbvi::solve::plot_run(&plot_path, &config, &run)
        .with_context(|| format!("writing {}", plot_path.display()))?;
    let Some((stage, set, evaluation)) = &run.best else {
        bail!(
            "no stage was evaluated before the solve stopped ({:?}); nothing written",
            run.stop
        );
    };
    let bytes = run.best_file.as_deref().expect("a best stage has its file");
    write_file(&args.out, bytes)?;
    eprintln!(
        "{} beliefs collected in {:.1} s; {} stages in {:.1} s (stopped: {:?})",
        run.beliefs,
        run.collection_s,
        run.records.len(),
        run.total_s,
        run.stop
    );
    let rank = match run.rank {
        Some(r) if stored_in_low_rank(set.len(), r) => format!(" in rank {r}"),
        Some(r) => format!(" (dense: fewer than the subspace's {r} directions)"),
        None => String::new(),
    };
    eprintln!(
        "best: stage {stage}, {} vectors{rank}, Mean T {:.3} ± {:.3}, P(failure) {:.2e} ({} episodes, seed {})",
        set.len(),
        evaluation.mean_t,
        evaluation.mean_t_stderr,
        evaluation.p_fail,
        args.eval_episodes,
        args.eval_seed
    );
    eprintln!(
        "wrote {} ({} bytes), {}, {}",
        args.out.display(),
        bytes.len(),
        log_path.display(),
        plot_path.display()
    );
    Ok(())
}
