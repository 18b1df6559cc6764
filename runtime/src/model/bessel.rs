//! The modified Bessel function of the second kind of order 0, `K0(x)`, without `std`.
//!
//! `K0(x) = ∫_0^∞ exp(-x cosh t) dt`. The integrand is entire and decays doubly exponentially,
//! so the trapezoidal rule converges geometrically in `1/h`. Written as
//! `K0(x) = e^{-x} ∫_0^∞ exp(-2x sinh²(t/2)) dt` (no cancellation in `cosh t - 1`), the
//! discretisation error relative to the result is about `exp(x(1 - cos y) - 2πy/h)` for any
//! strip half-width `y < π/2`; the step `h = min(0.2, 0.6/√x)` keeps it below `e^{-39}` for
//! every `x`, and the sum stops once a term falls below `e^{-40}` of the first.
//!
//! Accuracy (tested against `scipy.special.k0` at 2337 points over `[1e-8, 700]`, fixture
//! `fixtures/reference/bessel_k0_scipy.json`): relative error below [`K0_MAX_REL_ERROR`].
//! Beyond `x ≈ 745` the result underflows to 0.
//!
//! ```
//! let k = plume_runtime::model::bessel::k0(1.0);
//! assert!((k - 0.42102443824070834).abs() < 1e-15);
//! ```

/// Largest relative error of [`k0`] against the reference values, over `[1e-8, 700]`.
pub const K0_MAX_REL_ERROR: f64 = 5e-15;

/// `K0(x)` for `x > 0`; `+inf` at 0 and NaN for negative or NaN input.
pub fn k0(x: f64) -> f64 {
    if x.is_nan() || x < 0.0 {
        return f64::NAN;
    }
    if x == 0.0 {
        return f64::INFINITY;
    }
    if x > 746.0 {
        return 0.0;
    }
    let h = if x < 9.0 { 0.2 } else { 0.6 / libm::sqrt(x) };
    // Trapezoid on the even integrand over the whole line, halved: h * (g(0)/2 + sum g(kh)).
    let mut sum = 0.5;
    let mut k = 1u32;
    loop {
        let half_t = 0.5 * h * f64::from(k);
        let s = libm::sinh(half_t);
        let exponent = 2.0 * x * s * s;
        if exponent > 40.0 || k > 10_000 {
            break;
        }
        sum += libm::exp(-exponent);
        k += 1;
    }
    libm::exp(-x) * h * sum
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn special_values() {
        assert!(k0(-1.0).is_nan());
        assert!(k0(f64::NAN).is_nan());
        assert_eq!(k0(0.0), f64::INFINITY);
        assert_eq!(k0(800.0), 0.0);
    }

    #[test]
    fn known_values() {
        // Abramowitz & Stegun table 9.8 values, to their 10 digits.
        assert!((k0(2.0) - 0.1138938727).abs() < 1e-10);
        assert!((k0(0.5) - 0.9244190712).abs() < 1e-10);
    }
}
