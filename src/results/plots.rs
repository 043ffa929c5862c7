//! Small chart primitives on plain data (no polars here), drawn with plotters into an
//! in-memory RGB buffer and written as PNG atomically (temporary name, then rename).
//!
//! Text uses the bundled DejaVu Sans (`assets/fonts/`), registered once with plotters'
//! `ab_glyph` font table, so no system font is needed at run time. Every chart is
//! [`WIDTH`] x [`HEIGHT`] pixels.
//!
//! - [`line_chart`]: several labelled series of points (optionally joined), optional y error
//!   bars, optional log x / log y axes, a legend in the emptiest corner.
//! - [`grouped_bars`]: categories x series, optional error bars.
//! - [`stacked_bars`]: categories x stacked layers (e.g. simulation + balancing in red).
//! - [`time_series`]: lines against time with vertical event markers.
//! - [`particles_by_rank`]: a 2D scatter coloured by rank, equal aspect ratio.
//! - [`pareto_chart`]: a scatter with its Pareto front joined and annotated.

use crate::util::atomic_write;
use plotters::coord::ranged1d::{
    AsRangedCoord, KeyPointHint, NoDefaultFormatting, Ranged, ValueFormatter,
};
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::Path;
use std::sync::Once;

/// Image size of every chart, pixels.
pub const WIDTH: u32 = 900;
pub const HEIGHT: u32 = 600;

/// The font family name the bundled font is registered under (and every chart uses).
const FONT: &str = "sans-serif";
static FONT_BYTES: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");
static FONT_ONCE: Once = Once::new();

/// Registers the bundled DejaVu Sans with plotters (once per process).
pub fn ensure_font() {
    FONT_ONCE.call_once(|| {
        for name in [FONT, "DejaVu Sans"] {
            let _ = plotters::style::register_font(name, FontStyle::Normal, FONT_BYTES);
        }
    });
}

/// Title and axis labels (the axis labels should carry their units, e.g. "time (s)").
#[derive(Clone, Debug, Default)]
pub struct Labels {
    pub title: String,
    pub x: String,
    pub y: String,
}

impl Labels {
    pub fn new(title: impl Into<String>, x: impl Into<String>, y: impl Into<String>) -> Self {
        Labels {
            title: title.into(),
            x: x.into(),
            y: y.into(),
        }
    }
}

/// One labelled series of (x, y) points, with optional symmetric y error bars.
#[derive(Clone, Debug, Default)]
pub struct Series {
    pub label: String,
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    pub y_err: Option<Vec<f64>>,
}

impl Series {
    pub fn new(label: impl Into<String>, x: Vec<f64>, y: Vec<f64>) -> Self {
        Series {
            label: label.into(),
            x,
            y,
            y_err: None,
        }
    }
    pub fn with_err(mut self, err: Vec<f64>) -> Self {
        self.y_err = Some(err);
        self
    }
    /// The finite points with their error (0 without error bars).
    fn points(&self) -> Vec<(f64, f64, f64)> {
        self.x
            .iter()
            .zip(&self.y)
            .enumerate()
            .map(|(i, (&x, &y))| {
                let e = self
                    .y_err
                    .as_ref()
                    .and_then(|e| e.get(i).copied())
                    .filter(|e| e.is_finite())
                    .unwrap_or(0.0);
                (x, y, e)
            })
            .filter(|(x, y, _)| x.is_finite() && y.is_finite())
            .collect()
    }
}

/// Options of [`line_chart`] and [`time_series`].
#[derive(Clone, Copy, Debug)]
pub struct LineOptions {
    pub log_x: bool,
    pub log_y: bool,
    /// Join each series' points (sorted by x) with a line.
    pub lines: bool,
    /// Draw a marker at each point.
    pub markers: bool,
}

impl Default for LineOptions {
    fn default() -> Self {
        LineOptions {
            log_x: false,
            log_y: false,
            lines: true,
            markers: true,
        }
    }
}

/// One bar series of [`grouped_bars`] / one layer of [`stacked_bars`]: a value per category.
#[derive(Clone, Debug, Default)]
pub struct BarSeries {
    pub label: String,
    pub values: Vec<f64>,
    pub err: Option<Vec<f64>>,
    /// Fixed colour (RGB); `None` takes the next palette colour.
    pub color: Option<(u8, u8, u8)>,
}

impl BarSeries {
    pub fn new(label: impl Into<String>, values: Vec<f64>) -> Self {
        BarSeries {
            label: label.into(),
            values,
            err: None,
            color: None,
        }
    }
}

/// The colour of balancing time in stacked bars (red, as in the paper).
pub const BALANCING_RED: (u8, u8, u8) = (214, 39, 40);

/// Distinct series colours (Tableau 10, red last: red means balancing in the stacked bars).
const PALETTE: [(u8, u8, u8); 10] = [
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
    (214, 39, 40),
];

