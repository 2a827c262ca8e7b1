//! Line charts for reports: metric curves of the self-training run (AP per stage or per
//! iteration, losses, success rates) against dashed reference lines such as a baseline's
//! AP. Drawn with [`plotters`], text in DejaVu Sans (an ASCII subset embedded in the crate,
//! `agent/assets/fonts`), to pixels ([`LineChart::render`]) or to SVG
//! ([`LineChart::render_svg`]).
//!
//! ```
//! use odip_agent::plot::{LineChart, RefLine, Series, palette};
//! let mut chart = LineChart::new("AP50 per stage");
//! chart.x_label = "stage".into();
//! chart.y_label = "AP50".into();
//! chart.series.push(Series::new("few-shot", vec![(0.0, 0.21), (1.0, 0.35), (2.0, 0.41)], palette(0)));
//! chart.refs.push(RefLine::new("baseline", 0.30, [120, 120, 120]));
//! let img = chart.render();
//! assert_eq!((img.width, img.height), (720, 480));
//! assert!(chart.render_svg().contains("AP50 per stage"));
//! ```

use std::ops::Range;
use std::path::Path;
use std::sync::OnceLock;

use odip_env::image::RgbImage;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use plotters::style::FontStyle;

use crate::{AgentError, Result};

/// One curve: `points` are `(x, y)` pairs drawn in order; non-finite ones (and values
/// beyond ±1e100, which no metric reaches) are skipped: the line joins their neighbours.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
    pub color: [u8; 3],
}

impl Series {
    pub fn new(name: impl Into<String>, points: Vec<(f64, f64)>, color: [u8; 3]) -> Self {
        Series { name: name.into(), points, color }
    }
}

/// A horizontal dashed line across the plot at height `y` (a baseline, a target).
#[derive(Clone, Debug, PartialEq)]
pub struct RefLine {
    pub name: String,
    pub y: f64,
    pub color: [u8; 3],
}

impl RefLine {
    pub fn new(name: impl Into<String>, y: f64, color: [u8; 3]) -> Self {
        RefLine { name: name.into(), y, color }
    }
}

/// A line chart, drawn by [`LineChart::render`] (pixels) or [`LineChart::render_svg`].
#[derive(Clone, Debug, PartialEq)]
pub struct LineChart {
    /// Drawn centred on top; may be empty.
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub series: Vec<Series>,
    pub refs: Vec<RefLine>,
    /// Fixed y axis `(min, max)`; `None` (or an unusable range) fits the data and reference
    /// lines with round ends. Parts of lines outside the range are clipped.
    pub y_range: Option<(f64, f64)>,
    /// A log-2 x axis: points are placed by log2(x) (those with x <= 0 are skipped) and
    /// ticks labelled in x (8, 16, 32, ...), e.g. for counts of categories.
    pub x_log2: bool,
    /// Image size in pixels.
    pub width: u32,
    pub height: u32,
}

/// A colour from a fixed palette of 8 distinct hues (cycling), for series.
pub fn palette(i: usize) -> [u8; 3] {
    const COLORS: [[u8; 3]; 8] = [
        [31, 119, 180],  // blue
        [255, 127, 14],  // orange
        [44, 160, 44],   // green
        [214, 39, 40],   // red
        [148, 103, 189], // purple
        [140, 86, 75],   // brown
        [227, 119, 194], // pink
        [23, 190, 207],  // cyan
    ];
    COLORS[i % COLORS.len()]
}

const BACKGROUND: [u8; 3] = [255, 255, 255];
const TEXT: RGBColor = RGBColor(30, 30, 30);
const AXIS: RGBColor = RGBColor(60, 60, 60);
const GRID: RGBColor = RGBColor(228, 228, 228);
const LEGEND_BORDER: RGBColor = RGBColor(190, 190, 190);
/// The family name the embedded font is registered under.
const FONT: &str = "sans-serif";
/// DejaVu Sans, subset to printable ASCII and a few symbols (° ± ² · × – — − ≤ ≥ → …) with
/// fontTools' `pyftsubset`; licence in `agent/assets/fonts/LICENSE`.
const FONT_BYTES: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans-subset.ttf");
/// Font sizes in pixels at text scale 1.
const TITLE_PX: u32 = 21;
const LABEL_PX: u32 = 16;
/// Length of a legend swatch in pixels at scale 1.
const SWATCH: i32 = 24;
/// Smallest image that gets a plot (below it: the background, and the title if it fits).
const MIN_PLOT: (u32, u32) = (160, 100);
/// Values beyond this are treated as missing (no metric reaches them; plotting them would
/// overflow the coordinate arithmetic).
const HUGE: f64 = 1e100;

/// Registers the embedded font with plotters once per process; false if it would not load.
fn font_ready() -> bool {
    static READY: OnceLock<bool> = OnceLock::new();
    *READY.get_or_init(|| plotters::style::register_font(FONT, FontStyle::Normal, FONT_BYTES).is_ok())
}

