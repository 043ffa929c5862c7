//! Scene metrics: the figures each case reports in the JSON summary and the results tables.
//! Generic figures (overlaps, coordination, kinetic energy) apply to every scene; a case adds
//! its own (packing: the core solid fraction of the bed; drum: angle of repose and flowing
//! layer; silo: discharged mass; V-blender: Lacey mixing index).

pub mod drum;
pub mod packing;
pub mod silo;
pub mod vblender;

use crate::config::scene::CaseKind;
use crate::dem::walls::Wall;
use crate::dem::{system::kinetic_energy, Particles, Store};
use std::collections::BTreeMap;

pub type Metrics = BTreeMap<String, f64>;

/// Overlap statistics and coordination over the store's touching contacts.
pub fn contact_metrics(
    store: &Store,
    walls: &[Wall],
    frames: &[crate::dem::walls::WallFrame],
) -> Metrics {
    let p = &store.p;
    let c = &store.contacts;
    let mut sum = 0.0;
    let mut max: f64 = 0.0;
    let mut n = 0usize;
    let mut pp = 0usize;
    for &(a, b) in &c.pairs {
        let (a, b) = (a as usize, b as usize);
        let rs = p.radius[a] + p.radius[b];
        let d = rs - (p.pos[b] - p.pos[a]).norm();
        if d > 0.0 {
            let r = d / rs;
            sum += r;
            max = max.max(r);
            n += 1;
            pp += 1;
        }
    }
    for i in 0..p.n_owned {
        for k in c.wall_start.get(i).copied().unwrap_or(0) as usize
            ..c.wall_start.get(i + 1).copied().unwrap_or(0) as usize
        {
            let w = c.wall[k] as usize;
            if let Some(wc) = walls[w].contact(&frames[w], &p.pos[i], p.radius[i]) {
                let r = wc.delta_n / (2.0 * p.radius[i]);
                sum += r;
                max = max.max(r);
                n += 1;
            }
        }
    }
    let mut m = Metrics::new();
    m.insert(
        "mean_overlap_over_d".into(),
        if n > 0 { sum / n as f64 } else { 0.0 },
    );
    m.insert("max_overlap_over_d".into(), max);
    m.insert("contacts".into(), pp as f64);
    m.insert(
        "coordination_number".into(),
        if p.n_owned > 0 {
            2.0 * pp as f64 / p.n_owned as f64
        } else {
            0.0
        },
    );
    m.insert("kinetic_energy_j".into(), kinetic_energy(p));
    m
}

/// All metrics of a scene's final state.
pub fn metrics(
    case: CaseKind,
    store: &Store,
    walls: &[Wall],
    frames: &[crate::dem::walls::WallFrame],
    bounds: (crate::dem::V3, crate::dem::V3),
) -> Metrics {
    let mut m = contact_metrics(store, walls, frames);
    match case {
        CaseKind::Packing => m.extend(packing::metrics(&store.p, bounds)),
        CaseKind::Drum => m.extend(drum::metrics(&store.p, walls)),
        CaseKind::Silo => m.extend(silo::metrics(&store.p, walls)),
        CaseKind::Vblender => m.extend(vblender::metrics(&store.p)),
        CaseKind::Generic => {}
    }
    m
}

/// Largest particle diameter, the unit of "away from the walls".
pub fn max_diameter(p: &Particles) -> f64 {
    p.radius[..p.n_owned].iter().copied().fold(0.0, f64::max) * 2.0
}
