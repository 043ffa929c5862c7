//! `dembal report`'s figures and the speed-against-error analysis, on synthetic results
//! folders (runs / steps / lb_events tables written with polars): the expected PNGs exist,
//! decode at the chart size, are not blank and are embedded in report.md; the Pareto set and
//! the recommendation of hand-built runs are exactly the known ones.
//!
//! Set `DEMBAL_KEEP_FIGURES=/some/dir` to keep the synthetic folders for a look.

use dembal::results::accuracy::{self, pareto_front};
use dembal::results::plots::{self, HEIGHT, WIDTH};
use dembal::results::report::report;
use dembal::results::tables::{frame, write_parquet, Cell, Row};
use polars::prelude::*;
use std::collections::HashSet;
use std::path::{Path, PathBuf};

/// Decodes a PNG: (width, height, number of distinct colours).
fn png_stats(path: &Path) -> (u32, u32, usize) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let dec = png::Decoder::new(std::io::Cursor::new(bytes));
    let mut reader = dec.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    let ch = info.color_type.samples();
    let colours: HashSet<&[u8]> = buf[..info.buffer_size()].chunks(ch).collect();
    (info.width, info.height, colours.len())
}

fn check_png(path: &Path) {
    let (w, h, colours) = png_stats(path);
    assert_eq!((w, h), (WIDTH, HEIGHT), "{}", path.display());
    assert!(colours > 40, "{}: only {colours} colours", path.display());
}

/// A folder that is kept (copied) when DEMBAL_KEEP_FIGURES is set.
fn keep(dir: &Path, name: &str) {
    if let Ok(k) = std::env::var("DEMBAL_KEEP_FIGURES") {
        let dst = PathBuf::from(k).join(name);
        let _ = std::fs::remove_dir_all(&dst);
        std::fs::create_dir_all(dst.join("figures")).unwrap();
        for sub in ["", "figures"] {
            let Ok(rd) = std::fs::read_dir(dir.join(sub)) else {
                continue;
            };
            for e in rd.flatten() {
                if e.path().is_file() {
                    std::fs::copy(e.path(), dst.join(sub).join(e.file_name())).unwrap();
                }
            }
        }
    }
}

fn write(dir: &Path, name: &str, rows: &[Row]) {
    let mut df = frame(rows, &[]).unwrap();
    write_parquet(&dir.join(format!("{name}.parquet")), &mut df).unwrap();
}

/// A deterministic "noise" in [0, 1).
fn noise(k: u64) -> f64 {
    let mut x = k.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0xD1B5_4A32_D192_ED03;
    x ^= x >> 29;
    x = x.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x ^= x >> 32;
    (x % 1_000_000) as f64 / 1e6
}

