//! What a run reports: the sampled time series (`StepRecord`, one row of the steps table) and
//! the summary (`RunSummary`, `dembal sim --json` and one row of the runs table), with the
//! case's own figures computed from every particle in id order, so they do not depend on the
//! decomposition.

use super::ledger::Interval;
use super::Simulation;
use crate::balance::{imbalance, rank_loads};
use crate::cases::{self, Metrics};
use crate::dem::memory::Part;
use crate::dem::neighbour::HistoryRows;
use crate::dem::Store;
use crate::domain::Transport;
use crate::util::peak_memory_bytes;
use serde::{Deserialize, Serialize};

/// One sampled step of the time series. Load figures cover the interval since the previous
/// sample: per-rank thread CPU seconds summed over its steps (balancing rebuilds excluded).
#[derive(Clone, Debug, Serialize, Deserialize)]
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
    /// Counted parallel time so far (see `RunSummary::counted_parallel_s`).
    pub counted_s: f64,
    pub lb_count: usize,
    /// Particles removed so far for leaving the scene.
    pub removed_particles: u64,
    /// The case's own figures at this step (`cases::case_metrics`: silo discharged mass,
    /// drum repose angle and flowing layer, V-blender Lacey index, packing bed figures),
    /// from every particle in id order, so they do not depend on the decomposition.
    pub metrics: Metrics,
}

/// One structure's bytes per particle in the summary (`RunSummary::memory`).
#[derive(Clone, Debug, Serialize)]
pub struct MemoryShare {
    /// `owner.field`, e.g. `contacts.tangential`.
    pub structure: String,
    /// Capacity bytes over the particle count.
    pub bytes_per_particle: f64,
    /// Length bytes over the particle count (capacity beyond it is slack).
    pub used_bytes_per_particle: f64,
    /// `bytes_per_particle` over the summary's total.
    pub share: f64,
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
    /// copies included): the sum of `memory`'s `bytes_per_particle`.
    pub bytes_per_particle: f64,
    /// Each structure's share of `bytes_per_particle` (`dem::Store::memory`), summed over
    /// ranks, in the store's order.
    pub memory: Vec<MemoryShare>,
    /// Hash of the particle states (decomposition-independent: the same for every rank count,
    /// partitioner, weight and scheme).
    pub state_digest: String,
    /// Hash of the contact history (tangential and rolling, in id-pair order): as
    /// decomposition-independent as the state digest.
    pub history_digest: String,
    pub rebuilds: u64,
    pub rayleigh_time_s: f64,
    pub hertz_time_s: f64,
    pub dt_over_rayleigh: f64,
    pub ranks: usize,
    pub partitioner: String,
    /// Sum over steps of the slowest rank's thread CPU time, plus the balancing time.
    pub modelled_parallel_s: f64,
    pub modelled_parallel_note: String,
    /// Sum over steps of the slowest rank's modelled seconds (cost model applied to its
    /// counted work), plus the balancing events' modelled cost: deterministic, the same on
    /// every run and machine for the same scene and cost model.
    pub counted_parallel_s: f64,
    pub counted_parallel_note: String,
    /// Steps per counting window of the counted time.
    pub counted_window_steps: u64,
    /// The balancing events' modelled cost, summed.
    pub counted_lb_s: f64,
    /// Sum over steps of the slowest over the mean rank's modelled seconds.
    pub counted_imbalance_mean: f64,
    /// Measured seconds by stage, the mean over ranks of each rank's total (integrate,
    /// forces, neighbour, exchange, other), and the slowest rank's (the timing breakdown).
    pub stage_integrate_s: f64,
    pub stage_forces_s: f64,
    pub stage_neighbour_s: f64,
    pub stage_exchange_s: f64,
    pub stage_other_s: f64,
    pub stage_integrate_max_s: f64,
    pub stage_forces_max_s: f64,
    pub stage_neighbour_max_s: f64,
    pub stage_exchange_max_s: f64,
    pub stage_other_max_s: f64,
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
    /// The checkpoints this run wrote that are still kept (`[output] checkpoint_every`, the
    /// last two), oldest first.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub checkpoints: Vec<String>,
    /// The step of the checkpoint this run was restarted from (`dembal sim --restart`, or a
    /// runner resuming an interrupted run).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub restarted_from_step: Option<u64>,
    pub metrics: Metrics,
    /// The steps the scene asked for (end_time / dt), figured before the run.
    pub expected_steps: u64,
    /// The bytes the run was expected to write (time series, and VTU frames when on),
    /// figured before the run (`config::scene::Estimate::output_bytes`).
    pub output_bytes_expected: f64,
    /// The scene's warnings (`Scene::warnings`) and the run's own.
    pub warnings: Vec<String>,
}

