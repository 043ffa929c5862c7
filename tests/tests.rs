//! The one integration test binary: every test module links once.

mod balance_input;
mod invariance;
mod output;
mod parquet_python;
mod physics;
mod runner;
mod scene_errors;