/// Where [`LineChart::draw`] put the plot area and the legend, in pixels: what the tests
/// check the drawn pixels against (nothing else reads it).
#[derive(Clone, Debug)]
#[cfg_attr(not(test), allow(dead_code))]
struct Placed {
    /// Plot area columns and rows (half-open).
    x: Range<i32>,
    y: Range<i32>,
    /// The legend's left edge, when there is one.
    legend_x: Option<i32>,
    y_axis: Axis,
}

/// An axis range with its tick positions.
#[derive(Clone, Debug)]
struct Axis {
    lo: f64,
    hi: f64,
    ticks: Vec<f64>,
    step: f64,
}

impl LineChart {
    /// An empty 720×480 chart titled `title`.
    pub fn new(title: impl Into<String>) -> Self {
        LineChart {
            title: title.into(),
            x_label: String::new(),
            y_label: String::new(),
            series: Vec::new(),
            refs: Vec::new(),
            y_range: None,
            x_log2: false,
            width: 720,
            height: 480,
        }
    }

    /// Adds a series coloured from [`palette`] by its index.
    pub fn add_series(&mut self, name: impl Into<String>, points: Vec<(f64, f64)>) -> &mut Self {
        let color = palette(self.series.len());
        self.series.push(Series::new(name, points, color));
        self
    }

    /// Adds a dashed reference line.
    pub fn add_ref(&mut self, name: impl Into<String>, y: f64, color: [u8; 3]) -> &mut Self {
        self.refs.push(RefLine::new(name, y, color));
        self
    }

    /// The chart as pixels: white background, grid, ticks and labels, reference lines,
    /// series (2 px lines with round markers) and a legend to the right of the plot. Text,
    /// lines and markers are twice as big in images of at least 1400×900.
    pub fn render(&self) -> RgbImage {
        self.render_placed().0
    }

    /// The chart as an SVG document (text as `<text>` in the `sans-serif` family).
    pub fn render_svg(&self) -> String {
        let mut svg = String::new();
        if self.width > 0 && self.height > 0 {
            let root = SVGBackend::with_string(&mut svg, (self.width, self.height)).into_drawing_area();
            // Only the backend can fail here, and writing into a String does not.
            let _ = self.draw(&root);
            let _ = root.present();
        }
        svg
    }

    /// Writes [`render_svg`](Self::render_svg) to `path`.
    pub fn save_svg(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        std::fs::write(path, self.render_svg()).map_err(|e| AgentError::Io(format!("{}: {e}", path.display())))
    }

    fn render_placed(&self) -> (RgbImage, Option<Placed>) {
        let mut img = RgbImage::filled(self.width, self.height, BACKGROUND);
        if self.width == 0 || self.height == 0 {
            return (img, None);
        }
        let placed = {
            let root = BitMapBackend::with_buffer(&mut img.data, (self.width, self.height)).into_drawing_area();
            // The bitmap backend fails only on a buffer of the wrong size, which this is not.
            let placed = self.draw(&root).ok().flatten();
            let _ = root.present();
            placed
        };
        (img, placed)
    }

    /// Text scale: 1, or 2 for big images.
    fn scale(&self) -> u32 {
        if self.width >= 1400 && self.height >= 900 {
            2
        } else {
            1
        }
    }

    /// Legend rows: name, colour, whether the swatch is dashed.
    fn legend_entries(&self) -> Vec<(&str, [u8; 3], bool)> {
        let series = self.series.iter().map(|s| (s.name.as_str(), s.color, false));
        series.chain(self.refs.iter().map(|r| (r.name.as_str(), r.color, true))).collect()
    }

    /// The axes: x over the data, y fixed or fitted to data and reference lines.
    /// A series' points as placed on the plot: drawable, x in log2 on a log axis.
    fn placed_points(&self, s: &Series) -> Vec<(f64, f64)> {
        if self.x_log2 {
            drawable(&s.points).filter(|p| p.0 > 0.0).map(|(x, y)| (x.log2(), y)).collect()
        } else {
            drawable(&s.points).collect()
        }
    }

