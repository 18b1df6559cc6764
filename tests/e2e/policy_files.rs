//! Policy files under bad input: every truncation, wrong magic, version and flags, corrupted
//! bytes (with and without a CRC fixed up to get past the checksum), non-finite weights, shapes
//! that contradict the length, the wrong case; and a proptest that mutates valid files of every
//! kind. Loading never panics, and a file that loads decides without panicking.

use plume_runtime::case::{Case, Preset};
use plume_runtime::file::{CRC_LEN, FileError, PolicyFile, WeightType, crc32};
use plume_runtime::grid::{Cell, Grid, Symmetry};
use plume_runtime::model::{HitModel, Likelihood};
use plume_runtime::policy::{FilePolicy, Policy};
use plume_runtime::prior::initial_belief;
use plume_trainer::io::policy_file::{self, Dense, Network};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};

fn small_case() -> Case {
    let model = HitModel::Isotropic {
        lambda_over_dx: 1.0,
        r_dt: 1.0,
    };
    let grid = Grid::new(5, 5).unwrap();
    Case::new(grid, Cell::new(2, 2), model, 3, 50).unwrap()
}

fn network(case: &Case) -> Network {
    let dense = |inputs: usize, outputs: usize| Dense {
        inputs,
        outputs,
        kernel: (0..inputs * outputs)
            .map(|i| ((i * 7919) % 13) as f32 / 13.0 - 0.4)
            .collect(),
        bias: vec![0.5; outputs],
    };
    let inputs = case.grid().offsets();
    Network {
        layers: vec![dense(inputs, 6), dense(6, 1)],
        symmetry: Symmetry::D4,
    }
}

/// One valid file of each kind and weight type.
fn valid_files(case: &Case) -> Vec<Vec<u8>> {
    let net = network(case);
    let len = case.grid().offsets();
    let vectors: Vec<f32> = (0..3 * len).map(|i| -((i % 17) as f32)).collect();
    vec![
        policy_file::write_network(case, &net, WeightType::F32).unwrap(),
        policy_file::write_network(case, &net, WeightType::I8).unwrap(),
        policy_file::write_alpha_vectors(case, &[0, 1, 3], &vectors, false).unwrap(),
        policy_file::write_alpha_vectors(case, &[2, 1, 3], &vectors, true).unwrap(),
    ]
}

fn fix_crc(bytes: &mut [u8]) {
    let total = bytes.len();
    let crc = crc32(&bytes[..total - CRC_LEN]);
    bytes[total - CRC_LEN..].copy_from_slice(&crc.to_le_bytes());
}

/// Loads `bytes` and, if it loads, makes a few decisions with it.
fn load_and_decide(bytes: &[u8], case: &Case) -> Result<(), FileError> {
    let file = PolicyFile::load(bytes, case)?;
    let mut table = vec![0.0f32; Likelihood::<f32>::table_len(case)];
    let lik = Likelihood::build(case, &mut table).unwrap();
    let mut scratch = vec![0.0f32; FilePolicy::<f32>::scratch_len(&file)];
    let mut policy = match FilePolicy::new(&file, lik, &mut scratch) {
        Ok(p) => p,
        Err(_) => return Ok(()),
    };
    let mut storage = vec![0.0f32; case.grid().cells()];
    let mut belief = initial_belief(case, &lik, 1, &mut storage).unwrap();
    for _ in 0..3 {
        let Ok(action) = policy.choose(&belief) else {
            break;
        };
        let cell = case.grid().step_or_stay(belief.agent(), action);
        if belief.observe(&lik, cell, 0).is_err() {
            break;
        }
    }
    Ok(())
}

#[test]
fn every_truncation_is_an_error() {
    let case = small_case();
    for bytes in valid_files(&case) {
        assert!(load_and_decide(&bytes, &case).is_ok());
        for n in 0..bytes.len() {
            let err = PolicyFile::parse(&bytes[..n]).unwrap_err();
            assert!(
                matches!(err, FileError::Truncated { .. }),
                "{n} of {} bytes: {err}",
                bytes.len()
            );
        }
        // Trailing bytes (an erased flash partition) are ignored.
        let mut padded = bytes.clone();
        padded.extend(std::iter::repeat_n(0xFF, 100));
        assert!(PolicyFile::load(&padded, &case).is_ok());
    }
}

#[test]
fn framing_errors_are_typed() {
    let case = small_case();
    let bytes = &valid_files(&case)[0];
    let with = |at: usize, value: u8| {
        let mut b = bytes.clone();
        b[at] = value;
        b
    };
    assert_eq!(
        PolicyFile::parse(&with(0, b'X')).unwrap_err(),
        FileError::BadMagic
    );
    assert_eq!(
        PolicyFile::parse(&with(8, 4)).unwrap_err(),
        FileError::UnsupportedVersion(4)
    );
    assert_eq!(
        PolicyFile::parse(&with(10, 1)).unwrap_err(),
        FileError::UnsupportedFlags(1)
    );
    let mid = bytes.len() / 2;
    assert!(matches!(
        PolicyFile::parse(&with(mid, bytes[mid] ^ 0x40)).unwrap_err(),
        FileError::CrcMismatch { .. }
    ));
    assert_eq!(
        PolicyFile::load(bytes, &Preset::IsotropicSmall.case()).unwrap_err(),
        FileError::CaseMismatch
    );
}

