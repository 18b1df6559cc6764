//! Approximate policy iteration on the small windy case: the measured steps to go are the
//! policy's own search times, and rounds on the network's own searches mend its failures.

use plume_host::case::GivenCase;
use plume_host::policy::{PolicySpec, Tables};
use plume_runtime::case::NamedCase;
use plume_runtime::file::WeightType;
use plume_runtime::policy::Heuristic;
use plume_runtime::prior::{InitialHits, initial_belief};
use plume_trainer::dqn::api::{self, Collection, Fit, Plan, collection_seed, failure_seed};
use plume_trainer::eval::episode::{self, Buffers, End, Mode, Setup};
use plume_trainer::eval::selection::FileEvaluator;

fn collection(mode: Mode, seed: u64) -> Collection {
    Collection {
        episodes: 1,
        keep: 1.0,
        min_p_not_found: 0.0,
        mode,
        seed,
    }
}

#[test]
fn measured_steps_to_go_are_the_policys_own_search_times() {
    let case = NamedCase::Windy21x11.case();
    let policy = PolicySpec::Heuristic(Heuristic::Infotaxis);
    let tables = Tables::<f64>::new(&case).unwrap();
    let initial_hits = InitialHits::of(&case);
    let mut buffers = Buffers::<f64>::new(&case, &policy, None);
    for round in 0..12 {
        for mode in [Mode::Marginal, Mode::Physical] {
            let (samples, collected) =
                api::collect(&case, policy, &collection(mode, 5), round).unwrap();
            // The same search, as the evaluator runs it.
            let setup = Setup {
                case: &case,
                lik: tables.likelihood(),
                initial_hits: &initial_hits,
                policy,
                compare: None,
                seed: collection_seed(5, round),
            };
            let outcome = episode::run(&setup, 0, mode, &mut buffers);
            assert_eq!(
                samples.len() as u32,
                outcome.steps,
                "one belief per decision"
            );
            assert_eq!(collected.visited, u64::from(outcome.steps));
            assert_eq!(samples.targets[0], outcome.t_mean as f32);
            assert!((collected.mean_t - outcome.t_mean).abs() < 1e-9);
            // Steps to go fall by at most one per step (by exactly one in a physical search),
            // and the last belief has one step left.
            for pair in samples.targets.windows(2) {
                let fall = pair[0] - pair[1];
                match mode {
                    Mode::Physical => assert_eq!(fall, 1.0),
                    Mode::Marginal => assert!(fall <= 1.0 + 1e-4, "{pair:?}"),
                }
            }
            assert_eq!(*samples.targets.last().unwrap(), 1.0);
            assert_eq!(samples.states[0].agent, case.start());
        }
    }
}

#[test]
fn a_search_started_from_b0_is_the_search_itself() {
    let case = NamedCase::Windy21x11.case();
    let policy = PolicySpec::Heuristic(Heuristic::SpaceAwareInfotaxis);
    let tables = Tables::<f64>::new(&case).unwrap();
    let lik = tables.likelihood();
    let initial_hits = InitialHits::of(&case);
    let setup = Setup {
        case: &case,
        lik,
        initial_hits: &initial_hits,
        policy,
        compare: None,
        seed: 9,
    };
    let mut buffers = Buffers::<f64>::new(&case, &policy, None);
    let mut storage = vec![0.0f64; case.grid().cells()];
    for mode in [Mode::Marginal, Mode::Physical] {
        for i in 0..20 {
            let own = episode::run(&setup, i, mode, &mut buffers);
            let b0 = initial_belief(&case, &lik, own.h0, &mut storage).unwrap();
            let start = (b0.probabilities().to_vec(), b0.agent());
            let mut visits = 0;
            let from = episode::run_visiting(
                &setup,
                i,
                mode,
                &mut buffers,
                Some((&start.0, start.1)),
                None,
                &mut |_, _| visits += 1,
            );
            assert_eq!((from.steps, from.end), (own.steps, own.end), "episode {i}");
            assert_eq!(visits, own.steps);
            assert!((from.t_mean - own.t_mean).abs() <= 1e-9 * own.t_mean);
        }
    }
}

