//! Load balancing: cell weight models, the schemes that decide when to rebalance (none, once,
//! frequent, dynamic), imbalance measures, and the call into the partitioner.
//!
//! This module knows cells, particle counts per cell and weights; it never sees particles,
//! their physics or the ranks' stores. The domain layer counts particles per cell and applies
//! the assignment returned here. The whole decision of a step is one call,
//! `Balancer::rebalance`: is the scheme due, do the loads call for it, the new assignment and
//! the `LbEvent` describing it. The driver (`sim`) only installs the owners and completes the
//! event with what the ranks measured (migration, rebuild); a replay of recorded cell counts
//! makes the same call without any particles.
//!
//! Weights follow Golshan & Blais (2022), eqs. (1)-(2): W_c = alpha n_p + beta (linear) or
//! W_c = alpha n_p^2 + beta (quadratic), with n_p the particles in cell c. A rank's load L is
//! the sum of its cells' weights; the dynamic scheme rebalances when
//! L_max - L_min > threshold * L_avg.

pub mod cuts;

use crate::util::choice::{impl_choice, Choice};
use cuts::{Cut, CutCache};
use partitioners::{grid, CsrGraph, PartitionError, PartitionInfo, Partitioner, Problem};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// How a cell's particle count becomes a weight.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WeightModel {
    Linear,
    Quadratic,
    /// The cost model applied to the cell's own counted work over the last balancing
    /// interval (`cost::cell_costs`): what its particles, pairs, contacts and walls cost per
    /// step. The caller computes these weights; a cell's particle count alone (`cell`) is
    /// then only the fallback of the pictures and sampled weight figures.
    Cost,
}

impl_choice!(WeightModel, "weight model", {
    Linear => "linear",
    Quadratic => "quadratic",
    Cost => "cost",
});

/// A weight model with its coefficients.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Weights {
    pub model: WeightModel,
    /// Weight of a particle (alpha).
    pub alpha: f64,
    /// Weight of a cell (beta).
    pub beta: f64,
}

impl Weights {
    #[inline]
    pub fn cell(&self, n: u32) -> f64 {
        let n = n as f64;
        match self.model {
            WeightModel::Linear | WeightModel::Cost => self.alpha * n + self.beta,
            WeightModel::Quadratic => self.alpha * n * n + self.beta,
        }
    }
    pub fn cells(&self, counts: &[u32]) -> Vec<f64> {
        counts.iter().map(|&n| self.cell(n)).collect()
    }
}

/// When to rebalance. Times are simulated seconds.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Scheme {
    None,
    Once {
        at: f64,
    },
    Frequent {
        every: f64,
    },
    Dynamic {
        every: f64,
        threshold: f64,
    },
    /// Rebalance when the time lost to imbalance since the last rebalance exceeds the
    /// predicted cost of a rebalance (Menon et al. 2012, "Automated load balancing
    /// invocation"), checked every `every` seconds.
    CostAware {
        every: f64,
    },
}

impl Scheme {
    /// Which scheme this is, without its times.
    pub fn kind(&self) -> SchemeKind {
        match self {
            Scheme::None => SchemeKind::None,
            Scheme::Once { .. } => SchemeKind::Once,
            Scheme::Frequent { .. } => SchemeKind::Frequent,
            Scheme::Dynamic { .. } => SchemeKind::Dynamic,
            Scheme::CostAware { .. } => SchemeKind::CostAware,
        }
    }
    pub fn name(&self) -> &'static str {
        self.kind().name()
    }
}

/// A scheme by name alone: what `balance.scheme` chooses (its times are keys of their own).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SchemeKind {
    None,
    Once,
    Frequent,
    Dynamic,
    CostAware,
}

impl_choice!(SchemeKind, "scheme", {
    None => "none",
    Once => "once",
    Frequent => "frequent",
    Dynamic => "dynamic",
    CostAware => "cost-aware",
});

/// What the cost-aware scheme weighs at a check, in modelled seconds (the counted time's
/// cost model): the time lost to imbalance since the last rebalance (sum over steps of the
/// slowest minus the mean rank) against the predicted cost of rebalancing now. The other
/// schemes ignore it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Costs {
    pub lost_s: f64,
    pub rebalance_s: f64,
}

/// Why the weights are looked at this step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Due {
    /// Rebalance unconditionally (once, frequent).
    Balance(&'static str),
    /// Compute the loads and rebalance only if the dynamic criterion holds.
    Check,
}

