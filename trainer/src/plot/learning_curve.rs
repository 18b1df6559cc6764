//! A learning curve: one or more series of `(x, y)` points (a value estimate per Perseus stage,
//! a return per DQN iteration, ...) drawn as lines with small markers against a shared x axis,
//! each in its own colour, with a legend placed in the corner the data leave emptiest.

use std::path::Path;

use crate::error::Result;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::{MIN_TEXT_SIZE, TickedAxis, ensure_font, fit_text, font, nice_step};

/// Image width in pixels.
const WIDTH: u32 = 1000;
/// Image height in pixels.
const HEIGHT: u32 = 600;
/// A series with more points than this is drawn as a line alone: thousands of DQN iterations
/// would bury the line under overlapping markers.
const MAX_MARKERS: usize = 200;
/// Marker radius in pixels.
const MARKER_R: i32 = 3;
/// Coordinates beyond this magnitude are skipped like infinities: padding and ticking an axis
/// that reaches `f64::MAX` would overflow to infinity.
const MAX_MAGNITUDE: f64 = 1e300;
/// The widest a legend label may be, in pixels, before it is shrunk and then cut short.
const MAX_LABEL_W: u32 = 380;
/// The legend's margin inside its box and plotters' room for the symbol, in pixels.
const LEGEND_MARGIN: u32 = 10;
const LEGEND_SYMBOL_W: u32 = 30;

/// Tableau 10, a qualitative palette whose colours stay distinct on white and for the common
/// colour-vision deficiencies better than plotters' primaries.
const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// One line of a learning curve.
#[derive(Clone, Copy, Debug)]
pub struct Series<'a> {
    /// The name in the legend.
    pub label: &'a str,
    /// `(x, y)` points, joined in the order given.
    pub points: &'a [(f64, f64)],
}

/// How series `index` is drawn. Colours repeat after [`PALETTE`]; every other round of the
/// palette uses dashed lines and hollow markers so that two series never look the same.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Look {
    colour: RGBColor,
    dashed: bool,
    markers: bool,
}

impl Look {
    fn new(index: usize, points: usize) -> Look {
        Look {
            colour: PALETTE[index % PALETTE.len()],
            dashed: (index / PALETTE.len()) % 2 == 1,
            markers: points <= MAX_MARKERS,
        }
    }

    fn line(&self) -> ShapeStyle {
        self.colour.stroke_width(2)
    }

    fn marker(&self) -> ShapeStyle {
        if self.dashed {
            self.colour.stroke_width(2)
        } else {
            self.colour.filled()
        }
    }
}

/// Draws `series` against a shared x axis (e.g. "stage" or "iteration") into a PNG at `path`,
/// 1000 by 600 pixels.
///
/// Points with a coordinate that is not finite (or beyond ±1e300) are skipped and counted in
/// the legend, since a NaN in a learning curve usually means a run diverged and should not go
/// unnoticed; the line joins the points either side. When every x is a whole number (stages,
/// iterations) the x axis ticks only whole numbers. A single point or a flat series gets an
/// axis around its value; no finite points at all give empty axes with a "no data" note.
pub fn learning_curve(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series<'_>],
) -> Result<()> {
    // Drawn into a temporary file, then renamed: a failed plot leaves the old one.
    plume_host::fs::write_atomic_with(path, |tmp: &Path| {
        draw_learning_curve(tmp, title, x_label, y_label, series)
    })
}

