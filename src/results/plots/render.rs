//! The canvas every chart is drawn on: a white [`WIDTH`] x [`HEIGHT`] RGB buffer in memory
//! (plotters' bitmap backend), encoded as PNG and written atomically (temporary name, then
//! rename), so a report folder never holds half a picture.

use super::style::ensure_font;
use crate::util::atomic_write;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;

/// Image size of every chart, pixels.
pub const WIDTH: u32 = 900;
pub const HEIGHT: u32 = 600;

/// A drawing area of the canvas.
pub(super) type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

/// A plotters error as ours.
pub(super) fn err<E: std::fmt::Display>(e: E) -> anyhow::Error {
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
pub(super) fn render(
    path: &Path,
    draw: impl FnOnce(&Area) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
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
