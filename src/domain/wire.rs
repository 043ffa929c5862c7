//! The bytes ranks send each other. Every message is an owned `Vec<u8>` of little-endian
//! fields, so the in-process transport and an MPI transport carry exactly the same data.
//!
//! Records (each message starts with a u32 record count):
//! - migrant: particle state + its contact history rows (particle contacts by partner id,
//!   wall contacts by wall index), sent when a particle's cell is owned by another rank;
//! - ghost: particle state, sent at a rebuild to every rank holding the cell as a ghost cell
//!   (with periodic axes followed by a u8, the image code it is seen at: `dem::periodic`);
//! - kinematics: pos, vel, omega of each ghost, in the order the ghosts were sent, every step.

use crate::dem::contact::History;
use crate::dem::neighbour::ParticleHistory;
use crate::dem::{ParticleState, V3};

/// `fn T(&mut self, v: T)` for each type: appends `v` little-endian.
macro_rules! le_writers {
    ($($t:ident),+) => {
        $(
            #[inline]
            pub fn $t(&mut self, v: $t) {
                self.buf.extend_from_slice(&v.to_le_bytes());
            }
        )+
    };
}

/// `fn T(&mut self) -> T` for each type: the next little-endian value of that type.
macro_rules! le_readers {
    ($($t:ident),+) => {
        $(
            #[inline]
            pub fn $t(&mut self) -> $t {
                $t::from_le_bytes(self.take())
            }
        )+
    };
}

/// Appends fields to a byte buffer.
#[derive(Default)]
pub struct Writer {
    pub buf: Vec<u8>,
}

impl Writer {
    pub fn with_count_slot() -> Self {
        let mut w = Writer { buf: Vec::new() };
        w.u32(0);
        w
    }
    /// Overwrites the leading record count.
    pub fn set_count(&mut self, n: u32) {
        self.buf[..4].copy_from_slice(&n.to_le_bytes());
    }
    le_writers!(u8, u16, u32, u64, f64);
    #[inline]
    pub fn v3(&mut self, v: &V3) {
        self.f64(v.x);
        self.f64(v.y);
        self.f64(v.z);
    }
    pub fn state(&mut self, s: &ParticleState) {
        self.u64(s.id);
        self.u64(s.key);
        self.v3(&s.pos);
        self.v3(&s.vel);
        self.v3(&s.omega);
        self.f64(s.radius);
        self.f64(s.mass);
        self.u16(s.material);
    }
    pub fn history(&mut self, h: &History) {
        self.v3(&h.tangential);
        self.v3(&h.rolling);
    }
    pub fn particle_history(&mut self, h: &ParticleHistory) {
        self.u32(h.contacts.len() as u32);
        for (p, x) in &h.contacts {
            self.u64(*p);
            self.history(x);
        }
        self.u32(h.walls.len() as u32);
        for (w, x) in &h.walls {
            self.u16(*w);
            self.history(x);
        }
    }
}

/// Reads fields back in the order they were written. A short buffer is a bug in the sender
/// (both sides run this code), so it panics with a message rather than returning an error.
pub struct Reader<'a> {
    buf: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    pub fn new(buf: &'a [u8]) -> Self {
        Reader { buf, at: 0 }
    }
    #[inline]
    fn take<const N: usize>(&mut self) -> [u8; N] {
        let s = self
            .buf
            .get(self.at..self.at + N)
            .expect("truncated rank message");
        self.at += N;
        s.try_into().expect("slice of N bytes")
    }
    le_readers!(u8, u16, u32, u64, f64);
    #[inline]
    pub fn v3(&mut self) -> V3 {
        let x = self.f64();
        let y = self.f64();
        let z = self.f64();
        V3::new(x, y, z)
    }
    pub fn state(&mut self) -> ParticleState {
        ParticleState {
            id: self.u64(),
            key: self.u64(),
            pos: self.v3(),
            vel: self.v3(),
            omega: self.v3(),
            radius: self.f64(),
            mass: self.f64(),
            material: self.u16(),
        }
    }
    pub fn history(&mut self) -> History {
        History {
            tangential: self.v3(),
            rolling: self.v3(),
        }
    }
    pub fn particle_history(&mut self) -> ParticleHistory {
        let n = self.u32() as usize;
        let contacts = (0..n).map(|_| (self.u64(), self.history())).collect();
        let m = self.u32() as usize;
        let walls = (0..m).map(|_| (self.u16(), self.history())).collect();
        ParticleHistory { contacts, walls }
    }
    pub fn done(&self) -> bool {
        self.at == self.buf.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn migrant_round_trip() {
        let s = ParticleState {
            id: 7,
            key: 0x1234_5678_9abc,
            pos: V3::new(1.0, -2.0, 3.5),
            vel: V3::new(0.1, 0.2, f64::MIN_POSITIVE),
            omega: V3::new(-0.0, 1e300, 2.0),
            radius: 0.001,
            mass: 3.0e-6,
            material: 2,
        };
        let h = ParticleHistory {
            contacts: vec![(
                3,
                History {
                    tangential: V3::new(1e-7, 0.0, -2e-7),
                    rolling: V3::zeros(),
                },
            )],
            walls: vec![(
                5,
                History {
                    tangential: V3::new(0.0, 3e-9, 0.0),
                    rolling: V3::new(1.0, 2.0, 3.0),
                },
            )],
        };
        let mut w = Writer::with_count_slot();
        w.state(&s);
        w.particle_history(&h);
        w.set_count(1);
        let mut r = Reader::new(&w.buf);
        assert_eq!(r.u32(), 1);
        let s2 = r.state();
        assert_eq!(s2, s);
        assert_eq!(s2.omega.x.to_bits(), (-0.0f64).to_bits());
        assert_eq!(r.particle_history(), h);
        assert!(r.done());
    }
}
