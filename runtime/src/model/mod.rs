//! The hit model `Pr(h | r)`: mean hit rate `mu(r)` and Poisson hits lumped at `hmax`.
//!
//! With `r = agent - source` (in cells) and `d = |r|`:
//! - isotropic (2D): `mu(r) = R Δt / ln(2λ/Δx) · K0(d / λ)`;
//! - windy (3D kernel, wind toward +x): `mu(r) = R̄ / d · exp(V̄ r_x / 2 - d / λ̄)`, with
//!   `λ̄ = sqrt((τ̄ / V̄²) / (1 + τ̄ / 4))`.
//!
//! Hits are Poisson(`mu`) clipped at `hmax`: `Pr(h) = mu^h e^{-mu} / h!` for `h < hmax` and
//! `Pr(hmax) = Σ_{h>=hmax} mu^h e^{-mu} / h!`. The reference computes the lumped tail by
//! subtraction, `1 - Σ_{h<hmax} Pr(h)`, which cancels to exactly 0 once the tail is below about
//! 1e-16 (45 % of `windy-rare`'s offsets): a detection there would be impossible rather than
//! very unlikely, and a robot's belief would rule out every such source on one hit. So where the
//! tail is small (`mu < hmax`) it is summed from its own terms; elsewhere the subtraction is
//! exact enough. The two differ by less than 1e-16, far inside the reference's tolerance. At
//! `r = 0` the agent is on the source, the "found" event, and every `Pr(h | 0)` is 0.
//!
//! A table stores a positive probability too small for its precision (below `f32::MIN_POSITIVE`
//! in `f32`, about 1e-38) as that smallest normal value, so that a possible event stays possible
//! on a microcontroller too, and the table holds no subnormal number; so too every hit count of
//! a positive, finite mean whose probability underflows even `f64`.
//!
//! [`Likelihood`] tabulates `Pr(h | r)` (and optionally `ln Pr(h | r)`) over all
//! `(2nx-1)(2ny-1)` offsets in caller storage, laid out so that the likelihoods of one row of
//! source cells, seen from a given agent cell, are one contiguous slice.
//!
//! ```
//! use plume_runtime::{case::Preset, grid::Cell, model::Likelihood};
//! let case = Preset::IsotropicSmall.case();
//! let mut table = [0.0f64; Likelihood::<f64>::table_len_for(19, 19, 3)];
//! let lik = Likelihood::build(&case, &mut table).unwrap();
//! let p = lik.get(0, Cell::new(10, 9), Cell::new(9, 9)).unwrap(); // Pr(h = 0 | r = (1, 0))
//! assert!((p - 0.5447600431114631).abs() < 1e-12);
//! ```

pub mod bessel;
pub mod table_file;

use crate::case::Case;
use crate::grid::{Cell, Grid};
use crate::real::Real;
use core::fmt;

/// The most hit values (`hmax + 1`) a case may have.
pub const MAX_HIT_VALUES: usize = 8;

/// How odor hits depend on the offset between agent and source.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
pub enum HitModel {
    /// No mean wind, 2D dispersion: `mu = R Δt / ln(2λ/Δx) · K0(d / λ)`.
    Isotropic {
        /// Dispersion length over cell size, `λ / Δx`, in `(0.5, 1000]` (`ln(2λ/Δx) > 0`).
        lambda_over_dx: f64,
        /// Source rate times sniff duration, `R Δt` (> 0).
        r_dt: f64,
    },
    /// Mean wind toward +x, 3D dispersion seen on the 2D grid.
    Windy {
        /// `R̄ = R Δt / 2` (> 0).
        r_bar: f64,
        /// `V̄ = V Δx / D` (>= 0).
        v_bar: f64,
        /// `τ̄ = V² τ / D` (> 0).
        tau_bar: f64,
    },
}

