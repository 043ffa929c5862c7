//! The cost model: counted work in, modelled CPU seconds out.
//!
//! Every rank counts what it did over an interval of steps (particles integrated, pair slots
//! checked, contacts computed, particles binned, bytes sent, ...: `Feature`), and the model
//! turns those counts into seconds per stage of the step (`Stage`) as a linear function whose
//! coefficients are fitted once per machine against measured per-rank, per-stage thread CPU
//! time (`fit`). A modelled parallel time computed this way is a pure function of the run,
//! where the measured one is as noisy as the shared machine it ran on.
//!
//! Why linear: each stage is a loop over items (a pair slot, a contact, a particle to bin, a
//! byte to copy), and each item costs about the same every time, so a stage's time is a sum of
//! counts times seconds per item. The coefficients then mean something (seconds per contact),
//! a few hundred samples determine them, and they carry over to scenes that were not measured,
//! which is the point. Why non-negative: a cost per item cannot be below zero, and with
//! correlated features (pair checks and contacts grow together) an unconstrained fit trades
//! one coefficient against another and predicts negative seconds outside the samples' range;
//! non-negative least squares (`nnls`) keeps every coefficient physical.
//!
//! A measured cost is only worth balancing on if it predicts the next interval. MP-Gadget
//! balanced its domains on measured interaction counts per particle and found the run slower
//! than with plain particle-count balancing, because one decomposition's counts did not
//! predict the next one's; it went back to particle counts (MP-Gadget pull request 401,
//! "Fix load balance", 2020). Hence `evaluate`: the model is checked on scenes it was not
//! fitted on, and the cost weight (`CostModel::cell_weight`) earns its place over the count
//! weights only where that check passes.
//!
//! Files: `counts` (features, stages, counts, samples), `model` (the coefficients and what they
//! predict), `nnls` (the solver), `fit` (fitting and the prediction check), `file` (the TOML
//! cost file). A leaf room: it uses only `config`'s error type and `util`.

pub mod counts;
pub mod file;
pub mod fit;
pub mod model;
pub mod nnls;

pub use counts::{CellCounts, Counts, Feature, Sample, Stage, StageSeconds};
pub use fit::{
    evaluate, evaluate_balance, fit, fit_balance, BalanceFitReport, BalanceSample, FitError,
    FitReport, GroupFit, StageFit, TermFit,
};
mod weights;
pub use model::{BalanceModel, CostModel, PartitionCost, StageModel, StageModels};
pub use weights::cell_costs;
