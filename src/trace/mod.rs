//! Traces: the per-cell counted work of one trajectory, recorded once and replayed for any
//! balancing configuration. Because the decomposition never changes the physics (states
//! are bit-identical for every partitioner, scheme, weight and rank count), what a rank
//! would have to do under any owner map of the background cells follows from per-cell
//! counts of the one run: its particles are those of its cells, its pair slots those of
//! the cell pairs it touches (a pair across two ranks is computed on both), its ghosts the
//! particles of the cells around its own.
//!
//! A trace is a sequence of intervals of `trace.every` steps (the finest cadence at which a
//! replayed scheme can check its criterion or rebalance). Each interval holds sums over its
//! steps, per background cell and per pair of neighbouring cells, so that a linear cost
//! model applied to a rank's share of them is the rank's cost over the interval:
//! - per cell: particle-steps (particles whose cell at their last neighbour build is this
//!   one, summed over steps), wall contacts, particles binned at builds, and the particles
//!   in the cell now (at the interval's last step, for the balancer's weights);
//! - per cell pair (a cell with itself or with one of its 26 neighbours): pair slots summed
//!   over steps, touching contacts summed over steps, slots listed at builds; the pairs joined
//!   through a periodic face (a particle and another's image) apart, since each side of such
//!   a pair is computed by the rank holding it, also when one rank holds both;
//! - the moves: particles whose cell now differs from their cell at the last build, by
//!   (from, to) (for migration at a rebalance), and the moves between consecutive builds
//!   (the migration of the natural rebuilds);
//! - the neighbour builds of the interval.
//!
//! It knows cells and counts only (no particles, no ranks): `domain` fills the sums,
//! `replay` reads them. The file format is `file`'s.

pub mod file;

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Sums of one background cell over an interval.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct CellSums {
    /// Particles assigned to this cell (their cell at the last build), summed over steps.
    pub particle_steps: u64,
    /// Touching particle-wall contacts of those particles, summed over steps.
    pub wall_contacts: u64,
    /// Wall candidates of those particles tested (touching or not), summed over steps.
    pub wall_checks: u64,
    /// Particles of this cell binned at the interval's builds (summed over builds).
    pub binned: u64,
    /// Particles in the cell at the interval's last step (positions of then).
    pub now: u64,
}

/// Sums of one pair of cells (lower index first; equal for pairs inside one cell).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct PairSums {
    /// Listed pair slots, summed over steps.
    pub slot_steps: u64,
    /// Touching pairs, summed over steps.
    pub contacts: u64,
    /// Slots written into the lists at the interval's builds (summed over builds).
    pub listed: u64,
}

/// One interval of the trace: steps `first..=last`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Interval {
    pub first: u64,
    pub last: u64,
    /// Simulated time at `last`.
    pub time: f64,
    /// Neighbour builds in the interval (steps).
    pub builds: Vec<u64>,
    pub cells: BTreeMap<u32, CellSums>,
    pub pairs: BTreeMap<(u32, u32), PairSums>,
    /// The pairs joined through a periodic face, one side counted (as a pair across two
    /// ranks is): the rank holding each side computes it, so a replay books them on both
    /// cells' owners, twice on one owner of both.
    pub image_pairs: BTreeMap<(u32, u32), PairSums>,
    /// Particles by (cell at the last build, cell now) where the two differ.
    pub moves: BTreeMap<(u32, u32), u64>,
    /// Particles by (cell at the previous build, cell at this build) where the two differ,
    /// summed over the interval's builds: the migration of the natural rebuilds.
    pub build_moves: BTreeMap<(u32, u32), u64>,
}

impl Interval {
    pub fn steps(&self) -> u64 {
        self.last + 1 - self.first
    }

    /// Particles per cell now, dense over `n_cells` (the balancer's input).
    pub fn counts_now(&self, n_cells: usize) -> Vec<u32> {
        let mut out = vec![0u32; n_cells];
        for (&c, s) in &self.cells {
            out[c as usize] = s.now as u32;
        }
        out
    }

    /// The pair sums of pairs inside the box (`image` false) or through a periodic face.
    pub fn pairs_of(&mut self, image: bool) -> &mut BTreeMap<(u32, u32), PairSums> {
        if image {
            &mut self.image_pairs
        } else {
            &mut self.pairs
        }
    }

    /// Adds `other`'s sums (the same interval seen by another rank) to these.
    pub fn merge(&mut self, other: &Interval) {
        for (&c, s) in &other.cells {
            let e = self.cells.entry(c).or_default();
            e.particle_steps += s.particle_steps;
            e.wall_contacts += s.wall_contacts;
            e.wall_checks += s.wall_checks;
            e.binned += s.binned;
            e.now += s.now;
        }
        for (mine, theirs) in [
            (&mut self.pairs, &other.pairs),
            (&mut self.image_pairs, &other.image_pairs),
        ] {
            for (&k, s) in theirs {
                let e = mine.entry(k).or_default();
                e.slot_steps += s.slot_steps;
                e.contacts += s.contacts;
                e.listed += s.listed;
            }
        }
        for (&k, &n) in &other.moves {
            *self.moves.entry(k).or_default() += n;
        }
        for (&k, &n) in &other.build_moves {
            *self.build_moves.entry(k).or_default() += n;
        }
    }
}

/// What a trace was recorded from.
#[derive(Clone, Debug, PartialEq)]
pub struct Header {
    pub scene: String,
    /// The resolved scene document (canonical JSON) the trajectory came from.
    pub scene_doc: String,
    pub code_version: String,
    pub dt: f64,
    /// Steps per interval.
    pub every: u64,
    /// The background grid (the balancer's cells).
    pub dims: [usize; 3],
    pub origin: [f64; 3],
    /// The cell's edge along each axis.
    pub cell_size: [f64; 3],
    /// The scene's periodic axes: the grid wraps around them (a rank's ghosts and METIS's
    /// graph reach across those faces).
    pub periodic: [bool; 3],
    /// Steps of the run.
    pub steps: u64,
}

impl Header {
    pub fn n_cells(&self) -> usize {
        self.dims[0] * self.dims[1] * self.dims[2]
    }
}

/// A recorded trace: its header and its intervals in step order.
#[derive(Clone, Debug, PartialEq)]
pub struct Trace {
    pub header: Header,
    pub intervals: Vec<Interval>,
}