/// Every parameter the figures look at varies: partitioner, weight, scheme, ranks, alpha,
/// balancing period; particles vary with the ranks' particle count; two repeats.
fn synthetic_experiment(dir: &Path) {
    let mut runs = Vec::new();
    let mut steps = Vec::new();
    let mut events = Vec::new();
    let mut k = 0u64;
    for part in ["rcb", "sfc-hilbert"] {
        for weight in ["linear", "quadratic"] {
            for scheme in ["none", "once", "frequent", "dynamic"] {
                for ranks in [2i64, 4, 8] {
                    for alpha in [0.1f64, 1.0, 10.0] {
                        for every in [0.002f64, 0.005, 0.01] {
                            for particles in [1000i64, 10000] {
                                for repeat in 0..2i64 {
                                    k += 1;
                                    let id = format!("run{k:05}");
                                    let p = particles as f64;
                                    let lb_calls: i64 = match scheme {
                                        "none" => 0,
                                        "once" => 1,
                                        "frequent" => (0.1 / every).round() as i64,
                                        _ => 3,
                                    };
                                    let call_s = 1e-6
                                        * p
                                        * if part == "rcb" { 1.0 } else { 0.5 }
                                        * (1.0 + 0.1 * ranks as f64)
                                        * (1.0 + 0.2 * noise(k));
                                    let lb = lb_calls as f64 * call_s;
                                    let sim = p * 1e-4 / ranks as f64
                                        * (1.0 + 0.3 * alpha.log10().abs())
                                        * if weight == "linear" { 1.0 } else { 1.1 }
                                        * if scheme == "none" { 1.3 } else { 1.0 }
                                        * (1.0 + 0.1 * noise(k + 7));
                                    let params = format!(
                                        r#"{{"balance.alpha":{alpha},"balance.every":{every},"balance.partitioner":"{part}","balance.ranks":{ranks},"balance.scheme":"{scheme}","balance.weight":"{weight}","case":"packing","insertion.0.count":{particles}}}"#
                                    );
                                    let mut r = Row::default();
                                    r.str("run_id", &id);
                                    r.str("config_id", format!("cfg{}", k.div_ceil(2)));
                                    r.str("experiment", "synthetic");
                                    r.str("matrix", "main");
                                    r.str("case", "packing");
                                    r.push("repeat", Cell::Int(repeat));
                                    r.push("balance_alpha", Cell::Float(alpha));
                                    r.push("balance_every", Cell::Float(every));
                                    r.str("balance_partitioner", part);
                                    r.push("balance_ranks", Cell::Int(ranks));
                                    r.str("balance_scheme", scheme);
                                    r.str("balance_weight", weight);
                                    r.push("insertion_0_count", Cell::Int(particles));
                                    r.str("params", params);
                                    r.push("particles", Cell::Int(particles));
                                    r.push("modelled_parallel_s", Cell::Float(sim + lb));
                                    r.push("wall_s", Cell::Float(2.0 * (sim + lb)));
                                    r.push("lb_time_s", Cell::Float(lb));
                                    r.push("lb_count", Cell::Int(lb_calls));
                                    r.push("imbalance_mean", Cell::Float(1.2));
                                    r.push("simulated_time", Cell::Float(0.1));
                                    runs.push(r);
                                    for s in 0..40 {
                                        let t = 0.0025 * (s + 1) as f64;
                                        let mut st = Row::default();
                                        st.str("run_id", &id);
                                        st.push("step", Cell::Int(s * 250));
                                        st.push("time", Cell::Float(t));
                                        st.push(
                                            "weight_imbalance",
                                            Cell::Float(1.0 + 0.5 * noise(k * 100 + s as u64)),
                                        );
                                        st.push(
                                            "load_imbalance",
                                            Cell::Float(1.1 + 0.8 * noise(k * 1000 + s as u64)),
                                        );
                                        steps.push(st);
                                    }
                                    for c in 0..lb_calls {
                                        let mut e = Row::default();
                                        e.str("run_id", &id);
                                        e.push(
                                            "time",
                                            Cell::Float(
                                                0.1 * (c + 1) as f64 / (lb_calls + 1) as f64,
                                            ),
                                        );
                                        e.str("reason", scheme);
                                        e.push("partition_s", Cell::Float(0.5 * call_s));
                                        e.push("migration_s", Cell::Float(0.3 * call_s));
                                        e.push("rebuild_s", Cell::Float(0.2 * call_s));
                                        events.push(e);
                                    }
                                }
                            }
                        }
                    }
                }
            }
        }
    }
    write(dir, "runs", &runs);
    write(dir, "steps", &steps);
    write(dir, "lb_events", &events);
}

