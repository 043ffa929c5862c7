//! Walls: analytic surfaces a particle can touch, each with a material, an optional rotation
//! about an axis and an optional active time window.
//!
//! Shapes are described in the wall's body frame; a rotating wall maps the particle into that
//! frame, so every shape can rotate without its own moving-geometry code. Only the shapes a
//! scene lists are ever evaluated: a scene of planes pays one predictable match arm per
//! candidate (`Shape::Plane` is the first and cheapest arm) and nothing else.
//!
//! Shapes (every contact is exact: the unit normal points from the particle centre to the
//! closest point of the surface, the overlap is the radius minus that distance):
//! - `Plane`: infinite, one-sided. A box is six planes.
//! - `Cylinder`: the inside of a cylinder's lateral surface between two axial stations,
//!   optionally cut by a plane (the mitre joint of the V-blender's arms). End caps are separate
//!   `Disc` walls (a wall gives at most one contact per particle, and a particle in the rim of a
//!   drum touches the mantle and the cap at once, each with its own history).
//! - `Disc`: a flat disc, one-sided; its rim always meets a cylinder mantle (caps), so edge
//!   contacts with the rim are not modelled.
//! - `Rectangle`: a finite plate, two-sided, contact with the closest point of the rectangle
//!   (face, edge or corner), so a particle sliding past an edge (the silo's outlet) feels the
//!   edge exactly.
//!
//! The V-blender is built from these: two mirror-image `Cylinder`s cut by their mirror plane
//! (each counts only where it bounds the vessel, i.e. on its own side of the mirror plane, which
//! is where it is not inside the other arm), and two cap discs. The inner seam of the two arms
//! is a convex ridge: a particle under it is in neither arm's face region, so one arm (the one
//! whose cut has `seam_edge`) also gives the contact with the seam curve (an ellipse).

use super::particles::V3;
use nalgebra::{Rotation3, Unit};

#[derive(Clone, Debug, PartialEq)]
pub enum Shape {
    /// Infinite plane through `point`; `normal` (unit) points to the side particles live on.
    Plane {
        point: V3,
        normal: V3,
    },
    Cylinder(Cylinder),
    Disc(Disc),
    Rectangle(Rectangle),
}

/// The inside of a cylinder mantle: axis through `base` along unit `axis`, radius `radius`,
/// the surface between axial stations `lo <= s <= hi` (s measured from `base`).
#[derive(Clone, Debug, PartialEq)]
pub struct Cylinder {
    pub base: V3,
    pub axis: V3,
    pub radius: f64,
    pub lo: f64,
    pub hi: f64,
    pub cut: Option<Cut>,
}

/// A mitre cut: the mantle counts only where its contact point q has
/// `(q - point) . normal >= 0`. With `seam_edge`, this mantle also gives the contact with the
/// seam (mantle ∩ cut plane) along its convex part, for particles in neither this mantle's face
/// region nor that of its mirror image across the cut plane (the other arm).
#[derive(Clone, Debug, PartialEq)]
pub struct Cut {
    pub point: V3,
    pub normal: V3,
    pub seam_edge: bool,
}

/// A flat disc (one-sided like a plane): `normal` (unit) points to the particles' side.
#[derive(Clone, Debug, PartialEq)]
pub struct Disc {
    pub centre: V3,
    pub normal: V3,
    pub radius: f64,
}

/// A rectangle of half-extents `half[0]` along unit `u` and `half[1]` along unit `v`
/// (`normal = u x v`), a two-sided plate of zero thickness.
#[derive(Clone, Debug, PartialEq)]
pub struct Rectangle {
    pub centre: V3,
    pub normal: V3,
    pub u: V3,
    pub v: V3,
    pub half: [f64; 2],
}