/// More colours, for ranks (the palette, then lighter variants).
const PALETTE_LIGHT: [(u8, u8, u8); 10] = [
    (174, 199, 232),
    (255, 187, 120),
    (152, 223, 138),
    (197, 176, 213),
    (196, 156, 148),
    (247, 182, 210),
    (199, 199, 199),
    (219, 219, 141),
    (158, 218, 229),
    (255, 152, 150),
];

/// The i-th series colour.
pub fn color(i: usize) -> RGBColor {
    let (r, g, b) = PALETTE[i % PALETTE.len()];
    RGBColor(r, g, b)
}

fn rank_color(i: usize) -> RGBColor {
    let n = PALETTE.len();
    let (r, g, b) = if (i / n).is_multiple_of(2) {
        PALETTE[i % n]
    } else {
        PALETTE_LIGHT[i % n]
    };
    RGBColor(r, g, b)
}

fn rgb(c: (u8, u8, u8)) -> RGBColor {
    RGBColor(c.0, c.1, c.2)
}

type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;
/// An x-y chart on the bitmap backend.
type XyChart<'a, 'b, X, Y> = ChartContext<'a, BitMapBackend<'b>, Cartesian2d<X, Y>>;

/// The house legend box (white, translucent, grey border) at `pos`.
fn draw_legend<'b: 'a, 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, BitMapBackend<'b>, CT>,
    pos: SeriesLabelPosition,
) -> anyhow::Result<()> {
    chart
        .configure_series_labels()
        .position(pos)
        .label_font(font(15))
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(160, 160, 160))
        .draw()
        .map_err(err)
}

/// A titled x-y chart with the house mesh (labels, tick format, grid colours) drawn: what
/// every line, time-series and Pareto chart starts from.
fn xy_chart<'a, 'b, X, Y>(
    root: &'a Area<'b>,
    labels: &Labels,
    x: X,
    y: Y,
) -> anyhow::Result<XyChart<'a, 'b, X::CoordDescType, Y::CoordDescType>>
where
    X: AsRangedCoord<Value = f64>,
    Y: AsRangedCoord<Value = f64>,
    X::CoordDescType: ValueFormatter<f64>,
    Y::CoordDescType: ValueFormatter<f64>,
{
    let mut chart = ChartBuilder::on(root)
        .caption(&labels.title, title_font(&labels.title, WIDTH))
        .margin(15)
        .x_label_area_size(55)
        .y_label_area_size(80)
        .build_cartesian_2d(x, y)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc(&labels.x)
        .y_desc(&labels.y)
        .label_style(font(15))
        .axis_desc_style(font(17))
        .x_label_formatter(&|v| tick(*v))
        .y_label_formatter(&|v| tick(*v))
        .light_line_style(RGBColor(244, 244, 244))
        .bold_line_style(RGBColor(210, 210, 210))
        .draw()
        .map_err(err)?;
    Ok(chart)
}

fn err<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow::anyhow!("drawing: {e}")
}

/// Encodes an RGB buffer (8 bits per channel) as PNG.
pub fn encode_png(rgb: &[u8], width: u32, height: u32) -> anyhow::Result<Vec<u8>> {
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, width, height);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header()?;
        w.write_image_data(rgb)?;
        w.finish()?;
    }
    Ok(out)
}

/// Draws into a white `WIDTH` x `HEIGHT` buffer and writes it as PNG to `path` atomically.
fn render(path: &Path, draw: impl FnOnce(&Area) -> anyhow::Result<()>) -> anyhow::Result<()> {
    ensure_font();
    let mut buf = vec![255u8; (WIDTH * HEIGHT * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (WIDTH, HEIGHT)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        draw(&root)?;
        root.present().map_err(err)?;
    }
    let png = encode_png(&buf, WIDTH, HEIGHT)?;
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent)?;
    }
    atomic_write(path, &png).map_err(|e| anyhow::anyhow!("writing {}: {e}", path.display()))
}

/// The title font: 22 px, smaller for a title that would not fit `width` pixels.
fn title_font(title: &str, width: u32) -> TextStyle<'static> {
    // DejaVu Sans averages about half an em per character.
    let chars = title.chars().count().max(1) as f64;
    let fit = (width as f64 - 30.0) / (0.5 * chars);
    font(fit.clamp(12.0, 22.0) as u32)
}

fn font(size: u32) -> TextStyle<'static> {
    (FONT, size).into_font().color(&BLACK)
}

