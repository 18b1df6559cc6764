//! One recorded search on the grid: each cell shaded by the probability of at least one hit
//! there given the true source (log scale, colour bar on the right), the agent's path from the
//! start, stars where it got hits (larger for more hits), the start (circle) and the true source
//! (cross), with a caption giving the steps, the hits and whether the source was found.

use std::path::Path;

use crate::error::{Result, ensure};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use plume_runtime::case::Case;
use plume_runtime::grid::Cell;

use super::{TickedAxis, ensure_font, fit_text, font, nice_step, oranges};
use crate::eval::Trajectory;
use plume_host::policy::Tables;

const MARGIN: u32 = 14;
const TITLE_H: u32 = 44;
const Y_AXIS_W: u32 = 64;
const X_AXIS_H: u32 = 52;
const BAR_GAP: u32 = 18;
const BAR_W: u32 = 18;
/// Tick labels and the rotated title of the colour bar.
const BAR_LABELS_W: u32 = 84;
const CAPTION_H: u32 = 64;
/// Below this the caption's legend line would not fit.
const MIN_WIDTH: u32 = 700;
const MAX_PLOT_W: u32 = 900;
const MAX_PLOT_H: u32 = 640;
/// Cells larger than this make a 19 x 19 grid look like a board game.
const MAX_CELL: u32 = 34;
/// Decades of hit probability the shading spans below its maximum: enough to show the far
/// field of the isotropic cases and the edge of the windy plume, not so many that the whole
/// grid turns orange.
const DECADES: f64 = 4.0;

const PATH: RGBColor = RGBColor(37, 52, 148);
const HIT: RGBColor = RGBColor(0, 190, 210);
const OUTLINE: RGBColor = RGBColor(20, 20, 50);

/// Pixel geometry: cells are `cell` pixels square, so the plot keeps the grid's aspect ratio.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Layout {
    cell: u32,
    plot_w: u32,
    plot_h: u32,
    width: u32,
    height: u32,
}

impl Layout {
    fn new(nx: u16, ny: u16) -> Layout {
        let (nx, ny) = (u32::from(nx).max(1), u32::from(ny).max(1));
        let cell = (MAX_PLOT_W / nx).min(MAX_PLOT_H / ny).clamp(1, MAX_CELL);
        let (plot_w, plot_h) = (nx * cell, ny * cell);
        let width =
            (MARGIN + Y_AXIS_W + plot_w + BAR_GAP + BAR_W + BAR_LABELS_W + MARGIN).max(MIN_WIDTH);
        let height = MARGIN + TITLE_H + plot_h + X_AXIS_H + CAPTION_H + MARGIN;
        Layout {
            cell,
            plot_w,
            plot_h,
            width,
            height,
        }
    }
}

/// The pixel size of the PNG [`trajectory`] writes for an `nx` by `ny` grid.
#[cfg(test)]
fn image_size(nx: u16, ny: u16) -> (u32, u32) {
    let layout = Layout::new(nx, ny);
    (layout.width, layout.height)
}

/// Writes `trajectory`, a recorded search on `case`, to `path` as a PNG.
///
/// Each cell `c` is shaded by `1 - Pr(h = 0 | agent at c, true source)` from the runtime's
/// likelihood table, on a log scale over four decades below the largest value. The
/// agent's path runs through the cell centres from the start; cells with hits carry a star
/// whose size grows with the count. Fails if a cell of the trajectory is off the grid.
pub fn trajectory(path: &Path, title: &str, case: &Case, trajectory: &Trajectory) -> Result<()> {
    // Drawn into a temporary file, then renamed: a failed plot leaves the old one.
    plume_host::fs::write_atomic_with(path, |tmp: &Path| {
        draw_trajectory(tmp, title, case, trajectory)
    })
}

fn draw_trajectory(path: &Path, title: &str, case: &Case, trajectory: &Trajectory) -> Result<()> {
    ensure_font()?;
    let grid = case.grid();
    let (nx, ny) = (grid.nx(), grid.ny());
    for (what, cell) in [("source", trajectory.source), ("start", trajectory.start)]
        .into_iter()
        .chain(trajectory.steps.iter().map(|s| ("step", s.cell)))
    {
        ensure!(
            grid.contains(cell),
            "trajectory {what} cell {cell} is off the {nx} x {ny} grid"
        );
    }
    let shading = Shading::new(case, trajectory.source)?;
    let layout = Layout::new(nx, ny);

    let root = BitMapBackend::new(path, (layout.width, layout.height)).into_drawing_area();
    root.fill(&WHITE)?;
    let (title, title_size) = fit_text(&root, title, 24.0, layout.width - 2 * MARGIN);
    root.draw(&Text::new(
        title,
        (layout.width as i32 / 2, (MARGIN + TITLE_H / 2) as i32),
        font(title_size).pos(Pos::new(HPos::Center, VPos::Center)),
    ))?;

    draw_grid(&root, &layout, case, trajectory, &shading)?;
    draw_colour_bar(&root, &layout, &shading)?;
    draw_caption(&root, &layout, case, trajectory)?;
    root.present()?;
    Ok(())
}

