//! Domain decomposition: a background grid of cells owned by ranks, particles owned by the
//! rank owning their cell, a one-cell ghost layer, migration with contact history at rebuild
//! steps, ghost updates every step, and per-rank work accounting.
//!
//! This module knows ranks, cells and messages; it does not know files, weights or schemes
//! (those are `balance`'s), and it adds no physics: each rank runs the `dem::Store` stages,
//! the domain only moves data between them. Decisions that shape the physics (neighbour
//! rebuild, numerical failure) are taken from global reductions, so R ranks give particle
//! states bit-identical to one rank (see `dem::neighbour` for why the forces allow it).
//!
//! A step (each line a phase every rank runs on its own state and inbox):
//! ```text
//! kick(dt/2); drift; pack ghost kinematics      -> allreduce max displacement
//! [rebalance: the driver installs a new owner map]
//! no rebuild: exchange kinematics; unpack; forces; kick(dt/2)
//! rebuild:    detach history, pack migrants     -> exchange
//!             unpack migrants, sort, pack ghosts -> exchange
//!             unpack ghosts, build lists, forces, kick(dt/2)
//!             tell each peer which of its ghosts the lists use -> exchange
//!                                               -> allreduce max speed (NaN / runaway)
//! ```
//! Only ghosts that some owned row lists are refreshed between rebuilds (the others are
//! never read before the next rebuild replaces them): in free fall that removes almost all of
//! the per-step ghost traffic, in a dense bed a part of it.
//! The owner map is replicated: every rank holds the same copy, computed from globally
//! reduced weights by a deterministic partitioner (under MPI every process runs it on the
//! allgathered cell counts); nothing else is shared between ranks. What is global about the
//! particles (`all_states`, `kinetic_energy`) is gathered through the transport when some
//! ranks live in other processes (`distributed`).

pub mod chunks;
#[cfg(feature = "mpi")]
pub mod mpi;
pub mod rank;
pub mod restart;
mod threads;
pub mod transport;
pub mod wire;

pub use rank::{Rank, RankTrace, RankWork, StageTimes};
pub use restart::{DomainState, SavedParticle};
pub use transport::{Envelope, InProcess, Transport};

use crate::dem::check::{most_energetic, Verdict};
use crate::dem::integrate::KickCheck;
use crate::dem::neighbour::{CellGrid, ParticleHistory};
use crate::dem::order;
use crate::dem::periodic::{Periodic, NO_SHIFT};
use crate::dem::walls::WallFrame;
use crate::dem::{NumericalError, ParticleState, Particles, Physics, V3};
use crate::util::thread_cpu_time;
use threads::Crew;
use wire::Reader;

/// Cells -> ranks, plus which ranks hold each cell as a ghost cell.
#[derive(Clone, Debug)]
pub struct Decomposition {
    pub grid: CellGrid,
    pub ranks: usize,
    pub owner: Vec<u32>,
    halo_start: Vec<u32>,
    halo: Vec<u32>,
    /// With periodic axes: the image code of each `halo` entry (the shift the ghost copy is
    /// seen at, `dem::periodic`); empty otherwise.
    halo_image: Vec<u8>,
    /// The periodic axes the grid's cells wrap around (None: none).
    pub periodic: Option<Periodic>,
    pub cells_per_rank: Vec<usize>,
    /// Each rank's neighbouring ranks: those holding one of its cells as a ghost cell.
    pub peers: Vec<usize>,
}

impl Decomposition {
    pub fn new(grid: CellGrid, ranks: usize, owner: Vec<u32>) -> Self {
        Self::with_periodic(grid, ranks, owner, None)
    }

