//! The work ledger of a run: what the modelled parallel time is made of. Each step books
//! every rank's compute seconds (thread CPU time for virtual ranks, wall clocks under MPI),
//! its ghosts, and the balancing event's partition, migration and rebuild seconds; the
//! sampled time series takes the interval figures since its last sample.

use super::LbEvent;
use crate::domain::{Domain, Rank, Transport};

/// Per-rank figures of one step, gathered to every process: compute seconds, ghosts,
/// balancing migration and rebuild seconds, partition seconds.
pub(super) type RankRow = [f64; 5];

/// Sums over the steps of a run.
#[derive(Clone, Debug, Default)]
pub struct Ledger {
    /// Particles times steps (for particle-steps per second).
    pub particle_steps: u64,
    /// Sum over steps of the slowest rank and of the mean rank (seconds).
    pub slowest_s: f64,
    pub mean_s: f64,
    /// Seconds of all ranks' work (steps and balancing rebuilds), summed.
    pub rank_cpu_s: f64,
    pub ghosts_sum: f64,
    /// Balancing time: partition + slowest rank's migration + slowest rank's rebuild.
    pub lb_time_s: f64,
    pub migrated_lb: u64,
    /// Largest load imbalance of a sampling interval.
    pub imbalance_max: f64,
    interval_cpu: Vec<f64>,
    interval_slowest: f64,
    interval_mean: f64,
}

/// The figures of one sampling interval (see `Ledger::take_interval`).
pub struct Interval {
    /// Each rank's seconds summed over the interval's steps.
    pub per_rank: Vec<f64>,
    /// Sum over the steps of the slowest rank over sum of the mean rank (1 when idle).
    pub imbalance: f64,
}

impl Ledger {
    pub fn new(ranks: usize) -> Self {
        Ledger {
            imbalance_max: 1.0,
            interval_cpu: vec![0.0; ranks],
            ..Ledger::default()
        }
    }

    /// Modelled parallel time so far: slowest rank per step plus balancing.
    pub fn modelled_s(&self) -> f64 {
        self.slowest_s + self.lb_time_s
    }

    /// Time-weighted mean imbalance: sum over steps of the slowest rank over the mean rank.
    pub fn imbalance_mean(&self) -> f64 {
        if self.mean_s > 0.0 {
            self.slowest_s / self.mean_s
        } else {
            1.0
        }
    }

    /// Books one step's rows (rank order) and, if the step rebalanced, completes its event
    /// with the slowest process's partition and the slowest rank's migration and rebuild.
    pub(super) fn book(&mut self, rows: &[RankRow], event: Option<&mut LbEvent>) {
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
        if let Some(ev) = event {
            let slowest = |k: usize| rows.iter().map(|r| r[k]).fold(0.0, f64::max);
            // Every process partitioned (the same map): the slowest one is the event's cost.
            ev.partition_s = slowest(4);
            ev.migration_s = slowest(2);
            ev.rebuild_s = slowest(3);
            self.lb_time_s += ev.partition_s + ev.migration_s + ev.rebuild_s;
            self.migrated_lb += ev.migrated_particles;
        }
    }

    /// The interval since the last call, and a fresh one.
    pub fn take_interval(&mut self) -> Interval {
        let ranks = self.interval_cpu.len();
        let per_rank = std::mem::replace(&mut self.interval_cpu, vec![0.0; ranks]);
        let slowest = std::mem::take(&mut self.interval_slowest);
        let mean = std::mem::take(&mut self.interval_mean);
        let imbalance = if mean > 0.0 { slowest / mean } else { 1.0 };
        self.imbalance_max = self.imbalance_max.max(imbalance);
        Interval {
            per_rank,
            imbalance,
        }
    }
}

/// This step's figures of every rank, in rank order (one allgather under MPI).
pub(super) fn rank_rows<T: Transport>(dom: &mut Domain<T>, partition_s: f64) -> Vec<RankRow> {
    let row = |r: &Rank| -> RankRow {
        [
            r.work.cpu_s,
            r.work.ghosts as f64,
            r.lb_migration_s,
            r.lb_rebuild_s,
            partition_s,
        ]
    };
    if !dom.distributed() {
        return dom.ranks.iter().map(row).collect();
    }
    let local: Vec<Vec<u8>> = dom
        .ranks
        .iter()
        .map(|r| row(r).iter().flat_map(|x| x.to_le_bytes()).collect())
        .collect();
    dom.transport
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
