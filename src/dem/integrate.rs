//! Velocity Verlet with proper half steps (physics.md):
//! v(n+1/2) = v(n) + a(n) dt/2; x(n+1) = x(n) + v(n+1/2) dt; forces at x(n+1);
//! v(n+1) = v(n+1/2) + a(n+1) dt/2; the same for spins with torque / (2/5 m R^2).
//!
//! A step streams the particle arrays twice: `kick_drift` here (opening half kick, drift and
//! the displacement check), and the force stage, which applies the closing half kick and the
//! blow-up check as it finishes each particle (`forces::compute`). Once: when nothing reads
//! the state between two steps (no sample, frame, checkpoint or insertion), the run driver
//! has the force stage do the next step's opening kick and drift as well, with the same
//! operations in the same order (`forces::Kick::drift`, `Domain::end_step`), and the next
//! step skips `kick_drift`. Max reductions use four independent lanes, keeping their latency
//! chain off the critical path.

use super::particles::{Particles, V3};

/// What the checked kick measured.
#[derive(Clone, Copy, Debug)]
pub struct KickCheck {
    /// Largest squared surface speed |v|^2 + |w R|^2 (NaN if any state is NaN).
    pub vmax2: f64,
    /// Kinetic energy (translational + rotational) and mass of the owned particles.
    pub kinetic: f64,
    pub mass: f64,
    /// Deepest overlap beyond half the contact's diameter sum (m): positive when two centres
    /// are closer than their mean radius, or a centre is past a wall's surface, i.e. a
    /// particle is passing through another or through a wall (a contact far too soft for
    /// its impact). The step then fails (`TroubleKind::Penetration`).
    pub deep: f64,
    /// With the next step's opening kick and drift fused in (`forces::Kick::drift`): the
    /// largest squared displacement since the last build after that drift, what
    /// `kick_drift` returns; None otherwise. Each store's own: a driver reduces it apart.
    pub moved2: Option<f64>,
}

/// The opening half kick and the drift in one pass (what a step does first): the arrays are
/// streamed once instead of twice, which matters once they outgrow the caches. Returns the
/// largest squared displacement since the last build.
///
/// The force and torque are read here for the last time: each is left zero, the pair pass's
/// starting sums (`Particles::sums_zero`), which spares the force stage a pass of its own to
/// zero them.
pub fn kick_drift(p: &mut Particles, gravity: V3, half_dt: f64, dt: f64) -> f64 {
    let n = p.n_owned;
    let (mut a, c) = split(p);
    let mut m = [0.0f64; 4];
    for k in 0..n {
        let v = a.vel[k] + (a.force[k] * c.inv_mass[k] + gravity) * half_dt;
        let w = a.omega[k] + a.torque[k] * (c.inv_inertia[k] * half_dt);
        let d2 = a.drift(k, v, w, dt);
        let l = k & 3;
        m[l] = if d2 > m[l] { d2 } else { m[l] };
    }
    p.sums_zero = true;
    m[0].max(m[1]).max(m[2].max(m[3]))
}

/// The owned particles' arrays a kick and a drift write, borrowed once for a loop over
/// them (`split`): inside it nothing else can change them, so the loop keeps them in
/// registers instead of reloading each from the store per particle.
pub struct KickArrays<'a> {
    pub vel: &'a mut [V3],
    pub omega: &'a mut [V3],
    pub force: &'a mut [V3],
    pub torque: &'a mut [V3],
    pub pos: &'a mut [V3],
    pub ref_pos: &'a [V3],
}

/// The owned particles' constants a kick reads.
pub struct KickConstants<'a> {
    pub radius: &'a [f64],
    pub mass: &'a [f64],
    pub inv_mass: &'a [f64],
    pub inv_inertia: &'a [f64],
}

/// The owned particles' arrays of a kick and a drift, split from the store.
pub fn split(p: &mut Particles) -> (KickArrays<'_>, KickConstants<'_>) {
    let n = p.n_owned;
    (
        KickArrays {
            vel: &mut p.vel[..n],
            omega: &mut p.omega[..n],
            force: &mut p.force[..n],
            torque: &mut p.torque[..n],
            pos: &mut p.pos[..n],
            ref_pos: &p.ref_pos[..n],
        },
        KickConstants {
            radius: &p.radius[..n],
            mass: &p.mass[..n],
            inv_mass: &p.inv_mass[..n],
            inv_inertia: &p.inv_inertia[..n],
        },
    )
}

impl KickArrays<'_> {
    /// Particle k after its opening half kick (`v`, `w`: its new velocity and spin): both
    /// stored, its force and torque zeroed (read for the last time), its drift; returns its
    /// squared displacement since the last build. The one body of the drift, for `kick_drift`
    /// and for the force pass that does the next step's opening kick itself
    /// (`forces::Kick::drift`), so the two give the same bits by construction.
    #[inline(always)]
    pub fn drift(&mut self, k: usize, v: V3, w: V3, dt: f64) -> f64 {
        self.vel[k] = v;
        self.omega[k] = w;
        self.force[k] = V3::zeros();
        self.torque[k] = V3::zeros();
        let x = self.pos[k] + v * dt;
        self.pos[k] = x;
        (x - self.ref_pos[k]).norm_squared()
    }
}
