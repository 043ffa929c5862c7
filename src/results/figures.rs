//! The report's figures, drawn from the merged tables into `<dir>/figures/*.png`: whichever
//! the experiment's data supports, decided from which parameter columns vary (the keys of the
//! `params` column, as in the report tables). Per case (the title names it):
//!
//! - `time_vs_<alpha|beta>_<case>[_<partitioner>].png`: time (mean over repeats, error bars:
//!   standard deviation) against `balance_alpha` or `balance_beta`, whichever varies, one line
//!   per `balance_weight`, log x (paper figure 3). Runs of scheme `none` are left out when
//!   other schemes are present.
//! - `lb_cost_vs_particles_<case>.png`, `lb_cost_vs_ranks_<case>.png`: balancing time per call
//!   (lb_events `partition_s + migration_s + rebuild_s`, mean per run, then mean and standard
//!   deviation over runs) against `particles` / `balance_ranks` when they vary, one line per
//!   partitioner (paper figure 4).
//! - `time_split_vs_frequency_<case>[_<partitioner>].png`: scheme `frequent` runs with more
//!   than one `balance_every`: stacked bars of simulation (time - lb_time_s) and balancing
//!   (lb_time_s, red) against the balancing frequency 1/balance_every (paper figure 5).
//! - `time_by_scheme_<case>[_r<ranks>].png`: grouped bars of the time per partitioner, one bar
//!   per scheme (paper figures 8, 10, 11), when the experiment varies the scheme.
//! - `imbalance_<case>_<scheme>.png`: `weight_imbalance` and `load_imbalance` of the steps
//!   table against time for one run per scheme (the first partitioner, weight, ranks and value
//!   of every other varying parameter; the first repeat), its rebalances as vertical lines.
//!
//! The speed-against-error figures are drawn by [`crate::results::accuracy`].

use super::plots::{self, BarSeries, Labels, LineOptions, Series, BALANCING_RED};
use super::report::{cell, distinct, has, param_columns};
use polars::prelude::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// One drawn figure: its path relative to the results folder (`figures/x.png`) and caption.
#[derive(Clone, Debug, PartialEq)]
pub struct Figure {
    pub file: String,
    pub caption: String,
}

/// What [`draw_all`] produced: the figures, and notes on figures that could not be drawn.
#[derive(Clone, Debug, Default)]
pub struct Figures {
    pub figures: Vec<Figure>,
    pub notes: Vec<String>,
}

impl Figures {
    /// Records the outcome of drawing one figure.
    pub fn push(&mut self, file: &str, caption: String, result: anyhow::Result<()>) {
        match result {
            Ok(()) => self.figures.push(Figure {
                file: format!("figures/{file}"),
                caption,
            }),
            Err(e) => self.notes.push(format!("{file}: {e:#}")),
        }
    }
}

/// A column as numbers (cast to Float64; null or not castable: None). None if absent.
pub fn num(df: &DataFrame, name: &str) -> Option<Vec<Option<f64>>> {
    let c = df.column(name).ok()?;
    let c = c.cast(&DataType::Float64).ok()?;
    let s = c.as_materialized_series();
    let ca = s.f64().ok()?;
    Some((0..ca.len()).map(|i| ca.get(i)).collect())
}

/// A column as text (the report's cell formatting; null: None). None if absent.
pub fn text(df: &DataFrame, name: &str) -> Option<Vec<Option<String>>> {
    let c = df.column(name).ok()?;
    Some(
        (0..c.len())
            .map(|i| match c.get(i) {
                Ok(AnyValue::Null) | Err(_) => None,
                Ok(v) => Some(cell(&v)),
            })
            .collect(),
    )
}

/// Mean and sample standard deviation (0 for fewer than two values) of the finite values.
pub fn mean_std(v: &[f64]) -> (f64, f64) {
    let v: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return (f64::NAN, 0.0);
    }
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    if v.len() < 2 {
        return (m, 0.0);
    }
    let var = v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (n - 1.0);
    (m, var.sqrt())
}

