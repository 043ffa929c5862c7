//! One particle store and the stages of a time step, plus `DemSystem`, the single-domain
//! engine built from them. The stages are separate functions so that the domain layer can run
//! them on R subdomains with its exchanges in between, reusing every line of the physics.
//!
//! A step (LAMMPS-style named stages):
//! ```text
//! kick(dt/2) ; drift(dt) ; t += dt
//! [exchange ghosts | migrate + rebuild when max displacement > skin/2]
//! forces ; kick(dt/2) ; check (NaN, runaway speed, energy bound, penetration: `check`)
//! ```

use super::check::{most_energetic, Verdict};
use super::contact::{
    ConstantRolling, DynRolling, EpsdRolling, HistoryTangential, NoRolling, NoTangential,
    Tangential, ViscousRolling,
};
use super::forces::{self, ForceStats, Kick};
use super::integrate::{self, KickCheck};
use super::material::{PairTable, RollingLaw, TangentialModel};
use super::memory::{part, Part};
use super::neighbour::{BuildStats, CellGrid, Contacts, HistoryRows};
use super::order;
use super::particles::{ParticleState, Particles, V3};
use super::periodic::Periodic;
use super::walls::{Wall, WallFrame};
use std::fmt;

/// Everything about a scene's physics that does not change during a run.
#[derive(Clone, Debug)]
pub struct Physics {
    pub dt: f64,
    pub gravity: V3,
    pub skin: f64,
    pub table: PairTable,
    pub walls: Vec<Wall>,
    /// Speed above which the run is declared to have blown up.
    pub max_speed: f64,
    /// Kinetic energy bound, per unit mass: a store whose kinetic energy exceeds
    /// `energy_per_mass * (its mass)` has created energy (time step too large for the
    /// stiffness) even if no single particle is fast yet.
    pub energy_per_mass: f64,
    /// Box over which the neighbour grid is laid.
    pub bounds: (V3, V3),
    /// Largest particle radius the scene can contain (sets the neighbour cell size).
    pub max_radius: f64,
    /// The periodic axes of `bounds` (`[domain] periodic`); None without any, and then no
    /// periodic code runs (`dem::periodic`). Only the domain layer supports them: a
    /// `DemSystem` has no ghosts to hold the images.
    pub periodic: Option<Periodic>,
}

impl Physics {
    /// The neighbour cutoff, 2 r_max + skin: the farthest two centres can be and still be
    /// listed as a pair.
    pub fn cutoff(&self) -> f64 {
        2.0 * self.max_radius + self.skin
    }
    /// The box outside which a particle has left the scene and is removed: the bounds grown
    /// by one neighbour cutoff (2 r_max + skin), so a particle touching a wall on the boundary
    /// is never removed.
    pub fn removal_box(&self) -> (V3, V3) {
        let m = V3::repeat(self.cutoff());
        (self.bounds.0 - m, self.bounds.1 + m)
    }
    pub fn neighbour_grid(&self) -> CellGrid {
        self.grid(self.cutoff())
    }
    /// The cells of the order keys (`dem::order`): a particle diameter, not the neighbour
    /// cutoff, so that the order (and with it the physics) does not depend on the skin.
    pub fn order_grid(&self) -> CellGrid {
        self.grid(2.0 * self.max_radius)
    }
    /// A grid of cells of at least `min_size` along every axis tiling the bounds exactly
    /// (`CellGrid::new`; along a periodic axis [min, max)).
    pub fn grid(&self, min_size: f64) -> CellGrid {
        CellGrid::new(self.bounds.0, self.bounds.1, min_size)
    }
    pub fn frames(&self, t: f64) -> Vec<WallFrame> {
        self.walls.iter().map(|w| w.frame(t)).collect()
    }
    /// The largest distance any wall surface can move towards a particle per step (the
    /// rebuild criterion counts it like a particle displacement; a drum turning about its own
    /// axis counts nothing). Particles live in the removal box, so only wall points within it
    /// matter: the reach is the farthest corner of that box from each wall's axis.
    pub fn wall_step_travel(&self) -> f64 {
        self.walls
            .iter()
            .map(|w| w.max_gap_rate_in(self.removal_box()))
            .fold(0.0, f64::max)
            * self.dt
    }
}

/// Numerical trouble, reported with the step and the particles involved.
#[derive(Clone, Debug, PartialEq)]
pub struct NumericalError {
    pub step: u64,
    pub time: f64,
    pub kind: TroubleKind,
    /// Ids of the offending particles (at most 16).
    pub particles: Vec<u64>,
}

