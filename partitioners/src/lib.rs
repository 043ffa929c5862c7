//! Cell partitioners for domain decomposition, behind one trait.
//!
//! This crate knows cells and weights, never particles: the DEM core hands it the centres of its
//! background-grid cells, a non-negative work estimate per cell and (optionally) the cell
//! adjacency graph and the previous assignment, and gets back a part (rank) id per cell. Swapping
//! the partitioner is swapping a [`Partitioner`] trait object, usually obtained by name from
//! [`by_name`].
//!
//! # Partitioners
//!
//! | name | module | what it does |
//! | --- | --- | --- |
//! | `sfc-morton` | [`sfc`] | orders cells along the Morton (Z-order) curve of the octree of the bounding cube, cuts the order into `k` chunks of equal cumulative weight |
//! | `sfc-hilbert` | [`sfc`] | the same along the 3D Hilbert curve (better locality, smaller halos) |
//! | `rcb` | [`rcb`] | weighted recursive coordinate bisection along the longest extent, any `k` |
//! | `metis-kway` | `metis` | multilevel k-way partition of the cell graph (needs the graph and the `metis` feature) |
//! | `metis-recursive` | `metis` | multilevel recursive bisection of the cell graph (same needs) |
//!
//! Every partitioner checks its input first and answers bad input with a typed
//! [`PartitionError`], never a panic. Given [`Problem::previous`], every partitioner relabels
//! its parts to overlap the previous assignment as much as possible
//! ([`quality::renumber_to_match`]), so a rebalance migrates only what it must; the relabelling
//! is automatic and recorded in [`PartitionInfo::renumbered`].
//!
//! Quality is measured outside the partitioners, in [`quality`]: imbalance, cut edges, halo
//! cells, migration. [`grid`] builds centres and the CSR graph of a regular 3D grid of cells,
//! the DEM side's background grid.
//!
//! # References
//!
//! - G. M. Morton, *A computer oriented geodetic data base and a new technique in file
//!   sequencing*, IBM technical report, 1966 (the Z-order curve).
//! - D. Hilbert, *Über die stetige Abbildung einer Linie auf ein Flächenstück*, Math. Ann. 38,
//!   1891; J. Skilling, *Programming the Hilbert curve*, AIP Conf. Proc. 707, 2004 (the
//!   transpose algorithm used here).
//! - M. J. Berger and S. H. Bokhari, *A partitioning strategy for nonuniform problems on
//!   multiprocessors*, IEEE Trans. Computers C-36(5), 1987 (recursive coordinate bisection).
//! - G. Karypis and V. Kumar, *A fast and high quality multilevel scheme for partitioning
//!   irregular graphs*, SIAM J. Sci. Comput. 20(1), 1998 (METIS).
//! - C. Burstedde, L. C. Wilcox and O. Ghattas, *p4est: scalable algorithms for parallel
//!   adaptive mesh refinement on forests of octrees*, SIAM J. Sci. Comput. 33(3), 2011 (the
//!   weighted space-filling-curve partition Lethe uses).
//!
//! # Example
//!
//! ```
//! use partitioners::{by_name, grid, Problem};
//!
//! let dims = [8, 8, 8];
//! let centres = grid::grid_centres(dims, [0.0; 3], [1.0; 3]).unwrap();
//! let weights = vec![1.0; centres.len()];
//! let graph = grid::grid_graph(dims, grid::Stencil::Face6).unwrap();
//! let problem = Problem::new(&centres, &weights, 4).with_graph(graph.as_graph());
//! let mut parts = vec![0u32; centres.len()];
//! let info = by_name("sfc-hilbert").unwrap().partition(&problem, &mut parts).unwrap();
//! assert_eq!(info.algorithm, "sfc-hilbert");
//! assert!(parts.iter().all(|&p| p < 4));
//! ```

#![warn(missing_docs)]

mod error;
pub mod grid;
#[cfg(feature = "metis")]
pub mod metis;
pub mod quality;
pub mod rcb;
pub mod sfc;

use std::time::{Duration, Instant};

#[cfg(feature = "metis")]
pub use crate::metis::{Metis, MetisMethod};
pub use error::PartitionError;
pub use grid::CsrGraph;
pub use rcb::Rcb;
pub use sfc::{Curve, Sfc};

