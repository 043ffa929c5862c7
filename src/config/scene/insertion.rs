//! `[[particles]]` and `[[insertion]]`: the explicit particles (ids 0.. in file order, none
//! overlapping another, each inside the domain) and the insertion plans (radius, batches,
//! jitter, region, each plan with a seed of its own; the region inside the domain and able to
//! hold a batch). A scene needs at least one of the two, and a particle before its end time.

use super::check::Check;
use super::raw::{RawInsertion, RawParticle};
use crate::config::ConfigError;
use crate::dem::insertion::InsertionPlan;
use crate::dem::material::Material;
use crate::dem::particles::{ParticleState, V3};
use std::collections::{BTreeMap, HashMap};

/// What the particles are checked against: the domain box and the end time.
pub(super) struct Frame {
    pub bounds: (V3, V3),
    pub end_time: f64,
    /// The periodic axes: explicit particles must not overlap through a periodic face either.
    pub periodic: Option<crate::dem::periodic::Periodic>,
}

/// The explicit particles and the insertion plans; `seed` is the scene's. Legitimate oddities
/// (a region partly outside the domain, a plan that starts after the end) go to `warnings`.
#[allow(clippy::too_many_arguments)]
pub(super) fn resolve(
    c: &Check,
    raw_particles: &[RawParticle],
    raw_insertion: &[RawInsertion],
    materials: &[Material],
    index: &BTreeMap<String, u16>,
    seed: u64,
    frame: &Frame,
    warnings: &mut Vec<String>,
) -> Result<(Vec<ParticleState>, Vec<InsertionPlan>), ConfigError> {
    let particles = raw_particles
        .iter()
        .enumerate()
        .map(|(n, p)| particle(c, n, p, materials, index, frame))
        .collect::<Result<Vec<_>, _>>()?;
    check_overlaps(c, &particles, frame.periodic.as_ref())?;
    let insertion = raw_insertion
        .iter()
        .enumerate()
        .map(|(n, ins)| plan(c, n, ins, index, seed, frame, warnings))
        .collect::<Result<Vec<_>, _>>()?;
    if particles.is_empty() && insertion.is_empty() {
        return Err(c.err(
            "particles",
            "the scene has no particles: give [[particles]] or [[insertion]]",
        ));
    }
    if particles.is_empty() && insertion.iter().all(|p| p.first > frame.end_time) {
        let first = insertion
            .iter()
            .map(|p| p.first)
            .fold(f64::INFINITY, f64::min);
        return Err(c.err(
            "insertion[0].first",
            format!(
                "= {first}: every insertion starts after end_time = {}, so the run would simulate no particle; insert earlier or run longer",
                frame.end_time
            ),
        ));
    }
    Ok((particles, insertion))
}

/// The domain's smallest extent, for the particle-size checks.
fn smallest_extent(bounds: &(V3, V3)) -> f64 {
    (bounds.1 - bounds.0).min()
}

/// Explicit particle `n`: id `n`, at rest unless it says otherwise.
fn particle(
    c: &Check,
    n: usize,
    p: &RawParticle,
    materials: &[Material],
    index: &BTreeMap<String, u16>,
    frame: &Frame,
) -> Result<ParticleState, ConfigError> {
    let key = format!("particles[{n}]");
    c.positive(&format!("{key}.radius"), p.radius)?;
    let extent = smallest_extent(&frame.bounds);
    if 2.0 * p.radius > extent {
        return Err(c.err(
            format!("{key}.radius"),
            format!(
                "= {}: the particle (diameter {} m) is larger than the domain's smallest extent {extent} m",
                p.radius,
                2.0 * p.radius
            ),
        ));
    }
    let m = c.material(&format!("{key}.material"), &p.material, index)?;
    let pos = c.finite3(&format!("{key}.position"), p.position)?;
    Ok(ParticleState {
        id: n as u64,
        key: crate::dem::NO_KEY,
        pos,
        vel: c.finite3(&format!("{key}.velocity"), p.velocity.unwrap_or([0.0; 3]))?,
        omega: c.finite3(&format!("{key}.spin"), p.spin.unwrap_or([0.0; 3]))?,
        radius: p.radius,
        mass: materials[m as usize].sphere_mass(p.radius),
        material: m,
    })
}

