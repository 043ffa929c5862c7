//! The work ledger of a run: what its parallel times are made of. Each step books every
//! rank's measured seconds (thread CPU time for virtual ranks, wall clocks under MPI) and
//! its counted work; the cost model turns the counts into modelled seconds, so two times
//! come out side by side:
//! - modelled (measured): sum over steps of the slowest rank's measured seconds, plus the
//!   balancing events' measured partition, migration and rebuild;
//! - counted: sum over counting windows (`Ledger::window` steps; a rebalance closes one) of
//!   the slowest rank's modelled seconds, plus the events' modelled cost. Deterministic: the
//!   same scene gives the same figure bit for bit.
//!
//! The sampled time series takes the interval figures since its last sample; with
//! `collect` on (calibration), each rank's counts and stage seconds of every interval
//! become a `cost::Sample`.

use super::LbEvent;
use crate::cost::{CostModel, Counts, Feature, Sample, Stage, StageSeconds};
use crate::domain::{Domain, Rank, Transport};
use serde::{Deserialize, Serialize};

/// Per-rank figures of one step, gathered to every process (see `row_of`).
pub(super) type RankRow = [f64; ROW];
const ROW: usize = 6 + Feature::COUNT + 5;
const COUNTS: usize = 6;
const STAGES: usize = 6 + Feature::COUNT;

/// The counted features of one rank's step.
fn counts_of(r: &Rank) -> Counts {
    let w = &r.work;
    Counts::from_pairs(&[
        (Feature::Steps, 1.0),
        (Feature::Owned, w.owned as f64),
        (Feature::Ghosts, w.ghosts as f64),
        (Feature::PairChecks, w.pair_checks as f64),
        (Feature::Contacts, w.contacts as f64),
        (Feature::WallContacts, w.wall_contacts as f64),
        (Feature::Binned, w.binned as f64),
        (Feature::Listed, w.listed as f64),
        (Feature::Bytes, w.bytes as f64),
        (Feature::Migrants, w.migrants as f64),
        (Feature::WallChecks, w.wall_checks as f64),
        (Feature::Peers, w.peers as f64),
    ])
}

/// A rank's row: seconds of its step, balancing migration and rebuild seconds, partition
/// seconds, balancing migrants and rebuilt particles, its counts, its stage seconds
/// (integrate, forces, neighbour, exchange, other).
fn row_of(r: &Rank, partition_s: f64) -> RankRow {
    let mut row = [0.0; ROW];
    row[..COUNTS].copy_from_slice(&[
        r.work.cpu_s,
        r.lb_migration_s,
        r.lb_rebuild_s,
        partition_s,
        r.lb_migrants as f64,
        r.lb_rebuilt as f64,
    ]);
    row[COUNTS..STAGES].copy_from_slice(&counts_of(r).0);
    let s = &r.work.stages;
    row[STAGES..].copy_from_slice(&[s.integrate, s.forces, s.neighbour, s.exchange, s.other]);
    row
}

fn row_counts(row: &RankRow) -> Counts {
    let mut c = Counts::zero();
    c.0.copy_from_slice(&row[COUNTS..STAGES]);
    c
}

/// Sums over the steps of a run.
#[derive(Clone, Debug)]
pub struct Ledger {
    pub model: CostModel,
    /// The partitioner's name and the background cells (for the modelled partition cost).
    partitioner: String,
    cells: f64,
    /// Particles times steps (for particle-steps per second).
    pub particle_steps: u64,
    /// Sum over steps of the slowest rank and of the mean rank (measured seconds).
    pub slowest_s: f64,
    pub mean_s: f64,
    /// The same sums over the ranks' modelled seconds.
    pub counted_slowest_s: f64,
    pub counted_mean_s: f64,
    /// Seconds of all ranks' work (steps and balancing rebuilds), summed.
    pub rank_cpu_s: f64,
    pub ghosts_sum: f64,
    /// Balancing time: partition + slowest rank's migration + slowest rank's rebuild,
    /// measured and modelled.
    pub lb_time_s: f64,
    pub counted_lb_s: f64,
    pub migrated_lb: u64,
    /// Largest load imbalance of a sampling interval (measured).
    pub imbalance_max: f64,
    /// Time lost to imbalance since the last rebalance: the sum over windows of the slowest
    /// minus the mean rank's modelled seconds (the cost-aware scheme's trigger).
    pub counted_lost_s: f64,
    /// Steps per counting window (see `close_window`), and the window being summed: each
    /// rank's modelled seconds of the neighbour builds and of the other stages.
    pub window: u64,
    window_steps: u64,
    window_build: Vec<f64>,
    window_rest: Vec<f64>,
    /// Per rank, measured seconds by stage over the run (integrate, forces, neighbour,
    /// exchange, other), for the timing breakdown.
    pub stage_totals: Vec<[f64; 5]>,
    interval_cpu: Vec<f64>,
    interval_slowest: f64,
    interval_mean: f64,
    /// Per rank, the counts and measured stage seconds of the interval (with `collect`).
    collect: bool,
    interval_counts: Vec<Counts>,
    interval_stages: Vec<StageSeconds>,
    pub samples: Vec<Sample>,
}

