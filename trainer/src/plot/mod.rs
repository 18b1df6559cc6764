//! PNG plots of evaluations: the search-time distribution `f(t)` of a policy on a case
//! ([`search_time_distribution`]) and one recorded search drawn on the grid over the hit
//! likelihood around its true source ([`trajectory`]). Training runs get a learning curve of one
//! or more series against a shared x axis such as the stage or iteration ([`learning_curve`]).
//!
//! Text is rendered with `ab_glyph` from DejaVu Sans, read from the system's font directory
//! once per process: plotters' default `font-kit` path would pull in fontconfig.

mod distribution;
mod learning_curve;
mod trajectory;

pub use distribution::search_time_distribution;
pub use learning_curve::{Series, learning_curve};
pub use trajectory::trajectory;

use std::sync::OnceLock;

use crate::error::Result;
use plotters::coord::Shift;
use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::{FontStyle, register_font};

/// The one font the plots use (`sans-serif` in plotters' terms).
pub const FONT_PATH: &str = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";
/// The Debian package that ships [`FONT_PATH`].
pub const FONT_PACKAGE: &str = "fonts-dejavu-core";
const FONT_FAMILY: &str = "sans-serif";

/// Registers [`FONT_PATH`] with plotters the first time it is called; later calls return
/// the first outcome, so a missing font is reported by every plot rather than only the first.
fn ensure_font() -> Result<()> {
    static REGISTERED: OnceLock<Result<(), String>> = OnceLock::new();
    REGISTERED
        .get_or_init(|| {
            let bytes = std::fs::read(FONT_PATH).map_err(|e| {
                format!(
                    "cannot read the plot font {FONT_PATH} ({e}); install the Debian package \
                     {FONT_PACKAGE}"
                )
            })?;
            // plotters keeps the font for the life of the process and wants `'static` bytes;
            // this runs once, so leaking the ~700 kB is the intended lifetime, not a leak.
            let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
            register_font(FONT_FAMILY, FontStyle::Normal, bytes).map_err(|_| {
                format!(
                    "{FONT_PATH} is not a usable TrueType font; reinstall the Debian package \
                     {FONT_PACKAGE}"
                )
            })
        })
        .clone()
        .map_err(crate::error::Error::Plot)
}

/// A text style in the plots' font.
fn font(size: f64) -> TextStyle<'static> {
    (FONT_FAMILY, size).into_font().color(&BLACK)
}

