//! The house style of every chart: the bundled font and its sizes, the series and rank
//! palettes, the grid greys.
//!
//! Text uses the bundled DejaVu Sans (`assets/fonts/`), registered once with plotters'
//! `ab_glyph` font table, so no system font is needed at run time.

use plotters::prelude::*;
use std::sync::Once;

/// The font family name the bundled font is registered under (and every chart uses).
const FONT: &str = "sans-serif";
static FONT_BYTES: &[u8] = include_bytes!("../../../assets/fonts/DejaVuSans.ttf");
static FONT_ONCE: Once = Once::new();

/// Registers the bundled DejaVu Sans with plotters (once per process).
pub fn ensure_font() {
    FONT_ONCE.call_once(|| {
        for name in [FONT, "DejaVu Sans"] {
            let _ = plotters::style::register_font(name, FontStyle::Normal, FONT_BYTES);
        }
    });
}

/// The house font at `size` pixels, black.
pub(super) fn font(size: u32) -> TextStyle<'static> {
    (FONT, size).into_font().color(&BLACK)
}

/// The title font: 22 px, smaller for a title that would not fit `width` pixels.
pub(super) fn title_font(title: &str, width: u32) -> TextStyle<'static> {
    // DejaVu Sans averages about half an em per character.
    let chars = title.chars().count().max(1) as f64;
    let fit = (width as f64 - 30.0) / (0.5 * chars);
    font(fit.clamp(12.0, 22.0) as u32)
}

/// A colour as red, green, blue.
pub type Rgb = (u8, u8, u8);

/// The colour of balancing time in stacked bars (red, as in the paper); also the colour of
/// rebalance markers and of the error floor.
pub const BALANCING_RED: Rgb = (214, 39, 40);

/// Distinct series colours (Tableau 10, red last: red means balancing in the stacked bars),
/// each with a lighter variant for ranks beyond the first ten.
const PALETTE: [(Rgb, Rgb); 10] = [
    ((31, 119, 180), (174, 199, 232)),
    ((255, 127, 14), (255, 187, 120)),
    ((44, 160, 44), (152, 223, 138)),
    ((148, 103, 189), (197, 176, 213)),
    ((140, 86, 75), (196, 156, 148)),
    ((227, 119, 194), (247, 182, 210)),
    ((127, 127, 127), (199, 199, 199)),
    ((188, 189, 34), (219, 219, 141)),
    ((23, 190, 207), (158, 218, 229)),
    (BALANCING_RED, (255, 152, 150)),
];

/// The grid of the charts: minor lines, major lines.
pub(super) const GRID: (RGBColor, RGBColor) = (RGBColor(244, 244, 244), RGBColor(210, 210, 210));
/// The grid of the particle pictures (their own greys, kept so the pictures do not change).
pub(super) const GRID_PARTICLES: (RGBColor, RGBColor) =
    (RGBColor(240, 240, 240), RGBColor(215, 215, 215));

/// An RGB triple as a plotters colour.
pub(super) fn rgb(c: Rgb) -> RGBColor {
    RGBColor(c.0, c.1, c.2)
}

/// The i-th series colour.
pub fn color(i: usize) -> RGBColor {
    rgb(PALETTE[i % PALETTE.len()].0)
}

/// The colour of rank `i`: the palette, then its light variant, alternating every ten ranks.
pub(super) fn rank_color(i: usize) -> RGBColor {
    let n = PALETTE.len();
    let (base, light) = PALETTE[i % n];
    rgb(if (i / n).is_multiple_of(2) {
        base
    } else {
        light
    })
}