/// The sums of a `Ledger` (for a checkpoint): everything but the cost model and the grid,
/// which come from the scene and the options. Per-rank vectors are in rank order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LedgerState {
    pub particle_steps: u64,
    pub slowest_s: f64,
    pub mean_s: f64,
    pub counted_slowest_s: f64,
    pub counted_mean_s: f64,
    pub rank_cpu_s: f64,
    pub ghosts_sum: f64,
    pub lb_time_s: f64,
    pub counted_lb_s: f64,
    pub migrated_lb: u64,
    pub imbalance_max: f64,
    pub counted_lost_s: f64,
    pub window: u64,
    pub window_steps: u64,
    pub window_build: Vec<f64>,
    pub window_rest: Vec<f64>,
    pub stage_totals: Vec<[f64; 5]>,
    pub interval_cpu: Vec<f64>,
    pub interval_slowest: f64,
    pub interval_mean: f64,
}

/// The figures of one sampling interval (see `Ledger::take_interval`).
pub struct Interval {
    /// Each rank's seconds summed over the interval's steps.
    pub per_rank: Vec<f64>,
    /// Sum over the steps of the slowest rank over sum of the mean rank (1 when idle).
    pub imbalance: f64,
}

impl Ledger {
    pub fn new(ranks: usize, model: CostModel, partitioner: &str, cells: usize) -> Self {
        Ledger {
            model,
            partitioner: partitioner.to_string(),
            cells: cells as f64,
            particle_steps: 0,
            slowest_s: 0.0,
            mean_s: 0.0,
            counted_slowest_s: 0.0,
            counted_mean_s: 0.0,
            rank_cpu_s: 0.0,
            ghosts_sum: 0.0,
            lb_time_s: 0.0,
            counted_lb_s: 0.0,
            migrated_lb: 0,
            imbalance_max: 1.0,
            counted_lost_s: 0.0,
            window: 1,
            window_steps: 0,
            window_build: vec![0.0; ranks],
            window_rest: vec![0.0; ranks],
            stage_totals: vec![[0.0; 5]; ranks],
            interval_cpu: vec![0.0; ranks],
            interval_slowest: 0.0,
            interval_mean: 0.0,
            collect: false,
            interval_counts: vec![Counts::zero(); ranks],
            interval_stages: vec![StageSeconds::default(); ranks],
            samples: Vec::new(),
        }
    }

    pub fn state(&self) -> LedgerState {
        LedgerState {
            particle_steps: self.particle_steps,
            slowest_s: self.slowest_s,
            mean_s: self.mean_s,
            counted_slowest_s: self.counted_slowest_s,
            counted_mean_s: self.counted_mean_s,
            rank_cpu_s: self.rank_cpu_s,
            ghosts_sum: self.ghosts_sum,
            lb_time_s: self.lb_time_s,
            counted_lb_s: self.counted_lb_s,
            migrated_lb: self.migrated_lb,
            imbalance_max: self.imbalance_max,
            counted_lost_s: self.counted_lost_s,
            window: self.window,
            window_steps: self.window_steps,
            window_build: self.window_build.clone(),
            window_rest: self.window_rest.clone(),
            stage_totals: self.stage_totals.clone(),
            interval_cpu: self.interval_cpu.clone(),
            interval_slowest: self.interval_slowest,
            interval_mean: self.interval_mean,
        }
    }