    fn axes(&self, x_target: usize, y_target: usize) -> (Axis, Axis) {
        let placed: Vec<(f64, f64)> = self.series.iter().flat_map(|s| self.placed_points(s)).collect();
        let xs = placed.iter().map(|p| p.0);
        let ys = placed.iter().map(|p| p.1);
        let ys = ys.chain(self.refs.iter().map(|r| r.y).filter(|y| y.is_finite() && y.abs() <= HUGE));
        let (x_lo, x_hi) = min_max(xs).unwrap_or((0.0, 1.0));
        // An unusable fixed range (reversed, empty, not finite) falls back to fitting the data.
        let fixed_y = self.y_range.filter(|&(lo, hi)| lo.is_finite() && hi.is_finite() && lo < hi && hi - lo <= HUGE);
        let (y_lo, y_hi) = fixed_y.or_else(|| min_max(ys)).unwrap_or((0.0, 1.0));
        let mut x = axis(x_lo, x_hi, x_target, true);
        // Whole-number x (stages, iterations) gets whole-number ticks.
        let whole = placed.iter().all(|p| p.0.fract() == 0.0);
        if whole && x.step < 1.0 {
            let (lo, hi) = (x.lo.floor(), x.hi.ceil());
            let ticks = (0..=(hi - lo) as usize).map(|k| lo + k as f64).collect();
            x = Axis { lo, hi, ticks, step: 1.0 };
        }
        (x, axis(y_lo, y_hi, y_target, fixed_y.is_none()))
    }

