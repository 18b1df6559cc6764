//! The runtime's alpha-vector policy against a direct evaluation over whole agent-centred
//! vectors: the best vector, its value, its action, and the lookahead scores.
//!
//! Tolerance: `1e-5 · max(1, |value|)` (the runtime sums in f32 over the grid's window).

use plume_runtime::case::Case;
use plume_runtime::file::PolicyFile;
use plume_runtime::grid::{Action, Cell, Grid};
use plume_runtime::model::{HitModel, Likelihood};
use plume_runtime::policy::{AlphaVectors, Policy};
use plume_runtime::prior::initial_belief;
use plume_tests::close;
use plume_trainer::io::policy_file;
use rand_core::{RngCore, SeedableRng};

fn small_case() -> Case {
    let model = HitModel::Isotropic {
        lambda_over_dx: 1.0,
        r_dt: 2.0,
    };
    let grid = Grid::new(6, 5).unwrap();
    Case::new(grid, Cell::new(2, 2), model, 3, 100).unwrap()
}

/// The agent-centred belief of MODEL.md, over all `(2nx-1)(2ny-1)` offsets.
fn centred(case: &Case, belief: &[f64], agent: Cell) -> Vec<f64> {
    let grid = case.grid();
    let (nx, ny) = (usize::from(grid.nx()), usize::from(grid.ny()));
    let mut out = vec![0.0; grid.offsets()];
    for (i, &p) in belief.iter().enumerate() {
        let s = grid.cell(i);
        let ix = nx - 1 + usize::from(s.x) - usize::from(agent.x);
        let iy = ny - 1 + usize::from(s.y) - usize::from(agent.y);
        out[ix * (2 * ny - 1) + iy] = p;
    }
    out
}

fn dot(a: &[f32], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(&a, &b)| f64::from(a) * b).sum()
}

#[test]
fn best_vector_and_lookahead_match_direct_evaluation() {
    let case = small_case();
    let len = case.grid().offsets();
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(3);
    let count = 37;
    let actions: Vec<u8> = (0..count).map(|_| (rng.next_u32() % 4) as u8).collect();
    let vectors: Vec<f32> = (0..count * len)
        .map(|_| -((rng.next_u32() % 1000) as f32) / 100.0)
        .collect();
    check_against_direct_evaluation(&case, &actions, &vectors, |lookahead| {
        policy_file::write_alpha_vectors(&case, &actions, &vectors, lookahead).unwrap()
    });
}

/// A low-rank set decides as the dense set of the vectors it combines: its values are those
/// of `α_k = Σ_j c_kj β_j`, computed as projections of the belief on the basis.
#[test]
fn a_low_rank_set_matches_direct_evaluation_of_its_vectors() {
    let case = small_case();
    let len = case.grid().offsets();
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(5);
    let (count, rank) = (29, 4);
    let mut uniform = |scale: f32| (rng.next_u32() % 2001) as f32 / 1000.0 * scale - scale;
    let basis: Vec<f32> = (0..rank * len).map(|_| uniform(5.0) - 5.0).collect();
    let coefficients: Vec<f32> = (0..count * rank).map(|_| uniform(1.0)).collect();
    let actions: Vec<u8> = (0..count).map(|k| (k % 4) as u8).collect();
    let vectors: Vec<f32> = (0..count)
        .flat_map(|k| {
            let (basis, c) = (&basis, &coefficients[k * rank..(k + 1) * rank]);
            (0..len).map(move |i| (0..rank).map(|j| c[j] * basis[j * len + i]).sum::<f32>())
        })
        .collect();
    check_against_direct_evaluation(&case, &actions, &vectors, |lookahead| {
        policy_file::write_low_rank_alpha_vectors(&case, &actions, &basis, &coefficients, lookahead)
            .unwrap()
    });
}

/// Runs the file `write(lookahead)` writes, with and without lookahead, along a search of
/// `case`, checking every value, choice and score against the dense `vectors` (`actions` the
/// vectors' actions).
fn check_against_direct_evaluation(
    case: &Case,
    actions: &[u8],
    vectors: &[f32],
    write: impl Fn(bool) -> Vec<u8>,
) {
    let case = *case;
    let len = case.grid().offsets();
    let count = actions.len();
    let mut table = vec![0.0; Likelihood::<f64>::table_len(&case)];
    let lik = Likelihood::build(&case, &mut table).unwrap();
    for lookahead in [false, true] {
        let bytes = write(lookahead);
        let file = PolicyFile::load(&bytes, &case).unwrap();
        let mut scratch = vec![0.0f32; AlphaVectors::<f64>::scratch_len(&file, None).unwrap()];
        let mut policy = AlphaVectors::new(&file, lik, &mut scratch, None).unwrap();
        let mut storage = vec![0.0; case.grid().cells()];
        let mut belief = initial_belief(&case, &lik, 1, &mut storage).unwrap();
        for step in 0..12 {
            let b = centred(&case, belief.probabilities(), belief.agent());
            let values: Vec<f64> = (0..count)
                .map(|k| dot(&vectors[k * len..(k + 1) * len], &b))
                .collect();
            let best = (0..count)
                .max_by(|&i, &j| values[i].total_cmp(&values[j]).then(j.cmp(&i)))
                .unwrap();
            let (v, k) = policy.value(&belief).unwrap();
            assert!(
                close(f64::from(v), values[best], 1e-5),
                "{v} vs {}",
                values[best]
            );
            assert!(close(values[k], values[best], 1e-5));
            let chosen = policy.choose(&belief).unwrap();
            if lookahead {
                let scores = policy.lookahead_scores(&belief).unwrap();
                let grid = case.grid();
                for (a, &score) in scores.iter().enumerate() {
                    let cell =
                        grid.step_or_stay(belief.agent(), Action::from_index(a as u8).unwrap());
                    let mut want = 0.0;
                    for h in 0..case.hit_values() {
                        let weighted: Vec<f64> = belief
                            .probabilities()
                            .iter()
                            .enumerate()
                            .map(|(i, &p)| p * lik.get(h, cell, grid.cell(i)).unwrap())
                            .collect();
                        let c = centred(&case, &weighted, cell);
                        want += (0..count)
                            .map(|k| dot(&vectors[k * len..(k + 1) * len], &c))
                            .fold(f64::NEG_INFINITY, f64::max);
                    }
                    assert!(
                        close(score, want, 1e-5),
                        "step {step} a {a}: {score} vs {want}"
                    );
                }
            } else {
                assert_eq!(chosen.index(), usize::from(actions[k]));
            }
            let cell = case.grid().step_or_stay(belief.agent(), chosen);
            if belief.observe(&lik, cell, step % 2).is_err() {
                break;
            }
        }
    }
}
