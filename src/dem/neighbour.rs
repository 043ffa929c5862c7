//! Neighbour search and contact history: a cell grid plus Verlet lists with a skin.
//!
//! Layout, chosen so forces never depend on where particles sit in memory:
//! - a build finds every owned particle's row of neighbours (owned or ghost), sorted by the
//!   partners' place in the order of the force sums (`dem::order`: order key, then id), and
//!   makes the pair slots from the rows; only the slots are kept (the rows serve the build);
//! - each pair is computed once per rank, oriented lower id first: an owned pair from the row
//!   of its later particle, an owned-ghost pair from the owned particle's row (then the
//!   other rank computes the same pair from identical inputs, in the same orientation);
//! - the slots are listed in order of (later end, earlier end), and the force pass adds each
//!   pair's result to both its particles as it goes, so a particle's force is a sum in its
//!   partners' order (its earlier partners at its own turn, then the later ones at theirs),
//!   whatever the memory order, the rank count or the list length;
//! - only touching pairs are summed, and a pair that stops touching forgets its history, so
//!   the physics does not depend on which non-touching pairs the list happens to hold;
//! - only touching pairs hold a history: a slot that touches has an entry
//!   (`Contacts::entry`) in the spring arrays, taken when it starts touching and given back
//!   when it stops (a build gives the carried contacts theirs in slot order, so the force
//!   pass reads the springs as a stream); every apart slot reads entry 0, which holds zeros.
//!   On a settled bed about two of three listed pairs touch, so the apart third costs 4
//!   bytes instead of a 24-byte spring (48 with a rolling spring).
//!
//! History survives rebuilds and migrations as `HistoryRows`: per owned particle, its active
//! contacts keyed by partner id (or wall index), exported before a rebuild and merged back in.

use super::contact::History;
use super::memory::{part, total, Part};
use super::order;
use super::particles::{Particles, V3};
use super::periodic::{Periodic, CODES, NO_SHIFT};
use super::walls::{Wall, WallFrame};

/// A uniform grid of cells over a box, with a cell edge per axis. Positions outside are
/// clamped to the edge cells, which keeps the search correct (only slower) for a particle that
/// strays.
#[derive(Clone, Debug)]
pub struct CellGrid {
    pub origin: V3,
    /// The cell's edge along each axis.
    pub size: V3,
    pub dims: [usize; 3],
}

impl CellGrid {
    /// Cells of at least `min_size` along every axis tiling [lo, hi] exactly: along each axis
    /// as many as fit whole, stretched to the axis's extent (an axis shorter than `min_size`
    /// gets one cell of `min_size`). Positions at or beyond the last cell's start clamp into
    /// it, so along a periodic axis the cells tile [lo, hi) and a cell next to the face always
    /// neighbours the cells across it. A size per axis, not one cubic size: a cubic cell is
    /// set by the axis that forces the largest cell, which leaves a thin axis (a periodic
    /// slice) fewer cells than its length allows.
    pub fn new(lo: V3, hi: V3, min_size: f64) -> Self {
        let ext = hi - lo;
        let mut dims = [1usize; 3];
        let mut size = V3::repeat(min_size);
        for k in 0..3 {
            let mut n = ((ext[k] / min_size).floor() as usize).max(1);
            // The quotient can round below min_size by an ulp: a cell must never be smaller
            // than the cutoff it was asked for (the search looks one cell away only).
            while n > 1 && ext[k] / (n as f64) < min_size {
                n -= 1;
            }
            dims[k] = n;
            size[k] = (ext[k] / n as f64).max(min_size);
        }
        CellGrid {
            origin: lo,
            size,
            dims,
        }
    }
    /// Cubic cells of at least `min_size` covering [lo, hi], the edge set by the axis that
    /// forces the largest cell (the last cell along the other axes may stick out past hi): the
    /// sample cells of a mixing index, where equal cubes are the convention.
    pub fn cubic(lo: V3, hi: V3, min_size: f64) -> Self {
        let ext = hi - lo;
        let mut dims = [1usize; 3];
        for k in 0..3 {
            dims[k] = ((ext[k] / min_size).floor() as usize).max(1);
        }
        let size = (0..3)
            .map(|k| ext[k] / dims[k] as f64)
            .fold(min_size, f64::max);
        for k in 0..3 {
            dims[k] = ((ext[k] / size).ceil() as usize).max(1);
        }
        CellGrid {
            origin: lo,
            size: V3::repeat(size),
            dims,
        }
    }
    pub fn n_cells(&self) -> usize {
        self.dims[0] * self.dims[1] * self.dims[2]
    }
    #[inline(always)]
    pub fn coords(&self, x: &V3) -> [usize; 3] {
        let mut c = [0usize; 3];
        for k in 0..3 {
            let f = ((x[k] - self.origin[k]) / self.size[k]).floor();
            c[k] = if f <= 0.0 {
                0
            } else {
                (f as usize).min(self.dims[k] - 1)
            };
        }
        c
    }
    #[inline(always)]
    pub fn index(&self, c: [usize; 3]) -> usize {
        (c[2] * self.dims[1] + c[1]) * self.dims[0] + c[0]
    }
    #[inline(always)]
    pub fn cell_of(&self, x: &V3) -> usize {
        self.index(self.coords(x))
    }
}

