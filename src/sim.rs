//! Running one scene: insertion schedule, the step loop on R virtual ranks (`domain`), the
//! balancing calls (`balance`), sampling, progress, VTU frames (plus a .vti of the background
//! grid's ranks and weights) and the run summary (`dembal sim`). The physics is in `dem`; this
//! file only drives it, and owns the work accounting: the modelled parallel time is the sum
//! over steps of the slowest rank's thread CPU time plus the balancing time.
//!
//! The same driver runs one rank per process under MPI (`run_with` and an `MpiTransport`):
//! every process runs the whole loop on its own rank, and whatever is global (insertion's
//! occupied positions, per-rank work figures, kinetic energy, digest, metrics, VTU frames) is
//! gathered through the transport, so every process computes the same summary and rank 0
//! writes it. The per-rank figures are then wall-clock seconds (see `Transport::wall_clocks`).

pub use crate::balance::LbEvent;
use crate::balance::{imbalance, rank_loads, Balancer};
use crate::cases::{self, Metrics};
use crate::config::Scene;
use crate::dem::insertion::InsertionPlan;
use crate::dem::neighbour::{CellGrid, HistoryRows};
use crate::dem::{NumericalError, ParticleState, Particles, Store, V3};
use crate::domain::{Decomposition, Domain, InProcess, Transport};
use crate::output::vtk::VtuSeries;
use crate::util::atomic_write;
use crate::util::{peak_memory_bytes, steps_in, Digest};
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use std::io::IsTerminal;
use std::path::Path;
use std::time::Instant;

/// One sampled step of the time series. Load figures cover the interval since the previous
/// sample: per-rank thread CPU seconds summed over its steps (balancing rebuilds excluded).
#[derive(Clone, Debug, Serialize)]
pub struct StepRecord {
    pub step: u64,
    pub time: f64,
    pub particles: usize,
    pub kinetic_energy: f64,
    /// Touching particle pairs, each counted once whatever the decomposition.
    pub contacts: u64,
    pub rebuilds: u64,
    pub wall_s: f64,
    pub load_max_s: f64,
    pub load_mean_s: f64,
    pub load_min_s: f64,
    /// Step-synchronous imbalance of the interval: the sum over its steps of the slowest
    /// rank over the sum of the mean rank (what the modelled time pays for imbalance).
    pub load_imbalance: f64,
    /// Per-rank summed cell weights (the balancer's model) at this step.
    pub weight_max: f64,
    pub weight_mean: f64,
    pub weight_min: f64,
    pub weight_imbalance: f64,
    /// Ghost particles summed over ranks at this step.
    pub ghosts: usize,
    /// Modelled parallel time so far (see `RunSummary::modelled_parallel_s`).
    pub modelled_s: f64,
    pub lb_count: usize,
    /// Particles removed so far for leaving the scene.
    pub removed_particles: u64,
    /// The case's own figures at this step (`cases::case_metrics`: silo discharged mass,
    /// drum repose angle and flowing layer, V-blender Lacey index, packing bed figures),
    /// from every particle in id order, so they do not depend on the decomposition.
    pub metrics: Metrics,
}

/// The run summary printed by `dembal sim --json`.
#[derive(Clone, Debug, Serialize)]
pub struct RunSummary {
    pub scene: String,
    pub particles: usize,
    pub steps: u64,
    pub dt: f64,
    pub simulated_time: f64,
    pub wall_s: f64,
    pub particle_steps_per_s: f64,
    pub peak_memory_bytes: u64,
    /// Bytes held by particle arrays plus neighbour lists and history, per particle (ghost
    /// copies included).
    pub bytes_per_particle: f64,
    /// Hash of the particle states (decomposition-independent: the same for every rank count,
    /// partitioner, weight and scheme).
    pub state_digest: String,
    pub rebuilds: u64,
    pub rayleigh_time_s: f64,
    pub hertz_time_s: f64,
    pub dt_over_rayleigh: f64,
    pub ranks: usize,
    pub partitioner: String,
    /// Sum over steps of the slowest rank's thread CPU time, plus the balancing time.
    pub modelled_parallel_s: f64,
    pub modelled_parallel_note: String,
    /// Thread CPU seconds of all ranks' work (steps and balancing rebuilds), summed.
    pub rank_cpu_s: f64,
    pub lb_count: usize,
    /// Balancing time: partition (serial wall time) + slowest rank's migration + slowest
    /// rank's rebuild, summed over events.
    pub lb_time_s: f64,
    /// Time-weighted mean imbalance: sum over steps of the slowest rank over sum over steps
    /// of the mean rank (CPU time).
    pub imbalance_mean: f64,
    /// Largest `StepRecord::load_imbalance` of a sampling interval.
    pub imbalance_max: f64,
    /// Ghost particles summed over ranks, averaged over steps.
    pub ghosts_mean: f64,
    /// Particles moved between ranks by balancing events.
    pub migrated_particles: u64,
    /// Particles removed for leaving the scene (outside the domain box grown by one cutoff).
    pub removed_particles: u64,
    /// The three parts of `lb_time_s`, summed over events.
    pub lb_partition_s: f64,
    pub lb_migration_s: f64,
    pub lb_rebuild_s: f64,
    /// `in-process` (virtual ranks) or `mpi` (one process per rank).
    pub transport: String,
    /// Wall time of the step loop (the slowest process under MPI): the measured counterpart
    /// of `modelled_parallel_s`.
    pub measured_wall_s: f64,
    /// Wall seconds spent inside transport calls (communication and waiting at collectives),
    /// the slowest and the mean rank; zero in process.
    pub comm_wait_max_s: f64,
    pub comm_wait_mean_s: f64,
    pub metrics: Metrics,
}

