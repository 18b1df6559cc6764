//! Perseus and pruning on the 7x7 test case: backups, stages, the solve, pruned files.

use plume_host::case::GivenCase;
use plume_host::policy::{LoadedFile, PolicySpec};
use plume_runtime::case::NamedCase;
use plume_runtime::file::PolicyFile;
use plume_trainer::eval::{self, EvalConfig, Mode, Precision};
use plume_trainer::pbvi::beliefs::{self, BeliefSet, Collection};
use plume_trainer::pbvi::perseus::{
    BackupOrder, SubspaceBeliefs, ValueFunction, backup_all, backup_vector, keep_most_used, stage,
};
use plume_trainer::pbvi::prune::greedy_coverage;
use plume_trainer::pbvi::solve::{
    PerseusConfig, StageResampling, Start, StopReason, Subspace, solve,
};
use plume_trainer::pbvi::{AlphaSet, Basis, RelativeModel};

fn tiny_beliefs(count: usize, seed: u64) -> (RelativeModel, BeliefSet) {
    let case = NamedCase::Isotropic7x7.case();
    let model = RelativeModel::new(&case, 0.95, 0.5).unwrap();
    let set = beliefs::collect(
        &case,
        &Collection {
            beliefs: count,
            policy: PolicySpec::from_name("infotaxis").unwrap(),
            epsilon: 0.2,
            keep: 1.0,
            seed,
            mode: Mode::Physical,
        },
    )
    .unwrap();
    (model, set)
}

fn evaluate(set: &AlphaSet, episodes: u64) -> (f64, f64) {
    let case = NamedCase::Isotropic7x7.case();
    evaluate_file(&set.to_file(&case, false).unwrap(), episodes)
}

fn evaluate_file(bytes: &[u8], episodes: u64) -> (f64, f64) {
    let case = NamedCase::Isotropic7x7.case();
    let loaded = LoadedFile::new(bytes, "test".into(), &case).unwrap();
    let report = eval::evaluate(&EvalConfig {
        case: GivenCase::named(NamedCase::Isotropic7x7),
        policy: PolicySpec::File(&loaded),
        compare: None,
        episodes,
        seed: 7,
        mode: Mode::Marginal,
        precision: Precision::F64,
        threads: None,
        progress: false,
    })
    .unwrap();
    (report.summary.mean_t, report.summary.p_fail)
}

#[test]
fn a_backup_vector_has_the_backed_up_value() {
    let (model, beliefs) = tiny_beliefs(200, 1);
    let mut current = ValueFunction::lower_bound(&model, &beliefs);
    for _ in 0..4 {
        current = stage(&model, &current, &beliefs, BackupOrder::BellmanError, None).0;
    }
    let backups = backup_all(&model, &current.set, &beliefs);
    let mut vector = vec![0.0; model.states()];
    for (i, backup) in backups.iter().enumerate() {
        backup_vector(&model, &current.set, backup, &mut vector);
        let value: f32 = vector.iter().zip(beliefs.row(i)).map(|(a, b)| a * b).sum();
        assert!(
            (value - backup.value).abs() <= 1e-4 * backup.value.abs().max(1.0),
            "belief {i}: vector gives {value}, backup says {}",
            backup.value
        );
        assert_eq!(vector[model.centre()], 0.0);
    }
}

#[test]
fn stages_never_lower_a_belief_value_and_the_bellman_error_falls() {
    let (model, beliefs) = tiny_beliefs(400, 2);
    for order in [BackupOrder::BellmanError, BackupOrder::Random { seed: 5 }] {
        let mut current = ValueFunction::lower_bound(&model, &beliefs);
        let mut errors = Vec::new();
        for number in 0..40 {
            let (next, stats) = stage(&model, &current, &beliefs, order, None);
            for (i, (&new, &old)) in next.values.iter().zip(&current.values).enumerate() {
                assert!(
                    new >= old - 1e-5 * old.abs().max(1.0),
                    "{order:?}, stage {number}: belief {i} fell from {old} to {new}"
                );
            }
            // The values kept are those of the set kept.
            let (recomputed, _) = next.set.values(&beliefs);
            for (&kept, &fresh) in next.values.iter().zip(&recomputed) {
                assert!((kept - fresh).abs() <= 1e-4 * fresh.abs().max(1.0));
            }
            assert!(stats.vectors <= beliefs.len() && stats.backed_up <= stats.vectors);
            errors.push(stats.max_bellman_error);
            current = next;
        }
        // Value iteration contracts by gamma = 0.95 per stage at best; after 40 stages the
        // error is a small fraction of the first one (with a random order, the largest over
        // the beliefs each stage backed up, a sample).
        assert!(
            errors[39] < 0.05 * errors[0],
            "{order:?}: Bellman error {} after 40 stages, {} at the first",
            errors[39],
            errors[0]
        );
    }
}

