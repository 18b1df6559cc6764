//! A search case: grid, agent start, hit model, number of hit values, `Tmax`.
//!
//! The paper's four benchmark cases are [`Preset`]s with stable names; they and three small
//! cases for tests and trials are the [`NamedCase`]s. Any other case is built with
//! [`Case::new`], which validates it once so that everything downstream can rely on it.
//!
//! ```
//! use plume_runtime::case::Preset;
//! let case = Preset::from_name("windy-rare").unwrap().case();
//! assert_eq!((case.grid().nx(), case.grid().ny()), (81, 41));
//! assert_eq!(case.hit_values(), 2);
//! assert_eq!(case.t_max(), 10_000);
//! ```

use crate::grid::{Cell, Grid};
use crate::model::{HitModel, MAX_HIT_VALUES, ModelError};
use core::fmt;

/// A validated search case.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub struct Case {
    grid: Grid,
    start: Cell,
    hit_model: HitModel,
    hit_values: u8,
    t_max: u32,
}

impl Case {
    /// A case from its parameters. `hit_values` is `hmax + 1` (2..=[`MAX_HIT_VALUES`]); `t_max`
    /// is the step budget after which an episode counts as a failure.
    pub fn new(
        grid: Grid,
        start: Cell,
        hit_model: HitModel,
        hit_values: u8,
        t_max: u32,
    ) -> Result<Case, ModelError> {
        hit_model.validate()?;
        // The largest mean hit rates on this grid, at distance 1 and (the windy kernel is
        // log-convex along the wind) at the far downwind end, must be finite: an isotropic
        // lambda_over_dx just above 0.5 makes ln(2 lambda) vanish.
        let far = i32::from(grid.nx()) - 1;
        if [(1, 0), (0, 1), (far.max(1), 0)]
            .into_iter()
            .any(|(rx, ry)| !hit_model.mean_hits(rx, ry).is_finite())
        {
            return Err(ModelError::BadParameter("mean hit rate (overflows)"));
        }
        if !(2..=MAX_HIT_VALUES).contains(&usize::from(hit_values)) {
            return Err(ModelError::BadHitValues);
        }
        if !grid.contains(start) {
            return Err(ModelError::StartOffGrid);
        }
        if t_max == 0 {
            return Err(ModelError::BadParameter("t_max"));
        }
        Ok(Case {
            grid,
            start,
            hit_model,
            hit_values,
            t_max,
        })
    }

    /// The same case with another step budget (a trainer caps its own evaluations below
    /// `Tmax`, and a policy file made for one budget is valid for any).
    pub fn with_t_max(self, t_max: u32) -> Result<Case, ModelError> {
        if t_max == 0 {
            return Err(ModelError::BadParameter("t_max"));
        }
        Ok(Case { t_max, ..self })
    }

    /// The number of hit values the reference derives for an isotropic model:
    /// `ceil(mu(1) + sqrt(mu(1))) + 1`, clamped to 2..=[`MAX_HIT_VALUES`].
    pub fn default_hit_values(hit_model: &HitModel) -> u8 {
        let mu1 = hit_model.mean_hits(1, 0);
        let n = libm::ceil(mu1 + libm::sqrt(mu1)) + 1.0;
        (n as usize).clamp(2, MAX_HIT_VALUES) as u8
    }

    /// The grid.
    pub const fn grid(&self) -> Grid {
        self.grid
    }

    /// The agent's start cell.
    pub const fn start(&self) -> Cell {
        self.start
    }

    /// The hit model.
    pub const fn hit_model(&self) -> &HitModel {
        &self.hit_model
    }

    /// Number of hit values, `hmax + 1`.
    pub const fn hit_values(&self) -> usize {
        self.hit_values as usize
    }

    /// The step budget: an episode still searching at `t_max` steps is a failure.
    pub const fn t_max(&self) -> u32 {
        self.t_max
    }

    /// Whether an episode is cut short, as a failure, when the agent oscillates between two
    /// cells for more than [`STUCK_STEPS`] steps (the reference does this on isotropic cases).
    pub const fn detects_stuck(&self) -> bool {
        self.hit_model.is_isotropic()
    }
}

/// An agent whose position two steps ago equals its current one for more than this many
/// consecutive steps is stuck (isotropic cases).
pub const STUCK_STEPS: u32 = 8;

/// Preset grids, checked at compile time.
const fn preset_grid(nx: u16, ny: u16) -> Grid {
    match Grid::new(nx, ny) {
        Some(grid) => grid,
        None => panic!("invalid preset grid"),
    }
}
const GRID_19X19: Grid = preset_grid(19, 19);
const GRID_53X53: Grid = preset_grid(53, 53);
const GRID_81X41: Grid = preset_grid(81, 41);

