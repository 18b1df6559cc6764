//! The policies bundled in `fixtures/policies/` (listed, with the command that made each and
//! its figures over 20,000 searches, 5,000 on `windy-rare`, in `dqn-isotropic-small.json`,
//! `perseus-isotropic-small.json`, `perseus-windy-rare.json` and `features-windy.json`
//! there): each loads for its case, has the shape the list states, fits the 5 MB bundle
//! limit, and a shorter evaluation on the same seed agrees with the recorded figures.
//!
//! Tolerance: the first `episodes` searches of seed 0 are a subset of the recorded ones, so
//! their Mean T may differ from the recorded one by sampling noise only; the test allows
//! 4 standard errors of the shorter run (its own estimate), and P(failure) within 4 standard
//! errors of a binomial over the shorter run (at least one failure's worth).

use plume_host::case::{parse_case, parse_given_case};
use plume_host::policy::{LoadedFile, PolicySpec};
use plume_runtime::file::PolicyFile;
use plume_runtime::grid::Symmetry;
use plume_tests::{fixtures_dir, load_json};
use plume_trainer::eval::{EvalConfig, Mode, Precision, evaluate};
use plume_trainer::io::policy_file::{
    read_low_rank_alpha_vectors, with_alpha_symmetry, write_low_rank_alpha_vectors_i8,
};

/// Bundled policy files must stay below this (the limit for the repository).
const MAX_BYTES: usize = 5 * 1024 * 1024;

#[test]
fn bundled_dqn_policies_load_and_evaluate_as_recorded() {
    for (entry, name, bytes) in bundled("policies/dqn-isotropic-small.json") {
        let file = load(&entry, &bytes);
        let net = file.network().unwrap();
        let widths: Vec<u64> = net.layers().iter().map(|l| l.outputs() as u64).collect();
        let listed: Vec<u64> = entry["widths"].as_array().unwrap()[1..]
            .iter()
            .map(|w| w.as_u64().unwrap())
            .collect();
        assert_eq!(widths, listed, "{name}");

        check_recorded(&entry, &bytes, &name);
    }
}

#[test]
fn bundled_alpha_vector_sets_load_and_evaluate_as_recorded() {
    let lists = [
        "policies/perseus-isotropic-small.json",
        "policies/perseus-windy-rare.json",
    ];
    for (entry, name, bytes) in lists.into_iter().flat_map(bundled) {
        let file = load(&entry, &bytes);
        let set = file.alpha_vectors().unwrap();
        assert_eq!(
            set.count() as u64,
            entry["vectors"].as_u64().unwrap(),
            "{name}"
        );
        assert_eq!(set.lookahead(), entry["lookahead"].as_bool().unwrap());
        // A set closed under the flip says so (`"symmetry": "y-flip"`).
        assert_eq!(
            set.symmetry() == Symmetry::YFlip,
            entry.get("symmetry").map(|s| s.as_str().unwrap()) == Some("y-flip"),
            "{name}"
        );
        // A set stored in low rank lists its rank and the numbers it stores.
        assert_eq!(
            set.rank() as u64,
            entry.get("rank").map_or(0, |r| r.as_u64().unwrap()),
            "{name}"
        );
        if let Some(numbers) = entry.get("numbers") {
            assert_eq!(set.numbers() as u64, numbers.as_u64().unwrap(), "{name}");
        }
        // An integer copy says so; every other set is f32.
        assert_eq!(
            set.weights().name(),
            entry.get("weights").map_or("f32", |w| w.as_str().unwrap()),
            "{name}"
        );
        check_recorded(&entry, &bytes, &name);
    }
}

/// An integer copy that names its source (`i8_of`) is exactly what `plume export i8` writes
/// for that bundled file: the copy and its source cannot drift apart.
#[test]
fn bundled_i8_alpha_vector_copies_are_their_sources_export() {
    let mut copies = 0;
    for (entry, name, bytes) in bundled("policies/perseus-windy-rare.json") {
        let Some(source) = entry.get("i8_of").map(|s| s.as_str().unwrap()) else {
            continue;
        };
        let source_bytes = std::fs::read(fixtures_dir().join("policies").join(source)).unwrap();
        let parts = read_low_rank_alpha_vectors(&load(&entry, &source_bytes)).unwrap();
        let case = parse_case(entry["case"].as_str().unwrap()).unwrap().case();
        let mut exported = write_low_rank_alpha_vectors_i8(
            &case,
            &parts.actions,
            &parts.basis,
            &parts.coefficients,
            parts.lookahead,
        )
        .unwrap();
        // `plume export i8` keeps the source's group.
        if parts.symmetry != Symmetry::None {
            let file = PolicyFile::parse(&exported).unwrap();
            exported = with_alpha_symmetry(&file, parts.symmetry).unwrap();
        }
        assert!(exported == bytes, "{name} is not the i8 export of {source}");
        copies += 1;
    }
    assert!(copies > 0, "no bundled i8 copy names its source");
}

