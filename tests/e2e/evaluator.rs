//! The evaluator: thread-count independence, and agreement of the marginal estimator (the
//! paper's) with physical simulation (a drawn source, as a robot lives it).

use plume_host::policy::PolicySpec;
use plume_runtime::case::Preset;
use plume_trainer::eval::{EvalConfig, Mode, Precision, evaluate};

fn config(
    preset: Preset,
    policy: &str,
    episodes: u64,
    mode: Mode,
    threads: usize,
) -> EvalConfig<'static> {
    EvalConfig {
        case: preset.into(),
        policy: PolicySpec::from_name(policy).unwrap(),
        compare: None,
        episodes,
        seed: 7,
        mode,
        precision: Precision::F64,
        threads: Some(threads),
        progress: false,
    }
}

#[test]
fn result_does_not_depend_on_thread_count() {
    for (preset, policy, mode) in [
        (Preset::IsotropicSmall, "infotaxis", Mode::Marginal),
        (Preset::IsotropicSmall, "random-walk", Mode::Physical),
        (
            Preset::WindyDetections,
            "space-aware-infotaxis",
            Mode::Marginal,
        ),
    ] {
        let one = evaluate(&config(preset, policy, 40, mode, 1))
            .unwrap()
            .summary;
        let two = evaluate(&config(preset, policy, 40, mode, 2))
            .unwrap()
            .summary;
        let three = evaluate(&config(preset, policy, 40, mode, 3))
            .unwrap()
            .summary;
        assert_eq!(one, two, "{preset} {policy}");
        assert_eq!(one, three, "{preset} {policy}");
        assert!(one.mean_t.is_finite());
    }
}

#[test]
fn marginal_and_physical_modes_agree() {
    // Mean T, P(failure) and mean hits from the two estimators of the same policy must agree
    // within their combined standard errors (3 sigma; the seeds are fixed, so this is not a
    // flaky test but a check that the marginal book-keeping is the expectation of the physical
    // search).
    let marginal = evaluate(&config(
        Preset::IsotropicSmall,
        "infotaxis",
        3000,
        Mode::Marginal,
        2,
    ))
    .unwrap()
    .summary;
    let physical = evaluate(&config(
        Preset::IsotropicSmall,
        "infotaxis",
        6000,
        Mode::Physical,
        2,
    ))
    .unwrap()
    .summary;
    let sigma = marginal.mean_t_stderr.hypot(physical.mean_t_stderr);
    let diff = (marginal.mean_t - physical.mean_t).abs();
    assert!(
        diff < 3.0 * sigma,
        "Mean T: marginal {:.3} ± {:.3}, physical {:.3} ± {:.3}",
        marginal.mean_t,
        marginal.mean_t_stderr,
        physical.mean_t,
        physical.mean_t_stderr
    );
    // Failures are rare (< 1e-3) for infotaxis here; the physical count is binomial.
    let fail_sigma = (marginal.p_fail.max(1e-4) / 6000.0).sqrt();
    assert!((marginal.p_fail - physical.p_fail).abs() < 3.0 * fail_sigma + 1e-4);
    // Hits: compare with a generous bound from the spread of cumulative hits (~2).
    assert!(
        (marginal.mean_hits - physical.mean_hits).abs() < 0.15,
        "{} {}",
        marginal.mean_hits,
        physical.mean_hits
    );
}

#[test]
fn precision_f32_runs_and_stays_close() {
    let mut c64 = config(Preset::IsotropicSmall, "infotaxis", 200, Mode::Marginal, 2);
    let f64_summary = evaluate(&c64).unwrap().summary;
    c64.precision = Precision::F32;
    let f32_summary = evaluate(&c64).unwrap().summary;
    assert!(f32_summary.mean_t.is_finite());
    // Same seeds, mostly the same decisions: the means differ by far less than their spread.
    assert!((f32_summary.mean_t - f64_summary.mean_t).abs() < 3.0 * f64_summary.mean_t_stderr);
}

/// A run split into N shards and merged is the run: the same summary bit for bit (every
/// figure and the whole search-time distribution), for N = 1, 3 and 7, in both modes, and
/// the shards merged in any order. Shards run with other thread counts than the whole run.
#[test]
fn shards_merged_are_the_whole_run_bit_for_bit() {
    use plume_trainer::eval::evaluate_episodes;
    use plume_trainer::eval::shard::{Part, Shard, merge};
    for (policy, mode) in [("infotaxis", Mode::Marginal), ("greedy", Mode::Physical)] {
        let whole = config(Preset::IsotropicSmall, policy, 50, mode, 2);
        let expected = evaluate(&whole).unwrap();
        for count in [1, 3, 7] {
            let mut parts: Vec<(String, Part)> = (0..count)
                .map(|index| {
                    let shard = Shard { index, count };
                    let config = EvalConfig {
                        threads: Some(1 + index as usize % 2),
                        ..whole.clone()
                    };
                    let report = evaluate_episodes(&config, shard.episodes(50)).unwrap();
                    (format!("part {shard}"), Part::of(&report, shard).unwrap())
                })
                .collect();
            parts.reverse();
            let merged = merge(&parts).unwrap();
            assert_eq!(
                merged.summary, expected.summary,
                "{policy} {mode:?} in {count}"
            );
            assert_eq!(merged.labels, expected.labels());
            let json = |s, w| merged.labels.json(s, w).to_string();
            assert_eq!(
                json(&merged.summary, 1.0),
                json(&expected.summary, 1.0),
                "{policy} {mode:?} in {count}"
            );
        }
    }
}