/// Why a hit model or case was rejected.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "defmt", derive(defmt::Format))]
#[non_exhaustive]
pub enum ModelError {
    /// A parameter is not finite or out of its range (see [`HitModel`]).
    BadParameter(&'static str),
    /// The number of hit values is below 2 or above [`MAX_HIT_VALUES`].
    BadHitValues,
    /// The agent's start cell is off the grid.
    StartOffGrid,
    /// A prefilled table holds a value that is not a probability (or not its logarithm).
    BadTable,
    /// A storage slice is shorter than the table needs.
    StorageTooSmall {
        /// Elements needed.
        needed: usize,
        /// Elements given.
        given: usize,
    },
}

impl fmt::Display for ModelError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ModelError::BadParameter(name) => {
                write!(f, "hit-model parameter {name} is out of range")
            }
            ModelError::BadHitValues => {
                write!(f, "number of hit values must be in 2..={MAX_HIT_VALUES}")
            }
            ModelError::StartOffGrid => f.write_str("agent start cell is off the grid"),
            ModelError::BadTable => {
                f.write_str("likelihood table holds a value that is not a probability")
            }
            ModelError::StorageTooSmall { needed, given } => {
                write!(f, "storage of {given} elements, {needed} needed")
            }
        }
    }
}

impl core::error::Error for ModelError {}

impl HitModel {
    /// Checks that every parameter is finite and in range.
    pub fn validate(&self) -> Result<(), ModelError> {
        let ok = |v: f64, min_exclusive: f64| v.is_finite() && v > min_exclusive;
        match *self {
            HitModel::Isotropic {
                lambda_over_dx,
                r_dt,
            } => {
                // Upper bound: B0's radial sum runs to 1000 λ/Δx.
                if !ok(lambda_over_dx, 0.5) || lambda_over_dx > 1000.0 {
                    return Err(ModelError::BadParameter("lambda_over_dx"));
                }
                if !ok(r_dt, 0.0) {
                    return Err(ModelError::BadParameter("r_dt"));
                }
            }
            HitModel::Windy {
                r_bar,
                v_bar,
                tau_bar,
            } => {
                if !ok(r_bar, 0.0) {
                    return Err(ModelError::BadParameter("r_bar"));
                }
                if !(v_bar.is_finite() && v_bar >= 0.0) {
                    return Err(ModelError::BadParameter("v_bar"));
                }
                if !ok(tau_bar, 0.0) {
                    return Err(ModelError::BadParameter("tau_bar"));
                }
            }
        }
        Ok(())
    }

    /// True for the isotropic model (no preferred direction).
    pub const fn is_isotropic(&self) -> bool {
        matches!(self, HitModel::Isotropic { .. })
    }

    /// The windy model's dispersion length `λ̄` in cells (`None` when isotropic).
    pub fn lambda_bar(&self) -> Option<f64> {
        match *self {
            HitModel::Windy { v_bar, tau_bar, .. } => Some(libm::sqrt(
                (tau_bar / (v_bar * v_bar)) / (1.0 + tau_bar / 4.0),
            )),
            HitModel::Isotropic { .. } => None,
        }
    }

    /// Mean number of hits `mu(r)` at offset `r = agent - source`; 0 at `r = 0`.
    pub fn mean_hits(&self, rx: i32, ry: i32) -> f64 {
        if rx == 0 && ry == 0 {
            return 0.0;
        }
        let (fx, fy) = (f64::from(rx), f64::from(ry));
        let d = libm::sqrt(fx * fx + fy * fy);
        match *self {
            HitModel::Isotropic {
                lambda_over_dx,
                r_dt,
            } => r_dt / libm::log(2.0 * lambda_over_dx) * bessel::k0(d / lambda_over_dx),
            HitModel::Windy { r_bar, v_bar, .. } => {
                let lambda_bar = self.lambda_bar().unwrap_or(1.0);
                r_bar / d * libm::exp(0.5 * v_bar * fx - d / lambda_bar)
            }
        }
    }
}

