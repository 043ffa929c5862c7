//! The rank picture of a simulation: particles as dots coloured by their owning rank, at equal
//! scales on both axes (a bed looks like a bed), with the ranks listed to the right.

use super::axes::axis_range;
use super::frame::{house_mesh, titled_chart, MARGIN, X_LABEL_AREA, Y_LABEL_AREA};
use super::render::{err, render, HEIGHT, WIDTH};
use super::style::{font, rank_color, GRID_PARTICLES};
use plotters::prelude::*;
use std::path::Path;

/// Width of the rank list to the right of the plot, pixels.
const SIDE: u32 = 130;
/// Height of the title above the plot area, pixels (about what plotters' caption takes).
const CAPTION: f64 = 40.0;
/// Ranks listed by name at most (then "… N ranks").
const LISTED: usize = 32;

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
        let (plot, side) = root.split_horizontally(WIDTH - SIDE);
        let xr = axis_range(x.iter().copied(), false, false);
        let yr = axis_range(y.iter().copied(), false, false);
        // Plot area in pixels (inside the chart's margins and label areas), to equalise the
        // scales: the range of the longer side per pixel is given to both.
        let margin = MARGIN as f64;
        let pw = (WIDTH - SIDE) as f64 - 2.0 * margin - Y_LABEL_AREA as f64;
        let ph = HEIGHT as f64 - 2.0 * margin - X_LABEL_AREA as f64 - CAPTION;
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
        let mut chart = titled_chart(&plot, title, WIDTH - SIDE, x0..x1, y0..y1)?;
        house_mesh(&mut chart, x_label, y_label)
            .light_line_style(GRID_PARTICLES.0)
            .bold_line_style(GRID_PARTICLES.1)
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
        let rows = ranks.len().min(LISTED);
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
