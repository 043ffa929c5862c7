//! Time-step limits (physics.md): the Rayleigh wave time of the smallest particle and the
//! Hertz contact duration at the fastest expected impact, and what a scene's limits are
//! computed from (its smallest radius, the materials in use, the fastest expected speed).

use super::insertion::InsertionPlan;
use super::material::{Material, PairTable};
use super::particles::{ParticleState, V3};
use super::walls::Wall;

/// Rayleigh time T_R = pi R sqrt(rho/G) / (0.1631 nu + 0.8766), G = Y / (2 (1 + nu)).
pub fn rayleigh_time(radius: f64, density: f64, youngs: f64, poisson: f64) -> f64 {
    let g = youngs / (2.0 * (1.0 + poisson));
    std::f64::consts::PI * radius * (density / g).sqrt() / (0.1631 * poisson + 0.8766)
}

/// Hertz contact duration t_c = 2.8666 (m*^2 / (R* Y*^2 v))^(1/5).
pub fn hertz_duration(m_eff: f64, r_eff: f64, y_eff: f64, speed: f64) -> f64 {
    2.8666 * (m_eff * m_eff / (r_eff * y_eff * y_eff * speed)).powf(0.2)
}

/// Maximum Hertz overlap (15 m* v^2 / (16 Y* sqrt(R*)))^(2/5).
pub fn hertz_max_overlap(m_eff: f64, r_eff: f64, y_eff: f64, speed: f64) -> f64 {
    (15.0 * m_eff * speed * speed / (16.0 * y_eff * r_eff.sqrt())).powf(0.4)
}

/// Maximum Hertz force (4/3) Y* sqrt(R*) delta_max^(3/2).
pub fn hertz_max_force(m_eff: f64, r_eff: f64, y_eff: f64, speed: f64) -> f64 {
    let d = hertz_max_overlap(m_eff, r_eff, y_eff, speed);
    4.0 / 3.0 * y_eff * r_eff.sqrt() * d.powf(1.5)
}

/// The limits a scene's time step is checked against.
#[derive(Clone, Debug, serde::Serialize)]
pub struct StepLimits {
    pub rayleigh_s: f64,
    /// Shortest Hertz contact duration over the material pairs at `impact_speed`.
    pub hertz_s: f64,
    pub impact_speed: f64,
    /// dt may not exceed this fraction of the Rayleigh time ...
    pub rayleigh_fraction: f64,
    /// ... and must give at least this many steps per Hertz contact.
    pub steps_per_contact: f64,
}

impl StepLimits {
    pub const RAYLEIGH_FRACTION: f64 = 0.5;
    pub const STEPS_PER_CONTACT: f64 = 10.0;

    /// The limits of a scene whose smallest particle has radius `r_min`: the shortest Rayleigh
    /// time over the materials in `used`, and the shortest Hertz contact of such a particle with
    /// another of any material in use or with any wall, at the closing speed the fastest
    /// expected speed `v_expected` allows.
    pub fn of(
        r_min: f64,
        used: &[u16],
        materials: &[Material],
        table: &PairTable,
        walls: &[Wall],
        v_expected: f64,
    ) -> StepLimits {
        let mut rayleigh = f64::INFINITY;
        let mut hertz = f64::INFINITY;
        let mut impact_speed = v_expected;
        for &m in used {
            let mat = &materials[m as usize];
            rayleigh = rayleigh.min(rayleigh_time(
                r_min,
                mat.density,
                mat.youngs_modulus,
                mat.poisson,
            ));
            let mass = mat.sphere_mass(r_min);
            // Two particles can close at twice the fastest expected speed (head-on); a particle
            // meets a wall at that speed at most (wall motion is already in v_expected).
            let partners = used
                .iter()
                .map(|&o| (o, 0.5 * mass, 0.5 * r_min, 2.0 * v_expected))
                .chain(walls.iter().map(|w| (w.material, mass, r_min, v_expected)));
            for (o, m_eff, r_eff, v) in partners {
                let y = table.get(m, o).y_eff;
                let t = hertz_duration(m_eff, r_eff, y, v);
                if t < hertz {
                    hertz = t;
                    impact_speed = v;
                }
            }
        }
        StepLimits {
            rayleigh_s: rayleigh,
            hertz_s: hertz,
            impact_speed,
            rayleigh_fraction: Self::RAYLEIGH_FRACTION,
            steps_per_contact: Self::STEPS_PER_CONTACT,
        }
    }

    pub fn safe_dt(&self) -> f64 {
        (self.rayleigh_fraction * self.rayleigh_s).min(self.hertz_s / self.steps_per_contact)
    }