/// A padded axis range over `values`: linear 5 % each side, log a tenth of a decade; values
/// that cannot be shown on a log axis (<= 0) are ignored. Degenerate ranges are widened.
fn axis_range(values: impl Iterator<Item = f64>, log: bool, from_zero: bool) -> (f64, f64) {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for v in values.filter(|v| v.is_finite() && (!log || *v > 0.0)) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return if log { (0.1, 10.0) } else { (0.0, 1.0) };
    }
    if log {
        let (a, b) = (lo.log10(), hi.log10());
        let pad = ((b - a) * 0.05).max(0.1);
        (10f64.powf(a - pad), 10f64.powf(b + pad))
    } else {
        if from_zero {
            lo = lo.min(0.0);
            hi = hi.max(0.0);
        }
        if hi - lo <= 0.0 {
            let d = if lo == 0.0 { 1.0 } else { lo.abs() * 0.1 };
            return (lo - d, hi + d);
        }
        let pad = (hi - lo) * 0.05;
        let lo2 = if from_zero && lo >= 0.0 {
            0.0
        } else {
            lo - pad
        };
        (lo2, hi + pad)
    }
}

/// Extra room above the data for the legend (a fifth of the axis).
fn headroom((lo, hi): (f64, f64), log: bool) -> (f64, f64) {
    if log {
        (
            lo,
            10f64.powf(hi.log10() + 0.25 * (hi.log10() - lo.log10())),
        )
    } else {
        (lo, hi + 0.25 * (hi - lo))
    }
}

/// The legend corner with the fewest points near it (points normalised to [0, 1]^2).
fn emptiest_corner(points: &[(f64, f64)]) -> SeriesLabelPosition {
    let corners = [
        (SeriesLabelPosition::UpperRight, 1.0, 1.0),
        (SeriesLabelPosition::UpperLeft, 0.0, 1.0),
        (SeriesLabelPosition::LowerRight, 1.0, 0.0),
        (SeriesLabelPosition::LowerLeft, 0.0, 0.0),
    ];
    let mut best = (usize::MAX, 0);
    for (i, (_, cx, cy)) in corners.iter().enumerate() {
        let n = points
            .iter()
            .filter(|(x, y)| (x - cx).abs() < 0.45 && (y - cy).abs() < 0.4)
            .count();
        if n < best.0 {
            best = (n, i);
        }
    }
    corners[best.1].0.clone()
}

fn normalise(v: f64, (lo, hi): (f64, f64), log: bool) -> f64 {
    if log {
        if v <= 0.0 {
            return 0.0;
        }
        (v.log10() - lo.log10()) / (hi.log10() - lo.log10())
    } else {
        (v - lo) / (hi - lo)
    }
}

/// A line / scatter chart of several labelled series, optional y error bars and log axes.
pub fn line_chart(
    path: &Path,
    labels: &Labels,
    series: &[Series],
    opts: LineOptions,
) -> anyhow::Result<()> {
    render(path, |root| {
        xy_dispatch(root, labels, series, opts, &[], "")
    })
}

/// Lines against time (x) with vertical markers at `events` (e.g. rebalancing times), drawn
/// thin and red-grey, with `event_label` in the legend.
pub fn time_series(
    path: &Path,
    labels: &Labels,
    series: &[Series],
    events: &[f64],
    event_label: &str,
    opts: LineOptions,
) -> anyhow::Result<()> {
    render(path, |root| {
        xy_dispatch(root, labels, series, opts, events, event_label)
    })
}

fn xy_dispatch(
    root: &Area,
    labels: &Labels,
    series: &[Series],
    opts: LineOptions,
    events: &[f64],
    event_label: &str,
) -> anyhow::Result<()> {
    let pts: Vec<(f64, f64, f64)> = series.iter().flat_map(|s| s.points()).collect();
    let xr = axis_range(
        pts.iter().map(|p| p.0).chain(events.iter().copied()),
        opts.log_x,
        false,
    );
    let yr = headroom(
        axis_range(
            pts.iter().flat_map(|p| [p.1 - p.2, p.1 + p.2, p.1]),
            opts.log_y,
            false,
        ),
        opts.log_y,
    );
    let corner = emptiest_corner(
        &pts.iter()
            .map(|p| {
                (
                    normalise(p.0, xr, opts.log_x),
                    normalise(p.1, yr, opts.log_y),
                )
            })
            .collect::<Vec<_>>(),
    );
    let ctx = XyCtx {
        labels,
        series,
        opts,
        events,
        event_label,
        yr,
        corner,
    };
    match (opts.log_x, opts.log_y) {
        (false, false) => ctx.draw(root, xr.0..xr.1, yr.0..yr.1),
        (true, false) => ctx.draw(root, LogAxis::new(xr), yr.0..yr.1),
        (false, true) => ctx.draw(root, xr.0..xr.1, LogAxis::new(yr)),
        (true, true) => ctx.draw(root, LogAxis::new(xr), LogAxis::new(yr)),
    }
}

struct XyCtx<'a> {
    labels: &'a Labels,
    series: &'a [Series],
    opts: LineOptions,
    events: &'a [f64],
    event_label: &'a str,
    yr: (f64, f64),
    corner: SeriesLabelPosition,
}

