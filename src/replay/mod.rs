//! Replay: a balancing configuration evaluated on a recorded trace, without simulating.
//! Because the decomposition never changes the physics, one trajectory serves every
//! partitioner, weight, scheme and rank count: the real `Balancer` (and so the real
//! partitioner) runs on the recorded per-cell particle counts at the scheme's decision
//! points, and each rank's counted work per interval follows from the cells it owns:
//! - owned particles, wall contacts and binned particles: its cells' sums;
//! - ghosts: the particles of the cells around its own (the one-cell halo);
//! - pair slots, contacts and listed slots: every cell pair with a cell of its own (a pair
//!   across two ranks is computed on both);
//! - migrants: particles that moved between cells of different ranks from one build to
//!   the next.
//!
//! The cost model turns those counts into seconds, the slowest rank per interval is the
//! counted time, and a rebalance costs the model's partition, migration and rebuild.
//!
//! What replay cannot capture: communication time and waiting (it models the work, not
//! the network), cache effects of a rank's size (the model is linear), and the shift of
//! the neighbour-build schedule a rebalance causes (a rebalance rebuilds the lists, after
//! which the next natural build comes later than in the recorded run; replay keeps the
//! recorded builds). Within an interval the slowest rank is taken over the interval's sums
//! (the neighbour builds' and the other stages' apart), where a live run takes it step by
//! step: on packing-quick, 20 configurations at 8 to 64 ranks replay within 0.25 % of their
//! live counted times.

use crate::balance::cuts::CutCache;
use crate::balance::{imbalance, Balancer, Costs, LbEvent, WeightModel};
use crate::config::scene::Balance;
use crate::cost::{CostModel, Counts, Feature, Stage};
use crate::dem::neighbour::CellGrid;
use crate::dem::periodic::Periodic;
use crate::dem::V3;
use crate::domain::Decomposition;
use crate::trace::{Interval, Trace};
use serde::Serialize;
use std::sync::Arc;

/// The figures of one replayed configuration (the counted fields of `dembal sim`'s summary).
#[derive(Clone, Debug, Serialize)]
pub struct ReplaySummary {
    pub scene: String,
    pub ranks: usize,
    pub partitioner: String,
    pub steps: u64,
    pub intervals: usize,
    /// Steps per counting window: the trace's interval.
    pub counted_window_steps: u64,
    /// Sum over intervals of the slowest rank's modelled seconds, plus the balancing
    /// events' modelled cost.
    pub counted_parallel_s: f64,
    /// The events' modelled cost (partition + slowest rank's migration and rebuild).
    pub counted_lb_s: f64,
    pub lb_count: usize,
    /// Replay's balancing time is the modelled one (`counted_lb_s`); the partitioner's
    /// measured wall time on this machine is `lb_partition_measured_s`.
    pub lb_time_s: f64,
    pub lb_partition_measured_s: f64,
    /// Sum over intervals of the slowest over the mean rank's modelled seconds.
    pub imbalance_mean: f64,
    /// The same (a replay's imbalance is the counted one), under the name of `dembal sim`'s
    /// counted figure, so tables mixing both compare like with like.
    pub counted_imbalance_mean: f64,
    /// The largest interval's slowest over mean.
    pub imbalance_max: f64,
    pub migrated_particles: u64,
    /// Wall seconds the replay took.
    pub replay_wall_s: f64,
}

pub struct ReplayOutcome {
    pub summary: ReplaySummary,
    pub lb_events: Vec<LbEvent>,
}

/// The background grid of the trace.
pub fn trace_grid(trace: &Trace) -> CellGrid {
    let h = &trace.header;
    CellGrid {
        origin: V3::new(h.origin[0], h.origin[1], h.origin[2]),
        size: V3::from(h.cell_size),
        dims: h.dims,
    }
}