/// Contact history of owned particles, compact and keyed by identity, so it can follow a
/// particle through a memory reorder or a migration. Row `i` belongs to owned slot `i`.
#[derive(Clone, Debug, Default)]
pub struct HistoryRows {
    pub start: Vec<u32>,
    pub partner: Vec<u64>,
    pub hist: Vec<History>,
    pub wall_start: Vec<u32>,
    pub wall: Vec<u16>,
    pub wall_hist: Vec<History>,
}

/// One particle's history, detached for migration.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ParticleHistory {
    pub contacts: Vec<(u64, History)>,
    pub walls: Vec<(u16, History)>,
}

impl HistoryRows {
    pub fn empty(n: usize) -> Self {
        HistoryRows {
            start: vec![0; n + 1],
            wall_start: vec![0; n + 1],
            ..Default::default()
        }
    }
    pub fn rows(&self) -> usize {
        self.start.len() - 1
    }
    pub fn row(&self, i: usize) -> ParticleHistory {
        let (a, b) = (self.start[i] as usize, self.start[i + 1] as usize);
        let (c, d) = (self.wall_start[i] as usize, self.wall_start[i + 1] as usize);
        ParticleHistory {
            contacts: (a..b).map(|k| (self.partner[k], self.hist[k])).collect(),
            walls: (c..d).map(|k| (self.wall[k], self.wall_hist[k])).collect(),
        }
    }
    pub fn push_row(&mut self, h: &ParticleHistory) {
        for &(p, x) in &h.contacts {
            self.partner.push(p);
            self.hist.push(x);
        }
        self.start.push(self.partner.len() as u32);
        for &(w, x) in &h.walls {
            self.wall.push(w);
            self.wall_hist.push(x);
        }
        self.wall_start.push(self.wall.len() as u32);
    }
    /// Drops the rows whose flag is set, keeping the order of the rest (the same selection as
    /// `Particles::remove_owned`).
    pub fn remove_rows(&self, remove: &[bool]) -> HistoryRows {
        let keep: Vec<usize> = (0..self.rows()).filter(|&i| !remove[i]).collect();
        self.permute(&keep)
    }
    /// New row `k` takes old row `perm[k]` (the same permutation as `Particles::permute_owned`).
    pub fn permute(&self, perm: &[usize]) -> HistoryRows {
        let mut out = HistoryRows {
            start: Vec::with_capacity(perm.len() + 1),
            partner: Vec::with_capacity(self.partner.len()),
            hist: Vec::with_capacity(self.hist.len()),
            wall_start: Vec::with_capacity(perm.len() + 1),
            wall: Vec::with_capacity(self.wall.len()),
            wall_hist: Vec::with_capacity(self.wall_hist.len()),
        };
        out.start.push(0);
        out.wall_start.push(0);
        // Whole rows copied as slices: no per-row allocation (a million rows at a rebuild).
        for &k in perm {
            let (a, b) = (self.start[k] as usize, self.start[k + 1] as usize);
            out.partner.extend_from_slice(&self.partner[a..b]);
            out.hist.extend_from_slice(&self.hist[a..b]);
            out.start.push(out.partner.len() as u32);
            let (c, d) = (self.wall_start[k] as usize, self.wall_start[k + 1] as usize);
            out.wall.extend_from_slice(&self.wall[c..d]);
            out.wall_hist.extend_from_slice(&self.wall_hist[c..d]);
            out.wall_start.push(out.wall.len() as u32);
        }
        out
    }
}

