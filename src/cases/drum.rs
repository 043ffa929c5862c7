//! Rotating drum: the dynamic angle of repose of the free surface and the depth of the flowing
//! layer, measured in the mid-length slab of the drum (the middle third of its length, away from
//! the end caps' friction).
//!
//! The drum is the scene's first uncut `Cylinder` wall (its mantle); z is up (cases.md).
//! - Free surface: the cross-section is cut into bins one diameter wide along the horizontal
//!   chord; the top of the highest particle of each bin is a surface point. A least-squares line
//!   through the surface points of the central 60 % of the occupied chord (the ends curl at the
//!   wall) gives the angle: `repose_angle_deg` = atan |slope|.
//! - Flowing layer: particles within two diameters of the normal to the surface line through its
//!   midpoint, binned by depth below the line (one diameter per bin); the flowing layer is the
//!   top run of bins whose mean velocity along the surface points downhill, against the solid
//!   body rotation that carries the bed up: `flowing_layer_depth_m` (and over d), and the
//!   mean downhill velocity of the particles in it, `flowing_layer_velocity_m_s`.
//! - Steady state (`steady`): the means of these over the second half of the run's samples.
//! - The validation runner also takes the angle (`surface_angle_deg`) and the velocity profile
//!   (`velocity_profile`'s parts) in each third of the length: beside end walls the flow is
//!   not the middle's; and the profile as particle tracking would report it
//!   (`TrackedProfile`: positions seen at 100 Hz with an error, velocities by differences).

use super::{max_diameter, Metrics};
use crate::dem::walls::{Cylinder, Shape, Wall};
use crate::dem::{Particles, V3};

pub fn metrics(p: &Particles, walls: &[Wall]) -> Metrics {
    let mut m = Metrics::new();
    let Some((_, c, h, zc)) = frame(walls) else {
        return m;
    };
    if p.n_owned < 10 {
        return m;
    }
    let d = max_diameter(p);
    let slab = slab(p, c, h, zc, (1, 3));
    m.insert("slab_particles".into(), slab.len() as f64);
    let Some((a, b, u0, u1, core)) = surface_fit(p, c, &slab, d) else {
        return m;
    };
    m.insert("repose_angle_deg".into(), b.atan().abs().to_degrees());
    m.insert("surface_points".into(), core as f64);

    // Flowing layer along the normal through the surface midpoint.
    let um = 0.5 * (u0 + u1);
    let t = V3::new(1.0, b, 0.0).normalize(); // along the surface in (u, w)
    let nrm = V3::new(-t.y, t.x, 0.0); // up from the surface
    let mid = V3::new(um, a + b * um, 0.0);
    // Downhill along the surface: towards decreasing w.
    let down = if t.y > 0.0 { -t } else { t };
    let nbin = ((2.0 * c.radius / d).ceil() as usize).max(1);
    let mut sum = vec![0.0; nbin];
    let mut cnt = vec![0usize; nbin];
    for &(u, w, i) in &slab {
        let q = V3::new(u, w, 0.0) - mid;
        if q.dot(&t).abs() > 2.0 * d {
            continue;
        }
        let depth = -q.dot(&nrm);
        if depth < 0.0 {
            continue;
        }
        let k = ((depth / d).floor() as usize).min(nbin - 1);
        let v = p.vel[i];
        sum[k] += v.dot(&h) * down.x + v.dot(&zc) * down.y;
        cnt[k] += 1;
    }
    let (mut depth, mut vsum, mut vcnt) = (0.0, 0.0, 0usize);
    for k in 0..nbin {
        if cnt[k] == 0 {
            continue;
        }
        if sum[k] / cnt[k] as f64 > 0.0 {
            depth = (k + 1) as f64 * d;
            vsum += sum[k];
            vcnt += cnt[k];
        } else {
            break;
        }
    }
    m.insert("flowing_layer_depth_m".into(), depth);
    m.insert("flowing_layer_depth_over_d".into(), depth / d);
    m.insert(
        "flowing_layer_velocity_m_s".into(),
        if vcnt > 0 { vsum / vcnt as f64 } else { 0.0 },
    );
    m
}

