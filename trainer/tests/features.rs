//! Fitted value iteration over belief features on the small windy case: the tabulated
//! lookahead is the runtime's, and a few rounds learn a policy that finds the source as well
//! as the heuristic whose searches seeded it.

use plume_host::case::GivenCase;
use plume_host::policy::PolicySpec;
use plume_runtime::case::NamedCase;
use plume_runtime::features::FeatureSet;
use plume_runtime::file::{PolicyFile, WeightType};
use plume_runtime::policy::{Heuristic, SpaceAwareWeights};
use plume_trainer::dqn::api::Collection;
use plume_trainer::dqn::features::{self, Plan};
use plume_trainer::dqn::search;
use plume_trainer::eval::episode::Mode;
use plume_trainer::eval::selection::FileEvaluator;

/// Marginal searches of the base heuristic, a quarter of their beliefs kept (seed 3).
fn collection(episodes: u64) -> Collection {
    Collection {
        episodes,
        keep: 0.25,
        min_p_not_found: 1e-4,
        mode: Mode::Marginal,
        seed: 3,
    }
}

fn plan(rounds: usize) -> Plan {
    Plan {
        start: features::Start::Heuristic,
        hidden: vec![16, 16],
        rounds,
        collection: collection(200),
        measured_steps: 2000,
        successors: true,
        sweeps: 10,
        evaluate_policy: false,
        sweep_steps: 300,
        minibatch: 64,
        learning_rate: 1e-3,
    }
}

fn evaluator(episodes: u64) -> FileEvaluator {
    FileEvaluator {
        case: GivenCase::named(NamedCase::Windy21x11),
        episodes,
        seed: 1,
        mode: Mode::Marginal,
        t_max: None,
        threads: None,
    }
}

#[test]
fn rounds_learn_a_policy_as_good_as_the_heuristic() {
    let case = NamedCase::Windy21x11.case();
    let base = PolicySpec::Heuristic(Heuristic::SpaceAwareInfotaxis);
    let mut seen = 0;
    let outcome = features::iterate(&case, base, &plan(4), &evaluator(600), |round, best| {
        assert_eq!(round.round, seen);
        seen += 1;
        assert_eq!(best.is_some(), round.kept);
        // Value iteration converges on the collected beliefs.
        let (first, last) = (round.sweep_loss[0], *round.sweep_loss.last().unwrap());
        assert!(
            last.is_finite() && last < first.max(1.0),
            "{first} -> {last}"
        );
        Ok(())
    })
    .unwrap();
    assert_eq!(outcome.rounds.len(), 4);
    // Round 0 measured the heuristic's searches; later rounds only add beliefs.
    assert!(outcome.rounds[0].measured > 1000);
    assert_eq!(outcome.rounds[3].measured, outcome.rounds[0].measured);
    assert!(outcome.rounds[3].beliefs > outcome.rounds[0].beliefs);
    let (round, net) = outcome.best.clone().unwrap();
    let e = outcome.rounds[round].evaluation;
    let b = outcome.base;
    // A network with no failures within a few standard errors of the heuristic (22.2 on these
    // searches; an untrained network wanders for hundreds of steps).
    assert!(e.p_fail < 5e-3, "P(failure) {}", e.p_fail);
    assert!(
        e.mean_t < b.mean_t + 3.0 * (e.mean_t_stderr + b.mean_t_stderr),
        "{} ± {} against {} ± {}",
        e.mean_t,
        e.mean_t_stderr,
        b.mean_t,
        b.mean_t_stderr
    );

    // The written file is what was evaluated: the runtime reads the raw features (the
    // standardisation folded into the first layer) and decides as the evaluation did.
    let bytes = features::policy_file(&case, features::SET, &net, WeightType::F32).unwrap();
    let again = evaluator(600).evaluate(&bytes, "best").unwrap();
    assert_eq!(again.mean_t, e.mean_t);
    let file = PolicyFile::load(&bytes, &case).unwrap();
    assert_eq!(file.header().policy.kind_name(), "feature-network");
    let i8_bytes = features::policy_file(&case, features::SET, &net, WeightType::I8).unwrap();
    assert!(i8_bytes.len() < bytes.len());
    let i8 = evaluator(600).evaluate(&i8_bytes, "best i8").unwrap();
    assert!(i8.p_fail < 5e-3, "i8 P(failure) {}", i8.p_fail);
}

#[test]
fn the_heuristic_start_decides_as_the_heuristic() {
    // With no sweep, round 0's network is space-aware infotaxis' own value: its lookahead
    // finds the source as the heuristic does.
    let case = NamedCase::Windy21x11.case();
    let base = PolicySpec::Heuristic(Heuristic::SpaceAwareInfotaxis);
    let plan = Plan {
        sweeps: 0,
        ..plan(1)
    };
    let outcome = features::iterate(&case, base, &plan, &evaluator(600), |_, _| Ok(())).unwrap();
    let (e, b) = (outcome.rounds[0].evaluation, outcome.base);
    assert!(e.p_fail < 5e-3, "P(failure) {}", e.p_fail);
    assert!(
        (e.mean_t - b.mean_t).abs() < 2.0 * (e.mean_t_stderr + b.mean_t_stderr),
        "{} ± {} against {} ± {}",
        e.mean_t,
        e.mean_t_stderr,
        b.mean_t,
        b.mean_t_stderr
    );
}

