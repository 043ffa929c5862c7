//! The column names the results code reads and writes, in one place: a renamed field of the
//! simulator's records (or of a report table) is then one edit here, not a hunt through string
//! literals. The meaning of each column is in results/README.md; the tables are flattened from
//! the simulator's records by serde, so these names follow its field names.

// Identity and provenance (every table).
pub const RUN_ID: &str = "run_id";
pub const CONFIG_ID: &str = "config_id";
pub const EXPERIMENT: &str = "experiment";
pub const MATRIX: &str = "matrix";
pub const CASE: &str = "case";
pub const REPEAT: &str = "repeat";
/// Canonical JSON of the run's matrix values: its keys name the parameter columns.
pub const PARAMS: &str = "params";
pub const GIT_COMMIT: &str = "git_commit";
pub const GIT_DIRTY: &str = "git_dirty";
pub const HOST: &str = "host";
pub const CPU: &str = "cpu";
pub const DEMBAL_VERSION: &str = "dembal_version";
pub const STARTED_UTC: &str = "started_utc";
/// How the run computed: `sim` (simulated) or `replay` (replayed on a trace).
pub const MODE: &str = "mode";

// Parameter columns (dotted scene keys, dots as underscores).
pub const BALANCE_PARTITIONER: &str = "balance_partitioner";
pub const BALANCE_WEIGHT: &str = "balance_weight";
pub const BALANCE_SCHEME: &str = "balance_scheme";
pub const BALANCE_RANKS: &str = "balance_ranks";
pub const BALANCE_ALPHA: &str = "balance_alpha";
pub const BALANCE_BETA: &str = "balance_beta";
pub const BALANCE_EVERY: &str = "balance_every";
pub const DT_RAYLEIGH: &str = "dt_rayleigh";
pub const YOUNGS_MODULUS_DIVISOR: &str = "youngs_modulus_divisor";
pub const NEIGHBOUR_SKIN: &str = "neighbour_skin";
/// The prefix of the balancing parameters, left out where a label is short.
pub const BALANCE_PREFIX: &str = "balance_";

// The run summary (runs table).
pub const PARTICLES: &str = "particles";
/// The summary's rank count (`balance_ranks` is the parameter).
pub const RANKS: &str = "ranks";
/// The summary's partitioner (`balance_partitioner` is the parameter).
pub const PARTITIONER: &str = "partitioner";
pub const MODELLED_PARALLEL_S: &str = "modelled_parallel_s";
/// The cost model's parallel time (simulated and replayed runs both have it).
pub const COUNTED_PARALLEL_S: &str = "counted_parallel_s";
pub const COUNTED_LB_S: &str = "counted_lb_s";
pub const COUNTED_IMBALANCE_MEAN: &str = "counted_imbalance_mean";
pub const WALL_S: &str = "wall_s";
pub const SIMULATED_TIME: &str = "simulated_time";
pub const PARTICLE_STEPS_PER_S: &str = "particle_steps_per_s";
pub const LB_COUNT: &str = "lb_count";
pub const LB_TIME_S: &str = "lb_time_s";
pub const IMBALANCE_MEAN: &str = "imbalance_mean";
pub const IMBALANCE_MAX: &str = "imbalance_max";
pub const GHOSTS_MEAN: &str = "ghosts_mean";

// The steps table (and `time`, `step` of lb_events).
pub const STEP: &str = "step";
pub const TIME: &str = "time";
pub const WEIGHT_IMBALANCE: &str = "weight_imbalance";
pub const LOAD_IMBALANCE: &str = "load_imbalance";

// The lb_events table.
pub const REASON: &str = "reason";
pub const IMBALANCE_BEFORE: &str = "imbalance_before";
pub const IMBALANCE_AFTER: &str = "imbalance_after";
pub const SPREAD_BEFORE: &str = "spread_before";
pub const MIGRATED_PARTICLES: &str = "migrated_particles";
pub const MOVED_CELLS: &str = "moved_cells";
pub const PARTITION_S: &str = "partition_s";
pub const MIGRATION_S: &str = "migration_s";
pub const REBUILD_S: &str = "rebuild_s";
pub const REBUILT_PARTICLES: &str = "rebuilt_particles";
pub const MIGRANTS_MAX: &str = "migrants_max";
pub const REBUILT_MAX: &str = "rebuilt_max";
/// The cost model's price of one rebalance.
pub const COUNTED_S: &str = "counted_s";
/// The three parts of one rebalance's cost, in the order they happen.
pub const LB_COST_PARTS: [&str; 3] = [PARTITION_S, MIGRATION_S, REBUILD_S];

// Case metrics (`metrics` of the records, flattened as `metric_<name>`).
pub const METRIC_PREFIX: &str = "metric_";
pub const METRIC_CORE_SOLID_FRACTION: &str = "metric_core_solid_fraction";
pub const METRIC_COORDINATION_NUMBER: &str = "metric_coordination_number";
pub const METRIC_REPOSE_ANGLE_DEG: &str = "metric_repose_angle_deg";
pub const METRIC_REPOSE_ANGLE_STEADY_DEG: &str = "metric_repose_angle_steady_deg";
pub const METRIC_FLOWING_LAYER_VELOCITY_STEADY_M_S: &str =
    "metric_flowing_layer_velocity_steady_m_s";
pub const METRIC_MASS_FLOW_RATE_KG_S: &str = "metric_mass_flow_rate_kg_s";
pub const METRIC_DISCHARGED_MASS_KG: &str = "metric_discharged_mass_kg";
pub const METRIC_LACEY_MIXING_INDEX: &str = "metric_lacey_mixing_index";
pub const METRIC_MEAN_OVERLAP_OVER_D: &str = "metric_mean_overlap_over_d";
pub const METRIC_MAX_OVERLAP_OVER_D: &str = "metric_max_overlap_over_d";

// Columns of the report's own tables (derived, not stored).
/// Runs in a row's mean (repeats).
pub const RUN_COUNT: &str = "runs";
pub const TIME_MEAN_S: &str = "time_mean_s";
pub const TIME_STD_S: &str = "time_std_s";
pub const SPEEDUP: &str = "speedup";
pub const LB_SHARE: &str = "lb_share";
pub const WALL_MEAN_S: &str = "wall_mean_s";
/// Rebalances in a row of the lb_events summary.
pub const EVENTS: &str = "events";
/// Parameter combinations in a row of the by-scheme table.
pub const COMBINATIONS: &str = "combinations";
