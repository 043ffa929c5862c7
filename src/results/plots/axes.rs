//! Axis ranges and ticks: the padded range of the data (linear or log), the [`LogAxis`] with
//! readable decade ticks, [`XyAxis`] (linear or log, chosen at run time), the
//! [`CategoryAxis`] of the bar charts, and the tick label text.

use crate::results::format::{self, Digits};
use plotters::coord::ranged1d::{KeyPointHint, NoDefaultFormatting, Ranged, ValueFormatter};
use plotters::coord::types::RangedCoordf64;

/// A padded axis range over `values`: linear 5 % each side, log a tenth of a decade; values
/// that cannot be shown on a log axis (<= 0) are ignored. Degenerate ranges are widened.
pub(super) fn axis_range(
    values: impl Iterator<Item = f64>,
    log: bool,
    from_zero: bool,
) -> (f64, f64) {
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
pub(super) fn headroom((lo, hi): (f64, f64), log: bool) -> (f64, f64) {
    if log {
        (
            lo,
            10f64.powf(hi.log10() + 0.25 * (hi.log10() - lo.log10())),
        )
    } else {
        (lo, hi + 0.25 * (hi - lo))
    }
}

/// Where `v` sits on the axis `(lo, hi)`, 0 at lo and 1 at hi (a value <= 0 on a log axis: 0).
pub(super) fn normalise(v: f64, (lo, hi): (f64, f64), log: bool) -> f64 {
    if log {
        if v <= 0.0 {
            return 0.0;
        }
        (v.log10() - lo.log10()) / (hi.log10() - lo.log10())
    } else {
        (v - lo) / (hi - lo)
    }
}

/// Tick labels: short, without trailing noise.
pub(super) fn tick(v: f64) -> String {
    // Tick positions computed as multiples of a step carry rounding noise around zero.
    if v.abs() < 1e-13 {
        return "0".into();
    }
    format::number(v, Digits::Short(5))
}

/// [`tick`] in the form plotters' label formatters take.
pub(super) fn tick_label(v: &f64) -> String {
    tick(*v)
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

/// A linear or logarithmic axis, chosen per axis at run time: the x-y charts are then one
/// chart type whatever their scales.
pub enum XyAxis {
    Linear(RangedCoordf64),
    Log(LogAxis),
}

impl XyAxis {
    pub fn new((lo, hi): (f64, f64), log: bool) -> Self {
        if log {
            XyAxis::Log(LogAxis::new((lo, hi)))
        } else {
            XyAxis::Linear((lo..hi).into())
        }
    }
}

impl Ranged for XyAxis {
    type FormatOption = NoDefaultFormatting;
    type ValueType = f64;
    fn map(&self, value: &f64, limit: (i32, i32)) -> i32 {
        match self {
            XyAxis::Linear(a) => a.map(value, limit),
            XyAxis::Log(a) => a.map(value, limit),
        }
    }
    fn key_points<Hint: KeyPointHint>(&self, hint: Hint) -> Vec<f64> {
        match self {
            XyAxis::Linear(a) => a.key_points(hint),
            XyAxis::Log(a) => a.key_points(hint),
        }
    }
    fn range(&self) -> std::ops::Range<f64> {
        match self {
            XyAxis::Linear(a) => a.range(),
            XyAxis::Log(a) => a.range(),
        }
    }
}

impl ValueFormatter<f64> for XyAxis {
    fn format(value: &f64) -> String {
        tick(*value)
    }
}

/// A linear x axis over -0.5..n-0.5 with one tick per category centre (0, 1, .., n-1).
pub struct CategoryAxis {
    pub(super) n: usize,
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