    /// Draws the chart on `root`; the plot's placement, or `None` if the area is too small
    /// for a plot.
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> std::result::Result<Option<Placed>, DrawingAreaErrorKind<DB::ErrorType>> {
        let fonts = font_ready();
        let [r, g, b] = BACKGROUND;
        root.fill(&RGBColor(r, g, b))?;
        let (w, h) = root.dim_in_pixel();
        let s = self.scale();
        let si = s as i32;
        let label_font = (FONT, LABEL_PX * s).into_font().color(&TEXT);
        let title_font = (FONT, TITLE_PX * s).into_font().color(&TEXT);
        if w < MIN_PLOT.0 || h < MIN_PLOT.1 || !fonts {
            if fonts && !self.title.is_empty() && h >= 2 * TITLE_PX * s {
                let title = fit_text(root, &self.title, &title_font, w.saturating_sub(8));
                root.draw(&Text::new(title, (4, 4), title_font))?;
            }
            return Ok(None);
        }

        // Legend to the right, at most two fifths of the width.
        let entries = self.legend_entries();
        let pad = 8 * si;
        let legend_w = if entries.is_empty() {
            0
        } else {
            let names = entries.iter().map(|e| text_w(root, e.0, &label_font)).max().unwrap_or(0);
            // border inset, swatch, gaps, names, gap, border, margin (as drawn below)
            (4 * si + (SWATCH + 12) * si + names + 2 + 6 * si + pad).min(w as i32 * 2 / 5)
        };
        let (chart_area, legend_area) = root.split_horizontally(w as i32 - legend_w);
        let plot_w = w as i32 - legend_w;
        let x_label_h = if self.x_label.is_empty() { 0 } else { (LABEL_PX * s) as i32 + pad };
        let y_label_w = if self.y_label.is_empty() { 0 } else { (LABEL_PX * s) as i32 + pad };
        let title_h = if self.title.is_empty() { 0 } else { (TITLE_PX * s) as i32 + pad };
        let plot_h = h as i32 - title_h - x_label_h - 2 * pad;
        let (x_axis, y_axis) = self.axes(((plot_w / (70 * si)) as usize).clamp(2, 10), ((plot_h / (40 * si)) as usize).clamp(2, 10));
        let y_tick_w = y_axis.ticks.iter().map(|&v| text_w(root, &tick_label(v, y_axis.step), &label_font)).max().unwrap_or(0);

        let mut builder = ChartBuilder::on(&chart_area);
        builder
            .margin(pad as u32)
            .margin_right((pad + text_w(root, "0000", &label_font) / 2) as u32)
            .x_label_area_size(((LABEL_PX * s) as i32 + 6 * si + x_label_h) as u32)
            .y_label_area_size((y_tick_w + 8 * si + y_label_w) as u32);
        // The title is centred over the whole image (plot and legend), above the plot.
        if !self.title.is_empty() {
            builder.margin_top((pad + title_h) as u32);
            let title = fit_text(root, &self.title, &title_font, w.saturating_sub(2 * pad as u32));
            root.draw(&Text::new(title, (w as i32 / 2, pad), title_font.pos(Pos::new(HPos::Center, VPos::Top))))?;
        }
        let mut chart = builder.build_cartesian_2d(x_axis.lo..x_axis.hi, y_axis.lo..y_axis.hi)?;
        let (x_step, y_step) = (x_axis.step, y_axis.step);
        // plotters places the ticks (about as many as the axis asks for, at 1-2-5 steps);
        // labels get the decimals of the axis' step, less trailing zeros
        let log2 = self.x_log2;
        let x_fmt = move |v: &f64| {
            if log2 {
                trim_zeros(tick_label(v.exp2(), if v.fract() == 0.0 { 1.0 } else { x_step }))
            } else {
                trim_zeros(tick_label(*v, x_step))
            }
        };
        let y_fmt = move |v: &f64| trim_zeros(tick_label(*v, y_step));
        chart
            .configure_mesh()
            .x_labels(x_axis.ticks.len())
            .y_labels(y_axis.ticks.len())
            .bold_line_style(GRID.stroke_width(1))
            .light_line_style(TRANSPARENT)
            .axis_style(AXIS.stroke_width(si as u32))
            .x_label_formatter(&x_fmt)
            .y_label_formatter(&y_fmt)
            .x_desc(self.x_label.as_str())
            .y_desc(self.y_label.as_str())
            .label_style(label_font.clone())
            .axis_desc_style(label_font.clone())
            .draw()?;

        let lw = 2 * s;
        let (xr, yr) = (x_axis.lo..=x_axis.hi, y_axis.lo..=y_axis.hi);
        for rl in self.refs.iter().filter(|rl| yr.contains(&rl.y)) {
            let style = rgb(rl.color).stroke_width(lw);
            chart.draw_series(DashedLineSeries::new(vec![(x_axis.lo, rl.y), (x_axis.hi, rl.y)], 8 * si, 5 * si, style))?;
        }
        let clip = (x_axis.lo, y_axis.lo, x_axis.hi, y_axis.hi);
        for sr in &self.series {
            let pts = self.placed_points(sr);
            let style = rgb(sr.color).stroke_width(lw);
            let segments = pts.windows(2).filter_map(|p| clip_segment(p[0], p[1], clip));
            chart.draw_series(segments.map(|(a, b)| PathElement::new(vec![a, b], style)))?;
            let inside = pts.iter().filter(|(x, y)| xr.contains(x) && yr.contains(y));
            chart.draw_series(inside.map(|&p| Circle::new(p, 3 * si, rgb(sr.color).filled())))?;
        }
        let (px, py) = chart.plotting_area().get_pixel_range();

        // The legend, from the plot's top down; when not all entries fit, the last row says
        // how many are missing.
        let mut legend_x = None;
        if legend_w > 0 {
            let row = (LABEL_PX * s) as i32 + 7 * si;
            let (x0, y0) = (4 * si, py.start);
            let x1 = legend_w - pad;
            let fit = ((py.end - y0 - 6 * si) / row).max(0) as usize;
            let shown = entries.len().min(fit);
            if shown > 0 && x1 > x0 + (SWATCH + 12) * si {
                legend_x = Some(plot_w + x0);
                let y1 = y0 + shown as i32 * row + 6 * si;
                legend_area.draw(&Rectangle::new([(x0, y0), (x1, y1)], LEGEND_BORDER.stroke_width(1)))?;
                let listed = if shown < entries.len() { shown - 1 } else { shown };
                let name_x = x0 + (SWATCH + 12) * si;
                let name_w = (x1 - 6 * si - name_x).max(0) as u32;
                for (i, &(name, color, dashed)) in entries.iter().take(listed).enumerate() {
                    let cy = y0 + 6 * si + i as i32 * row + row / 2 - 3 * si;
                    let (sx0, sx1) = (x0 + 6 * si, x0 + (6 + SWATCH) * si);
                    let style = rgb(color).stroke_width(lw);
                    if dashed {
                        let dash = SWATCH * si / 3;
                        legend_area.draw(&PathElement::new(vec![(sx0, cy), (sx0 + dash, cy)], style))?;
                        legend_area.draw(&PathElement::new(vec![(sx1 - dash, cy), (sx1, cy)], style))?;
                    } else {
                        legend_area.draw(&PathElement::new(vec![(sx0, cy), (sx1, cy)], style))?;
                        legend_area.draw(&Circle::new(((sx0 + sx1) / 2, cy), 3 * si, rgb(color).filled()))?;
                    }
                    let text = fit_text(root, name, &label_font, name_w);
                    legend_area.draw(&Text::new(text, (name_x, cy), label_font.pos(Pos::new(HPos::Left, VPos::Center))))?;
                }
                if listed < entries.len() {
                    let more = format!("+{} more", entries.len() - listed);
                    let cy = y0 + 6 * si + listed as i32 * row + row / 2 - 3 * si;
                    legend_area.draw(&Text::new(more, (x0 + 6 * si, cy), label_font.pos(Pos::new(HPos::Left, VPos::Center))))?;
                }
            }
        }
        Ok(Some(Placed { x: px, y: py, legend_x, y_axis }))
    }
}

fn rgb([r, g, b]: [u8; 3]) -> RGBColor {
    RGBColor(r, g, b)
}

/// Width of `text` in pixels in `font` (0 if it cannot be laid out).
fn text_w<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, text: &str, font: &TextStyle) -> i32 {
    root.estimate_text_size(text, font).map_or(0, |(w, _)| w as i32)
}