#[test]
fn a_search_from_the_heuristics_value_improves_on_it() {
    let case = NamedCase::Windy21x11.case();
    let base = PolicySpec::Heuristic(Heuristic::SpaceAwareInfotaxis);
    let plan = search::Plan {
        collection: collection(400),
        generations: 3,
        population: 8,
        elite: 3,
        sigma: 0.05,
        sigma_bias: 0.2,
        screen: None,
        screen_margin: 0.0,
        anchor: search::anchor_of(Heuristic::SpaceAwareInfotaxis).unwrap(),
        features: features::SET,
        weight_search: None,
        final_selection: None,
    };
    let mut bests = 0;
    let outcome = search::search(&case, base, &plan, &evaluator(600), |_, best| {
        bests += usize::from(best.is_some());
        Ok(())
    })
    .unwrap();
    assert_eq!(outcome.candidates.len(), 3 * 9);
    assert!(bests >= 1);
    // Candidate 0 is the heuristic's own value: the same searches, nearly the same figures.
    let (first, b) = (outcome.candidates[0].evaluation, outcome.base);
    assert!(
        (first.mean_t - b.mean_t).abs() < 2.0 * (first.mean_t_stderr + b.mean_t_stderr),
        "{} against {}",
        first.mean_t,
        b.mean_t
    );
    assert!(outcome.beats_base());
    // The written network is the best candidate, and it is better on searches it was not
    // selected on too (seed 0 here, seed 1 in the search).
    let best = &outcome.candidates[outcome.best];
    let bytes =
        features::policy_file(&case, features::SET, &outcome.network, WeightType::F32).unwrap();
    assert_eq!(
        evaluator(600).evaluate(&bytes, "best").unwrap().mean_t,
        best.evaluation.mean_t
    );
    let held_out = FileEvaluator {
        seed: 0,
        ..evaluator(3000)
    };
    let e = held_out.evaluate(&bytes, "best").unwrap();
    let h = held_out.evaluate_policy(base).unwrap();
    assert!(e.p_fail < 2e-3, "P(failure) {}", e.p_fail);
    assert!(
        e.mean_t < h.mean_t,
        "held out: {} ± {} against the heuristic's {} ± {}",
        e.mean_t,
        e.mean_t_stderr,
        h.mean_t,
        h.mean_t_stderr
    );
}

/// A search of one generation of one candidate so close to the origin (`base`'s value in
/// `features`) that it is the origin, the gaps scaled on the beliefs of `episodes` searches.
fn origin_only(base: Heuristic, episodes: u64, features: FeatureSet) -> search::Plan {
    search::Plan {
        collection: collection(episodes),
        generations: 1,
        population: 1,
        elite: 1,
        sigma: 1e-6,
        sigma_bias: 0.0,
        screen: None,
        screen_margin: 0.0,
        anchor: search::anchor_of(base).unwrap(),
        features,
        weight_search: None,
        final_selection: None,
    }
}

/// Anchored at infotaxis' entropy (`--base infotaxis`), the search's origin decides as
/// infotaxis does: the same searches give the same figures within their noise, and the
/// written network weighs the entropy alone.
#[test]
fn a_search_from_infotaxis_starts_at_its_value() {
    let case = NamedCase::Windy21x11.case();
    let base = PolicySpec::Heuristic(Heuristic::Infotaxis);
    let plan = origin_only(Heuristic::Infotaxis, 100, features::SET);
    let outcome = search::search(&case, base, &plan, &evaluator(1000), |_, _| Ok(())).unwrap();
    let (first, b) = (outcome.candidates[0].evaluation, outcome.base);
    assert!(
        (first.mean_t - b.mean_t).abs() < 0.5 * (first.mean_t_stderr + b.mean_t_stderr),
        "{} ± {} against infotaxis' {} ± {}",
        first.mean_t,
        first.mean_t_stderr,
        b.mean_t,
        b.mean_t_stderr
    );
    // Not bit for bit: the features are f32 sums, the heuristic's entropies f64.
    assert!(
        first.p_fail < 1e-4 && b.p_fail < 1e-4,
        "{} {}",
        first.p_fail,
        b.p_fail
    );
    let kernel = &outcome.network.layers[0].kernel;
    assert_eq!(kernel[0], 1.0);
    assert!(kernel[1..].iter().all(|w| w.abs() < 1e-3), "{kernel:?}");
}

