//! The cost weight (`balance.weight = "cost"`): each background cell weighs what its own
//! counted work costs per step under the cost model, averaged over the last balancing
//! interval. The "calibrated weight" neither the paper's linear and quadratic models nor
//! Lethe's have: a cell of colliding particles weighs more than a cell of falling ones.

use super::{CellCounts, CostModel};
use crate::trace::Interval;

/// Weight of a cell with nothing in it, in modelled microseconds per step: small, so empty
/// space costs nearly nothing, but not zero, so no partitioner sees a part of zero weight.
const EMPTY_CELL: f64 = 1e-3;

/// The cost weight of every one of `n_cells` cells from the sums of `iv` over `steps` steps,
/// in modelled microseconds per step. A pair between two cells is shared half and half; a
/// pair through a periodic face is computed once from each side, so each cell has all of it.
pub fn cell_costs(iv: &Interval, steps: u64, model: &CostModel, n_cells: usize) -> Vec<f64> {
    let per = 1.0 / steps.max(1) as f64;
    let mut work = vec![CellCounts::default(); n_cells];
    for (&c, s) in &iv.cells {
        let w = &mut work[c as usize];
        w.particles += s.particle_steps as f64 * per;
        w.wall_contacts += s.wall_contacts as f64 * per;
        w.wall_checks += s.wall_checks as f64 * per;
    }
    let pairs = iv.pairs.iter().map(|p| (p, false));
    for ((&(a, b), s), image) in pairs.chain(iv.image_pairs.iter().map(|p| (p, true))) {
        let (slots, contacts) = (s.slot_steps as f64 * per, s.contacts as f64 * per);
        let (share, sides) = match (image, a == b) {
            (true, _) => (1.0, 2),
            (false, true) => (1.0, 1),
            (false, false) => (0.5, 2),
        };
        for c in [a, b].iter().take(sides) {
            let w = &mut work[*c as usize];
            w.pair_checks += share * slots;
            w.contacts += share * contacts;
        }
    }
    work.iter()
        .map(|w| 1e6 * model.cell_weight(w) + EMPTY_CELL)
        .collect()
}