/// `text`, cut and ended with "…" where it is wider than `max_w` pixels.
fn fit_text<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, text: &str, font: &TextStyle, max_w: u32) -> String {
    if text_w(root, text, font) <= max_w as i32 {
        return text.to_string();
    }
    let chars: Vec<char> = text.chars().collect();
    (0..chars.len()).rev().map(|n| chars[..n].iter().collect::<String>() + "…").find(|t| text_w(root, t, font) <= max_w as i32).unwrap_or_default()
}

/// The points of a series that can be drawn (finite and not absurdly large).
fn drawable(points: &[(f64, f64)]) -> impl Iterator<Item = (f64, f64)> + '_ {
    points.iter().copied().filter(|(x, y)| x.is_finite() && y.is_finite() && x.abs() <= HUGE && y.abs() <= HUGE)
}

fn min_max(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    values.fold(None, |acc, v| match acc {
        None => Some((v, v)),
        Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
    })
}

/// A round tick step giving about `target` intervals over `span`: 1, 2, 2.5 or 5 times a power of ten.
fn nice_step(span: f64, target: usize) -> f64 {
    let raw = span / target.max(1) as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let r = raw / mag;
    let m = if r <= 1.0 {
        1.0
    } else if r <= 2.0 {
        2.0
    } else if r <= 2.5 {
        2.5
    } else if r <= 5.0 {
        5.0
    } else {
        10.0
    };
    m * mag
}

/// The axis over `[lo, hi]` with about `target` tick intervals; `round_ends` widens the
/// range to whole steps. A degenerate range is widened around its value.
fn axis(lo: f64, hi: f64, target: usize, round_ends: bool) -> Axis {
    let (mut lo, mut hi) = (lo, hi);
    if hi - lo <= f64::EPSILON * lo.abs().max(hi.abs()) * 16.0 {
        let d = if lo == 0.0 { 1.0 } else { lo.abs() * 0.1 };
        (lo, hi) = (lo - d, hi + d);
    }
    let step = nice_step(hi - lo, target);
    if !step.is_finite() || step <= 0.0 {
        return Axis { lo, hi, ticks: Vec::new(), step: 1.0 };
    }
    if round_ends {
        (lo, hi) = ((lo / step + 1e-9).floor() * step, (hi / step - 1e-9).ceil() * step);
    }
    let first = (lo / step - 1e-9).ceil();
    let ticks =
        (0..=100).map(|k| (first + k as f64) * step).take_while(|&v| v <= hi + step * 1e-9).map(|v| if v.abs() < step * 1e-9 { 0.0 } else { v }).collect();
    Axis { lo, hi, ticks, step }
}

/// A tick label with just enough decimals for `step`.
fn tick_label(v: f64, step: f64) -> String {
    let decimals = (0..=12).find(|&d| {
        let scaled = step * 10f64.powi(d);
        (scaled - scaled.round()).abs() < 1e-6 * scaled.abs().max(1.0)
    });
    match decimals {
        Some(d) if d <= 6 && v.abs() < 1e7 => format!("{v:.*}", d as usize),
        _ => format!("{v:.3e}"),
    }
}

/// `label` without trailing zeros after a decimal point ("0.50" -> "0.5", "2.0" -> "2").
fn trim_zeros(label: String) -> String {
    if !label.contains('.') || label.contains('e') {
        return label;
    }
    label.trim_end_matches('0').trim_end_matches('.').to_string()
}

/// Liang–Barsky: the part of segment `a`–`b` inside `(x0, y0, x1, y1)`.
fn clip_segment(a: (f64, f64), b: (f64, f64), (x0, y0, x1, y1): (f64, f64, f64, f64)) -> Option<((f64, f64), (f64, f64))> {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (p, q) in [(-dx, a.0 - x0), (dx, x1 - a.0), (-dy, a.1 - y0), (dy, y1 - a.1)] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let t = q / p;
            if p < 0.0 {
                t0 = t0.max(t);
            } else {
                t1 = t1.min(t);
            }
        }
    }
    if t0 > t1 {
        return None;
    }
    let (p, q) = ((a.0 + t0 * dx, a.1 + t0 * dy), (a.0 + t1 * dx, a.1 + t1 * dy));
    [p.0, p.1, q.0, q.1].iter().all(|v| v.is_finite()).then_some((p, q))
}

#[cfg(test)]
mod tests {
    use super::*;

    const RED: [u8; 3] = [220, 20, 20];
    const REF: [u8; 3] = [10, 200, 90];

    /// Pixels of colour `rgb` inside the plot area.
    fn pixels_of(img: &RgbImage, f: &Placed, rgb: [u8; 3]) -> Vec<(i32, i32)> {
        let mut out = Vec::new();
        for y in f.y.clone() {
            for x in f.x.clone() {
                if img.get(x as u32, y as u32) == rgb {
                    out.push((x, y));
                }
            }
        }
        out
    }

