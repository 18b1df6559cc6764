//! Writes the seed corpus: small valid policy files, laid out with the runtime's own
//! `FileLayout` (as `trainer/src/io/policy_file.rs` does), so they are what the runtime reads.
//!
//! `cargo run --release --bin make_seeds -- corpus/policy_file corpus/policy_file_crc_fixed`
//! (from `fuzz/`) writes every seed into each directory given. Weights are drawn from a fixed
//! generator, so the output is reproducible byte for byte.

use plume_fuzz::assemble;
use plume_runtime::case::{Case, Preset};
use plume_runtime::features::FeatureSet;
use plume_runtime::file::{
    AlphaSpec, CaseSpec, FeatureNetworkSpec, Header, LowRankAlphaSpec, NetworkSpec, PolicyFile,
    PolicySpec, Section, WeightType,
};
use plume_runtime::grid::{Cell, Grid, Symmetry};
use plume_runtime::model::HitModel;
use std::path::PathBuf;

/// A fixed xorshift generator: uniform in `[lo, hi)`.
struct Rng(u64);

impl Rng {
    fn uniform(&mut self, lo: f32, hi: f32) -> f32 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        lo + (hi - lo) * ((self.0 >> 40) as f32 / (1u64 << 24) as f32)
    }
}

fn put_f32s(out: &mut [u8], rng: &mut Rng, lo: f32, hi: f32) {
    for chunk in out.chunks_exact_mut(4) {
        chunk.copy_from_slice(&rng.uniform(lo, hi).to_le_bytes());
    }
}

/// A value network with hidden layers `hidden`, random weights, a positive output.
fn network(
    case: &Case,
    hidden: &[u32],
    weights: WeightType,
    symmetry: Symmetry,
    seed: u64,
) -> Vec<u8> {
    layers(
        case,
        case.grid().offsets() as u32,
        hidden,
        weights,
        seed,
        |spec| PolicySpec::ValueNetwork(NetworkSpec { symmetry, ..spec }),
    )
}

/// A feature network (the moments set) with hidden layers `hidden`.
fn feature_network(case: &Case, hidden: &[u32], weights: WeightType, seed: u64) -> Vec<u8> {
    let features = FeatureSet::Moments;
    layers(
        case,
        features.len() as u32,
        hidden,
        weights,
        seed,
        |network| PolicySpec::FeatureNetwork(FeatureNetworkSpec { features, network }),
    )
}

/// The file of dense layers `inputs`, `hidden…`, 1 with random weights, a positive output, the
/// header's policy made by `policy`.
fn layers(
    case: &Case,
    inputs: u32,
    hidden: &[u32],
    weights: WeightType,
    seed: u64,
    policy: impl FnOnce(NetworkSpec) -> PolicySpec,
) -> Vec<u8> {
    let mut widths = heapless::Vec::new();
    widths.push(inputs).unwrap();
    for &w in hidden {
        widths.push(w).unwrap();
    }
    widths.push(1).unwrap();
    let last = hidden.len();
    let header = Header {
        case: CaseSpec::of(case),
        policy: policy(NetworkSpec {
            widths,
            weights,
            symmetry: Symmetry::None,
        }),
    };
    let mut rng = Rng(seed);
    assemble(&header, |section, out| match section {
        Section::Kernel(_) => match weights {
            WeightType::F32 => put_f32s(out, &mut rng, -0.2, 0.2),
            WeightType::I8 => {
                for b in out.iter_mut() {
                    *b = (rng.uniform(-127.0, 127.0) as i8) as u8;
                }
            }
        },
        Section::Scales(_) => put_f32s(out, &mut rng, 1e-3, 2e-3),
        Section::Bias(l) if l == last => put_f32s(out, &mut rng, 8.0, 12.0),
        Section::Bias(_) => put_f32s(out, &mut rng, 0.0, 0.1),
        _ => {}
    })
    .expect("seed header lays out")
}