    /// A decomposition whose grid wraps around the periodic axes of `periodic`: a cell on a
    /// periodic face neighbours the cells on the opposite face, and its particles are ghosts
    /// (images) of whichever rank owns those, possibly its own owner.
    pub fn with_periodic(
        grid: CellGrid,
        ranks: usize,
        owner: Vec<u32>,
        periodic: Option<Periodic>,
    ) -> Self {
        let n = grid.n_cells();
        assert_eq!(owner.len(), n, "one owner per cell");
        assert!(
            owner.iter().all(|&r| (r as usize) < ranks),
            "owner ids below the rank count"
        );
        let mut cells_per_rank = vec![0; ranks];
        for &r in &owner {
            cells_per_rank[r as usize] += 1;
        }
        let mut halo_start = Vec::with_capacity(n + 1);
        let mut halo = Vec::new();
        let mut halo_image = Vec::new();
        halo_start.push(0);
        if let Some(per) = &periodic {
            Self::periodic_halo(
                &grid,
                &owner,
                per,
                &mut halo_start,
                &mut halo,
                &mut halo_image,
            );
        } else if ranks > 1 {
            let [dx, dy, dz] = grid.dims;
            let mut set: Vec<u32> = Vec::with_capacity(26);
            for z in 0..dz {
                for y in 0..dy {
                    for x in 0..dx {
                        let me = owner[grid.index([x, y, z])];
                        set.clear();
                        for zz in z.saturating_sub(1)..=(z + 1).min(dz - 1) {
                            for yy in y.saturating_sub(1)..=(y + 1).min(dy - 1) {
                                for xx in x.saturating_sub(1)..=(x + 1).min(dx - 1) {
                                    let r = owner[grid.index([xx, yy, zz])];
                                    if r != me && !set.contains(&r) {
                                        set.push(r);
                                    }
                                }
                            }
                        }
                        set.sort_unstable();
                        halo.extend_from_slice(&set);
                        halo_start.push(halo.len() as u32);
                    }
                }
            }
        } else {
            halo_start.resize(n + 1, 0);
        }
        let mut near: Vec<Vec<u32>> = vec![Vec::new(); ranks];
        for (c, &r) in owner.iter().enumerate() {
            near[r as usize].extend(
                halo[halo_start[c] as usize..halo_start[c + 1] as usize]
                    .iter()
                    .filter(|&&h| h != r),
            );
        }
        let peers = near
            .iter_mut()
            .map(|v| {
                v.sort_unstable();
                v.dedup();
                v.len()
            })
            .collect();
        Decomposition {
            grid,
            ranks,
            owner,
            halo_start,
            halo,
            halo_image,
            periodic,
            cells_per_rank,
            peers,
        }
    }

    /// The halo over a grid that wraps around the periodic axes: per cell the (rank, image)
    /// pairs that hold it as a ghost cell, sorted, without (owner, no shift). A neighbour
    /// reached across the low face sees the cell's particles shifted up by the box length
    /// (and the other way round). With two cells along a periodic axis the other cell is the
    /// neighbour on both sides, at two images: both entries stay (they differ in the image),
    /// and the neighbour build lists whichever copy is within the cutoff, the minimum image,
    /// never both (the axis is at least two cutoffs long, `config` checks it).
    fn periodic_halo(
        grid: &CellGrid,
        owner: &[u32],
        per: &Periodic,
        halo_start: &mut Vec<u32>,
        halo: &mut Vec<u32>,
        halo_image: &mut Vec<u8>,
    ) {
        let dims = grid.dims.map(|d| d as i64);
        let mut set: Vec<(u32, u8)> = Vec::with_capacity(26);
        for z in 0..dims[2] {
            for y in 0..dims[1] {
                for x in 0..dims[0] {
                    let c = [x, y, z];
                    let me = owner[grid.index([x as usize, y as usize, z as usize])];
                    set.clear();
                    for o in 0..27u8 {
                        let s = Periodic::steps(o);
                        let mut nb = [0usize; 3];
                        let mut shift = [0i32; 3];
                        let mut inside = true;
                        for k in 0..3 {
                            let raw = c[k] + s[k] as i64;
                            if (0..dims[k]).contains(&raw) {
                                nb[k] = raw as usize;
                            } else if per.axes[k] {
                                // Across the low face the neighbour is the top cell, which
                                // sees this cell's particles one box length up.
                                shift[k] = if raw < 0 { 1 } else { -1 };
                                nb[k] = raw.rem_euclid(dims[k]) as usize;
                            } else {
                                inside = false;
                            }
                        }
                        if !inside {
                            continue;
                        }
                        let entry = (owner[grid.index(nb)], Periodic::code(shift));
                        if entry != (me, NO_SHIFT) && !set.contains(&entry) {
                            set.push(entry);
                        }
                    }
                    set.sort_unstable();
                    halo.extend(set.iter().map(|e| e.0));
                    halo_image.extend(set.iter().map(|e| e.1));
                    halo_start.push(halo.len() as u32);
                }
            }
        }
    }

    #[inline]
    pub fn owner_of(&self, x: &V3) -> u32 {
        self.owner[self.grid.cell_of(x)]
    }

