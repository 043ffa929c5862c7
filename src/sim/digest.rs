//! The state digests: hashes of the whole state in id order over the exact bits, so they are
//! the same for every rank count, partitioner, weight and scheme (the invariance tests compare
//! them). Two of them: the particles' state (id, position, velocity, spin), and the contact
//! history (every touching pair's tangential overlap and rolling spring torque, every wall
//! contact's, in id-pair order), which the particle state does not show until it changes a
//! force. A second digest rather than one of both, so the state digests recorded before the
//! history was hashed stay valid.

use crate::dem::{ParticleState, Particles, Store, V3};
use crate::util::Digest;

/// Both digests of one state; equal when state and history are bit-identical.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Digests {
    pub state: String,
    pub history: String,
}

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

/// One contact's history: (particle id, 0 and the partner's id for a pair, listed once from
/// its lower id; 1 and the wall's index for a wall), tangential, rolling.
pub type HistoryEntry = ((u64, u64, u64), V3, V3);

/// The history entries of the particles a store owns: each pair from the owner of its lower
/// id (a pair across ranks is computed on both from identical inputs, with the same history,
/// and must count once), each wall contact from the particle's owner.
pub fn history_entries(store: &Store) -> Vec<HistoryEntry> {
    let p = &store.p;
    let rows = store.contacts.export_history(p);
    let mut out = Vec::new();
    for i in 0..rows.rows() {
        let row = rows.row(i);
        let id = p.id[i];
        for (partner, h) in row.contacts.iter().filter(|(j, _)| *j > id) {
            out.push(((id, 0, *partner), h.tangential, h.rolling));
        }
        for (wall, h) in &row.walls {
            out.push(((id, 1, *wall as u64), h.tangential, h.rolling));
        }
    }
    out
}

/// Hash of history entries from any number of stores (any order): sorted by key, then every
/// key and the exact bits of both vectors.
pub fn history_digest(mut all: Vec<HistoryEntry>) -> String {
    all.sort_by_key(|e| e.0);
    let mut d = Digest::default();
    for ((a, kind, b), t, r) in &all {
        d.u64(*a);
        d.u64(*kind);
        d.u64(*b);
        for c in t.iter().chain(r.iter()) {
            d.f64(*c);
        }
    }
    d.hex()
}

/// Entries as bytes, for a gather across processes: 3 u64 and 6 f64 each, little-endian.
pub fn encode_history(entries: &[HistoryEntry]) -> Vec<u8> {
    let mut b = Vec::with_capacity(entries.len() * 72);
    for ((a, kind, c), t, r) in entries {
        for k in [a, kind, c] {
            b.extend_from_slice(&k.to_le_bytes());
        }
        for x in t.iter().chain(r.iter()) {
            b.extend_from_slice(&x.to_le_bytes());
        }
    }
    b
}

/// The inverse of [`encode_history`].
pub fn decode_history(b: &[u8]) -> Vec<HistoryEntry> {
    let word = |k: &[u8]| -> [u8; 8] { k.try_into().expect("8 bytes") };
    b.chunks_exact(72)
        .map(|e| {
            let u = |k: usize| u64::from_le_bytes(word(&e[8 * k..8 * k + 8]));
            let f = |k: usize| f64::from_le_bytes(word(&e[8 * k..8 * k + 8]));
            (
                (u(0), u(1), u(2)),
                V3::new(f(3), f(4), f(5)),
                V3::new(f(6), f(7), f(8)),
            )
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn history_entries_round_trip_and_order_does_not_matter() {
        let e: Vec<HistoryEntry> = vec![
            (
                (3, 0, 9),
                V3::new(1e-9, -2e-9, 0.5),
                V3::new(0.0, -0.0, 7.0),
            ),
            ((1, 1, 4), V3::new(f64::MIN_POSITIVE, 0.0, 1.0), V3::zeros()),
        ];
        assert_eq!(decode_history(&encode_history(&e)), e);
        let mut rev = e.clone();
        rev.reverse();
        assert_eq!(history_digest(e.clone()), history_digest(rev));
        // One bit of one component changes it.
        let mut f = e.clone();
        f[0].1.x = f64::from_bits(f[0].1.x.to_bits() ^ 1);
        assert_ne!(history_digest(e), history_digest(f));
    }
}
