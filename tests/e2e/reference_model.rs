//! The hit model and `B0` against OTTO's values (`reference/otto/model_values.json`).
//!
//! Tolerance: `1e-9 · max(1, |value|)` in f64 (the agreement the reference conventions allow;
//! most values agree to 1e-14), `2e-6 · max(1, |value|)` in f32 (a few f32 ulps of a sum).

use plume_runtime::Real;
use plume_runtime::belief::Belief;
use plume_runtime::case::Preset;
use plume_runtime::grid::Cell;
use plume_runtime::model::{Likelihood, lumped_poisson};
use plume_runtime::prior::{InitialHits, initial_belief};
use plume_tests::{close, load_json, parse_pair, reference_case};
use serde_json::Value;

const F64_TOL: f64 = 1e-9;
const F32_TOL: f64 = 2e-6;

fn check_case<T: Real>(key: &str, data: &Value, tol: f64) {
    let case = reference_case(key);
    assert_eq!(
        case.hit_values() as u64,
        data["Nhits"].as_u64().unwrap(),
        "{key}"
    );
    let start = data["agent_start_0based"].as_array().unwrap();
    assert_eq!(u64::from(case.start().x), start[0].as_u64().unwrap());
    assert_eq!(u64::from(case.start().y), start[1].as_u64().unwrap());
    if let Some(lambda_bar) = data.get("lambda_bar") {
        assert!(close(
            case.hit_model().lambda_bar().unwrap(),
            lambda_bar.as_f64().unwrap(),
            1e-15
        ));
    }

    let mut table = vec![T::ZERO; Likelihood::<T>::table_len(&case)];
    let lik = Likelihood::build(&case, &mut table).unwrap();
    for (offset, v) in data["offsets_agent_minus_source"].as_object().unwrap() {
        let (rx, ry) = parse_pair(offset);
        let mu = case.hit_model().mean_hits(rx, ry);
        assert!(
            close(mu, v["mu"].as_f64().unwrap(), F64_TOL),
            "{key} mu{offset}: {mu}"
        );
        let pr = lumped_poisson(mu, case.hit_values());
        // The table, for an agent and a source both on the grid with agent - source = r.
        let agent = Cell::new(rx.max(0) as u16, ry.max(0) as u16);
        let source = Cell::new(
            (i32::from(agent.x) - rx) as u16,
            (i32::from(agent.y) - ry) as u16,
        );
        for (h, expected) in v["Pr_h"].as_array().unwrap().iter().enumerate() {
            let expected = expected.as_f64().unwrap();
            assert!(
                close(pr[h], expected, F64_TOL),
                "{key} Pr({h}|{offset}) = {}",
                pr[h]
            );
            let tabulated = lik.get(h, agent, source).unwrap().to_f64();
            assert!(
                close(tabulated, expected, tol),
                "{key} table Pr({h}|{offset}) = {tabulated}"
            );
        }
    }

    let b0 = InitialHits::of(&case);
    if let Some(pr_h0) = data.get("Pr_h0") {
        for (h, expected) in pr_h0.as_object().unwrap() {
            let h: usize = h.parse().unwrap();
            assert!(
                close(b0.probability(h), expected.as_f64().unwrap(), F64_TOL),
                "{key} Pr(h0={h})"
            );
        }
        let total: f64 = b0.iter().map(|(_, p)| p).sum();
        assert!((total - 1.0).abs() < 1e-12);
    } else {
        assert_eq!(
            b0.iter().collect::<Vec<_>>(),
            vec![(1, 1.0)],
            "{key}: windy B0 is h0 = 1"
        );
    }

    // b0 for each listed h0 (windy files list one belief directly).
    let beliefs: Vec<(usize, &Value)> = if data["b0"].get("cells_0based").is_some() {
        vec![(1, &data["b0"])]
    } else {
        data["b0"]
            .as_object()
            .unwrap()
            .iter()
            .map(|(h, v)| (h.parse().unwrap(), v))
            .collect()
    };
    for (h0, expected) in beliefs {
        let mut storage = vec![T::ZERO; case.grid().cells()];
        let belief = initial_belief(&case, &lik, h0, &mut storage).unwrap();
        for (cell, p) in expected["cells_0based"].as_object().unwrap() {
            let (x, y) = parse_pair(cell);
            let got = belief.p_end(Cell::new(x as u16, y as u16)).to_f64();
            assert!(
                close(got, p.as_f64().unwrap(), tol),
                "{key} b0(h0={h0}){cell} = {got}"
            );
        }
        let p = belief.probabilities();
        let max = p
            .iter()
            .fold(T::ZERO, |m, &v| if v > m { v } else { m })
            .to_f64();
        assert!(
            close(max, expected["max"].as_f64().unwrap(), tol),
            "{key} max"
        );
        let sum: f64 = p.iter().map(|v| v.to_f64()).sum();
        assert!(close(sum, 1.0, tol * 10.0), "{key} sum {sum}");
        let entropy = belief.entropy_bits().to_f64();
        let expected_entropy = expected["entropy_bits"].as_f64().unwrap();
        assert!(
            close(entropy, expected_entropy, tol * 10.0),
            "{key} H(b0) {entropy}"
        );
        if let Some(argmax) = expected.get("argmax_first") {
            let cell = belief.most_likely_cell();
            let (x, y) = parse_pair(&argmax.to_string());
            if T::NAME == "f64" {
                assert_eq!(cell, Cell::new(x as u16, y as u16), "{key} argmax");
            }
        }
        if let Some(marginal) = expected.get("marginal_x_sum_over_y_first10") {
            let ny = usize::from(case.grid().ny());
            for (x, m) in marginal.as_array().unwrap().iter().enumerate() {
                let got: f64 = p[x * ny..(x + 1) * ny].iter().map(|v| v.to_f64()).sum();
                assert!(close(got, m.as_f64().unwrap(), tol), "{key} marginal x={x}");
            }
        }
    }

    if let Some(predictive) = data.get("prior_predictive_Pr_h_at_start_uniform_prior") {
        let mut storage = vec![T::ZERO; case.grid().cells()];
        let uniform = Belief::uniform(case.grid(), case.start(), &mut storage).unwrap();
        let pr = uniform.hit_probabilities(&lik, case.start()).unwrap();
        for (h, expected) in predictive.as_array().unwrap().iter().enumerate() {
            assert!(
                close(pr[h].to_f64(), expected.as_f64().unwrap(), tol),
                "{key} predictive {h}"
            );
        }
    }
}

