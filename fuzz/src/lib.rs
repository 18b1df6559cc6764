//! The bodies the fuzz targets share. The policy-file targets parse arbitrary bytes as a policy
//! file and, when they parse, run the policy they hold for a few decisions, asserting the
//! loader's promises; the `recording` target's body is in [`recording`].
//!
//! Promises checked (a broken one panics, which libFuzzer reports as a crash):
//! - `PolicyFile::parse` returns `Ok` or `Err`, never panics, never loops;
//! - a parsed file is `load`able for its own case, its layout recomputes to its length, its
//!   views agree with its header and hold only finite, in-range values;
//! - its likelihood table (with its log plane) builds, `FilePolicy::new` accepts `scratch_len` elements of scratch
//!   and refuses one fewer with `ScratchTooSmall`, and asking for the other kind is `WrongKind`;
//! - every decision, `Q` value, `V` and lookahead score is finite or an error, never a panic;
//! - belief updates after each decision return `Ok` or `Err`, never panic.
//!
//! The bytes past the file's total length (which the loader ignores) steer the run: byte 0 picks
//! options (bit 0: also run in `f64`; bit 1: flip an alpha set's lookahead), byte 1 the initial
//! hit `h0`, bytes 2.. the hits observed after each decision. Without them the run is `f32`
//! with `h0 = 1` and hits `0, 1, 2, ...`.

pub mod recording;

use plume_runtime::Real;
use plume_runtime::belief::Belief;
use plume_runtime::file::{
    CRC_LEN, FileError, FileLayout, Header, MAX_LAYERS, PREFIX_LEN, PolicyFile, PolicySpec,
    Section, WeightType, crc32, write_file,
};
use plume_runtime::model::Likelihood;
use plume_runtime::policy::{
    AlphaVectors, FeatureNetwork, FilePolicy, Policy, PolicyError, ValueNetwork,
};
use plume_runtime::prior;

/// Files for grids with more cells than this are parsed and checked but not run: building the
/// likelihood table (one `K0` per offset) would dominate the fuzzer's time.
pub const MAX_CELLS: usize = 41 * 41;
/// Scratch (in `f32` elements) above which a parsed file is not run.
pub const MAX_SCRATCH: usize = 1 << 20;
/// Decisions per run.
pub const DECISIONS: usize = 3;

/// Rewrites the CRC of `data` in place, over `data[..L-4]` with `L` the total length at bytes
/// 16..20, when `L` is at least the fixed prefix plus the CRC and fits in `data`. Returns
/// whether it did.
pub fn fix_crc(data: &mut [u8]) -> bool {
    if data.len() < PREFIX_LEN {
        return false;
    }
    let total = u32::from_le_bytes([data[16], data[17], data[18], data[19]]) as usize;
    if total < PREFIX_LEN + CRC_LEN || total > data.len() {
        return false;
    }
    let crc = crc32(&data[..total - CRC_LEN]);
    data[total - CRC_LEN..total].copy_from_slice(&crc.to_le_bytes());
    true
}

/// Frames `header` and fills each payload section with `fill`, with the runtime's own writer
/// (`plume_runtime::file::write_file`, as the trainer's writer does); values are not checked.
/// `Err` when the header does not lay out.
pub fn assemble(
    header: &Header,
    fill: impl FnMut(Section, &mut [u8]),
) -> Result<Vec<u8>, FileError> {
    let layout = FileLayout::for_header(header)?;
    let mut bytes = vec![0u8; layout.total_len()];
    write_file(header, &mut bytes, fill)?;
    Ok(bytes)
}

/// Parses `data` and, if it is a policy file, checks it and runs its policy.
pub fn exercise(data: &[u8]) {
    let Ok(file) = PolicyFile::parse(data) else {
        return;
    };
    check_file(&file, data);
    if file.case().grid().cells() > MAX_CELLS {
        return;
    }
    let control = &data[file.bytes().len()..];
    let options = control.first().copied().unwrap_or(0);
    run::<f32>(&file, control);
    if options & 1 == 1 {
        run::<f64>(&file, control);
    }
}