#[test]
fn every_figure_the_data_supports_is_drawn_and_embedded() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    synthetic_experiment(dir);
    // A stale figure of an earlier report is removed.
    std::fs::create_dir_all(dir.join("figures")).unwrap();
    std::fs::write(dir.join("figures/time_by_scheme_old.png"), b"x").unwrap();
    // Files that are not the report's figures are left alone.
    std::fs::write(dir.join("figures/mine.png"), b"x").unwrap();
    let md = report(dir).unwrap();
    keep(dir, "synthetic");
    // Times against alpha and against frequency: one panel per partitioner and rank count
    // (a time at 8 ranks and one at 2 are not averaged together).
    let mut expected: Vec<String> = Vec::new();
    for fig in ["time_vs_alpha", "time_split_vs_frequency"] {
        for p in ["rcb", "sfc-hilbert"] {
            for r in [2, 4, 8] {
                expected.push(format!("{fig}_packing_{p}_r{r}.png"));
            }
        }
    }
    expected.extend(
        [
            "lb_cost_vs_particles_packing.png",
            "lb_cost_vs_ranks_packing.png",
            "time_by_scheme_packing_r2.png",
            "time_by_scheme_packing_r4.png",
            "time_by_scheme_packing_r8.png",
            "imbalance_packing_none.png",
            "imbalance_packing_once.png",
            "imbalance_packing_frequent.png",
            "imbalance_packing_dynamic.png",
        ]
        .map(String::from),
    );
    for f in &expected {
        check_png(&dir.join("figures").join(f));
        assert!(
            md.contains(&format!("](figures/{f})")),
            "{f} not in report.md"
        );
    }
    let on_disk = std::fs::read(dir.join("report.md")).unwrap();
    assert_eq!(String::from_utf8(on_disk).unwrap(), md);
    for f in &expected {
        let csv = dir.join("figures").join(f).with_extension("csv");
        assert!(csv.is_file(), "{f}: no data file beside it");
    }
    let pngs = std::fs::read_dir(dir.join("figures"))
        .unwrap()
        .flatten()
        .filter(|e| e.path().extension().is_some_and(|x| x == "png"))
        .count();
    assert_eq!(
        pngs,
        expected.len() + 1,
        "the stale figure removed, mine.png kept"
    );
    assert!(dir.join("figures/mine.png").is_file());
    assert!(!md.contains("Figures not drawn"), "{md}");
    assert!(!md.contains("Speed against error"));
}

/// A figure's data file (`figures/<name>.csv`): its header and rows of fields (the labels
/// here hold no commas or quotes).
fn figure_data(dir: &Path, name: &str) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(dir.join("figures").join(name))
        .unwrap_or_else(|e| panic!("{name}: {e}"));
    let mut lines = text
        .lines()
        .map(|l| l.split(',').map(String::from).collect());
    (lines.next().expect("a header"), lines.collect())
}

/// Mean and sample standard deviation of `modelled_parallel_s` (the synthetic runs' time
/// column: no counted time) per group, from runs.parquet with polars.
fn group_times(dir: &Path, filter: Expr, by: &[&str]) -> Vec<(Vec<String>, f64, f64)> {
    let df = dembal::results::tables::read_parquet(&dir.join("runs.parquet")).unwrap();
    let keys: Vec<Expr> = by.iter().map(|k| col(*k).cast(DataType::String)).collect();
    let g = df
        .lazy()
        .filter(filter)
        .group_by(keys)
        .agg([
            col("modelled_parallel_s").mean().alias("m"),
            col("modelled_parallel_s").std(1).alias("sd"),
        ])
        .collect()
        .unwrap();
    (0..g.height())
        .map(|i| {
            let key = by
                .iter()
                .map(|k| {
                    g.column(k)
                        .unwrap()
                        .str()
                        .unwrap()
                        .get(i)
                        .unwrap()
                        .to_string()
                })
                .collect();
            let m = g.column("m").unwrap().f64().unwrap().get(i).unwrap();
            let sd = g.column("sd").unwrap().f64().unwrap().get(i).unwrap();
            (key, m, sd)
        })
        .collect()
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-12 * a.abs().max(b.abs())
}

