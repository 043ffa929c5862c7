//! Scene metrics: the figures each case reports in the JSON summary and the results tables.
//! Generic figures (overlaps, coordination, kinetic energy) apply to every scene; a case adds
//! its own (packing: the core solid fraction of the bed; drum: angle of repose and flowing
//! layer; silo: discharged mass; V-blender: Lacey mixing index).

pub mod drum;
pub mod packing;
pub mod silo;
pub mod vblender;

use crate::dem::walls::Wall;
use crate::dem::{system::kinetic_energy, Particles, Store};
use crate::util::choice::impl_choice;
use std::collections::BTreeMap;

/// The scene metrics family (a scene's `case`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CaseKind {
    Packing,
    Generic,
    Drum,
    Silo,
    Vblender,
}

impl_choice!(CaseKind, "case", {
    Packing => "packing",
    Generic => "generic",
    Drum => "drum",
    Silo => "silo",
    Vblender => "vblender",
});

pub type Metrics = BTreeMap<String, f64>;

/// Overlap statistics and coordination over the store's touching contacts.
pub fn contact_metrics(
    store: &Store,
    walls: &[Wall],
    frames: &[crate::dem::walls::WallFrame],
) -> Metrics {
    let p = &store.p;
    let mut sum = 0.0;
    let mut max: f64 = 0.0;
    let mut n = 0usize;
    let mut pp = 0usize;
    // Each contact once: at its lower-id end (a pair through a periodic face is listed at
    // both ends, one of them a ghost image).
    for (_, _, r) in store
        .pair_overlaps()
        .filter(|o| o.0 < p.n_owned && o.2 > 0.0)
    {
        sum += r;
        max = max.max(r);
        n += 1;
        pp += 1;
    }
    for (_, _, r) in store.wall_overlaps(walls, frames) {
        sum += r;
        max = max.max(r);
        n += 1;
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

/// All metrics of a scene's final state: the contact figures and the case's own.
pub fn metrics(
    case: CaseKind,
    store: &Store,
    walls: &[Wall],
    frames: &[crate::dem::walls::WallFrame],
    bounds: (crate::dem::V3, crate::dem::V3),
    removed_mass: f64,
) -> Metrics {
    let mut m = contact_metrics(store, walls, frames);
    m.extend(case_metrics(case, &store.p, walls, bounds, removed_mass));
    m
}

/// The case's own figures, from positions and velocities alone (no contact lists): what the
/// time series samples at every `output.every`. `removed_mass` is the mass that has left the
/// scene so far (a silo's discharge past its bin).
pub fn case_metrics(
    case: CaseKind,
    p: &Particles,
    walls: &[Wall],
    bounds: (crate::dem::V3, crate::dem::V3),
    removed_mass: f64,
) -> Metrics {
    match case {
        CaseKind::Packing => packing::metrics(p, bounds),
        CaseKind::Drum => drum::metrics(p, walls),
        CaseKind::Silo => silo::metrics(p, walls, removed_mass),
        CaseKind::Vblender => vblender::metrics(p),
        CaseKind::Generic => Metrics::new(),
    }
}

/// Figures of the whole run from its sampled case metrics (`(time, metrics)` in time order),
/// added to the final metrics: drum: the steady-state means of the repose angle and the
/// flowing layer over the second half of the run; silo: the steady mass flow rate.
pub fn series_summary(case: CaseKind, series: &[(f64, &Metrics)], end_time: f64) -> Metrics {
    match case {
        CaseKind::Drum => drum::steady(series, end_time),
        CaseKind::Silo => silo::flow_rate(series),
        _ => Metrics::new(),
    }
}

/// Mean of metric `key` over the samples at or after `from`, with the number of samples.
pub fn mean_after(series: &[(f64, &Metrics)], key: &str, from: f64) -> Option<(f64, usize)> {
    let v: Vec<f64> = series
        .iter()
        .filter(|(t, _)| *t >= from)
        .filter_map(|(_, m)| m.get(key).copied())
        .collect();
    (!v.is_empty()).then(|| (v.iter().sum::<f64>() / v.len() as f64, v.len()))
}

/// Largest particle diameter, the unit of "away from the walls".
pub fn max_diameter(p: &Particles) -> f64 {
    p.radius[..p.n_owned].iter().copied().fold(0.0, f64::max) * 2.0
}
