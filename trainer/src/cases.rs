//! Case names on the command line: the four presets and OTTO's `zoo` custom case.

use anyhow::{Result, bail};
use plume_runtime::case::{Case, Preset};
use plume_runtime::grid::Grid;
use plume_runtime::model::HitModel;

/// The custom case of OTTO's pretrained network `zoo_model_2_1_4`: 19x19, `λ/Δx = 1`,
/// `RΔt = 4`, 5 hit values, `Tmax` as `isotropic-small`.
pub const ZOO_CASE: &str = "isotropic-zoo-r4";

/// A small case for tests and quick trials of the solvers: 7x7, `λ/Δx = 1`, `RΔt = 1` (as
/// `isotropic-small`), 3 hit values, start at the centre, `Tmax = 100`. Its relative POMDP has
/// 169 states, so a point-based solver converges on it in seconds.
pub const TINY_CASE: &str = "isotropic-7x7";

/// A small windy case for tests and quick trials: 21x11, the hit model of `windy-detections`
/// (`R̄ = 2.5`, `V̄ = 2`, `τ̄ = 150`, 2 hit values), start at (16, 5) (downwind, as the
/// presets' (65, 20) on 81x41), `Tmax = 400`. Searches take about 15 steps, so a learner
/// trains and is evaluated on it in seconds.
pub const TINY_WINDY_CASE: &str = "windy-21x11";

/// Every name [`case_by_name`] accepts.
pub fn case_names() -> Vec<&'static str> {
    let mut names: Vec<&'static str> = Preset::ALL.iter().map(|p| p.name()).collect();
    names.push(ZOO_CASE);
    names.push(TINY_CASE);
    names.push(TINY_WINDY_CASE);
    names
}

/// The case called `name`.
pub fn case_by_name(name: &str) -> Result<Case> {
    if let Some(preset) = Preset::from_name(name) {
        return Ok(preset.case());
    }
    if name == ZOO_CASE {
        let model = HitModel::Isotropic {
            lambda_over_dx: 1.0,
            r_dt: 4.0,
        };
        let grid = Grid::new(19, 19).expect("19x19 is a valid grid");
        return Ok(Case::new(
            grid,
            grid.centre(),
            model,
            Case::default_hit_values(&model),
            642,
        )?);
    }
    if name == TINY_CASE {
        let model = HitModel::Isotropic {
            lambda_over_dx: 1.0,
            r_dt: 1.0,
        };
        let grid = Grid::new(7, 7).expect("7x7 is a valid grid");
        return Ok(Case::new(grid, grid.centre(), model, 3, 100)?);
    }
    if name == TINY_WINDY_CASE {
        let model = HitModel::Windy {
            r_bar: 2.5,
            v_bar: 2.0,
            tau_bar: 150.0,
        };
        let grid = Grid::new(21, 11).expect("21x11 is a valid grid");
        return Ok(Case::new(
            grid,
            plume_runtime::grid::Cell::new(16, 5),
            model,
            2,
            400,
        )?);
    }
    bail!(
        "unknown case {name:?}; known cases: {}",
        case_names().join(", ")
    )
}