    /// Continues from saved sums. On another rank count the open counting window is closed
    /// (booked as a shorter window: its ranks are gone) and each new rank starts from the
    /// mean of the old ranks' stage totals and interval seconds. The counting window's
    /// length is the options' (`window`), not the saved one.
    pub fn restore(&mut self, st: &LedgerState) {
        let ranks = self.window_build.len();
        self.particle_steps = st.particle_steps;
        self.slowest_s = st.slowest_s;
        self.mean_s = st.mean_s;
        self.counted_slowest_s = st.counted_slowest_s;
        self.counted_mean_s = st.counted_mean_s;
        self.rank_cpu_s = st.rank_cpu_s;
        self.ghosts_sum = st.ghosts_sum;
        self.lb_time_s = st.lb_time_s;
        self.counted_lb_s = st.counted_lb_s;
        self.migrated_lb = st.migrated_lb;
        self.imbalance_max = st.imbalance_max;
        self.counted_lost_s = st.counted_lost_s;
        self.window_steps = st.window_steps;
        self.window_build = st.window_build.clone();
        self.window_rest = st.window_rest.clone();
        self.interval_slowest = st.interval_slowest;
        self.interval_mean = st.interval_mean;
        if st.window_build.len() == ranks {
            self.stage_totals = st.stage_totals.clone();
            self.interval_cpu = st.interval_cpu.clone();
            return;
        }
        self.close_window();
        self.window_build = vec![0.0; ranks];
        self.window_rest = vec![0.0; ranks];
        let old = st.stage_totals.len().max(1) as f64;
        let mut mean = [0.0; 5];
        for t in &st.stage_totals {
            for (m, x) in mean.iter_mut().zip(t) {
                *m += x / old;
            }
        }
        self.stage_totals = vec![mean; ranks];
        let cpu = st.interval_cpu.iter().sum::<f64>() / old;
        self.interval_cpu = vec![cpu; ranks];
    }

    /// Keep every rank's counts and stage seconds of every sampling interval as a sample
    /// for the cost model's fit.
    pub fn collect_samples(&mut self) {
        self.collect = true;
    }

    /// Modelled parallel time so far: slowest rank per step plus balancing (measured).
    pub fn modelled_s(&self) -> f64 {
        self.slowest_s + self.lb_time_s
    }

    /// Counted parallel time so far: the same from the ranks' modelled seconds.
    pub fn counted_s(&self) -> f64 {
        self.counted_slowest_s + self.counted_lb_s
    }

    /// Time-weighted mean imbalance: sum over steps of the slowest rank over the mean rank.
    pub fn imbalance_mean(&self) -> f64 {
        ratio(self.slowest_s, self.mean_s)
    }

    /// The same over modelled seconds.
    pub fn counted_imbalance_mean(&self) -> f64 {
        ratio(self.counted_slowest_s, self.counted_mean_s)
    }

    /// The modelled seconds of a rebalance moving `migrants` particles (the most any rank
    /// sent or adopted) and rebuilding `rebuilt` (the most any rank binned).
    pub fn counted_event_s(&self, ranks: usize, migrants: f64, rebuilt: f64) -> f64 {
        let b = &self.model.balance;
        b.partition_seconds(&self.partitioner, self.cells, ranks as f64)
            .unwrap_or(0.0)
            + b.migration_seconds(migrants)
            + b.rebuild_seconds(rebuilt)
    }

    /// Books one step's rows (rank order) and, if the step rebalanced, completes its event
    /// with the slowest process's partition and the slowest rank's migration and rebuild,
    /// measured and modelled.
    pub(super) fn book(&mut self, rows: &[RankRow], event: Option<&mut LbEvent>) {
        let (mut max, mut sum, mut ghosts) = (0.0f64, 0.0, 0.0);
        for (k, row) in rows.iter().enumerate() {
            let counts = row_counts(row);
            let build = self.model.stage_cost(Stage::Neighbour, &counts);
            self.window_build[k] += build;
            self.window_rest[k] += self.model.step_cost(&counts) - build;
            max = max.max(row[0]);
            sum += row[0];
            ghosts += counts[Feature::Ghosts];
            self.interval_cpu[k] += row[0];
            self.rank_cpu_s += row[1] + row[2];
            for (t, x) in self.stage_totals[k].iter_mut().zip(&row[STAGES..]) {
                *t += x;
            }
            if self.collect {
                self.interval_counts[k] += counts;
                for (s, x) in self.interval_stages[k].0.iter_mut().zip(&row[STAGES..]) {
                    *s += x;
                }
            }
        }
        let n = rows.len() as f64;
        self.slowest_s += max;
        self.mean_s += sum / n;
        self.window_steps += 1;
        if self.window_steps >= self.window || event.is_some() {
            self.close_window();
        }
        self.interval_slowest += max;
        self.interval_mean += sum / n;
        self.rank_cpu_s += sum;
        self.ghosts_sum += ghosts;
        if let Some(ev) = event {
            let slowest = |k: usize| rows.iter().map(|r| r[k]).fold(0.0, f64::max);
            // Every process partitioned (the same map): the slowest one is the event's cost.
            ev.partition_s = slowest(3);
            ev.migration_s = slowest(1);
            ev.rebuild_s = slowest(2);
            ev.counted_s = self.counted_event_s(rows.len(), slowest(4), slowest(5));
            ev.rebuilt_particles = rows.iter().map(|r| r[5]).sum::<f64>() as u64;
            ev.migrants_max = slowest(4) as u64;
            ev.rebuilt_max = slowest(5) as u64;
            self.lb_time_s += ev.partition_s + ev.migration_s + ev.rebuild_s;
            self.counted_lb_s += ev.counted_s;
            self.migrated_lb += ev.migrated_particles;
            self.counted_lost_s = 0.0;
        }
    }