    /// Ranks other than the owner that hold `cell` as a ghost cell, ascending. With periodic
    /// axes a rank may appear once per image it sees the cell at, the owner too
    /// (`halo_images`).
    #[inline]
    pub fn halo(&self, cell: usize) -> &[u32] {
        &self.halo[self.halo_start[cell] as usize..self.halo_start[cell + 1] as usize]
    }

    /// The image code of each entry of `halo(cell)` (periodic axes only; empty otherwise).
    #[inline]
    pub fn halo_images(&self, cell: usize) -> &[u8] {
        if self.halo_image.is_empty() {
            return &[];
        }
        &self.halo_image[self.halo_start[cell] as usize..self.halo_start[cell + 1] as usize]
    }

    /// Cells whose owner differs from `other`'s.
    pub fn moved_cells(&self, other: &[u32]) -> u64 {
        self.owner.iter().zip(other).filter(|(a, b)| a != b).count() as u64
    }
}

/// What a step did, summed over ranks.
#[derive(Clone, Copy, Debug, Default)]
pub struct StepInfo {
    pub rebuilt: bool,
    /// Particles that changed rank at this step's rebuild.
    pub migrated: u64,
}

/// R ranks (those this process hosts) and the transport between them.
pub struct Domain<T: Transport = InProcess> {
    pub phys: Physics,
    /// The neighbour-search grid (over the whole box; each rank bins its own and ghost
    /// particles into it).
    pub ngrid: CellGrid,
    pub decomp: Decomposition,
    pub ranks: Vec<Rank>,
    pub transport: T,
    pub time: f64,
    pub step: u64,
    pub rebuilds: u64,
    /// The step of the last neighbour build (0: the one before the first step); a restart
    /// rebuilds the lists of then (`restart`).
    last_build: u64,
    frames: Vec<WallFrame>,
    wall_travel: f64,
    /// Lists are stale (insertion, start): the next step must rebuild.
    dirty: bool,
    /// The last step's force pass did this step's opening kick and drift too
    /// (`end_step(true)`): the state is half a step on, and `begin_step` skips them.
    drifted: bool,
    rebuild_due: bool,
    /// The next rebuild belongs to a rebalance: its migration and rebuild time are booked on
    /// the balancing event, not on the step.
    lb_pending: bool,
    /// The threads the ranks' phases run on (`threads`).
    crew: Crew,
    n_total: usize,
    /// Particles removed so far over all ranks (`n_total` counts every particle inserted).
    removed: u64,
    /// Their mass (kg), summed over ranks in rank order.
    removed_mass: f64,
    /// The interval of the trace being recorded (None unless `trace_on`).
    trace: Option<crate::trace::Interval>,
    /// The clock of the per-rank work figures: thread CPU time for virtual ranks (they share
    /// cores and threads), a wall clock when the transport says each rank owns a process.
    clock: fn() -> f64,
}

/// Monotonic wall-clock seconds since the first call (the per-rank clock under MPI).
fn wall_now() -> f64 {
    static START: std::sync::OnceLock<std::time::Instant> = std::sync::OnceLock::new();
    START
        .get_or_init(std::time::Instant::now)
        .elapsed()
        .as_secs_f64()
}

impl<T: Transport> Domain<T> {
    /// An empty domain with the given decomposition; its hosted ranks run on up to `threads`
    /// threads, which changes the wall-clock speed only (see `threads`).
    pub fn new(phys: Physics, decomp: Decomposition, transport: T, threads: usize) -> Self {
        assert_eq!(
            decomp.ranks,
            transport.size(),
            "decomposition and transport disagree on R"
        );
        let ngrid = phys.neighbour_grid();
        let frames = phys.frames(0.0);
        let ranks: Vec<Rank> = transport.hosted().map(|r| Rank::new(r as u32)).collect();
        let crew = Crew::new(threads, ranks.len());
        let clock = if transport.wall_clocks() {
            wall_now
        } else {
            thread_cpu_time
        };
        Domain {
            phys,
            ngrid,
            decomp,
            ranks,
            transport,
            time: 0.0,
            step: 0,
            rebuilds: 0,
            last_build: 0,
            frames,
            wall_travel: 0.0,
            dirty: true,
            drifted: false,
            rebuild_due: true,
            lb_pending: false,
            crew,
            n_total: 0,
            removed: 0,
            removed_mass: 0.0,
            trace: None,
            clock,
        }
    }