#[test]
fn the_blind_start_is_tighter_and_stages_from_it_only_lift_values() {
    let (model, beliefs) = tiny_beliefs(400, 6);
    let worst = ValueFunction::start(&model, &beliefs, Start::Worst);
    let mut blind = ValueFunction::start(&model, &beliefs, Start::Blind);
    assert_eq!(blind.set.len(), 4);
    for (&b, &w) in blind.values.iter().zip(&worst.values) {
        assert!(
            b > w,
            "a blind policy is worth more than the worst reward forever"
        );
    }
    for number in 0..10 {
        let (next, _) = stage(
            &model,
            &blind,
            &beliefs,
            BackupOrder::Random { seed: 3 },
            None,
        );
        for (i, (&new, &old)) in next.values.iter().zip(&blind.values).enumerate() {
            assert!(
                new >= old - 1e-5 * old.abs().max(1.0),
                "stage {number}: belief {i} fell from {old} to {new}"
            );
        }
        blind = next;
    }
}

#[test]
fn a_random_order_depends_on_its_seed_only() {
    let (model, beliefs) = tiny_beliefs(400, 4);
    let run = |order| {
        let mut current = ValueFunction::lower_bound(&model, &beliefs);
        for _ in 0..12 {
            current = stage(&model, &current, &beliefs, order, None).0;
        }
        current
    };
    let (a, again, other) = (
        run(BackupOrder::Random { seed: 1 }),
        run(BackupOrder::Random { seed: 1 }),
        run(BackupOrder::Random { seed: 2 }),
    );
    assert_eq!(a.values, again.values);
    assert_eq!(a.set.len(), again.set.len());
    assert_ne!(a.values, other.values, "another seed, another order");
    // Both orders lift the beliefs from the same lower bound. Per stage a random order lifts
    // them less here (5.7 against 19.1 in mean value after 12 stages): on 400 beliefs of a
    // 7x7 grid one vector covers many beliefs by barely more than their old value. On
    // windy-rare's 10,000 it lifted them as much (plume train perseus --backup-order, the
    // README), at 2.5 times less time per stage.
    let ranked = run(BackupOrder::BellmanError);
    let mean = |v: &ValueFunction| v.values.iter().map(|&x| f64::from(x)).sum::<f64>() / 400.0;
    let start = mean(&ValueFunction::lower_bound(&model, &beliefs));
    let (gain_random, gain_ranked) = (mean(&a) - start, mean(&ranked) - start);
    assert!(
        gain_random > 0.2 * gain_ranked && gain_random <= gain_ranked,
        "mean value gained: random {gain_random}, by Bellman error {gain_ranked}"
    );
}

