//! Pictures of a run's particles coloured by owning rank (the paper's figures 7, 9 and 11),
//! projected along the domain's shortest extent (the drum's axis, the silo's thickness, the
//! V-blender's depth). The chart itself is drawn by `results::plots`.

use crate::dem::{ParticleState, V3};
use std::path::Path;

/// Draws `per_rank` (every rank's particles, indexed by rank) inside `bounds` to the PNG at
/// `path`, under `title`.
pub fn rank_picture(
    path: &Path,
    title: &str,
    bounds: (V3, V3),
    per_rank: &[Vec<ParticleState>],
) -> std::io::Result<()> {
    let (lo, hi) = bounds;
    let ext = hi - lo;
    let drop = (0..3)
        .min_by(|&a, &b| ext[a].total_cmp(&ext[b]))
        .unwrap_or(1);
    let (a, b) = match drop {
        0 => (1, 2),
        1 => (0, 2),
        _ => (0, 1),
    };
    let names = ["x (m)", "y (m)", "z (m)"];
    let (mut x, mut y, mut rank) = (Vec::new(), Vec::new(), Vec::new());
    for (r, states) in per_rank.iter().enumerate() {
        for st in states {
            x.push(st.pos[a]);
            y.push(st.pos[b]);
            rank.push(r as u32);
        }
    }
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    crate::results::plots::particles_by_rank(path, title, &x, &y, &rank, names[a], names[b])
        .map_err(|e| std::io::Error::other(e.to_string()))
}