#[test]
fn figure_values_are_the_tables_values() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    synthetic_experiment(dir);
    report(dir).unwrap();
    // Time against alpha, rcb at 4 ranks: per weight and alpha the mean and standard
    // deviation over every other parameter, runs of scheme none left out.
    let (head, rows) = figure_data(dir, "time_vs_alpha_packing_rcb_r4.csv");
    assert_eq!(head, ["series", "x", "y", "y_err"]);
    let want = group_times(
        dir,
        col("balance_partitioner")
            .eq(lit("rcb"))
            .and(col("balance_ranks").eq(lit(4)))
            .and(col("balance_scheme").neq(lit("none"))),
        &["balance_weight", "balance_alpha"],
    );
    assert_eq!(rows.len(), want.len(), "{rows:?}");
    assert_eq!(rows.len(), 6, "2 weights x 3 alphas");
    for (key, m, sd) in &want {
        let label = format!("weight {}", key[0]);
        let alpha: f64 = key[1].parse().unwrap();
        let row = rows
            .iter()
            .find(|r| r[0] == label && r[1].parse::<f64>().unwrap() == alpha)
            .unwrap_or_else(|| panic!("no point {label} alpha {alpha} in {rows:?}"));
        let (y, e): (f64, f64) = (row[2].parse().unwrap(), row[3].parse().unwrap());
        assert!(
            close(y, *m) && close(e, *sd),
            "{label} alpha {alpha}: plotted {y} +- {e}, table {m} +- {sd}"
        );
    }
    // Time by scheme at 8 ranks: per partitioner and scheme, over everything else.
    let (head, rows) = figure_data(dir, "time_by_scheme_packing_r8.csv");
    assert_eq!(head, ["category", "series", "value", "err"]);
    let want = group_times(
        dir,
        col("balance_ranks").eq(lit(8)),
        &["balance_partitioner", "balance_scheme"],
    );
    assert_eq!((rows.len(), want.len()), (8, 8), "{rows:?}");
    for (key, m, sd) in &want {
        let label = format!("scheme {}", key[1]);
        let row = rows
            .iter()
            .find(|r| r[0] == key[0] && r[1] == label)
            .unwrap_or_else(|| panic!("no bar {key:?} in {rows:?}"));
        let (v, e): (f64, f64) = (row[2].parse().unwrap(), row[3].parse().unwrap());
        assert!(
            close(v, *m) && close(e, *sd),
            "{key:?}: plotted {v} +- {e}, table {m} +- {sd}"
        );
    }
}

#[test]
fn only_the_figures_the_data_supports() {
    // One partitioner, one scheme varying only ranks: no alpha, frequency, particle or scheme
    // figures; the imbalance figure of the one scheme; the cost against ranks.
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let mut runs = Vec::new();
    let mut steps = Vec::new();
    let mut events = Vec::new();
    for (k, ranks) in [2i64, 4].into_iter().enumerate() {
        let id = format!("r{k}");
        let mut r = Row::default();
        r.str("run_id", &id);
        r.str("matrix", "m");
        r.str("case", "drum");
        r.push("repeat", Cell::Int(0));
        r.str("balance_scheme", "once");
        r.push("balance_ranks", Cell::Int(ranks));
        r.str(
            "params",
            format!(r#"{{"balance.ranks":{ranks},"balance.scheme":"once","case":"drum"}}"#),
        );
        r.push("particles", Cell::Int(500));
        r.push("modelled_parallel_s", Cell::Float(1.0 / ranks as f64));
        r.push("lb_time_s", Cell::Float(0.01));
        runs.push(r);
        for s in 0..10 {
            let mut st = Row::default();
            st.str("run_id", &id);
            st.push("time", Cell::Float(s as f64 * 0.1));
            st.push("weight_imbalance", Cell::Float(1.0 + 0.05 * s as f64));
            // The drum's sampled angle of repose: its series figure.
            st.push("metric_repose_angle_deg", Cell::Float(3.0 * s as f64));
            steps.push(st);
        }
        let mut e = Row::default();
        e.str("run_id", &id);
        e.push("time", Cell::Float(0.5));
        e.push("partition_s", Cell::Float(0.001 * ranks as f64));
        events.push(e);
    }
    write(dir, "runs", &runs);
    write(dir, "steps", &steps);
    write(dir, "lb_events", &events);
    let md = report(dir).unwrap();
    let mut got: Vec<String> = std::fs::read_dir(dir.join("figures"))
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().to_string())
        .filter(|n| n.ends_with(".png"))
        .collect();
    got.sort();
    assert_eq!(
        got,
        [
            "imbalance_drum_once.png",
            "lb_cost_vs_ranks_drum.png",
            "series_drum.png"
        ]
    );
    for f in &got {
        check_png(&dir.join("figures").join(f));
        assert!(md.contains(&format!("](figures/{f})")));
    }
}