/// A file-name-safe version of a value.
pub fn slug(s: &str) -> String {
    let mut out: String = s
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '.' {
                c
            } else {
                '-'
            }
        })
        .collect();
    while out.contains("--") {
        out = out.replace("--", "-");
    }
    out.trim_matches('-').to_string()
}

const SCHEME_ORDER: [&str; 4] = ["none", "once", "frequent", "dynamic"];

/// Sorts values: numerically if they all parse, schemes in their natural order, else text.
pub fn sort_values(v: &mut [String]) {
    if v.iter().all(|s| s.parse::<f64>().is_ok()) {
        v.sort_by(|a, b| {
            a.parse::<f64>()
                .unwrap()
                .total_cmp(&b.parse::<f64>().unwrap())
        });
    } else if v.iter().all(|s| SCHEME_ORDER.contains(&s.as_str())) {
        v.sort_by_key(|s| SCHEME_ORDER.iter().position(|x| x == s));
    } else {
        v.sort();
    }
}

/// The runs table with its columns pulled out once.
struct Runs<'a> {
    df: &'a DataFrame,
    n: usize,
    case: Vec<String>,
    time: Vec<Option<f64>>,
    time_col: &'static str,
    /// Parameter columns whose values differ between runs (other than case).
    varying: Vec<String>,
}

impl<'a> Runs<'a> {
    fn new(df: &'a DataFrame) -> Option<Self> {
        let time_col = if has(df, "modelled_parallel_s") {
            "modelled_parallel_s"
        } else {
            "wall_s"
        };
        let time = num(df, time_col)?;
        let n = df.height();
        let case = text(df, "case")
            .map(|v| v.into_iter().map(|c| c.unwrap_or_default()).collect())
            .unwrap_or_else(|| vec![String::new(); n]);
        let varying = param_columns(df)
            .into_iter()
            .filter(|c| c != "case" && distinct(df, c).len() > 1)
            .collect();
        Some(Runs {
            df,
            n,
            case,
            time,
            time_col,
            varying,
        })
    }
    fn varies(&self, c: &str) -> bool {
        self.varying.iter().any(|v| v == c)
    }
    fn text(&self, c: &str) -> Vec<String> {
        text(self.df, c)
            .map(|v| {
                v.into_iter()
                    .map(|x| x.unwrap_or_else(|| "–".into()))
                    .collect()
            })
            .unwrap_or_else(|| vec!["–".into(); self.n])
    }
    fn num(&self, c: &str) -> Vec<Option<f64>> {
        num(self.df, c).unwrap_or_else(|| vec![None; self.n])
    }
    fn cases(&self) -> Vec<String> {
        let mut c: Vec<String> = Vec::new();
        for x in &self.case {
            if !c.contains(x) {
                c.push(x.clone());
            }
        }
        c.sort();
        c
    }
    fn partitioner_col(&self) -> Option<&'static str> {
        ["balance_partitioner", "partitioner"]
            .into_iter()
            .find(|c| has(self.df, c))
    }
    fn time_label(&self) -> &'static str {
        if self.time_col == "modelled_parallel_s" {
            "modelled parallel time (s)"
        } else {
            "wall time (s)"
        }
    }
}

/// Distinct values in first-seen order, then sorted by [`sort_values`].
fn sorted_distinct<'b>(v: impl Iterator<Item = &'b String>) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for x in v {
        if !out.contains(x) {
            out.push(x.clone());
        }
    }
    sort_values(&mut out);
    out
}

/// Draws every figure the data supports into `<dir>/figures/`. PNGs left there from an
/// earlier report that this one did not draw are removed.
pub fn draw_all(
    dir: &Path,
    runs: &DataFrame,
    steps: Option<&DataFrame>,
    events: Option<&DataFrame>,
) -> Figures {
    let mut out = Figures::default();
    let fig_dir = dir.join("figures");
    if let Some(r) = Runs::new(runs) {
        if r.n > 0 {
            alpha_beta(&fig_dir, &r, &mut out);
            if let Some(ev) = events {
                lb_cost(&fig_dir, &r, ev, &mut out);
            }
            frequency_split(&fig_dir, &r, &mut out);
            scheme_bars(&fig_dir, &r, &mut out);
            if let Some(st) = steps {
                imbalance(&fig_dir, &r, st, events, &mut out);
                scene_series(&fig_dir, &r, st, &mut out);
            }
        }
    }
    out
}