#[test]
fn non_finite_weights_and_bad_actions_are_refused_past_the_crc() {
    let case = small_case();
    let files = valid_files(&case);
    // The first f32 of the first layer's kernel, at the first aligned payload offset.
    let file = PolicyFile::parse(&files[0]).unwrap();
    let start = {
        let header_len = u32::from_le_bytes(files[0][12..16].try_into().unwrap()) as usize;
        (20 + header_len).div_ceil(64) * 64
    };
    assert!(file.network().is_ok());
    let mut bad = files[0].clone();
    bad[start..start + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    fix_crc(&mut bad);
    assert!(matches!(
        PolicyFile::parse(&bad).unwrap_err(),
        FileError::NonFinite {
            section: "kernel",
            layer: 0,
            index: 0
        }
    ));
    let mut bad = files[2].clone();
    bad[start + 1] = 7;
    fix_crc(&mut bad);
    assert_eq!(
        PolicyFile::parse(&bad).unwrap_err(),
        FileError::BadAction {
            vector: 1,
            action: 7
        }
    );
    // A total length that disagrees with the header's shapes.
    let mut bad = files[0].clone();
    bad.truncate(bad.len() - 64 - CRC_LEN);
    let total = bad.len() as u32 + CRC_LEN as u32;
    bad[16..20].copy_from_slice(&total.to_le_bytes());
    bad.extend([0; CRC_LEN]);
    fix_crc(&mut bad);
    assert!(matches!(
        PolicyFile::parse(&bad).unwrap_err(),
        FileError::InconsistentShapes(_)
    ));
}

#[test]
fn mutated_files_never_panic() {
    let case = small_case();
    let files = valid_files(&case);
    let mut runner = TestRunner::new_with_rng(
        Config {
            cases: 3000,
            failure_persistence: None,
            ..Config::default()
        },
        TestRng::from_seed(RngAlgorithm::ChaCha, &[11; 32]),
    );
    let mutation = (
        0..files.len(),
        prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8),
        any::<bool>(),
        any::<prop::sample::Index>(),
        any::<bool>(),
    );
    runner
        .run(&mutation, |(which, edits, fix, cut, truncate)| {
            let mut bytes = files[which].clone();
            for (at, value) in edits {
                let i = at.index(bytes.len());
                bytes[i] = value;
            }
            if fix {
                // Past the CRC, so the header decoder and shape checks see the damage.
                let total = u32::from_le_bytes(bytes[16..20].try_into().unwrap()) as usize;
                if (24..=bytes.len()).contains(&total) {
                    fix_crc(&mut bytes[..total]);
                }
            }
            if truncate {
                bytes.truncate(cut.index(bytes.len() + 1));
            }
            let _ = load_and_decide(&bytes, &case);
            Ok(())
        })
        .unwrap();
}

/// One policy, one byte string: padding must be zero and the header postcard's canonical
/// encoding, so a file that loads is exactly what the writer makes of it.
#[test]
fn non_canonical_files_are_refused() {
    let case = small_case();
    let bytes = valid_files(&case).remove(0);
    let header_len = u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
    let payload = (20 + header_len).div_ceil(64) * 64;
    assert!(
        payload > 20 + header_len,
        "this file has padding after its header"
    );
    let mut padded = bytes.clone();
    padded[20 + header_len] = 1;
    fix_crc(&mut padded);
    assert_eq!(
        PolicyFile::parse(&padded).unwrap_err(),
        FileError::InconsistentShapes("non-zero padding")
    );
    // The same header with t_max = 50 as an overlong varint (0xb2 0x00 instead of 0x32) and
    // the rest shifted by one byte: it decodes, but is not the canonical encoding.
    let header = &bytes[20..20 + header_len];
    let at = header
        .windows(1)
        .rposition(|w| w[0] == 50)
        .expect("t_max byte");
    let mut long = bytes[..20].to_vec();
    long[12..16].copy_from_slice(&(header_len as u32 + 1).to_le_bytes());
    long.extend_from_slice(&header[..at]);
    long.extend_from_slice(&[0xb2, 0x00]);
    long.extend_from_slice(&header[at + 1..]);
    long.resize(payload, 0);
    long.extend_from_slice(&bytes[payload..]);
    fix_crc(&mut long);
    assert_eq!(PolicyFile::parse(&long).unwrap_err(), FileError::BadHeader);
}

#[test]
fn lookahead_on_a_set_built_without_it_is_an_error_not_a_panic() {
    use plume_runtime::policy::{AlphaVectors, PolicyError};
    let case = small_case();
    let bytes = &valid_files(&case)[2];
    let file = PolicyFile::load(bytes, &case).unwrap();
    let mut table = vec![0.0f32; Likelihood::<f32>::table_len(&case)];
    let lik = Likelihood::build(&case, &mut table).unwrap();
    let mut scratch = vec![0.0f32; AlphaVectors::<f32>::scratch_len(&file, None).unwrap()];
    let mut policy = AlphaVectors::new(&file, lik, &mut scratch, None).unwrap();
    let mut storage = vec![0.0f32; case.grid().cells()];
    let belief = initial_belief(&case, &lik, 1, &mut storage).unwrap();
    assert!(matches!(
        policy.lookahead_scores(&belief),
        Err(PolicyError::ScratchTooSmall { .. })
    ));
    assert!(policy.choose(&belief).is_ok());
}
