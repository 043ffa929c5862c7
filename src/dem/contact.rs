//! The contact law: Hertz-Mindlin with limited tangential overlap, composed of sub-models in a
//! fixed order (normal, damping, tangential with Coulomb limit, rolling). One kernel serves
//! particle-particle and particle-wall contacts; only the effective radius and mass and the
//! relative velocity differ. Formulas: shared/reference/physics.md.
//!
//! The tangential law is a compile-time type too (`HistoryTangential`, the Mindlin spring with
//! its Coulomb limit; `NoTangential`, frictionless normal-only contacts for scenes with
//! `contact.tangential = "none"`), so a scene that needs no friction runs no tangential code
//! and keeps no tangential history.
//!
//! Normal force choice: the total normal force may become slightly attractive just before
//! separation (as in Lethe), which reproduces the configured restitution; the Coulomb and
//! rolling limits use its magnitude.

use super::material::{PairParams, RollingLaw};
use super::particles::V3;

/// History of one contact, carried across steps, neighbour rebuilds and migrations.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct History {
    /// Tangential overlap delta_t, kept in the current tangent plane.
    pub tangential: V3,
    /// EPSD rolling spring torque (zero for other rolling laws).
    pub rolling: V3,
}

/// Geometry and kinematics of one contact, as the kernel needs them.
pub struct ContactInput {
    /// Unit normal from particle i towards its partner (particle j or the wall).
    pub n: V3,
    /// Normal overlap (> 0).
    pub delta_n: f64,
    pub r_eff: f64,
    pub m_eff: f64,
    /// Relative velocity at the contact point, v_ij = v_i - v_j + v_rot.
    pub v_ij: V3,
    /// Its rotational part (R_i w_i + R_j w_j) x n, which is also the viscous rolling V_w.
    pub v_rot: V3,
    /// w_i - w_j (for rolling resistance).
    pub w_rel: V3,
    /// Radii and masses of the two sides (wall: r_j = 0, m_j = infinity), for EPSD's inertia.
    pub r_i: f64,
    pub m_i: f64,
    pub r_j: f64,
    pub m_j: f64,
}

/// What a contact does to particle i: force, tangential force (torque arms are applied by the
/// caller) and rolling torque. Particle j gets -force, the same tangential torque sign
/// convention and -rolling.
pub struct ContactOutput {
    pub force: V3,
    pub f_t: V3,
    pub m_roll: V3,
    /// Normal overlap over the sum of radii, for overlap statistics.
    pub delta_n: f64,
}

/// Rolling sub-model chosen at compile time, so a scene without rolling resistance runs no
/// rolling code. `Dyn` dispatches per pair for tables that mix laws.
pub trait Rolling {
    fn torque(p: &PairParams, c: &ContactInput, k_n: f64, fn_mag: f64, h: &mut V3, dt: f64) -> V3;
}

pub struct NoRolling;
pub struct ConstantRolling;
pub struct ViscousRolling;
pub struct EpsdRolling;
pub struct DynRolling;

impl Rolling for NoRolling {
    #[inline(always)]
    fn torque(_: &PairParams, _: &ContactInput, _: f64, _: f64, _: &mut V3, _: f64) -> V3 {
        V3::zeros()
    }
}

impl Rolling for ConstantRolling {
    #[inline(always)]
    fn torque(p: &PairParams, c: &ContactInput, _: f64, fn_mag: f64, _: &mut V3, _: f64) -> V3 {
        let w = c.w_rel.norm();
        if w == 0.0 {
            return V3::zeros();
        }
        c.w_rel * (-p.rolling_friction * c.r_eff * fn_mag / w)
    }
}

impl Rolling for ViscousRolling {
    #[inline(always)]
    fn torque(p: &PairParams, c: &ContactInput, _: f64, fn_mag: f64, _: &mut V3, _: f64) -> V3 {
        let w = c.w_rel.norm();
        if w == 0.0 {
            return V3::zeros();
        }
        // V_w = w_i x (R_i n) - w_j x (R_j (-n)) = (R_i w_i + R_j w_j) x n = v_rot.
        c.w_rel * (-p.rolling_friction * c.r_eff * fn_mag * c.v_rot.norm() / w)
    }
}

impl Rolling for EpsdRolling {
    #[inline(always)]
    fn torque(p: &PairParams, c: &ContactInput, k_n: f64, fn_mag: f64, h: &mut V3, dt: f64) -> V3 {
        // Ai, Chen, Rotter & Ooi (2011), model C: k_r = 2.25 k_n mu_r^2 R*^2, spring torque
        // limited at mu_r R* |F_n|, viscous part switched off once fully mobilised.
        let k_r = 2.25 * k_n * p.rolling_friction * p.rolling_friction * c.r_eff * c.r_eff;
        let w_t = c.w_rel - c.n * c.w_rel.dot(&c.n);
        rotate_into_plane(h, &c.n);
        *h -= w_t * (k_r * dt);
        let m_max = p.rolling_friction * c.r_eff * fn_mag;
        let m = h.norm();
        if m > m_max {
            *h *= m_max / m;
            return *h;
        }
        let inv_ir = 1.0 / (1.4 * c.m_i * c.r_i * c.r_i)
            + if c.m_j.is_finite() {
                1.0 / (1.4 * c.m_j * c.r_j * c.r_j)
            } else {
                0.0
            };
        let c_r = p.rolling_damping * 2.0 * (k_r / inv_ir).sqrt();
        *h - w_t * c_r
    }
}

