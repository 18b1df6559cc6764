//! The search-time distribution: `f(t)`, the probability of finding the source at step `t`,
//! against `t` (bars when few steps are shown, a filled curve otherwise), with the mean search
//! time and the 99th percentile marked and the total probability of success in the legend.

use std::path::Path;

use crate::error::Result;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::{TickedAxis, ensure_font, fit_text, font, nice_step};

/// Image width in pixels.
const WIDTH: u32 = 1000;
/// Image height in pixels.
const HEIGHT: u32 = 600;
/// The x axis ends where the CDF, relative to the probability of success, reaches this: the
/// tail of a search-time distribution is long and would squeeze the bulk into a few pixels.
const CDF_CUT: f64 = 0.999;
/// With at most this many steps shown, `f(t)` is drawn as one bar per step.
const MAX_BARS: usize = 120;

/// Failure probabilities at or below this are estimator noise and the success probability is
/// shown as 1 (as `eval::stats::P_FAIL_FLOOR` reports them as 0).
const P_FAIL_FLOOR: f64 = 1e-6;

const CURVE: RGBColor = RGBColor(33, 102, 172);
const MEAN: RGBColor = RGBColor(202, 0, 32);
const P99: RGBColor = RGBColor(60, 60, 60);

/// Writes the search-time distribution `f(t)` (index = step `t`, the probability of finding the
/// source at step `t`; it sums to `1 - P(failure)`) to `path` as a 1000 by 600 pixel PNG, with
/// vertical markers at `mean_t` and `p99_t`.
///
/// The x axis runs to where the CDF reaches 0.999 of the success probability (or to the
/// markers, if later). A marker that is not a finite, non-negative step is left out; entries
/// of `pdf_t` that are not finite and non-negative are drawn as 0. An empty or all-zero `f(t)`
/// gives empty axes with a note.
pub fn search_time_distribution(
    path: &Path,
    title: &str,
    pdf_t: &[f64],
    mean_t: f64,
    p99_t: Option<f64>,
) -> Result<()> {
    // Drawn into a temporary file, then renamed: a failed plot leaves the old one.
    plume_host::fs::write_atomic_with(path, |tmp: &Path| {
        draw_search_time_distribution(tmp, title, pdf_t, mean_t, p99_t)
    })
}