    /// Threads the hosted ranks run on (the request capped at the rank count).
    pub fn threads(&self) -> usize {
        self.crew.threads()
    }

    fn local(&self, rank: u32) -> Option<usize> {
        let h = self.transport.hosted();
        h.contains(&(rank as usize))
            .then(|| rank as usize - h.start)
    }

    /// Particles over all ranks.
    pub fn n_particles(&self) -> usize {
        self.n_total - self.removed as usize
    }

    /// Particles removed for leaving the scene (`Physics::removal_box`), over all ranks.
    pub fn removed(&self) -> u64 {
        self.removed
    }

    /// Mass (kg) of the particles removed so far, over all ranks.
    pub fn removed_mass(&self) -> f64 {
        self.removed_mass
    }

    /// Adds particles (insertion is global: every rank sees the same list and keeps those in
    /// its cells). The lists are rebuilt at the next step, after the drift; the new particles
    /// start with zero force, as in `DemSystem::insert`.
    pub fn insert(&mut self, states: &[ParticleState]) {
        self.between_steps();
        if states.is_empty() {
            return;
        }
        for r in &mut self.ranks {
            r.detach();
        }
        for s in states {
            if let Some(k) = self.local(self.decomp.owner_of(&s.pos)) {
                let r = &mut self.ranks[k];
                r.store.p.push_owned(s);
                r.pending
                    .as_mut()
                    .expect("detached")
                    .push_row(&ParticleHistory::default());
            }
        }
        self.n_total += states.len();
        self.dirty = true;
        self.rebuild_due = true;
    }

    /// Computes the forces of the current state (needed once before the first step).
    pub fn prime(&mut self) {
        self.frames = self.phys.frames(self.time);
        let built = self.dirty;
        if built {
            self.rebuild_phases();
        } else {
            self.crew.each(&mut self.ranks, self.clock, |r, _| {
                r.apply_needed();
                r.pack_kinematics();
            });
            self.exchange();
        }
        self.final_phase(built, false, false);
    }

    /// Whether the last step did the next one's opening kick and drift (`end_step(true)`):
    /// the state is then half a step on, and nothing may read it.
    pub fn drifted(&self) -> bool {
        self.drifted
    }

    /// Asserts that the state is a step's end, not half a step on (`drifted`): a reader
    /// the caller of `end_step(true)` forgot.
    fn between_steps(&self) {
        assert!(
            !self.drifted,
            "the state read half a step on: the last end_step drifted the next step"
        );
    }

    /// First half of a step: kick, drift (unless the last step's force pass did them,
    /// `end_step(true)`), and (speculatively) the ghost kinematics. Decides from the global
    /// maximum displacement whether this step rebuilds.
    pub fn begin_step(&mut self) {
        self.step += 1;
        self.time = self.step as f64 * self.phys.dt;
        self.frames = self.phys.frames(self.time);
        self.wall_travel += self.phys.wall_step_travel();
        let dirty = self.dirty;
        let drifted = std::mem::take(&mut self.drifted);
        let clock = self.clock;
        let phys = &self.phys;
        // The last step's heaviest ranks are handed out first in this step's phases.
        let last: Vec<f64> = self.ranks.iter().map(|r| r.work.cpu_s).collect();
        self.crew.reorder(|k| last[k]);
        self.crew.each(&mut self.ranks, clock, |r, lap| {
            r.work = RankWork::default();
            r.lb_migration_s = 0.0;
            r.lb_rebuild_s = 0.0;
            r.lb_migrants = 0;
            r.lb_rebuilt = 0;
            if !drifted {
                r.d2 = r.store.kick_drift(phys);
                r.work.stages.integrate += lap.lap();
            }
            if !dirty {
                r.apply_needed();
                r.pack_kinematics();
                r.work.stages.exchange += lap.lap();
            }
        });
        let d2: Vec<f64> = self.ranks.iter().map(|r| r.d2).collect();
        let d2 = self.transport.max(&d2);
        // The order keys' refresh (`dem::order`) forces its rebuild on every rank.
        self.rebuild_due =
            self.phys.rebuild_needed(dirty, d2, self.wall_travel) || order::refresh_at(self.step);
    }

