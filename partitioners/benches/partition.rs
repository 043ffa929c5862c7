//! Criterion benchmark: all five partitioners on 1e6 cells (100^3 grid, clustered weights),
//! k = 8, 64, 512. Prints the quality of each configuration once (imbalance, cut edges, halo
//! cells, migration after the blob moves one cell).
//!
//! `cargo bench -p partitioners` (criterion), or
//! `DEMBAL_BENCH_SUMMARY=1 cargo bench -p partitioners` for the markdown summary table only
//! (same as `cargo run -p partitioners --release --example quality`). `DEMBAL_BENCH_N` sets the
//! cells per axis (default 100), `DEMBAL_BENCH_KS` the part counts, `DEMBAL_BENCH_NAMES` the
//! partitioners, `DEMBAL_BENCH_RUNS` the summary's runs per median (default 5).

mod common;

use std::time::Duration;

use criterion::{BenchmarkId, Criterion};
use partitioners::{by_name, Problem};

fn bench(c: &mut Criterion, wl: &common::Workload, ks: &[usize]) {
    let mut group = c.benchmark_group(format!("partition_{}cells", wl.centres.len()));
    // METIS takes seconds a call at 1e6 cells: few samples, short windows.
    group
        .sample_size(10)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(3));
    let mut out = vec![0u32; wl.centres.len()];
    for name in common::names() {
        let p = by_name(name).expect("registry name");
        for &k in ks {
            let row = common::quality_row(wl, name, k, 1);
            println!(
                "quality {name} k={k}: imbalance {:.4}, cut edges {}, halo cells {}, \
                 migration after perturbation {} cells ({:.2} % of weight)",
                row.imbalance, row.cut, row.halo, row.migrated_cells, row.migrated_weight_pct
            );
            let problem = Problem::new(&wl.centres, &wl.weights, k).with_graph(wl.graph.as_graph());
            group.bench_function(BenchmarkId::new(name, k), |b| {
                b.iter(|| p.partition(&problem, &mut out).expect("partition"))
            });
        }
    }
    group.finish();
}

fn main() {
    let n = common::env_usize("DEMBAL_BENCH_N", 100);
    let ks = common::env_ks();
    if std::env::var("DEMBAL_BENCH_SUMMARY").is_ok_and(|v| v == "1") {
        common::print_summary(n, &ks, common::env_usize("DEMBAL_BENCH_RUNS", 5));
        return;
    }
    let wl = common::Workload::new(n);
    let mut c = Criterion::default().configure_from_args();
    bench(&mut c, &wl, &ks);
    c.final_summary();
}