/// `count` alpha vectors in rank `rank`, actions 0..4 in turn, basis entries negative and
/// coefficients in [0.1, 0.5].
fn low_rank_alpha(
    case: &Case,
    count: u32,
    rank: u32,
    lookahead: bool,
    symmetry: Symmetry,
    seed: u64,
) -> Vec<u8> {
    let header = Header {
        case: CaseSpec::of(case),
        policy: PolicySpec::LowRankAlphaVectors(LowRankAlphaSpec {
            count,
            rank,
            lookahead,
            symmetry,
        }),
    };
    let mut rng = Rng(seed);
    assemble(&header, |section, out| match section {
        Section::Actions => {
            for (k, b) in out.iter_mut().enumerate() {
                *b = (k % 4) as u8;
            }
        }
        Section::Basis => put_f32s(out, &mut rng, -30.0, -1.0),
        Section::Coefficients => put_f32s(out, &mut rng, 0.1, 0.5),
        _ => {}
    })
    .expect("seed header lays out")
}

/// [`low_rank_alpha`] stored in `i8`: integer basis entries and coefficients, basis block
/// scales in [0.1, 0.3], coefficient scales in [1e-3, 4e-3] and offsets in [-0.5, 0.5].
fn low_rank_alpha_i8(case: &Case, count: u32, rank: u32, seed: u64) -> Vec<u8> {
    let header = Header {
        case: CaseSpec::of(case),
        policy: PolicySpec::LowRankAlphaVectorsI8(LowRankAlphaSpec {
            count,
            rank,
            lookahead: false,
            symmetry: Symmetry::None,
        }),
    };
    let mut rng = Rng(seed);
    assemble(&header, |section, out| match section {
        Section::Actions => {
            for (k, b) in out.iter_mut().enumerate() {
                *b = (k % 4) as u8;
            }
        }
        Section::Basis => {
            for b in out.iter_mut() {
                *b = (rng.uniform(-127.0, -10.0) as i8) as u8;
            }
        }
        Section::Coefficients => {
            for b in out.iter_mut() {
                *b = (rng.uniform(10.0, 127.0) as i8) as u8;
            }
        }
        Section::BasisScales => put_f32s(out, &mut rng, 0.1, 0.3),
        Section::CoefficientScales => put_f32s(out, &mut rng, 1e-3, 4e-3),
        Section::CoefficientOffsets => put_f32s(out, &mut rng, -0.5, 0.5),
        _ => {}
    })
    .expect("seed header lays out")
}

/// `count` alpha vectors with actions 0..4 in turn, entries negative (minus steps left).
fn alpha(case: &Case, count: u32, lookahead: bool, symmetry: Symmetry, seed: u64) -> Vec<u8> {
    let header = Header {
        case: CaseSpec::of(case),
        policy: PolicySpec::AlphaVectors(AlphaSpec {
            count,
            lookahead,
            symmetry,
        }),
    };
    let mut rng = Rng(seed);
    assemble(&header, |section, out| match section {
        Section::Actions => {
            for (k, b) in out.iter_mut().enumerate() {
                *b = (k % 4) as u8;
            }
        }
        Section::Vectors => put_f32s(out, &mut rng, -30.0, -1.0),
        _ => {}
    })
    .expect("seed header lays out")
}

