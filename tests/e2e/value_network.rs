//! OTTO's pretrained network `zoo_model_2_1_4`, imported from its Keras HDF5 file into a plume
//! policy file and run by the runtime, against OTTO's own outputs
//! (`reference/otto/zoo_values.json` on every b0, and the zoo block of `policy_values.json`
//! along a forced-hit sequence).
//!
//! Tolerance: `1e-4 · max(1, |value|)` on `V` and `Q` (the network runs in f32, as Keras ran
//! it; the largest deviation seen is printed by the test), and the chosen action is compared
//! wherever the reference's best `Q` leads the second by more than 1e-3 or ties it to 1e-9.

use plume_runtime::file::{PolicyFile, WeightType};
use plume_runtime::grid::{Action, Cell};
use plume_runtime::model::Likelihood;
use plume_runtime::policy::{Policy, ValueNetwork};
use plume_runtime::prior::initial_belief;
use plume_tests::{cell_of, close, fixtures_dir, floats, load_json, zoo_case};
use plume_trainer::io::{otto_keras, policy_file};
use serde_json::Value;

const TOLERANCE: f64 = 1e-4;

/// The zoo network as a plume policy file (`Symmetry::D4`, as OTTO evaluates it).
pub fn zoo_policy_file(weights: WeightType) -> Vec<u8> {
    let path = fixtures_dir().join("reference/otto-zoo/zoo_model_2_1_4.h5");
    let case = zoo_case();
    let net =
        otto_keras::read_network(&path, policy_file::default_symmetry(&case)).expect("zoo weights");
    policy_file::write_network(&case, &net, weights).expect("writes")
}

fn check(what: &str, got: f64, want: f64, worst: &mut f64) {
    *worst = worst.max((got - want).abs() / want.abs().max(1.0));
    assert!(
        close(got, want, TOLERANCE),
        "{what}: {got} vs reference {want}"
    );
}

#[test]
fn zoo_network_reproduces_otto_on_b0() {
    let case = zoo_case();
    let bytes = zoo_policy_file(WeightType::F32);
    let file = PolicyFile::load(&bytes, &case).unwrap();
    let reference = load_json("reference/otto/zoo_values.json");
    let n = Likelihood::<f64>::table_len(&case);
    let mut table = vec![0.0; n];
    let lik = Likelihood::build(&case, &mut table).unwrap();
    let mut scratch = vec![0.0f32; ValueNetwork::<f64>::scratch_len(&file).unwrap()];
    let mut policy = ValueNetwork::new(&file, lik, &mut scratch).unwrap();
    let mut worst = 0.0f64;
    for h0 in 1..=4usize {
        let r = &reference[format!("h0={h0}")];
        let mut storage = vec![0.0; case.grid().cells()];
        let belief = initial_belief(&case, &lik, h0, &mut storage).unwrap();
        let v_raw = policy.value(&belief, false).unwrap();
        check(
            "V raw",
            f64::from(v_raw),
            r["V_b0_raw"].as_f64().unwrap(),
            &mut worst,
        );
        let v_sym = policy.value(&belief, true).unwrap();
        check(
            "V sym",
            f64::from(v_sym),
            r["V_b0_sym_avg"].as_f64().unwrap(),
            &mut worst,
        );
        let q = policy.q_values(&belief).unwrap();
        for (a, want) in floats(&r["expected_value_per_action(sym_avg)"])
            .into_iter()
            .enumerate()
        {
            check(&format!("h0={h0} Q[{a}]"), q[a], want, &mut worst);
        }
        let want = r["action_chosen(first within 1e-10 of min, as OTTO)"]
            .as_u64()
            .unwrap() as usize;
        assert_eq!(policy.choose(&belief).unwrap().index(), want, "h0={h0}");
    }
    eprintln!("zoo b0: largest relative deviation {worst:.2e}");
}

