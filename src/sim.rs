//! Running one scene: insertion schedule, the step loop, sampling, progress, VTU frames and
//! the run summary (`dembal sim`). The physics is in `dem`; this file only drives it.

use crate::cases::{self, Metrics};
use crate::config::Scene;
use crate::dem::insertion::InsertionPlan;
use crate::dem::{DemSystem, NumericalError, ParticleState, Particles, V3};
use crate::results::vtk::VtuSeries;
use crate::util::{peak_memory_bytes, Digest};
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use std::io::IsTerminal;
use std::path::Path;
use std::time::Instant;

/// One sampled step of the time series.
#[derive(Clone, Debug, Serialize)]
pub struct StepRecord {
    pub step: u64,
    pub time: f64,
    pub particles: usize,
    pub kinetic_energy: f64,
    pub contacts: u64,
    pub rebuilds: u64,
    pub wall_s: f64,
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
    /// Bytes held by particle arrays plus neighbour lists and history, per particle.
    pub bytes_per_particle: f64,
    pub state_digest: String,
    pub rebuilds: u64,
    pub rayleigh_time_s: f64,
    pub hertz_time_s: f64,
    pub dt_over_rayleigh: f64,
    pub metrics: Metrics,
}

#[derive(Debug)]
pub enum SimError {
    Numerical(NumericalError),
    Insertion(String),
    Io(std::io::Error),
}

impl std::fmt::Display for SimError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SimError::Numerical(e) => write!(f, "numerical trouble: {e}"),
            SimError::Insertion(e) => write!(f, "insertion failed: {e}"),
            SimError::Io(e) => write!(f, "output failed: {e}"),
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
                ProgressStyle::with_template("{prefix} [{elapsed_precise}] {wide_bar} {pos}/{len} steps {msg} (eta {eta})")
                    .expect("valid template"),
            );
            b.set_prefix(label.to_string());
            b
        });
        Progress { bar, plain: !quiet && !tty, last_log: Instant::now(), label: label.to_string() }
    }
    pub fn update(&mut self, step: u64, total: u64, time: f64, particles: usize) {
        if let Some(b) = &self.bar {
            b.set_position(step);
            b.set_message(format!("t = {time:.4} s, {particles} particles"));
        } else if self.plain && (self.last_log.elapsed().as_secs_f64() > 10.0 || step == total) {
            self.last_log = Instant::now();
            eprintln!("[{}] step {step}/{total}, t = {time:.5} s, {particles} particles", self.label);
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
        Inserter { plans: scene.insertion.iter().map(|p| (p.clone(), 0, 0)).collect(), next_id, inserted: 0 }
    }

    /// The particles due at `step` (batch times are rounded up to whole steps).
    pub fn due(&mut self, step: u64, dt: f64, materials: &[crate::dem::material::Material], occupied: &[(V3, f64)]) -> Result<Vec<ParticleState>, String> {
        let mut out = Vec::new();
        let mut occ: Vec<(V3, f64)> = occupied.to_vec();
        for (plan, next, done) in &mut self.plans {
            while *done < plan.count && *next < plan.batches() + 1000 {
                let at = (plan.batch_time(*next) / dt - 1e-9).ceil().max(0.0) as u64;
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
                    out.push(ParticleState { id: self.next_id, pos: pl.pos, vel: plan.velocity, omega: V3::zeros(), radius: pl.radius, mass, material: plan.material });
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
}

pub struct SimOutcome {
    pub summary: RunSummary,
    pub steps: Vec<StepRecord>,
}

/// Runs a scene on one domain.
pub fn run(scene: &Scene, opts: &SimOptions) -> Result<SimOutcome, SimError> {
    let start = Instant::now();
    let dt = scene.phys.dt;
    let total = (scene.end_time / dt).round() as u64;
    let mut sys = DemSystem::new(scene.phys.clone());
    sys.insert(&scene.particles);
    let mut inserter = Inserter::new(scene);
    let sample_every = ((scene.output.every / dt).round() as u64).max(1);
    let vtu_on = opts.vtu.unwrap_or(scene.output.vtu);
    let vtu_every = ((scene.output.vtu_every / dt).round() as u64).max(1);
    let mut vtu = if vtu_on { Some(VtuSeries::new(Path::new(&scene.output.dir), &scene.name).map_err(SimError::Io)?) } else { None };
    let mut progress = Progress::new(&scene.name, total, opts.quiet);
    let mut records = Vec::new();
    let mut particle_steps = 0u64;
    let mut contacts = 0u64;

    let insert_due = |sys: &mut DemSystem, inserter: &mut Inserter, step: u64| -> Result<(), SimError> {
        let p = sys.particles();
        let occ: Vec<(V3, f64)> = (0..p.n_owned).map(|i| (p.pos[i], p.radius[i])).collect();
        let new = inserter.due(step, dt, &scene.materials, &occ).map_err(SimError::Insertion)?;
        if !new.is_empty() {
            sys.insert(&new);
        }
        Ok(())
    };
    insert_due(&mut sys, &mut inserter, 0)?;
    sys.prime();
    for step in 1..=total {
        insert_due(&mut sys, &mut inserter, step)?;
        let n = sys.particles().n_owned;
        let info = sys.step().map_err(SimError::Numerical)?;
        particle_steps += n as u64;
        contacts = info.forces.contacts;
        if step % sample_every == 0 || step == total {
            records.push(StepRecord {
                step,
                time: sys.time,
                particles: n,
                kinetic_energy: sys.kinetic_energy(),
                contacts,
                rebuilds: sys.rebuilds,
                wall_s: start.elapsed().as_secs_f64(),
            });
            progress.update(step, total, sys.time, n);
        }
        if let Some(v) = &mut vtu {
            if step % vtu_every == 0 || step == total {
                v.write(sys.time, &[sys.particles()]).map_err(SimError::Io)?;
            }
        }
    }
    progress.finish();
    let wall = start.elapsed().as_secs_f64();
    let _ = contacts;
    let frames = sys.phys.frames(sys.time);
    let metrics = cases::metrics(scene.case, &sys.store, &sys.phys.walls, &frames, sys.phys.bounds);
    let p = sys.particles();
    let bytes = p.bytes() + sys.store.contacts.bytes();
    let summary = RunSummary {
        scene: scene.name.clone(),
        particles: p.n_owned,
        steps: total,
        dt,
        simulated_time: sys.time,
        wall_s: wall,
        particle_steps_per_s: particle_steps as f64 / wall.max(1e-12),
        peak_memory_bytes: peak_memory_bytes(),
        bytes_per_particle: bytes as f64 / p.n_owned.max(1) as f64,
        state_digest: state_digest(&[p]),
        rebuilds: sys.rebuilds,
        rayleigh_time_s: scene.limits.rayleigh_s,
        hertz_time_s: scene.limits.hertz_s,
        dt_over_rayleigh: dt / scene.limits.rayleigh_s,
        metrics,
    };
    Ok(SimOutcome { summary, steps: records })
}
