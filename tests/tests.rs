//! The one integration test binary: every test module links once.

mod parquet_python;
mod runner;
mod physics;
mod scene_errors;
mod balance_input;
mod invariance;
mod output;