pub const MODELLED_NOTE: &str =
    "modelled from per-rank thread CPU time: sum over steps of the slowest rank plus balancing time";
pub const COUNTED_NOTE: &str =
    "counted: the cost model applied to each rank's counted work, sum over counting windows of the slowest rank plus the modelled balancing cost";
pub const MPI_NOTE: &str =
    "measured under MPI from per-rank wall clocks: sum over steps of the slowest rank's compute (communication wait excluded) plus balancing time";

impl<T: Transport> Simulation<'_, T> {
    /// Per-rank summed cell weights now.
    fn weight_loads(&mut self) -> Vec<f64> {
        let counts = self.dom.cell_counts();
        let weights = self.balancer.weights.cells(&counts);
        rank_loads(&self.dom.decomp.owner, &weights, self.balancer.ranks)
    }

    /// A sample of the time series; resets the interval load counters.
    pub fn record(&mut self, wall_s: f64) -> StepRecord {
        let loads = self.weight_loads();
        let Interval {
            per_rank: iv,
            imbalance: load_imbalance,
        } = self
            .ledger
            .take_interval(&format!("{} R={}", self.scene.name, self.balancer.ranks));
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
            counted_s: self.ledger.counted_s(),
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
        let hist = store.sort_owned(phys, HistoryRows::empty(n), false);
        if let Some(per) = &phys.periodic {
            // The images within a cutoff of the periodic faces, as the domain's ghosts, so
            // that the contacts through the faces are found too (each counted once, at its
            // lower-id end: `cases::contact_metrics`).
            for i in 0..n {
                for code in per.codes_near(&store.p.pos[i], phys.cutoff()) {
                    let s = store.p.state(i);
                    store.p.push_ghost(&s);
                    store.images.push(code);
                }
            }
        }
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
    /// Each structure's bytes per particle, summed over every rank (every rank lists the same
    /// parts in the same order, so the sums line up under MPI too).
    fn memory_shares(&mut self) -> Vec<MemoryShare> {
        let n = self.dom.n_particles().max(1) as f64;
        let per_rank: Vec<_> = self.dom.ranks.iter().map(|r| r.store.memory()).collect();
        let names: Vec<&str> = per_rank
            .first()
            .map_or(Vec::new(), |m| m.iter().map(|p| p.name).collect());
        let transport = &mut self.dom.transport;
        let mut summed = |of: fn(&Part) -> usize| -> Vec<f64> {
            (0..names.len())
                .map(|k| {
                    let v: Vec<f64> = per_rank.iter().map(|m| of(&m[k]) as f64).collect();
                    transport.sum(&v)
                })
                .collect()
        };
        let (bytes, used) = (summed(|p| p.bytes), summed(|p| p.used));
        let total: f64 = bytes.iter().sum::<f64>().max(1.0);
        names
            .iter()
            .enumerate()
            .map(|(k, name)| MemoryShare {
                structure: name.to_string(),
                bytes_per_particle: bytes[k] / n,
                used_bytes_per_particle: used[k] / n,
                share: bytes[k] / total,
            })
            .collect()
    }

    pub fn summary(&mut self, wall: f64, loop_wall: f64, records: &[StepRecord]) -> RunSummary {
        self.ledger.close_window();
        let scene = self.scene;
        let n = self.dom.n_particles();
        let steps = self.dom.step;
        let hosted = self.dom.ranks.len();
        let memory = self.memory_shares();
        let bytes_per_particle = memory.iter().map(|m| m.bytes_per_particle).sum();
        let measured_wall_s = self.dom.transport.max(&vec![loop_wall; hosted]);
        // This process's wait, booked on its first rank (one rank per process under MPI).
        let mut wait = vec![0.0; hosted];
        wait[0] = self.dom.transport.wait_s();
        let comm_wait_max_s = self.dom.transport.max(&wait);
        let comm_wait_mean_s = self.dom.transport.sum(&wait) / self.balancer.ranks as f64;
        let state_digest = self.digest();
        let history_digest = self.history_digest();
        let mut metrics = self.metrics();
        let series: Vec<(f64, &Metrics)> = records.iter().map(|r| (r.time, &r.metrics)).collect();
        metrics.extend(cases::series_summary(scene.case, &series, scene.end_time));
        let mpi = self.dom.transport.wall_clocks();
        let totals = &self.ledger.stage_totals;
        let stage = |k: usize| -> (f64, f64) {
            let n = totals.len().max(1) as f64;
            (
                totals.iter().map(|t| t[k]).sum::<f64>() / n,
                totals.iter().map(|t| t[k]).fold(0.0, f64::max),
            )
        };
        RunSummary {
            scene: scene.name.clone(),
            particles: n,
            steps,
            dt: scene.phys.dt,
            simulated_time: self.dom.time,
            wall_s: wall,
            particle_steps_per_s: self.ledger.particle_steps as f64 / wall.max(1e-12),
            peak_memory_bytes: peak_memory_bytes(),
            bytes_per_particle,
            memory,
            state_digest,
            history_digest,
            rebuilds: self.dom.rebuilds,
            rayleigh_time_s: scene.limits.rayleigh_s,
            hertz_time_s: scene.limits.hertz_s,
            dt_over_rayleigh: scene.phys.dt / scene.limits.rayleigh_s,
            ranks: self.balancer.ranks,
            partitioner: self.balancer.partitioner_name().to_string(),
            modelled_parallel_s: self.modelled_s(),
            modelled_parallel_note: if mpi { MPI_NOTE } else { MODELLED_NOTE }.to_string(),
            counted_parallel_s: self.ledger.counted_s(),
            counted_parallel_note: COUNTED_NOTE.to_string(),
            counted_window_steps: self.ledger.window,
            counted_lb_s: self.ledger.counted_lb_s,
            counted_imbalance_mean: self.ledger.counted_imbalance_mean(),
            stage_integrate_s: stage(0).0,
            stage_forces_s: stage(1).0,
            stage_neighbour_s: stage(2).0,
            stage_exchange_s: stage(3).0,
            stage_other_s: stage(4).0,
            stage_integrate_max_s: stage(0).1,
            stage_forces_max_s: stage(1).1,
            stage_neighbour_max_s: stage(2).1,
            stage_exchange_max_s: stage(3).1,
            stage_other_max_s: stage(4).1,
            rank_cpu_s: self.ledger.rank_cpu_s,
            lb_count: self.lb_events.len(),
            lb_time_s: self.ledger.lb_time_s,
            imbalance_mean: self.ledger.imbalance_mean(),
            imbalance_max: self.ledger.imbalance_max,
            ghosts_mean: self.ledger.ghosts_sum / steps.max(1) as f64,
            migrated_particles: self.ledger.migrated_lb,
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
            checkpoints: Vec::new(),
            restarted_from_step: None,
            metrics,
            expected_steps: scene.resources.estimate.steps,
            output_bytes_expected: scene.resources.estimate.output_bytes(scene.output.vtu),
            warnings: scene.warnings.clone(),
        }
    }
}
