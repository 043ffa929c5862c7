//! `[[particles]]` and `[[insertion]]`: the explicit particles (ids 0.. in file order, none
//! overlapping another) and the insertion plans (radius, batches, jitter, region, each plan
//! with a seed of its own). A scene needs at least one of the two.

use super::check::Check;
use super::raw::{RawInsertion, RawParticle};
use crate::config::ConfigError;
use crate::dem::insertion::InsertionPlan;
use crate::dem::material::Material;
use crate::dem::particles::{ParticleState, V3};
use std::collections::{BTreeMap, HashMap};

/// The explicit particles and the insertion plans; `seed` is the scene's.
pub(super) fn resolve(
    c: &Check,
    raw_particles: &[RawParticle],
    raw_insertion: &[RawInsertion],
    materials: &[Material],
    index: &BTreeMap<String, u16>,
    seed: u64,
) -> Result<(Vec<ParticleState>, Vec<InsertionPlan>), ConfigError> {
    let particles = raw_particles
        .iter()
        .enumerate()
        .map(|(n, p)| particle(c, n, p, materials, index))
        .collect::<Result<Vec<_>, _>>()?;
    check_overlaps(c, &particles)?;
    let insertion = raw_insertion
        .iter()
        .enumerate()
        .map(|(n, ins)| plan(c, n, ins, index, seed))
        .collect::<Result<Vec<_>, _>>()?;
    if particles.is_empty() && insertion.is_empty() {
        return Err(c.err(
            "particles",
            "the scene has no particles: give [[particles]] or [[insertion]]",
        ));
    }
    Ok((particles, insertion))
}

/// Explicit particle `n`: id `n`, at rest unless it says otherwise.
fn particle(
    c: &Check,
    n: usize,
    p: &RawParticle,
    materials: &[Material],
    index: &BTreeMap<String, u16>,
) -> Result<ParticleState, ConfigError> {
    let key = format!("particles[{n}]");
    c.positive(&format!("{key}.radius"), p.radius)?;
    let m = c.material(&format!("{key}.material"), &p.material, index)?;
    Ok(ParticleState {
        id: n as u64,
        pos: c.finite3(&format!("{key}.position"), p.position)?,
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
) -> Result<InsertionPlan, ConfigError> {
    let key = format!("insertion[{n}]");
    let radius = match (ins.radius, ins.diameter, ins.radius_range) {
        (Some(r), None, None) => {
            c.positive(&format!("{key}.radius"), r)?;
            (r, r)
        }
        (None, Some(d), None) => {
            c.positive(&format!("{key}.diameter"), d)?;
            (0.5 * d, 0.5 * d)
        }
        (None, None, Some([a, b])) => {
            c.positive(&format!("{key}.radius_range"), a)?;
            if b.is_nan() || b < a {
                return Err(c.err(
                    format!("{key}.radius_range"),
                    format!("= [{a}, {b}]: need lo <= hi"),
                ));
            }
            (a, b)
        }
        _ => return Err(c.err(key, "give exactly one of radius, diameter or radius_range")),
    };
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

/// Explicit particles must not start overlapping: the first pair found is named in the error.
/// Particles are hashed into cells of the largest diameter, so only the 27 cells around each
/// particle are searched.
fn check_overlaps(c: &Check, ps: &[ParticleState]) -> Result<(), ConfigError> {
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
    Ok(())
}