/// The hit probability of every cell (x-major), its largest value off the source, and its map
/// to `[0, 1]` for the colour scale.
struct Shading {
    ny: usize,
    source: Cell,
    p_hit: Vec<f64>,
    p_max: f64,
}

impl Shading {
    fn new(case: &Case, source: Cell) -> Result<Shading> {
        let tables = Tables::<f64>::new(case)?;
        let lik = tables.likelihood();
        let grid = case.grid();
        let mut p_hit = Vec::with_capacity(grid.cells());
        let mut p_max: f64 = 0.0;
        for x in 0..grid.nx() {
            for y in 0..grid.ny() {
                let cell = Cell::new(x, y);
                // On the source every Pr(h) is 0 (the "found" event): that cell is not a
                // hit probability and must not set the top of the scale.
                let p = if cell == source {
                    f64::NAN
                } else {
                    let p = 1.0 - lik.get(0, cell, source).unwrap_or(1.0);
                    p_max = p_max.max(p);
                    p.clamp(0.0, 1.0)
                };
                p_hit.push(p);
            }
        }
        Ok(Shading {
            ny: usize::from(grid.ny()),
            source,
            p_hit,
            p_max,
        })
    }

    /// Position of `p` on the colour scale: 0 at `DECADES` decades below the maximum (or for
    /// `p = 0`), 1 at the maximum.
    fn level(&self, p: f64) -> f64 {
        if !(p > 0.0 && self.p_max > 0.0) {
            return 0.0;
        }
        (1.0 + (p / self.p_max).log10() / DECADES).clamp(0.0, 1.0)
    }

    fn colour(&self, cell: Cell) -> RGBColor {
        if cell == self.source {
            return oranges(1.0);
        }
        let p = self.p_hit[usize::from(cell.x) * self.ny + usize::from(cell.y)];
        oranges(self.level(p))
    }
}

fn draw_grid<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    layout: &Layout,
    case: &Case,
    trajectory: &Trajectory,
    shading: &Shading,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let grid = case.grid();
    let (nx, ny) = (grid.nx(), grid.ny());
    let area = root.clone().shrink(
        (MARGIN, MARGIN + TITLE_H),
        (Y_AXIS_W + layout.plot_w, layout.plot_h + X_AXIS_H),
    );
    let (x_hi, y_hi) = (f64::from(nx) - 0.5, f64::from(ny) - 0.5);
    let x_step = nice_step(f64::from(nx), 10).max(1.0);
    let y_step = nice_step(f64::from(ny), 10).max(1.0);
    let mut chart = ChartBuilder::on(&area)
        .x_label_area_size(X_AXIS_H)
        .y_label_area_size(Y_AXIS_W)
        .build_cartesian_2d(
            TickedAxis::new(-0.5, x_hi, x_step),
            TickedAxis::new(-0.5, y_hi, y_step),
        )?;
    debug_assert_eq!(
        chart.plotting_area().dim_in_pixel(),
        (layout.plot_w, layout.plot_h)
    );
    let x_desc = if case.hit_model().is_isotropic() {
        "x (cells)"
    } else {
        "x (cells, along the wind)"
    };
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc(x_desc)
        .y_desc("y (cells)")
        .label_style(font(15.0))
        .axis_desc_style(font(17.0))
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_label_formatter(&|v| format!("{v:.0}"))
        .draw()?;

    chart.draw_series(
        (0..nx)
            .flat_map(|x| (0..ny).map(move |y| Cell::new(x, y)))
            .map(|cell| {
                let (x, y) = (f64::from(cell.x), f64::from(cell.y));
                Rectangle::new(
                    [(x - 0.5, y - 0.5), (x + 0.5, y + 0.5)],
                    shading.colour(cell).filled(),
                )
            }),
    )?;
    chart.draw_series(std::iter::once(Rectangle::new(
        [(-0.5, -0.5), (x_hi, y_hi)],
        RGBColor(120, 120, 120),
    )))?;

    let centre = |c: Cell| (f64::from(c.x), f64::from(c.y));
    let cell = layout.cell as f64;
    let line_w = (cell / 9.0).round().clamp(2.0, 4.0) as u32;
    chart.draw_series(LineSeries::new(
        std::iter::once(trajectory.start)
            .chain(trajectory.steps.iter().map(|s| s.cell))
            .map(centre),
        PATH.mix(0.85).stroke_width(line_w),
    ))?;

    // Largest first, so that a smaller star from another visit of the cell stays visible.
    let mut hits: Vec<(Cell, u8)> = trajectory
        .steps
        .iter()
        .filter(|s| s.hits > 0)
        .map(|s| (s.cell, s.hits))
        .collect();
    hits.sort_by_key(|&(_, h)| std::cmp::Reverse(h));
    let star_base = (0.3 * cell).max(7.0);
    let star_max = (0.9 * cell).max(12.0);
    // Drawn one by one on the plotting area: `draw_series` would want `'static` elements.
    let plot = chart.plotting_area();
    for &(c, h) in &hits {
        let r = (star_base * (1.0 + 0.4 * f64::from(h - 1))).min(star_max);
        plot.draw(&star(centre(c), r))?;
    }

    let marker = (0.32 * cell).clamp(7.0, 12.0);
    plot.draw(&start_marker(centre(trajectory.start), marker))?;
    plot.draw(&source_marker(centre(trajectory.source), marker + 1.0))?;
    Ok(())
}

