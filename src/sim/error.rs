//! What can stop a run: numerical trouble, an insertion that cannot place its particles, an
//! output file that cannot be written, a partitioner failure, a checkpoint that cannot be
//! restarted from, a stop asked by SIGUSR1, or a run that cannot start.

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
    /// A checkpoint cannot be read, or may not be restarted from (another scene, another
    /// code version without `--force`).
    #[error("checkpoint {0}")]
    Checkpoint(String),
    /// SIGUSR1 asked the run to stop: its checkpoint at `step` is `path` (exit code
    /// `INTERRUPTED_EXIT`, so a requeued task continues from it).
    #[error("interrupted by SIGUSR1 at step {step}: checkpoint written to {}", path.display())]
    Interrupted { step: u64, path: std::path::PathBuf },
    /// The run cannot start as asked (e.g. the transport's rank count is not `balance.ranks`).
    #[error("{0}")]
    Setup(String),
}
