//! Stacked time-series plots rendered to a PNG file.
//!
//! [`plot_panels`] draws one PNG image, 1400 px wide, holding a title strip
//! and one panel per [`Panel`] stacked vertically (about 280 px each). All
//! panels share the same x range (the minimum..maximum of every finite time
//! stamp of every series), have a white background, a light grid, axis
//! labels, and a legend of series names in the upper right corner.
//!
//! Data handling:
//! * non-finite points (NaN, ±inf, in time or value) are skipped and the line
//!   is broken there, so the plot never connects across a gap;
//! * with [`Panel::log_y`] only strictly positive values are drawn (other
//!   values break the line like NaN does) on a logarithmic axis; if a panel has
//!   no positive value at all it falls back to a linear axis;
//! * a panel whose finite values are all equal gets a padded y range;
//! * a series whose `t_s` and `values` differ in length uses the shorter one;
//! * long series are decimated to at most 3000 index buckets per series,
//!   keeping the minimum and the maximum of each bucket, so the envelope
//!   (including single-sample spikes) is preserved.
//!
//! Text uses the DejaVu Sans font embedded in the binary (registered with
//! plotters' `ab_glyph` support under the family name `"sans-serif"`), so no
//! system font is needed.

use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::coord::ranged1d::{
    AsRangedCoord, DefaultFormatting, KeyPointHint, Ranged, ValueFormatter,
};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use plotters::style::{FontStyle, register_font};

/// The embedded font used for all text.
static FONT_BYTES: &[u8] = include_bytes!(concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/assets/fonts/DejaVuSans.ttf"
));

/// Font family name under which [`FONT_BYTES`] is registered.
const FONT_FAMILY: &str = "sans-serif";

/// Image width in pixels.
const WIDTH_PX: u32 = 1400;
/// Height of one panel in pixels.
const PANEL_HEIGHT_PX: u32 = 280;
/// Height of the title strip at the top of the image in pixels.
const TITLE_HEIGHT_PX: u32 = 44;
/// Extra height given to the bottom panel for the x axis description.
const X_DESC_EXTRA_PX: u32 = 24;

/// Maximum number of index buckets per series after decimation; each bucket
/// contributes at most two points (its minimum and its maximum).
const MAX_BUCKETS: usize = 3000;

/// Series colours in order: black for the first (typically the "true" or
/// reference series), then the matplotlib "tab10" palette. Cycles if a panel
/// has more series than colours.
const PALETTE: [RGBColor; 11] = [
    RGBColor(0, 0, 0),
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

/// One named line in a panel: `values[i]` is plotted at time `t_s[i]`.
///
/// Only the first `min(t_s.len(), values.len())` samples are used. Samples
/// whose time or value is not finite (and, on a log axis, whose value is not
/// positive) are skipped and break the line. `t_s` is expected to be sorted
/// ascending (decimation buckets are formed by index).
#[derive(Debug, Clone, Copy)]
pub struct Series<'a> {
    /// Legend label of the series.
    pub name: &'a str,
    /// Sample times (x axis), usually in seconds.
    pub t_s: &'a [f64],
    /// Sample values (y axis).
    pub values: &'a [f64],
}

/// One chart in the stack: a caption, a y axis label and its series.
#[derive(Debug, Clone)]
pub struct Panel<'a> {
    /// Caption drawn above the panel.
    pub title: &'a str,
    /// Description of the y axis.
    pub y_label: &'a str,
    /// Lines to draw, coloured in order (first black, then tab10).
    pub series: Vec<Series<'a>>,
    /// Use a logarithmic y axis and draw only positive values; falls back
    /// to linear when the panel has no positive finite value.
    pub log_y: bool,
}

/// Why [`plot_panels`] failed.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// There was nothing to draw: the panel list was empty.
    #[error("no data to plot: the panel list is empty")]
    NoData,
    /// The embedded font could not be registered with plotters.
    #[error("the embedded plot font could not be loaded")]
    Font,
    /// Drawing or writing the PNG file failed.
    #[error("failed to draw plot {}: {message}", path.display())]
    Backend {
        /// The output file that was being written.
        path: PathBuf,
        /// The drawing backend's error message.
        message: String,
    },
}