#[derive(Clone, Debug, PartialEq)]
pub enum TroubleKind {
    NotFinite,
    Runaway {
        speed: f64,
        limit: f64,
    },
    /// Kinetic energy over its bound (J): energy created by the integration.
    Energy {
        kinetic: f64,
        bound: f64,
    },
    /// A particle passing through another or through a wall: the overlap over the contact's
    /// diameter (pair: ra + rb; wall: 2 r) is above one half. `with` names the partner.
    Penetration {
        overlap_over_d: f64,
        with: String,
    },
}

impl fmt::Display for NumericalError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.kind {
            TroubleKind::NotFinite => write!(f, "NaN or infinite state")?,
            TroubleKind::Runaway { speed, limit } => write!(
                f,
                "runaway speed {speed:.3e} m/s (limit {limit:.3e} m/s; kinetic energy exploding, \
                 time step too large for the stiffness?)"
            )?,
            TroubleKind::Energy { kinetic, bound } => write!(
                f,
                "kinetic energy {kinetic:.3e} J over its bound {bound:.3e} J (energy created by the \
                 integration: time step too large for the stiffness?)"
            )?,
            TroubleKind::Penetration {
                overlap_over_d,
                with,
            } => write!(
                f,
                "a particle is passing through {with}: overlap {overlap_over_d:.3} of the \
                 diameter (over 0.5; the contact is far too soft for the impact: raise Young's \
                 modulus or lower the speeds)"
            )?,
        }
        write!(
            f,
            " at step {} (t = {:.6e} s), particle ids {:?}",
            self.step, self.time, self.particles
        )
    }
}

impl std::error::Error for NumericalError {}

/// Particles and their contact lists: one subdomain's worth of state.
#[derive(Clone, Debug, Default)]
pub struct Store {
    pub p: Particles,
    pub contacts: Contacts,
    /// The image code of each ghost slot (`dem::periodic`; ghost `g` is slot `n_owned + g`):
    /// empty without periodic axes.
    pub images: Vec<u8>,
}

impl Store {
    /// Every array's bytes (`dem::memory`): the particle arrays, the lists and slots, the
    /// ghosts' image codes.
    pub fn memory(&self) -> Vec<Part> {
        let mut parts = self.p.memory();
        parts.extend(self.contacts.memory());
        parts.push(part("store.images", &self.images));
        parts
    }