/// Poisson probabilities of `0..hit_values` hits with mean `mu`, the last value lumping every
/// count `>= hmax`: positive whenever `mu` is. Entries from `hit_values` on are left at 0.
pub fn lumped_poisson(mu: f64, hit_values: usize) -> [f64; MAX_HIT_VALUES] {
    let mut pr = [0.0; MAX_HIT_VALUES];
    let n = hit_values.clamp(1, MAX_HIT_VALUES);
    if mu.is_nan() || mu == f64::INFINITY {
        // An infinite mean (or NaN, which validated cases never produce) saturates the sensor.
        pr[n - 1] = 1.0;
        return pr;
    }
    let mut term = libm::exp(-mu);
    let mut below = 0.0;
    for (h, p) in pr.iter_mut().enumerate().take(n - 1) {
        if h > 0 {
            term *= mu / h as f64;
        }
        *p = term;
        below += term;
    }
    let hmax = n - 1;
    pr[hmax] = if hmax > 0 && mu < hmax as f64 {
        // `term` is `Pr(hmax - 1)`; the tail's terms fall by `mu / h < 1` each.
        poisson_tail(term * mu / hmax as f64, mu, hmax)
    } else {
        1.0 - below
    };
    pr
}

/// `Σ_{h>=from} mu^h e^{-mu} / h!` given its first term, for `mu < from`: summed until the terms
/// no longer change the sum (they shrink at least geometrically, so a few dozen at most).
fn poisson_tail(first: f64, mu: f64, from: usize) -> f64 {
    let (mut sum, mut term, mut h) = (0.0, first, from);
    while term > sum * (f64::EPSILON / 4.0) && h < from + 200 {
        sum += term;
        h += 1;
        term *= mu / h as f64;
    }
    sum
}

/// `Pr(h | r)` over every offset, in caller storage, with an optional `ln Pr(h | r)` table.
///
/// Layout: `table[(h * (2nx-1) + ux + nx-1) * (2ny-1) + uy + ny-1]` with `u = source - agent`,
/// so that the likelihoods of one row of sources, seen from one agent cell, are a slice. Where
/// `Pr = 0` the log table holds 0 (the product with the zero likelihood vanishes either way,
/// and no NaN can appear).
#[derive(Clone, Copy, Debug)]
pub struct Likelihood<'a, T: Real> {
    grid: Grid,
    hit_values: usize,
    table: &'a [T],
    log_table: Option<&'a [T]>,
}

impl<'a, T: Real> Likelihood<'a, T> {
    /// Elements of storage one table needs for an `nx` by `ny` grid and `hit_values` hits.
    pub const fn table_len_for(nx: usize, ny: usize, hit_values: usize) -> usize {
        hit_values * (2 * nx).saturating_sub(1) * (2 * ny).saturating_sub(1)
    }

    /// Elements of storage one table needs for `case`.
    pub fn table_len(case: &Case) -> usize {
        Self::table_len_for(
            usize::from(case.grid().nx()),
            usize::from(case.grid().ny()),
            case.hit_values(),
        )
    }

    /// Tabulates `Pr(h | r)` for `case` into `table` (the first [`Self::table_len`] elements).
    pub fn build(case: &Case, table: &'a mut [T]) -> Result<Self, ModelError> {
        Self::fill(case, table, None)
    }

    /// Tabulates `Pr(h | r)` into `table` and `ln Pr(h | r)` into `log_table`, as infotaxis needs.
    pub fn build_with_log(
        case: &Case,
        table: &'a mut [T],
        log_table: &'a mut [T],
    ) -> Result<Self, ModelError> {
        Self::fill(case, table, Some(log_table))
    }