/// The Verlet lists and per-pair slots of one particle store.
#[derive(Clone, Debug, Default)]
pub struct Contacts {
    /// The owned count the lists were built for (`None` before the first build): a store
    /// whose count changed since has no valid slots (`export_history`).
    built_for: Option<usize>,
    /// Pairs to compute: (lower-id slot, higher-id slot); slot index = position here, in
    /// order of (later end, earlier end) in the order of the sums: the pass streams through
    /// the later ends, and the earlier ones it reads lie behind it, streamed in already.
    pub pairs: Vec<(u32, u32)>,
    /// Per slot, the image code (`dem::periodic`) of the higher-id particle relative to the
    /// lower-id one, `NO_SHIFT` for none: the force loop takes `d = (x_hi + offsets[code]) -
    /// x_lo`. A byte, not the 24-byte shift itself: the pass streams this array at every
    /// step (it was the largest of a periodic bed's structures). Empty without periodic axes.
    pub image: Vec<u8>,
    /// The displacement of each image code (`Periodic::offset`, exact), indexed by code;
    /// empty without periodic axes.
    pub offsets: Vec<V3>,
    /// Per entry (`entry`), the tangential spring (`History::tangential`); entry 0 zeros.
    pub tangential: Vec<V3>,
    /// Per entry, the EPSD rolling spring (`History::rolling`), only when `spring`; empty
    /// otherwise, where no law of the table writes it and it would stay zero (24 bytes a
    /// contact saved). `history` and `set_history` read and write both as one `History`.
    pub rolling: Vec<V3>,
    /// Whether a law of the table keeps a rolling spring (`PairTable::keeps_rolling_spring`):
    /// set by `Store::build` before the lists are built.
    pub spring: bool,
    /// Per slot, its entry in `tangential` and `rolling` while it touches (taken when it
    /// starts, given back when it stops), 0 while apart: entry 0 is never given out and holds
    /// zeros (`is_active`, `history`).
    pub entry: Vec<u32>,
    /// Entries given back since the build, taken again first (last in, first out).
    free: Vec<u32>,
    /// Wall candidates of owned slot i: wall_start[i]..wall_start[i+1], sorted by wall index.
    pub wall_start: Vec<u32>,
    pub wall: Vec<u16>,
    /// Per wall candidate, the tangential and (only when `spring`) the rolling spring.
    pub wall_tangential: Vec<V3>,
    pub wall_rolling: Vec<V3>,
    pub wall_active: Vec<bool>,
    /// The particles the force pass first meets far from where it is in memory, with the
    /// slot where it does: (slot, particle), in slot order; empty on a store of fewer than
    /// `FETCH_FROM` particles, and the force pass fetches ahead exactly when it is not (the
    /// one place the size is decided). The distance tests fetch these particles' positions
    /// and radii into the cache a block of slots ahead (`forces`): the hardware's own
    /// prefetch follows only the arrays' streams, and on a store larger than the caches each
    /// of these is a wait for memory otherwise.
    pub far: Vec<(u32, u32)>,
    /// The touching slots of the current force pass, in slot order (`forces`' first pass
    /// writes it, its kernel reads it); kept to avoid allocating at every step.
    pub touching: Vec<u32>,
    /// Scratch for the build, kept to avoid allocating at every rebuild.
    cell_start: Vec<u32>,
    cell_items: Vec<u32>,
    row_scratch: Vec<(u32, u32)>,
}

/// Stores of at least this many particles (owned and ghost) fetch ahead what the pair pass
/// will read (`Contacts::far`, `forces`); smaller ones do not. The fetches pay once the
/// arrays (about 330 bytes a particle) outgrow the caches: on the collapsing scaling bed
/// (README, Benchmarks) the force stage 9 % faster at 1e6 particles and 8 % at 3e5, but 2 %
/// slower at 1e5 and 1-8 % at 1e4 (the settled bed's 8 %), where every line is in cache
/// already and a fetch is only an instruction more. The settled dense bed of 1e5 particles
/// (33 MB, the last-level cache's size) gains, timed beside the 1e4 and 1e6 beds in one
/// process (`examples/flat_cost.rs`): from 2e5 to 5e4 took its ratio to the 1e4 bed from
/// 1.15-1.39 to 1.18-1.23 (five interleaved pairs of runs), hence 5e4, above the settled 1e4
/// beds.
pub const FETCH_FROM: usize = 50_000;

/// How far (in particles) from the particle whose turn it is the pass may first meet
/// another before it counts as far (`Contacts::far`): closer ones are in lines the arrays'
/// streams have just brought in.
const NEAR: usize = 32;

/// Counters of one build, for the work accounting.
#[derive(Clone, Copy, Debug, Default)]
pub struct BuildStats {
    pub pair_checks: u64,
    pub entries: u64,
}