fn draw_learning_curve(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series<'_>],
) -> Result<()> {
    ensure_font()?;
    let clean: Vec<Vec<(f64, f64)>> = series
        .iter()
        .map(|s| s.points.iter().copied().filter(|&p| usable(p)).collect())
        .collect();
    let all = || clean.iter().flatten();
    let has_data = all().next().is_some();
    let whole_x = has_data && all().all(|&(x, _)| x.fract() == 0.0);
    let bounds = |coord: fn(&(f64, f64)) -> f64| {
        all()
            .map(coord)
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                (lo.min(v), hi.max(v))
            })
    };
    let ((x_lo, x_hi), (y_lo, y_hi)) = if has_data {
        let (x_lo, x_hi) = bounds(|p| p.0);
        let (y_lo, y_hi) = bounds(|p| p.1);
        (
            padded(x_lo, x_hi, 0.03, if whole_x { 1.0 } else { 0.0 }),
            padded(y_lo, y_hi, 0.06, 0.0),
        )
    } else {
        ((0.0, 1.0), (0.0, 1.0))
    };
    let mut x_step = nice_step(x_hi - x_lo, 12);
    if whole_x {
        x_step = x_step.max(1.0);
    }
    let y_step = nice_step(y_hi - y_lo, 8);
    let x_fmt = TickFormat::new(x_lo, x_hi, x_step);
    let y_fmt = TickFormat::new(y_lo, y_hi, y_step);

    let root = BitMapBackend::new(path, (WIDTH, HEIGHT)).into_drawing_area();
    root.fill(&WHITE)?;
    let (title, title_size) = fit_text(&root, title, 26.0, WIDTH - 40);
    let label_size = 16.0;
    // The y axis area is as wide as its widest tick label plus the rotated description, so that
    // labels such as "-1.25e6" are neither clipped nor floated far from the axis.
    let y_tick_w = super::ticks(y_lo, y_hi, y_step)
        .into_iter()
        .filter_map(|v| {
            root.estimate_text_size(&y_fmt.format(v), &font(label_size))
                .ok()
        })
        .map(|(w, _)| w)
        .max()
        .unwrap_or(0);
    let (x_desc, x_desc_size) = fit_text(&root, x_label, 19.0, WIDTH - 150);
    let (y_desc, y_desc_size) = fit_text(&root, y_label, 19.0, HEIGHT - 150);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, font(title_size))
        .margin_top(12)
        .margin_bottom(10)
        .margin_left(10)
        .margin_right(30)
        .x_label_area_size(55)
        .y_label_area_size(y_tick_w + 45)
        .build_cartesian_2d(
            TickedAxis::new(x_lo, x_hi, x_step),
            TickedAxis::new(y_lo, y_hi, y_step),
        )?;
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .label_style(font(label_size))
        .axis_desc_style(font(x_desc_size.min(y_desc_size)))
        .x_label_formatter(&|v| x_fmt.format(*v))
        .y_label_formatter(&|v| y_fmt.format(*v))
        .bold_line_style(RGBColor(225, 225, 225))
        .light_line_style(TRANSPARENT)
        .draw()?;

    let labels: Vec<String> = series
        .iter()
        .zip(&clean)
        .enumerate()
        .map(|(i, (s, points))| legend_label(i, s, points.len()))
        .collect();
    let fitted: Vec<(String, f64)> = labels
        .iter()
        .map(|l| fit_text(&root, l, label_size, MAX_LABEL_W))
        .collect();
    // One font for the whole legend: the smallest any label needed, and small enough for all
    // the rows to fit in the plot's height (plotters would run them over the x axis), though
    // never below the smallest text the plots use.
    let rows = series.len().max(1) as f64;
    let (_, area_h) = chart.plotting_area().dim_in_pixel();
    let fits_rows = (f64::from(area_h) - f64::from(2 * LEGEND_MARGIN + 10)) / (1.25 * rows);
    let legend_size = fitted
        .iter()
        .map(|f| f.1)
        .fold(label_size.min(fits_rows.floor()), f64::min)
        .max(MIN_TEXT_SIZE);
    for (i, (points, (label, _))) in clean.iter().zip(fitted.iter()).enumerate() {
        let look = Look::new(i, points.len());
        let anno = if look.dashed {
            chart.draw_series(DashedLineSeries::new(
                points.iter().copied(),
                8,
                5,
                look.line(),
            ))?
        } else {
            chart.draw_series(LineSeries::new(points.iter().copied(), look.line()))?
        };
        anno.label(label.clone()).legend(move |at| {
            // The series' line, solid or as two dashes, with its marker in the middle.
            // Always the same element type (plotters' dynamic elements demand a `'static`
            // backend), so a series without markers gets an invisible one.
            let gap = if look.dashed { 3 } else { 0 };
            let centre = if look.markers {
                look.marker()
            } else {
                TRANSPARENT.filled()
            };
            EmptyElement::at(at)
                + PathElement::new([(0, 0), (10 - gap, 0)], look.line())
                + PathElement::new([(10 + gap, 0), (20, 0)], look.line())
                + Circle::new((10, 0), MARKER_R, centre)
        });
        if look.markers {
            chart.draw_series(
                points
                    .iter()
                    .map(|&p| Circle::new(p, MARKER_R, look.marker())),
            )?;
        }
    }
    if !has_data {
        let centre = ((x_lo + x_hi) / 2.0, (y_lo + y_hi) / 2.0);
        let note = font(20.0).pos(Pos::new(HPos::Center, VPos::Center));
        let text = if series.is_empty() {
            "no data: there are no series to draw"
        } else {
            "no data: no series has a finite point"
        };
        chart.draw_series(std::iter::once(Text::new(text, centre, note)))?;
    }
    // plotters draws an empty box for a legend without entries.
    if !series.is_empty() {
        let legend_font = font(legend_size);
        let text_w = fitted
            .iter()
            .filter_map(|(l, _)| root.estimate_text_size(l, &legend_font).ok())
            .map(|(w, _)| w)
            .max()
            .unwrap_or(0);
        let legend_px = (
            f64::from(text_w + LEGEND_SYMBOL_W + 2 * LEGEND_MARGIN + 5),
            1.25 * legend_size * series.len() as f64 + f64::from(2 * LEGEND_MARGIN + 5),
        );
        let (area_w, area_h) = chart.plotting_area().dim_in_pixel();
        let legend_frac = (
            legend_px.0 / f64::from(area_w.max(1)),
            legend_px.1 / f64::from(area_h.max(1)),
        );
        let to_unit = |(x, y): (f64, f64)| ((x - x_lo) / (x_hi - x_lo), (y - y_lo) / (y_hi - y_lo));
        let unit: Vec<Vec<(f64, f64)>> = clean
            .iter()
            .map(|s| s.iter().map(|&p| to_unit(p)).collect())
            .collect();
        chart
            .configure_series_labels()
            .position(emptiest_corner(&unit, legend_frac))
            .margin(LEGEND_MARGIN)
            .legend_area_size(LEGEND_SYMBOL_W)
            .label_font(legend_font)
            .background_style(WHITE.mix(0.9))
            .border_style(RGBColor(160, 160, 160))
            .draw()?;
    }
    root.present()?;
    Ok(())
}