/// The paper's four benchmark cases.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum Preset {
    /// 19x19, isotropic, `λ/Δx = 1`, `RΔt = 1`, 3 hit values, `Tmax = 642`.
    IsotropicSmall,
    /// 53x53, isotropic, `λ/Δx = 3`, `RΔt = 2`, 4 hit values, `Tmax = 2188`.
    IsotropicLarge,
    /// 81x41, windy, `R̄ = 2.5`, `V̄ = 2`, `τ̄ = 150`, 2 hit values, `Tmax = 10000`.
    WindyDetections,
    /// 81x41, windy, `R̄ = 0.25` (almost no detections), otherwise as `WindyDetections`.
    WindyRare,
}

impl Preset {
    /// Every preset, in the paper's order.
    pub const ALL: [Preset; 4] = [
        Preset::IsotropicSmall,
        Preset::IsotropicLarge,
        Preset::WindyDetections,
        Preset::WindyRare,
    ];

    /// The stable name (`isotropic-small`, `isotropic-large`, `windy-detections`, `windy-rare`).
    pub const fn name(self) -> &'static str {
        match self {
            Preset::IsotropicSmall => "isotropic-small",
            Preset::IsotropicLarge => "isotropic-large",
            Preset::WindyDetections => "windy-detections",
            Preset::WindyRare => "windy-rare",
        }
    }

    /// The preset with this stable name.
    pub fn from_name(name: &str) -> Option<Preset> {
        Preset::ALL.into_iter().find(|p| p.name() == name)
    }

    /// The case.
    pub fn case(self) -> Case {
        let (grid, start, hit_model, hit_values, t_max) = match self {
            Preset::IsotropicSmall => (
                GRID_19X19,
                (9, 9),
                HitModel::Isotropic {
                    lambda_over_dx: 1.0,
                    r_dt: 1.0,
                },
                3,
                642,
            ),
            Preset::IsotropicLarge => (
                GRID_53X53,
                (26, 26),
                HitModel::Isotropic {
                    lambda_over_dx: 3.0,
                    r_dt: 2.0,
                },
                4,
                2188,
            ),
            Preset::WindyDetections => (
                GRID_81X41,
                (65, 20),
                HitModel::Windy {
                    r_bar: 2.5,
                    v_bar: 2.0,
                    tau_bar: 150.0,
                },
                2,
                10_000,
            ),
            Preset::WindyRare => (
                GRID_81X41,
                (65, 20),
                HitModel::Windy {
                    r_bar: 0.25,
                    v_bar: 2.0,
                    tau_bar: 150.0,
                },
                2,
                10_000,
            ),
        };
        Case {
            grid,
            start: Cell::new(start.0, start.1),
            hit_model,
            hit_values,
            t_max,
        }
    }
}

impl fmt::Display for Preset {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Every case plume knows by name: the paper's four [`Preset`]s, and three small cases for
/// tests, trials and the OTTO zoo network. Command lines, configuration files and recordings
/// name a case through this enum, so that a name means the same case everywhere.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum NamedCase {
    /// One of the paper's four benchmark cases.
    Paper(Preset),
    /// `isotropic-zoo-r4`, the custom case of OTTO's pretrained network `zoo_model_2_1_4`:
    /// 19x19, `λ/Δx = 1`, `RΔt = 4`, 5 hit values, start at the centre, `Tmax = 642`.
    IsotropicZooR4,
    /// `isotropic-7x7`: 7x7, `λ/Δx = 1`, `RΔt = 1` (as `isotropic-small`), 3 hit values,
    /// start at the centre, `Tmax = 100`. Its relative POMDP has 169 states, so a point-based
    /// solver converges on it in seconds.
    Isotropic7x7,
    /// `windy-21x11`: 21x11, the hit model of `windy-detections` (`R̄ = 2.5`, `V̄ = 2`,
    /// `τ̄ = 150`, 2 hit values), start at (16, 5) (downwind, as the presets' (65, 20) on
    /// 81x41), `Tmax = 400`. Searches take about 15 steps, so a learner trains and is
    /// evaluated on it in seconds.
    Windy21x11,
}

const GRID_7X7: Grid = preset_grid(7, 7);
const GRID_21X11: Grid = preset_grid(21, 11);

impl NamedCase {
    /// Every named case: the presets in the paper's order, then the small ones.
    pub const ALL: [NamedCase; 7] = [
        NamedCase::Paper(Preset::IsotropicSmall),
        NamedCase::Paper(Preset::IsotropicLarge),
        NamedCase::Paper(Preset::WindyDetections),
        NamedCase::Paper(Preset::WindyRare),
        NamedCase::IsotropicZooR4,
        NamedCase::Isotropic7x7,
        NamedCase::Windy21x11,
    ];