#[test]
fn the_solve_beats_infotaxis_on_the_tiny_case_and_writes_a_loadable_file() {
    let config = PerseusConfig {
        case: GivenCase::named(NamedCase::Isotropic7x7),
        gamma: 0.95,
        shaping: 0.5,
        collection: Collection {
            beliefs: 1000,
            policy: PolicySpec::from_name("infotaxis").unwrap(),
            epsilon: 0.1,
            keep: 1.0,
            seed: 0,
            mode: Mode::Physical,
        },
        stages: 40,
        patience: 100,
        eval_every: 10,
        eval_episodes: 500,
        eval_seed: 1,
        eval_mode: Mode::Marginal,
        eval_t_max: None,
        max_vectors: None,
        cut_to_budget: false,
        lookahead: false,
        tolerance: 0.0,
        order: BackupOrder::BellmanError,
        start: Start::Worst,
        resampling: None,
        subspace: None,
        threads: None,
        progress: false,
    };
    let mut seen = Vec::new();
    let mut bests = 0;
    let run = solve(&config, |r, best| {
        seen.push(r.stage);
        bests += usize::from(best.is_some_and(|f| f.best));
    })
    .unwrap();
    assert!(bests >= 1);
    assert_eq!(seen, (1..=40).collect::<Vec<_>>());
    assert_eq!(run.stop, StopReason::Stages);
    let (_, set, _) = run.best.clone().expect("four stages were evaluated");
    // Infotaxis: Mean T 10.26 (plume eval --case isotropic-7x7 --policy infotaxis
    // --episodes 5000); the solved policy is about 0.35 shorter there. 3000 episodes give a
    // standard error near 0.08.
    let (mean_t, p_fail) = evaluate(&set, 3000);
    let infotaxis = eval::evaluate(&EvalConfig {
        case: GivenCase::named(NamedCase::Isotropic7x7),
        policy: PolicySpec::from_name("infotaxis").unwrap(),
        compare: None,
        episodes: 3000,
        seed: 7,
        mode: Mode::Marginal,
        precision: Precision::F64,
        threads: None,
        progress: false,
    })
    .unwrap();
    assert!(
        mean_t < infotaxis.summary.mean_t,
        "Perseus {mean_t} vs infotaxis {}",
        infotaxis.summary.mean_t
    );
    assert!(p_fail < 5e-3, "P(failure) {p_fail}");

    // A capped physical evaluation (the cheap one for long cases) counts every search still
    // going at the cap as a failure, and times only those that end before it.
    let capped = PerseusConfig {
        eval_mode: Mode::Physical,
        eval_t_max: Some(3),
        ..config.clone()
    }
    .evaluator()
    .evaluate(&set, "capped")
    .unwrap();
    assert!(capped.mean_t <= 3.0, "{capped:?}");
    assert!(capped.p_fail > 0.5 && capped.p_fail < 1.0, "{capped:?}");

    // Two variants solve it as well: the original Perseus's random order, and beliefs
    // resampled along the solve's own policy after stages 10, 20 and 30 (not after the last),
    // which join the set.
    let solves_it = |label: &str, variant: PerseusConfig<'_>| {
        let run = solve(
            &PerseusConfig {
                eval_every: 40,
                ..variant
            },
            |_, _| {},
        )
        .unwrap();
        let (_, set, _) = run.best.clone().expect("the last stage is evaluated");
        let (mean_t, p_fail) = evaluate(&set, 3000);
        assert!(
            mean_t < infotaxis.summary.mean_t && p_fail < 5e-3,
            "{label}: Perseus {mean_t} (P(failure) {p_fail}) vs infotaxis {}",
            infotaxis.summary.mean_t
        );
        run
    };
    solves_it(
        "random order",
        PerseusConfig {
            order: BackupOrder::Random { seed: 0 },
            ..config.clone()
        },
    );
    solves_it(
        "blind start",
        PerseusConfig {
            start: Start::Blind,
            ..config.clone()
        },
    );
    let resampled = solves_it(
        "resampled",
        PerseusConfig {
            resampling: Some(StageResampling {
                every: 10,
                beliefs: 200,
            }),
            ..config.clone()
        },
    );
    let sizes: Vec<usize> = resampled.records.iter().map(|r| r.beliefs).collect();
    assert_eq!(sizes[..9], [1000; 9]);
    assert_eq!(sizes[9..19], [1200; 10]);
    assert_eq!(sizes[19..29], [1400; 10]);
    assert_eq!(sizes[29..], [1600; 11]);
    assert_eq!(resampled.beliefs, 1600);

    // In a subspace of rank 24 around the solved set (of 169 relative states): the file is
    // in low rank, as evaluated, and its policy still beats infotaxis.
    let in_subspace = solve(
        &PerseusConfig {
            subspace: Some(Subspace {
                reference: &set,
                rank: 24,
            }),
            eval_every: 40,
            ..config.clone()
        },
        |_, _| {},
    )
    .unwrap();
    assert_eq!(in_subspace.rank, Some(24));
    let bytes = in_subspace
        .best_file
        .clone()
        .expect("the last stage is evaluated");
    let file = PolicyFile::parse(&bytes).unwrap();
    let view = file.alpha_vectors().unwrap();
    let (_, solved, _) = in_subspace.best.clone().unwrap();
    assert_eq!((view.rank(), view.count()), (24, solved.len()));
    let (mean_t, p_fail) = evaluate_file(&bytes, 3000);
    assert!(
        mean_t < infotaxis.summary.mean_t && p_fail < 5e-3,
        "rank 24: Perseus {mean_t} (P(failure) {p_fail}) vs infotaxis {}",
        infotaxis.summary.mean_t
    );

    // The budgeted solve ("Sarsop-Light") stops before its set outgrows the budget.
    let budgeted = solve(
        &PerseusConfig {
            max_vectors: Some(30),
            eval_every: 1,
            ..config.clone()
        },
        |_, _| {},
    )
    .unwrap();
    assert_eq!(budgeted.stop, StopReason::Budget);
    let stopped_after = budgeted.records.len();
    let (_, small, _) = budgeted.best.unwrap();
    assert!(!small.is_empty() && small.len() <= 30);

    // Cutting to the budget instead goes on through every stage, never above the budget.
    let cut = solve(
        &PerseusConfig {
            max_vectors: Some(30),
            cut_to_budget: true,
            eval_every: 1,
            ..config.clone()
        },
        |_, _| {},
    )
    .unwrap();
    assert_eq!(cut.stop, StopReason::Stages);
    assert!(cut.records.len() > stopped_after);
    assert!(cut.records.iter().all(|r| r.stats.vectors <= 30));
    assert_eq!(cut.records.last().unwrap().stats.vectors, 30);
    let (_, kept, _) = cut.best.unwrap();
    assert!(kept.len() <= 30);
}