/// A five-pointed star of outer radius `r` pixels at `at`, filled, with a dark outline.
fn star<'a, DB: DrawingBackend + 'a, C: Clone + 'a>(at: C, r: f64) -> DynElement<'a, DB, C> {
    let points: Vec<(i32, i32)> = (0..10)
        .map(|i| {
            let radius = if i % 2 == 0 { r } else { 0.45 * r };
            let angle = std::f64::consts::PI * (f64::from(i) / 5.0 - 0.5);
            (
                (radius * angle.cos()).round() as i32,
                (radius * angle.sin()).round() as i32,
            )
        })
        .collect();
    let mut outline = points.clone();
    outline.push(points[0]);
    (EmptyElement::at(at)
        + Polygon::new(points, HIT.filled())
        + PathElement::new(outline, OUTLINE.stroke_width(1)))
    .into_dyn()
}

/// A white disc of radius `r` pixels at `at`, outlined in black.
fn start_marker<'a, DB: DrawingBackend + 'a, C: Clone + 'a>(
    at: C,
    r: f64,
) -> DynElement<'a, DB, C> {
    let r = r.round() as i32;
    (EmptyElement::at(at)
        + Circle::new((0, 0), r, WHITE.filled())
        + Circle::new((0, 0), r, BLACK.stroke_width(2)))
    .into_dyn()
}

/// A cross of half-width `r` pixels at `at`, with a white halo so that it reads on the darkest
/// shading.
fn source_marker<'a, DB: DrawingBackend + 'a, C: Clone + 'a>(
    at: C,
    r: f64,
) -> DynElement<'a, DB, C> {
    let a = r.round() as i32;
    let (d1, d2) = ([(-a, -a), (a, a)], [(-a, a), (a, -a)]);
    (EmptyElement::at(at)
        + PathElement::new(d1, WHITE.stroke_width(7))
        + PathElement::new(d2, WHITE.stroke_width(7))
        + PathElement::new(d1, BLACK.stroke_width(3))
        + PathElement::new(d2, BLACK.stroke_width(3)))
    .into_dyn()
}

fn draw_colour_bar<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    layout: &Layout,
    shading: &Shading,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let x0 = (MARGIN + Y_AXIS_W + layout.plot_w + BAR_GAP) as i32;
    let y0 = (MARGIN + TITLE_H) as i32;
    let (w, h) = (BAR_W as i32, layout.plot_h as i32);
    for i in 0..h {
        let v = 1.0 - (f64::from(i) + 0.5) / f64::from(h);
        root.draw(&Rectangle::new(
            [(x0, y0 + i), (x0 + w, y0 + i + 1)],
            oranges(v).filled(),
        ))?;
    }
    root.draw(&Rectangle::new(
        [(x0, y0), (x0 + w, y0 + h)],
        RGBColor(120, 120, 120),
    ))?;

    let label = font(13.0).pos(Pos::new(HPos::Left, VPos::Center));
    let tick = |v: f64, text: String| -> Result<i32> {
        let y = y0 + ((1.0 - v) * f64::from(h)).round() as i32;
        root.draw(&PathElement::new([(x0 + w, y), (x0 + w + 4, y)], BLACK))?;
        root.draw(&Text::new(text, (x0 + w + 9, y), label.clone()))?;
        Ok(y)
    };
    if shading.p_max > 0.0 {
        let top = tick(1.0, fmt_probability(shading.p_max))?;
        let hi = shading.p_max.log10();
        let mut k = hi.floor() as i32;
        while f64::from(k) >= hi - DECADES {
            let level = shading.level(10f64.powi(k));
            let y = y0 + ((1.0 - level) * f64::from(h)).round() as i32;
            // A decade next to the maximum's label would overprint it.
            if y - top >= 16 {
                tick(level, fmt_decade(k))?;
            }
            k -= 1;
        }
    }
    let title = font(14.0)
        .transform(FontTransform::Rotate270)
        .pos(Pos::new(HPos::Center, VPos::Center));
    root.draw(&Text::new(
        "Pr(at least one hit | true source)",
        (x0 + w + 64, y0 + h / 2),
        title,
    ))?;
    Ok(())
}