    /// The stable name.
    pub const fn name(self) -> &'static str {
        match self {
            NamedCase::Paper(preset) => preset.name(),
            NamedCase::IsotropicZooR4 => "isotropic-zoo-r4",
            NamedCase::Isotropic7x7 => "isotropic-7x7",
            NamedCase::Windy21x11 => "windy-21x11",
        }
    }

    /// The named case called `name`.
    pub fn from_name(name: &str) -> Option<NamedCase> {
        NamedCase::ALL.into_iter().find(|c| c.name() == name)
    }

    /// The case.
    pub fn case(self) -> Case {
        let (grid, start, hit_model, hit_values, t_max) = match self {
            NamedCase::Paper(preset) => return preset.case(),
            NamedCase::IsotropicZooR4 => (
                GRID_19X19,
                Cell::new(9, 9),
                HitModel::Isotropic {
                    lambda_over_dx: 1.0,
                    r_dt: 4.0,
                },
                5,
                642,
            ),
            NamedCase::Isotropic7x7 => (
                GRID_7X7,
                Cell::new(3, 3),
                HitModel::Isotropic {
                    lambda_over_dx: 1.0,
                    r_dt: 1.0,
                },
                3,
                100,
            ),
            NamedCase::Windy21x11 => (
                GRID_21X11,
                Cell::new(16, 5),
                HitModel::Windy {
                    r_bar: 2.5,
                    v_bar: 2.0,
                    tau_bar: 150.0,
                },
                2,
                400,
            ),
        };
        Case {
            grid,
            start,
            hit_model,
            hit_values,
            t_max,
        }
    }
}

impl From<Preset> for NamedCase {
    fn from(preset: Preset) -> Self {
        NamedCase::Paper(preset)
    }
}

impl fmt::Display for NamedCase {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        for p in Preset::ALL {
            assert_eq!(Preset::from_name(p.name()), Some(p));
            let c = p.case();
            assert_eq!(
                Case::new(c.grid, c.start, c.hit_model, c.hit_values, c.t_max),
                Ok(c)
            );
        }
        assert_eq!(Preset::from_name("isotropic"), None);
    }

    #[test]
    fn named_cases_are_valid_and_round_trip() {
        for named in NamedCase::ALL {
            assert_eq!(NamedCase::from_name(named.name()), Some(named));
            let c = named.case();
            assert_eq!(
                Case::new(c.grid, c.start, c.hit_model, c.hit_values, c.t_max),
                Ok(c)
            );
        }
        for preset in Preset::ALL {
            assert_eq!(NamedCase::from(preset).case(), preset.case());
        }
        // The zoo network's case has the hit values the model's rates call for, and its
        // start is the centre of its grid.
        let zoo = NamedCase::IsotropicZooR4.case();
        assert_eq!(
            usize::from(Case::default_hit_values(zoo.hit_model())),
            zoo.hit_values()
        );
        assert_eq!(zoo.start(), zoo.grid().centre());
        assert_eq!(NamedCase::Isotropic7x7.case().start(), GRID_7X7.centre());
        assert_eq!(NamedCase::from_name("windy"), None);
    }

    #[test]
    fn with_t_max_changes_only_the_budget() {
        let c = Preset::WindyRare.case();
        let capped = c.with_t_max(2000).unwrap();
        assert_eq!(capped.t_max(), 2000);
        assert_eq!(
            Case {
                t_max: c.t_max,
                ..capped
            },
            c
        );
        assert_eq!(c.with_t_max(0), Err(ModelError::BadParameter("t_max")));
    }

    #[test]
    fn derived_hit_values_match_presets() {
        for p in [Preset::IsotropicSmall, Preset::IsotropicLarge] {
            let c = p.case();
            assert_eq!(
                usize::from(Case::default_hit_values(c.hit_model())),
                c.hit_values()
            );
        }
    }

    #[test]
    fn rejects_bad_parameters() {
        let grid = Grid::new(7, 7).unwrap();
        let bad = HitModel::Isotropic {
            lambda_over_dx: f64::NAN,
            r_dt: 1.0,
        };
        assert!(Case::new(grid, Cell::new(3, 3), bad, 3, 100).is_err());
        let good = HitModel::Isotropic {
            lambda_over_dx: 1.0,
            r_dt: 1.0,
        };
        assert_eq!(
            Case::new(grid, Cell::new(7, 3), good, 3, 100),
            Err(ModelError::StartOffGrid)
        );
        assert_eq!(
            Case::new(grid, Cell::new(3, 3), good, 1, 100),
            Err(ModelError::BadHitValues)
        );
        let overflowing = HitModel::Isotropic {
            lambda_over_dx: 0.500_000_1,
            r_dt: 1e308,
        };
        assert!(matches!(
            Case::new(grid, Cell::new(3, 3), overflowing, 3, 100),
            Err(ModelError::BadParameter(_))
        ));
    }
}