    /// Overlap over the contact's diameter sum, ra + rb, of every listed pair, as
    /// (slot a, slot b, ratio): negative for a listed pair that is apart.
    pub fn pair_overlaps(&self) -> impl Iterator<Item = (usize, usize, f64)> + '_ {
        let (p, c) = (&self.p, &self.contacts);
        c.pairs.iter().enumerate().map(move |(s, &(a, b))| {
            let (a, b) = (a as usize, b as usize);
            let rs = p.radius[a] + p.radius[b];
            let xb = c.shift(s).map_or(p.pos[b], |o| p.pos[b] + o);
            (a, b, (rs - (xb - p.pos[a]).norm()) / rs)
        })
    }

    /// Overlap over the diameter of every touching contact of an owned particle with an
    /// active wall of its list, as (slot, wall index, ratio).
    pub fn wall_overlaps<'a>(
        &'a self,
        walls: &'a [Wall],
        frames: &'a [WallFrame],
    ) -> impl Iterator<Item = (usize, usize, f64)> + 'a {
        let (p, c) = (&self.p, &self.contacts);
        (0..p.n_owned).flat_map(move |i| {
            let rows = c.wall_start.get(i).copied().unwrap_or(0) as usize
                ..c.wall_start.get(i + 1).copied().unwrap_or(0) as usize;
            rows.filter_map(move |k| {
                let w = c.wall[k] as usize;
                // A removed stopper touches nothing.
                let wc = frames[w]
                    .active
                    .then(|| walls[w].contact(&frames[w], &p.pos[i], p.radius[i]))??;
                Some((i, w, wc.delta_n / (2.0 * p.radius[i])))
            })
        })
    }

    /// The deepest contact of the store as a `Penetration` error (what a positive
    /// `KickCheck::deep` reports).
    pub fn penetration(
        &self,
        phys: &Physics,
        frames: &[WallFrame],
        step: u64,
        time: f64,
    ) -> NumericalError {
        let p = &self.p;
        let (mut worst, mut ids, mut with) = (f64::NEG_INFINITY, Vec::new(), String::new());
        for (a, b, r) in self.pair_overlaps() {
            if r > worst {
                worst = r;
                ids = vec![p.id[a], p.id[b]];
                with = format!("particle {}", p.id[b]);
            }
        }
        for (i, w, r) in self.wall_overlaps(&phys.walls, frames) {
            if r > worst {
                worst = r;
                ids = vec![p.id[i]];
                with = format!("wall {} ({})", w, phys.walls[w].name);
            }
        }
        NumericalError {
            step,
            time,
            kind: TroubleKind::Penetration {
                overlap_over_d: worst,
                with,
            },
            particles: ids,
        }
    }

    /// The opening half kick and the drift, in one pass over the arrays; returns the largest
    /// squared displacement since the last build.
    pub fn kick_drift(&mut self, phys: &Physics) -> f64 {
        let d2 = integrate::kick_drift(&mut self.p, phys.gravity, 0.5 * phys.dt, phys.dt);
        self.wrap(phys, d2)
    }

    /// After a drift: the particles through a periodic face put back in the box, and the
    /// displacement `d2` of the drift made infinite if any was.
    fn wrap(&mut self, phys: &Physics, d2: f64) -> f64 {
        match &phys.periodic {
            None => d2,
            Some(per) => {
                // A particle through a periodic face re-enters at once (`dem::periodic`); its
                // displacement since the build is then about the box length, which forces
                // this step's rebuild (the box is longer than half the skin).
                let mut wrapped = false;
                for x in &mut self.p.pos[..self.p.n_owned] {
                    wrapped |= per.wrap(x);
                }
                if wrapped {
                    f64::INFINITY
                } else {
                    d2
                }
            }
        }
    }

    /// Gives keys (`dem::order`: to the particles without one, to all with `refresh`), then
    /// reorders the owned particles by (key, id), the order of every force sum and the memory
    /// order the pair pass walks forward, and carries their history along; ghosts must be
    /// absent. The keys are Morton codes of the cells: neighbours in all three directions stay
    /// close in memory, which is what keeps the cost per particle-step flat once the arrays
    /// outgrow the caches.
    pub fn sort_owned(
        &mut self,
        phys: &Physics,
        history: HistoryRows,
        refresh: bool,
    ) -> HistoryRows {
        order::assign(&mut self.p, &phys.order_grid(), refresh);
        let n = self.p.n_owned;
        // Sorted as (key, id, slot) triples, without looking keys up through the permutation
        // (a cache miss per comparison at a million particles); ids are unique, so the order
        // is total.
        let mut keyed: Vec<(u64, u64, u32)> = (0..n)
            .map(|i| (self.p.key[i], self.p.id[i], i as u32))
            .collect();
        keyed.sort_unstable();
        let perm: Vec<usize> = keyed.iter().map(|&(_, _, i)| i as usize).collect();
        self.p.permute_owned(&perm);
        history.permute(&perm)
    }

    /// Removes the owned particles outside `bounds` (a particle that fell out of the scene:
    /// through the silo's bin, out of an open drum end) with their history rows; ghosts must
    /// be absent. Returns the remaining rows and the removed particles, in slot order. Run it at a
    /// rebuild, where the history is exported by id anyway. Remaining particles keep their
    /// order, and a removed particle's partners forget it the way a separated contact is
    /// forgotten, so removal leaves the physics of the rest untouched.
    pub fn remove_outside(
        &mut self,
        bounds: (V3, V3),
        history: HistoryRows,
    ) -> (HistoryRows, Vec<ParticleState>) {
        let (lo, hi) = bounds;
        let n = self.p.n_owned;
        let out: Vec<bool> = self.p.pos[..n]
            .iter()
            .map(|x| (0..3).any(|k| x[k] < lo[k] || x[k] > hi[k])) // NaN is the check's job
            .collect();
        if !out.contains(&true) {
            return (history, Vec::new());
        }
        let gone = self.p.remove_owned(&out);
        (history.remove_rows(&out), gone)
    }

    /// Builds the neighbour lists against owned and ghost particles and resets the
    /// displacement reference.
    pub fn build(
        &mut self,
        phys: &Physics,
        grid: &CellGrid,
        frames: &[WallFrame],
        history: &HistoryRows,
    ) -> BuildStats {
        let images = phys.periodic.as_ref().map(|per| (per, &self.images[..]));
        self.contacts.spring = phys.table.keeps_rolling_spring();
        let st = self.contacts.build(
            &self.p,
            grid,
            phys.skin,
            &phys.walls,
            frames,
            history,
            images,
        );
        for i in 0..self.p.len() {
            self.p.ref_pos[i] = self.p.pos[i];
        }
        st
    }

    /// The force stage, compiled for the scene's tangential law and (uniform) rolling law.
    pub fn forces(&mut self, phys: &Physics, frames: &[WallFrame]) -> ForceStats {
        self.forces_impl(phys, frames, None).0
    }

    /// Forces and the closing half kick in one pass (see `forces::compute`); returns the
    /// figures of the blow-up check (`integrate::KickCheck`).
    pub fn forces_kick(&mut self, phys: &Physics, frames: &[WallFrame]) -> (ForceStats, KickCheck) {
        self.forces_kick_then(phys, frames, false)
    }

    /// `forces_kick`, and with `drift` the next step's opening kick and drift in the same
    /// pass (`forces::Kick::drift`; periodic wraps as in `kick_drift`): the check's `moved2`
    /// is then what `kick_drift` would have returned at the next step's start.
    pub fn forces_kick_then(
        &mut self,
        phys: &Physics,
        frames: &[WallFrame],
        drift: bool,
    ) -> (ForceStats, KickCheck) {
        let kick = Kick {
            gravity: phys.gravity,
            half_dt: 0.5 * phys.dt,
            drift: drift.then_some(phys.dt),
        };
        let (st, k) = self.forces_impl(phys, frames, Some(kick));
        let mut k = k.expect("kick requested");
        k.moved2 = k.moved2.map(|d2| self.wrap(phys, d2));
        (st, k)
    }

    fn forces_impl(
        &mut self,
        phys: &Physics,
        frames: &[WallFrame],
        kick: Option<Kick>,
    ) -> (ForceStats, Option<KickCheck>) {
        match phys.table.tangential() {
            TangentialModel::History => self.forces_with::<HistoryTangential>(phys, frames, kick),
            TangentialModel::None => self.forces_with::<NoTangential>(phys, frames, kick),
        }
    }

    fn forces_with<T: Tangential>(
        &mut self,
        phys: &Physics,
        frames: &[WallFrame],
        kick: Option<Kick>,
    ) -> (ForceStats, Option<KickCheck>) {
        let (c, p, t, w, dt) = (
            &mut self.contacts,
            &mut self.p,
            &phys.table,
            &phys.walls[..],
            phys.dt,
        );
        match t.uniform_law() {
            Some(RollingLaw::None) => forces::compute::<NoRolling, T>(c, p, t, w, frames, dt, kick),
            Some(RollingLaw::Constant) => {
                forces::compute::<ConstantRolling, T>(c, p, t, w, frames, dt, kick)
            }
            Some(RollingLaw::Viscous) => {
                forces::compute::<ViscousRolling, T>(c, p, t, w, frames, dt, kick)
            }
            Some(RollingLaw::Epsd) => {
                forces::compute::<EpsdRolling, T>(c, p, t, w, frames, dt, kick)
            }
            None => forces::compute::<DynRolling, T>(c, p, t, w, frames, dt, kick),
        }
    }

    /// Finds the owned particles behind a failed check.
    pub fn trouble(&self, step: u64, time: f64, vmax2: f64, limit: f64) -> NumericalError {
        let p = &self.p;
        let finite = |i: usize| {
            p.pos[i]
                .iter()
                .chain(p.vel[i].iter())
                .chain(p.omega[i].iter())
                .all(|x| x.is_finite())
        };
        let nan: Vec<u64> = (0..p.n_owned)
            .filter(|&i| !finite(i))
            .map(|i| p.id[i])
            .take(16)
            .collect();
        if vmax2.is_nan() || !nan.is_empty() {
            return NumericalError {
                step,
                time,
                kind: TroubleKind::NotFinite,
                particles: nan,
            };
        }
        let speed2 = |i: usize| {
            p.vel[i].norm_squared() + p.omega[i].norm_squared() * p.radius[i] * p.radius[i]
        };
        let mut fast: Vec<(f64, u64)> = (0..p.n_owned)
            .map(|i| (speed2(i), p.id[i]))
            .filter(|&(v2, _)| v2 > limit * limit)
            .collect();
        fast.sort_by(|a, b| b.0.total_cmp(&a.0));
        NumericalError {
            step,
            time,
            kind: TroubleKind::Runaway {
                speed: fast.first().map_or(vmax2, |f| f.0).sqrt(),
                limit,
            },
            particles: fast.iter().map(|x| x.1).take(16).collect(),
        }
    }
}

