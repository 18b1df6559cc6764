//! The runtime's K0 against scipy's (fixture `reference/bessel_k0_scipy.json`).

use plume_runtime::model::bessel::{K0_MAX_REL_ERROR, k0};
use plume_tests::load_json;

#[test]
fn k0_matches_scipy_within_stated_accuracy() {
    let fixture = load_json("reference/bessel_k0_scipy.json");
    let xs = fixture["x"].as_array().unwrap();
    let values = fixture["k0"].as_array().unwrap();
    assert!(xs.len() > 2000);
    let mut worst = (0.0f64, 0.0f64);
    for (x, v) in xs.iter().zip(values) {
        let (x, v) = (x.as_f64().unwrap(), v.as_f64().unwrap());
        let rel = (k0(x) - v).abs() / v;
        if rel > worst.0 {
            worst = (rel, x);
        }
    }
    assert!(
        worst.0 <= K0_MAX_REL_ERROR,
        "worst relative error {:e} at x = {}",
        worst.0,
        worst.1
    );
}
