//! METIS (Karypis & Kumar 1998) behind the [`Partitioner`] trait: the adapter.
//!
//! A small module that converts the CSR graph and the `f64` weights to METIS's 32-bit integers,
//! sets the options that make METIS deterministic, calls the C library (vendored build, through
//! the `metis` crate) and wraps its error codes. It also repairs the rare empty part METIS may
//! leave, because the rest of the project relies on every rank owning a cell.
//!
//! Only compiled with the `metis` cargo feature (on by default). Calls into METIS are
//! serialised by a process-wide mutex: METIS's random generator is global C state, and
//! concurrent calls would make each other's results depend on timing.
//!
//! # Weights
//!
//! METIS balances integer vertex weights. The `f64` weights are multiplied by
//! `scale = min(1e6 / max_weight, 2^28 / total_weight)` and rounded: the heaviest cell maps to
//! about a million (six significant digits for the balance) unless that would push the sum past
//! 2^28, which keeps METIS's internal sums (coarse vertex weights, part weights times the
//! imbalance tolerance) far from `i32` overflow. A positive weight never rounds to 0 but to at
//! least 1: a zero-weight vertex is free for METIS's balance, and a light-but-nonzero cell is
//! not free. Cells of weight exactly 0 stay 0 (METIS accepts them and places them for the cut
//! alone). If every weight is 0, unit weights are used (balance cell counts).

use std::sync::Mutex;

use ::metis as m;
use m::Idx;

use crate::{Algorithm, Bbox, Detail, Graph, Outcome, PartitionError, Problem};

/// Serialises calls into the C library (see the comment on GKlib's RNG in `Metis`'s cut).
static METIS_LOCK: Mutex<()> = Mutex::new(());

/// Which METIS algorithm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum MetisMethod {
    /// `METIS_PartGraphKway`: multilevel k-way (registry name `metis-kway`).
    #[default]
    Kway,
    /// `METIS_PartGraphRecursive`: multilevel recursive bisection (`metis-recursive`).
    Recursive,
}

/// METIS graph partitioner; needs [`Problem::graph`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Metis {
    /// The METIS algorithm.
    pub method: MetisMethod,
    /// The seed of METIS's random number generator: fixed, so the same input gives the same
    /// partition.
    pub seed: i32,
    /// METIS's load-imbalance tolerance in thousandths (`ufactor`, e.g. 30 means 1.03); `None`
    /// keeps METIS's default (30 for k-way, 1 for recursive bisection).
    pub ufactor: Option<i32>,
}

impl Default for Metis {
    fn default() -> Self {
        Metis {
            method: MetisMethod::Kway,
            seed: 1,
            ufactor: None,
        }
    }
}