impl Rolling for DynRolling {
    #[inline(always)]
    fn torque(p: &PairParams, c: &ContactInput, k_n: f64, fn_mag: f64, h: &mut V3, dt: f64) -> V3 {
        match p.rolling {
            RollingLaw::None => NoRolling::torque(p, c, k_n, fn_mag, h, dt),
            RollingLaw::Constant => ConstantRolling::torque(p, c, k_n, fn_mag, h, dt),
            RollingLaw::Viscous => ViscousRolling::torque(p, c, k_n, fn_mag, h, dt),
            RollingLaw::Epsd => EpsdRolling::torque(p, c, k_n, fn_mag, h, dt),
        }
    }
}

/// Tangential sub-model chosen at compile time, like `Rolling`.
pub trait Tangential {
    /// False when the model never makes a tangential force: the force loop then skips the
    /// torque arm and the rotational part of the relative velocity.
    const ACTIVE: bool;
    /// The tangential force on i, from the normal stiffness factor `s_n`, the normal damping
    /// `eta_n`, the tangential relative velocity `v_t` and the normal force magnitude; updates
    /// the tangential overlap `h`.
    #[allow(clippy::too_many_arguments)]
    fn force(
        p: &PairParams,
        c: &ContactInput,
        s_n: f64,
        eta_n: f64,
        v_t: &V3,
        fn_mag: f64,
        h: &mut V3,
        dt: f64,
    ) -> V3;
}

/// Mindlin spring with limited tangential overlap (physics.md): the default.
pub struct HistoryTangential;
/// No tangential force (friction treated as 0) and no tangential history.
pub struct NoTangential;

impl Tangential for HistoryTangential {
    const ACTIVE: bool = true;
    #[inline(always)]
    fn force(
        p: &PairParams,
        c: &ContactInput,
        s_n: f64,
        eta_n: f64,
        v_t: &V3,
        fn_mag: f64,
        h: &mut V3,
        dt: f64,
    ) -> V3 {
        // S_t = 8 G* sqrt(R* d) = S_n (4 G*/Y*); eta_t = -2 sqrt(5/6) beta sqrt(S_t m*).
        let k_t = s_n * p.st_over_sn;
        let eta_t = eta_n * p.sqrt_st_over_sn;
        rotate_into_plane(h, &c.n);
        *h += v_t * dt;
        let mut f_t = *h * (-k_t) - v_t * eta_t;
        let ft_mag2 = f_t.norm_squared();
        let limit = p.friction * fn_mag;
        if ft_mag2 > limit * limit {
            f_t *= limit / ft_mag2.sqrt();
            // Rewrite the spring so that it alone would give the limited force.
            *h = -(f_t + v_t * eta_t) / k_t;
        }
        f_t
    }
}

impl Tangential for NoTangential {
    const ACTIVE: bool = false;
    #[inline(always)]
    fn force(
        _: &PairParams,
        _: &ContactInput,
        _: f64,
        _: f64,
        _: &V3,
        _: f64,
        _: &mut V3,
        _: f64,
    ) -> V3 {
        V3::zeros()
    }
}

/// Turns a history vector into the tangent plane of `n`, keeping its length (a rotation, as
/// LAMMPS/LIGGGHTS do, rather than a projection that would shrink it).
#[inline(always)]
fn rotate_into_plane(h: &mut V3, n: &V3) {
    let hn = h.dot(n);
    if hn != 0.0 {
        let mag2 = h.norm_squared();
        *h -= n * hn;
        let p2 = h.norm_squared();
        if p2 > 0.0 {
            *h *= (mag2 / p2).sqrt();
        }
    }
}

/// Hertz-Mindlin with limited tangential overlap. `hist` is this contact's history.
#[inline(always)]
pub fn hertz_mindlin<R: Rolling, T: Tangential>(
    p: &PairParams,
    c: &ContactInput,
    hist: &mut History,
    dt: f64,
) -> ContactOutput {
    let sqrt_rd = (c.r_eff * c.delta_n).sqrt();
    let s_n = 2.0 * p.y_eff * sqrt_rd;
    let k_n = (2.0 / 3.0) * s_n;
    let eta_n = p.damp * (s_n * c.m_eff).sqrt();

    let vn_s = c.v_ij.dot(&c.n);
    // F_n = -(k_n delta_n) n - eta_n v_n, as one scalar along n.
    let fn_s = -(k_n * c.delta_n + eta_n * vn_s);
    let fn_mag = fn_s.abs();

    let f_t = if T::ACTIVE {
        let v_t = c.v_ij - c.n * vn_s;
        T::force(p, c, s_n, eta_n, &v_t, fn_mag, &mut hist.tangential, dt)
    } else {
        V3::zeros()
    };
    let m_roll = R::torque(p, c, k_n, fn_mag, &mut hist.rolling, dt);
    ContactOutput {
        force: if T::ACTIVE {
            c.n * fn_s + f_t
        } else {
            c.n * fn_s
        },
        f_t,
        m_roll,
        delta_n: c.delta_n,
    }
}