    /// A view of tables already filled for `case` (by [`Self::build`] into longer-lived
    /// storage, or precomputed into flash), checked once: lengths, every `Pr` finite and in
    /// `[0, 1]`, every `ln Pr` finite and `<= 0`.
    pub fn from_filled(
        case: &Case,
        table: &'a [T],
        log_table: Option<&'a [T]>,
    ) -> Result<Self, ModelError> {
        let needed = Self::table_len(case);
        for given in [Some(table.len()), log_table.map(|t| t.len())]
            .into_iter()
            .flatten()
        {
            if given < needed {
                return Err(ModelError::StorageTooSmall { needed, given });
            }
        }
        let (table, log_table) = (&table[..needed], log_table.map(|t| &t[..needed]));
        if table
            .iter()
            .any(|&p| !(p.is_finite() && p >= T::ZERO && p <= T::ONE))
        {
            return Err(ModelError::BadTable);
        }
        if let Some(log) = log_table
            && log.iter().any(|&l| !(l.is_finite() && l <= T::ZERO))
        {
            return Err(ModelError::BadTable);
        }
        // Every offset's hit distribution sums to 1, except r = 0 (the found event), where
        // every likelihood is 0: the belief update relies on both.
        let grid = case.grid();
        let plane = grid.offsets();
        let (nx, ny) = (usize::from(grid.nx()), usize::from(grid.ny()));
        let found = (nx - 1) * (2 * ny - 1) + ny - 1;
        let tolerance = T::from_f64(1e-4);
        for offset in 0..plane {
            let total =
                (0..case.hit_values()).fold(T::ZERO, |acc, h| acc + table[h * plane + offset]);
            let bad = if offset == found {
                total != T::ZERO
            } else {
                (total - T::ONE).abs() > tolerance
            };
            if bad {
                return Err(ModelError::BadTable);
            }
        }
        Ok(Likelihood {
            grid: case.grid(),
            hit_values: case.hit_values(),
            table,
            log_table,
        })
    }

    fn fill(
        case: &Case,
        table: &'a mut [T],
        mut log_table: Option<&'a mut [T]>,
    ) -> Result<Self, ModelError> {
        let needed = Self::table_len(case);
        for given in [Some(table.len()), log_table.as_ref().map(|t| t.len())]
            .into_iter()
            .flatten()
        {
            if given < needed {
                return Err(ModelError::StorageTooSmall { needed, given });
            }
        }
        let grid = case.grid();
        let (nx, ny) = (i32::from(grid.nx()), i32::from(grid.ny()));
        let (wx, wy) = (2 * nx - 1, 2 * ny - 1);
        let hit_values = case.hit_values();
        let plane = (wx * wy) as usize;
        for ix in 0..wx {
            for iy in 0..wy {
                // u = source - agent, r = agent - source = -u.
                let (ux, uy) = (ix - (nx - 1), iy - (ny - 1));
                let offset = (ix * wy + iy) as usize;
                // At r = 0 (the found event) every likelihood is 0.
                let (mu, pr) = if ux == 0 && uy == 0 {
                    (0.0, [0.0; MAX_HIT_VALUES])
                } else {
                    let mu = case.hit_model().mean_hits(-ux, -uy);
                    (mu, lumped_poisson(mu, hit_values))
                };
                // With a positive, finite mean every hit count is possible, even where its
                // probability underflows f64 (a mean below about 1e-300, or above 745 for no
                // hit): it stays possible in this precision (see the module doc).
                let possible = mu > 0.0 && mu.is_finite();
                for (h, &p) in pr.iter().enumerate().take(hit_values) {
                    // Rounding in the lumped subtraction can leave -1e-17; a likelihood is >= 0.
                    let p = if p > 0.0 { p } else { 0.0 };
                    let p = if p > 0.0 || possible {
                        p.max(T::MIN_POSITIVE.to_f64())
                    } else {
                        0.0
                    };
                    table[h * plane + offset] = T::from_f64(p);
                    if let Some(log) = log_table.as_deref_mut() {
                        log[h * plane + offset] = if p > 0.0 {
                            T::from_f64(libm::log(p))
                        } else {
                            T::ZERO
                        };
                    }
                }
            }
        }
        Ok(Likelihood {
            grid,
            hit_values,
            table: &table[..needed],
            log_table: log_table.map(|t| &t[..needed]),
        })
    }