impl Algorithm for Metis {
    fn registry_name(&self) -> &'static str {
        match self.method {
            MetisMethod::Kway => "metis-kway",
            MetisMethod::Recursive => "metis-recursive",
        }
    }

    /// The graph: present, of the CSR shape, undirected.
    fn check(&self, problem: &Problem) -> Result<(), PartitionError> {
        let graph = self.graph(problem)?;
        graph.validate(problem.cells())?;
        check_undirected(&graph, problem.cells())
    }

    fn cut(&self, problem: &Problem, _bbox: Bbox, out: &mut [u32]) -> Outcome {
        let graph = self.graph(problem)?;
        let n = problem.cells();
        let k = problem.parts;
        let fits = |what: &'static str, value: usize| -> Result<Idx, PartitionError> {
            Idx::try_from(value).map_err(|_| PartitionError::TooLargeForMetis { what, value })
        };
        fits("cells", n)?;
        fits("adjacency entries", graph.adjncy.len())?;
        let nparts = fits("parts", k)?;
        // Checked above: every offset and id fits an Idx.
        let xadj: Vec<Idx> = graph.xadj.iter().map(|&x| x as Idx).collect();
        let adjncy: Vec<Idx> = graph.adjncy.iter().map(|&x| x as Idx).collect();
        let (vwgt, weight_scale) = integer_weights(problem.weights)?;

        let mut g = m::Graph::new(1, nparts, &xadj, &adjncy)
            .map_err(|e| PartitionError::Metis {
                message: e.to_string(),
            })?
            .set_vwgt(&vwgt)
            .set_option(m::option::Seed(self.seed))
            .set_option(m::option::NCuts(1));
        if let Some(u) = self.ufactor {
            g = g.set_option(m::option::UFactor(u));
        }
        let mut part: Vec<Idx> = vec![0; n];
        let edge_cut = {
            // METIS seeds and draws from one process-global random generator (GKlib's), so two
            // calls running at once perturb each other's draws: results then depend on thread
            // timing. One call at a time keeps "same input, same output" (regression: the test
            // suite's parallel threads made metis-kway differ between two identical calls).
            let _guard = METIS_LOCK.lock().unwrap_or_else(|e| e.into_inner());
            match self.method {
                MetisMethod::Kway => g.part_kway(&mut part),
                MetisMethod::Recursive => g.part_recursive(&mut part),
            }
        }
        .map_err(|e| PartitionError::Metis {
            message: e.to_string(),
        })?;
        for (o, &p) in out.iter_mut().zip(&part) {
            *o = p as u32;
        }
        if let Some(bad) = out.iter().position(|&p| p as usize >= k) {
            return Err(PartitionError::Metis {
                message: format!("returned part {} for cell {bad}", part[bad]),
            });
        }
        let (empty_parts, repaired_cells) = repair_empty_parts(out, problem.weights, k);
        Ok(Detail::Metis {
            method: match self.method {
                MetisMethod::Kway => "kway",
                MetisMethod::Recursive => "recursive",
            },
            edge_cut: edge_cut as i64,
            weight_scale,
            empty_parts,
            repaired_cells,
        })
    }
}

impl Metis {
    /// The problem's graph, which METIS cannot do without.
    fn graph<'a>(&self, problem: &Problem<'a>) -> Result<Graph<'a>, PartitionError> {
        problem.graph.ok_or(PartitionError::GraphRequired {
            algorithm: self.registry_name(),
        })
    }
}

/// The METIS vertex weights and the scale used (see the module docs).
fn integer_weights(weights: &[f64]) -> Result<(Vec<Idx>, f64), PartitionError> {
    let max = weights.iter().cloned().fold(0.0, f64::max);
    let total: f64 = weights.iter().sum();
    if max == 0.0 {
        return Ok((vec![1; weights.len()], 0.0));
    }
    let scale = (1e6 / max).min((1u64 << 28) as f64 / total);
    let vwgt: Vec<Idx> = weights
        .iter()
        .map(|&w| {
            if w > 0.0 {
                ((w * scale).round() as Idx).max(1)
            } else {
                0
            }
        })
        .collect();
    // Rounding tiny weights up to 1 adds at most one per cell; refuse what still overflows.
    let sum: i64 = vwgt.iter().map(|&w| w as i64).sum();
    if sum > Idx::MAX as i64 / 2 {
        return Err(PartitionError::TooLargeForMetis {
            what: "total integer vertex weight",
            value: sum as usize,
        });
    }
    Ok((vwgt, scale))
}