#[test]
fn particles_by_rank_draws_an_equal_aspect_scatter() {
    let tmp = tempfile::tempdir().unwrap();
    let n = 3000;
    let x: Vec<f64> = (0..n).map(|i| 0.1 * noise(i)).collect();
    let y: Vec<f64> = (0..n).map(|i| 0.03 * noise(i + 77_777)).collect();
    let rank: Vec<u32> = x.iter().map(|x| (x * 80.0) as u32).collect();
    let p = tmp.path().join("ranks.png");
    plots::particles_by_rank(
        &p,
        "packing-quick: particles by owning rank at t = 0.100 s (8 ranks, metis-recursive)",
        &x,
        &y,
        &rank,
        "x (m)",
        "y (m)",
    )
    .unwrap();
    check_png(&p);
    keep(tmp.path(), "ranks");
    assert!(plots::particles_by_rank(&p, "t", &x, &y[1..], &rank, "x", "y").is_err());
}

#[test]
fn pareto_front_keeps_the_non_dominated_points() {
    // (speed, error): higher speed and lower error are better.
    let pts = [
        (1.0, 0.5),      // dominated by (2, 0.05)
        (2.0, 0.05),     // front
        (3.0, 0.1),      // front
        (3.0, 0.2),      // dominated by (3, 0.1): as fast, more wrong
        (0.5, 0.0),      // front: the only exact one
        (f64::NAN, 0.0), // never on it
        (10.0, 0.9),     // front: the fastest
    ];
    assert_eq!(
        pareto_front(&pts),
        [false, true, true, false, true, false, true]
    );
    // Two identical points are both on it (neither is better in anything).
    assert_eq!(pareto_front(&[(1.0, 0.1), (1.0, 0.1)]), [true, true]);
}

/// A runs row of the accuracy experiment (speed = 1 / wall_s: simulated_time 1 s).
#[allow(clippy::too_many_arguments)]
fn acc_row(
    id: &str,
    matrix: &str,
    case: &str,
    dt: f64,
    ediv: f64,
    skin: f64,
    wall: f64,
    metrics: &[(&str, f64)],
) -> Row {
    let mut r = Row::default();
    r.str("run_id", id);
    r.str("config_id", id);
    r.str("matrix", matrix);
    r.str("case", case);
    r.push("repeat", Cell::Int(0));
    r.push("dt_rayleigh", Cell::Float(dt));
    r.push("youngs_modulus_divisor", Cell::Float(ediv));
    r.push("neighbour_skin", Cell::Float(skin));
    r.str(
        "params",
        format!(
            r#"{{"case":"{case}","dt_rayleigh":{dt},"neighbour_skin":{skin},"youngs_modulus_divisor":{ediv}}}"#
        ),
    );
    r.push("simulated_time", Cell::Float(1.0));
    r.push("wall_s", Cell::Float(wall));
    r.push("modelled_parallel_s", Cell::Float(wall));
    r.push("particle_steps_per_s", Cell::Float(1e6 / wall));
    r.push("particles", Cell::Int(1000));
    for (k, v) in metrics {
        r.push(*k, Cell::Float(*v));
    }
    r
}