/// One rank's counted work of `iv` under `decomp`, for every rank.
fn rank_counts(iv: &Interval, decomp: &Decomposition) -> Vec<Counts> {
    let ranks = decomp.ranks;
    let mut out = vec![Counts::zero(); ranks];
    for c in &mut out {
        c[Feature::Steps] = iv.steps() as f64;
    }
    for (&cell, s) in &iv.cells {
        let r = decomp.owner[cell as usize] as usize;
        let o = &mut out[r];
        o[Feature::Owned] += s.particle_steps as f64;
        o[Feature::WallContacts] += s.wall_contacts as f64;
        o[Feature::WallChecks] += s.wall_checks as f64;
        o[Feature::Binned] += s.binned as f64;
        for &g in decomp.halo(cell as usize) {
            let o = &mut out[g as usize];
            o[Feature::Ghosts] += s.particle_steps as f64;
            o[Feature::Binned] += s.binned as f64;
        }
    }
    let pairs = iv.pairs.iter().map(|p| (p, false));
    for ((&(a, b), s), image) in pairs.chain(iv.image_pairs.iter().map(|p| (p, true))) {
        let ra = decomp.owner[a as usize] as usize;
        let rb = decomp.owner[b as usize] as usize;
        // A pair across two ranks is computed on both; one through a periodic face on the
        // holder of each side, twice on a rank that holds both.
        for r in [Some(ra), (image || rb != ra).then_some(rb)]
            .into_iter()
            .flatten()
        {
            let o = &mut out[r];
            o[Feature::PairChecks] += s.slot_steps as f64;
            o[Feature::Contacts] += s.contacts as f64;
            o[Feature::Listed] += s.listed as f64;
        }
    }
    for (r, &p) in decomp.peers.iter().enumerate() {
        out[r][Feature::Peers] += p as f64 * iv.steps() as f64;
    }
    for (&(from, to), &n) in &iv.build_moves {
        let (rf, rt) = (
            decomp.owner[from as usize] as usize,
            decomp.owner[to as usize] as usize,
        );
        if rf != rt {
            out[rf][Feature::Migrants] += n as f64;
            out[rt][Feature::Migrants] += n as f64;
        }
    }
    out
}

/// What a rebalance from `old` to `new` at the end of `iv` moves and rebuilds, per rank:
/// (particles sent or adopted, particles owned plus ghosts after).
fn rebalance_work(iv: &Interval, old: &[u32], new: &Decomposition) -> (Vec<f64>, Vec<f64>, u64) {
    let ranks = new.ranks;
    let (mut migrants, mut rebuilt) = (vec![0.0; ranks], vec![0.0; ranks]);
    let mut moved = 0u64;
    let mut arrived: std::collections::BTreeMap<u32, u64> = Default::default();
    let mut book = |from_rank: u32, to_rank: u32, n: u64| {
        if from_rank != to_rank {
            migrants[from_rank as usize] += n as f64;
            migrants[to_rank as usize] += n as f64;
            moved += n;
        }
    };
    // A particle's rank now is the owner of its cell at the last build; after the
    // rebalance it is the new owner of its cell now.
    for (&(from, to), &n) in &iv.moves {
        *arrived.entry(to).or_default() += n;
        book(old[from as usize], new.owner[to as usize], n);
    }
    for (&c, s) in &iv.cells {
        let stayed = s.now.saturating_sub(arrived.get(&c).copied().unwrap_or(0));
        book(old[c as usize], new.owner[c as usize], stayed);
        rebuilt[new.owner[c as usize] as usize] += s.now as f64;
        for &g in new.halo(c as usize) {
            rebuilt[g as usize] += s.now as f64;
        }
    }
    (migrants, rebuilt, moved)
}

/// Replays `balance` on `trace` with `model`.
pub fn replay(
    trace: &Trace,
    balance: &Balance,
    model: &CostModel,
) -> Result<ReplayOutcome, String> {
    replay_with_cuts(trace, balance, model, None)
}