impl Contacts {
    /// Builds the lists for all owned particles of `p` (ghosts included as partners), with
    /// `range(i, j) = r_i + r_j + skin`, and merges `history` (rows aligned with owned slots).
    #[allow(clippy::too_many_arguments)]
    pub fn build(
        &mut self,
        p: &Particles,
        grid: &CellGrid,
        skin: f64,
        walls: &[Wall],
        frames: &[WallFrame],
        history: &HistoryRows,
        images: Option<(&Periodic, &[u8])>,
    ) -> BuildStats {
        let n = p.len();
        let n_owned = p.n_owned;
        // Ghosts seen across a periodic face are binned and tested at their image position;
        // their stored position stays their owner's (the force loop applies the slot's shift).
        let imaged: Vec<V3>;
        let pos: &[V3] = match images {
            None => &p.pos,
            Some((per, codes)) => {
                assert_eq!(codes.len(), n - n_owned, "one image code per ghost");
                imaged = p
                    .pos
                    .iter()
                    .enumerate()
                    .map(|(j, x)| match j.checked_sub(n_owned).map(|g| codes[g]) {
                        Some(c) if c != NO_SHIFT => x + per.offset(c),
                        _ => *x,
                    })
                    .collect();
                &imaged
            }
        };
        assert_eq!(
            history.rows(),
            n_owned,
            "history rows must match owned particles"
        );
        let mut stats = BuildStats::default();

        // Bin every particle (owned and ghost) by cell: a counting sort, stable in slot order,
        // over the cells of the store's own bounding box only. A rank holds a small piece of
        // the domain: sizing the bins by the whole grid would charge every rank a cost that
        // grows with the domain instead of with its own particles.
        let global: Vec<[usize; 3]> = pos.iter().map(|x| grid.coords(x)).collect();
        let mut lo = [usize::MAX; 3];
        let mut hi = [0usize; 3];
        for c in &global {
            for k in 0..3 {
                lo[k] = lo[k].min(c[k]);
                hi[k] = hi[k].max(c[k]);
            }
        }
        if global.is_empty() {
            lo = [0; 3];
        }
        let local = CellGrid {
            origin: grid.origin
                + V3::new(lo[0] as f64, lo[1] as f64, lo[2] as f64).component_mul(&grid.size),
            size: grid.size,
            dims: [0, 1, 2].map(|k| hi[k].saturating_sub(lo[k]) + 1),
        };
        let grid = &local;
        let nc = grid.n_cells();
        self.cell_start.clear();
        self.cell_start.resize(nc + 1, 0);
        let cells: Vec<u32> = global
            .iter()
            .map(|c| grid.index([c[0] - lo[0], c[1] - lo[1], c[2] - lo[2]]) as u32)
            .collect();
        for &c in &cells {
            self.cell_start[c as usize + 1] += 1;
        }
        for c in 0..nc {
            self.cell_start[c + 1] += self.cell_start[c];
        }
        self.cell_items.clear();
        self.cell_items.resize(n, 0);
        {
            let mut fill = self.cell_start.clone();
            for (i, &c) in cells.iter().enumerate() {
                self.cell_items[fill[c as usize] as usize] = i as u32;
                fill[c as usize] += 1;
            }
        }

        // Every particle's place in the order of the force sums (`dem::order`): rows are
        // sorted by it and the slots come in it.
        let place = order::places(p, images.map(|(_, codes)| codes));

        // The rows (each owned particle's partners, both ends of a pair listing each other)
        // and each row entry's slot (`src`) serve only this build: the slots are made from
        // them and the carried history merged through them. Between builds nothing reads
        // them (`export_history` and the ghosts in use come from the slots), so they are not
        // kept: about 64 bytes a particle on a settled bed, held only while a build runs.
        let mut row_start: Vec<u32> = Vec::with_capacity(n_owned + 1);
        let mut nbr: Vec<u32> = Vec::new();
        row_start.push(0);
        let [dx, dy, dz] = grid.dims;
        for (i, g) in global.iter().enumerate().take(n_owned) {
            let xi = pos[i];
            let ri = p.radius[i];
            let idi = p.id[i];
            // The same cell the particle was binned in (not recomputed from the local origin,
            // whose rounding could differ at a cell face).
            let c = [g[0] - lo[0], g[1] - lo[1], g[2] - lo[2]];
            self.row_scratch.clear();
            for z in c[2].saturating_sub(1)..=(c[2] + 1).min(dz - 1) {
                for y in c[1].saturating_sub(1)..=(c[1] + 1).min(dy - 1) {
                    let base = (z * dy + y) * dx;
                    let x0 = c[0].saturating_sub(1);
                    let x1 = (c[0] + 1).min(dx - 1);
                    let a = self.cell_start[base + x0] as usize;
                    let b = self.cell_start[base + x1 + 1] as usize;
                    for &j in &self.cell_items[a..b] {
                        let j = j as usize;
                        if j == i {
                            continue;
                        }
                        stats.pair_checks += 1;
                        let reach = ri + p.radius[j] + skin;
                        if (pos[j] - xi).norm_squared() < reach * reach {
                            self.row_scratch.push((place[j], j as u32));
                        }
                    }
                }
            }
            self.row_scratch.sort_unstable();
            for &(_, j) in &self.row_scratch {
                debug_assert_ne!(p.id[j as usize], idi, "two particles share id {idi}");
                nbr.push(j);
            }
            row_start.push(nbr.len() as u32);
        }
        stats.entries = nbr.len() as u64;

        // Slots: one per pair this store computes (each owned pair once, each owned-ghost pair
        // from the owned row), oriented lower id first (the orientation every rank computes
        // in), and listed in order of (later end, earlier end): a pair comes at the turn of
        // its later particle, before its entries with later partners. Each particle's sum
        // runs in its partners' order either way (earlier partners at its own turn, later
        // ones at theirs); this way round the pass streams through the particles it reaches
        // and reads the other ends behind it, in lines it has just brought in, where the
        // other way round it read them ahead of itself, each a wait for memory on a store
        // larger than the caches (README, Benchmarks). An owned particle's turn lists its
        // row's earlier partners; a ghost's turn, the owned particles before it whose rows
        // hold it, gathered here first (the rows visited in order, so each ghost's list comes
        // out in order).
        let n_ghost = n - n_owned;
        let mut ghost_start = vec![0u32; n_ghost + 1];
        let before = |k: usize, i: usize, nbr: &[u32]| place[nbr[k] as usize] < place[i];
        for i in 0..n_owned {
            for k in row_start[i] as usize..row_start[i + 1] as usize {
                let j = nbr[k] as usize;
                if j >= n_owned && !before(k, i, &nbr) {
                    ghost_start[j - n_owned + 1] += 1;
                }
            }
        }
        for g in 0..n_ghost {
            ghost_start[g + 1] += ghost_start[g];
        }
        // The store's particles in order.
        let mut at = vec![0u32; n];
        for (j, &r) in place.iter().enumerate() {
            at[r as usize] = j as u32;
        }
        let mut ghost_items = vec![(0u32, 0u32); ghost_start[n_ghost] as usize];
        {
            let mut fill = ghost_start.clone();
            for i in at.iter().map(|&x| x as usize).filter(|&x| x < n_owned) {
                for k in row_start[i] as usize..row_start[i + 1] as usize {
                    let j = nbr[k] as usize;
                    if j >= n_owned && !before(k, i, &nbr) {
                        let g = j - n_owned;
                        ghost_items[fill[g] as usize] = (k as u32, i as u32);
                        fill[g] += 1;
                    }
                }
            }
        }
        self.pairs.clear();
        let mut src = vec![u32::MAX; nbr.len()];
        for &x in &at {
            let x = x as usize;
            let add = |src: &mut [u32], pairs: &mut Vec<(u32, u32)>, k: usize, i: usize| {
                src[k] = pairs.len() as u32;
                let j = nbr[k];
                pairs.push(if p.id[i] < p.id[j as usize] {
                    (i as u32, j)
                } else {
                    (j, i as u32)
                });
            };
            if x < n_owned {
                for k in row_start[x] as usize..row_start[x + 1] as usize {
                    if before(k, x, &nbr) {
                        add(&mut src, &mut self.pairs, k, x);
                    }
                }
            } else {
                let g = x - n_owned;
                for &(k, i) in &ghost_items[ghost_start[g] as usize..ghost_start[g + 1] as usize] {
                    add(&mut src, &mut self.pairs, k as usize, i as usize);
                }
            }
        }
        // The earlier side of an owned pair reads the later side's slot.
        for i in 0..n_owned {
            for k in row_start[i] as usize..row_start[i + 1] as usize {
                if src[k] == u32::MAX {
                    let j = nbr[k] as usize;
                    let row = &nbr[row_start[j] as usize..row_start[j + 1] as usize];
                    // Rows are sorted by place; find i in j's row by its place.
                    let pos = row
                        .binary_search_by(|&m| place[m as usize].cmp(&place[i]))
                        .expect("neighbour lists are symmetric");
                    src[k] = src[row_start[j] as usize + pos];
                }
            }
        }

        self.far.clear();
        if n >= FETCH_FROM {
            self.far = far_particles(&self.pairs, &place, n_owned);
        }

        self.image.clear();
        self.offsets.clear();
        if let Some((per, codes)) = images {
            // Slot (a, b), a the lower id: b's image relative to a's. One of them is owned
            // (no shift); a ghost's code maps its owner's position next to the owned one.
            let code = |s: u32| {
                (s as usize)
                    .checked_sub(n_owned)
                    .map_or(NO_SHIFT, |g| codes[g])
            };
            self.offsets.extend((0..CODES).map(|k| per.offset(k)));
            self.image.extend(self.pairs.iter().map(|&(a, b)| {
                let (ca, cb) = (code(a), code(b));
                if cb != NO_SHIFT {
                    cb
                } else if ca != NO_SHIFT {
                    Periodic::opposite(ca)
                } else {
                    NO_SHIFT
                }
            }));
        }

        let np = self.pairs.len();
        self.tangential.clear();
        self.tangential.push(V3::zeros());
        self.rolling.clear();
        if self.spring {
            self.rolling.push(V3::zeros());
        }
        // Every slot starts apart, reading entry 0 (zeros); the carried contacts take entries
        // below, in slot order, so that the pair pass reads the springs as one stream (taken
        // in row order, a pair found in its earlier end's row got an entry far behind the
        // stream on a store larger than the caches).
        self.entry.clear();
        self.entry.resize(np, 0);
        self.free.clear();

        // Merge the carried history into the computing slots (a history row is sorted by
        // partner id, `export_history`): each slot's carried row first, through the rows.
        const NONE: u32 = u32::MAX;
        let mut carried_at = vec![NONE; np];
        for i in 0..n_owned {
            let (ha, hb) = (history.start[i] as usize, history.start[i + 1] as usize);
            if ha == hb {
                continue;
            }
            let carried = &history.partner[ha..hb];
            for k in row_start[i] as usize..row_start[i + 1] as usize {
                let pid = p.id[nbr[k] as usize];
                if let Ok(h) = carried.binary_search(&pid) {
                    let s = src[k] as usize;
                    // The lower-id side's row, or the owned side of a pair with a ghost.
                    let j = nbr[k] as usize;
                    let computes = p.id[i] < p.id[j] || j >= n_owned;
                    if computes && carried_at[s] == NONE {
                        carried_at[s] = (ha + h) as u32;
                    }
                }
            }
        }
        for (s, &h) in carried_at.iter().enumerate() {
            if h != NONE {
                self.start(s);
                self.set_history(s, &history.hist[h as usize]);
            }
        }
        drop(carried_at);

        // Wall candidates.
        self.wall_start.clear();
        self.wall.clear();
        self.wall_tangential.clear();
        self.wall_rolling.clear();
        self.wall_active.clear();
        self.wall_start.push(0);
        for i in 0..n_owned {
            let (ha, hb) = (
                history.wall_start[i] as usize,
                history.wall_start[i + 1] as usize,
            );
            let mut h = ha;
            for (w, wall) in walls.iter().enumerate() {
                if wall.gap(&frames[w], &p.pos[i], p.radius[i]) < skin {
                    let w = w as u16;
                    while h < hb && history.wall[h] < w {
                        h += 1;
                    }
                    let carried = h < hb && history.wall[h] == w;
                    self.wall.push(w);
                    let h = if carried {
                        history.wall_hist[h]
                    } else {
                        History::default()
                    };
                    self.wall_tangential.push(h.tangential);
                    if self.spring {
                        self.wall_rolling.push(h.rolling);
                    }
                    self.wall_active.push(carried);
                }
            }
            self.wall_start.push(self.wall.len() as u32);
        }
        self.built_for = Some(n_owned);
        self.trim();
        stats
    }