/// Tick labels: short, without trailing noise.
fn tick(v: f64) -> String {
    // Tick positions computed as multiples of a step carry rounding noise around zero.
    if v.abs() < 1e-13 {
        return "0".into();
    }
    let a = v.abs();
    if !(1e-3..1e5).contains(&a) {
        let s = format!("{v:.1e}");
        return s.replace(".0e", "e");
    }
    let s = format!("{v:.4}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    s.to_string()
}

impl XyCtx<'_> {
    fn draw<X, Y>(&self, root: &Area, x: X, y: Y) -> anyhow::Result<()>
    where
        X: AsRangedCoord<Value = f64>,
        Y: AsRangedCoord<Value = f64>,
        X::CoordDescType: ValueFormatter<f64>,
        Y::CoordDescType: ValueFormatter<f64>,
    {
        let mut chart = xy_chart(root, self.labels, x, y)?;
        let mut legend = false;
        if !self.events.is_empty() {
            let width = if self.events.len() > 10 { 1 } else { 2 };
            let style = RGBColor(214, 39, 40).mix(0.55).stroke_width(width);
            let (lo, hi) = self.yr;
            let mut first = true;
            for &t in self.events {
                let s = chart
                    .draw_series(std::iter::once(PathElement::new(
                        vec![(t, lo), (t, hi)],
                        style,
                    )))
                    .map_err(err)?;
                if first && !self.event_label.is_empty() {
                    s.label(self.event_label)
                        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
                    legend = true;
                }
                first = false;
            }
        }
        for (i, s) in self.series.iter().enumerate() {
            let c = color(i);
            let mut pts = s.points();
            if self.opts.log_y {
                pts.retain(|p| p.1 > 0.0);
            }
            if self.opts.log_x {
                pts.retain(|p| p.0 > 0.0);
            }
            pts.sort_by(|a, b| a.0.total_cmp(&b.0));
            let floor = self.yr.0;
            let log_y = self.opts.log_y;
            if s.y_err.is_some() {
                let style = c.stroke_width(1);
                chart
                    .draw_series(pts.iter().filter(|p| p.2 > 0.0).map(|&(x, y, e)| {
                        let lo = if log_y && y - e <= 0.0 { floor } else { y - e };
                        PathElement::new(vec![(x, lo), (x, y + e)], style)
                    }))
                    .map_err(err)?;
                chart
                    .draw_series(pts.iter().filter(|p| p.2 > 0.0).flat_map(|&(x, y, e)| {
                        let lo = if log_y && y - e <= 0.0 { floor } else { y - e };
                        [lo, y + e].map(move |v| {
                            EmptyElement::at((x, v))
                                + PathElement::new(vec![(-4, 0), (4, 0)], style)
                        })
                    }))
                    .map_err(err)?;
            }
            let drawn = if self.opts.lines && pts.len() > 1 {
                chart
                    .draw_series(LineSeries::new(
                        pts.iter().map(|p| (p.0, p.1)),
                        c.stroke_width(2),
                    ))
                    .map_err(err)?
            } else {
                chart
                    .draw_series(pts.iter().map(|p| Circle::new((p.0, p.1), 4, c.filled())))
                    .map_err(err)?
            };
            if !s.label.is_empty() {
                let lines = self.opts.lines;
                drawn.label(&s.label).legend(move |(x, y)| {
                    if lines {
                        PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)).into_dyn()
                    } else {
                        Circle::new((x + 10, y), 4, c.filled()).into_dyn()
                    }
                });
                legend = true;
            }
            if self.opts.markers && self.opts.lines {
                chart
                    .draw_series(pts.iter().map(|p| Circle::new((p.0, p.1), 4, c.filled())))
                    .map_err(err)?;
            }
        }
        if legend {
            draw_legend(&mut chart, self.corner.clone())?;
        }
        Ok(())
    }
}

/// A log10 axis over lo..hi (lo > 0) with readable ticks: powers of ten over wide ranges,
/// 1-2-5 steps over a few decades, and plain nice steps within less than a decade.
pub struct LogAxis {
    lo: f64,
    hi: f64,
}

