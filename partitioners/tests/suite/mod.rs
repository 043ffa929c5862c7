//! Shared helpers for the test modules.

mod balance;
mod errors;
mod properties;
mod quality_fns;
mod sfc_curve;

use partitioners::grid::{grid_centres, grid_graph, Stencil};
use partitioners::{by_name, is_available, CsrGraph, PartitionInfo, Problem, NAMES};

/// The partitioners this build has (METIS ones only with the `metis` feature).
pub fn names() -> Vec<&'static str> {
    NAMES.iter().copied().filter(|n| is_available(n)).collect()
}

pub fn is_metis(name: &str) -> bool {
    name.starts_with("metis")
}

/// A regular grid: centres and 6-neighbour graph.
pub struct Grid {
    pub centres: Vec<[f64; 3]>,
    pub graph: CsrGraph,
}

impl Grid {
    pub fn new(dims: [usize; 3]) -> Self {
        Grid {
            centres: grid_centres(dims, [0.0; 3], [1.0; 3]).unwrap(),
            graph: grid_graph(dims, Stencil::Face6).unwrap(),
        }
    }
    pub fn cells(&self) -> usize {
        self.centres.len()
    }
    pub fn problem<'a>(&'a self, weights: &'a [f64], k: usize) -> Problem<'a> {
        Problem::new(&self.centres, weights, k).with_graph(self.graph.as_graph())
    }
}

/// Partitions with the named partitioner, panicking on error (tests of valid input).
pub fn run(name: &str, problem: &Problem) -> (Vec<u32>, PartitionInfo) {
    let mut out = vec![u32::MAX; problem.cells()];
    let info = by_name(name)
        .unwrap()
        .partition(problem, &mut out)
        .unwrap_or_else(|e| panic!("{name}: {e}"));
    (out, info)
}

/// Cells per part.
pub fn sizes(parts: &[u32], k: usize) -> Vec<usize> {
    partitioners::quality::part_sizes(parts, k).unwrap()
}