fn draw_search_time_distribution(
    path: &Path,
    title: &str,
    pdf_t: &[f64],
    mean_t: f64,
    p99_t: Option<f64>,
) -> Result<()> {
    ensure_font()?;
    let pdf: Vec<f64> = pdf_t
        .iter()
        .map(|&p| if p.is_finite() && p > 0.0 { p } else { 0.0 })
        .collect();
    let found: f64 = pdf.iter().sum();
    let t_cut = cut_step(&pdf, found);
    let markers: Vec<(String, f64, RGBColor)> =
        [("mean T", Some(mean_t), MEAN), ("P99", p99_t, P99)]
            .into_iter()
            .filter_map(|(name, t, colour)| {
                let t = t.filter(|t| t.is_finite() && *t >= 0.0)?;
                Some((format!("{name} = {}", fmt_steps(t)), t, colour))
            })
            .collect();
    // A consistent mean or percentile lies within f(t)'s support; a marker beyond it is kept
    // in the legend but must not stretch the axis until the distribution is invisible.
    let support_end = pdf.len().saturating_sub(1) as f64;
    let x_end = markers
        .iter()
        .map(|m| m.1.min(support_end))
        .fold(t_cut as f64, f64::max)
        .max(1.0);
    let x_hi = x_end + (0.03 * x_end).max(1.0);
    let bars = x_end < MAX_BARS as f64;
    let x_lo = if bars { -0.5 } else { 0.0 };
    let shown = &pdf[..pdf.len().min(x_end as usize + 1)];
    let y_max = shown.iter().copied().fold(0.0, f64::max);
    // Headroom above the highest value keeps the legend (upper right) off the data.
    let y_hi = if y_max > 0.0 { 1.2 * y_max } else { 1.0 };

    let x_step = nice_step(x_hi - x_lo, 12).max(1.0);
    let y_step = nice_step(y_hi, 6);
    let y_decimals = (-y_step.log10().floor()).max(0.0) as usize;

    let root = BitMapBackend::new(path, (WIDTH, HEIGHT)).into_drawing_area();
    root.fill(&WHITE)?;
    let (title, title_size) = fit_text(&root, title, 26.0, WIDTH - 40);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, font(title_size))
        .margin_top(12)
        .margin_bottom(10)
        .margin_left(10)
        .margin_right(30)
        .x_label_area_size(55)
        .y_label_area_size(85)
        .build_cartesian_2d(
            TickedAxis::new(x_lo, x_hi, x_step),
            TickedAxis::new(0.0, y_hi, y_step),
        )?;
    chart
        .configure_mesh()
        .x_desc("steps t")
        .y_desc("f(t)")
        .label_style(font(16.0))
        .axis_desc_style(font(19.0))
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_label_formatter(&|v| format!("{v:.y_decimals$}"))
        .bold_line_style(RGBColor(225, 225, 225))
        .light_line_style(TRANSPARENT)
        .draw()?;

    let label = if found > 0.0 {
        format!("f(t); success probability {}", fmt_probability(found))
    } else {
        "f(t)".to_string()
    };
    if bars {
        let half = 0.4;
        chart
            .draw_series(
                shown
                    .iter()
                    .enumerate()
                    .filter(|(_, p)| **p > 0.0)
                    .map(|(t, &p)| {
                        let t = t as f64;
                        Rectangle::new([(t - half, 0.0), (t + half, p)], CURVE.mix(0.75).filled())
                    }),
            )?
            .label(label)
            .legend(|(x, y)| {
                Rectangle::new([(x, y - 6), (x + 20, y + 6)], CURVE.mix(0.75).filled())
            });
    } else {
        chart
            .draw_series(
                AreaSeries::new(
                    shown.iter().enumerate().map(|(t, &p)| (t as f64, p)),
                    0.0,
                    CURVE.mix(0.3),
                )
                .border_style(CURVE.stroke_width(2)),
            )?
            .label(label)
            .legend(|(x, y)| {
                Rectangle::new([(x, y - 6), (x + 20, y + 6)], CURVE.mix(0.5).filled())
            });
    }
    for (name, t, colour) in markers {
        let style = colour.stroke_width(2);
        let (name, line) = if t <= x_hi {
            (name, vec![(t, 0.0), (t, y_hi)])
        } else {
            (format!("{name} (off the axis)"), Vec::new())
        };
        chart
            .draw_series(DashedLineSeries::new(line, 8, 5, style))?
            .label(name)
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], style));
    }
    if found <= 0.0 {
        let centre = ((x_lo + x_hi) / 2.0, y_hi / 2.0);
        let note = font(20.0).pos(Pos::new(HPos::Center, VPos::Center));
        chart.draw_series(std::iter::once(Text::new(
            "f(t) is zero everywhere: the source was never found",
            centre,
            note,
        )))?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .margin(12)
        .label_font(font(16.0))
        .background_style(WHITE.mix(0.9))
        .border_style(RGBColor(160, 160, 160))
        .draw()?;
    root.present()?;
    Ok(())
}

/// The last step shown: where the CDF first reaches [`CDF_CUT`] of `found` (the last index if
/// it never does, 0 for an empty `pdf`).
fn cut_step(pdf: &[f64], found: f64) -> usize {
    let last = pdf.len().saturating_sub(1);
    if found <= 0.0 {
        return last;
    }
    let mut cdf = 0.0;
    for (t, &p) in pdf.iter().enumerate() {
        cdf += p;
        if cdf >= CDF_CUT * found {
            return t;
        }
    }
    last
}

/// A step count, with one decimal below 1000 (means and interpolated percentiles are not
/// integers) and none above, where the decimal is noise.
fn fmt_steps(t: f64) -> String {
    if t < 1000.0 {
        format!("{t:.1}")
    } else {
        format!("{t:.0}")
    }
}