    fn count(img: &RgbImage, rgb: [u8; 3]) -> usize {
        (0..img.height).flat_map(|y| (0..img.width).map(move |x| (x, y))).filter(|&(x, y)| img.get(x, y) == rgb).count()
    }

    fn chart_with(series: Vec<Series>, refs: Vec<RefLine>) -> LineChart {
        let mut c = LineChart::new("test chart");
        c.x_label = "stage".into();
        c.y_label = "AP".into();
        c.series = series;
        c.refs = refs;
        c
    }

    /// Pixel row of data `y` in the plot area.
    fn row_of(f: &Placed, y: f64) -> f64 {
        f.y.end as f64 - 1.0 - (y - f.y_axis.lo) / (f.y_axis.hi - f.y_axis.lo) * (f.y.end - f.y.start - 1) as f64
    }

    #[test]
    fn the_font_loads_and_text_is_drawn() {
        assert!(font_ready(), "the embedded font did not load");
        // Title text: dark pixels above the plot area, where nothing else is drawn.
        let chart = chart_with(vec![Series::new("s", vec![(0.0, 0.1), (1.0, 0.2)], RED)], vec![]);
        let (img, f) = chart.render_placed();
        let f = f.expect("a 720x480 chart has a plot");
        let dark = (0..f.y.start as u32).flat_map(|y| (0..img.width).map(move |x| (x, y))).filter(|&(x, y)| img.get(x, y)[0] < 120).count();
        assert!(dark > 40, "no title text drawn ({dark} dark pixels)");
    }

    #[test]
    fn rising_series_is_higher_on_the_right() {
        let pts = (0..=10).map(|i| (f64::from(i), f64::from(i) * 0.05 + 0.1)).collect();
        let chart = chart_with(vec![Series::new("rising", pts, RED)], vec![]);
        let (img, f) = chart.render_placed();
        assert_eq!((img.width, img.height), (720, 480));
        let f = f.unwrap();
        let px = pixels_of(&img, &f, RED);
        assert!(px.len() > 300, "line barely drawn: {} px", px.len());
        let (xmin, xmax) = (px.iter().map(|p| p.0).min().unwrap(), px.iter().map(|p| p.0).max().unwrap());
        let span = xmax - xmin;
        assert!(span > (f.x.end - f.x.start) / 2, "line should span most of the plot");
        let mean_y = |sel: &dyn Fn(i32) -> bool| {
            let ys: Vec<f64> = px.iter().filter(|p| sel(p.0)).map(|p| f64::from(p.1)).collect();
            ys.iter().sum::<f64>() / ys.len() as f64
        };
        let left = mean_y(&|x| x < xmin + span / 4);
        let right = mean_y(&|x| x > xmax - span / 4);
        assert!(right + 100.0 < left, "rising line: mean row left {left}, right {right}");
        // The line's rows stay between its end points' rows, as the axis maps them.
        let (y0, y1) = (row_of(&f, 0.1), row_of(&f, 0.6));
        assert!(px.iter().all(|p| f64::from(p.1) >= y1 - 5.0 && f64::from(p.1) <= y0 + 5.0), "rows {y1}..{y0}");
    }

    #[test]
    fn ref_line_is_drawn_at_its_row() {
        let pts = vec![(0.0, 0.2), (5.0, 0.8)];
        let mut chart = chart_with(vec![Series::new("s", pts, RED)], vec![RefLine::new("baseline", 0.25, REF)]);
        chart.y_range = Some((0.0, 1.0));
        let (img, f) = chart.render_placed();
        let f = f.unwrap();
        assert_eq!((f.y_axis.lo, f.y_axis.hi), (0.0, 1.0), "a fixed range is kept");
        let px = pixels_of(&img, &f, REF);
        let rows: Vec<i32> = px.iter().map(|p| p.1).collect();
        let (lo, hi) = (*rows.iter().min().unwrap(), *rows.iter().max().unwrap());
        let expected = row_of(&f, 0.25);
        assert!(hi - lo <= 3 && (f64::from(lo) - expected).abs() <= 3.0, "ref rows {lo}..{hi}, expected about {expected}");
        let on_row = px.iter().filter(|p| p.1 == lo).count() as i32;
        let width = f.x.end - f.x.start;
        assert!(on_row > width * 4 / 10, "dashed line too sparse: {on_row}");
        assert!(on_row < width - 10, "line should be dashed");
        // The legend lists it, outside the plot area.
        let lx = f.legend_x.unwrap() as u32;
        assert!(lx >= f.x.end as u32);
        let in_legend = (0..img.height).any(|y| (lx..img.width).any(|x| img.get(x, y) == REF));
        assert!(in_legend);
    }