/// The drum's mantle (the first uncut cylinder, its wall and shape) and its cross-section
/// frame: h horizontal across the drum, zc up, perpendicular to the axis; none for a vertical
/// axis.
fn frame(walls: &[Wall]) -> Option<(&Wall, &Cylinder, V3, V3)> {
    let (w, c) = walls.iter().find_map(|w| match &w.shape {
        Shape::Cylinder(c) if c.cut.is_none() => Some((w, c)),
        _ => None,
    })?;
    let h = c.axis.cross(&V3::z());
    if h.norm() < 1e-6 {
        return None; // vertical axis: not a rotating drum
    }
    let h = h.normalize();
    Some((w, c, h, h.cross(&c.axis)))
}

/// Part k of n equal parts of the mantle's length: (from, to) along the axis from its base.
fn part(c: &Cylinder, (k, n): (usize, usize)) -> (f64, f64) {
    let len = c.hi - c.lo;
    (
        c.lo + k as f64 * len / n as f64,
        c.hi - (n - 1 - k) as f64 * len / n as f64,
    )
}

/// The cross-section coordinates (along h, along zc, index) of the particles in `part` k of
/// n of the mantle's length.
fn slab(
    p: &Particles,
    c: &Cylinder,
    h: V3,
    zc: V3,
    k_of_n: (usize, usize),
) -> Vec<(f64, f64, usize)> {
    let (lo, hi) = part(c, k_of_n);
    (0..p.n_owned)
        .filter_map(|i| {
            let r = p.pos[i] - c.base;
            let s = r.dot(&c.axis);
            (s >= lo && s <= hi).then(|| (r.dot(&h), r.dot(&zc), i))
        })
        .collect()
}

/// The free-surface line w = a + b u of a slab (the module's notes): (a, b, the first and
/// last surface point's u, the points fitted), or none with too few.
fn surface_fit(
    p: &Particles,
    c: &Cylinder,
    slab: &[(f64, f64, usize)],
    d: f64,
) -> Option<(f64, f64, f64, f64, usize)> {
    if slab.len() < 10 {
        return None;
    }
    let nb = ((2.0 * c.radius / d).ceil() as usize).max(1);
    let mut top = vec![f64::NEG_INFINITY; nb];
    for &(u, w, i) in slab {
        let b = (((u + c.radius) / d).floor().max(0.0) as usize).min(nb - 1);
        top[b] = top[b].max(w + p.radius[i]);
    }
    let pts: Vec<(f64, f64)> = (0..nb)
        .filter(|&b| top[b].is_finite())
        .map(|b| (-c.radius + (b as f64 + 0.5) * d, top[b]))
        .collect();
    if pts.len() < 5 {
        return None;
    }
    let (u0, u1) = (pts[0].0, pts[pts.len() - 1].0);
    let span = u1 - u0;
    let core: Vec<(f64, f64)> = pts
        .iter()
        .copied()
        .filter(|&(u, _)| u >= u0 + 0.2 * span && u <= u1 - 0.2 * span)
        .collect();
    if core.len() < 3 {
        return None;
    }
    let (a, b) = line_fit(&core);
    Some((a, b, u0, u1, core.len()))
}

/// The dynamic angle of repose (deg) of the particles in part k of n equal parts of the
/// mantle's length, as `repose_angle_deg` measures it on the middle third, (1, 3).
pub fn surface_angle_deg(p: &Particles, walls: &[Wall], k_of_n: (usize, usize)) -> Option<f64> {
    let (_, c, h, zc) = frame(walls)?;
    let d = max_diameter(p);
    let (_, b, _, _, _) = surface_fit(p, c, &slab(p, c, h, zc, k_of_n), d)?;
    Some(b.atan().abs().to_degrees())
}