/// `text` at the largest size up to `max_size` at which it fits in `max_width` pixels, never
/// below [`MIN_TEXT_SIZE`]; cut short with an ellipsis if even that is too wide. Titles come
/// from the caller and can be long, and a clipped title is worse than a small one.
fn fit_text<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    text: &str,
    max_size: f64,
    max_width: u32,
) -> (String, f64) {
    let fits = |text: &str, size: f64| {
        area.estimate_text_size(text, &font(size))
            .is_ok_and(|(w, _)| w <= max_width)
    };
    let mut size = max_size.max(MIN_TEXT_SIZE);
    while size > MIN_TEXT_SIZE && !fits(text, size) {
        size -= 1.0;
    }
    if fits(text, size) {
        return (text.to_string(), size);
    }
    let chars: Vec<char> = text.chars().collect();
    let cut = |keep: usize| -> String { chars[..keep].iter().chain(Some(&'…')).collect() };
    // The longest prefix that fits, by bisection: `lo` always fits (or is 0), `hi` never does.
    let (mut lo, mut hi) = (0, chars.len());
    while hi - lo > 1 {
        let mid = (lo + hi) / 2;
        if fits(&cut(mid), size) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    (if lo == 0 { String::new() } else { cut(lo) }, size)
}

/// The smallest text the plots use, in pixels.
const MIN_TEXT_SIZE: f64 = 12.0;

/// A 1-2-5 step giving at most about `max_ticks` ticks over `span` (1 for an empty span).
fn nice_step(span: f64, max_ticks: usize) -> f64 {
    let raw = span / max_ticks.max(1) as f64;
    if !(raw.is_finite() && raw > 0.0) {
        return 1.0;
    }
    let magnitude = 10f64.powf(raw.log10().floor());
    [1.0, 2.0, 5.0]
        .into_iter()
        .map(|m| m * magnitude)
        .find(|&step| step >= raw)
        .unwrap_or(10.0 * magnitude)
}

/// The multiples of `step` in `[lo, hi]`.
fn ticks(lo: f64, hi: f64, step: f64) -> Vec<f64> {
    if !(lo.is_finite() && hi.is_finite() && step > 0.0) || hi < lo {
        return Vec::new();
    }
    let (first, last) = ((lo / step).ceil() as i64, (hi / step).floor() as i64);
    (first..=last).map(|k| k as f64 * step).collect()
}

/// A linear `f64` axis whose ticks are given, so that grid axes tick only whole cells and
/// step counts only whole steps (plotters' own ticks can fall on halves).
#[derive(Clone)]
struct TickedAxis {
    linear: RangedCoordf64,
    ticks: Vec<f64>,
}

impl TickedAxis {
    /// `lo..hi` with a tick at every multiple of `step` inside.
    fn new(lo: f64, hi: f64, step: f64) -> TickedAxis {
        TickedAxis {
            linear: (lo..hi).into(),
            ticks: ticks(lo, hi, step),
        }
    }
}

impl Ranged for TickedAxis {
    // Every axis here sets its own label formatter; this only lets `configure_mesh` accept it.
    type FormatOption = DefaultFormatting;
    type ValueType = f64;

    fn map(&self, value: &f64, limit: (i32, i32)) -> i32 {
        self.linear.map(value, limit)
    }

    fn key_points<Hint: KeyPointHint>(&self, _hint: Hint) -> Vec<f64> {
        self.ticks.clone()
    }

    fn range(&self) -> std::ops::Range<f64> {
        self.linear.range()
    }
}

/// ColorBrewer's sequential "Oranges" (9 classes), white to dark orange: light values stay
/// close to the white background and lightness falls monotonically with `v`.
const ORANGES: [(u8, u8, u8); 9] = [
    (255, 245, 235),
    (254, 230, 206),
    (253, 208, 162),
    (253, 174, 107),
    (253, 141, 60),
    (241, 105, 19),
    (217, 72, 1),
    (166, 54, 3),
    (127, 39, 4),
];

/// The colour of `v` in `[0, 1]` on [`ORANGES`], linearly interpolated (NaN is 0).
fn oranges(v: f64) -> RGBColor {
    let v = if v.is_nan() { 0.0 } else { v.clamp(0.0, 1.0) };
    let pos = v * (ORANGES.len() - 1) as f64;
    let i = (pos.floor() as usize).min(ORANGES.len() - 2);
    let f = pos - i as f64;
    let (a, b) = (ORANGES[i], ORANGES[i + 1]);
    let mix = |x: u8, y: u8| (f64::from(x) + f * (f64::from(y) - f64::from(x))).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// What the plot tests check of a written file: a PNG of `size` pixels, with some content.
    pub(super) fn assert_png(path: &std::path::Path, size: (u32, u32)) {
        let bytes = std::fs::read(path).expect("plot file written");
        assert!(
            bytes.len() > 1000,
            "{} is only {} bytes",
            path.display(),
            bytes.len()
        );
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "PNG signature");
        // The IHDR chunk comes first: length, "IHDR", then big-endian width and height.
        assert_eq!(&bytes[12..16], b"IHDR");
        let be = |i: usize| u32::from_be_bytes(bytes[i..i + 4].try_into().unwrap());
        assert_eq!(
            (be(16), be(20)),
            size,
            "pixel dimensions of {}",
            path.display()
        );
    }

    #[test]
    fn nice_steps_and_ticks() {
        assert_eq!(nice_step(100.0, 10), 10.0);
        assert_eq!(nice_step(81.0, 10), 10.0);
        assert_eq!(nice_step(19.0, 10), 2.0);
        assert_eq!(nice_step(0.07, 5), 0.02);
        assert_eq!(nice_step(0.0, 5), 1.0);
        assert_eq!(nice_step(f64::NAN, 5), 1.0);
        assert_eq!(ticks(-0.5, 18.5, 5.0), vec![0.0, 5.0, 10.0, 15.0]);
        assert!(ticks(1.0, 0.0, 1.0).is_empty());
    }

    #[test]
    fn oranges_runs_from_white_to_dark() {
        assert_eq!(oranges(0.0), RGBColor(255, 245, 235));
        assert_eq!(oranges(1.0), RGBColor(127, 39, 4));
        assert_eq!(oranges(f64::NAN), oranges(0.0));
        let lightness = |c: RGBColor| u32::from(c.0) + u32::from(c.1) + u32::from(c.2);
        let mut last = u32::MAX;
        for i in 0..=100 {
            let l = lightness(oranges(f64::from(i) / 100.0));
            assert!(l <= last);
            last = l;
        }
    }

    #[test]
    fn font_loads() {
        ensure_font().unwrap();
        ensure_font().unwrap();
    }
}
