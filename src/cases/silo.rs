//! Silo: the discharged mass (particles below the outlet) at the end of the run.
//!
//! The outlet height is the height of the stopper: the first wall with a finite active window
//! (the removable flat wall that closes the outlet during filling); z = 0 when there is none.
//! The steady mass flow rate is the slope of the discharged mass against time over the steady
//! window; a final state gives one point of that curve (`discharged_mass_kg`), the curve itself
//! comes from the sampled frames.
//!
//! Beverloo-type estimate for a slot outlet of width w and thickness T (Beverloo, Leniger &
//! van de Velde 1961, slot form as in Nedderman 1992, eq. 10.14, with the 2D constant of
//! Mankoc et al. 2007): W = C rho_b sqrt(g) (w - k d)^(3/2) T, C = 1.03, k = 1.5, rho_b the
//! bulk density. `beverloo_slot` computes it.

use super::Metrics;
use crate::dem::walls::{Shape, Wall};
use crate::dem::Particles;

/// Beverloo-type mass flow rate (kg/s) through a slot of width `w` and thickness `t`.
pub fn beverloo_slot(rho_bulk: f64, g: f64, w: f64, d: f64, t: f64) -> f64 {
    const C: f64 = 1.03;
    const K: f64 = 1.5;
    C * rho_bulk * g.sqrt() * (w - K * d).max(0.0).powf(1.5) * t
}

/// Height of the outlet: the stopper's, else 0.
pub fn outlet_z(walls: &[Wall]) -> f64 {
    walls
        .iter()
        .filter(|w| w.active.1.is_finite())
        .find_map(|w| match &w.shape {
            Shape::Rectangle(r) => Some(r.centre.z),
            Shape::Plane { point, .. } => Some(point.z),
            Shape::Disc(d) => Some(d.centre.z),
            Shape::Cylinder(_) => None,
        })
        .unwrap_or(0.0)
}

pub fn metrics(p: &Particles, walls: &[Wall]) -> Metrics {
    let mut m = Metrics::new();
    let z0 = outlet_z(walls);
    let n = p.n_owned;
    let total: f64 = p.mass[..n].iter().sum();
    let below: f64 = (0..n).filter(|&i| p.pos[i].z < z0).map(|i| p.mass[i]).sum();
    m.insert("outlet_z_m".into(), z0);
    m.insert("discharged_mass_kg".into(), below);
    m.insert("retained_mass_kg".into(), total - below);
    m.insert(
        "discharged_fraction".into(),
        if total > 0.0 { below / total } else { 0.0 },
    );
    m
}
