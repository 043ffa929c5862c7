//! Several contacts at once: `Lanes<N>`, N doubles that every operation treats element by
//! element, and `V3L<N>`, a 3-vector of lanes. The pair kernel runs on them
//! (`contact::hertz_mindlin_lanes`), N contacts in one pass, so the square roots and divisions
//! of one contact's dependent chain overlap with those of N - 1 others instead of waiting.
//!
//! Bit-identical to the scalar code by construction: IEEE add, sub, mul, div and sqrt are
//! correctly rounded in every lane, so a lane gives exactly the scalar bits as long as it
//! performs the same operations in the same order. Every operation here mirrors the one
//! `nalgebra` performs on a `Vector3<f64>` (dot: `(x x' + y y') + z z'`; norm_squared:
//! `0 + dot`; cross: `y z' - z y'`, ...), no multiply-add is ever fused (Rust never contracts
//! `a * b + c`), and a branch becomes a per-lane select between both sides, each computed in
//! full (an unselected lane may hold an infinity or NaN; floating-point exceptions do not
//! trap). The operations are plain loops over the N elements, marked `#[inline(always)]`:
//! inlined into a function compiled with AVX2 or AVX-512 (`forces`' dispatch) they become
//! vector instructions, elsewhere the same operations in scalar or SSE2 registers, with the
//! same bits.

// Lane loops index several arrays by the same lane number: written so on purpose, it is the
// form the vectoriser turns into one vector instruction per loop.
#![allow(clippy::needless_range_loop)]

use std::ops::{Add, Div, Mul, Neg, Sub};

use super::particles::V3;

/// N doubles, one per contact.
#[derive(Clone, Copy, Debug, PartialEq)]
#[repr(transparent)]
pub struct Lanes<const N: usize>(pub [f64; N]);

/// One flag per lane: the outcome of a per-lane comparison.
pub type Mask<const N: usize> = [bool; N];

impl<const N: usize> Lanes<N> {
    #[inline(always)]
    pub fn splat(x: f64) -> Self {
        Lanes([x; N])
    }
    #[inline(always)]
    fn map(self, f: impl Fn(f64) -> f64) -> Self {
        let mut r = [0.0; N];
        for l in 0..N {
            r[l] = f(self.0[l]);
        }
        Lanes(r)
    }
    #[inline(always)]
    fn zip(self, o: Self, f: impl Fn(f64, f64) -> f64) -> Self {
        let mut r = [0.0; N];
        for l in 0..N {
            r[l] = f(self.0[l], o.0[l]);
        }
        Lanes(r)
    }
    #[inline(always)]
    fn test(self, o: Self, f: impl Fn(f64, f64) -> bool) -> Mask<N> {
        let mut r = [false; N];
        for l in 0..N {
            r[l] = f(self.0[l], o.0[l]);
        }
        r
    }
    #[inline(always)]
    pub fn sqrt(self) -> Self {
        self.map(f64::sqrt)
    }
    #[inline(always)]
    pub fn abs(self) -> Self {
        self.map(f64::abs)
    }
    #[inline(always)]
    pub fn gt(self, o: Self) -> Mask<N> {
        self.test(o, |a, b| a > b)
    }
    #[inline(always)]
    pub fn eq(self, o: Self) -> Mask<N> {
        self.test(o, |a, b| a == b)
    }
    #[inline(always)]
    pub fn ne(self, o: Self) -> Mask<N> {
        self.test(o, |a, b| a != b)
    }
    #[inline(always)]
    pub fn is_finite(self) -> Mask<N> {
        let mut r = [false; N];
        for l in 0..N {
            r[l] = self.0[l].is_finite();
        }
        r
    }
    /// Per lane: `a` where the mask is set, else `b`.
    #[inline(always)]
    pub fn select(m: Mask<N>, a: Self, b: Self) -> Self {
        let mut r = [0.0; N];
        for l in 0..N {
            r[l] = if m[l] { a.0[l] } else { b.0[l] };
        }
        Lanes(r)
    }
}

/// The same value in every lane (`splat`).
impl<const N: usize> From<f64> for Lanes<N> {
    fn from(x: f64) -> Self {
        Lanes::splat(x)
    }
}