/// METIS needs an undirected simple graph: every edge stored both ways, no self-loop, no
/// duplicate. O(cells + edges) with one transpose.
fn check_undirected(graph: &crate::Graph, n: usize) -> Result<(), PartitionError> {
    let bad = |reason: String| Err(PartitionError::BadGraph { reason });
    let mut mark = vec![usize::MAX; n];
    for u in 0..n {
        for &v in graph.neighbours(u) {
            if v == u {
                return bad(format!("cell {u} lists itself as a neighbour (self-loop)"));
            }
            if mark[v] == u {
                return bad(format!("cell {u} lists neighbour {v} twice"));
            }
            mark[v] = u;
        }
    }
    // Transpose by counting sort; for a symmetric graph the in-lists equal the out-lists.
    let mut start = vec![0usize; n + 1];
    for &v in graph.adjncy {
        start[v + 1] += 1;
    }
    for u in 0..n {
        let (indeg, outdeg) = (start[u + 1], graph.xadj[u + 1] - graph.xadj[u]);
        if indeg != outdeg {
            return bad(format!(
                "not symmetric: cell {u} has {outdeg} neighbours but appears in {indeg} lists"
            ));
        }
        start[u + 1] += start[u];
    }
    let mut fill = start.clone();
    let mut transposed = vec![0usize; graph.adjncy.len()];
    for u in 0..n {
        for &v in graph.neighbours(u) {
            transposed[fill[v]] = u;
            fill[v] += 1;
        }
    }
    mark.fill(usize::MAX);
    for v in 0..n {
        for &u in graph.neighbours(v) {
            mark[u] = v;
        }
        if let Some(&u) = transposed[start[v]..start[v + 1]]
            .iter()
            .find(|&&u| mark[u] != v)
        {
            return bad(format!(
                "not symmetric: cell {u} lists {v} but {v} does not list {u}"
            ));
        }
    }
    Ok(())
}

/// Gives each empty part one cell, taken from the part with the most cells (ties: the heavier,
/// then the lower id): its lightest cell (ties: the lowest index). One cell is the least change
/// that restores the invariant "every rank owns a cell"; it costs a little cut, which METIS
/// reports before the repair. Returns (empty parts found, cells moved).
fn repair_empty_parts(out: &mut [u32], weights: &[f64], k: usize) -> (usize, usize) {
    let mut sizes = vec![0usize; k];
    let mut loads = vec![0.0f64; k];
    for (&p, &w) in out.iter().zip(weights) {
        sizes[p as usize] += 1;
        loads[p as usize] += w;
    }
    let empty: Vec<usize> = (0..k).filter(|&p| sizes[p] == 0).collect();
    let mut moved = 0;
    for &e in &empty {
        let donor = (0..k)
            .max_by(|&a, &b| {
                sizes[a]
                    .cmp(&sizes[b])
                    .then(loads[a].total_cmp(&loads[b]))
                    .then(b.cmp(&a))
            })
            .unwrap_or(0);
        if sizes[donor] < 2 {
            break; // cannot happen when cells >= k
        }
        let cell = (0..out.len())
            .filter(|&c| out[c] as usize == donor)
            .min_by(|&a, &b| weights[a].total_cmp(&weights[b]).then(a.cmp(&b)));
        if let Some(c) = cell {
            out[c] = e as u32;
            sizes[donor] -= 1;
            sizes[e] += 1;
            loads[donor] -= weights[c];
            loads[e] += weights[c];
            moved += 1;
        }
    }
    (empty.len(), moved)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn integer_weights_keep_light_cells_nonzero_and_sums_small() {
        let (v, scale) = integer_weights(&[0.0, 1e-9, 0.5, 1.0]).unwrap();
        assert_eq!(v, vec![0, 1, 500_000, 1_000_000]);
        assert_eq!(scale, 1e6);
        // A million equal cells: the sum budget (2^28), not the 1e6 cap, sets the scale.
        let (v, _) = integer_weights(&vec![3.0; 1_000_000]).unwrap();
        assert_eq!(v[0], 268);
        // All zero: unit weights.
        assert_eq!(integer_weights(&[0.0; 3]).unwrap().0, vec![1, 1, 1]);
    }

    #[test]
    fn empty_parts_get_the_lightest_cell_of_the_largest_part() {
        let mut out = vec![0, 0, 0, 1, 1];
        let w = [3.0, 1.0, 2.0, 1.0, 1.0];
        assert_eq!(repair_empty_parts(&mut out, &w, 4), (2, 2));
        // Part 0 (3 cells) gives cell 1 (weight 1) to part 2; then parts 0 and 1 have two
        // cells each and part 0 is heavier, so it gives cell 2 to part 3.
        assert_eq!(out, vec![0, 2, 3, 1, 1]);
        let mut full = vec![0, 1, 2];
        assert_eq!(repair_empty_parts(&mut full, &[1.0; 3], 3), (0, 0));
    }
}