pub const MODELLED_NOTE: &str =
    "modelled from per-rank thread CPU time: sum over steps of the slowest rank plus balancing time";
pub const MPI_NOTE: &str =
    "measured under MPI from per-rank wall clocks: sum over steps of the slowest rank's compute (communication wait excluded) plus balancing time";

#[derive(Debug)]
pub enum SimError {
    Numerical(NumericalError),
    Insertion(String),
    Io(std::io::Error),
    Partition(partitioners::PartitionError),
    /// The run cannot start as asked (e.g. the transport's rank count is not `balance.ranks`).
    Setup(String),
}

impl std::fmt::Display for SimError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SimError::Numerical(e) => write!(f, "numerical trouble: {e}"),
            SimError::Insertion(e) => write!(f, "insertion failed: {e}"),
            SimError::Io(e) => write!(f, "output failed: {e}"),
            SimError::Partition(e) => write!(f, "partitioning failed: {e}"),
            SimError::Setup(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for SimError {}

/// Progress on stderr: an indicatif bar on a terminal, plain log lines otherwise.
pub struct Progress {
    bar: Option<ProgressBar>,
    plain: bool,
    last_log: Instant,
    label: String,
}

impl Progress {
    pub fn new(label: &str, total_steps: u64, quiet: bool) -> Self {
        let tty = std::io::stderr().is_terminal();
        let bar = (!quiet && tty).then(|| {
            let b = ProgressBar::new(total_steps);
            b.set_style(
                ProgressStyle::with_template(
                    "{prefix} [{elapsed_precise}] {wide_bar} {pos}/{len} steps {msg} (eta {eta})",
                )
                .expect("valid template"),
            );
            b.set_prefix(label.to_string());
            b
        });
        Progress {
            bar,
            plain: !quiet && !tty,
            last_log: Instant::now(),
            label: label.to_string(),
        }
    }
    pub fn update(&mut self, step: u64, total: u64, time: f64, particles: usize) {
        if let Some(b) = &self.bar {
            b.set_position(step);
            b.set_message(format!("t = {time:.4} s, {particles} particles"));
        } else if self.plain && (self.last_log.elapsed().as_secs_f64() > 10.0 || step == total) {
            self.last_log = Instant::now();
            eprintln!(
                "[{}] step {step}/{total}, t = {time:.5} s, {particles} particles",
                self.label
            );
        }
    }
    pub fn finish(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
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

/// Pending insertion batches, in the order they fire.
pub struct Inserter {
    plans: Vec<(InsertionPlan, usize, usize)>, // plan, next batch, inserted so far
    next_id: u64,
    pub inserted: usize,
}

impl Inserter {
    pub fn new(scene: &Scene) -> Self {
        let next_id = scene.particles.iter().map(|p| p.id + 1).max().unwrap_or(0);
        Inserter {
            plans: scene.insertion.iter().map(|p| (p.clone(), 0, 0)).collect(),
            next_id,
            inserted: 0,
        }
    }

    /// Whether any batch is due at `step`: cheap, so the (many) steps where nothing is
    /// inserted skip gathering the occupied positions.
    pub fn is_due(&self, step: u64, dt: f64) -> bool {
        self.plans.iter().any(|(plan, next, done)| {
            *done < plan.count
                && *next < plan.batches() + 1000
                && crate::util::steps_in(plan.batch_time(*next), dt) <= step
        })
    }

    /// The particles due at `step` (batch times are rounded up to whole steps).
    pub fn due(
        &mut self,
        step: u64,
        dt: f64,
        materials: &[crate::dem::material::Material],
        occupied: &[(V3, f64)],
    ) -> Result<Vec<ParticleState>, String> {
        let mut out = Vec::new();
        let mut occ: Vec<(V3, f64)> = occupied.to_vec();
        for (plan, next, done) in &mut self.plans {
            while *done < plan.count && *next < plan.batches() + 1000 {
                let at = crate::util::steps_in(plan.batch_time(*next), dt);
                if at > step {
                    break;
                }
                let want = plan.per_batch.min(plan.count - *done);
                let placed = plan.place(*next, want, &occ)?;
                *next += 1;
                let rho = materials[plan.material as usize].density;
                for pl in placed {
                    let mass = rho * 4.0 / 3.0 * std::f64::consts::PI * pl.radius.powi(3);
                    occ.push((pl.pos, pl.radius));
                    out.push(ParticleState {
                        id: self.next_id,
                        pos: pl.pos,
                        vel: plan.velocity,
                        omega: V3::zeros(),
                        radius: pl.radius,
                        mass,
                        material: plan.material,
                    });
                    self.next_id += 1;
                    *done += 1;
                }
            }
        }
        self.inserted += out.len();
        Ok(out)
    }
}

/// Options of one `dembal sim` run.
#[derive(Clone, Debug, Default)]
pub struct SimOptions {
    pub quiet: bool,
    /// Overrides the scene's `output.vtu`.
    pub vtu: Option<bool>,
    /// Simulated times at which to draw the particles coloured by owning rank (PNG in
    /// `output.dir`, `<scene>_ranks_<time>s.png`), like the paper's figures 7, 9 and 11.
    pub rank_pictures: Vec<f64>,
}

pub struct SimOutcome {
    pub summary: RunSummary,
    pub steps: Vec<StepRecord>,
    pub lb_events: Vec<LbEvent>,
}

/// Threads the virtual ranks run on: `DEMBAL_THREADS` if set, else 1. Only wall-clock speed
/// depends on it; every rank's work is measured on its own thread's CPU clock. One is the
/// default because the ranks meet at a barrier a few times per step: on the shared 2-core
/// machine, packing-10k on 8 ranks took 2.8 s wall on one thread and 8.9 s on two (load 6).
pub fn rank_threads() -> usize {
    std::env::var("DEMBAL_THREADS")
        .ok()
        .and_then(|v| v.parse::<usize>().ok())
        .unwrap_or(1)
        .max(1)
}

/// What one step did, for tests and drivers.
#[derive(Clone, Copy, Debug, Default)]
pub struct StepOutcome {
    pub rebuilt: bool,
    pub balanced: bool,
    pub migrated: u64,
}

/// A scene on R virtual ranks (or, with another transport, this process's ranks of R): the
/// domain, the balancer, the insertion schedule and the work accounting. `run` drives it to
/// the end; tests step it and compare states.
pub struct Simulation<'a, T: Transport = InProcess> {
    pub scene: &'a Scene,
    pub dom: Domain<T>,
    pub balancer: Balancer,
    inserter: Inserter,
    pub lb_events: Vec<LbEvent>,
    pub particle_steps: u64,
    /// Sum over steps of the slowest rank, of the mean rank, and of all ranks (CPU seconds).
    pub slowest_s: f64,
    mean_s: f64,
    pub rank_cpu_s: f64,
    ghosts_sum: f64,
    interval_cpu: Vec<f64>,
    interval_slowest: f64,
    interval_mean: f64,
    imbalance_max: f64,
    pub lb_time_s: f64,
    migrated_lb: u64,
}

impl<'a> Simulation<'a> {
    pub fn new(scene: &'a Scene) -> Result<Self, SimError> {
        Self::with_threads(scene, rank_threads())
    }

    pub fn with_threads(scene: &'a Scene, threads: usize) -> Result<Self, SimError> {
        Self::with_transport(scene, InProcess::new(scene.balance.ranks), threads)
    }
}

/// Per-rank figures of one step, gathered to every process: compute seconds, ghosts,
/// balancing migration and rebuild seconds, partition seconds.
type RankRow = [f64; 5];

impl<'a, T: Transport> Simulation<'a, T> {
    /// The scene on `transport`, whose rank count must be `balance.ranks`.
    pub fn with_transport(
        scene: &'a Scene,
        transport: T,
        threads: usize,
    ) -> Result<Self, SimError> {
        let b = &scene.balance;
        if transport.size() != b.ranks {
            return Err(SimError::Setup(format!(
                "balance.ranks = {} but the transport has {} ranks",
                b.ranks,
                transport.size()
            )));
        }
        let phys = &scene.phys;
        let grid = CellGrid::new(phys.bounds.0, phys.bounds.1, b.cell_size);
        let balancer = Balancer::new(
            b.scheme,
            b.weights,
            &b.partitioner,
            b.ranks,
            grid.dims,
            [grid.origin.x, grid.origin.y, grid.origin.z],
            grid.size,
            phys.dt,
        )
        .map_err(SimError::Partition)?;
        let (owner, _) = balancer.initial().map_err(SimError::Partition)?;
        let decomp = Decomposition::new(grid, b.ranks, owner);
        let mut dom = Domain::new(phys.clone(), decomp, transport, threads);
        dom.insert(&scene.particles);
        let mut sim = Simulation {
            scene,
            dom,
            balancer,
            inserter: Inserter::new(scene),
            lb_events: Vec::new(),
            particle_steps: 0,
            slowest_s: 0.0,
            mean_s: 0.0,
            rank_cpu_s: 0.0,
            ghosts_sum: 0.0,
            interval_cpu: vec![0.0; b.ranks],
            interval_slowest: 0.0,
            interval_mean: 0.0,
            imbalance_max: 1.0,
            lb_time_s: 0.0,
            migrated_lb: 0,
        };
        sim.insert_due(0)?;
        sim.dom.prime();
        Ok(sim)
    }

    fn insert_due(&mut self, step: u64) -> Result<(), SimError> {
        let dt = self.scene.phys.dt;
        if !self.inserter.is_due(step, dt) {
            return Ok(());
        }
        let occ: Vec<(V3, f64)> = self
            .dom
            .all_states()
            .iter()
            .map(|s| (s.pos, s.radius))
            .collect();
        let new = self
            .inserter
            .due(step, dt, &self.scene.materials, &occ)
            .map_err(SimError::Insertion)?;
        self.dom.insert(&new);
        Ok(())
    }

    /// Modelled parallel time so far: slowest rank per step plus balancing.
    pub fn modelled_s(&self) -> f64 {
        self.slowest_s + self.lb_time_s
    }

    /// One time step (insertion, balancing if due, the physics).
    pub fn step(&mut self) -> Result<StepOutcome, SimError> {
        let step = self.dom.step + 1;
        self.insert_due(step)?;
        self.particle_steps += self.dom.n_particles() as u64;
        self.dom.begin_step();
        let mut event = None;
        let mut partition_s = 0.0;
        if let Some(due) = self.balancer.due(step) {
            let counts = self.dom.cell_counts();
            let t0 = Instant::now();
            let ranks = self.balancer.ranks;
            let weights = self.balancer.weights.cells(&counts);
            let loads = rank_loads(&self.dom.decomp.owner, &weights, ranks);
            if let Some(reason) = self.balancer.decide(due, &loads) {
                let (owner, _info) = self
                    .balancer
                    .partition(&weights, Some(&self.dom.decomp.owner))
                    .map_err(SimError::Partition)?;
                let after = rank_loads(&owner, &weights, ranks);
                let moved_cells = self.dom.decomp.moved_cells(&owner);
                self.dom.repartition(owner);
                partition_s = t0.elapsed().as_secs_f64();
                let (max, min) = (
                    loads.iter().copied().fold(0.0, f64::max),
                    loads.iter().copied().fold(f64::INFINITY, f64::min),
                );
                let avg = loads.iter().sum::<f64>() / ranks as f64;
                event = Some(LbEvent {
                    step,
                    time: self.dom.time,
                    reason: reason.to_string(),
                    imbalance_before: imbalance(&loads),
                    imbalance_after: imbalance(&after),
                    spread_before: if avg > 0.0 { (max - min) / avg } else { 0.0 },
                    migrated_particles: 0,
                    moved_cells,
                    partition_s,
                    migration_s: 0.0,
                    rebuild_s: 0.0,
                });
            }
        }
        let info = self.dom.end_step().map_err(SimError::Numerical)?;
        let rows = self.rank_rows(partition_s);
        let mut max = 0.0f64;
        let mut sum = 0.0;
        let mut ghosts = 0.0;
        for (k, row) in rows.iter().enumerate() {
            max = max.max(row[0]);
            sum += row[0];
            ghosts += row[1];
            self.interval_cpu[k] += row[0];
            self.rank_cpu_s += row[2] + row[3];
        }
        let n = rows.len() as f64;
        self.slowest_s += max;
        self.mean_s += sum / n;
        self.interval_slowest += max;
        self.interval_mean += sum / n;
        self.rank_cpu_s += sum;
        self.ghosts_sum += ghosts;
        if let Some(mut ev) = event.take() {
            ev.migrated_particles = info.migrated;
            // Every process partitioned (the same map): the slowest one is the event's cost.
            ev.partition_s = rows.iter().map(|r| r[4]).fold(0.0, f64::max);
            ev.migration_s = rows.iter().map(|r| r[2]).fold(0.0, f64::max);
            ev.rebuild_s = rows.iter().map(|r| r[3]).fold(0.0, f64::max);
            self.lb_time_s += ev.partition_s + ev.migration_s + ev.rebuild_s;
            self.migrated_lb += ev.migrated_particles;
            self.lb_events.push(ev);
            return Ok(StepOutcome {
                rebuilt: info.rebuilt,
                balanced: true,
                migrated: info.migrated,
            });
        }
        Ok(StepOutcome {
            rebuilt: info.rebuilt,
            balanced: false,
            migrated: info.migrated,
        })
    }

    /// This step's figures of every rank, in rank order (one allgather under MPI).
    fn rank_rows(&mut self, partition_s: f64) -> Vec<RankRow> {
        let row = |r: &crate::domain::Rank| -> RankRow {
            [
                r.work.cpu_s,
                r.work.ghosts as f64,
                r.lb_migration_s,
                r.lb_rebuild_s,
                partition_s,
            ]
        };
        if !self.dom.distributed() {
            return self.dom.ranks.iter().map(row).collect();
        }
        let local: Vec<Vec<u8>> = self
            .dom
            .ranks
            .iter()
            .map(|r| row(r).iter().flat_map(|x| x.to_le_bytes()).collect())
            .collect();
        self.dom
            .transport
            .allgather(local)
            .iter()
            .map(|b| {
                let mut out = [0.0; 5];
                for (x, c) in out.iter_mut().zip(b.chunks_exact(8)) {
                    *x = f64::from_le_bytes(c.try_into().expect("8 bytes"));
                }
                out
            })
            .collect()
    }

    /// Per-rank summed cell weights now.
    fn weight_loads(&mut self) -> (Vec<f64>, Vec<f64>) {
        let counts = self.dom.cell_counts();
        let weights = self.balancer.weights.cells(&counts);
        let loads = rank_loads(&self.dom.decomp.owner, &weights, self.balancer.ranks);
        (weights, loads)
    }

    /// A sample of the time series; resets the interval load counters.
    pub fn record(&mut self, wall_s: f64) -> StepRecord {
        let (_, loads) = self.weight_loads();
        let iv = std::mem::replace(&mut self.interval_cpu, vec![0.0; self.balancer.ranks]);
        let (slowest, mean) = (
            std::mem::take(&mut self.interval_slowest),
            std::mem::take(&mut self.interval_mean),
        );
        let load_imbalance = if mean > 0.0 { slowest / mean } else { 1.0 };
        self.imbalance_max = self.imbalance_max.max(load_imbalance);
        let n = iv.len() as f64;
        let ghosts: Vec<f64> = self
            .dom
            .ranks
            .iter()
            .map(|r| r.store.p.n_ghost() as f64)
            .collect();
        let ghosts = self.dom.transport.sum(&ghosts) as usize;
        let metrics = self.case_metrics();
        StepRecord {
            step: self.dom.step,
            time: self.dom.time,
            particles: self.dom.n_particles(),
            kinetic_energy: self.dom.kinetic_energy(),
            contacts: self.dom.contacts(),
            rebuilds: self.dom.rebuilds,
            wall_s,
            load_max_s: iv.iter().copied().fold(0.0, f64::max),
            load_mean_s: iv.iter().sum::<f64>() / n,
            load_min_s: iv.iter().copied().fold(f64::INFINITY, f64::min),
            load_imbalance,
            weight_max: loads.iter().copied().fold(0.0, f64::max),
            weight_mean: loads.iter().sum::<f64>() / n,
            weight_min: loads.iter().copied().fold(f64::INFINITY, f64::min),
            weight_imbalance: imbalance(&loads),
            ghosts,
            modelled_s: self.modelled_s(),
            lb_count: self.lb_events.len(),
            removed_particles: self.dom.removed(),
            metrics,
        }
    }

    /// The case's figures of the current state (collective under MPI).
    fn case_metrics(&mut self) -> Metrics {
        if self.scene.case == crate::cases::CaseKind::Generic {
            return Metrics::new();
        }
        let mut p = crate::dem::Particles::default();
        for s in self.dom.all_states() {
            p.push_owned(&s);
        }
        let phys = &self.scene.phys;
        cases::case_metrics(
            self.scene.case,
            &p,
            &phys.walls,
            phys.bounds,
            self.dom.removed_mass(),
        )
    }

    /// Hash of every particle's state (see `state_digest`); collective under MPI.
    pub fn digest(&mut self) -> String {
        if self.dom.distributed() {
            return states_digest(&self.dom.all_states());
        }
        state_digest(&self.dom.stores())
    }

    /// Final metrics, computed on one store holding every particle in id order (so they do
    /// not depend on the decomposition either; collective under MPI).
    pub fn metrics(&mut self) -> Metrics {
        let phys = &self.scene.phys;
        let mut store = Store::default();
        for s in self.dom.all_states() {
            store.p.push_owned(&s);
        }
        let ngrid = phys.neighbour_grid();
        let n = store.p.n_owned;
        let hist = store.sort_owned(&ngrid, HistoryRows::empty(n));
        let frames = phys.frames(self.dom.time);
        store.build(phys, &ngrid, &frames, &hist);
        cases::metrics(
            self.scene.case,
            &store,
            &phys.walls,
            &frames,
            phys.bounds,
            self.dom.removed_mass(),
        )
    }

    /// The run summary; `loop_wall` is this process's wall time of the step loop. Collective
    /// under MPI (every process gets the same figures but its own `wall_s`).
    /// `records` is the run's time series: figures of the whole run (a silo's steady flow
    /// rate, a drum's steady-state angle) come from its samples.
    pub fn summary(&mut self, wall: f64, loop_wall: f64, records: &[StepRecord]) -> RunSummary {
        let scene = self.scene;
        let n = self.dom.n_particles();
        let steps = self.dom.step;
        let hosted = self.dom.ranks.len();
        let bytes: Vec<f64> = self
            .dom
            .ranks
            .iter()
            .map(|r| (r.store.p.bytes() + r.store.contacts.bytes()) as f64)
            .collect();
        let bytes = self.dom.transport.sum(&bytes);
        let measured_wall_s = self.dom.transport.max(&vec![loop_wall; hosted]);
        // This process's wait, booked on its first rank (one rank per process under MPI).
        let mut wait = vec![0.0; hosted];
        wait[0] = self.dom.transport.wait_s();
        let comm_wait_max_s = self.dom.transport.max(&wait);
        let comm_wait_mean_s = self.dom.transport.sum(&wait) / self.balancer.ranks as f64;
        let state_digest = self.digest();
        let mut metrics = self.metrics();
        let series: Vec<(f64, &Metrics)> = records.iter().map(|r| (r.time, &r.metrics)).collect();
        metrics.extend(cases::series_summary(scene.case, &series, scene.end_time));
        let mpi = self.dom.transport.wall_clocks();
        RunSummary {
            scene: scene.name.clone(),
            particles: n,
            steps,
            dt: scene.phys.dt,
            simulated_time: self.dom.time,
            wall_s: wall,
            particle_steps_per_s: self.particle_steps as f64 / wall.max(1e-12),
            peak_memory_bytes: peak_memory_bytes(),
            bytes_per_particle: bytes / n.max(1) as f64,
            state_digest,
            rebuilds: self.dom.rebuilds,
            rayleigh_time_s: scene.limits.rayleigh_s,
            hertz_time_s: scene.limits.hertz_s,
            dt_over_rayleigh: scene.phys.dt / scene.limits.rayleigh_s,
            ranks: self.balancer.ranks,
            partitioner: self.balancer.partitioner_name().to_string(),
            modelled_parallel_s: self.modelled_s(),
            modelled_parallel_note: if mpi { MPI_NOTE } else { MODELLED_NOTE }.to_string(),
            rank_cpu_s: self.rank_cpu_s,
            lb_count: self.lb_events.len(),
            lb_time_s: self.lb_time_s,
            imbalance_mean: if self.mean_s > 0.0 {
                self.slowest_s / self.mean_s
            } else {
                1.0
            },
            imbalance_max: self.imbalance_max,
            ghosts_mean: self.ghosts_sum / steps.max(1) as f64,
            migrated_particles: self.migrated_lb,
            removed_particles: self.dom.removed(),
            lb_partition_s: self
                .lb_events
                .iter()
                .map(|e| e.partition_s)
                .fold(0.0, |a, b| a + b),
            lb_migration_s: self
                .lb_events
                .iter()
                .map(|e| e.migration_s)
                .fold(0.0, |a, b| a + b),
            lb_rebuild_s: self
                .lb_events
                .iter()
                .map(|e| e.rebuild_s)
                .fold(0.0, |a, b| a + b),
            transport: if mpi { "mpi" } else { "in-process" }.to_string(),
            measured_wall_s,
            comm_wait_max_s,
            comm_wait_mean_s,
            metrics,
        }
    }

    /// Writes a VTU frame of the particles and the background grid of the current
    /// decomposition: a .vti ImageData file with CellData "rank", "weight" and "particles",
    /// for ParaView's subdomain pictures. Collective under MPI (the states are gathered); only
    /// the process holding the series (rank 0) writes.
    /// Draws every particle coloured by its owning rank, projected along the domain's
    /// shortest extent (the drum's axis, the silo's thickness, the V-blender's depth).
    /// Collective under MPI; only `root` draws.
    fn rank_picture(&mut self, path: &Path, root: bool) -> std::io::Result<()> {
        let per_rank = self.dom.gather_rank_states();
        if !root {
            return Ok(());
        }
        let (lo, hi) = self.scene.phys.bounds;
        let ext = hi - lo;
        let drop = (0..3)
            .min_by(|&a, &b| ext[a].total_cmp(&ext[b]))
            .unwrap_or(1);
        let (a, b) = match drop {
            0 => (1, 2),
            1 => (0, 2),
            _ => (0, 1),
        };
        let names = ["x (m)", "y (m)", "z (m)"];
        let (mut x, mut y, mut rank) = (Vec::new(), Vec::new(), Vec::new());
        for (r, states) in per_rank.iter().enumerate() {
            for st in states {
                x.push(st.pos[a]);
                y.push(st.pos[b]);
                rank.push(r as u32);
            }
        }
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir)?;
        }
        let title = format!(
            "{}: particles by owning rank at t = {:.3} s ({} ranks, {})",
            self.scene.name,
            self.dom.time,
            self.balancer.ranks,
            self.balancer.partitioner_name()
        );
        crate::results::plots::particles_by_rank(path, &title, &x, &y, &rank, names[a], names[b])
            .map_err(|e| std::io::Error::other(e.to_string()))
    }

    fn write_frame(
        &mut self,
        vtu: Option<&mut VtuSeries>,
        grid: Option<&mut GridSeries>,
    ) -> std::io::Result<()> {
        let time = self.dom.time;
        if self.dom.distributed() {
            let per_rank: Vec<Particles> = self
                .dom
                .gather_rank_states()
                .iter()
                .map(|states| {
                    let mut p = Particles::default();
                    for s in states {
                        p.push_owned(s);
                    }
                    p
                })
                .collect();
            if let Some(v) = vtu {
                v.write(time, &per_rank.iter().collect::<Vec<_>>())?;
            }
        } else if let Some(v) = vtu {
            v.write(time, &self.dom.stores())?;
        }
        let counts = self.dom.cell_counts();
        let weights = self.balancer.weights.cells(&counts);
        if let Some(g) = grid {
            g.write(
                time,
                &self.dom.decomp.grid,
                &self.dom.decomp.owner,
                &weights,
                &counts,
            )?;
        }
        Ok(())
    }
}

