//! What can stop a run: numerical trouble, an insertion that cannot place its particles, an
//! output file that cannot be written, a partitioner failure, or a run that cannot start.

use crate::dem::NumericalError;

#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("numerical trouble: {0}")]
    Numerical(NumericalError),
    #[error("insertion failed: {0}")]
    Insertion(String),
    #[error("output failed: {0}")]
    Io(std::io::Error),
    #[error("partitioning failed: {0}")]
    Partition(partitioners::PartitionError),
    /// The run cannot start as asked (e.g. the transport's rank count is not `balance.ranks`).
    #[error("{0}")]
    Setup(String),
}
