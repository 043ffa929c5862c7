//! dembal: a laboratory for load balancing in parallel DEM simulations.
//!
//! The rooms (see ARCHITECTURE.md): `config` reads and validates files, `dem` is physics only,
//! `cases` builds scenes, `domain` splits a scene over ranks, `balance` decides when and how to
//! repartition, `runner` expands experiment matrices and runs them, `results` writes tables and
//! output files.

pub mod balance;
pub mod cases;
pub mod config;
pub mod cost;
pub mod dem;
pub mod domain;
pub mod output;
pub mod results;
pub mod runner;
pub mod sim;
pub mod util;
pub mod validate;
