//! Results: the Parquet tables (per-run parts, merged tables), provenance, the report and its
//! figures.

pub mod accuracy;
pub mod figures;
pub mod plots;
pub mod provenance;
pub mod report;
pub mod tables;
