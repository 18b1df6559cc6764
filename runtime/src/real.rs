//! The floating-point abstraction: every model and policy computation is generic over [`Real`].
//!
//! `f32` is what a Cortex-M4F has in hardware; `f64` is what agreement with the reference
//! implementation (to 1e-9) needs. Transcendental functions come from `libm`, so the same code
//! builds without `std`.

use core::fmt::Debug;
use core::ops::{Add, AddAssign, Div, DivAssign, Mul, MulAssign, Neg, Sub, SubAssign};

mod sealed {
    pub trait Sealed {}
    impl Sealed for f32 {}
    impl Sealed for f64 {}
}

/// A floating-point type the runtime computes in: `f32` or `f64`.
pub trait Real:
    sealed::Sealed
    + Copy
    + Default
    + Debug
    + PartialEq
    + PartialOrd
    + Send
    + Sync
    + 'static
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign
    + DivAssign
{
    /// 0.
    const ZERO: Self;
    /// 1.
    const ONE: Self;
    /// The smallest positive normal value: a normaliser below it has underflowed.
    const MIN_POSITIVE: Self;
    /// Positive infinity.
    const INFINITY: Self;
    /// Two scores closer than this are a tie, broken by the lower action index (see
    /// [`Real::tie_margin`], which scales it in `f32`).
    ///
    /// 1e-10 in `f64`, as the reference; `1e-5` in `f32`, whose resolution at the scale of the
    /// objectives (a few bits, a few steps) is about 1e-6.
    const TIE_TOLERANCE: Self;
    /// True where the heuristics' sums, done the reference's way, resolve the differences
    /// between moves (`f64`). Where false (`f32`), infotaxis takes its expected entropy
    /// change from a form without cancellation ([`crate::belief::Belief::entropy_change_bits`]).
    const REFERENCE_SUMS: bool;
    /// Name of the type, for reports.
    const NAME: &'static str;

    /// Converts from `f64`, rounding to nearest.
    fn from_f64(x: f64) -> Self;
    /// Converts to `f64` (exact).
    fn to_f64(self) -> f64;
    /// Converts to `f32`, rounding to nearest: no conversion for `f32` (through `f64` it
    /// would be two software calls per value on a single-precision FPU).
    fn to_f32(self) -> f32;
    /// Converts from `f32` (exact).
    fn from_f32(x: f32) -> Self;
    /// Natural logarithm.
    fn ln(self) -> Self;
    /// `ln(1 + self)`, accurate for small `self`.
    fn ln_1p(self) -> Self;
    /// Natural logarithm of a positive finite value, branch-free so that loops over slices
    /// vectorise (see [`ln_positive_f64`]); unspecified for 0, negative or non-finite input.
    fn ln_positive(self) -> Self;
    /// Base-2 exponential.
    fn exp2(self) -> Self;
    /// Absolute value.
    fn abs(self) -> Self;
    /// `self` if `keep`, else `+0`: a bit mask rather than a branch or a select, which the
    /// compiler turns into one vector `and` in the masked sums of the entropy kernels.
    fn keep_if(self, keep: bool) -> Self;
    /// True unless NaN or infinite.
    fn is_finite(self) -> bool;

    /// How far a score may be from the best and still tie with it: [`Real::TIE_TOLERANCE`] in
    /// `f64` (the reference's absolute rule); in `f32` that tolerance relative to the best
    /// score, but not below `1e-10` (`f64`'s): `f32` scores are accurate relative to their size
    /// (see [`Real::REFERENCE_SUMS`]), and a nearly uninformative move scores as little as
    /// `1e-9` bits, which an absolute `1e-5` would tie with every other.
    fn tie_margin(best: Self) -> Self;

    /// Converts a count.
    #[inline]
    fn from_u32(n: u32) -> Self {
        Self::from_f64(f64::from(n))
    }
}

impl Real for f32 {
    const ZERO: Self = 0.0;
    const ONE: Self = 1.0;
    const MIN_POSITIVE: Self = f32::MIN_POSITIVE;
    const INFINITY: Self = f32::INFINITY;
    const TIE_TOLERANCE: Self = 1e-5;
    const REFERENCE_SUMS: bool = false;
    const NAME: &'static str = "f32";

    #[inline]
    fn tie_margin(best: Self) -> Self {
        (Self::TIE_TOLERANCE * libm::fabsf(best)).max(1e-10)
    }

