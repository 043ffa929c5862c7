//! The step check, one implementation for every driver (the one-store `DemSystem` and the
//! R-rank `Domain`): when the neighbour lists must be rebuilt, and whether a step's figures
//! (largest speed, kinetic energy against its bound, deepest overlap) mean numerical
//! trouble. Each store measures its `KickCheck` in the force pass; a driver with several
//! stores folds them in store (rank) order with `KickCheck::fold`, then asks for the
//! `verdict`, and names the particles behind it from the stores that saw them.

use super::integrate::KickCheck;
use super::particles::Particles;
use super::system::Physics;

/// What a step's check found, in the order the checks are made (the first that fails wins).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verdict {
    Fine,
    /// A state is NaN or infinite, or a surface speed is over `Physics::max_speed`.
    Speed,
    /// Kinetic energy over `Physics::energy_per_mass` times the mass: energy created.
    Energy,
    /// A particle passing through another or through a wall.
    Penetration,
}

impl Physics {
    /// Whether the lists must be rebuilt before this step's forces: they are stale
    /// (`dirty`: insertion, start, a rebalance), or the largest displacement of a particle
    /// since the last build (`max_d2`, squared, over every store) plus the walls' travel
    /// since then is over half the skin (two particles closing by a skin would be missed).
    pub fn rebuild_needed(&self, dirty: bool, max_d2: f64, wall_travel: f64) -> bool {
        dirty || max_d2.sqrt() + wall_travel > 0.5 * self.skin
    }
}

impl KickCheck {
    /// The figures of no particle.
    pub fn empty() -> Self {
        KickCheck {
            vmax2: 0.0,
            kinetic: 0.0,
            mass: 0.0,
            deep: 0.0,
            moved2: None,
        }
    }

    /// The figures of several stores, folded in their order: NaN wins the speed (it is
    /// mapped to infinity, which fails the check), energies and masses add up, the deepest
    /// overlap is kept.
    pub fn fold(checks: impl IntoIterator<Item = KickCheck>) -> KickCheck {
        checks.into_iter().fold(KickCheck::empty(), |a, b| {
            let v = if b.vmax2.is_nan() {
                f64::INFINITY
            } else {
                b.vmax2
            };
            KickCheck {
                vmax2: a.vmax2.max(v),
                kinetic: a.kinetic + b.kinetic,
                mass: a.mass + b.mass,
                deep: a.deep.max(b.deep),
                moved2: None,
            }
        })
    }

    /// What these figures mean for the run.
    pub fn verdict(&self, phys: &Physics) -> Verdict {
        let limit = phys.max_speed;
        if self.vmax2.is_nan() || self.vmax2 > limit * limit {
            Verdict::Speed
        } else if self.kinetic > phys.energy_per_mass * self.mass {
            Verdict::Energy
        } else if self.deep > 0.0 {
            Verdict::Penetration
        } else {
            Verdict::Fine
        }
    }
}

/// The ids of the (at most 16) owned particles carrying the most kinetic energy over
/// `stores`: the particles named when the energy bound trips.
pub fn most_energetic(stores: &[&Particles]) -> Vec<u64> {
    let mut by_energy: Vec<(f64, u64)> = Vec::new();
    for p in stores {
        for i in 0..p.n_owned {
            let s2 =
                p.vel[i].norm_squared() + p.omega[i].norm_squared() * p.radius[i] * p.radius[i];
            by_energy.push((p.mass[i] * s2, p.id[i]));
        }
    }
    by_energy.sort_by(|a, b| b.0.total_cmp(&a.0));
    by_energy.iter().map(|x| x.1).take(16).collect()
}