/// Whether a point can be put on an axis (see [`MAX_MAGNITUDE`]).
fn usable((x, y): (f64, f64)) -> bool {
    x.is_finite() && y.is_finite() && x.abs() <= MAX_MAGNITUDE && y.abs() <= MAX_MAGNITUDE
}

/// `lo..hi` widened by `frac` of its span each side, so that the extreme markers are not cut by
/// the frame. A range too narrow to tick (one value, or a spread lost in rounding) becomes
/// ±10% of the value, at least ±`min_half` (and ±1 around 0): plotters cannot map an empty
/// range, and a flat curve should sit mid-plot.
fn padded(lo: f64, hi: f64, frac: f64, min_half: f64) -> (f64, f64) {
    let span = hi - lo;
    let scale = lo.abs().max(hi.abs());
    if span > 1e-9 * scale && span >= f64::MIN_POSITIVE {
        let pad = frac * span;
        return (lo - pad, hi + pad);
    }
    let centre = 0.5 * lo + 0.5 * hi;
    let half = if scale >= f64::MIN_POSITIVE {
        0.1 * scale
    } else {
        1.0
    };
    let half = half.max(min_half);
    (centre - half, centre + half)
}

/// How one axis writes its ticks: fixed decimals enough for the step, or scientific notation
/// where fixed would be very long (large values, or steps below 1e-5).
#[derive(Clone, Copy, Debug, PartialEq)]
enum TickFormat {
    Fixed(usize),
    Scientific(usize),
}

impl TickFormat {
    fn new(lo: f64, hi: f64, step: f64) -> TickFormat {
        // The epsilon keeps a step of 0.1 that `log10` puts a hair below -1 at one decimal.
        let step_exp = (step.log10() + 1e-9).floor();
        let decimals = (-step_exp).max(0.0) as usize;
        let magnitude = lo.abs().max(hi.abs());
        if magnitude < 1e6 && decimals <= 5 {
            TickFormat::Fixed(decimals)
        } else {
            let value_exp = magnitude.log10().floor();
            TickFormat::Scientific((value_exp - step_exp).clamp(0.0, 12.0) as usize)
        }
    }

    fn format(self, v: f64) -> String {
        match self {
            TickFormat::Fixed(d) => format!("{v:.d$}"),
            TickFormat::Scientific(_) if v == 0.0 => "0".to_string(),
            TickFormat::Scientific(p) => format!("{v:.p$e}"),
        }
    }
}

