//! plume's runtime: the olfactory-search POMDP as it runs on the robot. `no_std`, no heap, no
//! `unsafe`.
//!
//! # The model in five lines
//! A source hides in a cell of an `nx × ny` grid. Each step the agent moves to a neighbour
//! (`x±1`, `y±1`); if it lands on the source the search ends, otherwise it sniffs and gets
//! `h ∈ {0..hmax}` hits, Poisson with a mean `mu(r)` that depends on `r = agent - source`.
//! Its belief `b(s)` over source cells is updated by Bayes' rule after every observation, and
//! a policy maps the belief to the next move. The goal: reach the source in the fewest steps.
//!
//! # Layers
//! - [`real`]: the `f32` / `f64` abstraction (everything is generic over [`Real`]);
//! - [`grid`]: cells, actions, moves; [`case`]: a validated case, the paper's four presets and
//!   the other named cases;
//! - [`model`]: `mu(r)`, the `no_std` Bessel `K0`, the lumped Poisson likelihood table;
//! - [`belief`]: the belief in caller storage (borrowed per call, or kept for a whole search:
//!   [`belief::KeptBelief`]), its in-place update, successor statistics;
//! - [`features`]: a few numbers summarising a belief from the agent (entropy, moments), the
//!   input of a feature network;
//! - [`prior`]: the initial beliefs `B0` and their probabilities;
//! - [`policy`]: the [`Policy`](policy::Policy) trait, the heuristics, value networks and
//!   alpha-vector sets, and [`AnyPolicy`](policy::AnyPolicy), whichever of them a
//!   configuration names, without a heap;
//! - [`file`](mod@file): the policy file that carries a value network or alpha vectors, validated once.
//!
//! The runtime is the only home of the model: simulators, trainers and the ROS 2 bridge call
//! it rather than re-implementing any part of it.
//!
//! # A search loop
//! ```
//! use plume_runtime::{case::Preset, model::Likelihood, policy::{Infotaxis, Policy}, prior};
//! let case = Preset::IsotropicSmall.case();
//! let n = Likelihood::<f32>::table_len(&case);
//! let (mut table, mut logs) = (vec![0.0f32; n], vec![0.0f32; n]);
//! let lik = Likelihood::build_with_log(&case, &mut table, &mut logs).unwrap();
//! let mut storage = vec![0.0f32; case.grid().cells()];
//! let mut belief = prior::initial_belief(&case, &lik, 1, &mut storage).unwrap();
//! let mut scratch = vec![0.0f32; case.grid().cells()];
//! let mut policy = Infotaxis::new(lik, &mut scratch).unwrap();
//! for _ in 0..5 {
//!     let action = policy.choose(&belief).unwrap();
//!     let cell = case.grid().step_or_stay(belief.agent(), action);
//!     let found = false; // from the robot: did it reach the source?
//!     let hits = 0; // from the sensor, over one sniff
//!     if found { break; }
//!     belief.observe(&lik, cell, hits).unwrap();
//! }
//! ```
//!
//! # Memory
//! All storage is the caller's: a static array in firmware, a `Vec` on a host. Per case, with
//! `C = nx·ny` cells, `O = (2nx-1)(2ny-1)` offsets and `H` hit values, in elements of `T`:
//! belief `C`; likelihood table `H·O`; its log plane `H·O` (infotaxis only); infotaxis scratch
//! `C`. In bytes ([`ram_bytes`] computes them):
//!
//! | case | belief f32 / f64 | table f32 / f64 | infotaxis total f32 / f64 |
//! |---|---|---|---|
//! | `isotropic-small` (19×19, H 3) | 1 444 / 2 888 | 16 428 / 32 856 | 35 744 / 71 488 |
//! | `isotropic-large` (53×53, H 4) | 11 236 / 22 472 | 176 400 / 352 800 | 375 272 / 750 544 |
//! | `windy-detections`, `windy-rare` (81×41, H 2) | 13 284 / 26 568 | 104 328 / 208 656 | 235 224 / 470 448 |
//!
//! The other heuristics need the belief and one table only. The stack use of every call is
//! bounded and independent of the grid (a few fixed arrays of [`model::MAX_HIT_VALUES`], and
//! for value networks 4 x 16 `f32` accumulators and a unit per successor).
//!
//! Policies from a [`file`](mod@file) live in flash, used in place (the file's size), and need the
//! belief, one table and `f32` scratch ([`policy::ValueNetwork::scratch_len_for`],
//! [`policy::AlphaVectors::scratch_len_for`], [`policy::AlphaVectors::scratch_len_for_rank`],
//! all `const fn`s). On a 19×19 case:
//!
//! | policy | parameters | flash f32 / i8 | scratch with D4 averaging / without |
//! |---|---|---|---|
//! | paper-size network 1369-512-512-512-1, H 3 | 1 227 265 | 4.9 MB / 1.2 MB | 415 024 / 70 624 |
//! | OTTO zoo network 1369-128-128-128-1, H 5 | 208 513 | 834 KB / 211 KB | 196 248 / 52 328 |
//! | compact network 1369-64-64-1, H 3 | 91 905 | 368 KB / 93 KB | 69 752 / 26 408 |
//! | 1 000 alpha vectors, H 3 | 1 369 000 | 5.5 MB / – | 2 812 (lookahead: 33 744) |
//! | 2 614 alpha vectors in rank 30 (the bundled Perseus set), H 3 | 119 490 | 481 KB / 125 KB | 2 932 (lookahead: 35 184) |
//!
//! On the windy grids (81×41, H 2) the bundled `windy-rare` Perseus set, 2 336 vectors solved
//! in rank 56, stores 861 112 numbers (3.4 MB of flash in `f32`, over a 1 MB part's; 909 KB
//! in `i8`, its bundled copy, which the windy-rare firmware image carries) and needs 26 468
//! bytes of scratch.
//!
//! A feature network ([`policy::FeatureNetwork::scratch_len_for`]) needs the table's log plane
//! too, and `C + 4H(8 + 2w + 1)` `f32` of scratch for hidden width `w`: 3 260 bytes for an
//! 8-32-32-1 network on `windy-21x11` (21×11, H 2), whose file is 5.6 KB in `f32` and 2 KB in
//! `i8`. (`plume inspect FILE` prints these for any file.)