/// Draws `panels` stacked vertically into one PNG file at `path`.
///
/// `title` is drawn in a strip at the top, `x_label` describes the shared x
/// axis (written under the bottom panel; every panel has x tick labels).
/// Each panel gets its own y range, legend and caption; see the module
/// documentation for how NaN, non-positive values on log axes, degenerate
/// ranges and long series are handled.
///
/// `path` must end in `.png`; its parent directory must already exist (it
/// is not created). Returns [`PlotError::NoData`] for an empty `panels`
/// slice and [`PlotError::Backend`] (with the path) if drawing or writing
/// fails.
pub fn plot_panels(
    path: &Path,
    title: &str,
    x_label: &str,
    panels: &[Panel<'_>],
) -> Result<(), PlotError> {
    if panels.is_empty() {
        return Err(PlotError::NoData);
    }
    ensure_font()?;

    let x_range = x_range(panels);
    let n = u32::try_from(panels.len()).unwrap_or(u32::MAX);
    let height = TITLE_HEIGHT_PX
        .saturating_add(PANEL_HEIGHT_PX.saturating_mul(n))
        .saturating_add(X_DESC_EXTRA_PX);

    let root = BitMapBackend::new(path, (WIDTH_PX, height)).into_drawing_area();
    root.fill(&WHITE).map_err(backend_err(path))?;
    let (title_area, body) = root.split_vertically(TITLE_HEIGHT_PX);
    title_area
        .draw_text(
            title,
            &TextStyle::from((FONT_FAMILY, 24).into_font())
                .color(&BLACK)
                .pos(Pos::new(HPos::Center, VPos::Center)),
            ((WIDTH_PX / 2) as i32, (TITLE_HEIGHT_PX / 2) as i32),
        )
        .map_err(backend_err(path))?;

    // Split the body: every panel gets PANEL_HEIGHT_PX, the last one also
    // gets room for the x axis description.
    let breaks: Vec<i32> = (1..panels.len())
        .map(|i| i32::try_from(i).map_or(i32::MAX, |i| i.saturating_mul(PANEL_HEIGHT_PX as i32)))
        .collect();
    let areas = body.split_by_breakpoints(Vec::<i32>::new(), breaks);

    for (i, (panel, area)) in panels.iter().zip(areas.iter()).enumerate() {
        let is_last = i + 1 == panels.len();
        draw_panel(
            path,
            area,
            panel,
            x_range.clone(),
            is_last.then_some(x_label),
        )?;
    }

    root.present().map_err(backend_err(path))?;
    Ok(())
}

/// Registers the embedded font once per process; later calls reuse the result.
fn ensure_font() -> Result<(), PlotError> {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    let ok = *REGISTERED
        .get_or_init(|| register_font(FONT_FAMILY, FontStyle::Normal, FONT_BYTES).is_ok());
    if ok { Ok(()) } else { Err(PlotError::Font) }
}

/// Returns a closure that wraps any displayable drawing error into
/// [`PlotError::Backend`] for `path`.
fn backend_err<E: std::fmt::Display>(path: &Path) -> impl Fn(E) -> PlotError + '_ {
    move |e| PlotError::Backend {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// Shared x range: min..max of every finite time stamp in use, padded when
/// degenerate; `0..1` when there is none.
fn x_range(panels: &[Panel<'_>]) -> Range<f64> {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for s in panels.iter().flat_map(|p| p.series.iter()) {
        let n = s.t_s.len().min(s.values.len());
        for &t in s.t_s[..n].iter().filter(|t| t.is_finite()) {
            lo = lo.min(t);
            hi = hi.max(t);
        }
    }
    if lo > hi {
        return 0.0..1.0;
    }
    if lo == hi {
        return pad_degenerate(lo);
    }
    lo..hi
}

/// Range around a single value `v`.
fn pad_degenerate(v: f64) -> Range<f64> {
    let pad = if v == 0.0 { 1.0 } else { v.abs() * 0.1 };
    let r = (v - pad)..(v + pad);
    if r.start.is_finite() && r.end.is_finite() && r.start < r.end {
        r
    } else {
        -1.0..1.0
    }
}

/// A series reduced to drawable, finite line segments.
struct Prepared {
    segments: Vec<Vec<(f64, f64)>>,
}

/// A sample with its index in the series.
#[derive(Clone, Copy)]
struct Sample {
    index: usize,
    point: (f64, f64),
}

/// Minimum and maximum sample of one open decimation bucket.
struct Bucket {
    min: Sample,
    max: Sample,
}

impl Bucket {
    /// Appends the bucket's extremes to `out` in their original order.
    fn flush_into(self, out: &mut Vec<(f64, f64)>) {
        let (first, second) = if self.min.index <= self.max.index {
            (self.min, self.max)
        } else {
            (self.max, self.min)
        };
        out.push(first.point);
        if second.index != first.index {
            out.push(second.point);
        }
    }
}

/// Splits a series into runs of valid points (finite time and value, and
/// positive value when `positive_only`), decimating with min/max buckets of
/// `ceil(n / MAX_BUCKETS)` consecutive samples.
fn prepare(s: &Series<'_>, positive_only: bool) -> Prepared {
    let n = s.t_s.len().min(s.values.len());
    let bucket_len = n.div_ceil(MAX_BUCKETS).max(1);
    let valid = |t: f64, v: f64| t.is_finite() && v.is_finite() && (!positive_only || v > 0.0);

    let mut segments = Vec::new();
    let mut current: Vec<(f64, f64)> = Vec::new();
    let mut open: Option<Bucket> = None;

    for (index, (&t, &v)) in s.t_s[..n].iter().zip(&s.values[..n]).enumerate() {
        if !valid(t, v) {
            if let Some(b) = open.take() {
                b.flush_into(&mut current);
            }
            if !current.is_empty() {
                segments.push(std::mem::take(&mut current));
            }
            continue;
        }
        if bucket_len == 1 {
            current.push((t, v));
            continue;
        }
        if index % bucket_len == 0
            && let Some(b) = open.take()
        {
            b.flush_into(&mut current);
        }
        let sample = Sample {
            index,
            point: (t, v),
        };
        match &mut open {
            None => {
                open = Some(Bucket {
                    min: sample,
                    max: sample,
                })
            }
            Some(b) => {
                if v < b.min.point.1 {
                    b.min = sample;
                }
                if v > b.max.point.1 {
                    b.max = sample;
                }
            }
        }
    }
    if let Some(b) = open.take() {
        b.flush_into(&mut current);
    }
    if !current.is_empty() {
        segments.push(current);
    }
    Prepared { segments }
}

/// Min and max y over all prepared series, or `None` when there is no point.
fn y_extent(prepared: &[Prepared]) -> Option<(f64, f64)> {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for &(_, y) in prepared
        .iter()
        .flat_map(|p| p.segments.iter())
        .flat_map(|s| s.iter())
    {
        lo = lo.min(y);
        hi = hi.max(y);
    }
    (lo <= hi).then_some((lo, hi))
}

/// Linear y range with a 5 % margin, padded when degenerate.
fn linear_y_range(extent: Option<(f64, f64)>) -> Range<f64> {
    let Some((lo, hi)) = extent else {
        return 0.0..1.0;
    };
    if lo == hi {
        return pad_degenerate(lo);
    }
    let margin = (hi - lo) * 0.05;
    let r = (lo - margin)..(hi + margin);
    if r.start.is_finite() && r.end.is_finite() {
        r
    } else {
        lo..hi
    }
}

/// Log y range with a 5 % margin in log space; a degenerate range becomes
/// `v/2..v*2`.
fn log_y_range(lo: f64, hi: f64) -> LogAxis {
    let (a, b) = if lo < hi {
        let f = (hi / lo).powf(0.05);
        (lo / f, hi * f)
    } else {
        (lo * 0.5, hi * 2.0)
    };
    if a > 0.0 && b.is_finite() && a < b {
        LogAxis::new(a, b)
    } else {
        LogAxis::new(lo, hi.max(lo * 2.0))
    }
}

/// Logarithmic y axis with ticks that stay readable for any span.
///
/// Plotters' own log coordinate only labels powers of ten, which leaves a
/// panel spanning less than a decade with one label or none; this axis picks
/// the finest of decades (every k-th for huge spans), 1-2-5 or 1..9 per
/// decade that fits the requested count, and falls back to evenly spaced
/// linear ticks for very narrow ranges.
struct LogAxis {
    lo: f64,
    hi: f64,
    ln_lo: f64,
    ln_span: f64,
}

impl LogAxis {
    /// Axis over `lo..hi`; both must be positive and finite with `lo < hi`.
    fn new(lo: f64, hi: f64) -> Self {
        let ln_lo = lo.ln();
        Self {
            lo,
            hi,
            ln_lo,
            ln_span: hi.ln() - ln_lo,
        }
    }

    /// The finest tick set with at most `max` points and at least three
    /// (unless nothing better exists).
    fn ticks(&self, max: usize) -> Vec<f64> {
        let max = max.max(2);
        let (lo, hi) = (self.lo, self.hi);
        // Slack so that exact decade end points survive rounding.
        let (lo_s, hi_s) = (lo * (1.0 - 1e-9), hi * (1.0 + 1e-9));
        let k0 = lo.log10().floor() as i32;
        let k1 = hi.log10().ceil() as i32;
        let decade_ticks = |mults: &[f64], step: i32| -> Vec<f64> {
            let mut out = Vec::new();
            for k in k0..=k1 {
                if k.rem_euclid(step) != 0 {
                    continue;
                }
                let p = 10f64.powi(k);
                for m in mults {
                    let v = m * p;
                    if v >= lo_s && v <= hi_s {
                        out.push(v);
                    }
                }
            }
            out
        };
        const SETS: [&[f64]; 3] = [
            &[1.0],
            &[1.0, 2.0, 5.0],
            &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0],
        ];
        let mut best: Vec<f64> = Vec::new();
        for set in SETS {
            let t = decade_ticks(set, 1);
            if t.len() <= max {
                best = t;
            } else {
                break;
            }
        }
        if best.is_empty() {
            // Too many decades even for one tick each: thin them out.
            let decades = (k1 - k0).max(1) as usize;
            let step = decades.div_ceil(max).max(1);
            let step = i32::try_from(step).unwrap_or(i32::MAX);
            best = decade_ticks(&[1.0], step);
        }
        if best.len() >= 3 {
            return best;
        }
        let lin = linear_ticks(lo, hi, max);
        if lin.len() > best.len() { lin } else { best }
    }
}

/// Evenly spaced "nice" ticks (steps of 1, 2 or 5 × 10^k) inside `lo..=hi`,
/// at most about `max` of them.
fn linear_ticks(lo: f64, hi: f64, max: usize) -> Vec<f64> {
    let span = hi - lo;
    if !(span > 0.0 && span.is_finite()) || max == 0 {
        return Vec::new();
    }
    let rough = span / max as f64;
    let mag = 10f64.powf(rough.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= rough)
        .unwrap_or(10.0 * mag);
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    (first..=last)
        .take(max + 1)
        .map(|i| i as f64 * step)
        .collect()
}

impl Ranged for LogAxis {
    type FormatOption = DefaultFormatting;
    type ValueType = f64;

    fn map(&self, value: &f64, limit: (i32, i32)) -> i32 {
        // Non-positive values are never passed (they are filtered out);
        // clamp anyway so nothing can overflow.
        let t = ((value.ln() - self.ln_lo) / self.ln_span).clamp(-10.0, 11.0);
        let t = if t.is_nan() { 0.0 } else { t };
        let px = f64::from(limit.0) + f64::from(limit.1 - limit.0) * t;
        px.round() as i32
    }

    fn key_points<H: KeyPointHint>(&self, hint: H) -> Vec<f64> {
        self.ticks(hint.max_num_points())
    }

    fn range(&self) -> Range<f64> {
        self.lo..self.hi
    }
}

/// Compact tick label: scientific notation (`1.5e8`, `1e-7`) when
/// `|v| >= 1e4` or `0 < |v| < 1e-2`, otherwise a short decimal.
///
/// `span` is the axis span (0 if unknown): the precision grows when the
/// span is small relative to the value, so that neighbouring ticks stay
/// distinct (e.g. times around 1.7e9 s over a 100 s window), and values
/// tiny relative to the span print as `0` (hides floating point noise such
/// as `1e-17` on a linear axis).
fn format_tick(v: f64, span: f64) -> String {
    let a = v.abs();
    if v == 0.0 || (span > 0.0 && a < span * 1e-9) {
        return "0".to_string();
    }
    // Ticks are roughly a tenth of the span apart (or more).
    let step = span / 10.0;
    let needed = |from: f64| -> Option<usize> {
        (step > 0.0 && step.is_finite())
            .then(|| (from - step.log10().floor()).clamp(0.0, 15.0) as usize)
    };
    if !(1e-2..1e4).contains(&a) {
        let prec = needed(a.log10().floor()).map_or(3, |n| n.max(3));
        let s = format!("{v:.prec$e}");
        // Trim the mantissa: 1.500e8 -> 1.5e8, 1.000e-7 -> 1e-7.
        match s.split_once('e') {
            Some((m, e)) if m.contains('.') => {
                let m = m.trim_end_matches('0').trim_end_matches('.');
                format!("{m}e{e}")
            }
            _ => s,
        }
    } else {
        let default = if a >= 100.0 { 1 } else { 3 };
        let decimals = needed(0.0).map_or(default, |n| n.max(default));
        let s = format!("{v:.decimals$}");
        let s = s.trim_end_matches('0').trim_end_matches('.');
        if s == "-0" {
            "0".to_string()
        } else {
            s.to_string()
        }
    }
}

/// Draws one panel, choosing a linear or log y axis.
fn draw_panel(
    path: &Path,
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    panel: &Panel<'_>,
    x_range: Range<f64>,
    x_desc: Option<&str>,
) -> Result<(), PlotError> {
    if panel.log_y {
        let prepared: Vec<Prepared> = panel.series.iter().map(|s| prepare(s, true)).collect();
        if let Some((lo, hi)) = y_extent(&prepared) {
            let y = log_y_range(lo, hi);
            // Pass the span only for narrow (< 1 decade) axes, where ticks
            // may be linear and need precision; there no tick is tiny
            // relative to the span. A span of 0 keeps wide log axes from
            // snapping small powers of ten to "0".
            let span = if y.hi < 10.0 * y.lo { y.hi - y.lo } else { 0.0 };
            return draw_chart(path, area, panel, &prepared, x_range, y, span, x_desc);
        }
    }
    let prepared: Vec<Prepared> = panel.series.iter().map(|s| prepare(s, false)).collect();
    let y = linear_y_range(y_extent(&prepared));
    let span = y.end - y.start;
    draw_chart(path, area, panel, &prepared, x_range, y, span, x_desc)
}

/// Draws the mesh, the series and the legend of one panel on `area`.
#[allow(clippy::too_many_arguments)]
fn draw_chart<Y>(
    path: &Path,
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    panel: &Panel<'_>,
    prepared: &[Prepared],
    x_range: Range<f64>,
    y_spec: Y,
    y_span: f64,
    x_desc: Option<&str>,
) -> Result<(), PlotError>
where
    Y: AsRangedCoord<Value = f64>,
    Y::CoordDescType: ValueFormatter<f64>,
{
    let err = backend_err(path);
    let x_span = x_range.end - x_range.start;
    let mut chart = ChartBuilder::on(area)
        .caption(panel.title, (FONT_FAMILY, 18).into_font())
        .margin_left(10)
        .margin_right(24)
        .margin_top(4)
        .margin_bottom(4)
        .x_label_area_size(if x_desc.is_some() {
            30 + X_DESC_EXTRA_PX
        } else {
            30
        })
        .y_label_area_size(84)
        .build_cartesian_2d(x_range, y_spec)
        .map_err(&err)?;

    let x_fmt = |v: &f64| format_tick(*v, x_span);
    let y_fmt = |v: &f64| format_tick(*v, y_span);
    let mut mesh = chart.configure_mesh();
    mesh.bold_line_style(RGBColor(215, 215, 215))
        .light_line_style(RGBColor(240, 240, 240))
        .axis_style(RGBColor(90, 90, 90))
        .max_light_lines(4)
        .x_labels(10)
        .y_labels(6)
        .x_label_formatter(&x_fmt)
        .y_label_formatter(&y_fmt)
        .label_style((FONT_FAMILY, 13).into_font())
        .axis_desc_style((FONT_FAMILY, 14).into_font())
        .y_desc(panel.y_label);
    if let Some(d) = x_desc {
        mesh.x_desc(d);
    }
    mesh.draw().map_err(&err)?;

    for (i, (series, prep)) in panel.series.iter().zip(prepared).enumerate() {
        let color = PALETTE[i % PALETTE.len()];
        let style = ShapeStyle::from(color).stroke_width(1);
        let mut segments = prep.segments.iter();
        // The first segment (possibly empty) carries the legend entry, so a
        // series without drawable points still appears in the legend.
        let first = segments.next().cloned().unwrap_or_default();
        chart
            .draw_series(LineSeries::new(first, style))
            .map_err(&err)?
            .label(series.name)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
            });
        for seg in segments {
            chart
                .draw_series(LineSeries::new(seg.iter().copied(), style))
                .map_err(&err)?;
        }
    }

    if !panel.series.is_empty() {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(160, 160, 160))
            .label_font((FONT_FAMILY, 13).into_font())
            .margin(8)
            .draw()
            .map_err(&err)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests;