fn main() {
    let dirs: Vec<PathBuf> = std::env::args_os().skip(1).map(PathBuf::from).collect();
    if dirs.is_empty() {
        eprintln!("usage: make_seeds DIR...");
        std::process::exit(2);
    }
    let small = Case::new(
        Grid::new(5, 5).unwrap(),
        Cell::new(2, 2),
        HitModel::Isotropic {
            lambda_over_dx: 1.0,
            r_dt: 1.0,
        },
        3,
        100,
    )
    .unwrap();
    let windy = Case::new(
        Grid::new(9, 5).unwrap(),
        Cell::new(6, 2),
        HitModel::Windy {
            r_bar: 2.5,
            v_bar: 2.0,
            tau_bar: 150.0,
        },
        2,
        500,
    )
    .unwrap();
    let iso = Preset::IsotropicSmall.case();
    let (f32w, i8w) = (WeightType::F32, WeightType::I8);
    // Trailing bytes the loader ignores and the fuzz body reads as options: f64 too, flip the
    // alpha lookahead, h0 = 2, hits 1, 0, 2.
    let control = [0x03u8, 1, 1, 0, 2];
    let mut seeds: Vec<(&str, Vec<u8>)> = vec![
        (
            "net_f32_5x5_d4",
            network(&small, &[16, 8], f32w, Symmetry::D4, 1),
        ),
        (
            "net_i8_5x5_d4",
            network(&small, &[16, 8], i8w, Symmetry::D4, 2),
        ),
        (
            "net_f32_5x5_linear",
            network(&small, &[], f32w, Symmetry::None, 3),
        ),
        ("alpha_5x5", alpha(&small, 4, false, Symmetry::None, 4)),
        (
            "alpha_lookahead_5x5",
            alpha(&small, 4, true, Symmetry::None, 5),
        ),
        (
            "low_rank_alpha_5x5",
            low_rank_alpha(&small, 5, 2, false, Symmetry::None, 12),
        ),
        (
            "low_rank_alpha_lookahead_5x5",
            low_rank_alpha(&small, 5, 3, true, Symmetry::None, 13),
        ),
        ("low_rank_alpha_i8_5x5", low_rank_alpha_i8(&small, 5, 2, 14)),
        (
            "net_f32_isotropic_small_d4",
            network(&iso, &[2], f32w, Symmetry::D4, 6),
        ),
        (
            "net_i8_isotropic_small_d4",
            network(&iso, &[6, 4], i8w, Symmetry::D4, 7),
        ),
        (
            "alpha_isotropic_small",
            alpha(&iso, 2, false, Symmetry::None, 8),
        ),
        (
            "alpha_lookahead_isotropic_small",
            alpha(&iso, 2, true, Symmetry::None, 9),
        ),
        (
            "net_f32_windy_9x5_yflip",
            network(&windy, &[8], f32w, Symmetry::YFlip, 10),
        ),
        (
            "alpha_lookahead_windy_9x5",
            alpha(&windy, 3, true, Symmetry::None, 11),
        ),
        (
            "alpha_yflip_windy_9x5",
            alpha(&windy, 3, false, Symmetry::YFlip, 15),
        ),
        (
            "low_rank_alpha_lookahead_yflip_windy_9x5",
            low_rank_alpha(&windy, 4, 2, true, Symmetry::YFlip, 16),
        ),
        (
            "features_f32_windy_9x5",
            feature_network(&windy, &[8, 8], f32w, 12),
        ),
        ("features_i8_5x5", feature_network(&small, &[4], i8w, 13)),
    ];
    for name in ["net_i8_5x5_d4", "alpha_5x5"] {
        let mut bytes = seeds.iter().find(|(n, _)| *n == name).unwrap().1.clone();
        bytes.extend_from_slice(&control);
        seeds.push((
            if name == "alpha_5x5" {
                "alpha_5x5_control"
            } else {
                "net_i8_5x5_control"
            },
            bytes,
        ));
    }
    let mut total = 0;
    for (name, bytes) in &seeds {
        // Every seed is a valid file for its case, and runs through the fuzz body cleanly.
        let file = PolicyFile::parse(bytes).unwrap_or_else(|e| panic!("{name}: {e}"));
        PolicyFile::load(bytes, file.case()).unwrap();
        plume_fuzz::exercise(bytes);
        for dir in &dirs {
            std::fs::create_dir_all(dir).unwrap();
            std::fs::write(dir.join(name), bytes).unwrap();
        }
        println!("{name:36} {:6} bytes", bytes.len());
        total += bytes.len();
    }
    println!("{} seeds, {total} bytes per directory", seeds.len());
}