/// A cell adjacency graph in CSR form, borrowed.
///
/// The neighbours of cell `c` are `adjncy[xadj[c]..xadj[c + 1]]`; `xadj` has `cells + 1`
/// entries, starts at 0, never decreases and ends at `adjncy.len()`. Indices are `usize` to be
/// plain Rust slices the DEM side can index directly; the METIS adapter converts them to
/// METIS's 32-bit `idx_t` (and fails with [`PartitionError::TooLargeForMetis`] past `i32::MAX`).
/// The graph is meant to be undirected (each edge stored in both directions, no self-loops);
/// METIS checks that, the other partitioners ignore the graph beyond its shape.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Graph<'a> {
    /// Row offsets, `cells + 1` entries.
    pub xadj: &'a [usize],
    /// Concatenated neighbour lists.
    pub adjncy: &'a [usize],
}

impl<'a> Graph<'a> {
    /// The neighbours of `cell` (no bounds check beyond slicing; call on a validated graph).
    pub fn neighbours(&self, cell: usize) -> &'a [usize] {
        &self.adjncy[self.xadj[cell]..self.xadj[cell + 1]]
    }

    /// Checks the CSR shape for `cells` vertices: `xadj` length, monotone offsets, last offset,
    /// neighbour ids in range. O(cells + edges). Symmetry is not checked here.
    pub fn validate(&self, cells: usize) -> Result<(), PartitionError> {
        let bad = |reason: String| Err(PartitionError::BadGraph { reason });
        if self.xadj.len() != cells + 1 {
            return bad(format!(
                "xadj has length {}, expected cells + 1 = {}",
                self.xadj.len(),
                cells + 1
            ));
        }
        if self.xadj[0] != 0 {
            return bad(format!("xadj[0] = {}, expected 0", self.xadj[0]));
        }
        if let Some(i) = self.xadj.windows(2).position(|w| w[1] < w[0]) {
            return bad(format!(
                "xadj decreases at {}: {} > {}",
                i,
                self.xadj[i],
                self.xadj[i + 1]
            ));
        }
        if self.xadj[cells] != self.adjncy.len() {
            return bad(format!(
                "xadj[{cells}] = {} but adjncy has length {}",
                self.xadj[cells],
                self.adjncy.len()
            ));
        }
        if let Some(i) = self.adjncy.iter().position(|&v| v >= cells) {
            return bad(format!(
                "adjncy[{i}] = {} is not a cell index below {cells}",
                self.adjncy[i]
            ));
        }
        Ok(())
    }
}

/// One partitioning problem: what a [`Partitioner`] reads.
#[derive(Debug, Clone, Copy)]
pub struct Problem<'a> {
    /// Cell centres (any units; only their relative positions matter).
    pub centres: &'a [[f64; 3]],
    /// Work estimate per cell, finite and `>= 0`; same length as `centres`.
    pub weights: &'a [f64],
    /// The cell adjacency graph, required by METIS, used by nobody else.
    pub graph: Option<Graph<'a>>,
    /// The assignment in force before this call, if any; the result is relabelled to overlap it.
    /// Its ids need not be below `parts` (the part count may change between calls).
    pub previous: Option<&'a [u32]>,
    /// The part count `k`, `1 <= k <= cells`.
    pub parts: usize,
}

impl<'a> Problem<'a> {
    /// A problem without graph or previous assignment.
    pub fn new(centres: &'a [[f64; 3]], weights: &'a [f64], parts: usize) -> Self {
        Problem {
            centres,
            weights,
            graph: None,
            previous: None,
            parts,
        }
    }

    /// Adds the adjacency graph.
    pub fn with_graph(mut self, graph: Graph<'a>) -> Self {
        self.graph = Some(graph);
        self
    }

    /// Adds the previous assignment.
    pub fn with_previous(mut self, previous: &'a [u32]) -> Self {
        self.previous = Some(previous);
        self
    }

    /// The cell count.
    pub fn cells(&self) -> usize {
        self.centres.len()
    }