/// The legend text of series `index`: its label (a placeholder if empty, since plotters would
/// show a bare symbol), noting the points that were skipped or that nothing was drawn.
fn legend_label(index: usize, series: &Series<'_>, kept: usize) -> String {
    let name = if series.label.is_empty() {
        format!("series {}", index + 1)
    } else {
        series.label.to_string()
    };
    let skipped = series.points.len() - kept;
    match (kept, skipped) {
        (0, _) => format!("{name} (no data)"),
        (_, 0) => name,
        (_, 1) => format!("{name} (1 non-finite point skipped)"),
        (_, n) => format!("{name} ({n} non-finite points skipped)"),
    }
}

/// Of the plot's four corners, the one where a box `size` (fractions of the plot's width and
/// height) covers the fewest of the curves' points and of samples along their segments, given
/// in unit coordinates (0 to 1, y up). Ties go to the upper right, then upper left, lower
/// right, lower left: where readers look for a legend first.
fn emptiest_corner(series: &[Vec<(f64, f64)>], size: (f64, f64)) -> SeriesLabelPosition {
    /// Samples per segment: a straight line across a corner has no point in it.
    const SAMPLES: usize = 8;
    let (w, h) = size;
    let corners = [
        (SeriesLabelPosition::UpperRight, true, true),
        (SeriesLabelPosition::UpperLeft, false, true),
        (SeriesLabelPosition::LowerRight, true, false),
        (SeriesLabelPosition::LowerLeft, false, false),
    ];
    let mut counts = [0usize; 4];
    let mut count = |(u, v): (f64, f64)| {
        for (n, &(_, right, upper)) in counts.iter_mut().zip(&corners) {
            let in_x = if right { u >= 1.0 - w } else { u <= w };
            let in_y = if upper { v >= 1.0 - h } else { v <= h };
            if in_x && in_y {
                *n += 1;
            }
        }
    };
    for points in series {
        if let Some(&first) = points.first() {
            count(first);
        }
        for pair in points.windows(2) {
            let ((u0, v0), (u1, v1)) = (pair[0], pair[1]);
            for k in 1..=SAMPLES {
                let t = k as f64 / SAMPLES as f64;
                count((u0 + t * (u1 - u0), v0 + t * (v1 - v0)));
            }
        }
    }
    // `min_by_key` keeps the first of equal counts, so the order above breaks ties.
    let best = (0..4).min_by_key(|&i| counts[i]).unwrap_or(0);
    corners[best].0.clone()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plot::tests::assert_png;

    fn is(position: SeriesLabelPosition, expected: SeriesLabelPosition) -> bool {
        format!("{position:?}") == format!("{expected:?}")
    }

    #[test]
    fn writes_a_png_for_two_series() {
        let dir = tempfile::tempdir().unwrap();
        let perseus: Vec<(f64, f64)> = (0..30)
            .map(|s| {
                (
                    f64::from(s),
                    -40.0 + 35.0 * (1.0 - (-f64::from(s) / 6.0).exp()),
                )
            })
            .collect();
        let dqn: Vec<(f64, f64)> = (0..2000)
            .map(|i| {
                let i = f64::from(i);
                (
                    i / 66.0,
                    -45.0 + 30.0 * (1.0 - (-i / 500.0).exp()) + (i * 0.7).sin(),
                )
            })
            .collect();
        let path = dir.path().join("curve.png");
        let series = [
            Series {
                label: "Perseus value",
                points: &perseus,
            },
            Series {
                label: "DQN return",
                points: &dqn,
            },
        ];
        learning_curve(&path, "learning curves", "stage", "value", &series).unwrap();
        assert_png(&path, (WIDTH, HEIGHT));
    }

    #[test]
    fn odd_inputs_do_not_panic() {
        let dir = tempfile::tempdir().unwrap();
        let nan = [
            (0.0, 1.0),
            (1.0, f64::NAN),
            (f64::INFINITY, 2.0),
            (3.0, 0.5),
        ];
        let non_finite = [(f64::NAN, f64::NAN), (1.0, f64::NEG_INFINITY)];
        let one = [(5.0, 0.25)];
        let flat = [(0.0, 7.0), (1.0, 7.0), (2.0, 7.0)];
        let zero = [(0.0, 0.0), (0.0, 0.0)];
        let huge = [
            (-f64::MAX, 1.0),
            (0.0, 1e299),
            (1.0, -1e299),
            (2.0, f64::MAX),
        ];
        let tiny = [(0.0, 1e-310), (0.5, 2e-310), (1e-7, 1.0 + 1e-15)];
        let long_label = "a very long label ".repeat(20);
        let many: Vec<Vec<(f64, f64)>> = (0..25)
            .map(|i| vec![(0.0, f64::from(i)), (1.0, f64::from(i) + 0.5)])
            .collect();
        let s = |label, points| Series { label, points };
        let cases: Vec<(&str, Vec<Series<'_>>)> = vec![
            ("none", vec![]),
            ("empty", vec![s("a", &[]), s("b", &[])]),
            ("non-finite", vec![s("a", &non_finite)]),
            ("nan", vec![s("a", &nan), s("", &[])]),
            ("one", vec![s("a", &one)]),
            ("flat", vec![s("a", &flat), s("b", &one)]),
            ("zero", vec![s("a", &zero)]),
            ("huge", vec![s("a", &huge)]),
            ("tiny", vec![s("a", &tiny)]),
            ("long-label", vec![s(&long_label, &flat)]),
            ("many", many.iter().map(|p| s("m", p)).collect()),
        ];
        for (name, series) in cases {
            let path = dir.path().join(format!("{name}.png"));
            learning_curve(&path, name, "iteration", "return", &series).unwrap();
            assert_png(&path, (WIDTH, HEIGHT));
        }
    }

    #[test]
    fn unwritable_path_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("missing-dir").join("c.png");
        let series = [Series {
            label: "a",
            points: &[(0.0, 1.0), (1.0, 2.0)],
        }];
        assert!(learning_curve(&path, "t", "x", "y", &series).is_err());
    }

    #[test]
    fn ranges_formats_and_labels() {
        assert_eq!(padded(0.0, 10.0, 0.05, 0.0), (-0.5, 10.5));
        assert_eq!(padded(3.0, 3.0, 0.05, 1.0), (2.0, 4.0));
        assert_eq!(padded(0.0, 0.0, 0.05, 0.0), (-1.0, 1.0));
        let (lo, hi) = padded(-50.0, -50.0, 0.05, 0.0);
        assert!((lo + 55.0).abs() < 1e-9 && (hi + 45.0).abs() < 1e-9);

        assert_eq!(TickFormat::new(0.0, 10.0, 2.0).format(4.0), "4");
        assert_eq!(TickFormat::new(0.0, 1.0, 0.1).format(0.3), "0.3");
        assert_eq!(TickFormat::new(0.0, 1.0, 0.05).format(0.35), "0.35");
        assert_eq!(TickFormat::new(0.0, 3e6, 5e5).format(1.5e6), "1.5e6");
        assert_eq!(TickFormat::new(0.0, 3e6, 5e5).format(0.0), "0");
        assert_eq!(TickFormat::new(0.0, 1e-6, 2e-7).format(4e-7), "4.0e-7");

        let points = [(0.0, 1.0), (1.0, f64::NAN), (2.0, 3.0)];
        let s = Series {
            label: "DQN",
            points: &points,
        };
        assert_eq!(legend_label(0, &s, 2), "DQN (1 non-finite point skipped)");
        assert_eq!(legend_label(0, &s, 0), "DQN (no data)");
        let unnamed = Series {
            label: "",
            points: &points[..1],
        };
        assert_eq!(legend_label(2, &unnamed, 1), "series 3");

        assert_eq!(Look::new(0, 10), Look::new(10, 10).with_dashed(false));
        assert!(Look::new(10, 10).dashed && !Look::new(20, 10).dashed);
        assert!(!Look::new(0, MAX_MARKERS + 1).markers);
    }

    impl Look {
        fn with_dashed(self, dashed: bool) -> Look {
            Look { dashed, ..self }
        }
    }

    #[test]
    fn legend_avoids_the_data() {
        let rising = vec![vec![(0.0, 0.0), (0.5, 0.9), (1.0, 1.0)]];
        let falling = vec![vec![(0.0, 1.0), (0.5, 0.1), (1.0, 0.0)]];
        let size = (0.3, 0.2);
        assert!(is(
            emptiest_corner(&rising, size),
            SeriesLabelPosition::UpperLeft
        ));
        assert!(is(
            emptiest_corner(&falling, size),
            SeriesLabelPosition::UpperRight
        ));
        assert!(is(
            emptiest_corner(&[], size),
            SeriesLabelPosition::UpperRight
        ));
    }
}