/// Per-step counters of the engine.
#[derive(Clone, Copy, Debug, Default)]
pub struct StepInfo {
    pub rebuilt: bool,
    pub forces: ForceStats,
    pub build: BuildStats,
}

/// The single-domain engine: one store holding every particle.
#[derive(Clone, Debug)]
pub struct DemSystem {
    pub phys: Physics,
    pub store: Store,
    pub grid: CellGrid,
    pub time: f64,
    pub step: u64,
    pub rebuilds: u64,
    /// Ids of the particles removed for leaving the scene (`Physics::removal_box`).
    pub removed: Vec<u64>,
    frames: Vec<WallFrame>,
    wall_travel: f64,
    dirty: bool,
}

impl DemSystem {
    pub fn new(phys: Physics) -> Self {
        let grid = phys.neighbour_grid();
        let frames = phys.frames(0.0);
        DemSystem {
            phys,
            store: Store::default(),
            grid,
            time: 0.0,
            step: 0,
            rebuilds: 0,
            removed: Vec::new(),
            frames,
            wall_travel: 0.0,
            dirty: true,
        }
    }

    pub fn particles(&self) -> &Particles {
        &self.store.p
    }

    /// Adds particles (insertion); the lists are rebuilt before the next force evaluation.
    pub fn insert(&mut self, states: &[ParticleState]) {
        let mut hist = self.store.contacts.export_history(&self.store.p);
        for s in states {
            self.store.p.push_owned(s);
            hist.push_row(&Default::default());
        }
        self.rebuild(hist);
    }

