//! Shared figure code: grids of line-chart panels written as PNG and SVG.
//!
//! Text is drawn with the bundled DejaVu Sans font (see `assets/`), so plots need no
//! system fonts.

use std::path::Path;
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::ExperimentError;

static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
static REGISTER: Once = Once::new();

fn register_font() {
    REGISTER.call_once(|| {
        // The bundled font is valid; a failure here would show as missing text only.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// One line of a panel, with an optional shaded band (e.g. 10th–90th percentiles).
#[derive(Clone, Debug, Default)]
pub struct Series {
    /// Legend label.
    pub label: String,
    /// (x, y) points in order of x.
    pub points: Vec<(f64, f64)>,
    /// (x, low, high) in order of x, drawn as a translucent band under the line.
    pub band: Vec<(f64, f64, f64)>,
}

/// One chart of a grid.
#[derive(Clone, Debug, Default)]
pub struct Panel {
    /// Caption above the chart.
    pub title: String,
    /// Label of the y axis.
    pub y_label: String,
    /// Label of the x axis.
    pub x_label: String,
    /// Plot log10(y) instead of y (non-positive values are dropped).
    pub log_y: bool,
    /// Plot log10(x) instead of x (non-positive values are dropped): for axes that
    /// span decades, such as cumulative function evaluations or checkpoint epochs.
    pub log_x: bool,
    /// A dashed horizontal reference line (e.g. the optimum).
    pub reference: Option<f64>,
    /// The lines. A series' colour is its index in this list, so panels that list the
    /// same series in the same order colour them alike; an empty series draws nothing
    /// and has no legend entry (but keeps its colour slot).
    pub series: Vec<Series>,
    /// Draw each series' points as dots (a scatter plot) instead of a line.
    pub scatter: bool,
    /// Mark every point of a line with a dot (for lines through a few points).
    pub markers: bool,
    /// Draw only x ≤ this (in data units, before any log): a zoomed companion of a
    /// panel whose series end at very different steps.
    pub x_max: Option<f64>,
}

/// A legend label with its seed count: "SAC (1 seed)", "SAC (3 seeds)".
pub fn seed_count_label(label: &str, seeds: usize) -> String {
    format!("{label} ({})", seeds_phrase(seeds))
}

/// "1 seed", "2 seeds".
pub fn seeds_phrase(seeds: usize) -> String {
    count_phrase(seeds, "seed")
}

/// "1 job", "3 jobs": `n` and `noun`, with an "s" unless `n` is 1.
pub fn count_phrase(n: usize, noun: &str) -> String {
    let s = if n == 1 { "" } else { "s" };
    format!("{n} {noun}{s}")
}

/// Pixels of a line chart, without its legend.
const CHART_SIZE: (u32, u32) = (420, 300);
/// The legend's text size, and pixels per legend entry.
const LEGEND_FONT: u32 = 12;
const LEGEND_ROW: u32 = 17;
/// Where the first legend entry sits below the panel's top edge (under the caption).
const LEGEND_TOP: u32 = 38;
/// Pixels of a legend entry's colour swatch plus the gaps around it.
const LEGEND_SWATCH: u32 = 32;

const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(23, 190, 207),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
];

/// One chart of a grid: a line-chart [`Panel`] or a [`Heatmap`].
trait Cell {
    /// Pixels of the chart, without its legend.
    fn chart_size(&self) -> (u32, u32);
    /// Its legend (no entries for none).
    fn legend(&self) -> Legend;
    /// Draws the chart onto `area`.
    fn draw<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>>;
}

/// A legend: colour index and label of each entry, drawn as a strip beside the charts.
#[derive(Clone, Debug, Default, PartialEq)]
struct Legend {
    entries: Vec<(usize, String)>,
    /// Dots instead of line swatches (a scatter plot's legend).
    scatter: bool,
}

impl Legend {
    /// Pixels of the strip: the widest label plus its swatch; 0 without entries.
    fn width(&self) -> u32 {
        let font = ("sans-serif", LEGEND_FONT).into_font();
        self.entries
            .iter()
            .map(|(_, label)| {
                // The bundled font is registered before any size is asked for; should
                // it fail, an estimate of the label's width keeps the text inside.
                let width = font
                    .box_size(label)
                    .map_or(label.chars().count() as u32 * 7, |(w, _)| w);
                width + LEGEND_SWATCH + 8
            })
            .max()
            .unwrap_or(0)
    }

    /// Pixels from the strip's top to below its last entry.
    fn height(&self) -> u32 {
        LEGEND_TOP + self.entries.len() as u32 * LEGEND_ROW + 8
    }

    fn draw<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        for (row, (i, label)) in self.entries.iter().enumerate() {
            let color = PALETTE[i % PALETTE.len()];
            let y = (LEGEND_TOP + row as u32 * LEGEND_ROW) as i32;
            if self.scatter {
                area.draw(&Circle::new((14, y), 3, color.filled()))?;
            } else {
                area.draw(&PathElement::new(
                    vec![(6, y), (26, y)],
                    color.stroke_width(2),
                ))?;
            }
            let style = ("sans-serif", LEGEND_FONT)
                .into_font()
                .color(&BLACK)
                .pos(Pos::new(HPos::Left, VPos::Center));
            area.draw(&Text::new(label.clone(), (LEGEND_SWATCH as i32, y), style))?;
        }
        Ok(())
    }
}

/// `v` on a log10 axis or as it is; `None` where it cannot be drawn.
fn on_axis(log: bool, v: f64) -> Option<f64> {
    let v = if log {
        if v > 0.0 { v.log10() } else { f64::NAN }
    } else {
        v
    };
    v.is_finite().then_some(v)
}

impl Panel {
    /// `x` in the chart's coordinates, `None` where it is not drawn (a non-positive
    /// value on a log axis, or beyond `x_max`).
    fn view_x(&self, x: f64) -> Option<f64> {
        on_axis(self.log_x, x).filter(|_| self.x_max.is_none_or(|max| x <= max))
    }

    /// `y` in the chart's coordinates, `None` where it cannot be drawn.
    fn view_y(&self, y: f64) -> Option<f64> {
        on_axis(self.log_y, y)
    }
}

impl Cell for Panel {
    fn chart_size(&self) -> (u32, u32) {
        CHART_SIZE
    }
    /// The series that draw something, by colour index and label (none for a single
    /// line, whose title says what it is).
    fn legend(&self) -> Legend {
        let mut entries: Vec<(usize, String)> = self
            .series
            .iter()
            .enumerate()
            .filter(|(_, s)| {
                s.points
                    .iter()
                    .any(|&(x, y)| self.view_x(x).is_some() && self.view_y(y).is_some())
            })
            .map(|(i, s)| (i, s.label.clone()))
            .collect();
        if entries.len() < 2 {
            entries.clear();
        }
        Legend {
            entries,
            scatter: self.scatter,
        }
    }
    fn draw<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        draw_panel(area, self)
    }
}