    /// Particle counts per background cell over all ranks (positions of now). Each rank's
    /// counting is booked on its step time.
    pub fn cell_counts(&mut self) -> Vec<u32> {
        let clock = self.clock;
        let grid = &self.decomp.grid;
        self.crew.each(&mut self.ranks, clock, |r, lap| {
            r.encode_counts(grid);
            r.work.stages.other += lap.lap();
        });
        let local: Vec<Vec<u8>> = self
            .ranks
            .iter_mut()
            .map(|r| std::mem::take(&mut r.counts))
            .collect();
        let all = self.transport.allgather(local);
        let mut counts = vec![0u32; grid.n_cells()];
        for buf in &all {
            let mut rd = Reader::new(buf);
            for _ in 0..rd.u32() {
                let c = rd.u32() as usize;
                counts[c] += rd.u32();
            }
        }
        counts
    }

    /// Starts recording a trace (`crate::trace`) from the next step: every rank counts its
    /// work per background cell and cell pair. In-process only: under MPI the intervals
    /// would have to be gathered (not done; `sim` refuses it).
    pub fn trace_on(&mut self) {
        let grid = &self.decomp.grid;
        let mut scratch = crate::trace::Interval::default();
        for r in &mut self.ranks {
            r.trace_on();
            // The lists of now (built before the first step) are the ones the next steps use.
            r.trace_rebuilt(grid, &mut scratch);
        }
        self.trace = Some(crate::trace::Interval {
            first: self.step + 1,
            ..Default::default()
        });
    }

    /// Whether a trace is being recorded (`trace_on`).
    pub fn tracing(&self) -> bool {
        self.trace.is_some()
    }

    /// Ends the trace's current interval at this step and starts the next one.
    pub fn trace_close(&mut self) -> Option<crate::trace::Interval> {
        let mut iv = self.trace.take()?;
        let grid = &self.decomp.grid;
        for r in &mut self.ranks {
            r.trace_close(grid, &mut iv);
        }
        iv.last = self.step;
        iv.time = self.time;
        self.trace = Some(crate::trace::Interval {
            first: self.step + 1,
            ..Default::default()
        });
        Some(iv)
    }

    /// Installs a new owner map (a rebalance); this step's rebuild migrates accordingly.
    pub fn repartition(&mut self, owner: Vec<u32>) {
        self.decomp = Decomposition::with_periodic(
            self.decomp.grid.clone(),
            self.decomp.ranks,
            owner,
            self.decomp.periodic,
        );
        self.rebuild_due = true;
        self.lb_pending = true;
    }

    /// Second half of a step: ghost update or rebuild, forces, closing kick, global check.
    ///
    /// With `drift_next` the force pass also does the next step's opening kick and drift
    /// (`forces::Kick::drift`: one pass over the arrays instead of two, the same bits); the
    /// caller promises that nothing reads or changes the state before the next
    /// `begin_step` (no output, insertion, checkpoint or gather: those assert). A rebuild
    /// while a trace records keeps the drift apart: the trace reads the positions of the
    /// build after it.
    pub fn end_step(&mut self, drift_next: bool) -> Result<StepInfo, NumericalError> {
        let mut info = StepInfo::default();
        let built = self.rebuild_due;
        if built {
            info.migrated = self.rebuild_phases();
            info.rebuilt = true;
        } else {
            self.exchange();
        }
        let drift = drift_next && !(built && self.trace.is_some());
        self.final_phase(built, true, drift);
        self.drifted = drift;
        // One allgather of each rank's check figures instead of four reductions (under MPI
        // each collective is a synchronisation), folded in rank order: every process reaches
        // the same verdict.
        let local: Vec<Vec<u8>> = self
            .ranks
            .iter()
            .map(|r| {
                [r.vmax2, r.kinetic, r.mass, r.deep]
                    .iter()
                    .flat_map(|x| x.to_le_bytes())
                    .collect()
            })
            .collect();
        let check = KickCheck::fold(self.transport.allgather(local).iter().map(|b| {
            let mut rd = Reader::new(b);
            KickCheck {
                vmax2: rd.f64(),
                kinetic: rd.f64(),
                mass: rd.f64(),
                deep: rd.f64(),
                moved2: None,
            }
        }));
        if let Some(iv) = self.trace.as_mut() {
            let grid = &self.decomp.grid;
            if built {
                iv.builds.push(self.step);
            }
            for r in &mut self.ranks {
                if built {
                    r.trace_rebuilt(grid, iv);
                }
                r.trace_count_step();
            }
        }
        match check.verdict(&self.phys) {
            Verdict::Fine => Ok(info),
            Verdict::Speed => Err(self.trouble(self.phys.max_speed, check.vmax2)),
            Verdict::Energy => Err(self.energy_trouble(check.kinetic, check.mass)),
            Verdict::Penetration => Err(self.penetration_trouble()),
        }
    }

