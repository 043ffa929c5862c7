//! Particles as a structure of arrays: one `Vec` per field, every field indexed by the particle's
//! local slot. The first `n_owned` slots are the particles this store integrates; the rest are
//! ghosts (read-only copies of particles owned elsewhere, refreshed every step by the domain).
//!
//! Field lists (what moves where, LAMMPS-style):
//! - migrate with a particle: id, order key, pos, vel, omega, radius, mass, material, plus its
//!   contact history rows (particle and wall contacts, kept by `neighbour::Contacts`);
//! - ghosts carry: id, order key, pos, vel, omega, radius, mass, material;
//! - summed back from ghosts: nothing. A contact that crosses ranks is computed on both sides
//!   from identical inputs, so each rank owns the force on its own particle (no reverse comm).
//! - local only: force, torque, ref_pos (position at the last neighbour build), and
//!   inv_mass / inv_inertia (derived from mass and radius wherever the particle lands).

use nalgebra::Vector3;

use super::memory::{part, total, Part};

pub type V3 = Vector3<f64>;

#[derive(Clone, Debug, Default)]
pub struct Particles {
    pub n_owned: usize,
    pub id: Vec<u64>,
    /// Each particle's order key (`dem::order`): where it comes in every sum of its partners'
    /// forces. `NO_KEY` until the store's next sort gives it one.
    pub key: Vec<u64>,
    pub pos: Vec<V3>,
    pub vel: Vec<V3>,
    pub omega: Vec<V3>,
    pub force: Vec<V3>,
    pub torque: Vec<V3>,
    pub radius: Vec<f64>,
    pub mass: Vec<f64>,
    pub material: Vec<u16>,
    pub ref_pos: Vec<V3>,
    /// 1/m and 1/I, derived at insertion so the integrator multiplies instead of dividing.
    pub inv_mass: Vec<f64>,
    pub inv_inertia: Vec<f64>,
    /// Whether every owned particle's force and torque are zero: set by the opening kick
    /// (`integrate::kick_drift`, or the force pass that does it, `forces::Kick::drift`), which
    /// reads them for the last time and zeroes them, cleared
    /// by the force pass, which then only zeroes the ghosts' (else all) before it sums.
    /// Particles added or moved keep it true (they come with zeros).
    pub sums_zero: bool,
}

/// One particle's state, for insertion, migration and tests.
#[derive(Clone, Debug, PartialEq)]
pub struct ParticleState {
    pub id: u64,
    /// The order key (`Particles::key`); `NO_KEY` for a new particle.
    pub key: u64,
    pub pos: V3,
    pub vel: V3,
    pub omega: V3,
    pub radius: f64,
    pub mass: f64,
    pub material: u16,
}

/// The order key of a particle that has none yet (inserted since the last sort).
pub const NO_KEY: u64 = u64::MAX;

impl Particles {
    pub fn len(&self) -> usize {
        self.id.len()
    }
    pub fn is_empty(&self) -> bool {
        self.id.is_empty()
    }
    pub fn n_ghost(&self) -> usize {
        self.len() - self.n_owned
    }

    /// Appends an owned particle. Only valid while there are no ghosts (ghosts sit after the
    /// owned slots; the domain drops them before it adds owned particles).
    pub fn push_owned(&mut self, p: &ParticleState) {
        assert_eq!(self.n_ghost(), 0, "push_owned with ghosts present");
        self.push(p);
        self.n_owned += 1;
    }

    /// Appends a ghost copy after the owned particles.
    pub fn push_ghost(&mut self, p: &ParticleState) {
        self.push(p);
    }

    fn push(&mut self, p: &ParticleState) {
        self.id.push(p.id);
        self.key.push(p.key);
        self.pos.push(p.pos);
        self.vel.push(p.vel);
        self.omega.push(p.omega);
        self.force.push(V3::zeros());
        self.torque.push(V3::zeros());
        self.radius.push(p.radius);
        self.mass.push(p.mass);
        self.material.push(p.material);
        self.ref_pos.push(p.pos);
        self.inv_mass.push(1.0 / p.mass);
        self.inv_inertia
            .push(1.0 / (0.4 * p.mass * p.radius * p.radius));
    }

    pub fn state(&self, i: usize) -> ParticleState {
        ParticleState {
            id: self.id[i],
            key: self.key[i],
            pos: self.pos[i],
            vel: self.vel[i],
            omega: self.omega[i],
            radius: self.radius[i],
            mass: self.mass[i],
            material: self.material[i],
        }
    }