impl LogAxis {
    pub fn new((lo, hi): (f64, f64)) -> Self {
        let lo = if lo > 0.0 { lo } else { 1e-12 };
        let hi = if hi > lo { hi } else { lo * 10.0 };
        LogAxis { lo, hi }
    }
    fn ticks(&self) -> Vec<f64> {
        let (a, b) = (self.lo.log10(), self.hi.log10());
        let span = b - a;
        let inside = |v: &f64| *v >= self.lo * (1.0 - 1e-9) && *v <= self.hi * (1.0 + 1e-9);
        if span < 1.0 {
            // Within a decade: a nice linear step giving 3..8 ticks.
            let raw = (self.hi - self.lo) / 5.0;
            let mag = 10f64.powf(raw.log10().floor());
            let step = [1.0, 2.0, 2.5, 5.0, 10.0]
                .iter()
                .map(|m| m * mag)
                .find(|st| (self.hi - self.lo) / st <= 7.0)
                .unwrap_or(10.0 * mag);
            let mut v = (self.lo / step).ceil() * step;
            let mut out = Vec::new();
            while v <= self.hi * (1.0 + 1e-9) && out.len() < 20 {
                out.push(v);
                v += step;
            }
            return out;
        }
        let mults: &[f64] = if span <= 2.5 {
            &[1.0, 2.0, 5.0]
        } else {
            &[1.0]
        };
        let every = if span > 8.0 {
            (span / 6.0).ceil() as i32
        } else {
            1
        };
        let mut out = Vec::new();
        for k in (a.floor() as i32)..=(b.ceil() as i32) {
            if k.rem_euclid(every) != 0 {
                continue;
            }
            for m in mults {
                let v = m * 10f64.powi(k);
                if inside(&v) {
                    out.push(v);
                }
            }
        }
        out
    }
    fn minor(&self) -> Vec<f64> {
        let (a, b) = (self.lo.log10(), self.hi.log10());
        if !(1.0..=6.0).contains(&(b - a)) {
            return Vec::new();
        }
        let mut out = Vec::new();
        for k in (a.floor() as i32)..=(b.ceil() as i32) {
            for m in 2..10 {
                let v = m as f64 * 10f64.powi(k);
                if v >= self.lo && v <= self.hi {
                    out.push(v);
                }
            }
        }
        out
    }
}

impl Ranged for LogAxis {
    type FormatOption = NoDefaultFormatting;
    type ValueType = f64;
    fn map(&self, value: &f64, limit: (i32, i32)) -> i32 {
        let v = if *value > 0.0 { *value } else { self.lo * 1e-3 };
        let f = (v.log10() - self.lo.log10()) / (self.hi.log10() - self.lo.log10());
        limit.0 + (f * (limit.1 - limit.0) as f64).round() as i32
    }
    fn key_points<Hint: KeyPointHint>(&self, hint: Hint) -> Vec<f64> {
        if hint.weight().allow_light_points() {
            self.minor()
        } else {
            self.ticks()
        }
    }
    fn range(&self) -> std::ops::Range<f64> {
        self.lo..self.hi
    }
}

impl ValueFormatter<f64> for LogAxis {
    fn format(value: &f64) -> String {
        tick(*value)
    }
}

/// A linear x axis over -0.5..n-0.5 with one tick per category centre (0, 1, .., n-1).
pub struct CategoryAxis {
    n: usize,
}

impl CategoryAxis {
    fn inner(&self) -> RangedCoordf64 {
        (-0.5..self.n as f64 - 0.5).into()
    }
}

impl Ranged for CategoryAxis {
    type FormatOption = NoDefaultFormatting;
    type ValueType = f64;
    fn map(&self, value: &f64, limit: (i32, i32)) -> i32 {
        self.inner().map(value, limit)
    }
    fn key_points<Hint: KeyPointHint>(&self, hint: Hint) -> Vec<f64> {
        if hint.weight().allow_light_points() {
            Vec::new()
        } else {
            (0..self.n).map(|i| i as f64).collect()
        }
    }
    fn range(&self) -> std::ops::Range<f64> {
        -0.5..self.n as f64 - 0.5
    }
}

impl ValueFormatter<f64> for CategoryAxis {
    fn format(value: &f64) -> String {
        tick(*value)
    }
}

fn category_chart<'a, 'b>(
    root: &'a Area<'b>,
    labels: &Labels,
    categories: &[String],
    y_hi: f64,
) -> anyhow::Result<ChartContext<'a, BitMapBackend<'b>, Cartesian2d<CategoryAxis, RangedCoordf64>>>
{
    let n = categories.len().max(1);
    let longest = categories
        .iter()
        .map(|c| c.chars().count())
        .max()
        .unwrap_or(0);
    // Long category names: smaller tick font.
    let tick_size = if longest * n > 90 { 12 } else { 15 };
    let mut chart = ChartBuilder::on(root)
        .caption(&labels.title, title_font(&labels.title, WIDTH))
        .margin(15)
        .x_label_area_size(55)
        .y_label_area_size(80)
        .build_cartesian_2d(CategoryAxis { n }, 0.0..y_hi)
        .map_err(err)?;
    let cats: Vec<String> = categories.to_vec();
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_desc(&labels.x)
        .y_desc(&labels.y)
        .x_label_style(font(tick_size))
        .y_label_style(font(15))
        .axis_desc_style(font(17))
        .x_label_formatter(&|v| {
            let i = v.round();
            if (v - i).abs() < 1e-6 && i >= 0.0 {
                cats.get(i as usize).cloned().unwrap_or_default()
            } else {
                String::new()
            }
        })
        .y_label_formatter(&|v| tick(*v))
        .bold_line_style(RGBColor(210, 210, 210))
        .light_line_style(RGBColor(244, 244, 244))
        .draw()
        .map_err(err)?;
    Ok(chart)
}

