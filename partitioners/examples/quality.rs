//! Prints the benchmark summary table (markdown): time, imbalance, cut, halo and migration of
//! every partitioner on the clustered 1e6-cell workload.
//!
//! `cargo run -p partitioners --release --example quality`
//! (env: `DEMBAL_BENCH_N` grid cells per axis, default 100; `DEMBAL_BENCH_RUNS`, default 5;
//! `DEMBAL_BENCH_KS` comma-separated part counts, default `8,64,512`; `DEMBAL_BENCH_NAMES`
//! comma-separated partitioners, default all).

#[path = "../benches/common/mod.rs"]
mod common;

fn main() {
    let n = common::env_usize("DEMBAL_BENCH_N", 100);
    let runs = common::env_usize("DEMBAL_BENCH_RUNS", 5);
    let ks = common::env_ks();
    common::print_summary(n, &ks, runs);
}