fn draw_caption<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    layout: &Layout,
    case: &Case,
    trajectory: &Trajectory,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let steps = count(trajectory.steps.len() as u64, "step");
    let hits: u32 = trajectory.steps.iter().map(|s| u32::from(s.hits)).sum();
    let hit_steps = trajectory.steps.iter().filter(|s| s.hits > 0).count() as u64;
    let found = if trajectory.found {
        "found"
    } else {
        "not found"
    };
    let summary = format!(
        "Source {found} in {steps} · {} on {} (initial h0 = {} not counted) · start {} · \
         source {}",
        count(hits, "hit"),
        count(hit_steps, "step"),
        trajectory.h0,
        trajectory.start,
        trajectory.source
    );
    let left = (MARGIN + Y_AXIS_W / 2) as i32;
    let max_w = layout.width - MARGIN - Y_AXIS_W / 2 - MARGIN;
    let top = (MARGIN + TITLE_H + layout.plot_h + X_AXIS_H) as i32;
    let line1 = top + 16;
    let (summary, size) = fit_text(root, &summary, 16.0, max_w);
    let text_style = |size: f64| font(size).pos(Pos::new(HPos::Left, VPos::Center));
    root.draw(&Text::new(summary, (left, line1), text_style(size)))?;

    // The legend: symbol then label, left to right.
    let line2 = top + 44;
    let mut x = left;
    let legend = text_style(15.0);
    let mut item = |symbol: &dyn Fn(i32, i32) -> Result<()>, text: &str, symbol_w: i32| {
        symbol(x + symbol_w / 2, line2)?;
        x += symbol_w + 6;
        root.draw(&Text::new(text.to_string(), (x, line2), legend.clone()))?;
        let (w, _) = root.estimate_text_size(text, &legend)?;
        x += w as i32 + 22;
        Ok::<(), crate::error::Error>(())
    };
    item(
        &|cx, cy| Ok(root.draw(&start_marker((cx, cy), 6.0))?),
        "start",
        14,
    )?;
    item(
        &|cx, cy| Ok(root.draw(&source_marker((cx, cy), 6.0))?),
        "true source",
        14,
    )?;
    item(
        &|cx, cy| {
            let style = PATH.mix(0.85).stroke_width(3);
            Ok(root.draw(&PathElement::new([(cx - 12, cy), (cx + 12, cy)], style))?)
        },
        "path",
        24,
    )?;
    item(
        &|cx, cy| {
            root.draw(&star((cx - 8, cy), 5.0))?;
            Ok(root.draw(&star((cx + 6, cy), 8.0))?)
        },
        "hit (larger: more hits)",
        30,
    )?;
    if !case.hit_model().is_isotropic() {
        item(
            &|cx, cy| {
                let style = BLACK.stroke_width(2);
                root.draw(&PathElement::new([(cx - 12, cy), (cx + 10, cy)], style))?;
                Ok(root.draw(&Polygon::new(
                    [(cx + 12, cy), (cx + 5, cy - 5), (cx + 5, cy + 5)],
                    BLACK.filled(),
                ))?)
            },
            "wind (toward +x)",
            26,
        )?;
    }
    Ok(())
}

/// A probability for the colour bar's top label: two significant digits.
fn fmt_probability(p: f64) -> String {
    if p >= 0.095 {
        format!("{p:.2}")
    } else if p >= 0.0095 {
        format!("{p:.3}")
    } else {
        format!("{p:.1e}")
    }
}

/// A power of ten for a colour-bar tick: `0.1`, `0.01`, then `1e-3`, `1e-4`, ...
fn fmt_decade(k: i32) -> String {
    match k {
        0.. => format!("{}", 10f64.powi(k)),
        -2..=-1 => format!("{:.*}", k.unsigned_abs() as usize, 10f64.powi(k)),
        _ => format!("1e{k}"),
    }
}

