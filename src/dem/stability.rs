//! Time-step limits (physics.md): the Rayleigh wave time of the smallest particle and the
//! Hertz contact duration at the fastest expected impact.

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