    /// Some rank saw a particle passing through another or a wall: the deepest contact of the
    /// ranks hosted here (under MPI the failing process names it; the others report the step).
    fn penetration_trouble(&self) -> NumericalError {
        let errs: Vec<NumericalError> = self
            .ranks
            .iter()
            .filter(|r| r.deep > 0.0)
            .map(|r| {
                r.store
                    .penetration(&self.phys, &self.frames, self.step, self.time)
            })
            .collect();
        let depth = |e: &NumericalError| match &e.kind {
            crate::dem::system::TroubleKind::Penetration { overlap_over_d, .. } => *overlap_over_d,
            _ => f64::NEG_INFINITY,
        };
        errs.into_iter()
            .max_by(|a, b| depth(a).total_cmp(&depth(b)))
            .unwrap_or(NumericalError {
                step: self.step,
                time: self.time,
                kind: crate::dem::system::TroubleKind::Penetration {
                    overlap_over_d: f64::NAN,
                    with: "a particle or wall on another process".into(),
                },
                particles: Vec::new(),
            })
    }

    /// The global kinetic energy is over its bound: name the particles carrying the most
    /// (of the ranks hosted here).
    fn energy_trouble(&self, ke: f64, mass: f64) -> NumericalError {
        NumericalError {
            step: self.step,
            time: self.time,
            kind: crate::dem::system::TroubleKind::Energy {
                kinetic: ke,
                bound: self.phys.energy_per_mass * mass,
            },
            particles: most_energetic(&self.stores()),
        }
    }

    /// The ranks' reports of a failed check, merged (NaN before runaway).
    fn trouble(&self, limit: f64, vmax2: f64) -> NumericalError {
        let errs: Vec<NumericalError> = self
            .ranks
            .iter()
            .filter(|r| r.vmax2.is_nan() || r.vmax2 > limit * limit)
            .map(|r| r.store.trouble(self.step, self.time, r.vmax2, limit))
            .collect();
        if errs.is_empty() {
            // The failing rank is in another process (MPI): it names the particles; here
            // only the global figure is known (NaN was mapped to infinity by the reduction).
            return NumericalError {
                step: self.step,
                time: self.time,
                kind: crate::dem::system::TroubleKind::Runaway {
                    speed: vmax2.sqrt(),
                    limit,
                },
                particles: Vec::new(),
            };
        }
        let nan = errs
            .iter()
            .any(|e| e.kind == crate::dem::system::TroubleKind::NotFinite);
        let mut out = errs
            .iter()
            .find(|e| (e.kind == crate::dem::system::TroubleKind::NotFinite) == nan)
            .cloned()
            .expect("a failing rank");
        out.particles = errs
            .iter()
            .filter(|e| (e.kind == crate::dem::system::TroubleKind::NotFinite) == nan)
            .flat_map(|e| e.particles.iter().copied())
            .take(16)
            .collect();
        out
    }

    fn exchange(&mut self) {
        let out: Vec<Vec<Envelope>> = self
            .ranks
            .iter_mut()
            .map(|r| {
                r.work.bytes += r.outbox.iter().map(|e| e.bytes.len() as u64).sum::<u64>();
                r.work.messages += r.outbox.len() as u64;
                std::mem::take(&mut r.outbox)
            })
            .collect();
        let inbox = self.transport.exchange(out);
        for (r, i) in self.ranks.iter_mut().zip(inbox) {
            r.work.bytes += i.iter().map(|e| e.bytes.len() as u64).sum::<u64>();
            r.work.messages += i.len() as u64;
            r.inbox = i;
        }
    }