#[test]
fn zoo_network_follows_otto_along_a_forced_hit_sequence() {
    let case = zoo_case();
    let bytes = zoo_policy_file(WeightType::F32);
    let file = PolicyFile::load(&bytes, &case).unwrap();
    let reference = load_json("reference/otto/policy_values.json");
    let steps = reference["isotropic-lambda1-R4_h0=1_with_zoo_model_2_1_4"]
        .as_array()
        .unwrap();
    let n = Likelihood::<f64>::table_len(&case);
    let mut table = vec![0.0; n];
    let lik = Likelihood::build(&case, &mut table).unwrap();
    let mut scratch = vec![0.0f32; ValueNetwork::<f64>::scratch_len(&file).unwrap()];
    let mut policy = ValueNetwork::new(&file, lik, &mut scratch).unwrap();
    let mut storage = vec![0.0; case.grid().cells()];
    let mut belief = initial_belief(&case, &lik, 1, &mut storage).unwrap();
    let mut worst = 0.0f64;
    let mut compared = 0;
    for step in steps {
        assert_eq!(belief.agent(), cell_of(&step["agent_0based"]));
        let raw = policy.value(&belief, false).unwrap();
        check(
            "V raw",
            f64::from(raw),
            step["zoo214_V_raw"].as_f64().unwrap(),
            &mut worst,
        );
        let sym = policy.value(&belief, true).unwrap();
        check(
            "V sym",
            f64::from(sym),
            step["zoo214_V_sym_avg"].as_f64().unwrap(),
            &mut worst,
        );
        let want = floats(&step["zoo214_expected_value_per_action(sym_avg)"]);
        let q = policy.q_values(&belief).unwrap();
        for a in 0..4 {
            check(&format!("Q[{a}]"), q[a], want[a], &mut worst);
        }
        let mut sorted = want.clone();
        sorted.sort_by(f64::total_cmp);
        // The rule: the first action within the tie tolerance of the minimum.
        let best = want.iter().position(|&w| w - sorted[0] < 1e-9).unwrap();
        if sorted[1] - sorted[0] > 1e-3 || sorted[1] - sorted[0] < 1e-9 {
            assert_eq!(policy.choose(&belief).unwrap().index(), best);
            compared += 1;
        }
        let Some(action) = step.get("then_action").and_then(Value::as_u64) else {
            break;
        };
        let hit = step["then_forced_hit"].as_u64().unwrap() as usize;
        let action = Action::from_index(action as u8).unwrap();
        let cell: Cell = case.grid().step_or_stay(belief.agent(), action);
        belief.observe(&lik, cell, hit).unwrap();
    }
    assert!(compared >= 2, "only {compared} decisions compared");
    eprintln!(
        "zoo sequence: {} steps, largest relative deviation {worst:.2e}",
        steps.len()
    );
}

#[test]
fn i8_zoo_network_decides_like_f32_on_b0() {
    let case = zoo_case();
    let n = Likelihood::<f64>::table_len(&case);
    let mut table = vec![0.0; n];
    let lik = Likelihood::build(&case, &mut table).unwrap();
    let (f32_bytes, i8_bytes) = (
        zoo_policy_file(WeightType::F32),
        zoo_policy_file(WeightType::I8),
    );
    assert!(i8_bytes.len() * 3 < f32_bytes.len());
    let (f, q) = (
        PolicyFile::load(&f32_bytes, &case).unwrap(),
        PolicyFile::load(&i8_bytes, &case).unwrap(),
    );
    let mut s1 = vec![0.0f32; ValueNetwork::<f64>::scratch_len(&f).unwrap()];
    let mut s2 = vec![0.0f32; ValueNetwork::<f64>::scratch_len(&q).unwrap()];
    let mut full = ValueNetwork::new(&f, lik, &mut s1).unwrap();
    let mut quant = ValueNetwork::new(&q, lik, &mut s2).unwrap();
    for h0 in 1..=4 {
        let mut storage = vec![0.0; case.grid().cells()];
        let belief = initial_belief(&case, &lik, h0, &mut storage).unwrap();
        let (a, b) = (
            full.value(&belief, true).unwrap(),
            quant.value(&belief, true).unwrap(),
        );
        // Per-channel i8 keeps V within a few percent.
        assert!((a - b).abs() < 0.05 * a.abs(), "h0={h0}: {a} vs {b}");
    }
}

