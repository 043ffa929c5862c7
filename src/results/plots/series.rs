//! The plain data a chart takes: its title and axis labels, point series with optional error
//! bars, bar series, and the options of the x-y charts. No plotters types here, so the callers
//! build charts without knowing the drawing library.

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
    pub(super) fn points(&self) -> Vec<(f64, f64, f64)> {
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

/// Options of the x-y charts ([`super::line_chart`], [`super::time_series`],
/// [`super::pareto_chart`]).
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

/// One bar series (grouped) or layer (stacked) of [`super::bar_chart`]: a value per category.
#[derive(Clone, Debug, Default)]
pub struct BarSeries {
    pub label: String,
    pub values: Vec<f64>,
    pub err: Option<Vec<f64>>,
    /// Fixed colour (RGB); `None` takes the next palette colour.
    pub color: Option<super::Rgb>,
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
