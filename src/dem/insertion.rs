//! Insertion: particles placed on a jittered lattice in a box region, seeded, in batches at
//! given times. Lattice sites closer than one diameter to an existing particle are skipped, so
//! a batch never creates an overlap; what does not fit waits for the next batch.

use super::particles::V3;
use crate::util::Rng;

#[derive(Clone, Debug, PartialEq)]
pub struct InsertionPlan {
    pub region: (V3, V3),
    pub count: usize,
    pub per_batch: usize,
    pub first: f64,
    pub every: f64,
    /// Radius range [lo, hi] (lo == hi: monodisperse), drawn uniformly.
    pub radius: (f64, f64),
    pub material: u16,
    pub velocity: V3,
    /// Random displacement of each site, as a fraction of the free gap around a particle.
    pub jitter: f64,
    pub seed: u64,
}

/// A site chosen for a new particle.
#[derive(Clone, Debug, PartialEq)]
pub struct Placement {
    pub pos: V3,
    pub radius: f64,
}

impl InsertionPlan {
    /// Simulated time of batch `k`.
    pub fn batch_time(&self, k: usize) -> f64 {
        self.first + k as f64 * self.every
    }
    pub fn batches(&self) -> usize {
        self.count.div_ceil(self.per_batch.max(1))
    }

    /// Lattice dimensions for `n` sites in the region: the largest spacing s >= one diameter
    /// whose lattice holds n sites, so a batch spreads through the whole region.
    fn lattice(&self, n: usize) -> Option<([usize; 3], f64)> {
        let ext = self.region.1 - self.region.0;
        let d = 2.0 * self.radius.1;
        let fits = |s: f64| {
            let dims = [0, 1, 2].map(|k| ((ext[k] - d) / s).floor() as usize + 1);
            (dims, dims[0] * dims[1] * dims[2])
        };
        let (dims, cap) = fits(d);
        if ext.min() < d || cap < n {
            return None;
        }
        // Bisect the spacing between one diameter and the region size.
        let (mut lo, mut hi) = (d, ext.max().max(d));
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if fits(mid).1 >= n {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let _ = dims;
        Some((fits(lo).0, lo))
    }

    /// Places up to `n` particles, avoiding `occupied` (centre, radius) particles. Deterministic
    /// for a given seed and batch index.
    pub fn place(
        &self,
        batch: usize,
        n: usize,
        occupied: &[(V3, f64)],
    ) -> Result<Vec<Placement>, String> {
        let (dims, s) = self.lattice(n).ok_or_else(|| {
            format!(
                "insertion region {:?}..{:?} cannot hold {n} particles of radius {} on a lattice",
                self.region.0.as_slice(),
                self.region.1.as_slice(),
                self.radius.1
            )
        })?;
        let mut rng = Rng::new(
            self.seed
                .wrapping_mul(0x100000001B3)
                .wrapping_add(batch as u64),
        );
        let d = 2.0 * self.radius.1;
        let free = (s - d).max(0.0);
        // Hash the occupied particles into cells of one spacing for the overlap test.
        let cell = s.max(2.0 * occupied.iter().map(|o| o.1).fold(self.radius.1, f64::max));
        let key = |x: &V3| [0, 1, 2].map(|k| (x[k] / cell).floor() as i64);
        let mut map: std::collections::HashMap<[i64; 3], Vec<usize>> = Default::default();
        for (k, o) in occupied.iter().enumerate() {
            map.entry(key(&o.0)).or_default().push(k);
        }
        let lo = self.region.0 + V3::repeat(self.radius.1);
        let mut out = Vec::with_capacity(n);
        'sites: for z in 0..dims[2] {
            for y in 0..dims[1] {
                for x in 0..dims[0] {
                    if out.len() == n {
                        break 'sites;
                    }
                    let r = if self.radius.0 == self.radius.1 {
                        self.radius.1
                    } else {
                        rng.uniform(self.radius.0, self.radius.1)
                    };
                    let j = V3::new(
                        rng.uniform(-0.5, 0.5),
                        rng.uniform(-0.5, 0.5),
                        rng.uniform(-0.5, 0.5),
                    ) * (self.jitter * free);
                    let mut pos = lo + V3::new(x as f64, y as f64, z as f64) * s + j;
                    // The jitter never pushes a particle out of the region (a sparse batch has
                    // a wide free gap): clamping only moves it back towards its lattice site.
                    for k in 0..3 {
                        pos[k] = pos[k].clamp(self.region.0[k] + r, self.region.1[k] - r);
                    }
                    let c = key(&pos);
                    let mut clear = true;
                    for dz in -1..=1 {
                        for dy in -1..=1 {
                            for dx in -1..=1 {
                                if let Some(v) = map.get(&[c[0] + dx, c[1] + dy, c[2] + dz]) {
                                    for &k in v {
                                        let (q, rq) = occupied[k];
                                        if (q - pos).norm() < rq + r {
                                            clear = false;
                                        }
                                    }
                                }
                            }
                        }
                    }
                    if clear {
                        out.push(Placement { pos, radius: r });
                    }
                }
            }
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(count: usize) -> InsertionPlan {
        InsertionPlan {
            region: (V3::new(0.0, 0.0, 0.0), V3::new(0.02, 0.02, 0.03)),
            count,
            per_batch: count,
            first: 0.0,
            every: 0.0,
            radius: (0.0005, 0.001),
            material: 0,
            velocity: V3::zeros(),
            jitter: 1.0,
            seed: 3,
        }
    }

    /// Regression: a sparse batch (few particles, wide lattice) was jittered out of its region
    /// and through the walls.
    #[test]
    fn sparse_batch_stays_inside_its_region() {
        let p = plan(6);
        for batch in 0..20 {
            for pl in p.place(batch, 6, &[]).unwrap() {
                for k in 0..3 {
                    assert!(
                        pl.pos[k] - pl.radius >= p.region.0[k] - 1e-15
                            && pl.pos[k] + pl.radius <= p.region.1[k] + 1e-15
                    );
                }
            }
        }
    }

    #[test]
    fn dense_batch_never_overlaps_and_avoids_occupied() {
        let p = plan(400);
        let occupied = vec![(V3::new(0.01, 0.01, 0.015), 0.004)];
        let v = p.place(0, 400, &occupied).unwrap();
        assert!(v.len() > 300);
        for (i, a) in v.iter().enumerate() {
            assert!((a.pos - occupied[0].0).norm() >= a.radius + occupied[0].1);
            for b in &v[i + 1..] {
                assert!((a.pos - b.pos).norm() >= a.radius + b.radius);
            }
        }
        assert_eq!(v, p.place(0, 400, &occupied).unwrap(), "seeded");
    }
}
