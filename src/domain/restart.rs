//! A domain's state taken out for a checkpoint and put back at a restart (the file format is
//! `sim::checkpoint`'s).
//!
//! What the future of a domain depends on: every particle's state, the force and torque of
//! its last force pass (the next opening kick uses them), its contact history (tangential and
//! rolling, particle and wall contacts), its position at the last neighbour build (the
//! rebuild criterion), the walls' travel since that build, the clocks, the particles removed
//! per rank, the owner map and, when a trace is recorded, the open interval. Positions at
//! the last build also say where every particle was owned and which ghosts were sent then,
//! so a restart on the same decomposition rebuilds exactly the lists of the last build (at
//! the particles' positions and the walls' frames of then), puts the current kinematics
//! back and carries on: the same pair slots and wall candidates, the same rebuild schedule,
//! so even the counted work is the same as the uninterrupted run's. On another
//! decomposition the lists differ, the physics does not (the invariance contract).

use super::wire::{Reader, Writer};
use super::{Domain, Transport};
use crate::dem::contact::History;
use crate::dem::neighbour::ParticleHistory;
use crate::dem::{ParticleState, V3};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// One owned particle as a checkpoint holds it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SavedParticle {
    pub id: u64,
    /// The order key (`dem::order`). Kept apart in the file (`sim::checkpoint::Body::keys`),
    /// so that a checkpoint of the format before keys still reads.
    #[serde(skip, default = "no_key")]
    pub key: u64,
    pub pos: [f64; 3],
    pub vel: [f64; 3],
    pub omega: [f64; 3],
    pub force: [f64; 3],
    pub torque: [f64; 3],
    /// Position at the last neighbour build.
    pub ref_pos: [f64; 3],
    pub radius: f64,
    pub mass: f64,
    pub material: u16,
    /// Active contacts: (partner id, tangential overlap, rolling spring torque).
    pub contacts: Vec<(u64, [f64; 3], [f64; 3])>,
    /// Active wall contacts: (wall index, tangential overlap, rolling spring torque).
    pub walls: Vec<(u16, [f64; 3], [f64; 3])>,
}

/// Everything of a domain a restart needs (see the module doc).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DomainState {
    pub step: u64,
    pub rebuilds: u64,
    pub last_build: u64,
    pub wall_travel: f64,
    /// Particles inserted so far (removed ones included).
    pub inserted: usize,
    /// Per rank (rank order): particles removed for leaving the scene, and their mass.
    pub removed: Vec<(u64, f64)>,
    /// Owner of every background cell.
    pub owner: Vec<u32>,
    /// Every owned particle, in id order.
    pub particles: Vec<SavedParticle>,
    /// The trace interval being recorded, every rank's sums up to this step included.
    pub trace: Option<crate::trace::Interval>,
}

fn no_key() -> u64 {
    crate::dem::NO_KEY
}

fn arr(v: &V3) -> [f64; 3] {
    [v.x, v.y, v.z]
}

fn v3(a: &[f64; 3]) -> V3 {
    V3::new(a[0], a[1], a[2])
}

fn hist(t: &[f64; 3], r: &[f64; 3]) -> History {
    History {
        tangential: v3(t),
        rolling: v3(r),
    }
}

impl<T: Transport> Domain<T> {
    /// The state of every rank (collective under MPI: every process gets all of it).
    pub fn snapshot(&mut self) -> DomainState {
        if let Some(iv) = self.trace.as_mut() {
            // A flush only moves the sums since the last one into the interval: closing it
            // later gives the same totals.
            for r in &mut self.ranks {
                r.trace_flush(iv);
            }
        }
        let local: Vec<Vec<u8>> = self
            .ranks
            .iter()
            .map(|r| {
                let p = &r.store.p;
                let h = r.store.contacts.export_history(p);
                let mut w = Writer::default();
                w.u64(r.removed);
                w.f64(r.removed_mass);
                w.u32(p.n_owned as u32);
                for i in 0..p.n_owned {
                    w.state(&p.state(i));
                    w.v3(&p.force[i]);
                    w.v3(&p.torque[i]);
                    w.v3(&p.ref_pos[i]);
                    w.particle_history(&h.row(i));
                }
                w.buf
            })
            .collect();
        let all = if self.distributed() {
            self.transport.allgather(local)
        } else {
            local
        };
        let mut removed = Vec::with_capacity(all.len());
        let mut particles = Vec::with_capacity(self.n_particles());
        for buf in &all {
            let mut rd = Reader::new(buf);
            removed.push((rd.u64(), rd.f64()));
            for _ in 0..rd.u32() {
                let s = rd.state();
                let (force, torque, ref_pos) = (rd.v3(), rd.v3(), rd.v3());
                let h = rd.particle_history();
                particles.push(SavedParticle {
                    id: s.id,
                    key: s.key,
                    pos: arr(&s.pos),
                    vel: arr(&s.vel),
                    omega: arr(&s.omega),
                    force: arr(&force),
                    torque: arr(&torque),
                    ref_pos: arr(&ref_pos),
                    radius: s.radius,
                    mass: s.mass,
                    material: s.material,
                    contacts: h
                        .contacts
                        .iter()
                        .map(|(p, x)| (*p, arr(&x.tangential), arr(&x.rolling)))
                        .collect(),
                    walls: h
                        .walls
                        .iter()
                        .map(|(w, x)| (*w, arr(&x.tangential), arr(&x.rolling)))
                        .collect(),
                });
            }
        }
        particles.sort_by_key(|p| p.id);
        DomainState {
            step: self.step,
            rebuilds: self.rebuilds,
            last_build: self.last_build,
            wall_travel: self.wall_travel,
            inserted: self.n_total,
            removed,
            owner: self.decomp.owner.clone(),
            particles,
            trace: self.trace.clone(),
        }
    }