/// A straightforward value network, for comparison: builds every successor belief, its
/// agent-centred input and every symmetric copy, and runs the layers in f64.
fn naive_q(
    case: &plume_runtime::case::Case,
    net: &policy_file::Network,
    belief: &[f64],
    agent: Cell,
    lik: &Likelihood<'_, f64>,
) -> [f64; 4] {
    let grid = case.grid();
    let (nx, ny) = (i32::from(grid.nx()), i32::from(grid.ny()));
    let (wx, wy) = (2 * nx - 1, 2 * ny - 1);
    let forward = |input: &[f64]| -> f64 {
        let mut x = input.to_vec();
        for (l, layer) in net.layers.iter().enumerate() {
            let mut y: Vec<f64> = layer.bias.iter().map(|&b| f64::from(b)).collect();
            for (i, &xi) in x.iter().enumerate() {
                for (o, yo) in y.iter_mut().enumerate() {
                    *yo += xi * f64::from(layer.kernel[i * layer.outputs + o]);
                }
            }
            if l + 1 < net.layers.len() {
                y.iter_mut().for_each(|v| *v = v.max(0.0));
            }
            x = y;
        }
        x[0]
    };
    let mut q = [1.0; 4];
    for (a, q) in q.iter_mut().enumerate() {
        let cell = grid.step_or_stay(agent, Action::from_index(a as u8).unwrap());
        for h in 0..case.hit_values() {
            let mut successor = vec![0.0; grid.cells()];
            let mut p = 0.0;
            for (i, s) in successor.iter_mut().enumerate() {
                *s = belief[i] * lik.get(h, cell, grid.cell(i)).unwrap();
                p += *s;
            }
            let p = p.max(1e-10);
            let copies = net.symmetry.copies();
            let mut v = 0.0;
            for g in 0..copies {
                let mut input = vec![0.0; (wx * wy) as usize];
                for (r, x) in input.iter_mut().enumerate() {
                    let (rx, ry) = (r as i32 / wy - (nx - 1), r as i32 % wy - (ny - 1));
                    let (ux, uy) = net.symmetry.apply(g, rx, ry);
                    let (sx, sy) = (i32::from(cell.x) + ux, i32::from(cell.y) + uy);
                    if (0..nx).contains(&sx) && (0..ny).contains(&sy) {
                        // The runtime feeds the network f32 inputs.
                        *x = f64::from((successor[(sx * ny + sy) as usize] / p) as f32);
                    }
                }
                v += forward(&input);
            }
            *q += p * v / copies as f64;
        }
    }
    q
}

fn random_network(
    inputs: usize,
    hidden: &[usize],
    symmetry: plume_runtime::grid::Symmetry,
    seed: u64,
) -> policy_file::Network {
    use rand_core::{RngCore, SeedableRng};
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
    let mut uniform = move || (rng.next_u32() as f64 / u32::MAX as f64 * 2.0 - 1.0) as f32;
    let mut widths = vec![inputs];
    widths.extend_from_slice(hidden);
    widths.push(1);
    let layers = widths
        .windows(2)
        .map(|w| policy_file::Dense {
            inputs: w[0],
            outputs: w[1],
            kernel: (0..w[0] * w[1])
                .map(|_| uniform() * (3.0 / w[0] as f32).sqrt())
                .collect(),
            bias: (0..w[1]).map(|_| 0.1 + 0.1 * uniform()).collect(),
        })
        .collect();
    policy_file::Network { layers, symmetry }
}