/// A series of .vti frames of the background grid (rank and weight per cell) and its .pvd.
struct GridSeries {
    dir: std::path::PathBuf,
    stem: String,
    frames: Vec<(f64, String)>,
}

impl GridSeries {
    fn write(
        &mut self,
        time: f64,
        grid: &CellGrid,
        owner: &[u32],
        weights: &[f64],
        counts: &[u32],
    ) -> std::io::Result<()> {
        use std::fmt::Write as _;
        let name = format!("{}_grid_{:05}.vti", self.stem, self.frames.len());
        let [nx, ny, nz] = grid.dims;
        let (o, h) = (grid.origin, grid.size);
        let mut s = String::with_capacity(owner.len() * 24 + 1024);
        let _ = write!(
            s,
            "<?xml version=\"1.0\"?>\n<VTKFile type=\"ImageData\" version=\"0.1\" byte_order=\"LittleEndian\">\n  \
             <ImageData WholeExtent=\"0 {nx} 0 {ny} 0 {nz}\" Origin=\"{:e} {:e} {:e}\" Spacing=\"{h:e} {h:e} {h:e}\">\n    \
             <Piece Extent=\"0 {nx} 0 {ny} 0 {nz}\">\n      <CellData Scalars=\"rank\">\n        \
             <DataArray type=\"Int32\" Name=\"rank\" format=\"ascii\">\n",
            o.x, o.y, o.z
        );
        // VTK orders cells x fastest, then y, then z: the CellGrid index order.
        for r in owner {
            let _ = writeln!(s, "{r}");
        }
        s.push_str("        </DataArray>\n        <DataArray type=\"Float64\" Name=\"weight\" format=\"ascii\">\n");
        for w in weights {
            let _ = writeln!(s, "{w:e}");
        }
        s.push_str("        </DataArray>\n        <DataArray type=\"Int32\" Name=\"particles\" format=\"ascii\">\n");
        for c in counts {
            let _ = writeln!(s, "{c}");
        }
        s.push_str(
            "        </DataArray>\n      </CellData>\n    </Piece>\n  </ImageData>\n</VTKFile>\n",
        );
        atomic_write(&self.dir.join(&name), s.as_bytes())?;
        self.frames.push((time, name));
        let mut pvd = String::from("<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\" byte_order=\"LittleEndian\">\n  <Collection>\n");
        for (t, f) in &self.frames {
            let _ = writeln!(
                pvd,
                "    <DataSet timestep=\"{t:e}\" group=\"\" part=\"0\" file=\"{f}\"/>"
            );
        }
        pvd.push_str("  </Collection>\n</VTKFile>\n");
        atomic_write(
            &self.dir.join(format!("{}_grid.pvd", self.stem)),
            pvd.as_bytes(),
        )
    }
}