    /// Puts a saved state into this domain, which must be new (no particles, nothing
    /// stepped); its decomposition may differ from the saved one. Each hosted rank takes the
    /// particles its cells held at the last build, the lists of that build are rebuilt at
    /// the positions and wall frames of then, and the current kinematics and forces go back
    /// in: the next step is the one the interrupted run would have taken.
    pub fn restore(&mut self, st: &DomainState) {
        assert_eq!(self.n_total, 0, "restore into a new domain");
        for r in &mut self.ranks {
            r.detach();
        }
        for sp in &st.particles {
            let at = v3(&sp.ref_pos);
            if let Some(k) = self.local(self.decomp.owner_of(&at)) {
                let r = &mut self.ranks[k];
                r.store.p.push_owned(&ParticleState {
                    id: sp.id,
                    key: sp.key,
                    pos: at,
                    vel: v3(&sp.vel),
                    omega: v3(&sp.omega),
                    radius: sp.radius,
                    mass: sp.mass,
                    material: sp.material,
                });
                r.pending
                    .as_mut()
                    .expect("detached")
                    .push_row(&ParticleHistory {
                        contacts: sp
                            .contacts
                            .iter()
                            .map(|(p, t, ro)| (*p, hist(t, ro)))
                            .collect(),
                        walls: sp
                            .walls
                            .iter()
                            .map(|(w, t, ro)| (*w, hist(t, ro)))
                            .collect(),
                    });
            }
        }
        // The build of `last_build`: ghosts and lists at the positions of then.
        self.frames = self.phys.frames(st.last_build as f64 * self.phys.dt);
        let (phys, decomp) = (&self.phys, &self.decomp);
        self.crew.each(&mut self.ranks, self.clock, |r, _| {
            r.outbox.clear();
            let h = r.pending.take().expect("detached");
            r.pending = Some(r.store.sort_owned(phys, h, false));
            r.pack_ghosts(decomp);
        });
        self.exchange();
        let (phys, ngrid, frames) = (&self.phys, &self.ngrid, &self.frames[..]);
        let periodic = self.decomp.periodic.is_some();
        self.crew.each(&mut self.ranks, self.clock, |r, _| {
            r.unpack_ghosts(periodic);
            r.build(phys, ngrid, frames);
            r.request_needed();
        });
        // The ghost requests, applied at the next step's kinematics packing as after any build.
        self.exchange();
        if let Some(iv) = &st.trace {
            let grid = &self.decomp.grid;
            let mut scratch = crate::trace::Interval::default();
            for r in &mut self.ranks {
                r.trace_on();
                r.trace_rebuilt(grid, &mut scratch);
            }
            self.trace = Some(iv.clone());
        }
        // Now the state of the checkpoint's step (ghosts are refreshed before they are read).
        let by_id: HashMap<u64, &SavedParticle> = st.particles.iter().map(|p| (p.id, p)).collect();
        for r in &mut self.ranks {
            let p = &mut r.store.p;
            for i in 0..p.n_owned {
                let sp = by_id[&p.id[i]];
                p.pos[i] = v3(&sp.pos);
                p.vel[i] = v3(&sp.vel);
                p.omega[i] = v3(&sp.omega);
                p.force[i] = v3(&sp.force);
                p.torque[i] = v3(&sp.torque);
                p.ref_pos[i] = v3(&sp.ref_pos);
            }
            // The saved forces are the next opening kick's, not zero sums.
            p.sums_zero = false;
        }
        // Removals per rank where the rank count is the saved one, else all on rank 0: the
        // totals are what the summaries read.
        let per_rank = st.removed.len() == self.decomp.ranks;
        for r in &mut self.ranks {
            let k = r.id as usize;
            (r.removed, r.removed_mass) = match (per_rank, k) {
                (true, _) => st.removed[k],
                (false, 0) => (
                    st.removed.iter().map(|x| x.0).sum(),
                    st.removed.iter().map(|x| x.1).sum(),
                ),
                (false, _) => (0, 0.0),
            };
        }
        self.removed = st.removed.iter().map(|x| x.0).sum();
        self.removed_mass = st.removed.iter().map(|x| x.1).sum();
        self.n_total = st.inserted;
        self.step = st.step;
        self.time = st.step as f64 * self.phys.dt;
        self.frames = self.phys.frames(self.time);
        self.rebuilds = st.rebuilds;
        self.last_build = st.last_build;
        self.wall_travel = st.wall_travel;
        self.dirty = false;
        self.rebuild_due = false;
        self.lb_pending = false;
    }
}
