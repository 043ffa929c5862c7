//! Silo: the discharged mass (particles below the outlet, and those removed after falling
//! out of the bin) against time, and the steady mass flow rate.
//!
//! The outlet height is the height of the stopper: the first wall with a finite active window
//! (the removable flat wall that closes the outlet during filling); z = 0 when there is none.
//! The steady mass flow rate is the slope of the discharged mass against time over the steady
//! window: every sample of the run's time series carries `discharged_mass_kg`, and
//! `flow_rate` fits the slope over the steady window at the end of the run.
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

/// Discharged mass: particles below the outlet plus `removed_mass`, those that already fell
/// out of the bin and were removed from the scene.
pub fn metrics(p: &Particles, walls: &[Wall], removed_mass: f64) -> Metrics {
    let mut m = Metrics::new();
    let z0 = outlet_z(walls);
    let n = p.n_owned;
    let present: f64 = p.mass[..n].iter().sum();
    let below: f64 = (0..n).filter(|&i| p.pos[i].z < z0).map(|i| p.mass[i]).sum();
    let discharged = below + removed_mass;
    let total = present + removed_mass;
    m.insert("outlet_z_m".into(), z0);
    m.insert("discharged_mass_kg".into(), discharged);
    m.insert("retained_mass_kg".into(), total - discharged);
    m.insert("removed_mass_kg".into(), removed_mass);
    m.insert(
        "discharged_fraction".into(),
        if total > 0.0 { discharged / total } else { 0.0 },
    );
    m
}

/// Discharged fractions bounding the steady window: past the start-up transient after the
/// outlet opens, before the hopper empties and the flow slows.
pub const STEADY_FRACTION: (f64, f64) = (0.1, 0.6);

/// The steady mass flow rate: the least-squares slope of the discharged mass against time
/// over the samples whose discharged fraction lies in `STEADY_FRACTION`
/// (`mass_flow_rate_kg_s`, with the window's times and sample count). Nothing when fewer than
/// three samples fall in the window (the run ended too early or the outlet jammed).
pub fn flow_rate(series: &[(f64, &Metrics)]) -> Metrics {
    let mut m = Metrics::new();
    let pts: Vec<(f64, f64)> = series
        .iter()
        .filter_map(|(t, s)| {
            let f = *s.get("discharged_fraction")?;
            (f >= STEADY_FRACTION.0 && f <= STEADY_FRACTION.1)
                .then(|| (*t, *s.get("discharged_mass_kg").unwrap_or(&0.0)))
        })
        .collect();
    if pts.len() < 3 {
        return m;
    }
    let (_, slope) = super::drum::line_fit(&pts);
    m.insert("mass_flow_rate_kg_s".into(), slope);
    m.insert("flow_window_start_s".into(), pts[0].0);
    m.insert("flow_window_end_s".into(), pts[pts.len() - 1].0);
    m.insert("flow_window_samples".into(), pts.len() as f64);
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A discharge at exactly 0.2 kg/s between a start-up and a slowing tail: the fit sees
    /// only the steady window and returns the slope to rounding.
    #[test]
    fn flow_rate_is_the_slope_over_the_steady_window() {
        let total = 1.0;
        let series: Vec<(f64, Metrics)> = (0..=60)
            .map(|k| {
                let t = k as f64 * 0.1;
                // 0.2 kg/s from t = 1 to t = 4 (0 to 60 %), then halved; nothing before.
                let m = if t < 1.0 {
                    0.0
                } else if t <= 4.0 {
                    0.2 * (t - 1.0)
                } else {
                    (0.6 + 0.1 * (t - 4.0)).min(total)
                };
                let mut s = Metrics::new();
                s.insert("discharged_mass_kg".into(), m);
                s.insert("discharged_fraction".into(), m / total);
                (t, s)
            })
            .collect();
        let refs: Vec<(f64, &Metrics)> = series.iter().map(|(t, m)| (*t, m)).collect();
        let f = flow_rate(&refs);
        assert!((f["mass_flow_rate_kg_s"] - 0.2).abs() < 1e-12, "{f:?}");
        assert!(f["flow_window_start_s"] >= 1.5 - 1e-9 && f["flow_window_end_s"] <= 4.0 + 1e-9);
        // Too few samples in the window: no rate rather than a guess.
        assert!(flow_rate(&refs[..16]).is_empty());
    }
}
