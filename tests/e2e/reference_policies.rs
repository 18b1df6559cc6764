//! Entropies, `p_end`, infotaxis and space-aware objectives and chosen actions along OTTO's
//! forced-hit sequences (`reference/otto/policy_values.json`), in f64 and f32.
//!
//! Tolerance: `1e-9 · max(1, |value|)` in f64, and every chosen action is compared, exact ties
//! included (they exercise the "first action within 1e-10" rule). In f32, `3e-4 · max(1,
//! |value|)` on entropies and objectives (sums of a few thousand f32 terms of `b ln b`) and
//! `2e-6` on probabilities; chosen actions are compared where the reference's best score leads
//! the next legal one by more than 1e-3 or ties it exactly (closer calls are legitimately
//! decided by f32 rounding).

use plume_runtime::Real;
use plume_runtime::grid::{Action, Cell};
use plume_runtime::model::Likelihood;
use plume_runtime::policy::{Infotaxis, Policy, SpaceAwareInfotaxis};
use plume_runtime::prior::initial_belief;
use plume_tests::{cell_of, close, floats, load_json, reference_case};
use serde_json::Value;

struct Tolerances {
    score: f64,
    probability: f64,
    /// Compare chosen actions only when the best score leads by more than this.
    action_margin: f64,
}

const F64: Tolerances = Tolerances {
    score: 1e-9,
    probability: 1e-9,
    action_margin: f64::NEG_INFINITY,
};
const F32: Tolerances = Tolerances {
    score: 3e-4,
    probability: 2e-6,
    action_margin: 1e-3,
};

/// The lead of the best (lowest) legal score over the second best.
fn lead(scores: &[f64], legal: &[bool]) -> f64 {
    let mut sorted: Vec<f64> = scores
        .iter()
        .zip(legal)
        .filter(|&(_, &l)| l)
        .map(|(&s, _)| s)
        .collect();
    sorted.sort_by(f64::total_cmp);
    if sorted.len() < 2 {
        f64::INFINITY
    } else {
        sorted[1] - sorted[0]
    }
}

fn replay<T: Real>(key: &str, steps: &[Value], tol: &Tolerances) {
    let case = reference_case(key);
    let grid = case.grid();
    let n = Likelihood::<T>::table_len(&case);
    let (mut table, mut logs) = (vec![T::ZERO; n], vec![T::ZERO; n]);
    let lik = Likelihood::build_with_log(&case, &mut table, &mut logs).unwrap();
    let mut storage = vec![T::ZERO; grid.cells()];
    let mut belief = initial_belief(&case, &lik, 1, &mut storage).unwrap();
    let (mut s1, mut s2) = (vec![T::ZERO; grid.cells()], vec![T::ZERO; grid.cells()]);
    let mut infotaxis = Infotaxis::new(lik, &mut s1).unwrap();
    let mut space_aware = SpaceAwareInfotaxis::new(lik, &mut s2).unwrap();

    for step in steps {
        let at = format!("{key} step {}", step["step"]);
        assert_eq!(
            belief.agent(),
            cell_of(&step["agent_0based"]),
            "{at}: agent"
        );
        let entropy = belief.entropy_bits().to_f64();
        assert!(
            close(entropy, step["entropy_bits"].as_f64().unwrap(), tol.score),
            "{at}: H = {entropy}"
        );
        let max = belief
            .probabilities()
            .iter()
            .fold(0.0f64, |m, v| m.max(v.to_f64()));
        assert!(
            close(max, step["belief_max"].as_f64().unwrap(), tol.probability),
            "{at}: max"
        );

        let legal: Vec<bool> = Action::ALL
            .iter()
            .map(|&a| grid.step(belief.agent(), a).is_some())
            .collect();
        for (a, expected) in floats(&step["p_end_per_action"]).into_iter().enumerate() {
            let cell = grid.step_or_stay(belief.agent(), Action::ALL[a]);
            let got = belief.p_end(cell).to_f64();
            assert!(
                close(got, expected, tol.probability),
                "{at}: p_end[{a}] = {got}"
            );
        }

        let checks: [(&str, &str, Vec<Option<T>>, Action); 2] = [
            (
                "infotaxis_expected_entropy_minus_current(per action; min is chosen)",
                "infotaxis_action",
                infotaxis.scores(&belief).unwrap().to_vec(),
                infotaxis.choose(&belief).unwrap(),
            ),
            (
                "sai_objective(per action; min is chosen)",
                "sai_action",
                space_aware.scores(&belief).unwrap().to_vec(),
                space_aware.choose(&belief).unwrap(),
            ),
        ];
        for (scores_key, action_key, got, chosen) in checks {
            let expected = floats(&step[scores_key]);
            for (a, (g, e)) in got.iter().zip(&expected).enumerate() {
                let g = g.expect("reference steps stay off the edges").to_f64();
                assert!(
                    close(g, *e, tol.score),
                    "{at}: {action_key} score[{a}] = {g}, expected {e}"
                );
            }
            let lead = lead(&expected, &legal);
            if lead > tol.action_margin || lead == 0.0 {
                assert_eq!(
                    chosen.index() as u64,
                    step[action_key].as_u64().unwrap(),
                    "{at}: {action_key}"
                );
            }
        }

        // The cancellation-free form (what f32 infotaxis decides with) is the same quantity:
        // without the reference's floor on single cells, within 1e-6 (relative) in f64.
        let mut log_b = vec![T::ZERO; grid.cells()];
        belief.log_into(&mut log_b).unwrap();
        let expected =
            floats(&step["infotaxis_expected_entropy_minus_current(per action; min is chosen)"]);
        for (a, e) in expected.iter().enumerate() {
            let cell = grid.step_or_stay(belief.agent(), Action::ALL[a]);
            let got = belief
                .entropy_change_bits(&lik, cell, &log_b)
                .unwrap()
                .to_f64();
            assert!(
                close(got, *e, tol.score.max(1e-6)),
                "{at}: entropy change [{a}] = {got}, expected {e}"
            );
        }

        let Some(action) = step.get("then_action") else {
            break;
        };
        let action = Action::from_index(action.as_u64().unwrap() as u8).unwrap();
        let cell: Cell = grid.step_or_stay(belief.agent(), action);
        let p_end = belief.p_end(cell).to_f64();
        assert!(
            close(p_end, step["then_p_end"].as_f64().unwrap(), tol.probability),
            "{at}: then_p_end"
        );
        let hit = step["then_forced_hit"].as_u64().unwrap() as usize;
        belief.observe(&lik, cell, hit).unwrap();
    }
}

