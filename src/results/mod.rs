//! Results: the Parquet tables (per-run parts, merged tables), provenance, the report and its
//! figures.
//!
//! Imports point one way, down: `report` uses `figures` and `accuracy`; those two use only
//! the shared rooms below them (`figure_list`, `frame`, `format`, `columns`, `plots`), which
//! use nothing above them. `tables` (Parquet in and out, shared with the runner) and
//! `provenance` stand beside them.

pub mod accuracy;
pub mod columns;
pub mod figure_list;
pub mod figures;
pub mod format;
pub mod frame;
pub mod plots;
pub mod provenance;
pub mod report;
pub mod tables;