/// `n` and the noun, in the singular for 1.
fn count(n: impl Into<u64>, noun: &str) -> String {
    let n = n.into();
    if n == 1 {
        format!("1 {noun}")
    } else {
        format!("{n} {noun}s")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::episode::TrajectoryStep;
    use crate::plot::tests::assert_png;
    use plume_runtime::case::Preset;
    use plume_runtime::grid::{Action, Grid};

    /// A walk from the start along `moves`, with `hits` on every `hit_every`-th step.
    fn walk(
        grid: Grid,
        start: Cell,
        source: Cell,
        moves: &[Action],
        hit_every: usize,
    ) -> Trajectory {
        let mut cell = start;
        let steps: Vec<TrajectoryStep> = moves
            .iter()
            .enumerate()
            .map(|(i, &a)| {
                cell = grid.step_or_stay(cell, a);
                let hits = if (i + 1) % hit_every == 0 {
                    1 + (i / hit_every % 2) as u8
                } else {
                    0
                };
                TrajectoryStep { cell, hits }
            })
            .collect();
        let found = steps.last().is_some_and(|s| s.cell == source);
        Trajectory {
            source,
            start,
            h0: 1,
            steps,
            found,
        }
    }

    #[test]
    fn writes_isotropic_and_windy_searches() {
        use Action::*;
        let dir = tempfile::tempdir().unwrap();
        let iso = Preset::IsotropicSmall.case();
        let iso_moves = [
            XMinus, XMinus, YPlus, YPlus, XMinus, YPlus, XPlus, YPlus, XMinus, XMinus,
        ];
        let iso_walk = walk(iso.grid(), iso.start(), Cell::new(6, 13), &iso_moves, 3);
        let windy = Preset::WindyRare.case();
        let mut windy_moves = vec![XMinus; 30];
        windy_moves.extend([YPlus, YPlus, YPlus, XMinus, XMinus, YMinus, YMinus, YMinus]);
        windy_moves.extend(vec![XMinus; 20]);
        let windy_walk = walk(
            windy.grid(),
            windy.start(),
            Cell::new(10, 25),
            &windy_moves,
            7,
        );
        for (name, case, walk) in [("iso", iso, iso_walk), ("windy", windy, windy_walk)] {
            let path = dir.path().join(format!("{name}.png"));
            trajectory(&path, name, &case, &walk).unwrap();
            let (nx, ny) = (case.grid().nx(), case.grid().ny());
            assert_png(&path, image_size(nx, ny));
        }
    }

    #[test]
    fn layouts_keep_square_cells() {
        for (nx, ny) in [(19, 19), (53, 53), (81, 41), (2, 1), (4096, 3)] {
            let l = Layout::new(nx, ny);
            assert!(l.cell >= 1);
            assert_eq!(
                (l.plot_w, l.plot_h),
                (u32::from(nx) * l.cell, u32::from(ny) * l.cell)
            );
        }
        // The presets' sizes, pinned so that a layout change is a deliberate one.
        assert_eq!(Layout::new(81, 41).cell, 11);
        assert_eq!(image_size(81, 41), (1103, 639));
        assert_eq!(image_size(19, 19), (839, 815));
        assert_eq!(image_size(53, 53), (848, 824));
    }

    #[test]
    fn odd_trajectories() {
        let dir = tempfile::tempdir().unwrap();
        let case = Preset::IsotropicSmall.case();
        let start = case.start();
        // No steps at all, the source on the start's neighbour, and hits on the final step.
        let empty = Trajectory {
            source: Cell::new(0, 0),
            start,
            h0: 0,
            steps: vec![],
            found: false,
        };
        let path = dir.path().join("empty.png");
        trajectory(&path, "", &case, &empty).unwrap();
        assert_png(&path, image_size(19, 19));
        let many = Trajectory {
            source: Cell::new(18, 18),
            start,
            h0: 2,
            steps: vec![
                TrajectoryStep {
                    cell: Cell::new(10, 9),
                    hits: 255
                };
                3
            ],
            found: true,
        };
        let long_title = "a very long title ".repeat(20);
        trajectory(&dir.path().join("many.png"), &long_title, &case, &many).unwrap();
        let off = Trajectory {
            source: Cell::new(19, 0),
            ..empty.clone()
        };
        let err = trajectory(&dir.path().join("off.png"), "", &case, &off).unwrap_err();
        assert!(err.to_string().contains("off the 19 x 19 grid"), "{err}");
    }
}