#[test]
fn a_cut_keeps_the_vectors_best_on_the_most_beliefs_and_values_them_again() {
    let (model, beliefs) = tiny_beliefs(300, 6);
    let mut dense = ValueFunction::blind(&model, &beliefs);
    for _ in 0..6 {
        dense = stage(&model, &dense, &beliefs, BackupOrder::BellmanError, None).0;
    }
    let count = dense.set.len();
    assert!(count > 12, "{count} vectors");
    let mut uses = vec![0usize; count];
    for &b in &dense.best {
        uses[b as usize] += 1;
    }
    let cap = count / 2;
    let cut = keep_most_used(dense.clone(), &beliefs, None, cap);
    assert_eq!(cut.set.len(), cap);
    // The kept vectors, in their order, are the most used ones: none cut is used more than
    // any kept.
    let kept: Vec<usize> = (0..count)
        .filter(|&k| (0..cap).any(|j| cut.set.vector(j) == dense.set.vector(k)))
        .collect();
    assert_eq!(kept.len(), cap);
    let least_kept = kept.iter().map(|&k| uses[k]).min().unwrap();
    let most_cut = (0..count)
        .filter(|k| !kept.contains(k))
        .map(|k| uses[k])
        .max()
        .unwrap();
    assert!(
        least_kept >= most_cut,
        "kept {least_kept} uses, cut {most_cut}"
    );
    // Valued again: exactly the kept set's own values, and none above the uncut ones.
    let (values, best) = cut.set.values(&beliefs);
    assert_eq!((&cut.values, &cut.best), (&values, &best));
    assert!(cut.values.iter().zip(&dense.values).all(|(c, d)| c <= d));
    assert!(cut.values.iter().zip(&dense.values).any(|(c, d)| c < d));
    // A set within the cap is left as it is.
    let whole = keep_most_used(dense.clone(), &beliefs, None, count);
    assert_eq!(whole.set.vectors(), dense.set.vectors());

    // In a subspace the values come from coordinates: the same within rounding.
    let start = ValueFunction::blind(&model, &beliefs);
    let fixed: Vec<Vec<f32>> = (0..4).map(|k| start.set.vector(k).to_vec()).collect();
    let basis = Basis::around(&fixed, &dense.set, 12).unwrap();
    let coordinates = SubspaceBeliefs::new(&basis, &beliefs);
    let mut current = start;
    for number in 0..6 {
        current = stage(
            &model,
            &current,
            &beliefs,
            BackupOrder::Random { seed: number },
            Some(&coordinates),
        )
        .0;
    }
    let cap = current.set.len() / 2;
    let cut = keep_most_used(current, &beliefs, Some(&coordinates), cap);
    assert_eq!(cut.set.len(), cap);
    let (values, _) = cut.set.values(&beliefs);
    for (c, v) in cut.values.iter().zip(&values) {
        assert!((c - v).abs() <= 1e-4 * v.abs().max(1.0), "{c} against {v}");
    }
}

