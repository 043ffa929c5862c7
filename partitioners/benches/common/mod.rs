//! The benchmark workload, shared by `benches/partition.rs` and `examples/quality.rs`.
//!
//! A regular `n^3` grid of cells (1e6 at `n = 100`) with weights from a clustered particle
//! field: a dense hemispherical blob at the bottom centre, like a packed bed, holds 10 % of the
//! cells and half the weight; every weight carries +-20 % noise from a splitmix64 stream, so the
//! field is deterministic without a `rand` dependency. The perturbed field moves the blob by one
//! cell along x (and redraws nothing else): what a slowly moving bed does between rebalances.

#![allow(dead_code)]

use std::time::Instant;

use partitioners::grid::{grid_centres, grid_graph, Stencil};
use partitioners::{by_name, quality, CsrGraph, Problem, NAMES};

/// splitmix64 (Steele, Lea & Flood 2014): tiny, fast, good enough for weights.
pub fn splitmix64(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The grid, its graph and the two weight fields.
pub struct Workload {
    pub n: usize,
    pub centres: Vec<[f64; 3]>,
    pub graph: CsrGraph,
    pub weights: Vec<f64>,
    pub perturbed: Vec<f64>,
}

impl Workload {
    pub fn new(n: usize) -> Self {
        let dims = [n; 3];
        Workload {
            n,
            centres: grid_centres(dims, [0.0; 3], [1.0; 3]).expect("grid fits"),
            graph: grid_graph(dims, Stencil::Face6).expect("grid fits"),
            weights: clustered(n, 0),
            perturbed: clustered(n, 1),
        }
    }
}

/// Weights of an `n^3` grid, blob centre shifted by `shift` cells along x.
pub fn clustered(n: usize, shift: usize) -> Vec<f64> {
    // Hemisphere of volume 0.1 n^3: (2/3) pi r^3 = 0.1 n^3.
    let r = (0.15 / std::f64::consts::PI).cbrt() * n as f64;
    let c = [n as f64 / 2.0 + shift as f64, n as f64 / 2.0, 0.0];
    let mut state = 0x5eed_u64;
    let mut w = Vec::with_capacity(n * n * n);
    let mut inside = Vec::with_capacity(n * n * n);
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                let noise = (splitmix64(&mut state) >> 11) as f64 / (1u64 << 53) as f64;
                w.push(0.8 + 0.4 * noise);
                let d = [
                    i as f64 + 0.5 - c[0],
                    j as f64 + 0.5 - c[1],
                    k as f64 + 0.5 - c[2],
                ];
                inside.push(d[0] * d[0] + d[1] * d[1] + d[2] * d[2] <= r * r);
            }
        }
    }
    let (mut sin, mut sout) = (0.0, 0.0);
    for (&x, &b) in w.iter().zip(&inside) {
        if b {
            sin += x
        } else {
            sout += x
        }
    }
    let boost = sout / sin;
    for (x, &b) in w.iter_mut().zip(&inside) {
        if b {
            *x *= boost;
        }
    }
    w
}

/// CPU time of the calling thread, in ms (what the partition costs whatever else runs on the
/// machine; wall time on a loaded 2-core VM can be twice that).
#[cfg(unix)]
pub fn thread_cpu_ms() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid out-pointer for the duration of the call.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 * 1e3 + ts.tv_nsec as f64 * 1e-6
}

#[cfg(not(unix))]
pub fn thread_cpu_ms() -> f64 {
    f64::NAN
}

/// One row of the summary table.
pub struct Row {
    pub name: &'static str,
    pub k: usize,
    pub median_ms: f64,
    pub min_ms: f64,
    pub cpu_ms: f64,
    pub imbalance: f64,
    pub cut: usize,
    pub halo: usize,
    pub migrated_cells: usize,
    pub migrated_weight_pct: f64,
}