    /// None if `dt` is safe, else a message with the numbers.
    pub fn check(&self, dt: f64) -> Option<String> {
        if dt <= self.safe_dt() {
            return None;
        }
        Some(format!(
            "time step dt = {dt:.3e} s is above the safe limit {:.3e} s: Rayleigh time T_R = {:.3e} s \
             (dt = {:.3} T_R, at most {} allowed), Hertz contact duration t_c = {:.3e} s at {:.3} m/s \
             ({:.1} steps per contact, at least {} needed). Lower dt, or set allow_unsafe_dt = true to run anyway",
            self.safe_dt(),
            self.rayleigh_s,
            dt / self.rayleigh_s,
            self.rayleigh_fraction,
            self.hertz_s,
            self.impact_speed,
            self.hertz_s / dt,
            self.steps_per_contact
        ))
    }
}

/// Smallest and largest radius a scene's particles can have: the explicit particles and both
/// ends of every insertion plan's range (`(inf, 0)` when there are none).
pub fn radius_bounds(particles: &[ParticleState], insertion: &[InsertionPlan]) -> (f64, f64) {
    let radii = || {
        particles
            .iter()
            .map(|p| p.radius)
            .chain(insertion.iter().flat_map(|i| [i.radius.0, i.radius.1]))
    };
    (
        radii().fold(f64::INFINITY, f64::min),
        radii().fold(0.0, f64::max),
    )
}

/// The materials a scene's particles are made of, each once, in order of first use.
pub fn materials_in_use(particles: &[ParticleState], insertion: &[InsertionPlan]) -> Vec<u16> {
    let mut used = Vec::new();
    for m in particles
        .iter()
        .map(|p| p.material)
        .chain(insertion.iter().map(|i| i.material))
    {
        if !used.contains(&m) {
            used.push(m);
        }
    }
    used
}

/// The fastest speed a scene is expected to see: the fastest initial particle (its surface
/// speed from spin included), plus a free fall across the domain's diagonal, plus the fastest
/// wall surface within that reach; at least 1 mm/s.
pub fn expected_speed(
    particles: &[ParticleState],
    insertion: &[InsertionPlan],
    gravity: V3,
    bounds: (V3, V3),
    walls: &[Wall],
) -> f64 {
    let height = (bounds.1 - bounds.0).norm();
    let fall = (2.0 * gravity.norm() * height).sqrt();
    let v_init = particles
        .iter()
        .map(|p| p.vel.norm() + p.omega.norm() * p.radius)
        .chain(insertion.iter().map(|i| i.velocity.norm()))
        .fold(0.0, f64::max);
    let v_wall = walls
        .iter()
        .map(|w| w.max_surface_speed(height))
        .fold(0.0, f64::max);
    (v_init + fall + v_wall).max(1e-3)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dem::material::RollingLaw;

    fn material(name: &str, youngs_modulus: f64) -> Material {
        Material {
            name: name.into(),
            density: 2500.0,
            youngs_modulus,
            poisson: 0.3,
            restitution: 0.9,
            friction: 0.3,
            rolling_friction: 0.0,
        }
    }

    fn particle(material: u16, radius: f64) -> ParticleState {
        ParticleState {
            id: 0,
            key: crate::dem::NO_KEY,
            pos: V3::zeros(),
            vel: V3::zeros(),
            omega: V3::zeros(),
            radius,
            mass: 1.0,
            material,
        }
    }

    #[test]
    fn materials_in_use_are_listed_once_in_order_of_first_use() {
        let ps = [particle(1, 1e-3), particle(0, 2e-3), particle(1, 5e-4)];
        assert_eq!(materials_in_use(&ps, &[]), vec![1, 0]);
        assert_eq!(radius_bounds(&ps, &[]), (5e-4, 2e-3));
    }

    #[test]
    fn limits_are_set_by_the_stiffest_material_and_the_head_on_closing_speed() {
        let mats = [material("hard", 1e9), material("soft", 1e7)];
        let table = PairTable::new(&mats, 0.3, |_, _| RollingLaw::None);
        let (r, v) = (1e-3, 2.0);
        let l = StepLimits::of(r, &[0, 1], &mats, &table, &[], v);
        assert_eq!(l.rayleigh_s, rayleigh_time(r, 2500.0, 1e9, 0.3));
        // Without walls every partner is a particle, met head-on at twice the speed.
        assert_eq!(l.impact_speed, 2.0 * v);
        let m = mats[0].sphere_mass(r);
        let y = table.get(0, 0).y_eff;
        assert_eq!(l.hertz_s, hertz_duration(0.5 * m, 0.5 * r, y, 2.0 * v));
    }
}