/// 300 beliefs of the 7x7 case, a reference of six dense stages from the blind vectors, the
/// blind start, and the rank-10 subspace around the reference that holds the start.
fn subspace_of_the_tiny_case() -> (
    RelativeModel,
    BeliefSet,
    ValueFunction,
    ValueFunction,
    Basis,
) {
    let (model, beliefs) = tiny_beliefs(300, 5);
    let mut dense = ValueFunction::blind(&model, &beliefs);
    for _ in 0..6 {
        dense = stage(&model, &dense, &beliefs, BackupOrder::BellmanError, None).0;
    }
    let start = ValueFunction::blind(&model, &beliefs);
    let fixed: Vec<Vec<f32>> = (0..4).map(|k| start.set.vector(k).to_vec()).collect();
    let basis = Basis::around(&fixed, &dense.set, 10).unwrap();
    (model, beliefs, dense, start, basis)
}

#[test]
fn stages_in_a_subspace_keep_every_vector_in_it_and_lose_no_value() {
    let (model, beliefs, dense, start, basis) = subspace_of_the_tiny_case();
    assert_eq!(basis.rank(), 10);
    let coordinates = SubspaceBeliefs::new(&basis, &beliefs);
    // Valued from the coordinates, as the solve does, so that a kept vector keeps its value.
    let mut current = ValueFunction::valued(start.set, &beliefs, Some(&coordinates));
    for number in 0..8 {
        let (next, _) = stage(
            &model,
            &current,
            &beliefs,
            BackupOrder::Random { seed: number },
            Some(&coordinates),
        );
        for (b, (&new, &old)) in next.values.iter().zip(&current.values).enumerate() {
            // Within the rounding of values from coordinates: a belief whose old vector is
            // kept is not backed up again, and that vector's value, from coordinates computed
            // in another batch, can differ by 1e-5 (sums of large entries of both signs).
            assert!(
                new >= old - 1e-4 * old.abs().max(1.0),
                "stage {number}, belief {b}: {old} -> {new}"
            );
        }
        for k in 0..next.set.len() {
            let mut projected = next.set.vector(k).to_vec();
            basis.project(&mut projected);
            for (p, v) in projected.iter().zip(next.set.vector(k)) {
                assert!(
                    (p - v).abs() <= 1e-4 * v.abs().max(1.0),
                    "vector {k}: {v} -> {p}"
                );
            }
        }
        current = next;
    }
    // In the whole space (rank 169: every direction) a stage is the dense stage, computed
    // through coordinates: the same values within rounding.
    let s = model.states();
    let unit: Vec<Vec<f32>> = (0..s)
        .map(|i| (0..s).map(|j| f32::from(u8::from(i == j))).collect())
        .collect();
    let everything = Basis::spanning(s, [], unit.iter().map(Vec::as_slice), s).unwrap();
    assert_eq!(everything.rank(), model.states());
    for order in [BackupOrder::BellmanError, BackupOrder::Random { seed: 2 }] {
        let (plain, _) = stage(&model, &dense, &beliefs, order, None);
        let coordinates = SubspaceBeliefs::new(&everything, &beliefs);
        let (through, _) = stage(&model, &dense, &beliefs, order, Some(&coordinates));
        for (b, (&p, &t)) in plain.values.iter().zip(&through.values).enumerate() {
            assert!(
                (p - t).abs() <= 1e-3 * p.abs().max(1.0),
                "{order:?}, belief {b}: {p} dense, {t} in coordinates"
            );
        }
    }

    // The values rose, if less than the dense stages': the subspace holds part of them.
    let mean = |v: &ValueFunction| v.values.iter().map(|&x| f64::from(x)).sum::<f64>() / 300.0;
    let blind = mean(&ValueFunction::blind(&model, &beliefs));
    assert!(
        mean(&current) > blind + 0.1,
        "{} vs {blind}",
        mean(&current)
    );
}

