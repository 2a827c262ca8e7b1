//! Line charts for reports: metric curves of the self-training run (AP per stage or per
//! iteration, losses, success rates) against dashed reference lines such as a baseline's AP.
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
//! ```

use odip_env::image::RgbImage;

use super::font::{draw_text, draw_text_up, text_height, text_width, truncate_to_width};

/// One curve: `points` are `(x, y)` pairs drawn in order; non-finite ones are skipped
/// (the line joins their neighbours).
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

/// A line chart rendered to an [`RgbImage`] by [`LineChart::render`].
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
const TEXT: [u8; 3] = [30, 30, 30];
const AXIS: [u8; 3] = [60, 60, 60];
const GRID: [u8; 3] = [228, 228, 228];
const LEGEND_BORDER: [u8; 3] = [190, 190, 190];
/// Dash pattern of reference lines: pixels on, pixels off (for a 2 px line; scaled with the width).
const DASH: (i64, i64) = (7, 5);
/// Length of a legend swatch in pixels (before scaling).
const SWATCH: i64 = 22;

/// Where things go: the plot area in pixels (inclusive bounds) and the axis ranges.
#[derive(Clone, Debug)]
struct Frame {
    left: i64,
    top: i64,
    right: i64,
    bottom: i64,
    x: Axis,
    y: Axis,
    /// Text scale for labels and legend (the title uses one more); also scales line widths.
    scale: u32,
    legend: Option<(i64, i64)>,
}

/// An axis range with its tick positions.
#[derive(Clone, Debug)]
struct Axis {
    lo: f64,
    hi: f64,
    ticks: Vec<f64>,
    step: f64,
}

impl Frame {
    /// Pixel column of data `x` (may lie outside the plot).
    fn px(&self, x: f64) -> f64 {
        self.left as f64 + (x - self.x.lo) / (self.x.hi - self.x.lo) * (self.right - self.left) as f64
    }
    /// Pixel row of data `y` (may lie outside the plot).
    fn py(&self, y: f64) -> f64 {
        self.bottom as f64 - (y - self.y.lo) / (self.y.hi - self.y.lo) * (self.bottom - self.top) as f64
    }
    fn contains(&self, x: i64, y: i64) -> bool {
        (self.left..=self.right).contains(&x) && (self.top..=self.bottom).contains(&y)
    }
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

    /// Draws the chart: white background, grid, ticks and labels, reference lines, series
    /// (2 px lines with square markers) and a legend to the right of the plot. Text, lines
    /// and markers are twice as big in images of at least 1400×900.
    pub fn render(&self) -> RgbImage {
        let mut img = RgbImage::filled(self.width, self.height, BACKGROUND);
        let scale = self.text_scale();
        let title_scale = scale + 1;
        let pad = 8 * i64::from(scale);
        if !self.title.is_empty() {
            let title = truncate_to_width(&self.title, self.width.saturating_sub(2 * pad as u32), title_scale);
            let x = (i64::from(self.width) - i64::from(text_width(&title, title_scale))) / 2;
            draw_text(&mut img, x, pad, &title, TEXT, title_scale);
        }
        let Some(frame) = self.layout() else { return img };
        let lw = 2 * i64::from(scale);
        self.draw_axes(&mut img, &frame);
        for r in self.refs.iter().filter(|r| r.y.is_finite()) {
            let y = frame.py(r.y).round() as i64;
            if y >= frame.top && y <= frame.bottom {
                dashed_hline(&mut img, frame.left, frame.right, y, r.color, lw, |x, y| frame.contains(x, y));
            }
        }
        let clip = (frame.left as f64, frame.top as f64, frame.right as f64, frame.bottom as f64);
        for s in &self.series {
            let pts: Vec<(f64, f64)> = finite_points(&s.points).map(|(x, y)| (frame.px(x), frame.py(y))).collect();
            for w in pts.windows(2) {
                if let Some((a, b)) = clip_segment(w[0], w[1], clip) {
                    thick_line(&mut img, a, b, s.color, lw, |x, y| frame.contains(x, y));
                }
            }
            for &(x, y) in &pts {
                if x >= clip.0 && x <= clip.2 && y >= clip.1 && y <= clip.3 {
                    marker(&mut img, x.round() as i64, y.round() as i64, s.color, lw, |x, y| frame.contains(x, y));
                }
            }
        }
        frame_box(&mut img, &frame);
        self.draw_legend(&mut img, &frame);
        img
    }