/// Steady-state figures over the second half of the run (the bed settles into its rolling
/// regime within the first half in every preset): `repose_angle_steady_deg`,
/// `flowing_layer_depth_steady_m` and `flowing_layer_velocity_steady_m_s`, the means of the
/// sampled values, and `steady_samples`. A single snapshot's angle scatters by a degree or
/// two with the avalanches of the surface; the mean is what a reference run is compared on.
pub fn steady(series: &[(f64, &Metrics)], end_time: f64) -> Metrics {
    let mut m = Metrics::new();
    let from = 0.5 * end_time;
    for (key, out) in [
        ("repose_angle_deg", "repose_angle_steady_deg"),
        ("flowing_layer_depth_m", "flowing_layer_depth_steady_m"),
        (
            "flowing_layer_velocity_m_s",
            "flowing_layer_velocity_steady_m_s",
        ),
    ] {
        if let Some((v, n)) = super::mean_after(series, key, from) {
            m.insert(out.into(), v);
            m.insert("steady_samples".into(), n as f64);
        }
    }
    m
}

/// Least-squares line w = a + b u.
pub fn line_fit(pts: &[(f64, f64)]) -> (f64, f64) {
    let n = pts.len() as f64;
    let (su, sw) = pts
        .iter()
        .fold((0.0, 0.0), |(a, b), &(u, w)| (a + u, b + w));
    let (mu, mw) = (su / n, sw / n);
    let (mut suu, mut suw) = (0.0, 0.0);
    for &(u, w) in pts {
        suu += (u - mu) * (u - mu);
        suw += (u - mu) * (w - mw);
    }
    let b = if suu > 0.0 { suw / suu } else { 0.0 };
    (mw - b * mu, b)
}

/// The velocity profile across the flowing layer as a particle-tracking experiment reports
/// it (Alizadeh et al. 2013, as Lethe's rotating-drum example post-processes it): on the
/// line through the drum's axis normal to a free surface at `angle_deg`, at each of
/// `stations` (m along the upward normal from the axis; negative is below it), the sum and
/// count of the downhill velocity (along the surface) of the particles whose centres lie
/// within `reach` of the station in the cross-section, over the whole length (`whole`) and,
/// in the same pass, over each of `parts` equal parts of the mantle's length (`parts[k]`, 0
/// at its first end; each particle in one part, so the parts add up to the whole). The
/// downhill sense follows the drum's rotation: the bed climbs on the side the wall moves up.
/// Nothing without a rotating drum.
pub fn velocity_profile(
    p: &Particles,
    walls: &[Wall],
    angle_deg: f64,
    stations: &[f64],
    reach: f64,
    parts: usize,
) -> Option<Profile> {
    let f = ProfileFrame::new(walls, angle_deg)?;
    let c = f.c;
    let mut out = Profile {
        whole: vec![(0.0, 0); stations.len()],
        parts: vec![vec![(0.0, 0); stations.len()]; parts],
    };
    for i in 0..p.n_owned {
        let along = (p.pos[i] - c.base).dot(&c.axis);
        let part = ((along - c.lo) / (c.hi - c.lo) * parts as f64).floor();
        let part = (part.max(0.0) as usize).min(parts.saturating_sub(1));
        let vd = f.downhill(f.cross(&p.vel[i]));
        for k in f.near(f.cross(&(p.pos[i] - c.base)), stations, reach) {
            out.whole[k].0 += vd;
            out.whole[k].1 += 1;
            if let Some(q) = out.parts.get_mut(part) {
                q[k].0 += vd;
                q[k].1 += 1;
            }
        }
    }
    Some(out)
}