#[test]
fn pruning_keeps_every_belief_best_value_when_the_budget_allows() {
    let (model, beliefs) = tiny_beliefs(300, 3);
    let mut current = ValueFunction::lower_bound(&model, &beliefs);
    for _ in 0..15 {
        current = stage(&model, &current, &beliefs, BackupOrder::BellmanError, None).0;
    }
    let full = &current.set;
    let (full_values, best) = full.values(&beliefs);
    let mut distinct = best.clone();
    distinct.sort_unstable();
    distinct.dedup();
    let pruned = greedy_coverage(full, &beliefs, full.len());
    assert!(pruned.chosen.len() <= distinct.len());
    let kept = full.select(&pruned.chosen);
    let (kept_values, _) = kept.values(&beliefs);
    for (&k, &f) in kept_values.iter().zip(&full_values) {
        assert!(k >= f - 1e-6 * f.abs().max(1.0), "{k} < {f}");
    }
    assert!(pruned.mean_loss.abs() < 1e-5);
    // Coverage grows with every choice.
    assert!(pruned.coverage.windows(2).all(|w| w[1] > w[0]));

    // A tight budget loses value, but the pruned file still loads and searches.
    let small = full.select(&greedy_coverage(full, &beliefs, 5).chosen);
    assert_eq!(small.len(), 5);
    let case = NamedCase::Isotropic7x7.case();
    let bytes = small.to_file(&case, true).unwrap();
    let file = PolicyFile::parse(&bytes).unwrap();
    let (read, lookahead) = AlphaSet::from_file(&file).unwrap();
    assert!(lookahead);
    assert_eq!(read, small);
    let (mean_t, _) = evaluate(&small, 200);
    assert!(mean_t.is_finite() && mean_t > 0.0);
}

/// The numbers of a low-rank file's set: actions, basis rows, coefficients (as `f32`,
/// dequantized if the file is `i8`).
fn low_rank_numbers(bytes: &[u8]) -> (Vec<u8>, Vec<f32>, Vec<f32>) {
    let file = PolicyFile::parse(bytes).unwrap();
    let set = plume_trainer::io::policy_file::read_low_rank_alpha_vectors(&file).unwrap();
    (set.actions, set.basis, set.coefficients)
}