/// [`replay`], taking the partitioner's cuts from `cuts` where another replay of the same
/// trace computed them (`balance::cuts`): the same figures, in less time when many
/// configurations share weights (a sweep). The cache must serve one trace's grid only.
pub fn replay_with_cuts(
    trace: &Trace,
    balance: &Balance,
    model: &CostModel,
    cuts: Option<&Arc<CutCache>>,
) -> Result<ReplayOutcome, String> {
    let start = std::time::Instant::now();
    let h = &trace.header;
    let grid = trace_grid(trace);
    let mut balancer = Balancer::new(
        balance.scheme,
        balance.weights,
        &balance.partitioner,
        balance.ranks,
        grid.dims,
        h.origin,
        grid.size.into(),
        h.periodic,
        h.dt,
    )
    .map_err(|e| e.to_string())?;
    if let Some(c) = cuts {
        balancer = balancer.with_cuts(c.clone());
    }
    // Every step the scheme is due at must close an interval of the trace: the trace holds
    // what happened up to its interval ends and nothing in between.
    let ends: std::collections::BTreeSet<u64> = trace.intervals.iter().map(|i| i.last).collect();
    if let Some(s) = (1..=h.steps).find(|&s| balancer.due(s).is_some() && !ends.contains(&s)) {
        return Err(format!(
            "the scheme is due at step {s}, inside an interval of the trace (intervals of \
             {} steps): its times must be multiples of the trace's interval, {} s",
            h.every,
            h.every as f64 * h.dt
        ));
    }
    let (owner, _) = balancer.initial().map_err(|e| e.to_string())?;
    // The grid wraps where the scene did: ghosts across a periodic face count as the run's.
    let hi = grid.origin
        + grid.size.component_mul(&V3::new(
            grid.dims[0] as f64,
            grid.dims[1] as f64,
            grid.dims[2] as f64,
        ));
    let periodic = Periodic::new(h.periodic, (grid.origin, hi));
    let mut decomp = Decomposition::with_periodic(grid.clone(), balance.ranks, owner, periodic);
    let n_cells = grid.n_cells();
    let (mut slowest, mut mean, mut imb_max) = (0.0, 0.0, 1.0f64);
    let (mut counted_lb, mut measured_partition, mut migrated) = (0.0, 0.0, 0u64);
    let mut events = Vec::new();
    let b = &model.balance;
    let event_cost = |migrants: f64, rebuilt: f64| {
        b.partition_seconds(&balance.partitioner, n_cells as f64, balance.ranks as f64)
            .unwrap_or(0.0)
            + b.migration_seconds(migrants)
            + b.rebuild_seconds(rebuilt)
    };
    let mut lost = 0.0;
    // The cells' work since the last check, for the cost weight.
    let mut since_check = Interval::default();
    let mut steps_since_check = 0;
    for iv in &trace.intervals {
        let counts = rank_counts(iv, &decomp);
        let costs: Vec<f64> = counts.iter().map(|c| model.step_cost(c)).collect();
        // The builds are a few steps of the interval with their own slowest rank: the
        // neighbour stage's slowest rank and the other stages' slowest rank are taken
        // apart (a live run takes the slowest rank of every step).
        let build: Vec<f64> = counts
            .iter()
            .map(|c| model.stage_cost(Stage::Neighbour, c))
            .collect();
        let fold = |v: &mut dyn Iterator<Item = f64>| v.fold(0.0, f64::max);
        let max = fold(&mut costs.iter().zip(&build).map(|(c, b)| c - b))
            + fold(&mut build.iter().copied());
        let avg = costs.iter().sum::<f64>() / costs.len() as f64;
        slowest += max;
        mean += avg;
        imb_max = imb_max.max(imbalance(&costs));
        lost += max - avg;
        let counts = iv.counts_now(n_cells);
        let particles: u64 = iv.cells.values().map(|s| s.now).sum();
        let (m, r) = crate::balance::predicted_rebalance(
            events.last(),
            particles as f64 / balance.ranks as f64,
        );
        let costs = Costs {
            lost_s: lost,
            rebalance_s: event_cost(m, r),
        };
        let cell_costs = if balance.weights.model == WeightModel::Cost {
            since_check.merge(iv);
            steps_since_check += iv.steps();
            balancer.due(iv.last).map(|_| {
                let w = crate::cost::cell_costs(&since_check, steps_since_check, model, n_cells);
                since_check = Interval::default();
                steps_since_check = 0;
                w
            })
        } else {
            None
        };
        let decision = balancer
            .rebalance(
                iv.last,
                iv.time,
                &counts,
                &decomp.owner,
                costs,
                cell_costs.as_deref(),
            )
            .map_err(|e| e.to_string())?;
        if let Some(rb) = decision {
            let old = std::mem::take(&mut decomp.owner);
            decomp = Decomposition::with_periodic(grid.clone(), balance.ranks, rb.owner, periodic);
            let (mig, reb, moved) = rebalance_work(iv, &old, &decomp);
            let most = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
            let mut ev = rb.event;
            ev.migrated_particles = moved;
            ev.rebuilt_particles = reb.iter().sum::<f64>() as u64;
            ev.migrants_max = most(&mig) as u64;
            ev.rebuilt_max = most(&reb) as u64;
            ev.counted_s = event_cost(most(&mig), most(&reb));
            lost = 0.0;
            counted_lb += ev.counted_s;
            measured_partition += ev.partition_s;
            migrated += moved;
            events.push(ev);
        }
    }
    let summary = ReplaySummary {
        scene: h.scene.clone(),
        ranks: balance.ranks,
        partitioner: balancer.partitioner_name().to_string(),
        steps: h.steps,
        intervals: trace.intervals.len(),
        counted_window_steps: h.every,
        counted_parallel_s: slowest + counted_lb,
        counted_lb_s: counted_lb,
        lb_count: events.len(),
        lb_time_s: counted_lb,
        lb_partition_measured_s: measured_partition,
        imbalance_mean: if mean > 0.0 { slowest / mean } else { 1.0 },
        counted_imbalance_mean: if mean > 0.0 { slowest / mean } else { 1.0 },
        imbalance_max: imb_max,
        migrated_particles: migrated,
        replay_wall_s: start.elapsed().as_secs_f64(),
    };
    Ok(ReplayOutcome {
        summary,
        lb_events: events,
    })
}