/// Partitions once, measures quality, then repartitions the perturbed field with the first
/// assignment as `previous` and measures the migration.
pub fn quality_row(wl: &Workload, name: &'static str, k: usize, runs: usize) -> Row {
    let p = by_name(name).expect("registry name");
    let n = wl.centres.len();
    let problem = Problem::new(&wl.centres, &wl.weights, k).with_graph(wl.graph.as_graph());
    let mut first = vec![0u32; n];
    let mut times = Vec::with_capacity(runs);
    let mut cpu = Vec::with_capacity(runs);
    for _ in 0..runs.max(1) {
        let (t, c) = (Instant::now(), thread_cpu_ms());
        p.partition(&problem, &mut first).expect("partition");
        times.push(t.elapsed().as_secs_f64() * 1e3);
        cpu.push(thread_cpu_ms() - c);
    }
    times.sort_by(f64::total_cmp);
    cpu.sort_by(f64::total_cmp);
    let q = quality::measure(&problem, &first).expect("measure");
    let moved = Problem::new(&wl.centres, &wl.perturbed, k)
        .with_graph(wl.graph.as_graph())
        .with_previous(&first);
    let mut second = vec![0u32; n];
    p.partition(&moved, &mut second).expect("repartition");
    let mig = quality::migration(&first, &second, &wl.perturbed).expect("migration");
    Row {
        name,
        k,
        median_ms: times[times.len() / 2],
        min_ms: times[0],
        cpu_ms: cpu[cpu.len() / 2],
        imbalance: q.imbalance,
        cut: q.cut_edges.unwrap_or(0),
        halo: q.halo_cells.unwrap_or(0),
        migrated_cells: mig.cells,
        migrated_weight_pct: 100.0 * mig.weight_fraction,
    }
}

pub fn header() -> String {
    "| partitioner | k | median wall (ms) | min wall (ms) | median CPU (ms) | imbalance | cut edges | halo cells | migrated cells | migrated weight (%) |\n\
     | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"
        .to_string()
}

pub fn format_row(r: &Row) -> String {
    format!(
        "| {} | {} | {:.1} | {:.1} | {:.1} | {:.4} | {} | {} | {} | {:.2} |",
        r.name,
        r.k,
        r.median_ms,
        r.min_ms,
        r.cpu_ms,
        r.imbalance,
        r.cut,
        r.halo,
        r.migrated_cells,
        r.migrated_weight_pct
    )
}

/// The names this build can run (METIS ones only with the `metis` feature), optionally
/// restricted by `DEMBAL_BENCH_NAMES` (comma-separated).
pub fn names() -> Vec<&'static str> {
    let only = std::env::var("DEMBAL_BENCH_NAMES").ok();
    NAMES
        .iter()
        .copied()
        .filter(|n| partitioners::is_available(n))
        .filter(|n| {
            only.as_ref()
                .is_none_or(|o| o.split(',').any(|x| x.trim() == *n))
        })
        .collect()
}

/// Prints the markdown summary table for the given grid size, part counts and runs.
pub fn print_summary(n: usize, ks: &[usize], runs: usize) {
    let wl = Workload::new(n);
    println!(
        "{} cells ({n}^3 grid, 6-neighbour graph), clustered weights; median of {runs} runs\n",
        wl.centres.len()
    );
    let cores = std::thread::available_parallelism().map_or(0, |c| c.get());
    println!("{cores} cores; load average at start: {}\n", loadavg());
    println!("{}", header());
    for name in names() {
        for &k in ks {
            println!("{}", format_row(&quality_row(&wl, name, k, runs)));
        }
    }
    println!("\nload average at end: {}", loadavg());
}

/// The 1/5/15-minute load averages (Linux), so timings taken on a shared machine say so.
fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "unknown".into())
}

/// Reads a `usize` from the environment, with a default.
pub fn env_usize(key: &str, default: usize) -> usize {
    std::env::var(key)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// Part counts from `DEMBAL_BENCH_KS` (comma-separated), default 8, 64, 512.
pub fn env_ks() -> Vec<usize> {
    std::env::var("DEMBAL_BENCH_KS")
        .ok()
        .map(|v| {
            v.split(',')
                .filter_map(|s| s.trim().parse().ok())
                .collect::<Vec<_>>()
        })
        .filter(|v| !v.is_empty())
        .unwrap_or_else(|| vec![8, 64, 512])
}