    #[test]
    fn automatic_range_covers_data_and_refs_with_round_ticks() {
        let chart = chart_with(vec![Series::new("s", vec![(1.0, 0.13), (4.0, 0.58)], RED)], vec![RefLine::new("r", 0.71, REF)]);
        let (x, y) = chart.axes(6, 8);
        assert!(y.lo <= 0.13 && y.hi >= 0.71, "{y:?}");
        assert!(x.lo <= 1.0 && x.hi >= 4.0, "{x:?}");
        for a in [&x, &y] {
            assert!(a.ticks.len() >= 3, "{a:?}");
            let mantissa = a.step / 10f64.powf(a.step.log10().floor());
            assert!([1.0, 2.0, 2.5, 5.0].iter().any(|m| (m - mantissa).abs() < 1e-9), "step {}", a.step);
            for t in &a.ticks {
                assert!((t / a.step - (t / a.step).round()).abs() < 1e-6, "tick {t} not a step multiple");
            }
        }
        let stages = chart_with(vec![Series::new("s", vec![(1.0, 0.2), (2.0, 0.3)], RED)], vec![]);
        let (x, _) = stages.axes(8, 8);
        assert_eq!((x.step, x.ticks.clone()), (1.0, vec![1.0, 2.0]), "whole-number x gets whole ticks");
        assert_eq!(tick_label(0.2, 0.1), "0.2");
        assert_eq!(tick_label(0.25, 0.05), "0.25");
        assert_eq!(tick_label(1.25, 0.25), "1.25");
        assert_eq!(tick_label(3.0, 1.0), "3");
        assert_eq!(tick_label(2000.0, 500.0), "2000");
        assert_eq!(trim_zeros(tick_label(0.5, 0.25)), "0.5");
        assert_eq!(trim_zeros(tick_label(5.0, 2.5)), "5");
        assert_eq!(trim_zeros(tick_label(20.0, 10.0)), "20");
        assert_eq!(trim_zeros(tick_label(1.5e9, 5e8)), "1.500e9");
    }

    #[test]
    fn degenerate_inputs_do_not_panic() {
        let nan = f64::NAN;
        let cases: Vec<Vec<Series>> = vec![
            vec![],
            vec![Series::new("empty", vec![], RED)],
            vec![Series::new("single", vec![(3.0, 0.5)], RED)],
            vec![Series::new("flat", vec![(0.0, 0.4), (1.0, 0.4), (2.0, 0.4)], RED)],
            vec![Series::new("zero", vec![(0.0, 0.0), (0.0, 0.0)], RED)],
            vec![Series::new("nan", vec![(nan, 1.0), (0.0, nan), (1.0, 0.2), (nan, nan), (2.0, 0.3), (f64::INFINITY, 0.1)], RED)],
            vec![Series::new("all nan", vec![(nan, nan), (nan, 0.0)], RED)],
            vec![Series::new("huge", vec![(0.0, -1e300), (1.0, 1e300), (2.0, f64::MAX), (3.0, -f64::MAX)], RED)],
            vec![Series::new("tiny", vec![(0.0, 1e-12), (1e-9, 2e-12)], RED)],
        ];
        for series in cases {
            let name = series.first().map(|s| s.name.clone()).unwrap_or_default();
            let chart = chart_with(series, vec![RefLine::new("nan ref", nan, REF)]);
            let (img, f) = chart.render_placed();
            assert_eq!((img.width, img.height), (720, 480), "{name}");
            let f = f.unwrap_or_else(|| panic!("{name}: no plot drawn"));
            if ["single", "flat", "nan", "tiny"].contains(&name.as_str()) {
                assert!(!pixels_of(&img, &f, RED).is_empty(), "{name}: nothing drawn");
            }
            assert!(chart.render_svg().starts_with("<svg"), "{name}");
        }
        // Points outside a fixed range are clipped to the plot area.
        let mut chart = chart_with(vec![Series::new("out", vec![(0.0, -5.0), (1.0, 5.0), (2.0, 0.5)], RED)], vec![]);
        chart.y_range = Some((0.0, 1.0));
        let (img, f) = chart.render_placed();
        let f = f.unwrap();
        let legend_x = f.legend_x.expect("a legend");
        for y in 0..img.height as i32 {
            for x in 0..legend_x {
                // markers on the plot's edge reach out by their radius
                let inside = (f.x.start - 4..f.x.end + 4).contains(&x) && (f.y.start - 4..f.y.end + 4).contains(&y);
                if !inside {
                    assert_ne!(img.get(x as u32, y as u32), RED, "drawn outside the plot at ({x}, {y})");
                }
            }
        }
        // More legend entries than fit: the legend ends in "+N more" above the plot's bottom.
        let mut crowded = chart_with(vec![], vec![]);
        (crowded.width, crowded.height) = (400, 200);
        for i in 0..30 {
            crowded.add_series(format!("series {i}"), vec![(0.0, f64::from(i)), (1.0, 0.0)]);
        }
        let (img, f) = crowded.render_placed();
        let f = f.unwrap();
        let lx = f.legend_x.expect("a legend") as u32;
        for y in f.y.end as u32 + 1..img.height {
            for x in lx..img.width {
                assert_eq!(img.get(x, y), BACKGROUND, "legend overflows at ({x}, {y})");
            }
        }
        // Tiny and empty images.
        for (w, h) in [(0, 0), (1, 1), (30, 20), (100, 60), (2000, 30), (160, 100)] {
            let mut c = chart_with(vec![Series::new("s", vec![(0.0, 0.0), (1.0, 1.0)], RED)], vec![RefLine::new("r", 0.5, REF)]);
            (c.width, c.height) = (w, h);
            let img = c.render();
            assert_eq!((img.width, img.height), (w, h));
        }
    }

