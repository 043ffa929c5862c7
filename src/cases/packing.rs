//! Packing in a box: the solid fraction of the bed's core, away from the walls and the free
//! surface, measured by sampling a fine lattice of points and testing them against the spheres.

use super::{max_diameter, Metrics};
use crate::dem::{Particles, V3};

/// Distance from the walls (and from the bed surface) excluded from the core, in diameters.
pub const CORE_MARGIN_DIAMETERS: f64 = 2.0;
/// Sampling points per diameter along each axis.
pub const SAMPLES_PER_DIAMETER: f64 = 6.0;
/// Upper bound on the number of sampling points.
pub const MAX_SAMPLES: f64 = 4.0e6;

pub fn metrics(p: &Particles, bounds: (V3, V3)) -> Metrics {
    let mut m = Metrics::new();
    let n = p.n_owned;
    if n == 0 {
        return m;
    }
    let d = max_diameter(p);
    // The bed top: the first slab (one diameter thick, from the floor up) whose solid
    // fraction falls below half of the densest slab's. Particles still raining down above a
    // settled bed are not counted as bed.
    let z0 = bounds.0.z;
    let nslab = (((bounds.1.z - z0) / d).ceil() as usize).max(1);
    let mut slab = vec![0.0f64; nslab];
    for i in 0..n {
        let k = (((p.pos[i].z - z0) / d).floor().max(0.0) as usize).min(nslab - 1);
        slab[k] += 4.0 / 3.0 * std::f64::consts::PI * p.radius[i].powi(3);
    }
    let densest = slab.iter().copied().fold(0.0, f64::max);
    let top_slab = slab
        .iter()
        .position(|&v| v < 0.5 * densest)
        .unwrap_or(nslab);
    let top = z0 + top_slab as f64 * d;
    let margin = CORE_MARGIN_DIAMETERS * d;
    let lo = V3::new(
        bounds.0.x + margin,
        bounds.0.y + margin,
        bounds.0.z + margin,
    );
    let hi = V3::new(bounds.1.x - margin, bounds.1.y - margin, top - margin);
    m.insert("bed_height_m".into(), top - bounds.0.z);
    if (0..3).any(|k| hi[k] <= lo[k]) {
        m.insert("core_solid_fraction".into(), f64::NAN);
        return m;
    }
    // Spacing d/6, coarsened for large beds so the estimate stays a few million samples
    // (sampling error ~ 1/sqrt(samples), already well below 1e-3 there).
    let vol = (0..3).map(|k| hi[k] - lo[k]).product::<f64>();
    let h = (d / SAMPLES_PER_DIAMETER).max((vol / MAX_SAMPLES).cbrt());
    let counts = [0, 1, 2].map(|k| ((hi[k] - lo[k]) / h).floor() as usize);
    let total = (counts[0] * counts[1] * counts[2]) as u64;
    // A sample is inside when some particle contains it. Each particle marks the samples of
    // its bounding box (one sample of margin), with the same point and the same test as a
    // search from every sample would make, so the count is the same; the per-sample search
    // through a cell list cost as much as the whole step loop of a dense bed.
    let point = |ix: usize, iy: usize, iz: usize| {
        lo + V3::new(
            (ix as f64 + 0.5) * h,
            (iy as f64 + 0.5) * h,
            (iz as f64 + 0.5) * h,
        )
    };
    let mut hit = vec![false; total as usize];
    for i in 0..n {
        let (c, r) = (p.pos[i], p.radius[i]);
        let mut range = [(0usize, 0usize); 3];
        let mut empty = false;
        for k in 0..3 {
            let a = ((c[k] - r - lo[k]) / h - 0.5).floor() - 1.0;
            let b = ((c[k] + r - lo[k]) / h - 0.5).ceil() + 1.0;
            if !(a.is_finite() && b.is_finite()) || b < 0.0 || a > (counts[k] as f64 - 1.0) {
                empty = true;
                break;
            }
            range[k] = (
                a.max(0.0) as usize,
                (b as usize).min(counts[k].saturating_sub(1)),
            );
        }
        if empty || counts.contains(&0) {
            continue;
        }
        for iz in range[2].0..=range[2].1 {
            for iy in range[1].0..=range[1].1 {
                let row = (iz * counts[1] + iy) * counts[0];
                for ix in range[0].0..=range[0].1 {
                    let s = &mut hit[row + ix];
                    if !*s && (c - point(ix, iy, iz)).norm_squared() < r * r {
                        *s = true;
                    }
                }
            }
        }
    }
    let inside = hit.iter().filter(|&&x| x).count() as u64;
    m.insert(
        "core_solid_fraction".into(),
        inside as f64 / total.max(1) as f64,
    );
    m.insert("core_samples".into(), total as f64);
    m
}
