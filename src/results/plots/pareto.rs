//! The Pareto chart: a scatter of (error, speed) points with the non-dominated ones joined
//! and labelled, the dominated ones grey, and an optional vertical line (the error floor).

use super::frame::{XyFrame, XyPlot};
use super::render::{err, render};
use super::series::{Labels, LineOptions, Series};
use super::style::{color, font, rgb, BALANCING_RED};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::Path;

/// A label of a front point: where it is, its text, and whether it goes to the left.
struct Note {
    x: f64,
    y: f64,
    text: String,
    left: bool,
}

/// A scatter of `points` (x, y) with the points flagged in `front` joined by a line (sorted by
/// x) and annotated with their `labels` (other points are drawn grey, unlabelled); `floor`, a
/// vertical red line at x with its legend label.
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
    let mut notes: Vec<Note> = Vec::new();
    for (i, &(x, y)) in points.iter().enumerate() {
        if front.get(i).copied().unwrap_or(false) {
            best.x.push(x);
            best.y.push(y);
            notes.push(Note {
                x,
                y,
                text: point_labels.get(i).cloned().unwrap_or_default(),
                left: false,
            });
        } else {
            others.x.push(x);
            others.y.push(y);
        }
    }
    render(path, |root| {
        let all: Vec<(f64, f64, f64)> = others.points().into_iter().chain(best.points()).collect();
        let floor = floor.filter(|f| f.0.is_finite() && (!opts.log_x || f.0 > 0.0));
        let frame = XyFrame::new(
            opts,
            all.iter().map(|p| p.0).chain(floor.map(|f| f.0)),
            all.iter().map(|p| p.1),
            all.iter().map(|p| (p.0, p.1)),
        );
        // Labels of points in the right half are drawn to their left.
        for n in notes.iter_mut() {
            n.left = frame.normalise((n.x, n.y)).0 > 0.55;
        }
        let mut chart = frame.chart(root, labels)?;
        draw_front(&mut chart, &frame, &others, &best, &notes, floor)?;
        // The legend always: it names the grey points and the front even when one is empty.
        frame.legend(&mut chart)
    })
}

/// The layers of a Pareto chart: the floor line, the dominated points, the front, its labels.
fn draw_front<'b: 'a, 'a>(
    chart: &mut XyPlot<'a, 'b>,
    frame: &XyFrame,
    others: &Series,
    best: &Series,
    notes: &[Note],
    floor: Option<(f64, &str)>,
) -> anyhow::Result<()> {
    if let Some((x, label)) = floor {
        let red = rgb(BALANCING_RED);
        let (y0, y1) = frame.y;
        chart
            .draw_series(LineSeries::new([(x, y0), (x, y1)], red.stroke_width(1)))
            .map_err(err)?
            .label(label)
            .legend(move |(lx, ly)| PathElement::new(vec![(lx, ly), (lx + 20, ly)], red));
    }
    let grey = RGBColor(150, 150, 150);
    let o: Vec<_> = others
        .points()
        .into_iter()
        .filter(|p| frame.shows(p.0, p.1))
        .collect();
    if !o.is_empty() {
        chart
            .draw_series(o.iter().map(|p| Circle::new((p.0, p.1), 4, grey.filled())))
            .map_err(err)?
            .label(&others.label)
            .legend(move |(x, y)| Circle::new((x + 10, y), 4, grey.filled()));
    }
    let mut b: Vec<_> = best
        .points()
        .into_iter()
        .filter(|p| frame.shows(p.0, p.1))
        .collect();
    b.sort_by(|p, q| p.0.total_cmp(&q.0));
    let c = color(0);
    if !b.is_empty() {
        chart
            .draw_series(LineSeries::new(
                b.iter().map(|p| (p.0, p.1)),
                c.stroke_width(2),
            ))
            .map_err(err)?
            .label(&best.label)
            .legend(move |(x, y)| {
                EmptyElement::at((x, y))
                    + PathElement::new(vec![(0, 0), (20, 0)], c.stroke_width(2))
                    + Circle::new((10, 0), 4, c.filled())
            });
        chart
            .draw_series(b.iter().map(|p| Circle::new((p.0, p.1), 5, c.filled())))
            .map_err(err)?;
    }
    let notes = notes
        .iter()
        .filter(|n| frame.shows(n.x, n.y) && n.x.is_finite() && n.y.is_finite());
    chart
        .draw_series(notes.map(|n| {
            let (h, dx) = if n.left {
                (HPos::Right, -7)
            } else {
                (HPos::Left, 7)
            };
            EmptyElement::at((n.x, n.y))
                + Text::new(
                    n.text.clone(),
                    (dx, -5),
                    font(12).pos(Pos::new(h, VPos::Bottom)),
                )
        }))
        .map_err(err)?;
    Ok(())
}
