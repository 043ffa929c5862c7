//! What every chart is framed by: the titled chart area with its label margins, the house mesh
//! (axis descriptions, tick labels, grid), the legend box, error bars; and [`XyFrame`], the one
//! set-up of the x-y charts (data ranges with room for the legend, linear or log axes, the
//! legend in the emptiest corner) that the line, time-series and Pareto charts draw into.

use super::axes::{axis_range, headroom, normalise, tick_label, XyAxis};
use super::render::{err, Area, WIDTH};
use super::series::{Labels, LineOptions};
use super::style::{font, title_font, GRID};
use plotters::chart::MeshStyle;
use plotters::coord::ranged1d::{AsRangedCoord, Ranged, ValueFormatter};
use plotters::prelude::*;

/// Outer margin and the room for the x and y tick labels and descriptions, pixels.
pub(super) const MARGIN: u32 = 15;
pub(super) const X_LABEL_AREA: u32 = 55;
pub(super) const Y_LABEL_AREA: u32 = 80;

/// An x-y chart on the bitmap backend.
pub(super) type XyChart<'a, 'b, X, Y> = ChartContext<'a, BitMapBackend<'b>, Cartesian2d<X, Y>>;

/// A chart with `title` (its font fitted to `width` pixels) over the axes `x`, `y`, with the
/// house margins.
pub(super) fn titled_chart<'a, 'b, X, Y>(
    area: &'a Area<'b>,
    title: &str,
    width: u32,
    x: X,
    y: Y,
) -> anyhow::Result<XyChart<'a, 'b, X::CoordDescType, Y::CoordDescType>>
where
    X: AsRangedCoord,
    Y: AsRangedCoord,
{
    ChartBuilder::on(area)
        .caption(title, title_font(title, width))
        .margin(MARGIN)
        .x_label_area_size(X_LABEL_AREA)
        .y_label_area_size(Y_LABEL_AREA)
        .build_cartesian_2d(x, y)
        .map_err(err)
}

/// The house mesh, not yet drawn: axis descriptions, 15 px tick labels by [`tick_label`],
/// 17 px descriptions, the [`GRID`] greys. A chart changes what differs before `draw()`.
pub(super) fn house_mesh<'a, 'b, 'c, X, Y>(
    chart: &'c mut XyChart<'a, 'b, X, Y>,
    x_desc: &str,
    y_desc: &str,
) -> MeshStyle<'a, 'c, X, Y, BitMapBackend<'b>>
where
    X: Ranged<ValueType = f64> + ValueFormatter<f64>,
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    let mut mesh = chart.configure_mesh();
    mesh.x_desc(x_desc)
        .y_desc(y_desc)
        .label_style(font(15))
        .axis_desc_style(font(17))
        .x_label_formatter(&tick_label)
        .y_label_formatter(&tick_label)
        .light_line_style(GRID.0)
        .bold_line_style(GRID.1);
    mesh
}

/// The house legend box (white, translucent, grey border) at `pos`.
pub(super) fn draw_legend<'b: 'a, 'a, CT: CoordTranslate>(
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

/// Error bars at (x, lo, hi): a vertical line with a short cap at each end.
pub(super) fn error_bars<X, Y>(
    chart: &mut XyChart<'_, '_, X, Y>,
    bars: &[(f64, f64, f64)],
    style: ShapeStyle,
) -> anyhow::Result<()>
where
    X: Ranged<ValueType = f64>,
    Y: Ranged<ValueType = f64>,
{
    chart
        .draw_series(
            bars.iter()
                .map(|&(x, lo, hi)| PathElement::new(vec![(x, lo), (x, hi)], style)),
        )
        .map_err(err)?;
    chart
        .draw_series(bars.iter().flat_map(|&(x, lo, hi)| {
            [lo, hi].map(move |v| {
                EmptyElement::at((x, v)) + PathElement::new(vec![(-4, 0), (4, 0)], style)
            })
        }))
        .map_err(err)?;
    Ok(())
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

/// The chart the x-y charts draw into: both axes linear or log as their [`XyFrame`] says.
pub(super) type XyPlot<'a, 'b> = XyChart<'a, 'b, XyAxis, XyAxis>;

/// The set-up shared by the x-y charts: padded ranges (the y range with room above for the
/// legend), which axes are logarithmic, and the legend corner.
pub(super) struct XyFrame {
    pub x: (f64, f64),
    pub y: (f64, f64),
    pub log_x: bool,
    pub log_y: bool,
    pub corner: SeriesLabelPosition,
}

impl XyFrame {
    /// The frame around the x values `xs` and y values `ys`, the legend placed away from
    /// `points`.
    pub fn new(
        opts: LineOptions,
        xs: impl Iterator<Item = f64>,
        ys: impl Iterator<Item = f64>,
        points: impl Iterator<Item = (f64, f64)>,
    ) -> Self {
        let mut frame = XyFrame {
            x: axis_range(xs, opts.log_x, false),
            y: headroom(axis_range(ys, opts.log_y, false), opts.log_y),
            log_x: opts.log_x,
            log_y: opts.log_y,
            corner: SeriesLabelPosition::UpperRight,
        };
        let normalised: Vec<(f64, f64)> = points.map(|p| frame.normalise(p)).collect();
        frame.corner = emptiest_corner(&normalised);
        frame
    }

    /// Where a point sits in the frame, (0, 0) at the lower left and (1, 1) at the upper right.
    pub fn normalise(&self, (x, y): (f64, f64)) -> (f64, f64) {
        (
            normalise(x, self.x, self.log_x),
            normalise(y, self.y, self.log_y),
        )
    }

    /// True when the point can be drawn (positive on a log axis).
    pub fn shows(&self, x: f64, y: f64) -> bool {
        (!self.log_x || x > 0.0) && (!self.log_y || y > 0.0)
    }

    /// The titled chart on the frame's axes with the house mesh drawn: ready for the layers.
    pub fn chart<'a, 'b>(
        &self,
        root: &'a Area<'b>,
        labels: &Labels,
    ) -> anyhow::Result<XyPlot<'a, 'b>> {
        let x = XyAxis::new(self.x, self.log_x);
        let y = XyAxis::new(self.y, self.log_y);
        let mut chart = titled_chart(root, &labels.title, WIDTH, x, y)?;
        house_mesh(&mut chart, &labels.x, &labels.y)
            .draw()
            .map_err(err)?;
        Ok(chart)
    }

    /// The legend of what the layers labelled, in the frame's corner.
    pub fn legend<'b: 'a, 'a>(&self, chart: &mut XyPlot<'a, 'b>) -> anyhow::Result<()> {
        draw_legend(chart, self.corner.clone())
    }
}