/// What a parsed file promises about itself, without running it.
fn check_file(file: &PolicyFile<'_>, data: &[u8]) {
    let bytes = file.bytes();
    let total = u32::from_le_bytes([data[16], data[17], data[18], data[19]]) as usize;
    assert_eq!(bytes.len(), total, "file length is not the length field");
    assert_eq!(bytes, &data[..total]);
    let header_len = u32::from_le_bytes([data[12], data[13], data[14], data[15]]) as usize;
    let version = u16::from_le_bytes([data[8], data[9]]);
    let layout =
        FileLayout::new(file.header(), header_len, version).expect("a parsed header lays out");
    assert_eq!(layout.version(), version);
    assert_eq!(
        layout.total_len(),
        total,
        "layout disagrees with the parsed length"
    );
    assert_eq!(layout.payload_start() % plume_runtime::file::ALIGN, 0);
    assert!(layout.payload_start() >= PREFIX_LEN + header_len);

    let case = file.case();
    assert!(file.header().case.matches(case));
    assert!(
        PolicyFile::load(data, case).is_ok(),
        "a parsed file does not load for its own case"
    );
    let grid = case.grid();
    assert!(grid.contains(case.start()));
    assert!((2..=plume_runtime::model::MAX_HIT_VALUES).contains(&case.hit_values()));

    match &file.header().policy {
        PolicySpec::ValueNetwork(spec) => {
            assert_eq!(file.alpha_vectors().err(), Some(FileError::WrongKind));
            let net = file.network().expect("a network file has a network");
            let layers = net.layers();
            assert!((1..=MAX_LAYERS).contains(&layers.len()));
            assert_eq!(layers.len(), spec.layers());
            assert_eq!(layers[0].inputs(), grid.offsets());
            assert_eq!(layers[layers.len() - 1].outputs(), 1);
            assert_eq!(net.max_hidden_width(), spec.max_hidden_width());
            let mut weight_bytes = 0;
            for (l, layer) in layers.iter().enumerate() {
                assert_eq!(layer.weights(), spec.weights);
                if l + 1 < layers.len() {
                    assert_eq!(layer.outputs(), layers[l + 1].inputs());
                }
                for o in 0..layer.outputs() {
                    assert!(layer.bias(o).is_finite());
                    let scale = layer.scale(o);
                    assert!(scale.is_finite() && scale >= 0.0);
                }
                if layer.weights() == WeightType::F32 {
                    for i in 0..layer.inputs() {
                        for o in 0..layer.outputs() {
                            assert!(layer.weight(i, o).is_finite());
                        }
                    }
                }
                weight_bytes += layer.bytes();
            }
            assert_eq!(net.weight_bytes(), weight_bytes);
            assert!(weight_bytes <= total);
        }
        PolicySpec::FeatureNetwork(spec) => {
            assert_eq!(file.network().err(), Some(FileError::WrongKind));
            assert_eq!(file.alpha_vectors().err(), Some(FileError::WrongKind));
            let (features, net) = file
                .feature_network()
                .expect("a feature file has a network");
            assert_eq!(features, spec.features);
            let layers = net.layers();
            assert_eq!(layers.len(), spec.network.layers());
            assert_eq!(layers[0].inputs(), features.len());
            assert_eq!(layers[layers.len() - 1].outputs(), 1);
            assert_eq!(net.symmetry(), plume_runtime::grid::Symmetry::None);
            for layer in layers {
                assert_eq!(layer.weights(), spec.network.weights);
                for o in 0..layer.outputs() {
                    assert!(layer.bias(o).is_finite());
                }
            }
            assert!(net.weight_bytes() <= total);
        }
        PolicySpec::AlphaVectors(_)
        | PolicySpec::LowRankAlphaVectors(_)
        | PolicySpec::LowRankAlphaVectorsI8(_) => {
            let (count, rank, lookahead) = alpha_shape(&file.header().policy);
            assert_eq!(file.network().err(), Some(FileError::WrongKind));
            let set = file.alpha_vectors().expect("an alpha file has vectors");
            assert_eq!(set.count(), count);
            assert_eq!(set.rank(), rank);
            assert!(rank <= count);
            assert!(!set.is_empty());
            assert_eq!(set.len(), grid.offsets());
            assert_eq!(set.lookahead(), lookahead);
            assert!(set.bytes() <= total);
            for k in 0..set.count() {
                assert!(set.action(k) < 4);
                for i in 0..set.len() {
                    assert!(set.entry(k, i).is_finite());
                }
            }
        }
    }
}