#[test]
fn an_i8_copy_of_a_low_rank_set_is_within_half_a_scale_and_decides_as_its_numbers() {
    use plume_runtime::file::LOW_RANK_BLOCK;
    use plume_trainer::io::policy_file::{
        write_low_rank_alpha_vectors, write_low_rank_alpha_vectors_i8,
    };
    let case = NamedCase::Isotropic7x7.case();
    let (model, beliefs) = tiny_beliefs(300, 3);
    let mut current = ValueFunction::lower_bound(&model, &beliefs);
    for _ in 0..15 {
        current = stage(&model, &current, &beliefs, BackupOrder::BellmanError, None).0;
    }
    let rank = 8;
    let low = plume_trainer::pbvi::LowRankSet::factor(&current.set, rank, None).unwrap();
    let f32_file = low.to_file(&case, false).unwrap();
    let (actions, basis, coefficients) = low_rank_numbers(&f32_file);
    let i8_file =
        write_low_rank_alpha_vectors_i8(&case, &actions, &basis, &coefficients, false).unwrap();
    assert_eq!(
        PolicyFile::parse(&i8_file)
            .unwrap()
            .header()
            .policy
            .kind_name(),
        "low-rank-alpha-vectors-i8"
    );
    assert!(i8_file.len() * 3 < f32_file.len());
    let (i8_actions, i8_basis, i8_coefficients) = low_rank_numbers(&i8_file);
    assert_eq!(i8_actions, actions);
    // Each number within half a step of its group: a block of a basis row, a column of the
    // coefficients.
    let len = case.grid().offsets();
    for (j, (row, i8_row)) in basis.chunks(len).zip(i8_basis.chunks(len)).enumerate() {
        for (block, i8_block) in row
            .chunks(LOW_RANK_BLOCK)
            .zip(i8_row.chunks(LOW_RANK_BLOCK))
        {
            let step = block.iter().fold(0.0f32, |m, v| m.max(v.abs())) / 127.0;
            for (v, q) in block.iter().zip(i8_block) {
                assert!(
                    (v - q).abs() <= 0.5 * step * 1.0001,
                    "basis {j}: {v} as {q}"
                );
            }
        }
    }
    let count = actions.len();
    for j in 0..rank {
        let column = |c: &[f32]| -> Vec<f32> { (0..count).map(|k| c[k * rank + j]).collect() };
        let (column, i8_column) = (column(&coefficients), column(&i8_coefficients));
        // 255 levels over the column's range, centred on its middle.
        let (low, high) = column
            .iter()
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(l, h), &v| {
                (l.min(v), h.max(v))
            });
        let step = (high - low) / 254.0;
        for (v, q) in column.iter().zip(&i8_column) {
            assert!(
                (v - q).abs() <= 0.5 * step * 1.0001,
                "column {j}: {v} as {q}"
            );
        }
    }
    // The runtime's integer arithmetic decides as the same numbers stored in f32 do (the
    // sums differ only in rounding), and the copy searches about as well as the set.
    let dequantized =
        write_low_rank_alpha_vectors(&case, &actions, &i8_basis, &i8_coefficients, false).unwrap();
    let (i8_t, i8_fail) = evaluate_file(&i8_file, 400);
    let (deq_t, deq_fail) = evaluate_file(&dequantized, 400);
    assert!(
        (i8_t - deq_t).abs() < 1e-6 && i8_fail == deq_fail,
        "{i8_t} against {deq_t}"
    );
    let (f32_t, _) = evaluate_file(&f32_file, 400);
    assert!(
        (i8_t - f32_t).abs() < 0.05 * f32_t,
        "{i8_t} against {f32_t}"
    );
    // A first column far from zero (as on `windy-rare`, 5,682 to 5,698): adding `C β_0` to
    // every vector adds `C p_0` to every value and changes no decision, and the copy keeps the
    // column's differences by its offset (at one scale from zero they would round to one
    // number).
    let lift = 1000.0 * (0..count).fold(0.0f32, |m, k| m.max(coefficients[k * rank].abs()));
    let mut lifted = coefficients.clone();
    for k in 0..count {
        lifted[k * rank] += lift;
    }
    let lifted_i8 =
        write_low_rank_alpha_vectors_i8(&case, &actions, &basis, &lifted, false).unwrap();
    let (lifted_t, _) = evaluate_file(&lifted_i8, 400);
    assert!(
        (lifted_t - f32_t).abs() < 0.05 * f32_t,
        "{lifted_t} against {f32_t}"
    );
}

#[test]
fn a_stage_keeps_an_old_vector_once_however_its_values_round() {
    // From the blind start valued densely, in a subspace, the new values come from
    // coordinates, an ulp or so apart: every belief that no backup lifts must not add a copy
    // of its old vector of its own (on `windy-rare`, beliefs along a solved policy's
    // searches made stage 1 thousands of copies of the four blind vectors), and a backup
    // that is an old vector bit for bit is not kept twice.
    let (model, beliefs, dense, start, basis) = subspace_of_the_tiny_case();
    let coordinates = SubspaceBeliefs::new(&basis, &beliefs);
    for (subspace, mut current) in [(None, dense.clone()), (Some(&coordinates), start)] {
        for number in 0..6 {
            let (next, stats) = stage(
                &model,
                &current,
                &beliefs,
                BackupOrder::Random { seed: number },
                subspace,
            );
            let mut seen = std::collections::HashSet::new();
            for k in 0..next.set.len() {
                let bits: Vec<u32> = next.set.vector(k).iter().map(|x| x.to_bits()).collect();
                assert!(
                    seen.insert((next.set.action(k), bits)),
                    "stage {number}: vector {k} of {} is a copy of an earlier one",
                    next.set.len()
                );
            }
            // Every vector is a backup or one old vector kept.
            assert!(next.set.len() <= stats.backed_up + current.set.len());
            current = next;
        }
    }
}