    /// Returns the slack a build left to the allocator: a vector grown by doubling holds up to
    /// twice its length (after a restart or as a bed settles and its lists shrink), so each list
    /// whose capacity exceeds its length by more than an eighth is cut to a sixteenth above
    /// it. A copy of a list at a rebuild that found it much too large; nothing otherwise.
    fn trim(&mut self) {
        fn cut_to<T>(v: &mut Vec<T>, len: usize) {
            if v.capacity() > len + len / 8 + 16 {
                v.shrink_to(len + len / 16);
            }
        }
        fn cut<T>(v: &mut Vec<T>) {
            let len = v.len();
            cut_to(v, len);
        }
        cut(&mut self.pairs);
        cut(&mut self.image);
        cut(&mut self.entry);
        // Contacts that start touching before the next build take entries beyond the carried
        // ones: a sixteenth more room now, so that the first of them does not double the arrays.
        cut(&mut self.tangential);
        self.tangential.reserve_exact(self.tangential.len() / 16);
        cut(&mut self.rolling);
        self.rolling.reserve_exact(self.rolling.len() / 16);
        cut(&mut self.free);
        cut(&mut self.wall_start);
        cut(&mut self.wall);
        cut(&mut self.wall_tangential);
        cut(&mut self.wall_rolling);
        cut(&mut self.wall_active);
        cut(&mut self.far);
        // The touching list holds the last force pass's touching slots (the next pass finds
        // about as many).
        cut(&mut self.touching);
    }