    /// Checks everything a partitioner relies on, in a fixed order (so one bad input always
    /// gives the same error): part count, lengths, weights (each, then their sum), centres,
    /// `parts <= cells`, and that
    /// cell ids fit the `u32` part-id space.
    ///
    /// The graph is not checked here: it is large (6 to 26 entries a cell) and only METIS reads
    /// it, so METIS checks it ([`Graph::validate`] plus symmetry) and the geometric partitioners
    /// ignore it, bad or not.
    ///
    /// Returns the bounding box `[lo, hi]` of the centres (computed in the same pass as their
    /// finiteness check, so the geometric partitioners need not read the centres twice).
    pub fn validate(&self, out: &[u32]) -> Result<[[f64; 3]; 2], PartitionError> {
        let n = self.cells();
        if self.parts == 0 {
            return Err(PartitionError::ZeroParts);
        }
        check_len("weights", n, self.weights.len())?;
        check_len("out", n, out.len())?;
        if let Some(prev) = self.previous {
            check_len("previous", n, prev.len())?;
        }
        check_weights(self.weights)?;
        if !self.weights.iter().sum::<f64>().is_finite() {
            return Err(PartitionError::WeightSumOverflow {
                max: self.weights.iter().cloned().fold(0.0, f64::max),
            });
        }
        // Branch-free so it vectorises: `0 * x` is 0 for finite x and NaN for NaN or +-inf,
        // and NaN survives the sum; plain comparisons compile to min/max instructions.
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        let mut poison = [0.0f64; 3];
        for c in self.centres {
            for a in 0..3 {
                poison[a] += 0.0 * c[a];
                lo[a] = if c[a] < lo[a] { c[a] } else { lo[a] };
                hi[a] = if c[a] > hi[a] { c[a] } else { hi[a] };
            }
        }
        if poison.iter().any(|&p| p != 0.0) {
            let index = self
                .centres
                .iter()
                .position(|c| !c.iter().all(|x| x.is_finite()))
                .unwrap_or(0);
            return Err(PartitionError::InvalidCentre {
                index,
                value: self.centres[index],
            });
        }
        if n > u32::MAX as usize {
            return Err(PartitionError::TooManyCells { cells: n });
        }
        if self.parts > n {
            return Err(PartitionError::TooManyParts {
                parts: self.parts,
                cells: n,
            });
        }
        Ok([lo, hi])
    }
}

/// Runs `f` with a thread-local scratch vector (emptied, capacity kept between calls).
///
/// Why: on the 2-core VM this project runs on, first touching fresh memory costs about
/// 2.5 us a page, 10 ms for the 16 MB of keys of a million cells, a fifth of the whole SFC
/// partition. Keeping the big temporaries per thread makes repeated rebalances page-fault free,
/// at the price of holding on to that memory (about 40 bytes a cell) in each thread that
/// partitioned.
pub(crate) fn with_scratch<T: 'static, R>(
    key: &'static std::thread::LocalKey<std::cell::Cell<Vec<T>>>,
    f: impl FnOnce(&mut Vec<T>) -> R,
) -> R {
    let mut v = key.take();
    v.clear();
    let r = f(&mut v);
    key.set(v);
    r
}

pub(crate) fn check_len(
    what: &'static str,
    expected: usize,
    actual: usize,
) -> Result<(), PartitionError> {
    if expected == actual {
        Ok(())
    } else {
        Err(PartitionError::LenMismatch {
            what,
            expected,
            actual,
        })
    }
}

pub(crate) fn check_weights(weights: &[f64]) -> Result<(), PartitionError> {
    // `!(w >= 0)` also catches NaN; infinity is caught by `is_finite`.
    match weights.iter().position(|&w| !(w >= 0.0 && w.is_finite())) {
        Some(index) => Err(PartitionError::InvalidWeight {
            index,
            value: weights[index],
        }),
        None => Ok(()),
    }
}

/// What the algorithm did, beyond the assignment itself.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum Detail {
    /// `k = 1`: every cell in part 0, no algorithm ran.
    SinglePart,
    /// A space-filling-curve partition.
    Sfc {
        /// Which curve.
        curve: Curve,
        /// Bits per axis of the quantised centres (the octree depth).
        bits_per_axis: u32,
        /// Whether the weights summed to zero and equal cell counts were used instead.
        zero_weight_fallback: bool,
    },
    /// A recursive coordinate bisection.
    Rcb {
        /// Depth of the bisection tree (`ceil(log2 k)`).
        levels: u32,
        /// Number of cuts made (`k - 1`).
        cuts: usize,
        /// Whether the weights summed to zero and equal cell counts were used instead.
        zero_weight_fallback: bool,
    },
    /// A METIS partition.
    Metis {
        /// `"kway"` or `"recursive"`.
        method: &'static str,
        /// The edge cut METIS reported (before any empty-part repair).
        edge_cut: i64,
        /// Factor applied to the `f64` weights before rounding to METIS's integers.
        weight_scale: f64,
        /// Parts METIS left empty.
        empty_parts: usize,
        /// Cells moved to fill those parts (one per empty part).
        repaired_cells: usize,
    },
}

/// What a partition call reports besides the assignment.
#[derive(Debug, Clone, PartialEq)]
pub struct PartitionInfo {
    /// The partitioner's registry name.
    pub algorithm: &'static str,
    /// Wall time of the whole call, validation and relabelling included.
    pub elapsed: Duration,
    /// Algorithm-specific metadata.
    pub detail: Detail,
    /// Whether the parts were relabelled to match [`Problem::previous`].
    pub renumbered: bool,
}

