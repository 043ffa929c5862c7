//! Bar charts over categories, in one of two layouts: grouped bars (one bar per series in each
//! category, optional error bars) or stacked bars (layers bottom to top, e.g. simulation then
//! balancing in red).

use super::axes::CategoryAxis;
use super::frame::{draw_legend, error_bars, house_mesh, titled_chart, XyChart};
use super::render::{err, render, Area, WIDTH};
use super::series::{BarSeries, Labels};
use super::style::{color, font, rgb};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use std::path::Path;

/// How a bar chart lays out its series in each category.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BarLayout {
    /// One bar per series side by side, with the series' error bars.
    Grouped,
    /// One bar, the series stacked bottom to top (the first at the bottom). Use
    /// [`super::BALANCING_RED`] as the colour of a balancing layer.
    Stacked,
}

/// Bars over `categories`: a value per category in each of `series`, laid out by `layout`,
/// values from 0 with room above for the legend.
pub fn bar_chart(
    path: &Path,
    labels: &Labels,
    categories: &[String],
    series: &[BarSeries],
    layout: BarLayout,
) -> anyhow::Result<()> {
    render(path, |root| {
        let n = categories.len();
        let top = match layout {
            // The tallest bar with its error bar.
            BarLayout::Grouped => series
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
                .fold(0.0f64, f64::max),
            // The tallest stack.
            BarLayout::Stacked => (0..n)
                .map(|i| series.iter().map(|l| stacked_value(l, i)).sum::<f64>())
                .fold(0.0f64, f64::max),
        };
        let mut chart = category_chart(root, labels, categories, top)?;
        match layout {
            BarLayout::Grouped => draw_grouped(&mut chart, series)?,
            BarLayout::Stacked => draw_stacked(&mut chart, n, series)?,
        }
        draw_legend(&mut chart, SeriesLabelPosition::UpperRight)?;
        Ok(())
    })
}

/// A bar chart on the category axis.
type BarPlot<'a, 'b> = XyChart<'a, 'b, CategoryAxis, RangedCoordf64>;

/// Grouped bars: in each category one bar per series, with its error bar.
fn draw_grouped<'b: 'a, 'a>(
    chart: &mut BarPlot<'a, 'b>,
    series: &[BarSeries],
) -> anyhow::Result<()> {
    let group = 0.8;
    let w = group / series.len().max(1) as f64;
    for (j, s) in series.iter().enumerate() {
        let c = layer_color(s, j);
        let x0 = |i: usize| i as f64 - group / 2.0 + j as f64 * w;
        chart
            .draw_series(
                s.values
                    .iter()
                    .enumerate()
                    .filter(|(_, v)| v.is_finite())
                    .map(|(i, &v)| {
                        Rectangle::new([(x0(i) + 0.05 * w, 0.0), (x0(i) + 0.95 * w, v)], c.filled())
                    }),
            )
            .map_err(err)?
            .label(&s.label)
            .legend(bar_legend(c));
        if let Some(e) = &s.err {
            let bars: Vec<(f64, f64, f64)> = s
                .values
                .iter()
                .zip(e)
                .enumerate()
                .filter(|(_, (v, e))| v.is_finite() && e.is_finite() && **e > 0.0)
                .map(|(i, (&v, &e))| (x0(i) + w / 2.0, (v - e).max(0.0), v + e))
                .collect();
            error_bars(chart, &bars, BLACK.stroke_width(1))?;
        }
    }
    Ok(())
}

/// A layer's value in category `i`; a missing or non-finite value stacks as 0.
fn stacked_value(l: &BarSeries, i: usize) -> f64 {
    l.values
        .get(i)
        .copied()
        .filter(|v| v.is_finite())
        .unwrap_or(0.0)
}

/// Stacked bars: in each of the `n` categories one bar, the layers bottom to top.
fn draw_stacked<'b: 'a, 'a>(
    chart: &mut BarPlot<'a, 'b>,
    n: usize,
    layers: &[BarSeries],
) -> anyhow::Result<()> {
    let mut base = vec![0.0; n];
    for (j, l) in layers.iter().enumerate() {
        let c = layer_color(l, j);
        let bars: Vec<_> = (0..n)
            .map(|i| {
                let v = stacked_value(l, i);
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
            .legend(bar_legend(c));
    }
    Ok(())
}

/// The colour of the `j`-th bar series: its own, else the `j`-th palette colour.
fn layer_color(s: &BarSeries, j: usize) -> RGBColor {
    s.color.map(rgb).unwrap_or_else(|| color(j))
}

/// The legend entry of a bar series: a small filled box.
fn bar_legend(c: RGBColor) -> impl Fn((i32, i32)) -> Rectangle<(i32, i32)> {
    move |(x, y)| Rectangle::new([(x, y - 6), (x + 16, y + 6)], c.filled())
}

/// The frame of a bar chart: categories along x (their names as tick labels, no vertical
/// grid), values from 0 up to a quarter above `top` (room for the legend).
fn category_chart<'a, 'b>(
    root: &'a Area<'b>,
    labels: &Labels,
    categories: &[String],
    top: f64,
) -> anyhow::Result<BarPlot<'a, 'b>> {
    let y_hi = if top > 0.0 { top * 1.25 } else { 1.0 };
    let n = categories.len().max(1);
    let longest = categories
        .iter()
        .map(|c| c.chars().count())
        .max()
        .unwrap_or(0);
    // Long category names: smaller tick font.
    let tick_size = if longest * n > 90 { 12 } else { 15 };
    let mut chart = titled_chart(root, &labels.title, WIDTH, CategoryAxis { n }, 0.0..y_hi)?;
    let name = |v: &f64| {
        let i = v.round();
        if (v - i).abs() < 1e-6 && i >= 0.0 {
            categories.get(i as usize).cloned().unwrap_or_default()
        } else {
            String::new()
        }
    };
    house_mesh(&mut chart, &labels.x, &labels.y)
        .disable_x_mesh()
        .x_label_style(font(tick_size))
        .x_label_formatter(&name)
        .draw()
        .map_err(err)?;
    Ok(chart)
}