fn accuracy_runs() -> Vec<Row> {
    // A packing run: (dt_rayleigh, youngs_modulus_divisor, neighbour_skin), wall time, core
    // solid fraction and coordination number.
    let pk = |id, matrix, [dt, ediv, skin]: [f64; 3], wall, sf, cn| {
        let metrics = [
            ("metric_core_solid_fraction", sf),
            ("metric_coordination_number", cn),
            ("metric_mean_overlap_over_d", 0.001),
            ("metric_max_overlap_over_d", 0.01),
        ];
        acc_row(id, matrix, "packing", dt, ediv, skin, wall, &metrics)
    };
    // A drum run (no divisor, skin 0.0005): dt_rayleigh, wall time, steady angle of repose.
    let dr = |id, matrix, dt, wall, angle| {
        let metrics = [
            ("metric_repose_angle_steady_deg", angle),
            ("metric_max_overlap_over_d", 0.02),
        ];
        acc_row(id, matrix, "drum", dt, 1.0, 0.0005, wall, &metrics)
    };
    vec![
        // packing: reference speed 0.01.
        pk("ref_p", "reference", [0.05, 1.0, 0.0005], 100.0, 0.60, 6.0),
        // A: error 1 %, speed 0.02: dominated by E (faster and exact).
        pk("A", "sweep", [0.1, 1.0, 0.0005], 50.0, 0.603, 6.06),
        // B: error 4 %, speed 0.04: front; the recommendation.
        pk("B", "sweep", [0.2, 1.0, 0.0005], 25.0, 0.612, 6.24),
        // C: error 10 %, speed 0.08: front (the fastest), over the limit.
        pk("C", "sweep", [0.4, 1.0, 0.0005], 12.5, 0.66, 6.0),
        // D: error 5 %, speed 0.025: dominated by B.
        pk("D", "sweep", [0.05, 10.0, 0.0005], 40.0, 0.618, 6.3),
        // E: exact, speed 1/30: front.
        pk("E", "sweep", [0.05, 1.0, 0.001], 30.0, 0.60, 6.0),
        // drum: no flowing-layer velocity column (skipped); every run over 5 %.
        dr("ref_d", "reference", 0.05, 100.0, 30.0),
        // A second reference seed: the reference is the mean (30.5), the floor 0.5 / 30.5.
        dr("ref_d2", "reference", 0.05, 100.0, 31.0),
        dr("F", "sweep", 0.1, 50.0, 33.0),
        dr("G", "sweep", 0.2, 20.0, 36.0),
        dr("H", "sweep", 0.4, 25.0, 39.0),
    ]
}

/// The ids of a case's runs on its Pareto front, in order.
fn front(case: &accuracy::CaseAccuracy) -> Vec<&str> {
    case.runs
        .iter()
        .filter(|r| r.pareto)
        .map(|r| r.id.as_str())
        .collect()
}