impl<const N: usize> Add for Lanes<N> {
    type Output = Self;
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        self.zip(o, |a, b| a + b)
    }
}
impl<const N: usize> Sub for Lanes<N> {
    type Output = Self;
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        self.zip(o, |a, b| a - b)
    }
}
impl<const N: usize> Mul for Lanes<N> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        self.zip(o, |a, b| a * b)
    }
}
impl<const N: usize> Div for Lanes<N> {
    type Output = Self;
    #[inline(always)]
    fn div(self, o: Self) -> Self {
        self.zip(o, |a, b| a / b)
    }
}
impl<const N: usize> Neg for Lanes<N> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        self.map(|a| -a)
    }
}
/// A scalar factor on the left, as in `2.0 * x`.
impl<const N: usize> Mul<Lanes<N>> for f64 {
    type Output = Lanes<N>;
    #[inline(always)]
    fn mul(self, o: Lanes<N>) -> Lanes<N> {
        o.map(|b| self * b)
    }
}
/// A scalar factor on the right, as in `x * dt`.
impl<const N: usize> Mul<f64> for Lanes<N> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: f64) -> Self {
        self.map(|a| a * o)
    }
}

/// A 3-vector of lanes: lane l of x, y, z is contact l's vector.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct V3L<const N: usize> {
    pub x: Lanes<N>,
    pub y: Lanes<N>,
    pub z: Lanes<N>,
}

impl<const N: usize> V3L<N> {
    #[inline(always)]
    pub fn zeros() -> Self {
        V3L::splat(&V3::zeros())
    }
    #[inline(always)]
    pub fn splat(v: &V3) -> Self {
        V3L {
            x: Lanes::splat(v.x),
            y: Lanes::splat(v.y),
            z: Lanes::splat(v.z),
        }
    }
    /// Contact l's vector.
    #[inline(always)]
    pub fn lane(&self, l: usize) -> V3 {
        V3::new(self.x.0[l], self.y.0[l], self.z.0[l])
    }
    #[inline(always)]
    pub fn set_lane(&mut self, l: usize, v: &V3) {
        self.x.0[l] = v.x;
        self.y.0[l] = v.y;
        self.z.0[l] = v.z;
    }
    /// nalgebra's order: `(x x' + y y') + z z'`.
    #[inline(always)]
    pub fn dot(&self, o: &Self) -> Lanes<N> {
        self.x * o.x + self.y * o.y + self.z * o.z
    }
    /// nalgebra's order: a zero plus the dot product with itself.
    #[inline(always)]
    pub fn norm_squared(&self) -> Lanes<N> {
        Lanes::splat(0.0) + self.dot(self)
    }
    #[inline(always)]
    pub fn norm(&self) -> Lanes<N> {
        self.norm_squared().sqrt()
    }
    /// nalgebra's order: `(y z' - z y', z x' - x z', x y' - y x')`.
    #[inline(always)]
    pub fn cross(&self, o: &Self) -> Self {
        V3L {
            x: self.y * o.z - self.z * o.y,
            y: self.z * o.x - self.x * o.z,
            z: self.x * o.y - self.y * o.x,
        }
    }
    /// Per lane: `a` where the mask is set, else `b`.
    #[inline(always)]
    pub fn select(m: Mask<N>, a: &Self, b: &Self) -> Self {
        V3L {
            x: Lanes::select(m, a.x, b.x),
            y: Lanes::select(m, a.y, b.y),
            z: Lanes::select(m, a.z, b.z),
        }
    }
}

impl<const N: usize> Add for V3L<N> {
    type Output = Self;
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        V3L {
            x: self.x + o.x,
            y: self.y + o.y,
            z: self.z + o.z,
        }
    }
}
impl<const N: usize> Sub for V3L<N> {
    type Output = Self;
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        V3L {
            x: self.x - o.x,
            y: self.y - o.y,
            z: self.z - o.z,
        }
    }
}
impl<const N: usize> Neg for V3L<N> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        V3L {
            x: -self.x,
            y: -self.y,
            z: -self.z,
        }
    }
}
/// Every component times the lane's scalar (nalgebra's `v * s`).
impl<const N: usize> Mul<Lanes<N>> for V3L<N> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, s: Lanes<N>) -> Self {
        V3L {
            x: self.x * s,
            y: self.y * s,
            z: self.z * s,
        }
    }
}
/// Every component divided by the lane's scalar (nalgebra's `v / s`: a division per
/// component, not a multiplication by the reciprocal).
impl<const N: usize> Div<Lanes<N>> for V3L<N> {
    type Output = Self;
    #[inline(always)]
    fn div(self, s: Lanes<N>) -> Self {
        V3L {
            x: self.x / s,
            y: self.y / s,
            z: self.z / s,
        }
    }
}