    /// The active contacts of every owned particle, keyed by partner id / wall index: each
    /// touching slot goes to the row of each of its owned ends (both of an owned pair, the
    /// owned one of a pair with a ghost), a row sorted by partner id.
    pub fn export_history(&self, p: &Particles) -> HistoryRows {
        let n_owned = p.n_owned;
        if self.built_for != Some(n_owned) {
            // No lists built yet (or the store changed since): nothing is in contact.
            return HistoryRows::empty(n_owned);
        }
        let mut out = HistoryRows::empty(n_owned);
        let active = || {
            self.pairs
                .iter()
                .zip(&self.entry)
                .filter(|&(_, &e)| e != 0)
                .map(|(&(a, b), &e)| (a as usize, b as usize, e as usize))
        };
        for (a, b, _) in active() {
            for i in [a, b] {
                if i < n_owned {
                    out.start[i + 1] += 1;
                }
            }
        }
        for i in 0..n_owned {
            out.start[i + 1] += out.start[i];
        }
        let mut row: Vec<(u64, History)> =
            vec![(0, History::default()); out.start[n_owned] as usize];
        let mut fill = out.start.clone();
        for (a, b, e) in active() {
            let h = springs_at(&self.tangential, &self.rolling, self.spring, e);
            for (i, j) in [(a, b), (b, a)] {
                if i < n_owned {
                    row[fill[i] as usize] = (p.id[j], h);
                    fill[i] += 1;
                }
            }
        }
        for i in 0..n_owned {
            row[out.start[i] as usize..out.start[i + 1] as usize].sort_unstable_by_key(|r| r.0);
        }
        (out.partner, out.hist) = row.into_iter().unzip();
        for i in 0..n_owned {
            for k in self.wall_start[i] as usize..self.wall_start[i + 1] as usize {
                if self.wall_active[k] {
                    out.wall.push(self.wall[k]);
                    out.wall_hist.push(self.wall_history(k));
                }
            }
            out.wall_start[i + 1] = out.wall.len() as u32;
        }
        out
    }