/// Insertion plan `n`, seeded from the scene's seed and its place in the file.
fn plan(
    c: &Check,
    n: usize,
    ins: &RawInsertion,
    index: &BTreeMap<String, u16>,
    seed: u64,
    frame: &Frame,
    warnings: &mut Vec<String>,
) -> Result<InsertionPlan, ConfigError> {
    let key = format!("insertion[{n}]");
    let (radius, size_key) = match (ins.radius, ins.diameter, ins.radius_range) {
        (Some(r), None, None) => {
            c.positive(&format!("{key}.radius"), r)?;
            ((r, r), "radius")
        }
        (None, Some(d), None) => {
            c.positive(&format!("{key}.diameter"), d)?;
            ((0.5 * d, 0.5 * d), "diameter")
        }
        (None, None, Some([a, b])) => {
            c.positive(&format!("{key}.radius_range"), a)?;
            if !b.is_finite() || b < a {
                return Err(c.err(
                    format!("{key}.radius_range"),
                    format!("= [{a}, {b}]: need finite lo <= hi"),
                ));
            }
            ((a, b), "radius_range")
        }
        _ => return Err(c.err(key, "give exactly one of radius, diameter or radius_range")),
    };
    let extent = smallest_extent(&frame.bounds);
    let d = 2.0 * radius.1;
    if d > extent {
        return Err(c.err(
            format!("{key}.{size_key}"),
            format!(
                "a particle of diameter {d} m is larger than the domain's smallest extent {extent} m"
            ),
        ));
    }
    if ins.count == 0 {
        return Err(c.err(format!("{key}.count"), "must be at least 1"));
    }
    let per_batch = ins.per_batch.unwrap_or(ins.count);
    if per_batch == 0 {
        return Err(c.err(format!("{key}.per_batch"), "must be at least 1"));
    }
    let every = ins.every.unwrap_or(0.0);
    if per_batch < ins.count {
        c.positive(&format!("{key}.every"), every)?;
    }
    c.non_negative(&format!("{key}.first"), ins.first)?;
    let jitter = ins.jitter.unwrap_or(0.5);
    c.range(
        &format!("{key}.jitter"),
        jitter,
        0.0,
        1.0,
        "jitter must be in [0, 1]",
    )?;
    let region = c.region(&format!("{key}.region"), ins.region.min, ins.region.max)?;
    let (lo, hi) = frame.bounds;
    let (a, b) = region;
    let rkey = format!("{key}.region");
    let where_ = || {
        format!(
            "region {:?}..{:?}, domain {:?}..{:?}",
            a.as_slice(),
            b.as_slice(),
            lo.as_slice(),
            hi.as_slice()
        )
    };
    if (0..3).any(|k| b[k] <= lo[k] || a[k] >= hi[k]) {
        return Err(c.err(
            &rkey,
            format!(
                "lies wholly outside the domain ({}): no particle could be inserted",
                where_()
            ),
        ));
    }
    if (0..3).any(|k| a[k] < lo[k] || b[k] > hi[k]) {
        warnings.push(format!(
            "{rkey}: reaches outside the domain ({}); particles placed outside are removed at the first step",
            where_()
        ));
    }
    // The lattice at one diameter's spacing is the most a region holds (`InsertionPlan::place`).
    let ext = b - a;
    let capacity: f64 = (0..3)
        .map(|k| {
            if ext[k] < d {
                0.0
            } else {
                ((ext[k] - d) / d).floor() + 1.0
            }
        })
        .product();
    let batch = per_batch.min(ins.count);
    if (batch as f64) > capacity {
        let which = if per_batch < ins.count {
            "per_batch"
        } else {
            "count"
        };
        return Err(c.err(
            format!("{key}.{which}"),
            format!(
                "= {batch}: the region holds at most {} particles of diameter {d} m on the insertion lattice ({}); enlarge the region or insert in smaller batches",
                super::limits::figure_text(capacity),
                where_()
            ),
        ));
    }
    if ins.first > frame.end_time {
        warnings.push(format!(
            "{key}.first = {}: after end_time = {}; this insertion never happens",
            ins.first, frame.end_time
        ));
    }
    Ok(InsertionPlan {
        region,
        count: ins.count,
        per_batch,
        first: ins.first,
        every,
        radius,
        material: c.material(&format!("{key}.material"), &ins.material, index)?,
        velocity: c.finite3(&format!("{key}.velocity"), ins.velocity.unwrap_or([0.0; 3]))?,
        jitter,
        seed: seed.wrapping_add(n as u64 * 7919),
    })
}