fn check_all<T: Real>(tol: f64) {
    let fixture = load_json("reference/otto/model_values.json");
    let cases = fixture.as_object().unwrap();
    assert_eq!(cases.len(), 4);
    for (key, data) in cases {
        check_case::<T>(key, data, tol);
    }
}

#[test]
fn model_values_f64() {
    check_all::<f64>(F64_TOL);
}

#[test]
fn model_values_f32() {
    check_all::<f32>(F32_TOL);
}

/// A detection is never impossible where the source could cause it: every `Pr(h | r)` at an
/// offset with a positive mean is positive in the table, in both precisions, for every paper
/// case. (Computed by subtraction, as the reference does, the lumped top value was exactly 0 at
/// 45 % of `windy-rare`'s offsets.)
fn every_possible_hit_is_possible<T: Real>() {
    for preset in Preset::ALL {
        let case = preset.case();
        let mut table = vec![T::ZERO; Likelihood::<T>::table_len(&case)];
        let lik = Likelihood::build(&case, &mut table).unwrap();
        let grid = case.grid();
        let mut checked = 0;
        // From the four corners, every offset on the table is seen.
        let (ex, ey) = (grid.nx() - 1, grid.ny() - 1);
        for agent in [(0, 0), (ex, 0), (0, ey), (ex, ey)].map(|(x, y)| Cell::new(x, y)) {
            for x in 0..grid.nx() {
                for y in 0..grid.ny() {
                    let source = Cell::new(x, y);
                    let (rx, ry) = (
                        i32::from(agent.x) - i32::from(x),
                        i32::from(agent.y) - i32::from(y),
                    );
                    if (rx, ry) == (0, 0) || case.hit_model().mean_hits(rx, ry) == 0.0 {
                        continue;
                    }
                    for h in 0..case.hit_values() {
                        let p = lik.get(h, agent, source).unwrap();
                        assert!(
                            p >= T::MIN_POSITIVE,
                            "{preset:?} {}: Pr({h} | r = ({rx}, {ry})) = {p:?}",
                            T::NAME
                        );
                    }
                    checked += 1;
                }
            }
        }
        assert!(checked > 0);
    }
}

#[test]
fn every_possible_hit_is_possible_f64() {
    every_possible_hit_is_possible::<f64>();
}

#[test]
fn every_possible_hit_is_possible_f32() {
    every_possible_hit_is_possible::<f32>();
}

/// The likelihood tables the firmware reads from flash (`fixtures/tables/`) are what
/// `plume export tables --precision f32 --log` writes from today's model, byte for byte: a
/// change to the model that leaves them stale fails here (regenerate them as
/// `fixtures/README.md` says).
#[test]
fn the_bundled_table_files_are_todays_model() {
    use plume_runtime::case::NamedCase;
    use plume_runtime::model::table_file::{read_table_file, table_file_len, write_table_file};
    for (case, name) in [
        (
            NamedCase::Paper(Preset::IsotropicSmall),
            "isotropic-small-f32.lik",
        ),
        (NamedCase::Windy21x11, "windy-21x11-f32.lik"),
    ] {
        let case = case.case();
        let n = Likelihood::<f32>::table_len(&case);
        let (mut table, mut log) = (vec![0.0f32; n], vec![0.0f32; n]);
        let lik = Likelihood::build_with_log(&case, &mut table, &mut log).unwrap();
        let mut bytes = vec![0; table_file_len(&lik, &case)];
        write_table_file(&lik, &case, &mut bytes).unwrap();
        let path = plume_tests::fixtures_dir().join("tables").join(name);
        let bundled = std::fs::read(&path).unwrap();
        assert!(bundled == bytes, "{} is stale", path.display());
        let (mut t, mut l) = (vec![0.0f32; n], vec![0.0f32; n]);
        read_table_file(&case, &bundled, &mut t, Some(&mut l)).unwrap();
        assert_eq!(t, table);
        assert_eq!(l, log);
    }
}