    /// Migration and ghost exchange of a rebuild (the lists are built in `final_phase`).
    /// Returns the particles that changed rank.
    fn rebuild_phases(&mut self) -> u64 {
        let lb = self.lb_pending;
        let clock = self.clock;
        let decomp = &self.decomp;
        let removal = self.phys.removal_box();
        self.crew.each(&mut self.ranks, clock, |r, lap| {
            r.outbox.clear();
            // Particles that left the scene (out of the silo, through a gap) are dropped
            // with their history before anything is migrated or binned.
            r.detach();
            r.remove_outside(removal);
            r.pack_migrants(decomp);
            let t = lap.lap();
            if lb {
                r.lb_migration_s += t;
            } else {
                r.work.stages.exchange += t;
            }
        });
        self.exchange();
        let phys = &self.phys;
        let decomp = &self.decomp;
        let refresh = order::refresh_at(self.step);
        self.crew.each(&mut self.ranks, clock, |r, lap| {
            r.unpack_migrants(phys, refresh);
            let t = lap.lap();
            r.pack_ghosts(decomp);
            let t2 = lap.lap();
            if lb {
                r.lb_migration_s += t;
                r.lb_rebuild_s += t2;
                r.lb_migrants += r.migrated + r.received;
            } else {
                r.work.stages.exchange += t + t2;
                r.work.migrants += r.migrated + r.received;
            }
        });
        self.exchange();
        self.rebuilds += 1;
        self.last_build = self.step;
        self.wall_travel = 0.0;
        self.dirty = false;
        let removed: Vec<f64> = self.ranks.iter().map(|r| r.removed as f64).collect();
        self.removed = self.transport.sum(&removed) as u64;
        let mass: Vec<f64> = self.ranks.iter().map(|r| r.removed_mass).collect();
        self.removed_mass = self.transport.sum(&mass);
        if self.distributed() {
            // (Exact: particle counts are far below 2^53.)
            let m: Vec<f64> = self.ranks.iter().map(|r| r.migrated as f64).collect();
            return self.transport.sum(&m) as u64;
        }
        self.ranks.iter().map(|r| r.migrated).sum()
    }

    /// Ghost unpack (and list build after a rebuild), forces, and the closing kick.
    fn final_phase(&mut self, built: bool, kick: bool, drift: bool) {
        let lb = std::mem::take(&mut self.lb_pending) && built;
        let clock = self.clock;
        let (phys, ngrid, frames, decomp) =
            (&self.phys, &self.ngrid, &self.frames[..], &self.decomp);
        self.crew.each(&mut self.ranks, clock, |r, lap| {
            if built {
                r.unpack_ghosts(decomp.periodic.is_some());
                r.build(phys, ngrid, frames);
                r.request_needed();
                let t = lap.lap();
                if lb {
                    r.lb_rebuild_s += t;
                    r.lb_rebuilt = r.store.p.len() as u64;
                } else {
                    r.work.stages.neighbour += t;
                    r.work.binned = r.store.p.len() as u64;
                    r.work.listed = r.store.contacts.pairs.len() as u64;
                    r.work.build_checks = r.build.pair_checks;
                }
            }
            if !built {
                r.unpack_kinematics();
                r.work.stages.exchange += lap.lap();
            }
            r.forces_kick(phys, frames, kick, drift);
            r.work.stages.forces += lap.lap();
            r.work.cpu_s = r.work.stages.total();
            r.work.owned = r.store.p.n_owned;
            r.work.ghosts = r.store.p.n_ghost();
            r.work.pair_checks = r.forces.pairs_checked;
            r.work.contacts = r.forces.contacts;
            r.work.wall_contacts = r.forces.wall_contacts;
            let walls = &r.store.contacts.wall_start;
            r.work.wall_checks = walls.get(r.store.p.n_owned).map_or(0, |&w| w as u64);
            r.work.cells = decomp.cells_per_rank[r.id as usize];
            r.work.peers = decomp.peers[r.id as usize];
        });
        if built {
            // The ghost requests; applied at the next step's kinematics packing.
            self.exchange();
        }
    }

    /// The owned particles of every hosted rank, one store per rank (rank order).
    pub fn stores(&self) -> Vec<&Particles> {
        self.between_steps();
        self.ranks.iter().map(|r| &r.store.p).collect()
    }

    /// Every particle's state, sorted by id (a gather; for output and tests).
    pub fn gather_states(&self) -> Vec<ParticleState> {
        self.between_steps();
        // Sorting small (id, rank, slot) keys and building each state once in that order is
        // several times cheaper than sorting the states themselves, which at a million
        // particles are 100 MB moved around at every sample. Ids are unique, so the order is
        // the same as the stable sort by id.
        let mut keys: Vec<(u64, u32, u32)> = self
            .ranks
            .iter()
            .enumerate()
            .flat_map(|(k, r)| {
                let p = &r.store.p;
                (0..p.n_owned).map(move |i| (p.id[i], k as u32, i as u32))
            })
            .collect();
        keys.sort_unstable();
        keys.iter()
            .map(|&(_, k, i)| self.ranks[k as usize].store.p.state(i as usize))
            .collect()
    }

