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
    let inside = solid_samples(p, lo, h, counts, false);
    m.insert(
        "core_solid_fraction".into(),
        inside as f64 / total.max(1) as f64,
    );
    m.insert("core_samples".into(), total as f64);
    m
}

/// How many samples of the lattice `lo + (i + 1/2) h`, `counts` per axis, lie inside some
/// particle. With `exact_all` every sample of each particle's bounding box is tested (the
/// reference the tests hold the fast path to).
fn solid_samples(p: &Particles, lo: V3, h: f64, counts: [usize; 3], exact_all: bool) -> u64 {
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
    let total = counts[0] * counts[1] * counts[2];
    let mut hit = vec![false; total];
    for i in 0..p.n_owned {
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
        let cx = (c.x - lo.x) / h - 0.5;
        let (r2, margin, inv_h) = (r * r, -2.0 * h * r, 1.0 / h);
        for iz in range[2].0..=range[2].1 {
            let dz = c.z - point(0, 0, iz).z;
            for iy in range[1].0..=range[1].1 {
                let row = (iz * counts[1] + iy) * counts[0];
                let exact = |ix: usize| (c - point(ix, iy, iz)).norm_squared() < r2;
                if exact_all {
                    for ix in range[0].0..=range[0].1 {
                        hit[row + ix] |= exact(ix);
                    }
                    continue;
                }
                // The row's chord through the sphere, in samples: those more than one sample
                // inside its ends are inside by a margin of at least h^2 (far above rounding),
                // so only the two samples at each end need the test; a row the sphere misses
                // by more than one sample has none. The same samples as testing all (a
                // rounding of the chord's ends by a tiny part of a sample keeps the margins).
                let dy = c.y - point(0, iy, 0).y;
                let rem = r2 - dy * dy - dz * dz;
                if rem < margin {
                    continue;
                }
                let w = rem.max(0.0).sqrt() * inv_h;
                // Floor by truncation (no libm call on the baseline instruction set).
                let floor = |x: f64| {
                    let t = x as i64;
                    t - i64::from(x < t as f64)
                };
                let first = (-floor(w - cx) - 1).max(range[0].0 as i64);
                let last = (floor(cx + w) + 1).min(range[0].1 as i64);
                if last < first {
                    continue;
                }
                let (first, last) = (first as usize, last as usize);
                for ix in first..=last {
                    let edge = ix < first + 2 || ix + 2 > last;
                    let s = &mut hit[row + ix];
                    if !*s && (!edge || exact(ix)) {
                        *s = true;
                    }
                }
            }
        }
    }
    hit.iter().filter(|&&x| x).count() as u64
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dem::ParticleState;
    use crate::util::Rng;

    /// The chord shortcut counts the same samples as testing every sample of every bounding
    /// box, on random overlapping spheres of mixed sizes, at coarse and fine spacings, with
    /// spheres cut by the lattice's ends.
    #[test]
    fn the_chord_shortcut_counts_the_samples_of_the_full_test() {
        let mut rng = Rng::new(21);
        let mut p = Particles::default();
        for id in 0..400u64 {
            let r = rng.uniform(0.4e-3, 1.3e-3);
            p.push_owned(&ParticleState {
                id,
                key: crate::dem::NO_KEY,
                pos: V3::new(
                    rng.uniform(-1e-3, 0.011),
                    rng.uniform(-1e-3, 0.011),
                    rng.uniform(-1e-3, 0.011),
                ),
                vel: V3::zeros(),
                omega: V3::zeros(),
                radius: r,
                mass: 1.0,
                material: 0,
            });
        }
        let lo = V3::new(0.0, 0.0, 0.0);
        for h in [1.7e-4, 3.3e-4, 9e-4] {
            let n = (0.01 / h) as usize;
            let counts = [n, n + 1, n - 1];
            let fast = solid_samples(&p, lo, h, counts, false);
            let all = solid_samples(&p, lo, h, counts, true);
            assert_eq!(fast, all, "spacing {h}");
            let total = (counts[0] * counts[1] * counts[2]) as u64;
            assert!(fast > total / 10 && fast < total, "{fast} of {total}");
        }
    }
}
