//! Line charts: labelled series of points (joined or not, with optional y error bars) against
//! x, and the same against time with vertical event markers (rebalances).

use super::frame::{error_bars, XyFrame, XyPlot};
use super::render::{err, render};
use super::series::{Labels, LineOptions, Series};
use super::style::{color, rgb, BALANCING_RED};
use plotters::prelude::*;
use std::path::Path;

/// A line / scatter chart of several labelled series, optional y error bars and log axes.
pub fn line_chart(
    path: &Path,
    labels: &Labels,
    series: &[Series],
    opts: LineOptions,
) -> anyhow::Result<()> {
    time_series(path, labels, series, &[], "", opts)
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
        let pts: Vec<(f64, f64, f64)> = series.iter().flat_map(|s| s.points()).collect();
        let frame = XyFrame::new(
            opts,
            pts.iter().map(|p| p.0).chain(events.iter().copied()),
            pts.iter().flat_map(|p| [p.1 - p.2, p.1 + p.2, p.1]),
            pts.iter().map(|p| (p.0, p.1)),
        );
        let mut chart = frame.chart(root, labels)?;
        if draw_lines(&mut chart, &frame, series, opts, events, event_label)? {
            frame.legend(&mut chart)?;
        }
        Ok(())
    })
}

/// The layers of a line chart: event markers first (under the data), then per series its
/// error bars, line or markers. True when anything went into the legend.
fn draw_lines<'b: 'a, 'a>(
    chart: &mut XyPlot<'a, 'b>,
    frame: &XyFrame,
    series: &[Series],
    opts: LineOptions,
    events: &[f64],
    event_label: &str,
) -> anyhow::Result<bool> {
    let mut legend = false;
    if !events.is_empty() {
        let width = if events.len() > 10 { 1 } else { 2 };
        let style = rgb(BALANCING_RED).mix(0.55).stroke_width(width);
        let (lo, hi) = frame.y;
        let mut first = true;
        for &t in events {
            let s = chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(t, lo), (t, hi)],
                    style,
                )))
                .map_err(err)?;
            if first && !event_label.is_empty() {
                s.label(event_label)
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
                legend = true;
            }
            first = false;
        }
    }
    for (i, s) in series.iter().enumerate() {
        let c = color(i);
        let mut pts = s.points();
        pts.retain(|p| frame.shows(p.0, p.1));
        pts.sort_by(|a, b| a.0.total_cmp(&b.0));
        if s.y_err.is_some() {
            // On a log axis a bar reaching zero or below ends at the bottom of the frame.
            let bars: Vec<(f64, f64, f64)> = pts
                .iter()
                .filter(|p| p.2 > 0.0)
                .map(|&(x, y, e)| {
                    let lo = if opts.log_y && y - e <= 0.0 {
                        frame.y.0
                    } else {
                        y - e
                    };
                    (x, lo, y + e)
                })
                .collect();
            error_bars(chart, &bars, c.stroke_width(1))?;
        }
        let drawn = if opts.lines && pts.len() > 1 {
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
            let lines = opts.lines;
            drawn.label(&s.label).legend(move |(x, y)| {
                if lines {
                    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)).into_dyn()
                } else {
                    Circle::new((x + 10, y), 4, c.filled()).into_dyn()
                }
            });
            legend = true;
        }
        if opts.markers && opts.lines {
            chart
                .draw_series(pts.iter().map(|p| Circle::new((p.0, p.1), 4, c.filled())))
                .map_err(err)?;
        }
    }
    Ok(legend)
}
