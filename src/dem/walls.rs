//! Walls: analytic surfaces a particle can touch, each with a material, an optional rotation
//! about an axis and an optional active time window. A box is six planes.
//!
//! Shapes are described in the wall's body frame; a rotating wall maps the particle into that
//! frame, so every shape can rotate without its own moving-geometry code. Only the shapes a
//! scene lists are ever evaluated: a scene of planes pays nothing for other shapes.

use super::particles::V3;
use nalgebra::{Rotation3, Unit};

#[derive(Clone, Debug, PartialEq)]
pub enum Shape {
    /// Infinite plane through `point`; `normal` (unit) points to the side particles live on.
    Plane { point: V3, normal: V3 },
}

#[derive(Clone, Debug, PartialEq)]
pub enum Motion {
    Fixed,
    /// Rotation about the axis through `point` along unit `axis`, at `omega` rad/s.
    Rotate {
        point: V3,
        axis: V3,
        omega: f64,
    },
}

#[derive(Clone, Debug, PartialEq)]
pub struct Wall {
    pub name: String,
    pub shape: Shape,
    pub material: u16,
    pub motion: Motion,
    /// Simulated time interval [on, off) in which the wall exists.
    pub active: (f64, f64),
}

/// A wall's placement at one instant: computed once per step, used for every particle.
#[derive(Clone, Debug)]
pub struct WallFrame {
    pub active: bool,
    rot: Option<(Rotation3<f64>, V3, V3)>, // (body->world rotation, axis point, omega vector)
}

/// A contact between a particle and a wall surface.
pub struct WallContact {
    /// Unit normal from the particle centre towards the wall (world frame).
    pub n: V3,
    pub delta_n: f64,
    /// Velocity of the wall surface at the contact point.
    pub v_wall: V3,
    /// Angular velocity of the wall (for rolling resistance).
    pub w_wall: V3,
}

impl Wall {
    pub fn frame(&self, t: f64) -> WallFrame {
        let active = t >= self.active.0 && t < self.active.1;
        let rot = match &self.motion {
            Motion::Fixed => None,
            Motion::Rotate { point, axis, omega } => {
                let r = Rotation3::from_axis_angle(&Unit::new_normalize(*axis), omega * t);
                Some((r, *point, axis * *omega))
            }
        };
        WallFrame { active, rot }
    }

    /// Distance from the sphere surface to the wall minus nothing: the gap (negative when
    /// overlapping). Used to decide neighbour candidates.
    pub fn gap(&self, f: &WallFrame, x: &V3, r: f64) -> f64 {
        let xb = to_body(f, x);
        match &self.shape {
            Shape::Plane { point, normal } => (xb - point).dot(normal) - r,
        }
    }

    /// The contact of a sphere with this wall, if they overlap.
    #[inline]
    pub fn contact(&self, f: &WallFrame, x: &V3, r: f64) -> Option<WallContact> {
        let xb = to_body(f, x);
        let (n_body, delta) = match &self.shape {
            Shape::Plane { point, normal } => {
                let s = (xb - point).dot(normal);
                // One-sided: a particle entirely behind the plane does not touch it.
                if s >= r || s <= -r {
                    return None;
                }
                (-normal, r - s)
            }
        };
        Some(match &f.rot {
            None => WallContact {
                n: n_body,
                delta_n: delta,
                v_wall: V3::zeros(),
                w_wall: V3::zeros(),
            },
            Some((rot, a, w)) => {
                let n = rot * n_body;
                let q = x + n * (r - delta);
                WallContact {
                    n,
                    delta_n: delta,
                    v_wall: w.cross(&(q - a)),
                    w_wall: *w,
                }
            }
        })
    }

    /// Largest distance the wall surface can travel in `dt` within `reach` of its axis
    /// (zero for a fixed wall), for the neighbour-list rebuild criterion.
    pub fn max_surface_speed(&self, reach: f64) -> f64 {
        match &self.motion {
            Motion::Fixed => 0.0,
            Motion::Rotate { omega, .. } => omega.abs() * reach,
        }
    }
}

#[inline(always)]
fn to_body(f: &WallFrame, x: &V3) -> V3 {
    match &f.rot {
        None => *x,
        Some((rot, a, _)) => a + rot.inverse_transform_vector(&(x - a)),
    }
}

/// The six inward-facing planes of an axis-aligned box.
pub fn box_planes(min: V3, max: V3) -> Vec<Shape> {
    let mut v = Vec::with_capacity(6);
    for k in 0..3 {
        let mut n = V3::zeros();
        n[k] = 1.0;
        v.push(Shape::Plane {
            point: min,
            normal: n,
        });
        v.push(Shape::Plane {
            point: max,
            normal: -n,
        });
    }
    v
}
