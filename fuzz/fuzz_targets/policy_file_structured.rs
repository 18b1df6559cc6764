//! Structure-aware: the fuzz input picks a header (grid, start, hit model, hit values, network
//! widths / weight type / symmetry, or alpha count / lookahead) and the payload's values, and
//! the file is laid out with the runtime's `FileLayout` (`plume_fuzz::assemble`), so that every
//! shape, not only the seeds', reaches the loader and the policies. Byte-level mutation of whole
//! files (`policy_file_crc_fixed`) rarely changes a shape, since the length field and the
//! sections must move with it.
//!
//! Checks, besides `plume_fuzz::exercise`: a file whose header lays out and whose values are
//! all finite (scales non-negative, actions 0..4) parses, and one that holds a bad value does
//! not.
#![no_main]

use libfuzzer_sys::arbitrary::{Result, Unstructured};
use libfuzzer_sys::fuzz_target;
use plume_runtime::file::{
    AlphaSpec, CaseSpec, FileLayout, Header, LOW_RANK_BLOCK, LowRankAlphaSpec, MAX_LAYERS,
    NetworkSpec, PolicyFile, PolicySpec, Section, WeightType,
};
use plume_runtime::grid::{Cell, Symmetry};
use plume_runtime::model::HitModel;

fn rare(u: &mut Unstructured<'_>) -> Result<bool> {
    u.ratio(1u8, 16)
}

fn header(u: &mut Unstructured<'_>) -> Result<Header> {
    let side = |u: &mut Unstructured<'_>| -> Result<u16> {
        if rare(u)? {
            u.int_in_range(0..=45)
        } else {
            u.int_in_range(1..=12)
        }
    };
    let (nx, ny) = (side(u)?, side(u)?);
    let start = if rare(u)? {
        Cell::new(u.arbitrary()?, u.arbitrary()?)
    } else {
        Cell::new(
            u.int_in_range(0..=nx.saturating_sub(1))?,
            u.int_in_range(0..=ny.saturating_sub(1))?,
        )
    };
    let scaled = |u: &mut Unstructured<'_>, lo: f64, span: f64| -> Result<f64> {
        if rare(u)? {
            Ok(f64::from_bits(u.arbitrary()?))
        } else {
            Ok(lo + span * f64::from(u.arbitrary::<u16>()?) / 65535.0)
        }
    };
    let hit_model = if u.arbitrary()? {
        HitModel::Isotropic {
            lambda_over_dx: scaled(u, 0.5, 10.0)?,
            r_dt: scaled(u, 1e-3, 10.0)?,
        }
    } else {
        HitModel::Windy {
            r_bar: scaled(u, 1e-3, 5.0)?,
            v_bar: scaled(u, 0.0, 5.0)?,
            tau_bar: scaled(u, 1e-2, 500.0)?,
        }
    };
    let hit_values = if rare(u)? {
        u.arbitrary()?
    } else {
        u.int_in_range(2..=8)?
    };
    let t_max = u.arbitrary()?;
    let offsets = (2 * u32::from(nx.max(1)) - 1) * (2 * u32::from(ny.max(1)) - 1);
    let policy = if u.arbitrary()? {
        let layers = if rare(u)? {
            u.int_in_range(0..=MAX_LAYERS)?
        } else {
            u.int_in_range(1..=4)?
        };
        let mut widths = heapless::Vec::new();
        let first = if rare(u)? { u.arbitrary()? } else { offsets };
        let _ = widths.push(first);
        for l in 0..layers {
            let w = if l + 1 == layers {
                if rare(u)? { u.int_in_range(0..=3)? } else { 1 }
            } else if rare(u)? {
                u.int_in_range(0..=200)?
            } else {
                u.int_in_range(1..=40)?
            };
            let _ = widths.push(w);
        }
        PolicySpec::ValueNetwork(NetworkSpec {
            widths,
            weights: *u.choose(&[WeightType::F32, WeightType::I8])?,
            symmetry: *u.choose(&[Symmetry::None, Symmetry::YFlip, Symmetry::D4])?,
        })
    } else {
        let count = if rare(u)? {
            u.int_in_range(0..=40)?
        } else {
            u.int_in_range(1..=6)?
        };
        let lookahead = u.arbitrary()?;
        // Only the flip is an alpha-vector set's group: D4 must be refused.
        let symmetry = *u.choose(&[Symmetry::None, Symmetry::YFlip, Symmetry::D4])?;
        if u.arbitrary()? {
            PolicySpec::AlphaVectors(AlphaSpec {
                count,
                lookahead,
                symmetry,
            })
        } else {
            // Rank 1 to count is valid; 0 and above count must be refused.
            let rank = if rare(u)? {
                u.int_in_range(0..=42)?
            } else {
                u.int_in_range(1..=count.max(1))?
            };
            let spec = LowRankAlphaSpec {
                count,
                rank,
                lookahead,
                symmetry,
            };
            if u.arbitrary()? {
                PolicySpec::LowRankAlphaVectorsI8(spec)
            } else {
                PolicySpec::LowRankAlphaVectors(spec)
            }
        }
    };
    Ok(Header {
        case: CaseSpec {
            nx,
            ny,
            start,
            hit_model,
            hit_values,
            t_max,
        },
        policy,
    })
}