/// Grouped bars: one group per category, one bar per series (with optional error bars).
pub fn grouped_bars(
    path: &Path,
    labels: &Labels,
    categories: &[String],
    series: &[BarSeries],
) -> anyhow::Result<()> {
    render(path, |root| {
        let n = series.len().max(1);
        let top = series
            .iter()
            .flat_map(|s| {
                s.values.iter().enumerate().map(|(i, v)| {
                    v + s
                        .err
                        .as_ref()
                        .and_then(|e| e.get(i).copied())
                        .filter(|e| e.is_finite())
                        .unwrap_or(0.0)
                })
            })
            .filter(|v| v.is_finite())
            .fold(0.0f64, f64::max);
        // Room above the bars for the legend.
        let y_hi = if top > 0.0 { top * 1.25 } else { 1.0 };
        let mut chart = category_chart(root, labels, categories, y_hi)?;
        let group = 0.8;
        let w = group / n as f64;
        for (j, s) in series.iter().enumerate() {
            let c = s.color.map(rgb).unwrap_or_else(|| color(j));
            let x0 = |i: usize| i as f64 - group / 2.0 + j as f64 * w;
            let drawn = chart
                .draw_series(
                    s.values
                        .iter()
                        .enumerate()
                        .filter(|(_, v)| v.is_finite())
                        .map(|(i, &v)| {
                            Rectangle::new(
                                [(x0(i) + 0.05 * w, 0.0), (x0(i) + 0.95 * w, v)],
                                c.filled(),
                            )
                        }),
                )
                .map_err(err)?;
            drawn
                .label(&s.label)
                .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 16, y + 6)], c.filled()));
            if let Some(e) = &s.err {
                let style = BLACK.stroke_width(1);
                let bars: Vec<(f64, f64, f64)> = s
                    .values
                    .iter()
                    .zip(e)
                    .enumerate()
                    .filter(|(_, (v, e))| v.is_finite() && e.is_finite() && **e > 0.0)
                    .map(|(i, (&v, &e))| (x0(i) + w / 2.0, (v - e).max(0.0), v + e))
                    .collect();
                chart
                    .draw_series(
                        bars.iter()
                            .map(|&(xc, lo, hi)| PathElement::new(vec![(xc, lo), (xc, hi)], style)),
                    )
                    .map_err(err)?;
                chart
                    .draw_series(bars.iter().flat_map(|&(xc, lo, hi)| {
                        [lo, hi].map(move |v| {
                            EmptyElement::at((xc, v))
                                + PathElement::new(vec![(-4, 0), (4, 0)], style)
                        })
                    }))
                    .map_err(err)?;
            }
        }
        draw_legend(&mut chart, SeriesLabelPosition::UpperRight)?;
        Ok(())
    })
}

/// Stacked bars: one bar per category, `layers` stacked bottom to top (the first at the
/// bottom). Use [`BALANCING_RED`] as the colour of a balancing layer.
pub fn stacked_bars(
    path: &Path,
    labels: &Labels,
    categories: &[String],
    layers: &[BarSeries],
) -> anyhow::Result<()> {
    render(path, |root| {
        let n = categories.len();
        let totals: Vec<f64> = (0..n)
            .map(|i| {
                layers
                    .iter()
                    .map(|l| {
                        l.values
                            .get(i)
                            .copied()
                            .filter(|v| v.is_finite())
                            .unwrap_or(0.0)
                    })
                    .sum()
            })
            .collect();
        let top = totals.iter().copied().fold(0.0f64, f64::max);
        let y_hi = if top > 0.0 { top * 1.25 } else { 1.0 };
        let mut chart = category_chart(root, labels, categories, y_hi)?;
        let mut base = vec![0.0; n];
        for (j, l) in layers.iter().enumerate() {
            let c = l.color.map(rgb).unwrap_or_else(|| color(j));
            let bars: Vec<_> = (0..n)
                .map(|i| {
                    let v = l
                        .values
                        .get(i)
                        .copied()
                        .filter(|v| v.is_finite())
                        .unwrap_or(0.0);
                    let r = Rectangle::new(
                        [(i as f64 - 0.35, base[i]), (i as f64 + 0.35, base[i] + v)],
                        c.filled(),
                    );
                    base[i] += v;
                    r
                })
                .collect();
            chart
                .draw_series(bars)
                .map_err(err)?
                .label(&l.label)
                .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 16, y + 6)], c.filled()));
        }
        draw_legend(&mut chart, SeriesLabelPosition::UpperRight)?;
        Ok(())
    })
}