/// The file-name prefixes of the report's figures (only these are ever removed as stale).
pub const PREFIXES: [&str; 8] = [
    "series_",
    "time_vs_",
    "lb_cost_vs_",
    "time_split_vs_frequency_",
    "time_by_scheme_",
    "imbalance_",
    "speed_vs_error_",
    "particle_steps_vs_error_",
];

/// Removes the report's figures (`figures/<PREFIXES>*.png`) that are not in `keep` (paths
/// relative to the results folder): left from an earlier report whose data supported them.
/// Other files in `figures/` are left alone.
pub fn remove_stale(dir: &Path, keep: &[Figure]) {
    let Ok(rd) = std::fs::read_dir(dir.join("figures")) else {
        return;
    };
    for e in rd.flatten() {
        let p = e.path();
        let name = e.file_name().to_string_lossy().to_string();
        if p.extension().is_some_and(|x| x == "png") && PREFIXES.iter().any(|x| name.starts_with(x))
        {
            let rel = format!("figures/{}", e.file_name().to_string_lossy());
            if !keep.iter().any(|f| f.file == rel) {
                let _ = std::fs::remove_file(&p);
            }
        }
    }
}

fn path(fig_dir: &Path, file: &str) -> PathBuf {
    fig_dir.join(file)
}

/// Groups row indices by a key.
fn group<K: Ord>(
    rows: impl Iterator<Item = usize>,
    key: impl Fn(usize) -> K,
) -> BTreeMap<K, Vec<usize>> {
    let mut m: BTreeMap<K, Vec<usize>> = BTreeMap::new();
    for i in rows {
        m.entry(key(i)).or_default().push(i);
    }
    m
}

/// (a) time against balance_alpha / balance_beta, one series per weight model.
fn alpha_beta(fig_dir: &Path, r: &Runs, out: &mut Figures) {
    let Some(xcol) = ["balance_alpha", "balance_beta"]
        .into_iter()
        .find(|c| r.varies(c))
    else {
        return;
    };
    let xs = r.num(xcol);
    let weight = r.text("balance_weight");
    let scheme = r.text("balance_scheme");
    let skip_none = scheme.iter().any(|s| s != "none" && s != "–");
    let part_col = r.partitioner_col().filter(|c| r.varies(c));
    let part = part_col.map(|c| r.text(c));
    for case in r.cases() {
        let rows: Vec<usize> = (0..r.n)
            .filter(|&i| r.case[i] == case && xs[i].is_some() && r.time[i].is_some())
            .filter(|&i| !(skip_none && scheme[i] == "none"))
            .collect();
        let panels = group(rows.into_iter(), |i| {
            part.as_ref().map(|p| p[i].clone()).unwrap_or_default()
        });
        for (p, rows) in panels {
            let log_x = rows.iter().all(|&i| xs[i].unwrap() > 0.0);
            let mut series = Vec::new();
            let mut weights: Vec<String> = sorted_distinct(rows.iter().map(|&i| &weight[i]));
            weights.dedup();
            for w in &weights {
                let by_x = group(rows.iter().copied().filter(|&i| &weight[i] == w), |i| {
                    ordered(xs[i].unwrap())
                });
                let mut s = Series::new(
                    if w == "–" {
                        "all runs".to_string()
                    } else {
                        format!("weight {w}")
                    },
                    Vec::new(),
                    Vec::new(),
                );
                let mut e = Vec::new();
                for (x, rows) in by_x {
                    let t: Vec<f64> = rows.iter().filter_map(|&i| r.time[i]).collect();
                    let (m, sd) = mean_std(&t);
                    s.x.push(x.0);
                    s.y.push(m);
                    e.push(sd);
                }
                series.push(s.with_err(e));
            }
            let short = xcol.trim_start_matches("balance_");
            let suffix = if p.is_empty() {
                String::new()
            } else {
                format!("_{}", slug(&p))
            };
            let file = format!("time_vs_{short}_{}{suffix}.png", slug(&case));
            let part_txt = if p.is_empty() {
                String::new()
            } else {
                format!(", {p}")
            };
            let title = format!("{case}{part_txt}: time against weight {short}");
            let labels = Labels::new(
                &title,
                format!("{xcol} (weight coefficient, –; log scale)"),
                r.time_label(),
            );
            let res = plots::line_chart(
                &path(fig_dir, &file),
                &labels,
                &series,
                LineOptions {
                    log_x,
                    ..LineOptions::default()
                },
            );
            out.push(
                &file,
                format!(
                    "{title}: {} (mean over repeats{}{}, bars: standard deviation), one line per weight model",
                    r.time_col,
                    averaged_over(r, &[xcol, "balance_weight", "balance_partitioner"]),
                    if skip_none { ", scheme none left out" } else { "" }
                ),
                res,
            );
        }
    }
}

