//! The state digest: one hash of every particle's state, in id order over the exact bits, so
//! it is the same for every rank count, partitioner, weight and scheme (the invariance tests
//! compare it).

use crate::dem::{ParticleState, Particles, V3};
use crate::util::Digest;

/// Hash of every particle's id, position, velocity and spin, in id order, over the exact bits.
pub fn state_digest(stores: &[&Particles]) -> String {
    let mut all: Vec<(u64, V3, V3, V3)> = Vec::new();
    for p in stores {
        for i in 0..p.n_owned {
            all.push((p.id[i], p.pos[i], p.vel[i], p.omega[i]));
        }
    }
    digest_sorted(all)
}

/// `state_digest` of states gathered from every rank (any order).
pub fn states_digest(states: &[ParticleState]) -> String {
    digest_sorted(
        states
            .iter()
            .map(|s| (s.id, s.pos, s.vel, s.omega))
            .collect(),
    )
}

fn digest_sorted(mut all: Vec<(u64, V3, V3, V3)>) -> String {
    all.sort_by_key(|x| x.0);
    let mut d = Digest::default();
    for (id, x, v, w) in &all {
        d.u64(*id);
        for c in x.iter().chain(v.iter()).chain(w.iter()) {
            d.f64(*c);
        }
    }
    d.hex()
}
