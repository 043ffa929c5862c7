//! The one error type of the crate.
//!
//! Every partitioner checks its input before doing any work and answers bad input with one of
//! these variants, never with a panic: the DEM core turns them into messages at its edge.

use thiserror::Error;

/// Everything that can go wrong when partitioning or measuring a partition.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum PartitionError {
    /// An input slice does not have the length the cell count asks for.
    #[error("{what} has length {actual}, expected {expected}")]
    LenMismatch {
        /// Which input (`"weights"`, `"out"`, `"previous"`, ...).
        what: &'static str,
        /// The length it must have.
        expected: usize,
        /// The length it has.
        actual: usize,
    },
    /// `parts` was zero.
    #[error("the part count must be at least 1, got 0")]
    ZeroParts,
    /// More parts than cells: some part would have to be empty.
    #[error("cannot split {cells} cells into {parts} parts (need parts <= cells)")]
    TooManyParts {
        /// The part count asked for.
        parts: usize,
        /// The cell count.
        cells: usize,
    },
    /// More cells than the `u32` ids of the output can number.
    #[error("{cells} cells is more than the 2^32 - 1 a u32 cell index can address")]
    TooManyCells {
        /// The cell count.
        cells: usize,
    },
    /// A weight is negative, NaN or infinite.
    #[error("weight of cell {index} is {value}; weights must be finite and >= 0")]
    InvalidWeight {
        /// Cell index.
        index: usize,
        /// The offending value.
        value: f64,
    },
    /// The weights are finite but their sum overflows to infinity (scale them down).
    #[error("the weights sum to infinity; scale them down (largest is {max})")]
    WeightSumOverflow {
        /// The largest weight.
        max: f64,
    },
    /// A cell centre has a NaN or infinite coordinate.
    #[error("centre of cell {index} is {value:?}; coordinates must be finite")]
    InvalidCentre {
        /// Cell index.
        index: usize,
        /// The offending centre.
        value: [f64; 3],
    },
    /// A part id (in `previous` or in an assignment given to a quality function) is out of range.
    #[error("{what}[{index}] = {value} is not a part id below {parts}")]
    PartOutOfRange {
        /// Which input.
        what: &'static str,
        /// Cell index.
        index: usize,
        /// The offending id.
        value: u32,
        /// The part count it must stay below.
        parts: usize,
    },
    /// The CSR adjacency graph is malformed.
    #[error("bad adjacency graph: {reason}")]
    BadGraph {
        /// What is wrong, with the first offending position.
        reason: String,
    },
    /// The algorithm needs the adjacency graph and none was given.
    #[error("partitioner {algorithm} needs the cell adjacency graph (Problem::graph is None)")]
    GraphRequired {
        /// The partitioner's registry name.
        algorithm: &'static str,
    },
    /// The problem is too large for METIS's 32-bit indices.
    #[error("{what} = {value} does not fit METIS's 32-bit index type")]
    TooLargeForMetis {
        /// The quantity that overflows.
        what: &'static str,
        /// Its value.
        value: usize,
    },
    /// METIS itself returned an error code.
    #[error("METIS failed: {message}")]
    Metis {
        /// The error as METIS's bindings describe it.
        message: String,
    },
    /// A grid helper was asked for a grid whose cell or edge count overflows `usize`.
    #[error("grid {dims:?} is too large")]
    GridTooLarge {
        /// The requested cell counts per axis.
        dims: [usize; 3],
    },
    /// [`crate::by_name`] got a name it does not know.
    #[error("unknown partitioner \"{name}\"; valid: {}", crate::NAMES.join(", "))]
    UnknownPartitioner {
        /// The name asked for.
        name: String,
    },
    /// [`crate::by_name`] got a valid name whose implementation was compiled out.
    #[error("partitioner \"{name}\" is not available: this build of `partitioners` was made without the `{feature}` feature")]
    FeatureDisabled {
        /// The name asked for.
        name: String,
        /// The cargo feature that brings it.
        feature: &'static str,
    },
}