/// A partitioner: fills `out[c]` with the part in `0..problem.parts` of cell `c`.
///
/// Implementations validate the problem first ([`Problem::validate`]), never panic on bad
/// input, are deterministic (same problem, same output), leave no part empty, and relabel their
/// parts to match `problem.previous` when it is given.
pub trait Partitioner: Send + Sync {
    /// The registry name (one of [`NAMES`]).
    fn name(&self) -> &'static str;

    /// Partitions `problem`, writing one part id per cell into `out` (length `cells`).
    fn partition(
        &self,
        problem: &Problem,
        out: &mut [u32],
    ) -> Result<PartitionInfo, PartitionError>;
}

/// The bounding box `[lo, hi]` of a problem's centres, as [`Problem::validate`] returns it.
pub(crate) type Bbox = [[f64; 3]; 2];

/// One algorithm of this crate inside the frame every partition call shares (the
/// [`Partitioner`] impl below): start the clock, [`Problem::validate`], the algorithm's own
/// [`Algorithm::check`], the `k = 1` short cut (every cell in part 0, no algorithm run), then
/// [`Algorithm::cut`] and the relabelling to match [`Problem::previous`]. One frame, so every
/// partitioner refuses bad input in the same order and times the same span.
pub(crate) trait Algorithm: Send + Sync {
    /// The registry name, what [`Partitioner::name`] answers.
    fn registry_name(&self) -> &'static str;

    /// Checks of the algorithm's own input beyond [`Problem::validate`]; they run before the
    /// `k = 1` short cut, so bad input is refused whatever the part count.
    fn check(&self, _problem: &Problem) -> Result<(), PartitionError> {
        Ok(())
    }

    /// Fills `out` with a part in `0..k` per cell for a checked problem with `k >= 2`;
    /// `bbox` is the bounding box of its centres from the validation pass.
    fn cut(&self, problem: &Problem, bbox: Bbox, out: &mut [u32]) -> Outcome;
}

/// What [`Algorithm::cut`] gives the frame: the algorithm's detail, or why it failed.
pub(crate) type Outcome = Result<Detail, PartitionError>;

impl<A: Algorithm> Partitioner for A {
    fn name(&self) -> &'static str {
        self.registry_name()
    }

    fn partition(
        &self,
        problem: &Problem,
        out: &mut [u32],
    ) -> Result<PartitionInfo, PartitionError> {
        let start = Instant::now();
        let bbox = problem.validate(out)?;
        self.check(problem)?;
        let detail = if problem.parts == 1 {
            out.fill(0);
            Detail::SinglePart
        } else {
            self.cut(problem, bbox, out)?
        };
        let renumbered = match problem.previous {
            Some(prev) if problem.parts > 1 => {
                quality::renumber_to_match(prev, out, problem.parts, problem.weights)?;
                true
            }
            _ => false,
        };
        Ok(PartitionInfo {
            algorithm: self.registry_name(),
            elapsed: start.elapsed(),
            detail,
            renumbered,
        })
    }
}

/// Every registry name, in the order the docs list them (including the METIS ones, which
/// [`by_name`] refuses with [`PartitionError::FeatureDisabled`] when built without `metis`).
pub const NAMES: &[&str] = &[
    "sfc-morton",
    "sfc-hilbert",
    "rcb",
    "metis-kway",
    "metis-recursive",
];

/// Whether `name` can be built by [`by_name`] in this build.
pub fn is_available(name: &str) -> bool {
    by_name(name).is_ok()
}

/// The partitioner registered under `name`, with default settings.
///
/// ```
/// let err = partitioners::by_name("x").err().unwrap();
/// assert_eq!(
///     err.to_string(),
///     "unknown partitioner \"x\"; valid: sfc-morton, sfc-hilbert, rcb, metis-kway, metis-recursive"
/// );
/// ```
pub fn by_name(name: &str) -> Result<Box<dyn Partitioner>, PartitionError> {
    match name {
        "sfc-morton" => Ok(Box::new(Sfc {
            curve: Curve::Morton,
        })),
        "sfc-hilbert" => Ok(Box::new(Sfc {
            curve: Curve::Hilbert,
        })),
        "rcb" => Ok(Box::new(Rcb::default())),
        #[cfg(feature = "metis")]
        "metis-kway" => Ok(Box::new(Metis {
            method: MetisMethod::Kway,
            ..Metis::default()
        })),
        #[cfg(feature = "metis")]
        "metis-recursive" => Ok(Box::new(Metis {
            method: MetisMethod::Recursive,
            ..Metis::default()
        })),
        #[cfg(not(feature = "metis"))]
        "metis-kway" | "metis-recursive" => Err(PartitionError::FeatureDisabled {
            name: name.to_string(),
            feature: "metis",
        }),
        _ => Err(PartitionError::UnknownPartitioner {
            name: name.to_string(),
        }),
    }
}