#[test]
fn speed_against_error_finds_the_known_front_and_recommendation() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    write(dir, "runs", &accuracy_runs());
    let runs = dembal::results::tables::read_parquet(&dir.join("runs.parquet")).unwrap();
    let cases = accuracy::analyse(&runs).unwrap();
    assert_eq!(
        cases.iter().map(|c| c.case.as_str()).collect::<Vec<_>>(),
        ["drum", "packing"]
    );
    let packing = &cases[1];
    assert_eq!(packing.reference_id, "ref_p");
    assert_eq!(
        packing
            .reference
            .iter()
            .map(|q| q.0.as_str())
            .collect::<Vec<_>>(),
        ["metric_core_solid_fraction", "metric_coordination_number"]
    );
    let ids: Vec<&str> = packing.runs.iter().map(|r| r.id.as_str()).collect();
    assert_eq!(ids, ["A", "B", "C", "D", "E"]);
    assert_eq!(front(packing), ["B", "C", "E"]);
    let errs: Vec<f64> = packing.runs.iter().map(|r| r.error).collect();
    for (e, want) in errs.iter().zip([0.01, 0.04, 0.10, 0.05, 0.0]) {
        assert!((e - want).abs() < 1e-9, "{errs:?}");
    }
    assert!((packing.runs[1].speed - 0.04).abs() < 1e-12);
    assert_eq!(packing.recommended, Some(1));
    let b = &packing.runs[1];
    assert_eq!(b.params[0], ("dt_rayleigh".to_string(), "0.2".to_string()));
    let names: Vec<&str> = b.params.iter().map(|p| p.0.as_str()).collect();
    assert_eq!(
        names,
        ["dt_rayleigh", "neighbour_skin", "youngs_modulus_divisor"]
    );
    assert_eq!(b.max_overlap, Some(0.01));

    let drum = &cases[0];
    assert_eq!(
        drum.reference.len(),
        1,
        "the missing velocity column is skipped"
    );
    assert_eq!(drum.recommended, None);
    assert_eq!(drum.reference_repeats, 2);
    assert!((drum.reference[0].1 - 30.5).abs() < 1e-12);
    assert!(
        (drum.noise_floor - 0.5 / 30.5).abs() < 1e-12,
        "{}",
        drum.noise_floor
    );
    assert_eq!(packing.reference_repeats, 1);
    assert_eq!(packing.noise_floor, 0.0);
    // F (10 %, 0.02), G (20 %, 0.05); H (30 %, 0.04) is dominated by G.
    assert_eq!(front(drum), ["F", "G"]);

    let md = report(dir).unwrap();
    keep(dir, "accuracy");
    assert!(md.contains("## Speed against error"));
    assert!(
        md.contains("**Recommendation (packing)**: `B` with dt_rayleigh = 0.2"),
        "{md}"
    );
    assert!(md.contains("**Recommendation (drum)**: none"), "{md}");
    for f in [
        "speed_vs_error_packing.png",
        "particle_steps_vs_error_packing.png",
        "speed_vs_error_drum.png",
        "particle_steps_vs_error_drum.png",
    ] {
        check_png(&dir.join("figures").join(f));
        assert!(md.contains(&format!("](figures/{f})")), "{f}");
    }
}

/// Decodes a PNG into (width, height, RGB pixels row by row).
fn png_rgb(path: &Path) -> (u32, u32, Vec<[u8; 3]>) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let dec = png::Decoder::new(std::io::Cursor::new(bytes));
    let mut reader = dec.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    let ch = info.color_type.samples();
    assert!(ch >= 3, "an RGB picture");
    let px = buf[..info.buffer_size()]
        .chunks(ch)
        .map(|p| [p[0], p[1], p[2]])
        .collect();
    (info.width, info.height, px)
}

/// The pixel coordinates (column, row) of every pixel of exactly colour `c`.
fn pixels_of(path: &Path, c: plotters::style::RGBColor) -> Vec<(f64, f64)> {
    let (w, _, px) = png_rgb(path);
    px.iter()
        .enumerate()
        .filter(|(_, p)| **p == [c.0, c.1, c.2])
        .map(|(k, _)| ((k % w as usize) as f64, (k / w as usize) as f64))
        .collect()
}

/// Pearson correlation of the columns and the heights (rows counted upwards) of pixels.
fn slope_sign(pts: &[(f64, f64)]) -> f64 {
    let n = pts.len() as f64;
    let (mx, my) = (
        pts.iter().map(|p| p.0).sum::<f64>() / n,
        pts.iter().map(|p| -p.1).sum::<f64>() / n,
    );
    let cov: f64 = pts.iter().map(|p| (p.0 - mx) * (-p.1 - my)).sum();
    let vx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let vy: f64 = pts.iter().map(|p| (-p.1 - my).powi(2)).sum();
    cov / (vx * vy).sqrt()
}