#[test]
fn kept_beliefs_follow_keep_and_the_not_found_floor() {
    let case = NamedCase::Windy21x11.case();
    let policy = PolicySpec::Heuristic(Heuristic::Infotaxis);
    let mut all = collection(Mode::Marginal, 2);
    all.episodes = 40;
    let (everything, stats) = api::collect(&case, policy, &all, 0).unwrap();
    assert_eq!(everything.len() as u64, stats.visited);
    let some = Collection {
        keep: 0.25,
        min_p_not_found: 1e-2,
        ..all.clone()
    };
    let (kept, kept_stats) = api::collect(&case, policy, &some, 0).unwrap();
    assert_eq!(kept_stats.visited, stats.visited, "the same searches");
    let share = kept.len() as f64 / stats.visited as f64;
    assert!(share > 0.1 && share < 0.25, "kept {share}");
    // Each kept belief is one of the searches' own, with the same steps to go (the first
    // belief of every search with the same initial hit is the same: compare pairs).
    for (state, target) in kept.states.iter().zip(&kept.targets) {
        assert!(
            everything
                .states
                .iter()
                .zip(&everything.targets)
                .any(|(s, t)| s == state && t == target),
            "a kept belief that was not visited"
        );
    }
}

#[test]
fn rounds_mend_the_first_lookahead_policy() {
    let case = NamedCase::Windy21x11.case();
    let plan = Plan {
        hidden: vec![16, 16],
        rounds: 4,
        collection: Collection {
            episodes: 100,
            keep: 0.25,
            min_p_not_found: 1e-4,
            mode: Mode::Marginal,
            seed: 0,
        },
        fit: Fit {
            measured_steps: 600,
            bellman_steps: 600,
            target_sync: 100,
            minibatch: 32,
            learning_rate: 1e-3,
            weights: WeightType::F32,
        },
        rollouts: true,
        init: None,
        teacher: None,
        failure_searches: 0,
        acceptable_p_fail: plume_trainer::eval::selection::ACCEPTABLE_P_FAIL,
        evaluate_base: true,
    };
    let evaluator = FileEvaluator {
        case: GivenCase::named(NamedCase::Windy21x11),
        episodes: 300,
        seed: 1,
        mode: Mode::Physical,
        t_max: Some(200),
        threads: None,
    };
    let base = PolicySpec::Heuristic(Heuristic::SpaceAwareInfotaxis);
    let mut seen = 0;
    let outcome = api::iterate(&case, base, &plan, &evaluator, |round, _| {
        assert_eq!(round.round, seen);
        seen += 1;
        Ok(())
    })
    .unwrap();
    assert_eq!(outcome.rounds.len(), 4);
    let m = &outcome.rounds[0].losses.measured;
    assert!(
        m.last().unwrap() < &(0.8 * m.first().unwrap()),
        "the loss on measured steps to go should fall: {m:?}"
    );
    // The first lookahead policy, on values fitted to noisy search times, often loops; the
    // rounds on its own searches mend it (measured: 34 % of searches failed, then 6, 5, 12):
    // the best round, the output, fails far less.
    let fails: Vec<f64> = outcome.rounds.iter().map(|r| r.evaluation.p_fail).collect();
    let (best, _) = outcome.best.as_ref().unwrap();
    assert!(
        fails[*best] < 0.1 && fails[*best] < 0.5 * fails[0],
        "the best round should fail far less than the first: {fails:?}"
    );
    assert!(outcome.rounds[*best].kept);
}