/// The dynamic criterion (paper, section 2): rebalance when L_max - L_min > threshold * L_avg,
/// L being the summed cell weights of each rank and L_avg their mean. Pure, so it can be
/// tested with a hand-built load.
pub fn dynamic_criterion(loads: &[f64], threshold: f64) -> bool {
    if loads.is_empty() {
        return false;
    }
    let max = loads.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let min = loads.iter().copied().fold(f64::INFINITY, f64::min);
    let avg = loads.iter().sum::<f64>() / loads.len() as f64;
    max - min > threshold * avg
}

/// Max over mean of per-rank loads (1.0 is perfect balance; 1.0 when everything is zero).
pub fn imbalance(loads: &[f64]) -> f64 {
    let n = loads.len().max(1) as f64;
    let mean = loads.iter().sum::<f64>() / n;
    let max = loads.iter().copied().fold(0.0, f64::max);
    if mean > 0.0 {
        max / mean
    } else {
        1.0
    }
}

/// The work a rebalance is predicted to cost, as (the most particles one rank sends or
/// adopts, the most particles one rank rebuilds): the last rebalance's figures, or before the
/// first one a rank's worth of particles (`per_rank`) for each. The cost model prices them.
pub fn predicted_rebalance(last: Option<&LbEvent>, per_rank: f64) -> (f64, f64) {
    match last {
        Some(e) => (e.migrants_max as f64, e.rebuilt_max as f64),
        None => (per_rank, per_rank),
    }
}

/// (L_max - L_min) / L_avg of per-rank loads (0 when everything is zero): the dynamic
/// scheme's measure, reported for every rebalance.
pub fn spread(loads: &[f64]) -> f64 {
    let max = loads.iter().copied().fold(0.0, f64::max);
    let min = loads.iter().copied().fold(f64::INFINITY, f64::min);
    let avg = loads.iter().sum::<f64>() / loads.len().max(1) as f64;
    if avg > 0.0 {
        (max - min) / avg
    } else {
        0.0
    }
}

/// Summed cell weights of each rank under `owner`.
pub fn rank_loads(owner: &[u32], weights: &[f64], ranks: usize) -> Vec<f64> {
    let mut l = vec![0.0; ranks];
    for (&r, &w) in owner.iter().zip(weights) {
        l[r as usize] += w;
    }
    l
}

/// One rebalance, as recorded in the results' lb_events table.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct LbEvent {
    pub step: u64,
    pub time: f64,
    /// "once", "frequent" or "dynamic".
    pub reason: String,
    /// Weight imbalance (max / mean of rank loads) under the old and the new assignment.
    pub imbalance_before: f64,
    pub imbalance_after: f64,
    /// Dynamic scheme's L_max - L_min over L_avg before the rebalance (all schemes report it).
    pub spread_before: f64,
    /// Particles that changed rank during the rebalancing rebuild.
    pub migrated_particles: u64,
    /// Cells that changed owner.
    pub moved_cells: u64,
    /// Wall time of the weights, the partitioner call and the new ghost maps (serial work).
    pub partition_s: f64,
    /// Slowest rank's CPU time packing, sending, receiving and sorting migrants.
    pub migration_s: f64,
    /// Slowest rank's CPU time building ghosts and neighbour lists after the migration.
    pub rebuild_s: f64,
    /// Particles (owned and ghosts, over all ranks) the rebuild binned.
    pub rebuilt_particles: u64,
    /// The most particles one rank sent or adopted, and the most one rank rebuilt (what
    /// the slowest rank's migration and rebuild times scale with).
    pub migrants_max: u64,
    pub rebuilt_max: u64,
    /// The event's modelled cost (cost model: partition, slowest rank's migration and
    /// rebuild), the counted counterpart of partition_s + migration_s + rebuild_s.
    pub counted_s: f64,
}

/// A rebalance decided by `Balancer::rebalance`: the new owner of every cell and its event.
#[derive(Clone, Debug)]
pub struct Rebalance {
    pub owner: Vec<u32>,
    pub event: LbEvent,
}