/// Runs a scene on `balance.ranks` virtual ranks (one rank: one subdomain, no ghosts).
pub fn run(scene: &Scene, opts: &SimOptions) -> Result<SimOutcome, SimError> {
    run_with(
        scene,
        opts,
        InProcess::new(scene.balance.ranks),
        rank_threads(),
    )
}

/// Runs a scene on `transport` (its rank count must be `balance.ranks`). Every process of a
/// distributed transport calls this and gets the same outcome; only the process hosting rank
/// 0 writes files and shows progress.
pub fn run_with<T: Transport>(
    scene: &Scene,
    opts: &SimOptions,
    transport: T,
    threads: usize,
) -> Result<SimOutcome, SimError> {
    let start = Instant::now();
    let dt = scene.phys.dt;
    let total = steps_in(scene.end_time, dt);
    let root = transport.hosted().start == 0;
    let mut sim = Simulation::with_transport(scene, transport, threads)?;
    let sample_every = steps_in(scene.output.every, dt).max(1);
    let vtu_on = opts.vtu.unwrap_or(scene.output.vtu);
    let vtu_every = steps_in(scene.output.vtu_every, dt).max(1);
    let mut vtu = if vtu_on && root {
        Some(VtuSeries::new(Path::new(&scene.output.dir), &scene.name).map_err(SimError::Io)?)
    } else {
        None
    };
    let mut grid_series = vtu.as_ref().map(|_| GridSeries {
        dir: Path::new(&scene.output.dir).to_path_buf(),
        stem: scene.name.clone(),
        frames: Vec::new(),
    });
    let mut progress = Progress::new(&scene.name, total, opts.quiet || !root);
    let mut records = Vec::new();
    let mut pictures = opts.rank_pictures.clone();
    pictures.sort_by(f64::total_cmp);
    let loop_start = Instant::now();
    for step in 1..=total {
        sim.step()?;
        if step % sample_every == 0 || step == total {
            records.push(sim.record(start.elapsed().as_secs_f64()));
            progress.update(step, total, sim.dom.time, sim.dom.n_particles());
        }
        if vtu_on && (step % vtu_every == 0 || step == total) {
            sim.write_frame(vtu.as_mut(), grid_series.as_mut())
                .map_err(SimError::Io)?;
        }
        while pictures
            .first()
            .is_some_and(|&t| sim.dom.time >= t - 0.5 * dt)
        {
            let t = pictures.remove(0);
            let path = Path::new(&scene.output.dir).join(format!("{}_ranks_{t}s.png", scene.name));
            sim.rank_picture(&path, root).map_err(SimError::Io)?;
        }
    }
    progress.finish();
    let loop_wall = loop_start.elapsed().as_secs_f64();
    let wall = start.elapsed().as_secs_f64();
    let summary = sim.summary(wall, loop_wall, &records);
    Ok(SimOutcome {
        summary,
        steps: records,
        lb_events: sim.lb_events,
    })
}