/// Writes `cells` row-major in a `rows × cols` grid to `path`, PNG or SVG by its
/// extension. Legends sit beside the charts, never over their lines: when every cell
/// has the same legend, one strip right of the grid; else a strip right of every
/// chart, as wide as the widest legend, so that every chart of the grid has one size.
fn render<C: Cell>(
    path: &Path,
    rows: usize,
    cols: usize,
    cells: &[C],
) -> Result<(), ExperimentError> {
    register_font();
    let err = |e: String| ExperimentError::Plot {
        path: path.display().to_string(),
        message: e,
    };
    let legends: Vec<Legend> = cells.iter().map(Cell::legend).collect();
    let shared = legends.first().filter(|first| {
        legends.len() > 1 && !first.entries.is_empty() && legends[1..].iter().all(|l| l == *first)
    });
    let own_strip = match shared {
        Some(_) => 0,
        None => legends.iter().map(Legend::width).max().unwrap_or(0),
    };
    let cell = cells
        .iter()
        .zip(&legends)
        .map(|(c, legend)| {
            let (w, h) = c.chart_size();
            let legend_height = if shared.is_none() { legend.height() } else { 0 };
            (w + own_strip, h.max(legend_height))
        })
        .fold((1, 1), |(w, h), (cw, ch)| (w.max(cw), h.max(ch)));
    let grid = (cols as u32 * cell.0, rows as u32 * cell.1);
    let size = match shared {
        Some(legend) => (grid.0 + legend.width(), grid.1.max(legend.height())),
        None => grid,
    };
    fn draw_all<DB: DrawingBackend, C: Cell>(
        root: &DrawingArea<DB, Shift>,
        (rows, cols, grid_width, own_strip): (usize, usize, u32, u32),
        cells: &[C],
        (legends, shared): (&[Legend], Option<&Legend>),
    ) -> Result<(), String> {
        let text = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
        root.fill(&WHITE).map_err(text)?;
        let (grid_area, legend_area) = root.split_horizontally(grid_width);
        let areas = grid_area.split_evenly((rows, cols));
        for (area, (cell, legend)) in areas.iter().zip(cells.iter().zip(legends)) {
            let (chart, strip) = area.split_horizontally(area.dim_in_pixel().0 - own_strip);
            cell.draw(&chart).map_err(text)?;
            if shared.is_none() {
                legend.draw(&strip).map_err(text)?;
            }
        }
        if let Some(legend) = shared {
            legend.draw(&legend_area).map_err(text)?;
        }
        Ok(())
    }
    let layout = (rows, cols, grid.0, own_strip);
    let legends = (legends.as_slice(), shared);
    match path.extension().and_then(|e| e.to_str()) {
        Some("png") => {
            let root = BitMapBackend::new(path, size).into_drawing_area();
            draw_all(&root, layout, cells, legends).map_err(err)?;
            root.present().map_err(|e| err(e.to_string()))
        }
        Some("svg") => {
            let root = SVGBackend::new(path, size).into_drawing_area();
            draw_all(&root, layout, cells, legends).map_err(err)?;
            root.present().map_err(|e| err(e.to_string()))
        }
        _ => Err(err("plot files must end in .png or .svg".into())),
    }
}