    /// Text scale: 1, or 2 for big images.
    fn text_scale(&self) -> u32 {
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

    /// Plot area, axes and legend placement; `None` when the image is too small for a plot.
    fn layout(&self) -> Option<Frame> {
        let scale = self.text_scale();
        let s = i64::from(scale);
        let (w, h) = (i64::from(self.width), i64::from(self.height));
        let pad = 8 * s;
        let th = i64::from(text_height(scale));
        let tick = 4 * s;
        let title_h = if self.title.is_empty() { 0 } else { i64::from(text_height(scale + 1)) + pad };
        let x_label_h = if self.x_label.is_empty() { 0 } else { th + pad / 2 };
        let y_label_w = if self.y_label.is_empty() { 0 } else { th + pad };
        let top = pad + title_h + th / 2;
        let bottom = h - 1 - (pad + x_label_h + th + 2 * s + tick);
        if bottom - top < 20 {
            return None;
        }

        let xs = self.series.iter().flat_map(|s| finite_points(&s.points).map(|p| p.0));
        let ys = self.series.iter().flat_map(|s| finite_points(&s.points).map(|p| p.1));
        let ys = ys.chain(self.refs.iter().map(|r| r.y).filter(|y| y.is_finite()));
        let (x_lo, x_hi) = min_max(xs).unwrap_or((0.0, 1.0));
        // An unusable fixed range (reversed, empty, not finite) falls back to fitting the data.
        let fixed_y = self.y_range.filter(|&(lo, hi)| lo.is_finite() && hi.is_finite() && lo < hi);
        let (y_lo, y_hi) = fixed_y.or_else(|| min_max(ys)).unwrap_or((0.0, 1.0));
        let y = axis(y_lo, y_hi, ((bottom - top) / (40 * s)).clamp(2, 10) as usize, fixed_y.is_none());
        let y_tick_w = y.ticks.iter().map(|&v| text_width(&tick_label(v, y.step), scale)).max().unwrap_or(0);
        let left = pad + y_label_w + i64::from(y_tick_w) + 3 * s + tick;

        let entries = self.legend_entries();
        let legend_w = if entries.is_empty() {
            0
        } else {
            let names = entries.iter().map(|e| text_width(e.0, scale)).max().unwrap_or(0);
            (i64::from(names) + (SWATCH + 6 + 12) * s).min(w / 3)
        };
        // Leave room for half of the last x tick label past the plot's right edge.
        let provisional = axis(x_lo, x_hi, 6, true);
        let half_label = provisional.ticks.last().map_or(0, |&v| i64::from(text_width(&tick_label(v, provisional.step), scale)) / 2);
        let gap = pad.max(half_label + 3 * s);
        let right = w - 1 - if legend_w > 0 { gap + legend_w + pad } else { gap };
        if right - left < 20 {
            return None;
        }
        let x = axis(x_lo, x_hi, ((right - left) / (70 * s)).clamp(2, 10) as usize, true);
        let legend = (legend_w > 0).then_some((right + gap, top));
        Some(Frame { left, top, right, bottom, x, y, scale, legend })
    }

    fn draw_axes(&self, img: &mut RgbImage, f: &Frame) {
        let s = i64::from(f.scale);
        let th = i64::from(text_height(f.scale));
        let tick = 4 * s;
        for &v in &f.y.ticks {
            let y = f.py(v).round() as i64;
            for x in f.left..=f.right {
                img.put(x, y, GRID);
            }
            for x in f.left - tick..f.left {
                img.put(x, y, AXIS);
            }
            let label = tick_label(v, f.y.step);
            let lw = i64::from(text_width(&label, f.scale));
            draw_text(img, f.left - tick - 3 * s - lw, y - th / 2, &label, TEXT, f.scale);
        }
        for &v in &f.x.ticks {
            let x = f.px(v).round() as i64;
            for y in f.top..=f.bottom {
                img.put(x, y, GRID);
            }
            for y in f.bottom + 1..=f.bottom + tick {
                img.put(x, y, AXIS);
            }
            let label = tick_label(v, f.x.step);
            let lw = i64::from(text_width(&label, f.scale));
            draw_text(img, x - lw / 2, f.bottom + tick + 2 * s, &label, TEXT, f.scale);
        }
        if !self.x_label.is_empty() {
            let label = truncate_to_width(&self.x_label, (f.right - f.left + 1) as u32, f.scale);
            let lw = i64::from(text_width(&label, f.scale));
            let y = f.bottom + tick + 2 * s + th + 4 * s;
            draw_text(img, (f.left + f.right - lw) / 2, y, &label, TEXT, f.scale);
        }
        if !self.y_label.is_empty() {
            let label = truncate_to_width(&self.y_label, (f.bottom - f.top + 1) as u32, f.scale);
            let lw = i64::from(text_width(&label, f.scale));
            draw_text_up(img, 8 * s, (f.top + f.bottom - lw) / 2, &label, TEXT, f.scale);
        }
    }

    fn draw_legend(&self, img: &mut RgbImage, f: &Frame) {
        let Some((x0, y0)) = f.legend else { return };
        let s = i64::from(f.scale);
        let th = i64::from(text_height(f.scale));
        let row = th + 6 * s;
        let x1 = i64::from(self.width) - 1 - 8 * s;
        let entries = self.legend_entries();
        let total = entries.len();
        let fit = ((f.bottom - y0 - 6 * s) / row).max(0) as usize;
        let shown = total.min(fit);
        if shown == 0 {
            return;
        }
        let y1 = y0 + shown as i64 * row + 6 * s;
        for x in x0..=x1 {
            img.put(x, y0, LEGEND_BORDER);
            img.put(x, y1, LEGEND_BORDER);
        }
        for y in y0..=y1 {
            img.put(x0, y, LEGEND_BORDER);
            img.put(x1, y, LEGEND_BORDER);
        }
        let name_x = x0 + (6 + SWATCH + 6) * s;
        let name_w = (x1 - 6 * s - name_x).max(0) as u32;
        let inside = |x: i64, y: i64| x > x0 && x < x1 && y > y0 && y < y1;
        // When not all entries fit, the last row says how many are missing.
        let listed = if shown < total { shown - 1 } else { shown };
        for (i, (name, color, dashed)) in entries.into_iter().take(listed).enumerate() {
            let ty = y0 + 6 * s + i as i64 * row;
            let cy = ty + th / 2;
            let (sx0, sx1) = (x0 + 6 * s, x0 + (6 + SWATCH) * s);
            if dashed {
                dashed_hline(img, sx0, sx1, cy, color, 2 * s, inside);
            } else {
                thick_line(img, (sx0 as f64, cy as f64), (sx1 as f64, cy as f64), color, 2 * s, inside);
                marker(img, (sx0 + sx1) / 2, cy, color, 2 * s, inside);
            }
            draw_text(img, name_x, ty, &truncate_to_width(name, name_w, f.scale), TEXT, f.scale);
        }
        if listed < total {
            let more = truncate_to_width(&format!("+{} more", total - listed), (x1 - x0 - 12 * s).max(0) as u32, f.scale);
            draw_text(img, x0 + 6 * s, y0 + 6 * s + listed as i64 * row, &more, TEXT, f.scale);
        }
    }
}

/// The finite points of a series.
fn finite_points(points: &[(f64, f64)]) -> impl Iterator<Item = (f64, f64)> + '_ {
    points.iter().copied().filter(|(x, y)| x.is_finite() && y.is_finite())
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
    if !(hi - lo).is_finite() {
        // Only for absurd data (spans beyond f64); fall back to something drawable.
        (lo, hi) = (lo.max(-f64::MAX / 4.0), hi.min(f64::MAX / 4.0));
    }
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

/// A `w` px wide line (Bresenham with a `w`×`w` brush) from `a` to `b`, putting only pixels `keep` accepts.
pub(crate) fn thick_line(img: &mut RgbImage, a: (f64, f64), b: (f64, f64), rgb: [u8; 3], w: i64, keep: impl Fn(i64, i64) -> bool) {
    let (mut x, mut y) = (a.0.round() as i64, a.1.round() as i64);
    let (x1, y1) = (b.0.round() as i64, b.1.round() as i64);
    let (dx, dy) = ((x1 - x).abs(), -(y1 - y).abs());
    let (sx, sy) = (if x < x1 { 1 } else { -1 }, if y < y1 { 1 } else { -1 });
    let mut err = dx + dy;
    loop {
        for (ox, oy) in (0..w).flat_map(|oy| (0..w).map(move |ox| (ox, oy))) {
            if keep(x + ox, y + oy) {
                img.put(x + ox, y + oy, rgb);
            }
        }
        if x == x1 && y == y1 {
            break;
        }
        let e2 = 2 * err;
        if e2 >= dy {
            err += dy;
            x += sx;
        }
        if e2 <= dx {
            err += dx;
            y += sy;
        }
    }
}

/// A `w` px thick dashed horizontal line on rows `y..y + w`.
fn dashed_hline(img: &mut RgbImage, x0: i64, x1: i64, y: i64, rgb: [u8; 3], w: i64, keep: impl Fn(i64, i64) -> bool) {
    let (on, off) = (DASH.0 * w / 2, DASH.1 * w / 2);
    for x in x0..=x1 {
        if (x - x0) % (on + off) < on {
            for yy in y..y + w {
                if keep(x, yy) {
                    img.put(x, yy, rgb);
                }
            }
        }
    }
}

/// A filled square marker centred on `(x, y)` for a `w` px line (5×5 for `w` = 2).
fn marker(img: &mut RgbImage, x: i64, y: i64, rgb: [u8; 3], w: i64, keep: impl Fn(i64, i64) -> bool) {
    let r = w;
    for yy in y - r..=y + r {
        for xx in x - r..=x + r {
            if keep(xx, yy) {
                img.put(xx, yy, rgb);
            }
        }
    }
}

/// The axes: a box around the plot area.
fn frame_box(img: &mut RgbImage, f: &Frame) {
    for x in f.left..=f.right {
        img.put(x, f.top, AXIS);
        img.put(x, f.bottom, AXIS);
    }
    for y in f.top..=f.bottom {
        img.put(f.left, y, AXIS);
        img.put(f.right, y, AXIS);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const RED: [u8; 3] = [220, 20, 20];
    const REF: [u8; 3] = [10, 200, 90];

    /// Pixels of colour `rgb` strictly inside the plot area.
    fn pixels_of(img: &RgbImage, f: &Frame, rgb: [u8; 3]) -> Vec<(i64, i64)> {
        let mut out = Vec::new();
        for y in f.top + 1..f.bottom {
            for x in f.left + 1..f.right {
                if img.get(x as u32, y as u32) == rgb {
                    out.push((x, y));
                }
            }
        }
        out
    }

    fn chart_with(series: Vec<Series>, refs: Vec<RefLine>) -> LineChart {
        let mut c = LineChart::new("test chart");
        c.x_label = "stage".into();
        c.y_label = "AP".into();
        c.series = series;
        c.refs = refs;
        c
    }

    #[test]
    fn rising_series_is_higher_on_the_right() {
        let pts = (0..=10).map(|i| (f64::from(i), f64::from(i) * 0.05 + 0.1)).collect();
        let chart = chart_with(vec![Series::new("rising", pts, RED)], vec![]);
        let img = chart.render();
        assert_eq!((img.width, img.height), (720, 480));
        let f = chart.layout().unwrap();
        let px = pixels_of(&img, &f, RED);
        assert!(px.len() > 300, "line barely drawn: {} px", px.len());
        let (xmin, xmax) = (px.iter().map(|p| p.0).min().unwrap(), px.iter().map(|p| p.0).max().unwrap());
        let span = xmax - xmin;
        assert!(span > (f.right - f.left) / 2, "line should span most of the plot");
        let mean_y = |sel: &dyn Fn(i64) -> bool| {
            let ys: Vec<f64> = px.iter().filter(|p| sel(p.0)).map(|p| p.1 as f64).collect();
            ys.iter().sum::<f64>() / ys.len() as f64
        };
        let left = mean_y(&|x| x < xmin + span / 4);
        let right = mean_y(&|x| x > xmax - span / 4);
        assert!(right + 100.0 < left, "rising line: mean row left {left}, right {right}");
        // The first and last points sit where the axes say they should.
        let (x0, y0) = (f.px(0.0).round() as i64, f.py(0.1).round() as i64);
        let (x1, y1) = (f.px(10.0).round() as i64, f.py(0.6).round() as i64);
        assert_eq!(img.get(x0 as u32 + 1, y0 as u32 - 1), RED);
        assert_eq!(img.get(x1 as u32 - 1, y1 as u32 + 1), RED);
        // Line pixels stay between the endpoints' rows.
        assert!(px.iter().all(|p| p.1 >= y1 - 2 && p.1 <= y0 + 2));
    }

    #[test]
    fn ref_line_is_drawn_at_its_row() {
        let pts = vec![(0.0, 0.2), (5.0, 0.8)];
        let mut chart = chart_with(vec![Series::new("s", pts, RED)], vec![RefLine::new("baseline", 0.25, REF)]);
        chart.y_range = Some((0.0, 1.0));
        let img = chart.render();
        let f = chart.layout().unwrap();
        assert_eq!((f.y.lo, f.y.hi), (0.0, 1.0), "a fixed range is kept");
        // The axes really are where the layout says: the bottom axis is a full dark row.
        assert!((f.left..=f.right).all(|x| img.get(x as u32, f.bottom as u32) == AXIS));
        let row = f.py(0.25).round() as i64;
        let expected = f.bottom as f64 - 0.25 * (f.bottom - f.top) as f64;
        assert!((row as f64 - expected).abs() <= 1.0);
        let px = pixels_of(&img, &f, REF);
        let on_row = px.iter().filter(|p| p.1 == row).count() as i64;
        assert!(on_row > (f.right - f.left) * 4 / 10, "dashed line too sparse: {on_row}");
        assert!(on_row < f.right - f.left, "line should be dashed");
        assert!(px.iter().all(|p| p.1 == row || p.1 == row + 1), "ref colour off its row");
        // The legend lists it, outside the plot area.
        let (lx, _) = f.legend.unwrap();
        let in_legend = (0..img.height).any(|y| (lx as u32..img.width).any(|x| img.get(x, y) == REF));
        assert!(in_legend);
    }

    #[test]
    fn automatic_range_covers_data_and_refs_with_round_ticks() {
        let chart = chart_with(vec![Series::new("s", vec![(1.0, 0.13), (4.0, 0.58)], RED)], vec![RefLine::new("r", 0.71, REF)]);
        let f = chart.layout().unwrap();
        assert!(f.y.lo <= 0.13 && f.y.hi >= 0.71, "{:?}", f.y);
        assert!(f.x.lo <= 1.0 && f.x.hi >= 4.0, "{:?}", f.x);
        for a in [&f.x, &f.y] {
            assert!(a.ticks.len() >= 3, "{a:?}");
            let mantissa = a.step / 10f64.powf(a.step.log10().floor());
            assert!([1.0, 2.0, 2.5, 5.0].iter().any(|m| (m - mantissa).abs() < 1e-9), "step {}", a.step);
            for t in &a.ticks {
                assert!((t / a.step - (t / a.step).round()).abs() < 1e-6, "tick {t} not a step multiple");
            }
        }
        assert_eq!(tick_label(0.2, 0.1), "0.2");
        assert_eq!(tick_label(0.25, 0.05), "0.25");
        assert_eq!(tick_label(1.25, 0.25), "1.25");
        assert_eq!(tick_label(3.0, 1.0), "3");
        assert_eq!(tick_label(2000.0, 500.0), "2000");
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
            let img = chart.render();
            assert_eq!((img.width, img.height), (720, 480), "{name}");
            if ["single", "flat", "nan"].contains(&name.as_str()) {
                let f = chart.layout().unwrap();
                assert!(!pixels_of(&img, &f, RED).is_empty(), "{name}: nothing drawn");
            }
        }
        // Points outside a fixed range are clipped to the plot area.
        let mut chart = chart_with(vec![Series::new("out", vec![(0.0, -5.0), (1.0, 5.0), (2.0, 0.5)], RED)], vec![]);
        chart.y_range = Some((0.0, 1.0));
        let img = chart.render();
        let f = chart.layout().unwrap();
        for y in 0..img.height as i64 {
            for x in 0..f.left {
                assert_ne!(img.get(x as u32, y as u32), RED, "drawn outside the plot at ({x}, {y})");
            }
        }
        // More legend entries than fit: the legend ends in "+N more" above the plot's bottom.
        let mut crowded = chart_with(vec![], vec![]);
        (crowded.width, crowded.height) = (400, 200);
        for i in 0..30 {
            crowded.add_series(format!("series {i}"), vec![(0.0, f64::from(i)), (1.0, 0.0)]);
        }
        let img = crowded.render();
        let f = crowded.layout().unwrap();
        let (lx, _) = f.legend.unwrap();
        for y in f.bottom + 1..i64::from(img.height) {
            for x in lx..i64::from(img.width) {
                assert_eq!(img.get(x as u32, y as u32), BACKGROUND, "legend overflows at ({x}, {y})");
            }
        }
        // Tiny and empty images.
        for (w, h) in [(0, 0), (1, 1), (30, 20), (100, 60), (2000, 30)] {
            let mut c = chart_with(vec![Series::new("s", vec![(0.0, 0.0), (1.0, 1.0)], RED)], vec![RefLine::new("r", 0.5, REF)]);
            (c.width, c.height) = (w, h);
            let img = c.render();
            assert_eq!((img.width, img.height), (w, h));
        }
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
        let count =
            |img: &RgbImage, rgb: [u8; 3]| (0..img.height).flat_map(|y| (0..img.width).map(move |x| (x, y))).filter(|&(x, y)| img.get(x, y) == rgb).count();
        for i in 0..3 {
            assert!(count(&img, palette(i)) > 20, "series {i} is drawn in its colour");
        }
        assert!(count(&img, [200, 40, 40]) > 100 && count(&img, [110, 110, 110]) > 100, "both reference lines are drawn");
        if std::env::var("ODIP_PLOT_PNG").as_deref() == Ok("1") {
            img.save_png(std::env::temp_dir().join("plot_check_chart.png")).unwrap();
        }
    }
}