    /// Overwrites the kinematic state of slot `i` (ghost refresh).
    pub fn set_kinematics(&mut self, i: usize, pos: V3, vel: V3, omega: V3) {
        self.pos[i] = pos;
        self.vel[i] = vel;
        self.omega[i] = omega;
    }

    /// Room for `n` more particles in every array, exactly: the domain calls it before it
    /// appends a rebuild's ghosts, so that the arrays, left at the owned count by the sort
    /// (`permute_owned`), grow once to their new length instead of doubling (which held a
    /// store with ghosts, every rank of a decomposition and every periodic one, at up to
    /// twice the particle arrays' bytes).
    pub fn reserve_exact(&mut self, n: usize) {
        self.id.reserve_exact(n);
        self.key.reserve_exact(n);
        self.pos.reserve_exact(n);
        self.vel.reserve_exact(n);
        self.omega.reserve_exact(n);
        self.force.reserve_exact(n);
        self.torque.reserve_exact(n);
        self.radius.reserve_exact(n);
        self.mass.reserve_exact(n);
        self.material.reserve_exact(n);
        self.ref_pos.reserve_exact(n);
        self.inv_mass.reserve_exact(n);
        self.inv_inertia.reserve_exact(n);
    }

    pub fn truncate_ghosts(&mut self) {
        let n = self.n_owned;
        self.id.truncate(n);
        self.key.truncate(n);
        self.pos.truncate(n);
        self.vel.truncate(n);
        self.omega.truncate(n);
        self.force.truncate(n);
        self.torque.truncate(n);
        self.radius.truncate(n);
        self.mass.truncate(n);
        self.material.truncate(n);
        self.ref_pos.truncate(n);
        self.inv_mass.truncate(n);
        self.inv_inertia.truncate(n);
    }

    /// Reorders the owned particles: new slot `k` takes old slot `perm[k]`. Ghosts must be absent.
    pub fn permute_owned(&mut self, perm: &[usize]) {
        assert_eq!(self.n_ghost(), 0);
        fn apply<T: Copy>(v: &mut Vec<T>, perm: &[usize]) {
            let old = std::mem::take(v);
            v.extend(perm.iter().map(|&k| old[k]));
        }
        apply(&mut self.id, perm);
        apply(&mut self.key, perm);
        apply(&mut self.pos, perm);
        apply(&mut self.vel, perm);
        apply(&mut self.omega, perm);
        apply(&mut self.force, perm);
        apply(&mut self.torque, perm);
        apply(&mut self.radius, perm);
        apply(&mut self.mass, perm);
        apply(&mut self.material, perm);
        apply(&mut self.ref_pos, perm);
        apply(&mut self.inv_mass, perm);
        apply(&mut self.inv_inertia, perm);
        self.n_owned = perm.len();
    }

    /// Removes the owned particles whose flag is set, keeping the order of the rest; returns
    /// the removed states. Ghosts must be absent.
    pub fn remove_owned(&mut self, remove: &[bool]) -> Vec<ParticleState> {
        assert_eq!(self.n_ghost(), 0);
        let gone: Vec<ParticleState> = (0..self.len())
            .filter(|&i| remove[i])
            .map(|i| self.state(i))
            .collect();
        let keep: Vec<usize> = (0..self.len()).filter(|&i| !remove[i]).collect();
        self.permute_owned(&keep);
        gone
    }

    /// Moment of inertia of a solid sphere: 2/5 m R^2.
    #[inline(always)]
    pub fn inertia(&self, i: usize) -> f64 {
        0.4 * self.mass[i] * self.radius[i] * self.radius[i]
    }

    /// Each particle array's bytes (`dem::memory`).
    pub fn memory(&self) -> Vec<Part> {
        vec![
            part("particles.id", &self.id),
            part("particles.key", &self.key),
            part("particles.pos", &self.pos),
            part("particles.vel", &self.vel),
            part("particles.omega", &self.omega),
            part("particles.force", &self.force),
            part("particles.torque", &self.torque),
            part("particles.radius", &self.radius),
            part("particles.mass", &self.mass),
            part("particles.material", &self.material),
            part("particles.ref_pos", &self.ref_pos),
            part("particles.inv_mass", &self.inv_mass),
            part("particles.inv_inertia", &self.inv_inertia),
        ]
    }

    /// Bytes held by the particle arrays (capacity, not just length).
    pub fn bytes(&self) -> usize {
        total(&self.memory())
    }
}