#[test]
fn a_student_learns_its_teachers_values_on_its_own_searches() {
    use plume_trainer::dqn::lookahead::Lookahead;
    use plume_trainer::io::policy_file::default_symmetry;
    let case = NamedCase::Isotropic7x7.case();
    let evaluator = FileEvaluator {
        case: GivenCase::named(NamedCase::Isotropic7x7),
        episodes: 400,
        seed: 1,
        mode: Mode::Marginal,
        t_max: None,
        threads: None,
    };
    let collection = Collection {
        episodes: 100,
        keep: 1.0,
        min_p_not_found: 1e-4,
        mode: Mode::Marginal,
        seed: 0,
    };
    let fit = Fit {
        measured_steps: 1500,
        bellman_steps: 0,
        target_sync: 100,
        minibatch: 32,
        learning_rate: 1e-3,
        weights: plume_runtime::file::WeightType::F32,
    };
    // The teacher: a network fitted to space-aware infotaxis' search times.
    let sai = PolicySpec::Heuristic(Heuristic::SpaceAwareInfotaxis);
    let teacher_plan = Plan {
        hidden: vec![32, 32],
        rounds: 1,
        collection: collection.clone(),
        fit: fit.clone(),
        rollouts: false,
        init: None,
        teacher: None,
        failure_searches: 0,
        acceptable_p_fail: plume_trainer::eval::selection::ACCEPTABLE_P_FAIL,
        evaluate_base: true,
    };
    let taught = api::iterate(&case, sai, &teacher_plan, &evaluator, |_, _| Ok(())).unwrap();
    let (_, teacher_net) = taught.best.unwrap();
    let teacher = api::Teacher {
        net: teacher_net.clone(),
        group: default_symmetry(&case),
        successors: true,
    };
    let bytes =
        plume_trainer::dqn::train::Trainer::policy_file(&teacher_net, &case, WeightType::F32)
            .unwrap();
    let file = plume_host::policy::LoadedFile::new(&bytes, "teacher".into(), &case).unwrap();
    // A smaller student (16-16 for 32-32), distilled over two rounds, the second along its
    // own searches.
    let plan = Plan {
        hidden: vec![16, 16],
        rounds: 2,
        teacher: Some(teacher.clone()),
        fit: Fit {
            measured_steps: 6000,
            ..fit.clone()
        },
        ..teacher_plan
    };
    let mut along = Vec::new();
    let outcome = api::iterate(
        &case,
        PolicySpec::File(&file),
        &plan,
        &evaluator,
        |round, _| {
            along.push(round.collected_along.clone());
            // Every collected belief and its successors carry a teacher's value.
            assert!(
                round.measured > 4 * round.samples,
                "{} labelled, {} beliefs",
                round.measured,
                round.samples
            );
            Ok(())
        },
    )
    .unwrap();
    assert_eq!(along, ["teacher", "round 0"]);
    let m = &outcome.rounds[0].losses.measured;
    assert!(
        m.last().unwrap() < &(0.9 * m.first().unwrap()),
        "the loss should fall: {m:?}"
    );
    // On beliefs neither was fitted on (the teacher's searches of another seed), the student's
    // values follow the teacher's: all but a few per cent of their spread (measured: 0.8 %).
    let (_, student_net) = outcome.best.unwrap();
    let student = api::Teacher {
        net: student_net,
        ..teacher.clone()
    };
    let (held_out, _) = api::collect(
        &case,
        PolicySpec::File(&file),
        &Collection {
            seed: 7,
            ..collection
        },
        0,
    )
    .unwrap();
    let tables = Tables::<f64>::new(&case).unwrap();
    let look = Lookahead::new(case, tables.likelihood());
    let want = api::teacher_values(&teacher, &look, &held_out.states);
    let got = api::teacher_values(&student, &look, &held_out.states);
    let mean = want.iter().sum::<f32>() / want.len() as f32;
    let spread: f32 = want.iter().map(|w| (w - mean) * (w - mean)).sum();
    let error: f32 = want.iter().zip(&got).map(|(w, g)| (w - g) * (w - g)).sum();
    assert!(
        error < 0.05 * spread,
        "unexplained share {}",
        error / spread
    );
}

#[test]
fn failure_mining_keeps_exactly_the_beliefs_of_failed_searches() {
    // A step budget of 25 on the windy case makes infotaxis fail often (physical searches).
    let given = GivenCase::named(NamedCase::Windy21x11)
        .with_t_max(25)
        .unwrap();
    let case = *given.case();
    let policy = PolicySpec::Heuristic(Heuristic::Infotaxis);
    let searches = 40;
    let (mined, stats) =
        api::collect_failures(&case, policy, &collection(Mode::Physical, 3), searches, 2).unwrap();
    assert!(mined.is_empty(), "failed searches carry no measured target");
    // The same searches, as the evaluator runs them.
    let tables = Tables::<f64>::new(&case).unwrap();
    let initial_hits = InitialHits::of(&case);
    let setup = Setup {
        case: &case,
        lik: tables.likelihood(),
        initial_hits: &initial_hits,
        policy,
        compare: None,
        seed: failure_seed(3, 2),
    };
    let mut buffers = Buffers::<f64>::new(&case, &policy, None);
    let (mut failed, mut their_steps) = (0, 0);
    for i in 0..searches {
        let outcome = episode::run(&setup, i, Mode::Physical, &mut buffers);
        if matches!(outcome.end, End::MaxSteps | End::Stuck) {
            failed += 1;
            their_steps += outcome.steps as usize;
        }
    }
    assert!(
        failed > 0 && failed < searches,
        "{failed} of {searches} failed"
    );
    assert_eq!(stats.failed, failed);
    // Every belief of every failed search (all are kept here), and none of the others.
    assert_eq!(mined.unmeasured.len(), their_steps);
}