/// What a line chart shows is its data: a rising series is drawn as pixels of its colour
/// that rise from left to right, a falling one as pixels that fall, each across most of the
/// plot's width; a series of another colour that is not plotted leaves no pixel.
#[test]
fn a_line_chart_draws_its_series_where_the_values_are() {
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("lines.png");
    let x: Vec<f64> = (0..=20).map(|k| k as f64 / 20.0).collect();
    let up: Vec<f64> = x.iter().map(|v| 2.0 * v).collect();
    let down: Vec<f64> = x.iter().map(|v| 2.0 - 2.0 * v).collect();
    plots::line_chart(
        &path,
        &plots::Labels::new("two lines", "x", "y"),
        &[
            plots::Series::new("up", x.clone(), up),
            plots::Series::new("down", x, down),
        ],
        plots::LineOptions::default(),
    )
    .unwrap();
    let (rise, fall) = (
        pixels_of(&path, plots::color(0)),
        pixels_of(&path, plots::color(1)),
    );
    assert!(
        rise.len() > 300 && fall.len() > 300,
        "{} {}",
        rise.len(),
        fall.len()
    );
    // Not +-1: the legend's sample of each colour sits apart from its line (measured -0.81
    // for the falling series); a series drawn flat or the wrong way round is near 0 or of
    // the other sign.
    assert!(
        slope_sign(&rise) > 0.7,
        "series 0 rises: {}",
        slope_sign(&rise)
    );
    assert!(
        slope_sign(&fall) < -0.7,
        "series 1 falls: {}",
        slope_sign(&fall)
    );
    let span = |p: &[(f64, f64)]| {
        p.iter().map(|q| q.0).fold(f64::MIN, f64::max)
            - p.iter().map(|q| q.0).fold(f64::MAX, f64::min)
    };
    assert!(
        span(&rise) > 0.6 * WIDTH as f64,
        "across the plot: {}",
        span(&rise)
    );
    assert!(
        pixels_of(&path, plots::color(2)).is_empty(),
        "no third series"
    );
}

/// The rank picture shows where each rank's particles are: rank 0's particles (left half of
/// the box) and rank 1's (right half) are drawn in their colours on the two sides of the
/// plot, no pixel of one left of the other's.
#[test]
fn a_rank_picture_draws_each_rank_where_its_particles_are() {
    use dembal::dem::{ParticleState, V3};
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("ranks.png");
    let st = |id: u64, x: f64, y: f64| ParticleState {
        id,
        key: dembal::dem::NO_KEY,
        pos: V3::new(x, y, 0.0),
        vel: V3::zeros(),
        omega: V3::zeros(),
        radius: 0.01,
        mass: 1.0,
        material: 0,
    };
    let mut per_rank = vec![Vec::new(), Vec::new()];
    for k in 0..200u64 {
        let y = -0.9 + 1.8 * noise(k);
        per_rank[0].push(st(k, -0.9 + 0.6 * noise(k + 1000), y));
        per_rank[1].push(st(k + 200, 0.3 + 0.6 * noise(k + 2000), y));
    }
    dembal::output::pictures::rank_picture(
        &path,
        "two ranks",
        (V3::new(-1.0, -1.0, -0.01), V3::new(1.0, 1.0, 0.01)),
        &per_rank,
    )
    .unwrap();
    // The rank list on the right repeats the colours: only the plot area counts.
    let plot = |c| -> Vec<(f64, f64)> {
        pixels_of(&path, c)
            .into_iter()
            .filter(|p| p.0 < (WIDTH - 130) as f64)
            .collect()
    };
    let (a, b) = (plot(plots::color(0)), plot(plots::color(1)));
    assert!(a.len() > 500 && b.len() > 500, "{} {}", a.len(), b.len());
    let a_right = a.iter().map(|p| p.0).fold(f64::MIN, f64::max);
    let b_left = b.iter().map(|p| p.0).fold(f64::MAX, f64::min);
    assert!(
        a_right < b_left,
        "rank 0 up to column {a_right}, rank 1 from {b_left}"
    );
}