    fn rebuild(&mut self, hist: HistoryRows) -> BuildStats {
        let (hist, gone) = self.store.remove_outside(self.phys.removal_box(), hist);
        self.removed.extend(gone.iter().map(|s| s.id));
        let refresh = order::refresh_at(self.step);
        let hist = self.store.sort_owned(&self.phys, hist, refresh);
        self.rebuilds += 1;
        self.wall_travel = 0.0;
        self.dirty = false;
        self.store
            .build(&self.phys, &self.grid, &self.frames, &hist)
    }

    /// Computes the forces of the current state (needed once before the first step).
    pub fn prime(&mut self) -> ForceStats {
        if self.dirty {
            let hist = self.store.contacts.export_history(&self.store.p);
            self.rebuild(hist);
        }
        self.frames = self.phys.frames(self.time);
        self.store.forces(&self.phys, &self.frames)
    }

    pub fn step(&mut self) -> Result<StepInfo, NumericalError> {
        let phys = &self.phys;
        let d2 = self.store.kick_drift(phys);
        self.step += 1;
        self.time = self.step as f64 * phys.dt;
        self.frames = phys.frames(self.time);
        self.wall_travel += phys.wall_step_travel();
        let mut info = StepInfo::default();
        // The keys' refresh (`dem::order`) forces its rebuild.
        if phys.rebuild_needed(self.dirty, d2, self.wall_travel) || order::refresh_at(self.step) {
            let hist = self.store.contacts.export_history(&self.store.p);
            info.build = self.rebuild(hist);
            info.rebuilt = true;
        }
        let (forces, k) = self.store.forces_kick(&self.phys, &self.frames);
        info.forces = forces;
        let (phys, step, time) = (&self.phys, self.step, self.time);
        match k.verdict(phys) {
            Verdict::Fine => Ok(info),
            Verdict::Speed => Err(self.store.trouble(step, time, k.vmax2, phys.max_speed)),
            Verdict::Energy => Err(NumericalError {
                step,
                time,
                kind: TroubleKind::Energy {
                    kinetic: k.kinetic,
                    bound: phys.energy_per_mass * k.mass,
                },
                particles: most_energetic(&[&self.store.p]),
            }),
            Verdict::Penetration => Err(self.store.penetration(phys, &self.frames, step, time)),
        }
    }

    pub fn kinetic_energy(&self) -> f64 {
        kinetic_energy(&self.store.p)
    }
}

/// Translational plus rotational kinetic energy of the owned particles.
pub fn kinetic_energy(p: &Particles) -> f64 {
    (0..p.n_owned)
        .map(|i| {
            0.5 * p.mass[i] * p.vel[i].norm_squared()
                + 0.5 * p.inertia(i) * p.omega[i].norm_squared()
        })
        .sum()
}