/// The downhill speed on a line parallel to a free surface at `angle_deg`, `height` (m) along
/// the upward normal from the axis, as Lethe's example post-processes the RPT free-surface
/// points: at each of `along` (m from the normal through the axis, downhill positive) the sum
/// and count of the downhill velocity of the particles whose centres lie within `reach` of
/// the point in the cross-section, over the whole length. Nothing without a rotating drum.
pub fn surface_profile(
    p: &Particles,
    walls: &[Wall],
    angle_deg: f64,
    height: f64,
    along: &[f64],
    reach: f64,
) -> Option<Vec<(f64, usize)>> {
    let f = ProfileFrame::new(walls, angle_deg)?;
    let mut out = vec![(0.0, 0); along.len()];
    // The line's point at the normal through the axis.
    let origin = (height * f.up.0, height * f.up.1);
    for i in 0..p.n_owned {
        let (u, w) = f.cross(&(p.pos[i] - f.c.base));
        // Farther than `reach` from the line, so from every point on it.
        if (u * f.up.0 + w * f.up.1 - height).abs() >= reach {
            continue;
        }
        let vd = f.downhill(f.cross(&p.vel[i]));
        for k in ProfileFrame::on_line((u, w), origin, f.down, along, reach) {
            out[k].0 += vd;
            out[k].1 += 1;
        }
    }
    Some(out)
}

/// The frame of a profile: the mantle, its cross-section axes (h, zc), and in them the
/// downhill direction along a surface at the profile's angle and the upward normal to it.
/// The downhill sense follows the drum's rotation: the bed climbs on the side the wall
/// moves up.
struct ProfileFrame<'a> {
    c: &'a Cylinder,
    h: V3,
    zc: V3,
    down: (f64, f64),
    up: (f64, f64),
}

impl<'a> ProfileFrame<'a> {
    fn new(walls: &'a [Wall], angle_deg: f64) -> Option<Self> {
        let (w, c, h, zc) = frame(walls)?;
        let crate::dem::walls::Motion::Rotate { axis, omega, .. } = &w.motion else {
            return None;
        };
        // Positive: the wall at the bottom moves towards -h, so the surface falls towards +h.
        let sense = if omega * axis.dot(&c.axis) >= 0.0 {
            1.0
        } else {
            -1.0
        };
        let a = angle_deg.to_radians();
        Some(ProfileFrame {
            c,
            h,
            zc,
            down: (sense * a.cos(), -a.sin()),
            up: (sense * a.sin(), a.cos()),
        })
    }

    /// A vector's cross-section components (along h, along zc).
    fn cross(&self, v: &V3) -> (f64, f64) {
        (v.dot(&self.h), v.dot(&self.zc))
    }

    /// The downhill component of cross-section components.
    fn downhill(&self, (u, w): (f64, f64)) -> f64 {
        u * self.down.0 + w * self.down.1
    }

    /// The stations (m along the upward normal through the axis) within `reach` of a
    /// cross-section point relative to the axis.
    fn near<'s>(
        &self,
        at: (f64, f64),
        stations: &'s [f64],
        reach: f64,
    ) -> impl Iterator<Item = usize> + 's {
        Self::on_line(at, (0.0, 0.0), self.up, stations, reach)
    }

    /// The points `origin + t dir` (cross-section components relative to the axis), t from
    /// `ts`, within `reach` of the cross-section point `(u, w)`: the one test of which points
    /// of a profile a particle is booked at.
    fn on_line<'s>(
        (u, w): (f64, f64),
        origin: (f64, f64),
        dir: (f64, f64),
        ts: &'s [f64],
        reach: f64,
    ) -> impl Iterator<Item = usize> + 's {
        ts.iter().enumerate().filter_map(move |(k, &t)| {
            let (du, dw) = (u - (origin.0 + t * dir.0), w - (origin.1 + t * dir.1));
            (du * du + dw * dw < reach * reach).then_some(k)
        })
    }
}