/// A 2D scatter of particles coloured by rank, equal aspect ratio, with a legend of ranks
/// (to the right of the plot; at most 32 entries listed).
pub fn particles_by_rank(
    path: &Path,
    title: &str,
    x: &[f64],
    y: &[f64],
    rank: &[u32],
    x_label: &str,
    y_label: &str,
) -> anyhow::Result<()> {
    anyhow::ensure!(
        x.len() == y.len() && x.len() == rank.len(),
        "particles_by_rank: x, y and rank differ in length"
    );
    render(path, |root| {
        let (plot, side) = root.split_horizontally(WIDTH - 130);
        let xr = axis_range(x.iter().copied(), false, false);
        let yr = axis_range(y.iter().copied(), false, false);
        // Plot area in pixels (the builder's areas below), to equalise the scales.
        let (caption, margin, xa, ya) = (40.0, 15.0, 55.0, 80.0);
        let pw = (WIDTH - 130) as f64 - 2.0 * margin - ya;
        let ph = HEIGHT as f64 - 2.0 * margin - xa - caption;
        let (mut x0, mut x1, mut y0, mut y1) = (xr.0, xr.1, yr.0, yr.1);
        let sx = (x1 - x0) / pw;
        let sy = (y1 - y0) / ph;
        if sx > sy {
            let c = 0.5 * (y0 + y1);
            let h = sx * ph * 0.5;
            (y0, y1) = (c - h, c + h);
        } else {
            let c = 0.5 * (x0 + x1);
            let h = sy * pw * 0.5;
            (x0, x1) = (c - h, c + h);
        }
        let mut chart = ChartBuilder::on(&plot)
            .caption(title, title_font(title, WIDTH - 130))
            .margin(margin as i32)
            .x_label_area_size(xa as i32)
            .y_label_area_size(ya as i32)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc(y_label)
            .label_style(font(15))
            .axis_desc_style(font(17))
            .x_label_formatter(&|v| tick(*v))
            .y_label_formatter(&|v| tick(*v))
            .light_line_style(RGBColor(240, 240, 240))
            .bold_line_style(RGBColor(215, 215, 215))
            .draw()
            .map_err(err)?;
        let size = if x.len() > 20_000 {
            1
        } else if x.len() > 2_000 {
            2
        } else {
            3
        };
        chart
            .draw_series(
                x.iter()
                    .zip(y)
                    .zip(rank)
                    .filter(|((a, b), _)| a.is_finite() && b.is_finite())
                    .map(|((&a, &b), &r)| {
                        Circle::new((a, b), size, rank_color(r as usize).filled())
                    }),
            )
            .map_err(err)?;
        let mut ranks: Vec<u32> = rank.to_vec();
        ranks.sort_unstable();
        ranks.dedup();
        side.draw(&Text::new("rank", (10, 50), font(17)))
            .map_err(err)?;
        let rows = ranks.len().min(32);
        for (k, r) in ranks.iter().take(rows).enumerate() {
            let yy = 80 + k as i32 * 15;
            side.draw(&Rectangle::new(
                [(12, yy - 5), (24, yy + 5)],
                rank_color(*r as usize).filled(),
            ))
            .map_err(err)?;
            side.draw(&Text::new(r.to_string(), (32, yy - 7), font(13)))
                .map_err(err)?;
        }
        if ranks.len() > rows {
            side.draw(&Text::new(
                format!("… {} ranks", ranks.len()),
                (12, 80 + rows as i32 * 15),
                font(13),
            ))
            .map_err(err)?;
        }
        Ok(())
    })
}