/// From space-aware infotaxis' value under other weights (`--space-aware-weights`), the
/// search's origin is that value: the file reads the weighted set, weighs `x_7` alone, and
/// decides otherwise than the paper's weights on the same searches.
#[test]
fn a_search_from_weighted_space_aware_infotaxis_starts_at_its_value() {
    let case = NamedCase::Windy21x11.case();
    let base = PolicySpec::Heuristic(Heuristic::SpaceAwareInfotaxis);
    let weights = SpaceAwareWeights {
        upwind: 3.0,
        downwind: 1.0,
        entropy: 0.25,
        offset: -0.5,
    };
    let plan = |features| origin_only(Heuristic::SpaceAwareInfotaxis, 60, features);
    let run =
        |set| search::search(&case, base, &plan(set), &evaluator(400), |_, _| Ok(())).unwrap();
    let paper = run(features::SET);
    let weighted_set = FeatureSet::WeightedMoments(weights);
    let weighted = run(weighted_set);
    let kernel = &weighted.network.layers[0].kernel;
    assert_eq!(kernel[plume_runtime::features::SPACE_AWARE_VALUE], 1.0);
    assert!(kernel[..7].iter().all(|w| w.abs() < 1e-3), "{kernel:?}");
    let (w, p) = (
        weighted.candidates[0].evaluation,
        paper.candidates[0].evaluation,
    );
    assert!(w.p_fail < 1e-2, "P(failure) {}", w.p_fail);
    assert_ne!(w.mean_t, p.mean_t, "the weights changed no decision");
    // What the file holds decides as the candidate did.
    let bytes =
        features::policy_file(&case, weighted_set, &weighted.network, WeightType::F32).unwrap();
    let file = PolicyFile::load(&bytes, &case).unwrap();
    assert_eq!(file.feature_network().unwrap().0, weighted_set);
    assert_eq!(
        evaluator(400).evaluate(&bytes, "weighted").unwrap().mean_t,
        w.mean_t
    );
    // Weights that make no value are refused before any search.
    let bad = FeatureSet::WeightedMoments(SpaceAwareWeights {
        entropy: 0.0,
        ..weights
    });
    let e = search::search(&case, base, &plan(bad), &evaluator(10), |_, _| Ok(())).unwrap_err();
    assert!(e.to_string().contains("weight"), "{e}");
}

/// With `x_7`'s weights searched too, a search started from poor ones (the entropy weighed 8
/// times the paper's) moves them back and finds a policy faster than its start on searches it
/// was not selected on (the final selection's, seed 3); the file is the final selection's best.
#[test]
fn a_search_of_the_weights_leaves_poor_ones() {
    let case = NamedCase::Windy21x11.case();
    let base = PolicySpec::Heuristic(Heuristic::SpaceAwareInfotaxis);
    let start = SpaceAwareWeights {
        entropy: 8.0,
        ..SpaceAwareWeights::PAPER
    };
    let finals = FileEvaluator {
        seed: 3,
        ..evaluator(2000)
    };
    let plan = search::Plan {
        generations: 4,
        population: 8,
        elite: 3,
        // The linear weights stay at 0: what moves is x_7's weights.
        sigma: 1e-6,
        sigma_bias: 0.0,
        weight_search: Some(search::WeightSearch {
            sigma_log: 0.7,
            sigma_offset: 0.0,
        }),
        final_selection: Some(search::FinalSelection {
            candidates: 3,
            evaluator: finals.clone(),
        }),
        ..origin_only(
            Heuristic::SpaceAwareInfotaxis,
            100,
            FeatureSet::WeightedMoments(start),
        )
    };
    let outcome = search::search(&case, base, &plan, &evaluator(600), |_, _| Ok(())).unwrap();
    assert_eq!(outcome.candidates.len(), 4 * 9);
    assert_eq!(outcome.candidates[0].space_aware_weights, Some(start));
    let chosen = outcome.final_selection.as_ref().unwrap();
    assert_eq!(chosen.candidates.len(), 3);
    assert_eq!(chosen.candidates[0].0, outcome.best);
    let weights = outcome.candidates[outcome.best]
        .space_aware_weights
        .unwrap();
    assert_eq!(outcome.features, FeatureSet::WeightedMoments(weights));
    assert!(weights.entropy < 6.0, "{weights:?}");
    assert_eq!(weights.offset, start.offset);
    // The output, on the final searches, against its start there.
    let bytes =
        features::policy_file(&case, outcome.features, &outcome.network, WeightType::F32).unwrap();
    let e = finals.evaluate(&bytes, "best").unwrap();
    assert_eq!(e.mean_t, chosen.candidates[0].1.mean_t);
    let origin = features::policy_file(
        &case,
        FeatureSet::WeightedMoments(start),
        &search::network(&[0.0; search::PARAMETERS], &outcome.gaps, plan.anchor),
        WeightType::F32,
    )
    .unwrap();
    let s = finals.evaluate(&origin, "start").unwrap();
    assert!(
        e.mean_t + 0.5 < s.mean_t && e.p_fail <= s.p_fail + 1e-3,
        "{} ± {} ({}) against its start's {} ± {} ({})",
        e.mean_t,
        e.mean_t_stderr,
        e.p_fail,
        s.mean_t,
        s.mean_t_stderr,
        s.p_fail
    );
}