/// The probability of success: `1` within the evaluation's failure floor, `1 - ε` where four
/// decimals would round the failures away.
fn fmt_probability(p: f64) -> String {
    let miss = 1.0 - p;
    if miss <= P_FAIL_FLOOR {
        "1".to_string()
    } else if miss < 1e-3 {
        format!("1 - {miss:.1e}")
    } else {
        format!("{p:.4}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plot::tests::assert_png;

    /// A discretised gamma-like bump with a long tail, summing to `mass`.
    fn synthetic_pdf(len: usize, peak: f64, mass: f64) -> Vec<f64> {
        let raw: Vec<f64> = (0..len)
            .map(|t| {
                let x = t as f64 / peak;
                x * x * (-2.0 * x).exp()
            })
            .collect();
        let total: f64 = raw.iter().sum();
        raw.iter().map(|p| p * mass / total).collect()
    }

    fn mean(pdf: &[f64]) -> f64 {
        let found: f64 = pdf.iter().sum();
        pdf.iter()
            .enumerate()
            .map(|(t, p)| t as f64 * p)
            .sum::<f64>()
            / found
    }

    fn quantile(pdf: &[f64], level: f64) -> Option<f64> {
        let mut cdf = 0.0;
        pdf.iter()
            .position(|p| {
                cdf += p;
                cdf >= level
            })
            .map(|t| t as f64)
    }

    #[test]
    fn writes_pngs_for_short_and_long_distributions() {
        let dir = tempfile::tempdir().unwrap();
        for (name, len, peak, mass) in [("short", 60, 8.0, 1.0), ("long", 3000, 150.0, 0.97)] {
            let pdf = synthetic_pdf(len, peak, mass);
            let p99 = quantile(&pdf, 0.99);
            let path = dir.path().join(format!("{name}.png"));
            search_time_distribution(&path, "synthetic", &pdf, mean(&pdf), p99).unwrap();
            assert_png(&path, (WIDTH, HEIGHT));
        }
    }

    #[test]
    fn odd_inputs_do_not_panic() {
        let dir = tempfile::tempdir().unwrap();
        let cases: [(&str, Vec<f64>, f64, Option<f64>); 6] = [
            ("zeros", vec![0.0; 50], f64::NAN, None),
            ("empty", Vec::new(), f64::NAN, None),
            ("one", vec![1.0], 0.0, Some(0.0)),
            (
                "nan",
                vec![0.0, f64::NAN, 0.5, f64::INFINITY, -1.0, 0.5],
                3.0,
                Some(f64::NAN),
            ),
            ("far-markers", vec![0.0, 0.5, 0.5], 1e6, Some(-3.0)),
            ("inf-mean", vec![0.0, 1.0], f64::INFINITY, Some(1.0)),
        ];
        for (name, pdf, mean_t, p99) in cases {
            let path = dir.path().join(format!("{name}.png"));
            search_time_distribution(&path, name, &pdf, mean_t, p99).unwrap();
            assert_png(&path, (WIDTH, HEIGHT));
        }
    }

    #[test]
    fn unwritable_path_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("missing-dir").join("f.png");
        assert!(search_time_distribution(&path, "t", &[0.0, 1.0], 1.0, None).is_err());
    }

    #[test]
    fn cut_and_formats() {
        assert_eq!(cut_step(&[], 0.0), 0);
        assert_eq!(cut_step(&[0.0, 0.5, 0.4999, 0.0001, 0.0], 1.0), 2);
        assert_eq!(cut_step(&[0.0, 0.0], 0.0), 1);
        assert_eq!(fmt_probability(0.95), "0.9500");
        assert_eq!(fmt_probability(1.0), "1");
        assert_eq!(fmt_probability(1.0 - 1e-7), "1");
        assert_eq!(fmt_probability(1.0 - 2e-5), "1 - 2.0e-5");
        assert_eq!(fmt_steps(12.345), "12.3");
        assert_eq!(fmt_steps(2345.6), "2346");
    }
}
