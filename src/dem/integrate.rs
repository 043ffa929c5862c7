//! Velocity Verlet with proper half steps (physics.md):
//! v(n+1/2) = v(n) + a(n) dt/2; x(n+1) = x(n) + v(n+1/2) dt; forces at x(n+1);
//! v(n+1) = v(n+1/2) + a(n+1) dt/2; the same for spins with torque / (2/5 m R^2).
//!
//! The update loops carry no reduction, so they stay simple streams; the checks (largest
//! speed, largest displacement) are separate passes with four independent accumulators,
//! which keeps a max-reduction's latency chain off the critical path.

use super::particles::{Particles, V3};

/// Half kick of owned particles, without checks (the first half of a step).
pub fn kick(p: &mut Particles, gravity: V3, half_dt: f64) {
    let n = p.n_owned;
    for ((v, f), im) in p.vel[..n]
        .iter_mut()
        .zip(&p.force[..n])
        .zip(&p.inv_mass[..n])
    {
        *v += (f * *im + gravity) * half_dt;
    }
    for ((w, t), ii) in p.omega[..n]
        .iter_mut()
        .zip(&p.torque[..n])
        .zip(&p.inv_inertia[..n])
    {
        *w += t * (*ii * half_dt);
    }
}

/// What the checked kick measured.
#[derive(Clone, Copy, Debug)]
pub struct KickCheck {
    /// Largest squared surface speed |v|^2 + |w R|^2 (NaN if any state is NaN).
    pub vmax2: f64,
    /// Kinetic energy (translational + rotational) and mass of the owned particles.
    pub kinetic: f64,
    pub mass: f64,
}

/// Half kick, then the figures of the blow-up checks.
pub fn kick_checked(p: &mut Particles, gravity: V3, half_dt: f64) -> KickCheck {
    kick(p, gravity, half_dt);
    let n = p.n_owned;
    let mut m = [0.0f64; 4];
    let mut bad = false;
    let (mut ke, mut mass) = (0.0, 0.0);
    for (k, (((v, w), r), pm)) in p.vel[..n]
        .iter()
        .zip(&p.omega[..n])
        .zip(&p.radius[..n])
        .zip(&p.mass[..n])
        .enumerate()
    {
        let (v2, w2) = (v.norm_squared(), w.norm_squared() * r * r);
        let s2 = v2 + w2;
        // NaN compares false both ways: caught by the flag, not the max.
        bad |= s2.is_nan();
        let l = k & 3;
        m[l] = if s2 > m[l] { s2 } else { m[l] };
        ke += pm * (v2 + 0.4 * w2);
        mass += pm;
    }
    let vmax2 = if bad {
        f64::NAN
    } else {
        m[0].max(m[1]).max(m[2].max(m[3]))
    };
    KickCheck {
        vmax2,
        kinetic: 0.5 * ke,
        mass,
    }
}

/// The opening half kick and the drift in one pass (what a step does first): the arrays are
/// streamed once instead of twice, which matters once they outgrow the caches. Returns the
/// largest squared displacement since the last build. Same arithmetic as `kick` then `drift`.
pub fn kick_drift(p: &mut Particles, gravity: V3, half_dt: f64, dt: f64) -> f64 {
    let n = p.n_owned;
    let mut m = [0.0f64; 4];
    for k in 0..n {
        let v = p.vel[k] + (p.force[k] * p.inv_mass[k] + gravity) * half_dt;
        p.vel[k] = v;
        p.omega[k] += p.torque[k] * (p.inv_inertia[k] * half_dt);
        let x = p.pos[k] + v * dt;
        p.pos[k] = x;
        let d2 = (x - p.ref_pos[k]).norm_squared();
        let l = k & 3;
        m[l] = if d2 > m[l] { d2 } else { m[l] };
    }
    m[0].max(m[1]).max(m[2].max(m[3]))
}

/// Moves owned particles; returns the largest squared displacement since the last build.
pub fn drift(p: &mut Particles, dt: f64) -> f64 {
    let n = p.n_owned;
    for (x, v) in p.pos[..n].iter_mut().zip(&p.vel[..n]) {
        *x += v * dt;
    }
    let mut m = [0.0f64; 4];
    for (k, (x, r)) in p.pos[..n].iter().zip(&p.ref_pos[..n]).enumerate() {
        let d2 = (x - r).norm_squared();
        let l = k & 3;
        m[l] = if d2 > m[l] { d2 } else { m[l] };
    }
    m[0].max(m[1]).max(m[2].max(m[3]))
}