/// True if a low-rank set's finite parts combine past what `f32` holds: some vector's bound
/// `max |β| · Σ_j |c_kj|`, summed in `f32` in order as the runtime does (an overflow to
/// infinity counts), above half of `f32::MAX` (the runtime refuses such a file). In an `i8`
/// set the numbers are `q · scale`, dequantized as the runtime reads them.
fn low_rank_overflows(header: &Header, bytes: &[u8]) -> bool {
    let (spec, quantized) = match header.policy {
        PolicySpec::LowRankAlphaVectors(spec) => (spec, false),
        PolicySpec::LowRankAlphaVectorsI8(spec) => (spec, true),
        _ => return false,
    };
    let Ok(layout) = FileLayout::for_header(header) else {
        return false;
    };
    let raw = |section: Section| -> &[u8] { layout.section(section).map_or(&[], |r| &bytes[r]) };
    let f32s = |section: Section| -> Vec<f32> {
        raw(section)
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    };
    let rank = spec.rank.max(1) as usize;
    let (basis, coefficients) = if quantized {
        let (basis_scales, coefficient_scales) =
            (f32s(Section::BasisScales), f32s(Section::CoefficientScales));
        let basis_q = raw(Section::Basis);
        let len = basis_q.len() / rank;
        let blocks = len.div_ceil(LOW_RANK_BLOCK);
        let basis: Vec<f32> = basis_q
            .iter()
            .enumerate()
            .map(|(n, &q)| {
                let (j, i) = (n / len, n % len);
                f32::from(q as i8) * basis_scales[j * blocks + i / LOW_RANK_BLOCK]
            })
            .collect();
        let coefficients: Vec<f32> = raw(Section::Coefficients)
            .iter()
            .enumerate()
            .map(|(n, &q)| f32::from(q as i8) * coefficient_scales[n % rank])
            .collect();
        (basis, coefficients)
    } else {
        (f32s(Section::Basis), f32s(Section::Coefficients))
    };
    if basis.iter().chain(&coefficients).any(|v| !v.is_finite()) {
        return true;
    }
    let largest = basis.iter().map(|v| v.abs()).fold(0.0, f32::max);
    coefficients
        .chunks(rank)
        .any(|row| largest * row.iter().map(|v| v.abs()).sum::<f32>() > f32::MAX / 2.0)
}

fuzz_target!(|data: &[u8]| {
    let mut u = Unstructured::new(data);
    let Ok(header) = header(&mut u) else {
        return;
    };
    // How values are drawn: 0 small, 1 large (products overflow f32), 2 raw bits (NaN, inf).
    let mode = u.int_in_range(0u8..=2).unwrap_or(0);
    let mut valid = true;
    let mut value = |u: &mut Unstructured<'_>, offset: f32| -> f32 {
        let v = match mode {
            0 => offset + f32::from(u.arbitrary::<i8>().unwrap_or(0)) * 0.02,
            1 => f32::from(u.arbitrary::<i8>().unwrap_or(0)) * 2.0e36,
            _ => f32::from_bits(u.arbitrary().unwrap_or(0)),
        };
        valid &= v.is_finite();
        v
    };
    let network = match &header.policy {
        PolicySpec::ValueNetwork(n) => Some(n),
        PolicySpec::FeatureNetwork(f) => Some(&f.network),
        PolicySpec::AlphaVectors(_)
        | PolicySpec::LowRankAlphaVectors(_)
        | PolicySpec::LowRankAlphaVectorsI8(_) => None,
    };
    let last = network.map_or(0, |n| n.layers().saturating_sub(1));
    let i8_kernels = network.is_some_and(|n| n.weights == WeightType::I8);
    let i8_low_rank = matches!(header.policy, PolicySpec::LowRankAlphaVectorsI8(_));
    let put = |out: &mut [u8], f: &mut dyn FnMut() -> f32| {
        for chunk in out.chunks_exact_mut(4) {
            chunk.copy_from_slice(&f().to_le_bytes());
        }
    };
    let mut bad_action = false;
    let mut bad_scale = false;
    let built = plume_fuzz::assemble(&header, |section, out| match section {
        Section::Kernel(_) => {
            if i8_kernels {
                for b in out.iter_mut() {
                    *b = u.arbitrary().unwrap_or(0);
                }
            } else {
                put(out, &mut || value(&mut u, 0.0));
            }
        }
        Section::Basis | Section::Coefficients if i8_low_rank => {
            for b in out.iter_mut() {
                *b = u.arbitrary().unwrap_or(0);
            }
        }
        Section::Scales(_) | Section::BasisScales | Section::CoefficientScales => {
            put(out, &mut || {
                let v = value(&mut u, 0.03).abs();
                // Raw bits may give a negative scale (or -0.0, which is allowed).
                if mode == 2 && u.ratio(1u8, 8).unwrap_or(false) {
                    bad_scale |= v > 0.0;
                    -v
                } else {
                    v
                }
            })
        }
        Section::Bias(l) => put(out, &mut || {
            value(&mut u, if l == last { 10.0 } else { 0.0 })
        }),
        Section::Actions => {
            for b in out.iter_mut() {
                *b = if u.ratio(1u8, 32).unwrap_or(false) {
                    u.int_in_range(4..=255).unwrap_or(4)
                } else {
                    u.int_in_range(0..=3).unwrap_or(0)
                };
                bad_action |= *b >= 4;
            }
        }
        Section::Vectors | Section::Basis => put(out, &mut || value(&mut u, -10.0)),
        Section::Coefficients => put(out, &mut || value(&mut u, 0.5)),
        _ => {}
    });
    let Ok(mut bytes) = built else {
        return;
    };
    let valid = valid && !bad_action && !bad_scale && !low_rank_overflows(&header, &bytes);
    let parsed = PolicyFile::parse(&bytes);
    assert_eq!(
        parsed.is_ok(),
        valid,
        "a laid-out file with valid = {valid} parsed as {:?}",
        parsed.as_ref().err()
    );
    // Trailing control bytes, as `exercise` reads them.
    let n = u.len().min(5);
    bytes.extend_from_slice(u.bytes(n).unwrap_or(&[]));
    plume_fuzz::exercise(&bytes);
});