#[derive(Clone, Debug, PartialEq)]
pub enum Motion {
    Fixed,
    /// Rotation about the axis through `point` along unit `axis`, at `omega` rad/s from time
    /// `start` on (at rest before it: a drum or a blender filled first, then turned).
    Rotate {
        point: V3,
        axis: V3,
        omega: f64,
        start: f64,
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
            Motion::Rotate {
                point,
                axis,
                omega,
                start,
            } => {
                let (angle, w) = if t > *start {
                    (omega * (t - start), *omega)
                } else {
                    (0.0, 0.0)
                };
                let r = Rotation3::from_axis_angle(&Unit::new_normalize(*axis), angle);
                Some((r, *point, axis * w))
            }
        };
        WallFrame { active, rot }
    }

    /// A lower bound of the distance from the sphere surface to the wall (negative when
    /// overlapping), used to decide neighbour candidates: a wall whose gap is at least the skin
    /// cannot be touched before the next rebuild.
    pub fn gap(&self, f: &WallFrame, x: &V3, r: f64) -> f64 {
        let xb = to_body(f, x);
        match &self.shape {
            Shape::Plane { point, normal } => (xb - point).dot(normal) - r,
            // The distance to the whole mantle bounds the distance to any patch of it,
            // the seam included.
            Shape::Cylinder(c) => (c.radius - c.radial(&xb).1).abs() - r,
            Shape::Disc(d) => (xb - d.centre).dot(&d.normal) - r,
            Shape::Rectangle(q) => (q.closest(&xb) - xb).norm() - r,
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
            Shape::Cylinder(c) => c.contact(&xb, r)?,
            Shape::Disc(d) => d.contact(&xb, r)?,
            Shape::Rectangle(q) => q.contact(&xb, r)?,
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

    /// Largest speed of the wall surface within `reach` of its axis (zero for a fixed wall):
    /// the fastest a particle can be dragged or hit by it.
    pub fn max_surface_speed(&self, reach: f64) -> f64 {
        match &self.motion {
            Motion::Fixed => 0.0,
            Motion::Rotate { omega, .. } => omega.abs() * reach,
        }
    }

    /// `max_gap_rate` over the box `bounds`: the reach is the farthest a point of the box can be
    /// from the rotation axis (the distance to a line is convex, so a corner attains it).
    pub fn max_gap_rate_in(&self, bounds: (V3, V3)) -> f64 {
        let Motion::Rotate { point, axis, .. } = &self.motion else {
            return 0.0;
        };
        let (lo, hi) = bounds;
        let reach = (0..8)
            .map(|k| {
                let c = V3::new(
                    if k & 1 == 0 { lo.x } else { hi.x },
                    if k & 2 == 0 { lo.y } else { hi.y },
                    if k & 4 == 0 { lo.z } else { hi.z },
                );
                (c - point).cross(axis).norm()
            })
            .fold(0.0, f64::max);
        self.max_gap_rate(reach)
    }

    /// Largest speed at which the wall's gap to a fixed point can change, for the
    /// neighbour-list rebuild criterion. A shape the rotation maps onto itself (a drum turning
    /// about its own axis, a cap or a plane perpendicular to the axis) moves only within its
    /// surface, so its gaps never change and it never forces a rebuild.
    pub fn max_gap_rate(&self, reach: f64) -> f64 {
        let Motion::Rotate {
            point, axis, omega, ..
        } = &self.motion
        else {
            return 0.0;
        };
        // Tolerances: a misalignment of 1e-9 moves the surface by 1e-9 reach per radian,
        // far below any skin.
        let parallel = |v: &V3| v.cross(axis).norm() <= 1e-9;
        let on_axis = |p: &V3| (p - point).cross(axis).norm() <= 1e-9 * reach.max(1.0);
        let invariant = match &self.shape {
            Shape::Plane { normal, .. } => parallel(normal),
            Shape::Cylinder(c) => c.cut.is_none() && parallel(&c.axis) && on_axis(&c.base),
            Shape::Disc(d) => parallel(&d.normal) && on_axis(&d.centre),
            Shape::Rectangle(_) => false,
        };
        if invariant {
            0.0
        } else {
            omega.abs() * reach
        }
    }
}

impl Cylinder {
    /// Axial station s of `x` and its distance rho from the axis, with the radial vector.
    #[inline]
    fn radial(&self, x: &V3) -> (f64, f64, V3) {
        let d = x - self.base;
        let s = d.dot(&self.axis);
        let rad = d - self.axis * s;
        (s, rad.norm(), rad)
    }

    /// Contact (body-frame normal towards the wall, overlap) of a sphere inside the mantle.
    fn contact(&self, x: &V3, r: f64) -> Option<(V3, f64)> {
        let (s, rho, rad) = self.radial(x);
        // h: distance from the centre to the mantle along the radial direction (> 0 inside).
        // One-sided like a plane: a centre slightly outside is still pushed back in. Every
        // point of the mantle (the seam included) is at least |h| away.
        let h = self.radius - rho;
        if h >= r || h <= -r || rho == 0.0 || s < self.lo || s > self.hi {
            return None;
        }
        let o = rad / rho; // outward radial unit
        let Some(cut) = &self.cut else {
            return Some((o, r - h));
        };
        // The closest point of the full mantle is at the same station: q = x + o h.
        let q = x + o * h;
        if (q - cut.point).dot(&cut.normal) >= 0.0 {
            return Some((o, r - h));
        }
        if !cut.seam_edge {
            return None;
        }
        // Beyond the cut. If the mirror image of x is in this mantle's face region, x is in the
        // other arm's face region and that arm gives the contact.
        let m = x - cut.normal * (2.0 * (x - cut.point).dot(&cut.normal));
        let (_, rho_m, rad_m) = self.radial(&m);
        if rho_m > 0.0 {
            let qm = m + rad_m * ((self.radius - rho_m) / rho_m);
            if (qm - cut.point).dot(&cut.normal) >= 0.0 {
                return None;
            }
        }
        self.seam_contact(x, r, cut)
    }

    /// Contact with the convex part of the seam (the ellipse where the mantle meets the cut
    /// plane): closest point by Newton's method on the ellipse angle, to round-off.
    fn seam_contact(&self, x: &V3, r: f64, cut: &Cut) -> Option<(V3, f64)> {
        let an = self.axis.dot(&cut.normal);
        if an.abs() < 1e-12 {
            return None;
        }
        // Ellipse: centre where the axis meets the plane, semi-axis `a` = radius along w
        // (in the plane, perpendicular to the axis), `b` = radius / |axis . n| along v.
        let c = self.base + self.axis * ((cut.point - self.base).dot(&cut.normal) / an);
        let w = self.axis.cross(&cut.normal).normalize();
        let v = cut.normal.cross(&w);
        let (a, b) = (self.radius, self.radius / an.abs());
        let d = x - c;
        let (px, py) = (d.dot(&w), d.dot(&v));
        let mut phi = (a * py).atan2(b * px);
        for _ in 0..16 {
            let (sn, cs) = phi.sin_cos();
            let g1 = a * px * sn - b * py * cs + (b * b - a * a) * sn * cs;
            let g2 = a * px * cs + b * py * sn + (b * b - a * a) * (cs * cs - sn * sn);
            if g2 <= 0.0 {
                break; // not near a minimum; the start guess is kept
            }
            let step = g1 / g2;
            phi -= step;
            if step.abs() < 1e-15 {
                break;
            }
        }
        let e = c + w * (a * phi.cos()) + v * (b * phi.sin());
        // Only the convex part of the seam: there the mantle's outward normal points out of the
        // kept side (towards the other arm). On the concave part both faces already touch.
        let (_, _, rad_e) = self.radial(&e);
        if rad_e.dot(&cut.normal) >= 0.0 {
            return None;
        }
        let to = e - x;
        let dist = to.norm();
        if dist >= r || dist == 0.0 {
            return None;
        }
        Some((to / dist, r - dist))
    }
}

impl Disc {
    fn contact(&self, x: &V3, r: f64) -> Option<(V3, f64)> {
        let d = x - self.centre;
        let s = d.dot(&self.normal);
        if s >= r || s <= -r {
            return None;
        }
        // The contact point (the centre's projection) must lie on the disc.
        if (d - self.normal * s).norm_squared() > self.radius * self.radius {
            return None;
        }
        Some((-self.normal, r - s))
    }
}

impl Rectangle {
    /// Closest point of the rectangle to `x`.
    #[inline]
    fn closest(&self, x: &V3) -> V3 {
        let d = x - self.centre;
        let su = d.dot(&self.u).clamp(-self.half[0], self.half[0]);
        let sv = d.dot(&self.v).clamp(-self.half[1], self.half[1]);
        self.centre + self.u * su + self.v * sv
    }

    fn contact(&self, x: &V3, r: f64) -> Option<(V3, f64)> {
        if (x - self.centre).dot(&self.normal).abs() >= r {
            return None;
        }
        let to = self.closest(x) - x;
        let d2 = to.norm_squared();
        if d2 >= r * r {
            return None;
        }
        let dist = d2.sqrt();
        // A centre exactly on the plate has no normal: push it to the front side.
        if dist == 0.0 {
            return Some((-self.normal, r));
        }
        Some((to / dist, r - dist))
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

/// The mantle and the two cap discs of a closed cylinder from `a` to `b` (inside).
pub fn capped_cylinder(a: V3, b: V3, radius: f64, caps: bool) -> Vec<Shape> {
    let len = (b - a).norm();
    let axis = (b - a) / len;
    let mut v = vec![Shape::Cylinder(Cylinder {
        base: a,
        axis,
        radius,
        lo: 0.0,
        hi: len,
        cut: None,
    })];
    if caps {
        v.push(Shape::Disc(Disc {
            centre: a,
            normal: axis,
            radius,
        }));
        v.push(Shape::Disc(Disc {
            centre: b,
            normal: -axis,
            radius,
        }));
    }
    v
}

/// The V-blender vessel: two arms of inner `radius` and `length` (apex to cap, along the arm
/// axis), tilted `half_angle` (radians) either side of unit `bisector`, in the plane spanned by
/// `bisector` and unit `spread` (perpendicular to it, pointing towards arm A). Each arm's
/// mantle is cut by the mirror plane through the apex with normal `spread` (the mitre joint),
/// which closes the vessel at the bottom without a separate wall. Returns
/// [mantle A, mantle B, cap A, cap B]; mantle A owns the inner seam.
pub fn vblender(
    apex: V3,
    bisector: V3,
    spread: V3,
    half_angle: f64,
    radius: f64,
    length: f64,
) -> Vec<Shape> {
    let (s, c) = half_angle.sin_cos();
    let arm = |sign: f64| {
        let axis = bisector * c + spread * (sign * s);
        Shape::Cylinder(Cylinder {
            base: apex,
            axis,
            radius,
            lo: f64::NEG_INFINITY,
            hi: length,
            cut: Some(Cut {
                point: apex,
                normal: spread * sign,
                seam_edge: sign > 0.0,
            }),
        })
    };
    let cap = |sign: f64| {
        let axis = bisector * c + spread * (sign * s);
        Shape::Disc(Disc {
            centre: apex + axis * length,
            normal: -axis,
            radius,
        })
    };
    vec![arm(1.0), arm(-1.0), cap(1.0), cap(-1.0)]
}
