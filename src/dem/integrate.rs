//! Velocity Verlet with proper half steps (physics.md):
//! v(n+1/2) = v(n) + a(n) dt/2; x(n+1) = x(n) + v(n+1/2) dt; forces at x(n+1);
//! v(n+1) = v(n+1/2) + a(n+1) dt/2; the same for spins with torque / (2/5 m R^2).
//! The loops also return what the step's checks need, so checking costs no extra pass.

use super::particles::{Particles, V3};

/// Half kick of owned particles; returns the largest squared speed (NaN if any is NaN).
pub fn kick(p: &mut Particles, gravity: V3, half_dt: f64) -> f64 {
    let mut vmax2 = 0.0f64;
    let mut bad = false;
    for i in 0..p.n_owned {
        let inv_m = 1.0 / p.mass[i];
        let v = p.vel[i] + (p.force[i] * inv_m + gravity) * half_dt;
        p.vel[i] = v;
        let inv_i = 1.0 / p.inertia(i);
        p.omega[i] += p.torque[i] * (inv_i * half_dt);
        let v2 = v.norm_squared() + p.omega[i].norm_squared() * p.radius[i] * p.radius[i];
        // `!(v2 <= ..)` is true for NaN as well.
        bad |= !(v2 <= f64::MAX);
        vmax2 = vmax2.max(v2);
    }
    if bad {
        f64::NAN
    } else {
        vmax2
    }
}

/// Moves owned particles; returns the largest squared displacement since the last build.
pub fn drift(p: &mut Particles, dt: f64) -> f64 {
    let mut dmax2 = 0.0f64;
    for i in 0..p.n_owned {
        p.pos[i] += p.vel[i] * dt;
        dmax2 = dmax2.max((p.pos[i] - p.ref_pos[i]).norm_squared());
    }
    dmax2
}
