//! Running one scene (`dembal sim`): the step loop on R ranks (`domain`) with the balancing
//! decision (`balance`), the insertion schedule, the work ledger, the sampled time series and
//! the summary. The physics is in `dem`; this room only drives it. The rooms:
//!
//! - `simulation`: the `Simulation` (domain, balancer, inserter, ledger) and one step;
//! - `insertion`: the insertion schedule (`Inserter`);
//! - `ledger`: the work accounting; the modelled parallel time is the sum over steps of the
//!   slowest rank's measured seconds plus the balancing time, the counted parallel time the
//!   same over counting windows from the cost model applied to the ranks' counted work;
//! - `records`: the time series (`StepRecord`) and the summary (`RunSummary`);
//! - `digest`: the decomposition-independent state digest;
//! - `frames`: VTU and grid frames and rank pictures of the current state (formats in
//!   `output`);
//! - `driver`: `run` and `run_with`, the loop to the end time with sampling, output,
//!   progress, checkpoints (`[output] checkpoint_every`, and one on SIGUSR1) and restarts;
//! - `checkpoint`: the checkpoint file (layout, header checks: same scene, same code
//!   version unless forced); `tile`: a settled periodic bed's checkpoint copied k x k times
//!   into a wider scene's (the dense-bed scaling bench);
//! - `error`: `SimError`.
//!
//! The same driver runs one rank per process under MPI (`run_with` and an `MpiTransport`):
//! every process runs the whole loop on its own rank, and whatever is global (insertion's
//! occupied positions, per-rank work figures, kinetic energy, digest, metrics, VTU frames) is
//! gathered through the transport, so every process computes the same summary and rank 0
//! writes it. The per-rank figures are then wall-clock seconds (see `Transport::wall_clocks`).

pub mod checkpoint;
mod digest;
mod driver;
mod error;
mod frames;
mod insertion;
mod ledger;
mod records;
mod simulation;
pub mod tile;

pub use crate::balance::LbEvent;
pub use checkpoint::Checkpoint;
pub use digest::{history_digest, history_entries, state_digest, states_digest, Digests};
pub use driver::{run, run_with};
pub use error::SimError;
pub use insertion::{Inserter, InserterState};
pub use ledger::{Ledger, LedgerState};
pub use records::{MemoryShare, RunSummary, StepRecord, COUNTED_NOTE, MODELLED_NOTE, MPI_NOTE};
pub use simulation::{Simulation, StepOutcome};

/// Options of one `dembal sim` run.
#[derive(Clone, Debug, Default)]
pub struct SimOptions {
    pub quiet: bool,
    /// Overrides the scene's `output.vtu`.
    pub vtu: Option<bool>,
    /// Overrides the scene's `output.grid`.
    pub grid: Option<bool>,
    /// Simulated times at which to draw the particles coloured by owning rank (PNG in
    /// `output.dir`, `<scene>_ranks_<time>s.png`), like the paper's figures 7, 9 and 11.
    pub rank_pictures: Vec<f64>,
    /// Record a trace of the per-cell work to this file (`crate::trace`), in intervals of
    /// `trace_every` simulated seconds.
    pub trace: Option<std::path::PathBuf>,
    /// The trace's interval (seconds); `None`: the scheme's balancing interval if it has
    /// one, else `output.every`.
    pub trace_every: Option<f64>,
    /// The cost model for the counted times (default: the committed one,
    /// `cost::CostModel::default_model`).
    pub cost_model: Option<crate::cost::CostModel>,
    /// Steps per counting window of the counted time (`Ledger::close_window`); default
    /// `DEFAULT_COUNT_WINDOW`.
    pub count_window: Option<u64>,
    /// Keep every rank's counts and measured stage seconds of every sampling interval
    /// (`SimOutcome::samples`, for `dembal calibrate`).
    pub collect_samples: bool,
    /// Threads the virtual ranks run on (`--threads`); `None`: `default_threads(1)`.
    pub threads: Option<usize>,
    /// Continue from this checkpoint instead of starting at step 0 (`dembal sim --restart`).
    pub restart: Option<std::path::PathBuf>,
    /// Restart from a checkpoint of another code version.
    pub force: bool,
    /// Where checkpoints go (default `output.dir`).
    pub checkpoint_dir: Option<std::path::PathBuf>,
}

/// The exit code of a run stopped by SIGUSR1 after writing its checkpoint (EX_TEMPFAIL of
/// sysexits.h: try again later). A Slurm task that exits with it is requeued and continues.
pub const INTERRUPTED_EXIT: i32 = 75;

pub struct SimOutcome {
    pub summary: RunSummary,
    pub steps: Vec<StepRecord>,
    pub lb_events: Vec<LbEvent>,
    /// The trace recorded (with `SimOptions::trace`): its size in bytes, its intervals and
    /// its cell-samples (occupied cells summed over intervals).
    pub trace: Option<(u64, usize, u64)>,
    /// With `SimOptions::collect_samples`: the cost model's fit samples.
    pub samples: Vec<crate::cost::Sample>,
}

/// Steps per counting window by default: long enough that a burst of collisions on one
/// rank for a few steps does not count as imbalance, short against any balancing interval.
/// A trace is recorded at the same interval by default, so its replays count alike.
pub const DEFAULT_COUNT_WINDOW: u64 = 100;

/// Threads the virtual ranks of one run get by default when `jobs` runs share this machine:
/// `DEMBAL_THREADS` if set (tests and scripts pin it), else max(1, cores / jobs), the cores
/// being `std::thread::available_parallelism`. So `dembal sim` uses every core, and `dembal
/// run --jobs J` gives each of its J runs an equal share instead of J x cores threads
/// fighting for the cores (the ranks meet a few times per step, and a rank whose thread was
/// preempted holds every other back). Only the wall clock depends on it: states, counted
/// times and each rank's measured CPU seconds are the same on any thread count.
pub fn default_threads(jobs: usize) -> usize {
    if let Some(t) = std::env::var("DEMBAL_THREADS")
        .ok()
        .and_then(|v| v.trim().parse::<usize>().ok())
    {
        return t.max(1);
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    (cores / jobs.max(1)).max(1)
}