    #[inline]
    fn from_f64(x: f64) -> Self {
        x as f32
    }
    #[inline]
    fn to_f64(self) -> f64 {
        f64::from(self)
    }
    #[inline]
    fn to_f32(self) -> f32 {
        self
    }
    #[inline]
    fn from_f32(x: f32) -> Self {
        x
    }
    #[inline]
    fn ln(self) -> Self {
        libm::logf(self)
    }
    #[inline]
    fn ln_1p(self) -> Self {
        libm::log1pf(self)
    }
    #[inline(always)]
    fn ln_positive(self) -> Self {
        ln_positive_f32(self)
    }
    #[inline]
    fn exp2(self) -> Self {
        // Not `libm::exp2f`: it computes in double precision, which a single-precision FPU
        // (the Cortex-M4F) runs in software; `expf` is single precision throughout.
        libm::expf(self * core::f32::consts::LN_2)
    }
    #[inline]
    fn abs(self) -> Self {
        libm::fabsf(self)
    }
    #[inline(always)]
    fn keep_if(self, keep: bool) -> Self {
        f32::from_bits(self.to_bits() & u32::from(keep).wrapping_neg())
    }
    #[inline]
    fn is_finite(self) -> bool {
        f32::is_finite(self)
    }
}

impl Real for f64 {
    const ZERO: Self = 0.0;
    const ONE: Self = 1.0;
    const MIN_POSITIVE: Self = f64::MIN_POSITIVE;
    const INFINITY: Self = f64::INFINITY;
    const TIE_TOLERANCE: Self = 1e-10;
    const REFERENCE_SUMS: bool = true;
    const NAME: &'static str = "f64";

    #[inline]
    fn tie_margin(_best: Self) -> Self {
        Self::TIE_TOLERANCE
    }

    #[inline]
    fn from_f64(x: f64) -> Self {
        x
    }
    #[inline]
    fn to_f64(self) -> f64 {
        self
    }
    #[inline]
    fn to_f32(self) -> f32 {
        self as f32
    }
    #[inline]
    fn from_f32(x: f32) -> Self {
        f64::from(x)
    }
    #[inline]
    fn ln(self) -> Self {
        libm::log(self)
    }
    #[inline]
    fn ln_1p(self) -> Self {
        libm::log1p(self)
    }
    #[inline(always)]
    fn ln_positive(self) -> Self {
        ln_positive_f64(self)
    }
    #[inline]
    fn exp2(self) -> Self {
        libm::exp2(self)
    }
    #[inline]
    fn abs(self) -> Self {
        libm::fabs(self)
    }
    #[inline(always)]
    fn keep_if(self, keep: bool) -> Self {
        f64::from_bits(self.to_bits() & u64::from(keep).wrapping_neg())
    }
    #[inline]
    fn is_finite(self) -> bool {
        f64::is_finite(self)
    }
}

/// `ln x` for positive finite `x` (normal or subnormal) without branches or calls.
///
/// `x = 2^e m` with `m` in `[√½, √2)`, `ln m = 2 atanh(s) = 2s + s R(s²)` with
/// `s = (m-1)/(m+1)`, `|s| < 0.172`, and `e ln 2` added in two parts so that `e · ln2_hi` is
/// exact. `R` is fdlibm's minimax polynomial of degree 7 (`e_log.c`, error below `2^-58.45`),
/// evaluated as two interleaved halves in `s⁴`, so that a logarithm is a chain of four
/// multiply-adds rather than a series' eleven: the entropy kernels take one per cell per
/// decision. Within 2 ulp of `libm::log` over the positive range (tested).
#[inline(always)]
pub fn ln_positive_f64(x: f64) -> f64 {
    const TWO_54: f64 = 18_014_398_509_481_984.0;
    // ln 2 split: the high part has 32 trailing zero bits, so e * LN2_HI is exact.
    const LN2_HI: f64 = f64::from_bits(0x3FE6_2E42_FEE0_0000);
    const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
    // 2^52 + 1023: subtracting it from the exponent bits laid into a double's mantissa gives
    // the unbiased exponent as a float without an int-to-float conversion.
    const EXPONENT_MAGIC: f64 = 4_503_599_627_371_519.0;
    // fdlibm's Lg1..Lg7.
    const LG: [f64; 7] = [
        f64::from_bits(0x3FE5_5555_5555_5593),
        f64::from_bits(0x3FD9_9999_9997_FA04),
        f64::from_bits(0x3FD2_4924_9422_9359),
        f64::from_bits(0x3FCC_71C5_1D8E_78AF),
        f64::from_bits(0x3FC7_4664_96CB_03DE),
        f64::from_bits(0x3FC3_9A09_D078_C69F),
        f64::from_bits(0x3FC2_F112_DF3E_5244),
    ];
    let tiny = x < f64::MIN_POSITIVE;
    let x = if tiny { x * TWO_54 } else { x };
    let bits = x.to_bits();
    let mut e = f64::from_bits(0x4330_0000_0000_0000 | (bits >> 52)) - EXPONENT_MAGIC;
    let mut m = f64::from_bits((bits & 0x000F_FFFF_FFFF_FFFF) | 0x3FF0_0000_0000_0000);
    let big = m > core::f64::consts::SQRT_2;
    m = if big { m * 0.5 } else { m };
    e += if big { 1.0 } else { 0.0 };
    e -= if tiny { 54.0 } else { 0.0 };
    let f = m - 1.0;
    let s = f / (2.0 + f);
    let z = s * s;
    let w = z * z;
    let odd = z * (LG[0] + w * (LG[2] + w * (LG[4] + w * LG[6])));
    let even = w * (LG[1] + w * (LG[3] + w * LG[5]));
    let r = odd + even;
    // ln m = f - (f²/2 - s (f²/2 + R)): fdlibm's order, which keeps the rounding of the
    // large terms out of the small ones.
    let half_f2 = 0.5 * f * f;
    let ln_m = f - (half_f2 - s * (half_f2 + r));
    e * LN2_HI + (ln_m + e * LN2_LO)
}

