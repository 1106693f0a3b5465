//! Shared figure code: grids of line-chart panels written as PNG and SVG.
//!
//! Text is drawn with the bundled DejaVu Sans font (see `assets/`), so plots need no
//! system fonts.

use std::path::Path;
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;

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
    /// Where the legend goes.
    pub legend: LegendCorner,
}

/// The legend's place in a panel.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum LegendCorner {
    /// Middle of the right edge.
    #[default]
    MiddleRight,
    /// Upper right corner.
    UpperRight,
    /// Lower right corner.
    LowerRight,
}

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
    /// Pixels per chart.
    const SIZE: (u32, u32);
    /// Draws the chart onto its area of the figure.
    fn draw<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>>;
}

impl Cell for Panel {
    const SIZE: (u32, u32) = (360, 260);
    fn draw<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        draw_panel(area, self)
    }
}

/// Writes `cells` row-major in a `rows × cols` grid to `path`, PNG or SVG by its
/// extension.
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
    let size = (cols as u32 * C::SIZE.0, rows as u32 * C::SIZE.1);
    fn draw_all<DB: DrawingBackend, C: Cell>(
        root: &DrawingArea<DB, Shift>,
        rows: usize,
        cols: usize,
        cells: &[C],
    ) -> Result<(), String> {
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        for (area, cell) in root.split_evenly((rows, cols)).iter().zip(cells) {
            cell.draw(area).map_err(|e| e.to_string())?;
        }
        Ok(())
    }
    match path.extension().and_then(|e| e.to_str()) {
        Some("png") => {
            let root = BitMapBackend::new(path, size).into_drawing_area();
            draw_all(&root, rows, cols, cells).map_err(err)?;
            root.present().map_err(|e| err(e.to_string()))
        }
        Some("svg") => {
            let root = SVGBackend::new(path, size).into_drawing_area();
            draw_all(&root, rows, cols, cells).map_err(err)?;
            root.present().map_err(|e| err(e.to_string()))
        }
        _ => Err(err("plot files must end in .png or .svg".into())),
    }
}

/// Draws `panels` row-major in a `rows × cols` grid to `path` (PNG or SVG by extension).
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
    let log_or_not = |log: bool, v: f64| {
        let v = if log {
            if v > 0.0 { v.log10() } else { f64::NAN }
        } else {
            v
        };
        v.is_finite().then_some(v)
    };
    let transform = |y: f64| log_or_not(panel.log_y, y);
    let transform_x = |x: f64| log_or_not(panel.log_x, x);
    let lines: Vec<(String, Vec<(f64, f64)>)> = panel
        .series
        .iter()
        .map(|s| {
            let pts = s
                .points
                .iter()
                .filter_map(|&(x, y)| Some((transform_x(x)?, transform(y)?)))
                .collect();
            (s.label.clone(), pts)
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
    let all = lines
        .iter()
        .flat_map(|(_, p)| p.iter())
        .chain(band_points.iter());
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
        .caption(&panel.title, ("sans-serif", 15))
        .margin(8)
        // Room for half of the last x tick's label (six digits at 200,000 steps).
        .margin_right(24)
        .x_label_area_size(30)
        .y_label_area_size(52)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    chart
        .configure_mesh()
        .x_desc(&x_label)
        .y_desc(&y_label)
        .x_labels(5)
        .y_labels(5)
        .x_label_formatter(&|x| format_tick(*x))
        .y_label_formatter(&|y| format_tick(*y))
        .label_style(("sans-serif", 11))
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
    let shown = lines.iter().filter(|(_, pts)| !pts.is_empty()).count();
    for (i, (label, pts)) in lines.into_iter().enumerate() {
        let color = PALETTE[i % PALETTE.len()];
        if pts.is_empty() {
            continue;
        }
        if panel.markers {
            chart.draw_series(pts.iter().map(|&p| Circle::new(p, 2, color.filled())))?;
        }
        if panel.scatter {
            chart
                .draw_series(
                    pts.into_iter()
                        .map(|p| Circle::new(p, 1, color.mix(0.5).filled())),
                )?
                .label(label)
                .legend(move |(x, y)| Circle::new((x + 7, y), 3, color.filled()));
            continue;
        }
        chart
            .draw_series(LineSeries::new(pts, color.stroke_width(1)))?
            .label(label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 14, y)], color.stroke_width(2))
            });
    }
    if shown > 1 {
        let position = match panel.legend {
            LegendCorner::MiddleRight => SeriesLabelPosition::MiddleRight,
            LegendCorner::UpperRight => SeriesLabelPosition::UpperRight,
            LegendCorner::LowerRight => SeriesLabelPosition::LowerRight,
        };
        chart
            .configure_series_labels()
            .position(position)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK.mix(0.3))
            .label_font(("sans-serif", 11))
            .draw()?;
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
    const SIZE: (u32, u32) = (400, 280);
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
}