#![cfg_attr(not(test), no_std)]
#![forbid(unsafe_code)]
#![deny(missing_docs)]

pub mod belief;
pub mod case;
pub mod features;
pub mod file;
pub mod grid;
pub mod model;
pub mod policy;
pub mod prior;
pub mod real;

pub use real::Real;

/// RAM, in bytes, that a case needs with elements of type `T`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RamBytes {
    /// The belief.
    pub belief: usize,
    /// One likelihood table (`Pr(h | r)`); infotaxis needs two (with `ln Pr`).
    pub table: usize,
    /// Infotaxis / space-aware infotaxis scratch (`ln b`).
    pub infotaxis_scratch: usize,
}

impl RamBytes {
    /// Belief, both tables and scratch: what infotaxis needs.
    pub const fn infotaxis_total(&self) -> usize {
        self.belief + 2 * self.table + self.infotaxis_scratch
    }
}

/// The RAM a case needs with elements of type `T` (see the table in the crate docs).
pub fn ram_bytes<T: Real>(case: &case::Case) -> RamBytes {
    let size = core::mem::size_of::<T>();
    RamBytes {
        belief: case.grid().cells() * size,
        table: model::Likelihood::<T>::table_bytes(case),
        infotaxis_scratch: policy::Infotaxis::<T>::scratch_len(case.grid()) * size,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use case::Preset;

    #[test]
    fn documented_policy_scratch_figures_hold() {
        use policy::{AlphaVectors, ValueNetwork};
        let bytes = |cells, h, copies, width| {
            4 * ValueNetwork::<f32>::scratch_len_for(cells, h, copies, width)
        };
        assert_eq!(
            (bytes(361, 3, 8, 512), bytes(361, 3, 1, 512)),
            (415_024, 70_624)
        );
        assert_eq!(
            (bytes(361, 5, 8, 128), bytes(361, 5, 1, 128)),
            (196_248, 52_328)
        );
        assert_eq!(
            (bytes(361, 3, 8, 64), bytes(361, 3, 1, 64)),
            (69_752, 26_408)
        );
        assert_eq!(
            4 * AlphaVectors::<f32>::scratch_len_for(19, 19, 3, false),
            2_812
        );
        assert_eq!(
            4 * AlphaVectors::<f32>::scratch_len_for(19, 19, 3, true),
            33_744
        );
        assert_eq!(
            (
                4 * AlphaVectors::<f32>::scratch_len_for_rank(19, 19, 3, false, 30),
                4 * AlphaVectors::<f32>::scratch_len_for_rank(19, 19, 3, true, 30)
            ),
            (2_932, 35_184)
        );
    }

    #[test]
    fn documented_ram_figures_hold() {
        let rows = [
            (Preset::IsotropicSmall, 1_444, 16_428, 35_744),
            (Preset::IsotropicLarge, 11_236, 176_400, 375_272),
            (Preset::WindyDetections, 13_284, 104_328, 235_224),
            (Preset::WindyRare, 13_284, 104_328, 235_224),
        ];
        for (preset, belief, table, total) in rows {
            let f32_bytes = ram_bytes::<f32>(&preset.case());
            let f64_bytes = ram_bytes::<f64>(&preset.case());
            assert_eq!(
                (
                    f32_bytes.belief,
                    f32_bytes.table,
                    f32_bytes.infotaxis_total()
                ),
                (belief, table, total)
            );
            assert_eq!(f64_bytes.infotaxis_total(), 2 * total);
        }
    }
}