    #[test]
    fn a_log2_axis_places_points_by_their_logarithm() {
        let mut chart = chart_with(vec![Series::new("s", vec![(8.0, 0.1), (64.0, 0.2), (1024.0, 0.4), (0.0, 0.9)], RED)], vec![]);
        chart.x_log2 = true;
        let (x, y) = chart.axes(8, 8);
        assert_eq!((x.lo, x.hi), (3.0, 10.0), "log2 of 8 and 1024");
        assert!(y.hi < 0.9, "the point at x = 0 is skipped: {y:?}");
        let (img, f) = chart.render_placed();
        let px = pixels_of(&img, &f.unwrap(), RED);
        assert!(px.len() > 100);
        assert!(chart.render_svg().contains("\n1024\n</text>"), "ticks are labelled in x");
    }

    #[test]
    fn palette_colours_are_distinct() {
        for i in 0..8 {
            for j in 0..i {
                assert_ne!(palette(i), palette(j));
            }
        }
        assert_eq!(palette(8), palette(0));
    }

    #[test]
    fn svg_holds_the_text_and_a_path_a_series() {
        let mut chart = LineChart::new("AP by stage");
        chart.x_label = "stage".into();
        chart.add_series("ODIP YCB2D", vec![(1.0, 20.0), (2.0, 24.0), (3.0, 26.0)]);
        chart.add_series("ODIP Dense", vec![(1.0, 18.0), (2.0, 21.0), (3.0, 23.0)]);
        chart.add_ref("conventional", 20.0, [110, 110, 110]);
        let svg = chart.render_svg();
        for text in ["AP by stage", "stage", "ODIP YCB2D", "ODIP Dense", "conventional"] {
            assert!(svg.contains(&format!("\n{text}\n</text>")), "{text} missing from the SVG");
        }
        for c in [palette(0), palette(1)] {
            let hex = format!("#{:02X}{:02X}{:02X}", c[0], c[1], c[2]);
            assert!(svg.to_uppercase().contains(&hex), "no element in {hex}");
        }
        let dir = std::env::temp_dir().join(format!("odip_chart_{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        chart.save_svg(dir.join("c.svg")).unwrap();
        assert_eq!(std::fs::read_to_string(dir.join("c.svg")).unwrap(), svg);
        let err = chart.save_svg(dir.join("no/such/dir/c.svg")).unwrap_err().to_string();
        assert!(err.contains("no/such/dir"), "{err}");
        std::fs::remove_dir_all(dir).ok();
    }

    /// The example chart draws each series and reference line in its colour;
    /// `ODIP_PLOT_PNG=1 cargo test -p odip-agent --lib plot` also writes it to the temp dir.
    #[test]
    fn example_png_shows_what_it_draws() {
        let mut chart = LineChart::new("Few-shot AP50 over self-training stages");
        chart.x_label = "stage".into();
        chart.y_label = "AP50".into();
        chart.add_series("DAnA few-shot", vec![(0.0, 0.212), (1.0, 0.348), (2.0, 0.417), (3.0, 0.455), (4.0, 0.471), (5.0, 0.489)]);
        chart.add_series("conventional", vec![(0.0, 0.05), (1.0, 0.19), (2.0, f64::NAN), (3.0, 0.36), (4.0, 0.44), (5.0, 0.52)]);
        chart.add_series("single point", vec![(2.5, 0.3)]);
        chart.add_ref("baseline (pretrained)", 0.30, [110, 110, 110]);
        chart.add_ref("oracle", 0.61, [200, 40, 40]);
        let img = chart.render();
        for i in 0..3 {
            assert!(count(&img, palette(i)) > 20, "series {i} is drawn in its colour");
        }
        assert!(count(&img, [200, 40, 40]) > 100 && count(&img, [110, 110, 110]) > 100, "both reference lines are drawn");
        if std::env::var("ODIP_PLOT_PNG").as_deref() == Ok("1") {
            img.save_png(std::env::temp_dir().join("plot_check_chart.png")).unwrap();
            chart.save_svg(std::env::temp_dir().join("plot_check_chart.svg")).unwrap();
        }
    }
}