/// `ln x` for positive finite `f32`, as [`ln_positive_f64`] (series to `s^11`); within 2 ulp
/// of `libm::logf` (tested).
#[inline(always)]
pub fn ln_positive_f32(x: f32) -> f32 {
    const TWO_24: f32 = 16_777_216.0;
    const EXPONENT_MAGIC: f32 = 8_388_735.0; // 2^23 + 127
    let tiny = x < f32::MIN_POSITIVE;
    let x = if tiny { x * TWO_24 } else { x };
    let bits = x.to_bits();
    let mut e = f32::from_bits(0x4B00_0000 | (bits >> 23)) - EXPONENT_MAGIC;
    let mut m = f32::from_bits((bits & 0x007F_FFFF) | 0x3F80_0000);
    let big = m > core::f32::consts::SQRT_2;
    m = if big { m * 0.5 } else { m };
    e += if big { 1.0 } else { 0.0 };
    e -= if tiny { 24.0 } else { 0.0 };
    let s = (m - 1.0) / (m + 1.0);
    let s2 = s * s;
    let p = (((1.0 / 11.0) * s2 + 1.0 / 9.0) * s2 + 1.0 / 7.0) * s2 * s2 + s2 / 5.0 + 1.0 / 3.0;
    let ln_m = 2.0 * s + 2.0 * s * s2 * p;
    e * core::f32::consts::LN_2 + ln_m
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ulps64(a: f64, b: f64) -> f64 {
        (a - b).abs() / (f64::EPSILON * b.abs().max(f64::MIN_POSITIVE))
    }

    #[test]
    fn ln_positive_f64_within_two_ulp() {
        let mut worst = 0.0f64;
        // A geometric sweep over the whole positive range, subnormals included, plus points
        // around 1 and around the sqrt(2) switch.
        let mut x = 5e-324f64;
        while x < 1e308 {
            let b = libm::log(x);
            if b != 0.0 {
                worst = worst.max(ulps64(ln_positive_f64(x), b));
            }
            // Multiplying the smallest subnormals by 1 + 1/64 rounds back: step at least 1 ulp.
            x = (x * (1.0 + 1.0 / 64.0)).max(f64::from_bits(x.to_bits() + 1));
        }
        for i in -2000..2000 {
            for c in [1.0, core::f64::consts::SQRT_2] {
                let x = c * (1.0 + f64::from(i) * 1e-6);
                let (a, b) = (ln_positive_f64(x), libm::log(x));
                if b != 0.0 {
                    worst = worst.max(ulps64(a, b));
                }
            }
        }
        eprintln!("worst {worst} ulp");
        assert!(worst <= 2.0, "worst {worst} ulp");
        assert_eq!(ln_positive_f64(1.0), 0.0);
    }

    #[test]
    fn exp2_f32_is_close_to_f64() {
        for i in -400..=400 {
            let x = i as f32 * 0.05;
            let got = f64::from(<f32 as Real>::exp2(x));
            let want = 2f64.powf(f64::from(x));
            assert!(
                (got - want).abs() <= 2e-6 * want,
                "2^{x}: {got} against {want}"
            );
        }
    }

    #[test]
    fn ln_positive_f32_within_two_ulp() {
        let mut worst = 0.0f32;
        let mut x = 1e-45f32;
        while x < 3e38 {
            let (a, b) = (ln_positive_f32(x), libm::logf(x));
            if b != 0.0 {
                worst = worst.max((a - b).abs() / (f32::EPSILON * b.abs()));
            }
            x = (x * (1.0 + 1.0 / 64.0)).max(f32::from_bits(x.to_bits() + 1));
        }
        for i in -2000..2000 {
            let x = 1.0 + i as f32 * 1e-4;
            let (a, b) = (ln_positive_f32(x), libm::logf(x));
            if b != 0.0 {
                worst = worst.max((a - b).abs() / (f32::EPSILON * b.abs()));
            }
        }
        eprintln!("worst {worst} ulp");
        assert!(worst <= 2.0, "worst {worst} ulp");
    }
}
