//! The one integration test binary: every test module links once.

mod architecture;
mod balance_input;
mod counted;
mod hard_cases;
mod invariance;
mod mpi;
mod output;
mod parquet_python;
mod physics;
mod replay_runs;
mod report_figures;
mod restart;
mod runner;
mod scene_errors;
mod scenes;
mod slurm;
mod small_presets;
mod walls;