/// Draws `panels` row-major in a `rows × cols` grid to `path` (PNG or SVG by extension),
/// each panel's legend beside it, or one legend for the figure where all are the same.
pub fn draw_grid(
    path: &Path,
    rows: usize,
    cols: usize,
    panels: &[Panel],
) -> Result<(), ExperimentError> {
    render(path, rows, cols, panels)
}

/// Short tick labels: integers without decimals, small/large values in e-notation.
fn format_tick(v: f64) -> String {
    let a = v.abs();
    if v == 0.0 {
        "0".into()
    } else if v.fract() == 0.0 && a < 1e6 {
        format!("{v:.0}")
    } else if !(1e-3..1e5).contains(&a) {
        format!("{v:.1e}")
    } else {
        let s = format!("{v:.4}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    panel: &Panel,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let transform = |y: f64| panel.view_y(y);
    let transform_x = |x: f64| panel.view_x(x);
    let lines: Vec<Vec<(f64, f64)>> = panel
        .series
        .iter()
        .map(|s| {
            s.points
                .iter()
                .filter_map(|&(x, y)| Some((transform_x(x)?, transform(y)?)))
                .collect()
        })
        .collect();
    let bands: Vec<Vec<(f64, f64, f64)>> = panel
        .series
        .iter()
        .map(|s| {
            s.band
                .iter()
                .filter_map(|&(x, lo, hi)| Some((transform_x(x)?, transform(lo)?, transform(hi)?)))
                .collect()
        })
        .collect();
    let band_points: Vec<(f64, f64)> = bands
        .iter()
        .flatten()
        .flat_map(|&(x, lo, hi)| [(x, lo), (x, hi)])
        .collect();
    let all = lines.iter().flatten().chain(band_points.iter());
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for &(x, y) in all {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if let Some(r) = panel.reference.and_then(transform) {
        y0 = y0.min(r);
        y1 = y1.max(r);
    }
    if !x0.is_finite() {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    let pad = if y1 > y0 {
        0.05 * (y1 - y0)
    } else {
        0.5 * y0.abs().max(1e-3)
    };
    let (y0, y1) = (y0 - pad, y1 + pad);
    let log_label = |log: bool, label: &str| {
        if log {
            format!("log10 {label}")
        } else {
            label.to_string()
        }
    };
    let y_label = log_label(panel.log_y, &panel.y_label);
    let x_label = log_label(panel.log_x, &panel.x_label);
    let mut chart = ChartBuilder::on(area)
        .caption(&panel.title, ("sans-serif", 16))
        .margin(8)
        // Room for half of the last x tick's label (six digits at 200,000 steps).
        .margin_right(24)
        .x_label_area_size(34)
        .y_label_area_size(58)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    chart
        .configure_mesh()
        .x_desc(&x_label)
        .y_desc(&y_label)
        .x_labels(5)
        .y_labels(5)
        .x_label_formatter(&|x| format_tick(*x))
        .y_label_formatter(&|y| format_tick(*y))
        .label_style(("sans-serif", 12))
        .draw()?;
    if let Some(r) = panel.reference.and_then(transform) {
        chart.draw_series(DashedLineSeries::new(
            vec![(x0, r), (x1, r)],
            6,
            4,
            BLACK.stroke_width(1),
        ))?;
    }
    for (i, band) in bands.iter().enumerate() {
        if band.len() > 1 {
            let color = PALETTE[i % PALETTE.len()];
            let outline: Vec<(f64, f64)> = band
                .iter()
                .map(|&(x, lo, _)| (x, lo))
                .chain(band.iter().rev().map(|&(x, _, hi)| (x, hi)))
                .collect();
            chart.draw_series(std::iter::once(Polygon::new(
                outline,
                color.mix(0.2).filled(),
            )))?;
        }
    }
    for (i, pts) in lines.into_iter().enumerate() {
        let color = PALETTE[i % PALETTE.len()];
        if pts.is_empty() {
            continue;
        }
        if panel.markers {
            chart.draw_series(pts.iter().map(|&p| Circle::new(p, 2, color.filled())))?;
        }
        if panel.scatter {
            chart.draw_series(
                pts.into_iter()
                    .map(|p| Circle::new(p, 1, color.mix(0.5).filled())),
            )?;
            continue;
        }
        chart.draw_series(LineSeries::new(pts, color.stroke_width(1)))?;
    }
    Ok(())
}

/// One heatmap of a grid: `values[row][col]`, row 0 at the bottom, spanning
/// `x_range` × `y_range`, coloured from white (the minimum) to dark blue (the maximum).
#[derive(Clone, Debug, Default)]
pub struct Heatmap {
    /// Caption above the chart.
    pub title: String,
    /// Label of the x axis.
    pub x_label: String,
    /// Label of the y axis.
    pub y_label: String,
    /// (first, last) x of the columns.
    pub x_range: (f64, f64),
    /// (first, last) y of the rows.
    pub y_range: (f64, f64),
    /// Cell values, rows × columns.
    pub values: Vec<Vec<f64>>,
}

impl Cell for Heatmap {
    fn chart_size(&self) -> (u32, u32) {
        (400, 280)
    }
    fn legend(&self) -> Legend {
        Legend::default()
    }
    fn draw<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        draw_heatmap(area, self)
    }
}

/// Draws `maps` row-major in a `rows × cols` grid to `path` (PNG or SVG by extension).
pub fn draw_heatmaps(
    path: &Path,
    rows: usize,
    cols: usize,
    maps: &[Heatmap],
) -> Result<(), ExperimentError> {
    render(path, rows, cols, maps)
}

fn draw_heatmap<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    map: &Heatmap,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let n_rows = map.values.len().max(1);
    let n_cols = map.values.first().map_or(1, |r| r.len().max(1));
    let (x0, x1) = map.x_range;
    let (y0, y1) = map.y_range;
    let dx = if n_cols > 1 {
        (x1 - x0) / (n_cols - 1) as f64
    } else {
        1.0
    };
    let dy = if n_rows > 1 {
        (y1 - y0) / (n_rows - 1) as f64
    } else {
        1.0
    };
    let mut chart = ChartBuilder::on(area)
        .caption(&map.title, ("sans-serif", 15))
        .margin(8)
        .x_label_area_size(30)
        .y_label_area_size(44)
        .build_cartesian_2d(x0 - dx / 2.0..x1 + dx / 2.0, y0 - dy / 2.0..y1 + dy / 2.0)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc(&map.x_label)
        .y_desc(&map.y_label)
        .x_labels(5)
        .y_labels(5)
        .x_label_formatter(&|x| format_tick(*x))
        .y_label_formatter(&|y| format_tick(*y))
        .label_style(("sans-serif", 11))
        .draw()?;
    let (lo, hi) = map
        .values
        .iter()
        .flatten()
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    let span = if hi > lo { hi - lo } else { 1.0 };
    chart.draw_series(map.values.iter().enumerate().flat_map(|(r, row)| {
        row.iter().enumerate().map(move |(c, &v)| {
            let t = if v.is_finite() {
                ((v - lo) / span).clamp(0.0, 1.0)
            } else {
                0.0
            };
            // White → dark blue.
            let mix = |white: f64, dark: f64| (white + (dark - white) * t).round() as u8;
            let color = RGBColor(mix(255.0, 8.0), mix(255.0, 48.0), mix(255.0, 107.0));
            let (x, y) = (x0 + c as f64 * dx, y0 + r as f64 * dy);
            Rectangle::new(
                [(x - dx / 2.0, y - dy / 2.0), (x + dx / 2.0, y + dy / 2.0)],
                color.filled(),
            )
        })
    }))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn svg_of(panel: Panel) -> String {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(format!("{}.svg", panel.title));
        draw_grid(&path, 1, 1, &[panel]).unwrap();
        std::fs::read_to_string(&path).unwrap()
    }

    fn series(label: &str, points: Vec<(f64, f64)>) -> Series {
        Series {
            label: label.into(),
            points,
            ..Default::default()
        }
    }

    #[test]
    fn an_empty_series_keeps_its_colour_slot_but_has_no_legend_entry() {
        let svg = svg_of(Panel {
            title: "slots".into(),
            series: vec![
                series("first-empty", vec![]),
                series("second", vec![(1.0, 1.0), (2.0, 2.0)]),
                series("third", vec![(1.0, 2.0), (2.0, 1.0)]),
            ],
            ..Default::default()
        });
        assert!(!svg.contains("first-empty"));
        assert!(svg.contains("second") && svg.contains("third"));
        // The second and third palette colours, not the first.
        assert!(svg.contains("#D62728") && svg.contains("#2CA02C"));
        assert!(!svg.contains("#1F77B4"));
    }

    #[test]
    fn log_x_labels_the_axis_and_drops_non_positive_x() {
        let svg = svg_of(Panel {
            title: "logx".into(),
            x_label: "evaluations".into(),
            log_x: true,
            series: vec![
                series("only-nonpositive", vec![(0.0, 1.0), (-1.0, 2.0)]),
                series("a", vec![(10.0, 1.0), (1000.0, 2.0)]),
            ],
            ..Default::default()
        });
        assert!(svg.contains("log10 evaluations"));
        // The first series has no point left: no legend (one series shown).
        assert!(!svg.contains("only-nonpositive") && !svg.contains(">a<"));
    }

    /// The largest x of the series' lines the SVG draws (coloured, one pixel wide: not
    /// the black axes, not the legend's two-pixel swatches), and the x where `label`'s
    /// text starts.
    fn line_right_edge_and_label_x(svg: &str, label: &str) -> (f64, f64) {
        let attribute = |element: &str, name: &str| -> String {
            let after = element.split(&format!("{name}=\"")).nth(1).unwrap();
            after.split('"').next().unwrap().to_string()
        };
        let mut right = f64::NEG_INFINITY;
        for line in svg.split("<polyline").skip(1) {
            if attribute(line, "stroke") == "#000000" || attribute(line, "stroke-width") != "1" {
                continue;
            }
            for point in attribute(line, "points").split_whitespace() {
                right = right.max(point.split(',').next().unwrap().parse::<f64>().unwrap());
            }
        }
        let text = svg
            .split("<text")
            .find(|t| {
                t.split('>')
                    .nth(1)
                    .is_some_and(|c| c.split('<').next().unwrap().trim() == label)
            })
            .unwrap_or_else(|| panic!("no legend text {label}"));
        (right, attribute(text, "x").parse().unwrap())
    }

    #[test]
    fn the_legend_sits_beside_the_chart_not_over_its_lines() {
        let svg = svg_of(Panel {
            title: "outside".into(),
            series: vec![
                series("rising", vec![(0.0, 0.0), (1.0, 1.0)]),
                series(
                    "a much longer label that would cover lines",
                    vec![(0.0, 1.0), (1.0, 0.0)],
                ),
            ],
            ..Default::default()
        });
        for label in ["rising", "a much longer label that would cover lines"] {
            let (right, x) = line_right_edge_and_label_x(&svg, label);
            assert!(
                x > right,
                "{label} starts at x = {x}, inside the lines (up to {right})"
            );
        }
        // The figure is widened by the legend, not the chart narrowed.
        let width: f64 = svg
            .split("width=\"")
            .nth(1)
            .unwrap()
            .split('"')
            .next()
            .unwrap()
            .parse()
            .unwrap();
        assert!(width > CHART_SIZE.0 as f64, "width {width}");
    }

    #[test]
    fn x_max_cuts_the_lines_and_a_series_beyond_it_has_no_legend_entry() {
        let panel = Panel {
            title: "zoom".into(),
            x_max: Some(10.0),
            series: vec![
                series("short", vec![(0.0, 0.0), (10.0, 1.0)]),
                series("long", vec![(0.0, 1.0), (5.0, 0.5), (100.0, 0.0)]),
                series("late", vec![(50.0, 0.0), (100.0, 1.0)]),
            ],
            ..Default::default()
        };
        let legend = panel.legend();
        let entries: Vec<&str> = legend.entries.iter().map(|(_, l)| l.as_str()).collect();
        assert_eq!(entries, ["short", "long"]);
        let svg = svg_of(panel);
        assert!(!svg.contains(">late<"));
        // The long series ends at the cut: its last point is drawn at the short one's.
        let (right_cut, _) = line_right_edge_and_label_x(&svg, "short");
        let uncut = svg_of(Panel {
            title: "zoom".into(),
            series: vec![
                series("short", vec![(0.0, 0.0), (10.0, 1.0)]),
                series("long", vec![(0.0, 1.0), (5.0, 0.5), (100.0, 0.0)]),
            ],
            ..Default::default()
        });
        let (right_uncut, _) = line_right_edge_and_label_x(&uncut, "short");
        assert!(
            (right_cut - right_uncut).abs() < 2.0,
            "{right_cut} vs {right_uncut}"
        );
    }

    #[test]
    fn panels_with_the_same_legend_share_one_and_others_keep_their_own() {
        let panel = |title: &str, labels: &[&str]| Panel {
            title: title.into(),
            series: labels
                .iter()
                .map(|l| series(l, vec![(0.0, 0.0), (1.0, 1.0)]))
                .collect(),
            ..Default::default()
        };
        let dir = tempfile::tempdir().unwrap();
        let count = |panels: &[Panel], label: &str| {
            let path = dir.path().join("grid.svg");
            draw_grid(&path, 1, panels.len(), panels).unwrap();
            let svg = std::fs::read_to_string(&path).unwrap();
            svg.split("<text")
                .filter(|t| t.contains(&format!("\n{label}\n")))
                .count()
        };
        let same = [panel("a", &["SAC", "TD3"]), panel("b", &["SAC", "TD3"])];
        assert_eq!(count(&same, "SAC"), 1);
        let different = [panel("a", &["SAC", "TD3"]), panel("b", &["SAC", "TQC"])];
        assert_eq!(count(&different, "SAC"), 2);
    }

    #[test]
    fn a_single_seed_is_one_seed() {
        assert_eq!(seed_count_label("IDAC", 1), "IDAC (1 seed)");
        assert_eq!(seed_count_label("SAC", 2), "SAC (2 seeds)");
    }
}