fn replay_all<T: Real>(tol: &Tolerances) {
    let fixture = load_json("reference/otto/policy_values.json");
    let mut replayed = 0;
    for (key, steps) in fixture.as_object().unwrap() {
        if let Some(steps) = steps.as_array() {
            replay::<T>(key, steps, tol);
            replayed += 1;
        }
    }
    assert_eq!(replayed, 5);
}

#[test]
fn policy_values_f64() {
    replay_all::<f64>(&F64);
}

#[test]
fn policy_values_f32() {
    replay_all::<f32>(&F32);
}

/// Infotaxis scores on `windy-rare` for `belief` in f64 (the reference's sums) and f32 (the
/// cancellation-free form), with the agent at `agent`.
fn far_scores(probabilities: &[f64], agent: Cell) -> ([Option<f64>; 4], [Option<f64>; 4]) {
    fn scores<T: Real>(probabilities: &[f64], agent: Cell) -> [Option<f64>; 4] {
        let case = plume_runtime::case::Preset::WindyRare.case();
        let n = Likelihood::<T>::table_len(&case);
        let (mut table, mut logs) = (vec![T::ZERO; n], vec![T::ZERO; n]);
        let lik = Likelihood::build_with_log(&case, &mut table, &mut logs).unwrap();
        let mut storage: Vec<T> = probabilities.iter().map(|&p| T::from_f64(p)).collect();
        let belief =
            plume_runtime::belief::Belief::from_storage_checked(case.grid(), agent, &mut storage)
                .unwrap();
        let mut scratch = vec![T::ZERO; case.grid().cells()];
        let mut infotaxis = Infotaxis::new(lik, &mut scratch).unwrap();
        infotaxis
            .scores(&belief)
            .unwrap()
            .map(|s| s.map(Real::to_f64))
    }
    (
        scores::<f64>(probabilities, agent),
        scores::<f32>(probabilities, agent),
    )
}

/// Far from where the source may be, a move teaches almost nothing: on `windy-rare`, with the
/// source known to be in a 5 x 5 patch and the agent well away from it, infotaxis' scores
/// are 1e-6 bits or less (26 such cells here, down to 1e-9 bits, a five-hundredth of `f32`'s
/// resolution of 5e-7 at the belief's 4.6 bits of entropy). Summed the reference's way, f32 made such scores equal to its rounding
/// (every move tied and the first won: searches drifted to an edge and stayed there, 0.60 %
/// failures on `windy-rare` against f64's 0.18 %). The f32 scores must agree with f64's to 1 %
/// of the largest, and choose the same move.
#[test]
fn f32_infotaxis_resolves_nearly_uninformative_moves() {
    let case = plume_runtime::case::Preset::WindyRare.case();
    let grid = case.grid();
    let patch = |c: Cell| (60..65).contains(&c.x) && (18..23).contains(&c.y);
    let belief: Vec<f64> = (0..grid.cells())
        .map(|i| if patch(grid.cell(i)) { 1.0 / 25.0 } else { 0.0 })
        .collect();
    let mut checked = 0;
    for x in (0..grid.nx()).step_by(3) {
        for y in (0..grid.ny()).step_by(4) {
            let agent = Cell::new(x, y);
            let (reference, single) = far_scores(&belief, agent);
            let legal: Vec<f64> = reference.iter().flatten().copied().collect();
            let largest = legal.iter().fold(0.0f64, |m, s| m.max(s.abs()));
            let spread = legal.iter().fold(f64::NEG_INFINITY, |m, &s| m.max(s))
                - legal.iter().fold(f64::INFINITY, |m, &s| m.min(s));
            // Nearly uninformative moves, told apart in f64 by more than its tie rule.
            if largest > 1e-6 || spread < 1e-9 {
                continue;
            }
            checked += 1;
            for (r, s) in reference.iter().zip(&single) {
                if let (Some(r), Some(s)) = (r, s) {
                    assert!(
                        (r - s).abs() <= 0.01 * largest,
                        "agent {agent}: f32 {single:?} against f64 {reference:?}"
                    );
                }
            }
            let best = |scores: &[Option<f64>; 4]| {
                let min = scores
                    .iter()
                    .flatten()
                    .fold(f64::INFINITY, |m, &s| m.min(s));
                scores.iter().position(|s| *s == Some(min)).unwrap()
            };
            assert_eq!(best(&reference), best(&single), "agent {agent}");
        }
    }
    assert!(checked >= 10, "only {checked} far cells found");
}