/// The balancer: a scheme, a weight model and a partitioner over a fixed grid of cells.
pub struct Balancer {
    pub scheme: Scheme,
    pub weights: Weights,
    pub ranks: usize,
    partitioner: Box<dyn Partitioner>,
    centres: Vec<[f64; 3]>,
    /// The face-adjacency graph of the cells (joined across the periodic faces), built only
    /// for the graph partitioners (METIS).
    graph: Option<CsrGraph>,
    at_step: u64,
    every_steps: u64,
    /// Cuts shared with other balancers of the same grid (replays of one trace).
    cuts: Option<Arc<CutCache>>,
}

impl Balancer {
    /// A balancer over the `dims` grid with cells of edges `size` (per axis) starting at `origin`,
    /// wrapping around the `periodic` axes; `dt` turns the scheme's times into steps.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        scheme: Scheme,
        weights: Weights,
        partitioner: &str,
        ranks: usize,
        dims: [usize; 3],
        origin: [f64; 3],
        size: [f64; 3],
        periodic: [bool; 3],
        dt: f64,
    ) -> Result<Self, PartitionError> {
        let partitioner = partitioners::by_name(partitioner)?;
        let centres = grid::grid_centres(dims, origin, size)?;
        let graph = if partitioner.name().starts_with("metis") {
            Some(grid::periodic_grid_graph(
                dims,
                grid::Stencil::Face6,
                periodic,
            )?)
        } else {
            None
        };
        // Rounded to whole steps; a balance at step 0 is the initial decomposition, so the
        // earliest rebalance is step 1.
        let steps = |t: f64| crate::util::steps_in(t, dt).max(1);
        let (at_step, every_steps) = match scheme {
            Scheme::None => (u64::MAX, u64::MAX),
            Scheme::Once { at } => (steps(at), u64::MAX),
            Scheme::Frequent { every }
            | Scheme::Dynamic { every, .. }
            | Scheme::CostAware { every } => (u64::MAX, steps(every)),
        };
        Ok(Balancer {
            scheme,
            weights,
            ranks,
            partitioner,
            centres,
            graph,
            at_step,
            every_steps,
            cuts: None,
        })
    }

    /// The same balancer taking its cuts from `cuts` when another balancer of the same grid
    /// computed them already (`cuts` module doc). The assignments are the same as without.
    pub fn with_cuts(mut self, cuts: Arc<CutCache>) -> Self {
        self.cuts = Some(cuts);
        self
    }

    pub fn partitioner_name(&self) -> &'static str {
        self.partitioner.name()
    }

    /// What the scheme asks for at `step`.
    pub fn due(&self, step: u64) -> Option<Due> {
        match self.scheme {
            Scheme::None => None,
            Scheme::Once { .. } => (step == self.at_step).then_some(Due::Balance("once")),
            Scheme::Frequent { .. } => step
                .is_multiple_of(self.every_steps)
                .then_some(Due::Balance("frequent")),
            Scheme::Dynamic { .. } | Scheme::CostAware { .. } => {
                step.is_multiple_of(self.every_steps).then_some(Due::Check)
            }
        }
    }

    /// Whether a `due` answer turns into a rebalance, given the current per-rank loads
    /// and (for the cost-aware scheme) the costs.
    pub fn decide(&self, due: Due, loads: &[f64], costs: Costs) -> Option<&'static str> {
        match (due, self.scheme) {
            (Due::Balance(r), _) => Some(r),
            (Due::Check, Scheme::Dynamic { threshold, .. }) => {
                dynamic_criterion(loads, threshold).then_some("dynamic")
            }
            (Due::Check, Scheme::CostAware { .. }) => {
                (costs.lost_s > costs.rebalance_s).then_some("cost-aware")
            }
            (Due::Check, _) => None,
        }
    }

    /// The balancing decision of `step`, whole: whether the scheme is due, whether the
    /// per-rank loads under `owner` (the current assignment) call for a rebalance, and if so
    /// the new assignment and its event. `counts` are the particles per cell now, `costs` what
    /// the cost-aware scheme weighs, `cell_costs` the cells' weights under `weight = "cost"`
    /// (ignored by the other weight models). The event's
    /// `partition_s` is the wall time of this call (weights, loads, partitioner); migration
    /// and rebuild are the caller's to fill in once the ranks have done them.
    pub fn rebalance(
        &self,
        step: u64,
        time: f64,
        counts: &[u32],
        owner: &[u32],
        costs: Costs,
        cell_costs: Option<&[f64]>,
    ) -> Result<Option<Rebalance>, PartitionError> {
        let Some(due) = self.due(step) else {
            return Ok(None);
        };
        let t0 = std::time::Instant::now();
        let weights = match (self.weights.model, cell_costs) {
            (WeightModel::Cost, Some(w)) => w.to_vec(),
            _ => self.weights.cells(counts),
        };
        let loads = rank_loads(owner, &weights, self.ranks);
        let Some(reason) = self.decide(due, &loads, costs) else {
            return Ok(None);
        };
        let (new_owner, _info) = self.partition(&weights, Some(owner))?;
        let after = rank_loads(&new_owner, &weights, self.ranks);
        let moved_cells = owner.iter().zip(&new_owner).filter(|(a, b)| a != b).count() as u64;
        let event = LbEvent {
            step,
            time,
            reason: reason.to_string(),
            imbalance_before: imbalance(&loads),
            imbalance_after: imbalance(&after),
            spread_before: spread(&loads),
            migrated_particles: 0,
            moved_cells,
            partition_s: t0.elapsed().as_secs_f64(),
            migration_s: 0.0,
            rebuild_s: 0.0,
            rebuilt_particles: 0,
            migrants_max: 0,
            rebuilt_max: 0,
            counted_s: 0.0,
        };
        Ok(Some(Rebalance {
            owner: new_owner,
            event,
        }))
    }

    /// The paper's "no balancing" baseline: cells split evenly by count (unit weights).
    pub fn initial(&self) -> Result<(Vec<u32>, PartitionInfo), PartitionError> {
        let w = vec![1.0; self.centres.len()];
        self.partition(&w, None)
    }

    /// Partitions the cells by `weights`; with `previous`, parts are relabelled to overlap it
    /// (so a rebalance migrates as little as possible).
    pub fn partition(
        &self,
        weights: &[f64],
        previous: Option<&[u32]>,
    ) -> Result<(Vec<u32>, PartitionInfo), PartitionError> {
        let Some(cache) = &self.cuts else {
            return self.cut(weights, previous);
        };
        // The cut before relabelling is what other callers can share; the relabelling to
        // `previous` is the same call the partitioner's own frame makes after its cut.
        let key = CutCache::key(self.partitioner.name(), self.ranks, weights);
        let start = std::time::Instant::now();
        let cut = match cache.get(&key) {
            Some(cut) => cut,
            None => {
                let (parts, info) = self.cut(weights, None)?;
                let cut = Arc::new(Cut { parts, info });
                cache.put(key, cut.clone());
                cut
            }
        };
        let mut info = cut.info.clone();
        let mut out = cut.parts.clone();
        if let Some(p) = previous.filter(|_| self.ranks > 1) {
            partitioners::quality::renumber_to_match(p, &mut out, self.ranks, weights)?;
            info.renumbered = true;
        }
        // The cut's measured time (this call's, or the call's that computed it) and the
        // lookup and relabelling of this call.
        info.elapsed = cut.info.elapsed + start.elapsed();
        Ok((out, info))
    }

    /// The partitioner's own call: the cut, relabelled to overlap `previous` when given.
    fn cut(
        &self,
        weights: &[f64],
        previous: Option<&[u32]>,
    ) -> Result<(Vec<u32>, PartitionInfo), PartitionError> {
        let mut problem = Problem::new(&self.centres, weights, self.ranks);
        if let Some(g) = &self.graph {
            problem = problem.with_graph(g.as_graph());
        }
        if let Some(p) = previous {
            problem = problem.with_previous(p);
        }
        let mut out = vec![0u32; self.centres.len()];
        let info = self.partitioner.partition(&problem, &mut out)?;
        Ok((out, info))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_follow_the_paper() {
        let lin = Weights {
            model: WeightModel::Linear,
            alpha: 50.0,
            beta: 1.0,
        };
        let quad = Weights {
            model: WeightModel::Quadratic,
            alpha: 3.0,
            beta: 1.0,
        };
        assert_eq!(lin.cells(&[0, 1, 4]), vec![1.0, 51.0, 201.0]);
        assert_eq!(quad.cells(&[0, 1, 4]), vec![1.0, 4.0, 49.0]);
    }

    #[test]
    fn loads_and_imbalance() {
        let l = rank_loads(&[0, 1, 1, 2], &[1.0, 2.0, 3.0, 6.0], 3);
        assert_eq!(l, vec![1.0, 5.0, 6.0]);
        assert_eq!(imbalance(&l), 6.0 / 4.0);
        assert_eq!(imbalance(&[0.0, 0.0]), 1.0);
    }
}