/// The runtime's batched, window-gathering network against the naive one, on beliefs along a
/// search, with every averaging group (and without the averaging) and odd layer widths
/// (partial blocks and groups).
#[test]
fn batched_network_matches_naive_evaluation() {
    use plume_runtime::case::{Case, Preset};
    use plume_runtime::grid::{Grid, Symmetry};
    use plume_runtime::model::HitModel;
    let iso = {
        let model = HitModel::Isotropic {
            lambda_over_dx: 1.5,
            r_dt: 2.0,
        };
        let grid = Grid::new(7, 7).unwrap();
        Case::new(grid, grid.centre(), model, 3, 100).unwrap()
    };
    let windy = {
        let grid = Grid::new(9, 5).unwrap();
        let model = *Preset::WindyDetections.case().hit_model();
        Case::new(grid, Cell::new(6, 2), model, 2, 100).unwrap()
    };
    for (case, symmetry, hidden) in [
        (iso, Symmetry::D4, vec![19, 5]),
        (iso, Symmetry::None, vec![33]),
        (windy, Symmetry::YFlip, vec![17, 16, 3]),
        (windy, Symmetry::None, vec![]),
    ] {
        for weights in [WeightType::F32, WeightType::I8] {
            let net = random_network(case.grid().offsets(), &hidden, symmetry, 7);
            let bytes = policy_file::write_network(&case, &net, weights).unwrap();
            let file = PolicyFile::load(&bytes, &case).unwrap();
            // The naive evaluation runs the weights as stored (dequantised for i8).
            let (net, _) = policy_file::read_network(&file).unwrap();
            let mut table = vec![0.0; Likelihood::<f64>::table_len(&case)];
            let lik = Likelihood::build(&case, &mut table).unwrap();
            let mut scratch = vec![0.0f32; ValueNetwork::<f64>::scratch_len(&file).unwrap()];
            let mut policy = ValueNetwork::new(&file, lik, &mut scratch).unwrap();
            let mut storage = vec![0.0; case.grid().cells()];
            let mut belief = initial_belief(&case, &lik, 1, &mut storage).unwrap();
            // A walk toward a corner and back, so windows hit every edge.
            let moves = [0u8, 0, 2, 2, 0, 1, 1, 1, 3, 3, 3, 3, 1, 1, 1];
            let hits = [0usize, 1, 0, 0, 1, 0, 2, 0, 0, 1, 0, 0, 1, 0, 0];
            for (&m, &h) in moves.iter().zip(&hits) {
                let want = naive_q(&case, &net, belief.probabilities(), belief.agent(), &lik);
                let got = policy.q_values(&belief).unwrap();
                for a in 0..4 {
                    assert!(
                        close(got[a], want[a], 1e-5),
                        "{symmetry:?} {hidden:?} {weights:?} at {}: Q[{a}] {} vs naive {}",
                        belief.agent(),
                        got[a],
                        want[a]
                    );
                }
                // Without averaging: the naive network on the identity copy alone.
                if symmetry != Symmetry::None {
                    policy.set_averaging(false);
                    let single = policy_file::Network {
                        symmetry: Symmetry::None,
                        ..net.clone()
                    };
                    let want =
                        naive_q(&case, &single, belief.probabilities(), belief.agent(), &lik);
                    let got = policy.q_values(&belief).unwrap();
                    for a in 0..4 {
                        assert!(
                            close(got[a], want[a], 1e-5),
                            "{symmetry:?} {weights:?} without averaging: Q[{a}] {} vs {}",
                            got[a],
                            want[a]
                        );
                    }
                    policy.set_averaging(true);
                }
                let cell = case
                    .grid()
                    .step_or_stay(belief.agent(), Action::from_index(m).unwrap());
                let h = h.min(case.hit_values() - 1);
                if belief.observe(&lik, cell, h).is_err() {
                    break;
                }
            }
        }
    }
}

/// The committed firmware fixture is exactly what the importer writes today (so a format
/// change cannot leave the no_std example on a stale file), and reads back bit-exactly.
#[test]
fn committed_i8_zoo_fixture_is_what_the_importer_writes() {
    let committed =
        std::fs::read(fixtures_dir().join("policies/zoo_model_2_1_4-i8.plume")).unwrap();
    assert_eq!(zoo_policy_file(WeightType::I8), committed);
    let file = PolicyFile::load(&committed, &zoo_case()).unwrap();
    let (net, weights) = policy_file::read_network(&file).unwrap();
    assert_eq!(
        policy_file::write_network(&zoo_case(), &net, weights).unwrap(),
        committed
    );
}