#[test]
fn bundled_feature_networks_load_and_evaluate_as_recorded() {
    for (entry, name, bytes) in bundled("policies/features-windy.json") {
        let file = load(&entry, &bytes);
        let (features, net) = file.feature_network().unwrap();
        assert_eq!(
            features.name(),
            entry["features"].as_str().unwrap(),
            "{name}"
        );
        // A re-weighted heuristic's weights are the file's own.
        if let Some(listed) = entry.get("space_aware_weights") {
            let w = features.space_aware_weights();
            for (key, value) in [
                ("upwind", w.upwind),
                ("downwind", w.downwind),
                ("entropy", w.entropy),
                ("offset", w.offset),
            ] {
                assert_eq!(
                    listed[key].as_f64(),
                    Some(f64::from(value)),
                    "{name}: {key}"
                );
            }
        }
        let widths: Vec<u64> = std::iter::once(net.layers()[0].inputs() as u64)
            .chain(net.layers().iter().map(|l| l.outputs() as u64))
            .collect();
        assert_eq!(widths, json_u64s(&entry["widths"]), "{name}");
        check_recorded(&entry, &bytes, &name);
    }
}

fn json_u64s(v: &serde_json::Value) -> Vec<u64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|w| w.as_u64().unwrap())
        .collect()
}

/// The entries of the list `path` (under `fixtures/`), each with its file's name and bytes,
/// checked against the bundle limit.
fn bundled(path: &str) -> Vec<(serde_json::Value, String, Vec<u8>)> {
    let list = load_json(path);
    let entries = list["policies"].as_array().unwrap();
    entries
        .iter()
        .map(|entry| {
            let name = entry["file"].as_str().unwrap().to_string();
            let bytes = std::fs::read(fixtures_dir().join("policies").join(&name)).unwrap();
            assert!(bytes.len() <= MAX_BYTES, "{name}: {} bytes", bytes.len());
            (entry.clone(), name, bytes)
        })
        .collect()
}

/// The entry's file, validated for the entry's case.
fn load<'b>(entry: &serde_json::Value, bytes: &'b [u8]) -> PolicyFile<'b> {
    let case = parse_case(entry["case"].as_str().unwrap()).unwrap().case();
    PolicyFile::load(bytes, &case).unwrap()
}

/// Evaluates the bundled file `bytes` on the first `check_episodes` searches of seed 0 and
/// compares with the entry's recorded figures (tolerances in the module docs).
fn check_recorded(entry: &serde_json::Value, bytes: &[u8], name: &str) {
    let given = parse_given_case(entry["case"].as_str().unwrap()).unwrap();
    let case = *given.case();
    let episodes = entry["check_episodes"].as_u64().unwrap();
    let loaded = LoadedFile::new(bytes, name.to_string(), &case).unwrap();
    let report = evaluate(&EvalConfig {
        case: given,
        policy: PolicySpec::File(&loaded),
        compare: None,
        episodes,
        seed: 0,
        mode: Mode::Marginal,
        precision: Precision::F64,
        threads: None,
        progress: false,
    })
    .unwrap();
    let recorded = &entry["evaluation"];
    // 20,000 searches, or 5,000 on windy-rare (its searches are 4 times as long as
    // windy-detections').
    let recorded_episodes = recorded["episodes"].as_u64().unwrap();
    assert!(
        recorded_episodes >= 5000 && recorded_episodes >= episodes,
        "{name}"
    );
    assert_eq!(recorded["seed"], 0);
    let (mean, p_fail) = (
        recorded["mean_t"].as_f64().unwrap(),
        recorded["p_fail"].as_f64().unwrap(),
    );
    let s = &report.summary;
    assert!(
        (s.mean_t - mean).abs() <= 4.0 * s.mean_t_stderr,
        "{name}: Mean T {:.3} ± {:.3} over {episodes} episodes, recorded {mean:.3}",
        s.mean_t,
        s.mean_t_stderr
    );
    let n = episodes as f64;
    let p_sigma = (p_fail.max(1.0 / n) * (1.0 - p_fail) / n).sqrt();
    assert!(
        (s.p_fail - p_fail).abs() <= 4.0 * p_sigma + 1.0 / n,
        "{name}: P(failure) {:.2e} over {episodes} episodes, recorded {p_fail:.2e}",
        s.p_fail
    );
}