/// Quantisation-aware fitting (`Fit::weights` = `i8`) leaves the network's `i8` copy closer
/// to its targets than rounding a network fitted in `f32`: a small student distilled from a
/// larger teacher, compared on beliefs neither was fitted on.
#[test]
fn quantisation_aware_fitting_brings_the_i8_copy_closer_to_its_targets() {
    use plume_host::rng::{Stream, stream};
    use plume_trainer::dqn::lookahead::Lookahead;
    use plume_trainer::dqn::mlp::Mlp;
    use plume_trainer::io::policy_file::default_symmetry;
    let case = NamedCase::Isotropic7x7.case();
    let tables = Tables::<f64>::new(&case).unwrap();
    let look = Lookahead::new(case, tables.likelihood());
    let group = default_symmetry(&case);
    let sai = PolicySpec::Heuristic(Heuristic::SpaceAwareInfotaxis);
    let collection = Collection {
        episodes: 100,
        keep: 1.0,
        min_p_not_found: 1e-4,
        mode: Mode::Marginal,
        seed: 0,
    };
    let (train, _) = api::collect(&case, sai, &collection, 0).unwrap();
    let (held_out, _) = api::collect(
        &case,
        sai,
        &Collection {
            seed: 7,
            ..collection
        },
        0,
    )
    .unwrap();
    let fit = Fit {
        measured_steps: 1500,
        bellman_steps: 0,
        target_sync: 100,
        minibatch: 32,
        learning_rate: 1e-3,
        weights: WeightType::F32,
    };
    // The teacher: a 32-32 network fitted to space-aware infotaxis' search times.
    let mut rng = stream(3, 0, Stream::Training);
    let mut teacher = Mlp::glorot(&[look.input_len(), 32, 32, 1], &mut rng).unwrap();
    teacher.set_output_bias(train.mean_target() as f32);
    api::fit(&mut teacher, &look, group, &train, &[], &fit, &mut rng).unwrap();
    let teacher = api::Teacher {
        net: teacher,
        group,
        successors: false,
    };
    let labelled = api::Samples {
        targets: api::teacher_values(&teacher, &look, &train.states),
        states: train.states.clone(),
        unmeasured: Vec::new(),
    };
    let want = api::teacher_values(&teacher, &look, &held_out.states);
    let error = |net: &Mlp| {
        let student = api::Teacher {
            net: net.clone(),
            ..teacher.clone()
        };
        let got = api::teacher_values(&student, &look, &held_out.states);
        let sum: f64 = want
            .iter()
            .zip(&got)
            .map(|(w, g)| f64::from(w - g).powi(2))
            .sum();
        sum / want.len() as f64
    };
    let mut start = Mlp::glorot(&[look.input_len(), 16, 16, 1], &mut rng).unwrap();
    start.set_output_bias(labelled.mean_target() as f32);
    // Fitted at a high learning rate, where the weights spread and rounding them costs
    // something: over three minibatch seeds the f32 fits' i8 copies had 0.0252, 0.0291 and
    // 0.0209, the quantisation-aware fits' 0.0240, 0.0254 and 0.0203 (7 % less in all).
    let (mut rounded, mut aware) = (0.0, 0.0);
    for seed in [4, 5, 6] {
        for weights in [WeightType::F32, WeightType::I8] {
            let mut net = start.clone();
            let settings = Fit {
                weights,
                measured_steps: 4000,
                learning_rate: 1e-2,
                ..fit.clone()
            };
            let mut rng = stream(seed, 0, Stream::Training);
            api::fit(&mut net, &look, group, &labelled, &[], &settings, &mut rng).unwrap();
            let copy = error(&net.quantised());
            match weights {
                WeightType::F32 => rounded += copy,
                WeightType::I8 => aware += copy,
            }
        }
    }
    assert!(
        aware < 0.97 * rounded,
        "i8 copies' error: {aware} quantisation-aware, {rounded} rounded after an f32 fit"
    );
}