    /// The image shift of slot `s`'s higher-id particle relative to its lower-id one (zero for
    /// a pair without a face between them); None without periodic axes.
    pub fn shift(&self, s: usize) -> Option<V3> {
        self.image.get(s).map(|&k| self.offsets[k as usize])
    }

    /// Each list's and slot array's bytes (`dem::memory`), the build's scratch included.
    pub fn memory(&self) -> Vec<Part> {
        vec![
            part("contacts.pairs", &self.pairs),
            part("contacts.image", &self.image),
            part("contacts.offsets", &self.offsets),
            part("contacts.tangential", &self.tangential),
            part("contacts.rolling", &self.rolling),
            part("contacts.entry", &self.entry),
            part("contacts.free", &self.free),
            part("contacts.wall_start", &self.wall_start),
            part("contacts.wall", &self.wall),
            part("contacts.wall_tangential", &self.wall_tangential),
            part("contacts.wall_rolling", &self.wall_rolling),
            part("contacts.wall_active", &self.wall_active),
            part("contacts.far", &self.far),
            part("contacts.touching", &self.touching),
            part("contacts.cell_start", &self.cell_start),
            part("contacts.cell_items", &self.cell_items),
            part("contacts.row_scratch", &self.row_scratch),
        ]
    }

    /// Bytes held by the lists and slots.
    pub fn bytes(&self) -> usize {
        total(&self.memory())
    }

    /// Whether slot `s` touched at the last force pass (or carries history since the build).
    #[inline(always)]
    pub fn is_active(&self, s: usize) -> bool {
        self.entry[s] != 0
    }