/// " and over a, b" for the varying parameters not in `shown` (empty when none).
fn averaged_over(r: &Runs, shown: &[&str]) -> String {
    let rest: Vec<&str> = r
        .varying
        .iter()
        .map(|s| s.as_str())
        .filter(|c| !shown.contains(c))
        .collect();
    if rest.is_empty() {
        String::new()
    } else {
        format!(" and over {}", rest.join(", "))
    }
}

/// A totally ordered f64 key.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Ordered(f64);
impl Eq for Ordered {}
impl PartialOrd for Ordered {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Ordered {
    fn cmp(&self, o: &Self) -> std::cmp::Ordering {
        self.0.total_cmp(&o.0)
    }
}
fn ordered(x: f64) -> Ordered {
    Ordered(x)
}

/// (b) balancing time per call against particles and against ranks, per partitioner.
fn lb_cost(fig_dir: &Path, r: &Runs, events: &DataFrame, out: &mut Figures) {
    if events.height() == 0 {
        return;
    }
    let Some(ids) = text(events, "run_id") else {
        return;
    };
    let parts: Vec<Vec<Option<f64>>> = ["partition_s", "migration_s", "rebuild_s"]
        .iter()
        .filter_map(|c| num(events, c))
        .collect();
    if parts.is_empty() {
        return;
    }
    // Mean cost per call of each run.
    let mut per_run: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    for (k, id) in ids.iter().enumerate() {
        let Some(id) = id else { continue };
        let c: f64 = parts.iter().map(|p| p[k].unwrap_or(0.0)).sum();
        per_run.entry(id.clone()).or_default().push(c);
    }
    let run_id = r.text("run_id");
    let cost: Vec<Option<f64>> = run_id
        .iter()
        .map(|id| per_run.get(id).map(|v| mean_std(v).0))
        .collect();
    let part_col = r.partitioner_col();
    let part = part_col
        .map(|c| r.text(c))
        .unwrap_or_else(|| vec!["–".into(); r.n]);
    for (xcol, short, xlabel, other) in [
        (
            "particles",
            "particles",
            "particles (count; log scale)",
            "balance_ranks",
        ),
        (
            "balance_ranks",
            "ranks",
            "ranks (count; log scale)",
            "particles",
        ),
    ] {
        let xs = r.num(xcol);
        let os = r.num(other);
        for case in r.cases() {
            let rows: Vec<usize> = (0..r.n)
                .filter(|&i| r.case[i] == case && cost[i].is_some() && xs[i].is_some())
                .collect();
            // Hold the other variable at its most common value (a sweep over particles at
            // 8 ranks and one over ranks at 30 000 particles share the point (30 000, 8)):
            // a curve against ranks must not average over particle counts.
            let mut counts: BTreeMap<String, usize> = BTreeMap::new();
            for &i in &rows {
                *counts.entry(format!("{:?}", os[i])).or_default() += 1;
            }
            let mode = counts
                .iter()
                .max_by_key(|(_, c)| **c)
                .map(|(k, _)| k.clone())
                .unwrap_or_default();
            let rows: Vec<usize> = rows
                .into_iter()
                .filter(|&i| format!("{:?}", os[i]) == mode)
                .collect();
            let distinct_x = sorted_distinct(
                rows.iter()
                    .map(|&i| xs[i].unwrap().to_string())
                    .collect::<Vec<_>>()
                    .iter(),
            );
            if distinct_x.len() < 2 {
                continue;
            }
            let mut series = Vec::new();
            for p in sorted_distinct(rows.iter().map(|&i| &part[i])) {
                let by_x = group(rows.iter().copied().filter(|&i| part[i] == p), |i| {
                    ordered(xs[i].unwrap())
                });
                let mut s = Series::new(
                    if p == "–" {
                        "all runs".to_string()
                    } else {
                        p.clone()
                    },
                    Vec::new(),
                    Vec::new(),
                );
                let mut e = Vec::new();
                for (x, rows) in by_x {
                    let c: Vec<f64> = rows.iter().filter_map(|&i| cost[i]).collect();
                    let (m, sd) = mean_std(&c);
                    s.x.push(x.0);
                    s.y.push(m);
                    e.push(sd);
                }
                series.push(s.with_err(e));
            }
            let file = format!("lb_cost_vs_{short}_{}.png", slug(&case));
            let held = rows
                .first()
                .and_then(|&i| os[i])
                .map(|v| format!(" ({} = {})", other.trim_start_matches("balance_"), v))
                .unwrap_or_default();
            let title = format!("{case}: balancing time per call against {short}{held}");
            let labels = Labels::new(
                &title,
                xlabel,
                "partition + migration + rebuild per call (s; log scale)",
            );
            let log_x = rows.iter().all(|&i| xs[i].unwrap() > 0.0);
            let res = plots::line_chart(
                &path(fig_dir, &file),
                &labels,
                &series,
                LineOptions {
                    log_x,
                    log_y: true,
                    ..LineOptions::default()
                },
            );
            out.push(
                &file,
                format!(
                    "{title}: mean over each run's rebalances of partition_s + migration_s + rebuild_s, then mean over runs (bars: standard deviation over runs), one line per partitioner"
                ),
                res,
            );
        }
    }
}

/// (c) scheme frequent: simulation and balancing time against balancing frequency.
fn frequency_split(fig_dir: &Path, r: &Runs, out: &mut Figures) {
    if !has(r.df, "lb_time_s") || !has(r.df, "balance_every") {
        return;
    }
    let scheme = r.text("balance_scheme");
    let every = r.num("balance_every");
    let lb = r.num("lb_time_s");
    let part_col = r.partitioner_col();
    let part = part_col
        .map(|c| r.text(c))
        .unwrap_or_else(|| vec!["–".into(); r.n]);
    for case in r.cases() {
        let rows: Vec<usize> = (0..r.n)
            .filter(|&i| {
                r.case[i] == case
                    && scheme[i] == "frequent"
                    && every[i].is_some_and(|e| e > 0.0)
                    && r.time[i].is_some()
                    && lb[i].is_some()
            })
            .collect();
        let several = sorted_distinct(rows.iter().map(|&i| &part[i])).len() > 1;
        for (p, rows) in group(rows.into_iter(), |i| part[i].clone()) {
            let by_f = group(rows.iter().copied(), |i| ordered(1.0 / every[i].unwrap()));
            if by_f.len() < 2 {
                continue;
            }
            let mut cats = Vec::new();
            let mut sim = Vec::new();
            let mut bal = Vec::new();
            for (f, rows) in by_f {
                cats.push(format!("{} Hz", plots_tick(f.0)));
                let s: Vec<f64> = rows
                    .iter()
                    .map(|&i| r.time[i].unwrap() - lb[i].unwrap())
                    .collect();
                let b: Vec<f64> = rows.iter().map(|&i| lb[i].unwrap()).collect();
                sim.push(mean_std(&s).0);
                bal.push(mean_std(&b).0);
            }
            let suffix = if several {
                format!("_{}", slug(&p))
            } else {
                String::new()
            };
            let file = format!("time_split_vs_frequency_{}{suffix}.png", slug(&case));
            let ptxt = if p == "–" {
                String::new()
            } else {
                format!(", {p}")
            };
            let title = format!("{case}{ptxt}: scheme frequent, time against balancing frequency");
            let labels = Labels::new(
                &title,
                "balancing frequency 1/balance_every (Hz)",
                r.time_label(),
            );
            let layers = [
                BarSeries::new("simulation", sim),
                BarSeries {
                    color: Some(BALANCING_RED),
                    ..BarSeries::new("balancing (lb_time_s)", bal)
                },
            ];
            let res = plots::stacked_bars(&path(fig_dir, &file), &labels, &cats, &layers);
            out.push(
                &file,
                format!(
                    "{title}: {} split into simulation ({} - lb_time_s) and balancing (lb_time_s, red), means over runs",
                    r.time_col, r.time_col
                ),
                res,
            );
        }
    }
}

fn plots_tick(v: f64) -> String {
    let s = format!("{v:.3}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

/// (d) per-scheme bars of the time for each case, grouped by partitioner.
fn scheme_bars(fig_dir: &Path, r: &Runs, out: &mut Figures) {
    if !has(r.df, "balance_scheme") {
        return;
    }
    // A figure "per scheme" needs schemes to compare: with one scheme the bars would only
    // average over whatever else the experiment varies (the particle counts of a cost study).
    if !r.varies("balance_scheme") {
        return;
    }
    let scheme = r.text("balance_scheme");
    let part = r
        .partitioner_col()
        .map(|c| r.text(c))
        .unwrap_or_else(|| vec!["–".into(); r.n]);
    let ranks = r.text("balance_ranks");
    let by_ranks = r.varies("balance_ranks");
    for case in r.cases() {
        let rows: Vec<usize> = (0..r.n)
            .filter(|&i| r.case[i] == case && r.time[i].is_some())
            .collect();
        let panels = group(rows.into_iter(), |i| {
            if by_ranks {
                ranks[i].clone()
            } else {
                String::new()
            }
        });
        let mut panels: Vec<(String, Vec<usize>)> = panels.into_iter().collect();
        let mut keys: Vec<String> = panels.iter().map(|p| p.0.clone()).collect();
        sort_values(&mut keys);
        panels.sort_by_key(|p| keys.iter().position(|k| *k == p.0));
        for (rk, rows) in panels {
            let parts = sorted_distinct(rows.iter().map(|&i| &part[i]));
            let schemes = sorted_distinct(rows.iter().map(|&i| &scheme[i]));
            if parts.len() < 2 && schemes.len() < 2 {
                continue;
            }
            let series: Vec<BarSeries> = schemes
                .iter()
                .map(|s| {
                    let mut vals = Vec::new();
                    let mut errs = Vec::new();
                    for p in &parts {
                        let t: Vec<f64> = rows
                            .iter()
                            .filter(|&&i| &scheme[i] == s && &part[i] == p)
                            .filter_map(|&i| r.time[i])
                            .collect();
                        let (m, sd) = mean_std(&t);
                        vals.push(m);
                        errs.push(sd);
                    }
                    BarSeries {
                        err: Some(errs),
                        ..BarSeries::new(format!("scheme {s}"), vals)
                    }
                })
                .collect();
            let (suffix, rtxt) = if by_ranks {
                (format!("_r{}", slug(&rk)), format!(", {rk} ranks"))
            } else {
                (String::new(), String::new())
            };
            let file = format!("time_by_scheme_{}{suffix}.png", slug(&case));
            let title = format!("{case}{rtxt}: time per partitioner and scheme");
            let labels = Labels::new(&title, "partitioner", r.time_label());
            let res = plots::grouped_bars(&path(fig_dir, &file), &labels, &parts, &series);
            out.push(
                &file,
                format!(
                    "{title}: {} mean over repeats{} (bars: standard deviation)",
                    r.time_col,
                    averaged_over(
                        r,
                        &["balance_scheme", "balance_ranks", "balance_partitioner"]
                    ),
                ),
                res,
            );
        }
    }
}

/// The sampled scene metric of each case (steps.metric_*) against time, one line per run (at
/// most `MAX_SERIES`, in run-id order): the silo's discharged mass, the drum's repose angle,
/// the V-blender's Lacey index. Not the packing: its core solid fraction describes a settled
/// bed and means nothing while the particles still fall.
const SERIES: [(&str, &str, &str); 3] = [
    ("silo", "metric_discharged_mass_kg", "discharged mass (kg)"),
    (
        "drum",
        "metric_repose_angle_deg",
        "dynamic angle of repose (deg)",
    ),
    (
        "vblender",
        "metric_lacey_mixing_index",
        "Lacey mixing index (-)",
    ),
];
const MAX_SERIES: usize = 8;

fn scene_series(fig_dir: &Path, r: &Runs, steps: &DataFrame, out: &mut Figures) {
    let (Some(sid), Some(st)) = (text(steps, "run_id"), num(steps, "time")) else {
        return;
    };
    let run_id = r.text("run_id");
    for case in r.cases() {
        let Some(&(_, col, ylabel)) = SERIES.iter().find(|s| s.0 == case) else {
            continue;
        };
        let Some(v) = num(steps, col) else { continue };
        let mut ids: Vec<&String> = (0..r.n)
            .filter(|&i| r.case[i] == case)
            .map(|i| &run_id[i])
            .collect();
        ids.sort();
        ids.truncate(MAX_SERIES);
        let mut series = Vec::new();
        for id in &ids {
            let (mut x, mut y) = (Vec::new(), Vec::new());
            for k in 0..st.len() {
                if sid[k].as_deref() == Some(id.as_str()) {
                    if let (Some(t), Some(m)) = (st[k], v[k]) {
                        x.push(t);
                        y.push(m);
                    }
                }
            }
            if x.len() >= 2 {
                let label = match r.varying.first() {
                    Some(c) => {
                        let i = run_id.iter().position(|x| x == *id).unwrap_or(0);
                        format!("{} ({})", id, r.text(c)[i])
                    }
                    None => id.to_string(),
                };
                series.push(Series::new(label, x, y));
            }
        }
        if series.is_empty() {
            continue;
        }
        let file = format!("series_{}.png", slug(&case));
        let title = format!(
            "{case}: {} against time",
            ylabel.split(" (").next().unwrap_or(col)
        );
        let res = plots::line_chart(
            &path(fig_dir, &file),
            &Labels::new(&title, "simulated time (s)", ylabel),
            &series,
            LineOptions {
                lines: true,
                markers: false,
                ..LineOptions::default()
            },
        );
        out.push(
            &file,
            format!(
                "{title}: `{col}` of the steps table (sampled every output.every), one line per run (at most {MAX_SERIES})"
            ),
            res,
        );
    }
}

/// (e) imbalance against time, one run per scheme, rebalances marked.
fn imbalance(
    fig_dir: &Path,
    r: &Runs,
    steps: &DataFrame,
    events: Option<&DataFrame>,
    out: &mut Figures,
) {
    // Imbalance needs ranks to be imbalanced: not for one-rank studies (speed against error),
    // nor without a scheme to name the figure by.
    // (`ranks` is the summary's rank count, `balance_ranks` the parameter.)
    let ranks = if has(r.df, "ranks") {
        r.num("ranks")
    } else {
        r.num("balance_ranks")
    };
    let one_rank =
        ranks.iter().any(|x| x.is_some()) && ranks.iter().all(|x| x.is_none_or(|v| v <= 1.0));
    if steps.height() == 0 || !has(r.df, "balance_scheme") || one_rank {
        return;
    }
    let (Some(sid), Some(st)) = (text(steps, "run_id"), num(steps, "time")) else {
        return;
    };
    let wi = num(steps, "weight_imbalance");
    let li = num(steps, "load_imbalance");
    if wi.is_none() && li.is_none() {
        return;
    }
    let ev = events.and_then(|e| Some((text(e, "run_id")?, num(e, "time")?)));
    let run_id = r.text("run_id");
    let scheme = r.text("balance_scheme");
    let repeat = r.num("repeat");
    // The other varying parameters, pinned to their first value.
    let pinned: Vec<(String, Vec<String>)> = r
        .varying
        .iter()
        .filter(|c| c.as_str() != "balance_scheme")
        .map(|c| (c.clone(), r.text(c)))
        .collect();
    for case in r.cases() {
        let rows: Vec<usize> = (0..r.n).filter(|&i| r.case[i] == case).collect();
        let mut chosen_rows = rows.clone();
        let mut pins = Vec::new();
        for (c, v) in &pinned {
            let first = sorted_distinct(chosen_rows.iter().map(|&i| &v[i]));
            if let Some(f) = first.first() {
                chosen_rows.retain(|&i| &v[i] == f);
                pins.push(format!("{c} = {f}"));
            }
        }
        for s in sorted_distinct(rows.iter().map(|&i| &scheme[i])) {
            let pick = |cands: &[usize]| {
                cands
                    .iter()
                    .copied()
                    .filter(|&i| scheme[i] == s)
                    .min_by(|&a, &b| {
                        repeat[a]
                            .unwrap_or(0.0)
                            .total_cmp(&repeat[b].unwrap_or(0.0))
                            .then(run_id[a].cmp(&run_id[b]))
                    })
            };
            let (i, pinned_ok) = match pick(&chosen_rows) {
                Some(i) => (i, true),
                None => match pick(&rows) {
                    Some(i) => (i, false),
                    None => continue,
                },
            };
            let id = &run_id[i];
            let mut k: Vec<usize> = (0..sid.len())
                .filter(|&k| sid[k].as_deref() == Some(id.as_str()) && st[k].is_some())
                .collect();
            if k.is_empty() {
                continue;
            }
            k.sort_by(|&a, &b| st[a].unwrap().total_cmp(&st[b].unwrap()));
            let t: Vec<f64> = k.iter().map(|&k| st[k].unwrap()).collect();
            let mut series = Vec::new();
            if let Some(w) = &wi {
                series.push(Series::new(
                    "weight imbalance (max/mean cell weight per rank)",
                    t.clone(),
                    k.iter().map(|&k| w[k].unwrap_or(f64::NAN)).collect(),
                ));
            }
            if let Some(l) = &li {
                series.push(Series::new(
                    "load imbalance (slowest/mean rank time)",
                    t.clone(),
                    k.iter().map(|&k| l[k].unwrap_or(f64::NAN)).collect(),
                ));
            }
            let marks: Vec<f64> = ev
                .as_ref()
                .map(|(eid, et)| {
                    (0..eid.len())
                        .filter(|&j| eid[j].as_deref() == Some(id.as_str()))
                        .filter_map(|j| et[j])
                        .collect()
                })
                .unwrap_or_default();
            let file = format!("imbalance_{}_{}.png", slug(&case), slug(&s));
            let stxt = if s == "–" {
                String::new()
            } else {
                format!(", scheme {s}")
            };
            let title = format!("{case}{stxt}: imbalance against time");
            let labels = Labels::new(&title, "simulated time (s)", "imbalance (max/mean, –)");
            let res = plots::time_series(
                &path(fig_dir, &file),
                &labels,
                &series,
                &marks,
                "rebalance",
                LineOptions {
                    markers: false,
                    ..LineOptions::default()
                },
            );
            let which = if pinned_ok && !pins.is_empty() {
                format!(" ({})", pins.join(", "))
            } else {
                String::new()
            };
            out.push(
                &file,
                format!(
                    "{title}: run {id}{which}; vertical lines: its {} rebalances (lb_events)",
                    marks.len()
                ),
                res,
            );
        }
    }
}