/// A scatter of `points` (x, y) with the points flagged in `front` joined by a line (sorted by
/// x) and annotated with their `labels` (other points are drawn grey, unlabelled).
pub fn pareto_chart(
    path: &Path,
    labels: &Labels,
    points: &[(f64, f64)],
    front: &[bool],
    point_labels: &[String],
    opts: LineOptions,
    floor: Option<(f64, &str)>,
) -> anyhow::Result<()> {
    let mut others = Series::new("dominated runs", Vec::new(), Vec::new());
    let mut best = Series::new("Pareto front", Vec::new(), Vec::new());
    let mut notes: Vec<(f64, f64, String, bool)> = Vec::new();
    for (i, &(x, y)) in points.iter().enumerate() {
        if front.get(i).copied().unwrap_or(false) {
            best.x.push(x);
            best.y.push(y);
            notes.push((
                x,
                y,
                point_labels.get(i).cloned().unwrap_or_default(),
                false,
            ));
        } else {
            others.x.push(x);
            others.y.push(y);
        }
    }
    render(path, |root| {
        let all: Vec<(f64, f64, f64)> = others.points().into_iter().chain(best.points()).collect();
        let fx = floor
            .map(|f| f.0)
            .filter(|x| x.is_finite() && (!opts.log_x || *x > 0.0));
        let xr = axis_range(all.iter().map(|p| p.0).chain(fx), opts.log_x, false);
        let yr = headroom(
            axis_range(all.iter().map(|p| p.1), opts.log_y, false),
            opts.log_y,
        );
        let corner = emptiest_corner(
            &all.iter()
                .map(|p| {
                    (
                        normalise(p.0, xr, opts.log_x),
                        normalise(p.1, yr, opts.log_y),
                    )
                })
                .collect::<Vec<_>>(),
        );
        // Labels of points in the right half are drawn to their left.
        for n in notes.iter_mut() {
            n.3 = normalise(n.0, xr, opts.log_x) > 0.55;
        }
        let ctx = ParetoCtx {
            labels,
            others: &others,
            best: &best,
            notes: &notes,
            opts,
            corner,
            floor: fx.map(|x| (x, floor.map(|f| f.1).unwrap_or(""), yr)),
        };
        match (opts.log_x, opts.log_y) {
            (false, false) => ctx.draw(root, xr.0..xr.1, yr.0..yr.1),
            (true, false) => ctx.draw(root, LogAxis::new(xr), yr.0..yr.1),
            (false, true) => ctx.draw(root, xr.0..xr.1, LogAxis::new(yr)),
            (true, true) => ctx.draw(root, LogAxis::new(xr), LogAxis::new(yr)),
        }
    })
}

struct ParetoCtx<'a> {
    labels: &'a Labels,
    others: &'a Series,
    best: &'a Series,
    notes: &'a [(f64, f64, String, bool)],
    opts: LineOptions,
    corner: SeriesLabelPosition,
    /// A vertical line at this x (the error floor), its legend label and the y range.
    floor: Option<(f64, &'a str, (f64, f64))>,
}

impl ParetoCtx<'_> {
    fn draw<X, Y>(&self, root: &Area, x: X, y: Y) -> anyhow::Result<()>
    where
        X: AsRangedCoord<Value = f64>,
        Y: AsRangedCoord<Value = f64>,
        X::CoordDescType: ValueFormatter<f64>,
        Y::CoordDescType: ValueFormatter<f64>,
    {
        let mut chart = xy_chart(root, self.labels, x, y)?;
        let keep = |p: &(f64, f64, f64)| {
            (!self.opts.log_x || p.0 > 0.0) && (!self.opts.log_y || p.1 > 0.0)
        };
        if let Some((x, label, (y0, y1))) = self.floor {
            let red = RGBColor(BALANCING_RED.0, BALANCING_RED.1, BALANCING_RED.2);
            chart
                .draw_series(LineSeries::new([(x, y0), (x, y1)], red.stroke_width(1)))
                .map_err(err)?
                .label(label)
                .legend(move |(lx, ly)| PathElement::new(vec![(lx, ly), (lx + 20, ly)], red));
        }
        let grey = RGBColor(150, 150, 150);
        let o: Vec<_> = self.others.points().into_iter().filter(keep).collect();
        if !o.is_empty() {
            chart
                .draw_series(o.iter().map(|p| Circle::new((p.0, p.1), 4, grey.filled())))
                .map_err(err)?
                .label(&self.others.label)
                .legend(move |(x, y)| Circle::new((x + 10, y), 4, grey.filled()));
        }
        let mut b: Vec<_> = self.best.points().into_iter().filter(keep).collect();
        b.sort_by(|p, q| p.0.total_cmp(&q.0));
        let c = color(0);
        if !b.is_empty() {
            chart
                .draw_series(LineSeries::new(
                    b.iter().map(|p| (p.0, p.1)),
                    c.stroke_width(2),
                ))
                .map_err(err)?
                .label(&self.best.label)
                .legend(move |(x, y)| {
                    EmptyElement::at((x, y))
                        + PathElement::new(vec![(0, 0), (20, 0)], c.stroke_width(2))
                        + Circle::new((10, 0), 4, c.filled())
                });
            chart
                .draw_series(b.iter().map(|p| Circle::new((p.0, p.1), 5, c.filled())))
                .map_err(err)?;
        }
        let notes = self
            .notes
            .iter()
            .filter(|(x, y, _, _)| keep(&(*x, *y, 0.0)) && x.is_finite() && y.is_finite());
        chart
            .draw_series(notes.map(|(x, y, s, left)| {
                let (h, dx) = if *left {
                    (HPos::Right, -7)
                } else {
                    (HPos::Left, 7)
                };
                EmptyElement::at((*x, *y))
                    + Text::new(s.clone(), (dx, -5), font(12).pos(Pos::new(h, VPos::Bottom)))
            }))
            .map_err(err)?;
        draw_legend(&mut chart, self.corner.clone())?;
        Ok(())
    }
}