    /// The modelled time lost to imbalance since the last rebalance, the open window
    /// included (what the cost-aware scheme weighs).
    pub fn lost_now(&self) -> f64 {
        let most = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
        let n = self.window_rest.len() as f64;
        let mean =
            (self.window_rest.iter().sum::<f64>() + self.window_build.iter().sum::<f64>()) / n;
        self.counted_lost_s + most(&self.window_rest) + most(&self.window_build) - mean
    }

    /// Books the counting window: its slowest rank's modelled seconds (the builds' slowest
    /// rank and the other stages' slowest rank apart) and its mean rank's. A window of one
    /// step is the bulk-synchronous bound, every step paying its slowest rank; a longer one
    /// counts the imbalance that lasts, which is what a partition can act on (a burst of
    /// collisions on one rank for a few steps is not), and is what a replay of a trace with
    /// the same interval reproduces. A rebalance closes the window.
    pub fn close_window(&mut self) {
        if self.window_steps == 0 {
            return;
        }
        let most = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
        let slowest = most(&self.window_rest) + most(&self.window_build);
        let n = self.window_rest.len() as f64;
        let mean =
            (self.window_rest.iter().sum::<f64>() + self.window_build.iter().sum::<f64>()) / n;
        self.counted_slowest_s += slowest;
        self.counted_mean_s += mean;
        self.counted_lost_s += slowest - mean;
        self.window_rest.iter_mut().for_each(|x| *x = 0.0);
        self.window_build.iter_mut().for_each(|x| *x = 0.0);
        self.window_steps = 0;
    }

    /// The interval since the last call, and a fresh one; with `collect`, its samples
    /// labelled `group`.
    pub fn take_interval(&mut self, group: &str) -> Interval {
        let ranks = self.interval_cpu.len();
        let per_rank = std::mem::replace(&mut self.interval_cpu, vec![0.0; ranks]);
        let slowest = std::mem::take(&mut self.interval_slowest);
        let mean = std::mem::take(&mut self.interval_mean);
        let imbalance = ratio(slowest, mean);
        self.imbalance_max = self.imbalance_max.max(imbalance);
        if self.collect {
            let counts = std::mem::replace(&mut self.interval_counts, vec![Counts::zero(); ranks]);
            let stages = std::mem::replace(
                &mut self.interval_stages,
                vec![StageSeconds::default(); ranks],
            );
            for (c, s) in counts.into_iter().zip(stages) {
                if c[Feature::Steps] > 0.0 {
                    self.samples.push(Sample {
                        group: group.to_string(),
                        counts: c,
                        seconds: s,
                    });
                }
            }
        }
        Interval {
            per_rank,
            imbalance,
        }
    }
}

fn ratio(a: f64, b: f64) -> f64 {
    if b > 0.0 {
        a / b
    } else {
        1.0
    }
}

/// This step's figures of every rank, in rank order (one allgather under MPI).
pub(super) fn rank_rows<T: Transport>(dom: &mut Domain<T>, partition_s: f64) -> Vec<RankRow> {
    if !dom.distributed() {
        return dom.ranks.iter().map(|r| row_of(r, partition_s)).collect();
    }
    let local: Vec<Vec<u8>> = dom
        .ranks
        .iter()
        .map(|r| {
            row_of(r, partition_s)
                .iter()
                .flat_map(|x| x.to_le_bytes())
                .collect()
        })
        .collect();
    dom.transport
        .allgather(local)
        .iter()
        .map(|b| {
            let mut out = [0.0; ROW];
            for (x, c) in out.iter_mut().zip(b.chunks_exact(8)) {
                *x = f64::from_le_bytes(c.try_into().expect("8 bytes"));
            }
            out
        })
        .collect()
}
