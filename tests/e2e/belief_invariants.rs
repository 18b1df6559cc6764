//! Belief invariants under arbitrary move and hit sequences (proptest): probabilities stay
//! finite and non-negative, sum to 1, and the agent's cell holds 0, whatever the hits, on the
//! case with the largest grid and rarest hits (`windy-rare`), 10,000 steps per sequence.

use plume_runtime::Real;
use plume_runtime::belief::BeliefError;
use plume_runtime::case::Preset;
use plume_runtime::grid::Action;
use plume_runtime::model::Likelihood;
use plume_runtime::prior::initial_belief;
use proptest::prelude::*;
use proptest::test_runner::RngSeed;
use rand_core::{RngCore, SeedableRng};

const STEPS: usize = 10_000;

fn check_sequence<T: Real>(seed: u64, hit_bias: u32, sum_tol: f64) {
    let case = Preset::WindyRare.case();
    let grid = case.grid();
    let mut table = vec![T::ZERO; Likelihood::<T>::table_len(&case)];
    let lik = Likelihood::build(&case, &mut table).unwrap();
    let mut storage = vec![T::ZERO; grid.cells()];
    let mut belief = initial_belief(&case, &lik, 1, &mut storage).unwrap();
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
    for step in 0..STEPS {
        let action = Action::ALL[(rng.next_u32() % 4) as usize];
        let cell = grid.step_or_stay(belief.agent(), action);
        // Hits with probability hit_bias / 16: far more than the model expects, so that
        // impossible and underflowing observations are exercised too.
        let hit = usize::from(rng.next_u32() % 16 < hit_bias);
        let before_agent = belief.agent();
        let before = belief.probabilities().to_vec();
        match belief.observe(&lik, cell, hit) {
            Ok(z) => assert!(z.is_finite() && z > T::ZERO),
            Err(BeliefError::ImpossibleObservation | BeliefError::Underflow) => {
                let unchanged =
                    belief.agent() == before_agent && belief.probabilities() == &before[..];
                assert!(
                    unchanged,
                    "step {step}: a refused update leaves the belief as it was"
                );
            }
            Err(e) => panic!("step {step}: unexpected {e}"),
        }
        let p = belief.probabilities();
        assert!(
            p.iter().all(|v| v.is_finite() && *v >= T::ZERO),
            "step {step}: bad entry"
        );
        assert_eq!(
            belief.p_end(belief.agent()),
            T::ZERO,
            "step {step}: agent cell"
        );
        let sum: f64 = p.iter().map(|v| v.to_f64()).sum();
        assert!((sum - 1.0).abs() < sum_tol, "step {step}: sum {sum}");
    }
}

proptest! {
    // A fixed seed: CI sees the same sequences every run (raise `cases` locally to explore).
    #![proptest_config(ProptestConfig {
        cases: 8,
        rng_seed: RngSeed::Fixed(0x5EED_0FB1),
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    #[test]
    fn belief_stays_a_distribution_f64(seed in any::<u64>(), hit_bias in 0u32..16) {
        check_sequence::<f64>(seed, hit_bias, 1e-12);
    }

    #[test]
    fn belief_stays_a_distribution_f32(seed in any::<u64>(), hit_bias in 0u32..16) {
        check_sequence::<f32>(seed, hit_bias, 1e-4);
    }
}
