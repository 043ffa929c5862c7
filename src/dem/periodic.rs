//! Periodic axes of the domain (`[domain] periodic = ["y"]`): the wrap of a position that
//! crossed a periodic face, and the image shifts of ghosts seen across it.
//!
//! How the rest of the code uses it, so one rank and many stay bit-identical:
//! - a particle is wrapped into [min, max) in the drift of the step it crosses
//!   (`Store::kick_drift`), a pure function of its own state; its displacement since the last
//!   build is then about the box length, so that step rebuilds the lists (the wrap never
//!   waits for a rebuild, whose timing depends on the decomposition and the scheme);
//! - a ghost seen across a face keeps its owner's position bits and carries an image code
//!   (`Store::images`); the neighbour build bins it at `pos + offset(code)`, and a pair slot
//!   across the face carries the image code of its higher-id particle relative to its lower-id
//!   one (`Contacts::image`), so the force loop computes `d = (x_hi + offset) - x_lo` from the same
//!   bits on both ranks (and on one rank, where both particles see each other's image), and
//!   the two sides' tangential histories never drift apart;
//! - contact history is keyed by particle id, not by image, so it survives the wrap.
//!
//! A scene without periodic axes has `Physics::periodic = None` and runs none of this.

use super::particles::V3;

/// Image code of "no shift": codes are `(sx + 1) + 3 (sy + 1) + 9 (sz + 1)` with each
/// s in {-1, 0, 1}, the number of box lengths added along that axis.
pub const NO_SHIFT: u8 = 13;

/// How many image codes there are (0..CODES).
pub const CODES: u8 = 27;

/// The periodic axes of a box and their lengths.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Periodic {
    pub axes: [bool; 3],
    pub lo: V3,
    pub hi: V3,
    /// hi - lo along every axis (used only along periodic ones).
    pub len: V3,
}

impl Periodic {
    /// The periodic axes of the box `bounds`; None when no axis is periodic.
    pub fn new(axes: [bool; 3], bounds: (V3, V3)) -> Option<Self> {
        axes.contains(&true).then(|| Periodic {
            axes,
            lo: bounds.0,
            hi: bounds.1,
            len: bounds.1 - bounds.0,
        })
    }

    /// The code of the shift `s` (box lengths per axis, each in {-1, 0, 1}).
    pub fn code(s: [i32; 3]) -> u8 {
        ((s[0] + 1) + 3 * (s[1] + 1) + 9 * (s[2] + 1)) as u8
    }

    /// The shift in box lengths per axis of `code`.
    pub fn steps(code: u8) -> [i32; 3] {
        let c = code as i32;
        [c % 3 - 1, (c / 3) % 3 - 1, c / 9 - 1]
    }

    /// The code of the opposite shift.
    pub fn opposite(code: u8) -> u8 {
        26 - code
    }

    /// The displacement of image `code` (exact: plus or minus the box length, or zero, per
    /// axis).
    pub fn offset(&self, code: u8) -> V3 {
        let s = Self::steps(code);
        let mut o = V3::zeros();
        for k in 0..3 {
            o[k] = match s[k] {
                1 => self.len[k],
                -1 => -self.len[k],
                _ => 0.0,
            };
        }
        o
    }

    /// Wraps `x` into [lo, hi) along the periodic axes; true if it moved. The same addition
    /// of `offset` as an image (`x + (-len)`), so a wrapped particle takes the bits its image
    /// had.
    #[inline]
    pub fn wrap(&self, x: &mut V3) -> bool {
        let mut moved = false;
        for k in 0..3 {
            if !self.axes[k] {
                continue;
            }
            if x[k] >= self.hi[k] {
                x[k] += -self.len[k];
                moved = true;
            } else if x[k] < self.lo[k] {
                x[k] += self.len[k];
                moved = true;
            } else {
                continue;
            }
            // Rounding at the face (hi - len need not be lo to the last bit): stay inside.
            if x[k] >= self.hi[k] || x[k] < self.lo[k] {
                x[k] = self.lo[k];
            }
        }
        moved
    }

    /// The images of `x` within `m` of the box across its periodic faces (up to 7 near a
    /// corner): what a placement must keep clear of besides `x` itself.
    pub fn images_near(&self, x: &V3, m: f64) -> Vec<V3> {
        self.codes_near(x, m)
            .into_iter()
            .map(|c| x + self.offset(c))
            .collect()
    }

    /// The image codes of `images_near`: a ghost of `x` with code `c` is seen at
    /// `x + offset(c)`.
    pub fn codes_near(&self, x: &V3, m: f64) -> Vec<u8> {
        let mut choices = [[0i32; 2]; 3];
        let mut counts = [1usize; 3];
        for k in 0..3 {
            if !self.axes[k] {
                continue;
            }
            if x[k] - self.lo[k] < m {
                choices[k][counts[k] - 1] = 1;
                counts[k] += 1;
            } else if self.hi[k] - x[k] < m {
                choices[k][counts[k] - 1] = -1;
                counts[k] += 1;
            }
        }
        let pick = |k: usize, i: usize| if i == 0 { 0 } else { choices[k][i - 1] };
        let mut out = Vec::new();
        for a in 0..counts[0] {
            for b in 0..counts[1] {
                for c in 0..counts[2] {
                    let s = [pick(0, a), pick(1, b), pick(2, c)];
                    if s != [0, 0, 0] {
                        out.push(Self::code(s));
                    }
                }
            }
        }
        out
    }

    /// The axes as the names a scene writes.
    pub fn names(&self) -> Vec<&'static str> {
        ["x", "y", "z"]
            .into_iter()
            .zip(self.axes)
            .filter_map(|(n, on)| on.then_some(n))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_round_trip() {
        for c in 0..27u8 {
            assert_eq!(Periodic::code(Periodic::steps(c)), c);
            let o = Periodic::steps(Periodic::opposite(c));
            let s = Periodic::steps(c);
            assert_eq!(o, [-s[0], -s[1], -s[2]]);
        }
        assert_eq!(Periodic::steps(NO_SHIFT), [0, 0, 0]);
    }

    #[test]
    fn wrap_stays_inside() {
        let p = Periodic::new(
            [false, true, false],
            (V3::new(0.0, -0.1, 0.0), V3::new(1.0, 0.2, 1.0)),
        )
        .unwrap();
        let mut x = V3::new(0.5, 0.2, 0.5);
        assert!(p.wrap(&mut x));
        assert!(x.y >= -0.1 && x.y < 0.2);
        let mut x = V3::new(0.5, -0.1 - 1e-16, 0.5);
        assert!(p.wrap(&mut x));
        assert!(x.y >= -0.1 && x.y < 0.2);
        let mut x = V3::new(2.0, 0.0, 0.5);
        assert!(!p.wrap(&mut x));
        assert_eq!(x.x, 2.0);
    }
}