    /// Whether some ranks live in other processes (MPI): then anything global about the
    /// particles must go through the transport.
    pub fn distributed(&self) -> bool {
        self.transport.hosted().len() < self.transport.size()
    }

    /// Every rank's owned particle states, indexed by rank, on every process. Collective
    /// under MPI (an allgather of the encoded states); in process a plain copy.
    pub fn gather_rank_states(&mut self) -> Vec<Vec<ParticleState>> {
        let own = |r: &Rank| -> Vec<ParticleState> {
            (0..r.store.p.n_owned).map(|i| r.store.p.state(i)).collect()
        };
        if !self.distributed() {
            return self.ranks.iter().map(own).collect();
        }
        let local: Vec<Vec<u8>> = self
            .ranks
            .iter()
            .map(|r| {
                let mut w = wire::Writer::with_count_slot();
                for s in own(r) {
                    w.state(&s);
                }
                w.set_count(r.store.p.n_owned as u32);
                w.buf
            })
            .collect();
        self.transport
            .allgather(local)
            .iter()
            .map(|buf| {
                let mut rd = Reader::new(buf);
                (0..rd.u32()).map(|_| rd.state()).collect()
            })
            .collect()
    }

    /// Every particle's state over all ranks, sorted by id, on every process (collective
    /// under MPI; `gather_states` when every rank is hosted here).
    pub fn all_states(&mut self) -> Vec<ParticleState> {
        self.between_steps();
        if !self.distributed() {
            return self.gather_states();
        }
        let mut all: Vec<ParticleState> = self.gather_rank_states().into_iter().flatten().collect();
        all.sort_by_key(|s| s.id);
        all
    }

    /// The contact history of particle `id` (None if no hosted rank owns it).
    pub fn history_of(&self, id: u64) -> Option<ParticleHistory> {
        for r in &self.ranks {
            let p = &r.store.p;
            if let Some(i) = (0..p.n_owned).find(|&i| p.id[i] == id) {
                return Some(r.store.contacts.export_history(p).row(i));
            }
        }
        None
    }

    /// The rank owning particle `id`.
    pub fn rank_of(&self, id: u64) -> Option<u32> {
        self.ranks
            .iter()
            .find(|r| r.store.p.id[..r.store.p.n_owned].contains(&id))
            .map(|r| r.id)
    }

    /// Kinetic energy summed in particle-id order, so it does not depend on the decomposition
    /// (collective under MPI: the per-particle energies are gathered, then summed in id order).
    pub fn kinetic_energy(&mut self) -> f64 {
        let mut e: Vec<(u64, f64)> = Vec::with_capacity(self.n_total);
        for r in &self.ranks {
            let p = &r.store.p;
            for i in 0..p.n_owned {
                e.push((
                    p.id[i],
                    0.5 * p.mass[i] * p.vel[i].norm_squared()
                        + 0.5 * p.inertia(i) * p.omega[i].norm_squared(),
                ));
            }
        }
        if self.distributed() {
            let mut w = wire::Writer::with_count_slot();
            for (id, x) in &e {
                w.u64(*id);
                w.f64(*x);
            }
            w.set_count(e.len() as u32);
            e.clear();
            // All of this process's energies in its first buffer, empty lists in the others.
            let mut local = vec![0u32.to_le_bytes().to_vec(); self.ranks.len()];
            local[0] = w.buf;
            for buf in self.transport.allgather(local) {
                let mut rd = Reader::new(&buf);
                for _ in 0..rd.u32() {
                    e.push((rd.u64(), rd.f64()));
                }
            }
        }
        e.sort_unstable_by_key(|x| x.0);
        e.iter().map(|x| x.1).sum()
    }

    /// Touching particle pairs, each counted once.
    pub fn contacts(&mut self) -> u64 {
        let v: Vec<f64> = self.ranks.iter().map(|r| r.own_contacts() as f64).collect();
        self.transport.sum(&v) as u64
    }

    /// Bytes held by particle arrays and neighbour lists over all ranks.
    pub fn bytes(&self) -> usize {
        self.ranks
            .iter()
            .map(|r| r.store.p.bytes() + r.store.contacts.bytes())
            .sum()
    }
}