/// An overflow inside the network (finite but huge weights) is reported, not hidden by the
/// ReLU as a 0 that then looks like a normal value.
#[test]
fn overflow_inside_the_network_is_an_error() {
    use plume_runtime::case::Case;
    use plume_runtime::grid::{Grid, Symmetry};
    use plume_runtime::model::HitModel;
    use plume_runtime::policy::PolicyError;
    let grid = Grid::new(5, 5).unwrap();
    let model = HitModel::Isotropic {
        lambda_over_dx: 1.0,
        r_dt: 1.0,
    };
    let case = Case::new(grid, grid.centre(), model, 3, 50).unwrap();
    let inputs = grid.offsets();
    // Two hidden units both overflow to +inf; the next layer computes inf - inf = NaN, and a
    // bias after that would make a NaN-swallowing ReLU return a plausible 7.
    let net = policy_file::Network {
        layers: vec![
            policy_file::Dense {
                inputs,
                outputs: 2,
                kernel: vec![3e38; inputs * 2],
                bias: vec![3e38; 2],
            },
            policy_file::Dense {
                inputs: 2,
                outputs: 1,
                kernel: vec![1.0, -1.0],
                bias: vec![0.0],
            },
            policy_file::Dense {
                inputs: 1,
                outputs: 1,
                kernel: vec![1.0],
                bias: vec![7.0],
            },
        ],
        symmetry: Symmetry::None,
    };
    let bytes = policy_file::write_network(&case, &net, WeightType::F32).unwrap();
    let file = PolicyFile::load(&bytes, &case).unwrap();
    let mut table = vec![0.0; Likelihood::<f64>::table_len(&case)];
    let lik = Likelihood::build(&case, &mut table).unwrap();
    let mut scratch = vec![0.0f32; ValueNetwork::<f64>::scratch_len(&file).unwrap()];
    let mut policy = ValueNetwork::new(&file, lik, &mut scratch).unwrap();
    let mut storage = vec![0.0; grid.cells()];
    let belief = initial_belief(&case, &lik, 1, &mut storage).unwrap();
    assert_eq!(policy.value(&belief, false), Err(PolicyError::NonFinite));
    assert_eq!(policy.choose(&belief), Err(PolicyError::NonFinite));
}

/// On a belief symmetric under D4, the four moves' `Q`s are equal up to f32 rounding, which
/// grows with the value: the first move must win whatever the scale (a relative tie rule).
#[test]
fn symmetric_moves_tie_at_every_value_scale() {
    use plume_runtime::case::Preset;
    use plume_runtime::grid::Symmetry;
    let case = Preset::IsotropicLarge.case();
    let mut table = vec![0.0; Likelihood::<f64>::table_len(&case)];
    let lik = Likelihood::build(&case, &mut table).unwrap();
    // Values of about 1, 100 and 2000 steps (the output bias sets the scale; f32 rounding of
    // the output grows with it, to about 1e-4 at 2000).
    for (seed, scale) in [(1u64, 1.0f32), (2, 100.0), (3, 2000.0)] {
        let mut net = random_network(case.grid().offsets(), &[32], Symmetry::D4, seed);
        let last = net.layers.last_mut().unwrap();
        last.bias[0] = scale;
        let bytes = policy_file::write_network(&case, &net, WeightType::F32).unwrap();
        let file = PolicyFile::load(&bytes, &case).unwrap();
        let mut scratch = vec![0.0f32; ValueNetwork::<f64>::scratch_len(&file).unwrap()];
        let mut policy = ValueNetwork::new(&file, lik, &mut scratch).unwrap();
        for h0 in 1..=3 {
            let mut storage = vec![0.0; case.grid().cells()];
            let belief = initial_belief(&case, &lik, h0, &mut storage).unwrap();
            let q = policy.q_values(&belief).unwrap();
            assert_eq!(
                policy.choose(&belief).unwrap(),
                Action::XMinus,
                "h0={h0} scale {scale}: Q {q:?}"
            );
        }
    }
}