    /// Slot `s` starts touching, without history: it takes an entry, a given-back one first
    /// (its springs zeroed). The arrays grow
    /// by a sixteenth when full, not by doubling: they hold the contacts of one build, and on
    /// a settled bed a build's contacts change little.
    #[inline]
    pub fn start(&mut self, s: usize) {
        debug_assert_eq!(self.entry[s], 0, "slot {s} already touches");
        let e = match self.free.pop() {
            Some(e) => {
                let i = e as usize;
                let zero = History::default();
                set_springs_at(
                    &mut self.tangential,
                    &mut self.rolling,
                    self.spring,
                    i,
                    &zero,
                );
                e
            }
            None => {
                fn grow<T>(v: &mut Vec<T>, x: T) {
                    if v.len() == v.capacity() {
                        v.reserve_exact(v.len() / 16 + 16);
                    }
                    v.push(x);
                }
                let e = self.tangential.len();
                grow(&mut self.tangential, V3::zeros());
                if self.spring {
                    grow(&mut self.rolling, V3::zeros());
                }
                e as u32
            }
        };
        self.entry[s] = e;
    }

    /// Slot `s` stops touching: its entry is given back and it reads entry 0 (zeros).
    #[inline]
    pub fn stop(&mut self, s: usize) {
        let e = self.entry[s];
        debug_assert_ne!(e, 0, "slot {s} does not touch");
        self.free.push(e);
        self.entry[s] = 0;
    }

    /// Slot `s`'s history (the rolling spring zero without `spring`; zeros while apart).
    #[inline(always)]
    pub fn history(&self, s: usize) -> History {
        springs_at(
            &self.tangential,
            &self.rolling,
            self.spring,
            self.entry[s] as usize,
        )
    }

    /// Stores slot `s`'s history (the rolling spring only with `spring`: without, every law
    /// leaves it zero). Only a touching slot has a history (`start` first).
    #[inline(always)]
    pub fn set_history(&mut self, s: usize, h: &History) {
        let e = self.entry[s] as usize;
        debug_assert_ne!(e, 0, "slot {s} does not touch");
        set_springs_at(&mut self.tangential, &mut self.rolling, self.spring, e, h);
    }

    /// Wall candidate `k`'s history, as `history`.
    #[inline(always)]
    pub fn wall_history(&self, k: usize) -> History {
        springs_at(&self.wall_tangential, &self.wall_rolling, self.spring, k)
    }

    /// Stores wall candidate `k`'s history, as `set_history`.
    #[inline(always)]
    pub fn set_wall_history(&mut self, k: usize, h: &History) {
        set_springs_at(
            &mut self.wall_tangential,
            &mut self.wall_rolling,
            self.spring,
            k,
            h,
        );
    }
}

/// Where the force pass meets a particle far from the particles it is streaming through
/// (`Contacts::far`): the first slot that holds it, when the owned particle whose turn it is
/// (the slot's later end in the order of the sums, `place`, or the last owned one's turn
/// before a ghost's) lies more than `NEAR` particles away in memory. Listed at the later
/// ends' turns, the other ends lie behind the pass, met there first already; what is left
/// is mostly the particles with no earlier partner, first met at a later one's turn.
pub(crate) fn far_particles(
    pairs: &[(u32, u32)],
    place: &[u32],
    n_owned: usize,
) -> Vec<(u32, u32)> {
    let mut far = Vec::new();
    let mut seen = vec![false; place.len()];
    let mut turn = 0usize;
    for (s, &(a, b)) in pairs.iter().enumerate() {
        let (a, b) = (a as usize, b as usize);
        let later = if place[a] < place[b] { b } else { a };
        if later < n_owned {
            turn = later;
        }
        for x in [a, b] {
            if !seen[x] {
                seen[x] = true;
                if x.abs_diff(turn) > NEAR {
                    far.push((s as u32, x as u32));
                }
            }
        }
    }
    far
}

/// The history at `i` of a pair of spring arrays (tangential, and rolling only with `spring`).
#[inline(always)]
fn springs_at(tangential: &[V3], rolling: &[V3], spring: bool, i: usize) -> History {
    History {
        tangential: tangential[i],
        rolling: if spring { rolling[i] } else { V3::zeros() },
    }
}

/// Stores `h` at `i` of a pair of spring arrays, as `springs_at` reads it.
#[inline(always)]
fn set_springs_at(tangential: &mut [V3], rolling: &mut [V3], spring: bool, i: usize, h: &History) {
    tangential[i] = h.tangential;
    if spring {
        rolling[i] = h.rolling;
    }
}