/// Explicit particles must start inside the removal box (the domain grown by `margin`, one
/// neighbour cutoff): outside it a particle is removed at the first step.
pub(super) fn inside_removal_box(
    c: &Check,
    ps: &[ParticleState],
    bounds: (V3, V3),
    margin: f64,
) -> Result<(), ConfigError> {
    let (lo, hi) = bounds;
    for (n, p) in ps.iter().enumerate() {
        if (0..3).any(|k| p.pos[k] < lo[k] - margin || p.pos[k] > hi[k] + margin) {
            return Err(c.err(
                format!("particles[{n}].position"),
                format!(
                    "= {:?}: outside the domain {:?}..{:?} (more than one neighbour cutoff, \
                     {margin:e} m, beyond it: the particle would be removed at the first step)",
                    p.pos.as_slice(),
                    lo.as_slice(),
                    hi.as_slice()
                ),
            ));
        }
    }
    Ok(())
}

/// Explicit particles must not start overlapping: the first pair found is named in the error.
/// Particles are hashed into cells of the largest diameter, so only the 27 cells around each
/// particle are searched.
fn check_overlaps(
    c: &Check,
    ps: &[ParticleState],
    periodic: Option<&crate::dem::periodic::Periodic>,
) -> Result<(), ConfigError> {
    if ps.len() < 2 {
        return Ok(());
    }
    let r_max = ps.iter().map(|p| p.radius).fold(0.0, f64::max);
    let cell = 2.0 * r_max;
    let key = |x: &V3| [0, 1, 2].map(|k| (x[k] / cell).floor() as i64);
    let mut map: HashMap<[i64; 3], Vec<usize>> = HashMap::new();
    for (i, p) in ps.iter().enumerate() {
        map.entry(key(&p.pos)).or_default().push(i);
    }
    let around = |k: [i64; 3]| {
        (-1..=1).flat_map(move |dz| {
            (-1..=1).flat_map(move |dy| (-1..=1).map(move |dx| [k[0] + dx, k[1] + dy, k[2] + dz]))
        })
    };
    for (i, p) in ps.iter().enumerate() {
        for cell in around(key(&p.pos)) {
            for &j in map.get(&cell).into_iter().flatten() {
                if j <= i {
                    continue;
                }
                let d = (ps[j].pos - p.pos).norm();
                let sum = p.radius + ps[j].radius;
                if d < sum {
                    return Err(c.err(
                        format!("particles[{j}]"),
                        format!(
                            "overlaps particles[{i}]: centres {d:.6e} m apart, radii sum {sum:.6e} m"
                        ),
                    ));
                }
            }
        }
    }
    let Some(per) = periodic else {
        return Ok(());
    };
    for (i, p) in ps.iter().enumerate() {
        for q in per.images_near(&p.pos, 2.0 * r_max) {
            for cell in around(key(&q)) {
                for &j in map.get(&cell).into_iter().flatten() {
                    let d = (ps[j].pos - q).norm();
                    let sum = p.radius + ps[j].radius;
                    if j != i && d < sum {
                        let (a, b) = (i.min(j), i.max(j));
                        return Err(c.err(
                            format!("particles[{b}]"),
                            format!(
                                "overlaps particles[{a}] through a periodic face \
                                 (domain.periodic = {:?}): centres {d:.6e} m apart there, radii \
                                 sum {sum:.6e} m",
                                per.names()
                            ),
                        ));
                    }
                }
            }
        }
    }
    Ok(())
}