    /// The grid the table was built for.
    pub const fn grid(&self) -> Grid {
        self.grid
    }

    /// Number of hit values, `hmax + 1`.
    pub const fn hit_values(&self) -> usize {
        self.hit_values
    }

    /// True if the `ln Pr` table was built.
    pub const fn has_log(&self) -> bool {
        self.log_table.is_some()
    }

    #[inline]
    fn row_start(&self, hit: usize, agent: Cell, source_x: u16) -> usize {
        let (nx, ny) = (usize::from(self.grid.nx()), usize::from(self.grid.ny()));
        let (wx, wy) = (2 * nx - 1, 2 * ny - 1);
        let ix = usize::from(source_x) + nx - 1 - usize::from(agent.x);
        (hit * wx + ix) * wy + ny - 1 - usize::from(agent.y)
    }

    /// Where the row of sources `(0, 0..ny)` seen from `agent` starts in the table; the row of
    /// `(sx, 0..ny)` starts [`Self::row_stride`]` * sx` later. Crate-internal, as [`Self::row`].
    #[inline]
    pub(crate) fn row_origin(&self, hit: usize, agent: Cell) -> usize {
        self.row_start(hit, agent, 0)
    }

    /// Distance in the table between the rows of consecutive source x.
    #[inline]
    pub(crate) fn row_stride(&self) -> usize {
        2 * usize::from(self.grid.ny()) - 1
    }

    /// The `Pr` and `ln Pr` tables (the log one empty if not built).
    #[inline]
    pub(crate) fn tables(&self) -> (&'a [T], &'a [T]) {
        (self.table, self.log_table.unwrap_or(&[]))
    }

