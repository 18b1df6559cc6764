//! The runtime's alpha-vector policy against a direct evaluation over whole agent-centred
//! vectors: the best vector, its value, its action, and the lookahead scores.
//!
//! Tolerance: `1e-5 · max(1, |value|)` (the runtime sums in f32 over the grid's window).

use plume_runtime::case::Case;
use plume_runtime::file::PolicyFile;
use plume_runtime::grid::{Action, Cell, Grid, Symmetry};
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

/// A set closed under the `y`-flip decides as the set of its vectors and their mirrors: its
/// value the larger at `b` and at `σb`, a mirror's move flipped. Dense, low-rank and `i8`, on a
/// windy grid started off its middle row (so that `b` and `σb` differ from the first step).
#[test]
fn a_set_closed_under_the_flip_matches_direct_evaluation_at_the_belief_and_its_mirror() {
    let model = HitModel::Windy {
        r_bar: 2.0,
        v_bar: 2.0,
        tau_bar: 50.0,
    };
    let case = Case::new(Grid::new(7, 5).unwrap(), Cell::new(5, 1), model, 3, 100).unwrap();
    let len = case.grid().offsets();
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(9);
    let (count, rank) = (23, 5);
    let mut uniform = |scale: f32| (rng.next_u32() % 2001) as f32 / 1000.0 * scale - scale;
    let basis: Vec<f32> = (0..rank * len).map(|_| uniform(5.0) - 5.0).collect();
    let coefficients: Vec<f32> = (0..count * rank).map(|_| uniform(1.0)).collect();
    let actions: Vec<u8> = (0..count).map(|k| (k % 4) as u8).collect();
    let flip = |bytes: Vec<u8>| {
        let file = PolicyFile::parse(&bytes).unwrap();
        policy_file::with_alpha_symmetry(&file, Symmetry::YFlip).unwrap()
    };
    let low_rank = |lookahead| {
        policy_file::write_low_rank_alpha_vectors(&case, &actions, &basis, &coefficients, lookahead)
            .unwrap()
    };
    let vectors = policy_file::read_alpha_vectors(&PolicyFile::parse(&low_rank(false)).unwrap())
        .unwrap()
        .1;
    check_against_direct_evaluation(&case, &actions, &vectors, |lookahead| {
        flip(policy_file::write_alpha_vectors(&case, &actions, &vectors, lookahead).unwrap())
    });
    check_against_direct_evaluation(&case, &actions, &vectors, |lookahead| {
        flip(low_rank(lookahead))
    });
    // The i8 copy against its own dequantised vectors (the file's policy without the flip).
    let i8_file = |lookahead| {
        policy_file::write_low_rank_alpha_vectors_i8(
            &case,
            &actions,
            &basis,
            &coefficients,
            lookahead,
        )
        .unwrap()
    };
    let dequantised = policy_file::read_alpha_vectors(&PolicyFile::parse(&i8_file(false)).unwrap())
        .unwrap()
        .1;
    check_against_direct_evaluation(&case, &actions, &dequantised, |lookahead| {
        flip(i8_file(lookahead))
    });
}

/// A symmetric set's file is format version 3 and says so; taking the flip back gives the
/// original bytes; its vectors as the trainer reads them are the set and its mirrors.
#[test]
fn a_symmetric_set_round_trips_and_reads_as_its_vectors_and_their_mirrors() {
    let case = small_case();
    let len = case.grid().offsets();
    let actions = [0u8, 2, 3];
    let vectors: Vec<f32> = (0..actions.len() * len)
        .map(|i| -(i as f32) / 7.0)
        .collect();
    let plain = policy_file::write_alpha_vectors(&case, &actions, &vectors, false).unwrap();
    let file = PolicyFile::parse(&plain).unwrap();
    assert_eq!(file.version(), 1);
    let symmetric = policy_file::with_alpha_symmetry(&file, Symmetry::YFlip).unwrap();
    let sym_file = PolicyFile::parse(&symmetric).unwrap();
    assert_eq!(sym_file.version(), 3);
    assert_eq!(
        sym_file.alpha_vectors().unwrap().symmetry(),
        Symmetry::YFlip
    );
    assert_eq!(
        policy_file::with_alpha_symmetry(&sym_file, Symmetry::None).unwrap(),
        plain
    );
    let (read_actions, read) = policy_file::read_alpha_vectors(&sym_file).unwrap();
    assert_eq!(read_actions, [0, 2, 3, 0, 3, 2]);
    assert_eq!(read[..vectors.len()], vectors[..]);
    // Entry (ix, iy) of a mirror is entry (ix, 2ny-2-iy) of its vector.
    let height = 2 * usize::from(case.grid().ny()) - 1;
    for (i, &m) in read[vectors.len()..].iter().enumerate() {
        let (k, rest) = (i / len, i % len);
        let (ix, iy) = (rest / height, rest % height);
        assert_eq!(m, vectors[k * len + ix * height + (height - 1 - iy)]);
    }
}