/// The positions radioactive particle tracking reconstructs, about 100 per second (the
/// Polytechnique Montreal RPT rig counts its detectors every 10 ms: chaos-polymtl/rpt,
/// README), each off by a random error.
pub const RPT_HZ: f64 = 100.0;
/// The errors of a reconstructed position tried (m, standard deviation per coordinate): 2 mm,
/// the synthetic noise Lethe's RPT tuning adds to positions (its wiki, "Tuning parameters
/// with NOMAD"), and 5 mm, a coarse rig's: assumptions, the 2013 paper's own resolution is
/// not at hand.
pub const RPT_ERRORS_M: [f64; 2] = [0.002, 0.005];
/// Seen velocities a station needs before its mean is reported, as a tracking study asks a
/// minimum of visits per cell: with a 2 mm error over 10 ms one seen velocity is off by
/// about 0.3 m/s, the mean of 50 by 0.04 (above the bed, where only positions pushed there by
/// the error land, a station gets a handful).
pub const RPT_MIN_VISITS: usize = 50;

/// `velocity_profile` as a tracking experiment would report it: every particle a tracer,
/// its position seen `RPT_HZ` times a second with a Gaussian error (one of `RPT_ERRORS_M`) in each
/// cross-section coordinate, its velocity the difference of two successive seen positions
/// over the interval, booked at their midpoint (the Eulerian average of the tracking
/// literature: velocity by differencing successive positions, then an ensemble average per
/// cell). The exact profile averages the particles' own velocities at their exact centres;
/// the difference between the two is what the experiment's way of measuring does to it.
pub struct TrackedProfile {
    stations: Vec<f64>,
    reach: f64,
    noise: f64,
    rng: crate::util::Rng,
    /// Each particle's last seen cross-section position (u, w) and the time it was seen.
    last: std::collections::HashMap<u64, (f64, f64, f64)>,
    /// Sum of downhill speeds and count per station.
    pub sums: Vec<(f64, usize)>,
}

impl TrackedProfile {
    pub fn new(stations: &[f64], reach: f64, noise: f64, seed: u64) -> Self {
        TrackedProfile {
            stations: stations.to_vec(),
            reach,
            noise,
            rng: crate::util::Rng::new(seed),
            last: Default::default(),
            sums: vec![(0.0, 0); stations.len()],
        }
    }

    /// One tracking sample at time `t`: the particles seen one interval before get a
    /// velocity. Particles seen last longer ago than 1.5 intervals (a sample skipped) only
    /// restart.
    pub fn see(&mut self, t: f64, p: &Particles, walls: &[Wall], angle_deg: f64, interval: f64) {
        let Some(f) = ProfileFrame::new(walls, angle_deg) else {
            return;
        };
        for i in 0..p.n_owned {
            let (u, w) = f.cross(&(p.pos[i] - f.c.base));
            let (u, w) = (u + self.noise * self.gauss(), w + self.noise * self.gauss());
            let prev = self.last.insert(p.id[i], (u, w, t));
            let Some((u0, w0, t0)) = prev else { continue };
            let dt = t - t0;
            if !(dt > 0.5 * interval && dt < 1.5 * interval) {
                continue;
            }
            let vd = f.downhill((u - u0, w - w0)) / dt;
            for k in f.near((0.5 * (u + u0), 0.5 * (w + w0)), &self.stations, self.reach) {
                self.sums[k].0 += vd;
                self.sums[k].1 += 1;
            }
        }
    }

    /// The mean downhill speed at station `k`; NaN below `RPT_MIN_VISITS` seen velocities.
    pub fn mean(&self, k: usize) -> f64 {
        let (sum, n) = self.sums[k];
        if n >= RPT_MIN_VISITS {
            sum / n as f64
        } else {
            f64::NAN
        }
    }

    /// A standard normal deviate (Box-Muller).
    fn gauss(&mut self) -> f64 {
        let u1 = 1.0 - self.rng.next_f64(); // (0, 1]
        let u2 = self.rng.next_f64();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// `velocity_profile`'s sums and counts per station: over the whole length and per part.
pub struct Profile {
    pub whole: Vec<(f64, usize)>,
    pub parts: Vec<Vec<(f64, usize)>>,
}