    /// `Pr(hit | source)` for the sources `(source_x, 0..ny)` seen from `agent`.
    ///
    /// Crate-internal: callers have checked `hit < hit_values()` and both cells on the grid.
    #[inline]
    pub(crate) fn row(&self, hit: usize, agent: Cell, source_x: u16) -> &'a [T] {
        let start = self.row_start(hit, agent, source_x);
        &self.table[start..start + usize::from(self.grid.ny())]
    }

    /// `Pr(hit | source)` for an agent at `agent`; `None` if a cell is off the grid or `hit`
    /// is not a hit value.
    #[inline]
    pub fn get(&self, hit: usize, agent: Cell, source: Cell) -> Option<T> {
        if hit >= self.hit_values || !self.grid.contains(agent) || !self.grid.contains(source) {
            return None;
        }
        Some(self.row(hit, agent, source.x)[usize::from(source.y)])
    }

    /// `Pr(h | source)` for every hit value (entries from `hit_values()` on are 0); `None` if
    /// a cell is off the grid. What a simulator samples a hit from, given the true source.
    pub fn hit_probabilities(&self, agent: Cell, source: Cell) -> Option<[T; MAX_HIT_VALUES]> {
        let mut pr = [T::ZERO; MAX_HIT_VALUES];
        for (h, p) in pr.iter_mut().enumerate().take(self.hit_values) {
            *p = self.get(h, agent, source)?;
        }
        Some(pr)
    }

    /// Bytes of one table for `case` with elements of type `T`.
    pub fn table_bytes(case: &Case) -> usize {
        Self::table_len(case) * core::mem::size_of::<T>()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prefilled_tables_are_checked() {
        let case = crate::case::Preset::IsotropicSmall.case();
        let n = Likelihood::<f32>::table_len(&case);
        let mut table = [0.0f32; 3 * 37 * 37];
        Likelihood::build(&case, &mut table).unwrap();
        assert!(Likelihood::from_filled(&case, &table, None).is_ok());
        assert_eq!(
            Likelihood::from_filled(&case, &table[..n - 1], None).unwrap_err(),
            ModelError::StorageTooSmall {
                needed: n,
                given: n - 1
            }
        );
        // A likelihood at r = 0 (where the agent is on the source) would unnormalise beliefs.
        let mut found = table;
        found[18 * 37 + 18] = 0.5;
        assert_eq!(
            Likelihood::from_filled(&case, &found, None).unwrap_err(),
            ModelError::BadTable
        );
        let mut not_a_distribution = table;
        not_a_distribution[0] += 0.1;
        assert_eq!(
            Likelihood::from_filled(&case, &not_a_distribution, None).unwrap_err(),
            ModelError::BadTable
        );
        let mut nan = table;
        nan[7] = f32::NAN;
        assert_eq!(
            Likelihood::from_filled(&case, &nan, None).unwrap_err(),
            ModelError::BadTable
        );
    }

    #[test]
    fn lumped_poisson_saturates_on_infinite_mean() {
        assert_eq!(lumped_poisson(f64::INFINITY, 3)[..3], [0.0, 0.0, 1.0]);
    }

    #[test]
    fn the_lumped_tail_is_positive_and_accurate_where_the_subtraction_cancels() {
        // hmax = 2: the tail is e^{-mu} (mu^2/2 + mu^3/6 + mu^4/24 + ...), which `1 - Σ`
        // rounds to exactly 0 below mu of about 1e-8.
        for &mu in &[1e-150, 1e-40, 1e-17, 1e-9, 1e-4, 0.3, 1.9] {
            let pr = lumped_poisson(mu, 3);
            let series = libm::exp(-mu)
                * (0..60)
                    .fold((0.0, mu * mu / 2.0), |(sum, t), k| {
                        (sum + t, t * mu / f64::from(k + 3))
                    })
                    .0;
            assert!(pr[2] > 0.0, "mu {mu}");
            assert!(
                (pr[2] - series).abs() <= 1e-14 * series,
                "mu {mu}: {} against {series}",
                pr[2]
            );
        }
        // Where the two ways meet (mu = hmax), the sum agrees with the subtraction to rounding.
        let mu = 2.0 - 1e-12;
        let summed = lumped_poisson(mu, 3)[2];
        let subtracted = 1.0 - libm::exp(-mu) * (1.0 + mu);
        assert!((summed - subtracted).abs() < 1e-15, "{summed} {subtracted}");
        // A zero mean (a kernel that underflowed) gives no hit, for certain.
        assert_eq!(lumped_poisson(0.0, 3)[..3], [1.0, 0.0, 0.0]);
    }

    #[test]
    fn a_mean_too_small_for_f64_still_makes_every_hit_possible() {
        // mu about 1e-300 at distance 1: Pr(2 hits) ~ mu^2 / 2 underflows f64 to 0.
        let case = Case::new(
            Grid::new(5, 5).unwrap(),
            Cell::new(2, 2),
            HitModel::Isotropic {
                lambda_over_dx: 1.0,
                r_dt: 1e-300,
            },
            3,
            100,
        )
        .unwrap();
        assert_eq!(lumped_poisson(case.hit_model().mean_hits(1, 0), 3)[2], 0.0);
        let mut table = [0.0f64; Likelihood::<f64>::table_len_for(5, 5, 3)];
        let lik = Likelihood::build(&case, &mut table).unwrap();
        for h in 0..3 {
            let p = lik.get(h, Cell::new(3, 2), Cell::new(2, 2)).unwrap();
            assert!(p >= f64::MIN_POSITIVE, "Pr({h}) = {p}");
        }
        // The found offset stays impossible for every hit count.
        assert_eq!(lik.get(2, Cell::new(2, 2), Cell::new(2, 2)), Some(0.0));
    }

    #[test]
    fn lumped_poisson_sums_to_one() {
        for &mu in &[0.0, 1e-20, 1e-3, 0.6, 3.0, 40.0] {
            let pr = lumped_poisson(mu, 4);
            let total: f64 = pr.iter().sum();
            assert!((total - 1.0).abs() < 1e-15, "mu {mu}: {total}");
            assert!(pr[4..].iter().all(|&p| p == 0.0));
        }
        assert_eq!(lumped_poisson(0.0, 3)[0], 1.0);
    }
}
