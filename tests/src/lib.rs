//! Shared helpers of plume's end-to-end tests: where the fixtures are and how to read them.

use plume_runtime::case::{Case, NamedCase, Preset};
use plume_runtime::grid::Cell;
use serde_json::Value;
use std::path::PathBuf;

/// The repository's `fixtures/` folder.
pub fn fixtures_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join("fixtures")
}

/// A JSON fixture, by path relative to `fixtures/`.
pub fn load_json(relative: &str) -> Value {
    let path = fixtures_dir().join(relative);
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The case behind a key of the OTTO reference files (`otto/*.json`).
pub fn reference_case(key: &str) -> Case {
    if key.starts_with("isotropic-19x19") {
        Preset::IsotropicSmall.case()
    } else if key.starts_with("isotropic-53x53") {
        Preset::IsotropicLarge.case()
    } else if key.starts_with("windy-medium-detections") {
        Preset::WindyDetections.case()
    } else if key.starts_with("windy-low-detections") {
        Preset::WindyRare.case()
    } else if key.starts_with("isotropic-lambda1-R4") {
        zoo_case()
    } else {
        panic!("no case for reference key {key}")
    }
}

/// The case of OTTO's pretrained `zoo_model_2_1_4`: 19x19, `λ/Δx = 1`, `RΔt = 4`, 5 hit values
/// (the runtime's [`NamedCase::IsotropicZooR4`], which the reference vectors pin down).
pub fn zoo_case() -> Case {
    NamedCase::IsotropicZooR4.case()
}

/// The numbers of a JSON array.
pub fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect()
}

/// Parses a reference cell key such as `"(10, 9)"` or an `[x, y]` array.
pub fn parse_pair(value: &str) -> (i32, i32) {
    let inner = value
        .trim()
        .trim_start_matches(['(', '['])
        .trim_end_matches([')', ']']);
    let mut parts = inner
        .split(',')
        .map(|p| p.trim().parse::<i32>().expect("integer"));
    (parts.next().expect("x"), parts.next().expect("y"))
}

/// A cell from a reference `[x, y]` JSON array.
pub fn cell_of(value: &Value) -> Cell {
    let v = value.as_array().expect("[x, y]");
    Cell::new(
        v[0].as_u64().expect("x") as u16,
        v[1].as_u64().expect("y") as u16,
    )
}

/// `|a - b| <= tol * max(1, |b|)`: absolute near 0, relative for large values.
pub fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * b.abs().max(1.0)
}