/// Runs the file `write(lookahead)` writes, with and without lookahead, along a search of
/// `case`, checking every value, choice and score against the dense `vectors` (`actions` the
/// vectors' actions); for a file closed under the `y`-flip, against the larger of each
/// vector's values at the belief and at the belief flipped (built here, cell by cell), a
/// mirror's move flipped.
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
    let grid = case.grid();
    // How often a mirror was the best vector: a symmetric file's test must see it happen.
    let mut mirrors_chosen = 0;
    let mut symmetric = false;
    for lookahead in [false, true] {
        let bytes = write(lookahead);
        let file = PolicyFile::load(&bytes, &case).unwrap();
        let copies = file.alpha_vectors().unwrap().symmetry().copies();
        symmetric = copies == 2;
        // `max_k α_k · b` over the belief's copies: (value, vector, mirrored).
        let direct = |belief: &[f64], agent: Cell| {
            let mut best = (f64::NEG_INFINITY, 0, false);
            for mirrored in [false, true].into_iter().take(copies) {
                let b = if mirrored {
                    centred(&case, &flipped(&case, belief), flipped_cell(&case, agent))
                } else {
                    centred(&case, belief, agent)
                };
                for k in 0..count {
                    let v = dot(&vectors[k * len..(k + 1) * len], &b);
                    if v > best.0 {
                        best = (v, k, mirrored);
                    }
                }
            }
            best
        };
        let mut scratch = vec![0.0f32; AlphaVectors::<f64>::scratch_len(&file, None).unwrap()];
        let mut policy = AlphaVectors::new(&file, lik, &mut scratch, None).unwrap();
        let mut storage = vec![0.0; grid.cells()];
        let mut belief = initial_belief(&case, &lik, 1, &mut storage).unwrap();
        for step in 0..12 {
            let (want, _, _) = direct(belief.probabilities(), belief.agent());
            let got = policy.value(&belief).unwrap();
            assert!(close(f64::from(got.value), want, 1e-5), "{got:?} vs {want}");
            // The runtime's vector is a best one (near-ties may pick another than `direct`).
            let b = if got.mirrored {
                let agent = flipped_cell(&case, belief.agent());
                centred(&case, &flipped(&case, belief.probabilities()), agent)
            } else {
                centred(&case, belief.probabilities(), belief.agent())
            };
            let k = got.vector;
            assert!(close(dot(&vectors[k * len..(k + 1) * len], &b), want, 1e-5));
            mirrors_chosen += usize::from(got.mirrored);
            let chosen = policy.choose(&belief).unwrap();
            if lookahead {
                let scores = policy.lookahead_scores(&belief).unwrap();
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
                        want += direct(&weighted, cell).0;
                    }
                    assert!(
                        close(score, want, 1e-5),
                        "step {step} a {a}: {score} vs {want}"
                    );
                }
            } else {
                let action = Action::from_index(actions[k]).unwrap();
                let want = if got.mirrored {
                    action.flipped_y()
                } else {
                    action
                };
                assert_eq!(chosen, want);
            }
            let cell = grid.step_or_stay(belief.agent(), chosen);
            if belief.observe(&lik, cell, step % 2).is_err() {
                break;
            }
        }
    }
    assert_eq!(
        symmetric,
        mirrors_chosen > 0,
        "{mirrors_chosen} mirrors chosen"
    );
}

/// The belief flipped `y → ny-1-y` (storage is x-major: each column of `ny` cells reversed).
fn flipped(case: &Case, belief: &[f64]) -> Vec<f64> {
    let ny = usize::from(case.grid().ny());
    let mut out = vec![0.0; belief.len()];
    for (i, &p) in belief.iter().enumerate() {
        let s = case.grid().cell(i);
        out[usize::from(s.x) * ny + (ny - 1 - usize::from(s.y))] = p;
    }
    out
}

fn flipped_cell(case: &Case, cell: Cell) -> Cell {
    Cell::new(cell.x, case.grid().ny() - 1 - cell.y)
}
