//! Small chart primitives on plain data (no polars here), drawn with plotters into an
//! in-memory RGB buffer and written as PNG atomically. Every chart is [`WIDTH`] x [`HEIGHT`]
//! pixels, in the bundled DejaVu Sans.
//!
//! - [`line_chart`]: several labelled series of points (optionally joined), optional y error
//!   bars, optional log x / log y axes, a legend in the emptiest corner.
//! - [`time_series`]: lines against time with vertical event markers.
//! - [`bar_chart`]: categories x series, grouped (optional error bars) or stacked (e.g.
//!   simulation + balancing in red), see [`BarLayout`].
//! - [`pareto_chart`]: a scatter with its Pareto front joined and annotated.
//! - [`particles_by_rank`]: a 2D scatter coloured by rank, equal aspect ratio.
//!
//! The rooms: `series` (the data a chart takes), `style` (font, palettes, grid), `render`
//! (canvas and PNG), `axes` (ranges, log and category axes, tick text), `frame` (chart area,
//! mesh, legend, error bars and the x-y frame the line and Pareto charts share), then one
//! room per kind of chart.

mod axes;
mod bars;
mod frame;
mod lines;
mod pareto;
mod particles;
mod render;
mod series;
mod style;

pub use axes::{CategoryAxis, LogAxis};
pub use bars::{bar_chart, BarLayout};
pub use lines::{line_chart, time_series};
pub use pareto::pareto_chart;
pub use particles::particles_by_rank;
pub use render::{encode_png, HEIGHT, WIDTH};
pub use series::{BarSeries, Labels, LineOptions, Series};
pub use style::{color, ensure_font, Rgb, BALANCING_RED};