/// An alpha-vector header's vector count, rank (0: dense) and lookahead.
fn alpha_shape(policy: &PolicySpec) -> (usize, usize, bool) {
    match policy {
        PolicySpec::AlphaVectors(spec) => (spec.count as usize, 0, spec.lookahead),
        PolicySpec::LowRankAlphaVectors(spec) | PolicySpec::LowRankAlphaVectorsI8(spec) => {
            (spec.count as usize, spec.rank as usize, spec.lookahead)
        }
        _ => unreachable!("not an alpha-vector header"),
    }
}

/// Builds the tables and the policy in `T` and runs a few decisions and belief updates.
fn run<T: Real>(file: &PolicyFile<'_>, control: &[u8]) {
    let case = file.case();
    let grid = case.grid();
    let hit_values = case.hit_values();
    let n = Likelihood::<T>::table_len(case);
    let (mut table, mut log_table) = (vec![T::ZERO; n], vec![T::ZERO; n]);
    // A feature network needs the log plane (its entropies); the other kinds ignore it.
    let lik = Likelihood::build_with_log(case, &mut table, &mut log_table)
        .expect("a valid case's table builds");

    let needed = FilePolicy::<T>::scratch_len(file);
    if needed > MAX_SCRATCH {
        return;
    }
    assert!(needed > 0, "scratch_len is 0 for a valid file");

    // One element short is refused, not a panic later.
    let mut short = vec![0.0f32; needed - 1];
    match FilePolicy::new(file, lik, &mut short) {
        Err(PolicyError::ScratchTooSmall { needed: n, given }) => {
            assert_eq!((n, given), (needed, needed - 1));
        }
        other => panic!("short scratch accepted or refused oddly: {other:?}"),
    }

    let options = control.first().copied().unwrap_or(0);
    let h0 = 1 + control.get(1).map_or(0, |&b| usize::from(b)) % (hit_values - 1);
    let hit_at = |step: usize| control.get(2 + step).map_or(step, |&b| usize::from(b)) % hit_values;

    let mut storage = vec![T::ZERO; grid.cells()];
    let mut belief = match prior::initial_belief(case, &lik, h0, &mut storage) {
        Ok(b) => b,
        // h0 may be impossible (or underflow) on an odd case: start from the uniform prior.
        Err(_) => Belief::uniform(grid, case.start(), &mut storage)
            .expect("the uniform prior of a valid case"),
    };

    let mut scratch = vec![0.0f32; needed];
    match &file.header().policy {
        PolicySpec::ValueNetwork(_) => {
            let mut other = vec![0.0f32; grid.cells() * 4 * hit_values];
            assert!(matches!(
                AlphaVectors::new(file, lik, &mut other, None),
                Err(PolicyError::File(FileError::WrongKind))
            ));
            let mut policy =
                ValueNetwork::new(file, lik, &mut scratch).expect("scratch_len is enough");
            for step in 0..DECISIONS {
                for symmetric in [false, true] {
                    if let Ok(v) = policy.value(&belief, symmetric) {
                        assert!(v.is_finite(), "V = {v}");
                    }
                }
                if let Ok(q) = policy.q_values(&belief) {
                    assert!(q.iter().all(|q| q.is_finite()), "Q = {q:?}");
                }
                let Ok(action) = policy.choose(&belief) else {
                    break;
                };
                assert!(policy.last_q().iter().all(|q| q.is_finite()));
                if !step_belief(&mut belief, &lik, action, hit_at(step)) {
                    break;
                }
            }
        }
        PolicySpec::FeatureNetwork(_) => {
            assert!(matches!(
                ValueNetwork::new(file, lik, &mut vec![0.0f32; needed]),
                Err(PolicyError::File(FileError::WrongKind))
            ));
            let mut policy =
                FeatureNetwork::new(file, lik, &mut scratch).expect("scratch_len is enough");
            for step in 0..DECISIONS {
                if let Ok(v) = policy.value(&belief) {
                    assert!(v.is_finite(), "V = {v}");
                }
                if let Ok(q) = policy.q_values(&belief) {
                    assert!(q.iter().all(|q| q.is_finite()), "Q = {q:?}");
                }
                let Ok(action) = policy.choose(&belief) else {
                    break;
                };
                assert!(policy.last_q().iter().all(|q| q.is_finite()));
                if !step_belief(&mut belief, &lik, action, hit_at(step)) {
                    break;
                }
            }
        }
        PolicySpec::AlphaVectors(_)
        | PolicySpec::LowRankAlphaVectors(_)
        | PolicySpec::LowRankAlphaVectorsI8(_) => {
            assert!(matches!(
                ValueNetwork::new(file, lik, &mut vec![0.0f32; needed]),
                Err(PolicyError::File(FileError::WrongKind))
            ));
            let (count, _, file_lookahead) = alpha_shape(&file.header().policy);
            let flip = options & 2 == 2;
            let lookahead = file_lookahead != flip;
            let mut scratch = if flip {
                let n = AlphaVectors::<T>::scratch_len(file, Some(lookahead))
                    .expect("alpha file has vectors");
                vec![0.0f32; n]
            } else {
                scratch
            };
            let mut policy = AlphaVectors::new(file, lik, &mut scratch, Some(lookahead))
                .expect("scratch_len is enough");
            for step in 0..DECISIONS {
                if let Ok(best) = policy.value(&belief) {
                    assert!(best.value.is_finite(), "V = {}", best.value);
                    assert!(best.vector < count);
                    let flips = file.alpha_vectors().map(|set| set.symmetry().copies());
                    assert!(
                        !best.mirrored || flips == Ok(2),
                        "a mirror in a set without flip"
                    );
                }
                // `lookahead_scores` needs the lookahead scratch (4·H·cells): only call it
                // when the policy was sized for it (see the README's findings).
                if lookahead && let Ok(scores) = policy.lookahead_scores(&belief) {
                    assert!(scores.iter().all(|s| s.is_finite()), "scores = {scores:?}");
                }
                let Ok(action) = policy.choose(&belief) else {
                    break;
                };
                if !step_belief(&mut belief, &lik, action, hit_at(step)) {
                    break;
                }
            }
        }
    }

    // The kind-generic wrapper, as firmware uses it.
    let mut scratch = vec![0.0f32; needed];
    let mut policy = FilePolicy::new(file, lik, &mut scratch).expect("scratch_len is enough");
    let _ = policy.choose(&belief);
}

/// Moves the agent by `action` and observes `hit` (or the first possible hit value after it).
/// Returns false when no observation is possible any more.
fn step_belief<T: Real>(
    belief: &mut Belief<'_, T>,
    lik: &Likelihood<'_, T>,
    action: plume_runtime::grid::Action,
    hit: usize,
) -> bool {
    let cell = belief.grid().step_or_stay(belief.agent(), action);
    let hit_values = lik.hit_values();
    (0..hit_values).any(|i| belief.observe(lik, cell, (hit + i) % hit_values).is_ok())
}