/// The scene of a trace with `sets` applied (only `balance.*` keys may change: anything
/// else would be another trajectory), resolved and checked against the trace's grid.
pub fn scene_of(
    trace: &Trace,
    file: &str,
    sets: &[String],
) -> Result<crate::config::Scene, String> {
    for s in sets {
        let key = s.split('=').next().unwrap_or("").trim();
        if !key.starts_with("balance.") || key == "balance.cell_size" {
            return Err(format!(
                "{file}: --set {s}: a replay can change only balance keys (not \
                 balance.cell_size, the trace's grid): every other key is another trajectory"
            ));
        }
    }
    let doc: toml::Value = serde_json::from_str(&trace.header.scene_doc)
        .map_err(|e| format!("{file}: the trace's scene document does not read: {e}"))?;
    let text = toml::to_string(&doc).map_err(|e| format!("{file}: {e}"))?;
    let scene = crate::config::scene::parse_scene(file, &text, sets).map_err(|e| e.to_string())?;
    let grid = trace_grid(trace);
    let b = &scene.balance;
    let g = scene.phys.grid(b.cell_size);
    if g.dims != grid.dims || g.size != grid.size {
        return Err(format!(
            "{file}: the scene's background grid {:?} x {:?} m is not the trace's {:?} x {:?} m",
            g.dims,
            <[f64; 3]>::from(g.size),
            grid.dims,
            <[f64; 3]>::from(grid.size)
        ));
    }
    Ok(scene)
}
