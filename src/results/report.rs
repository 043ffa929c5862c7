//! `dembal report results/<experiment>`: polars queries over the merged runs table, printed
//! as markdown tables and written to `report.md`.
//!
//! One row per combination of the varying parameters (case, partitioner, weight, scheme,
//! ranks, ... : whatever the experiment's matrix varied, read from the `params` column), with
//! the mean and standard deviation over repeats of the time (`modelled_parallel_s` when the
//! table has it, else `wall_s`), the speed-up against scheme `none` with the same other
//! parameters, the balancing count, the share of time spent balancing and the imbalance.
//! A column the table does not have yet is left out, not an error.
//!
//! Then the figures the data supports (`figures/*.png`, see [`super::figures`]), embedded as
//! `![caption](figures/x.png)`, and for experiments with reference runs the speed against
//! error analysis ([`super::accuracy`]).

use super::tables::{self, read_parquet};
use super::{accuracy, figures};
use anyhow::Context;
use polars::prelude::*;
use std::fmt::Write as _;
use std::path::Path;

/// Parameter columns shown first, in this order, when the experiment varies them.
const PREFERRED: [&str; 5] = [
    "case",
    "balance_partitioner",
    "balance_weight",
    "balance_scheme",
    "balance_ranks",
];
const SCHEME: &str = "balance_scheme";

/// Merges the parts (when the folder has any), runs the queries and returns the markdown;
/// also writes it to `<dir>/report.md`.
pub fn report(dir: &Path) -> anyhow::Result<String> {
    if dir.join("parts").is_dir() {
        tables::merge(dir).with_context(|| format!("merging the parts of {}", dir.display()))?;
    }
    let path = dir.join("runs.parquet");
    anyhow::ensure!(
        path.is_file(),
        "no {} (run `dembal run EXPERIMENT.toml` first)",
        path.display()
    );
    let runs = read_parquet(&path)?;
    let md = render(dir, &runs)?;
    crate::util::atomic_write(&dir.join("report.md"), md.as_bytes())
        .context("writing report.md")?;
    Ok(md)
}

pub(crate) fn has(df: &DataFrame, name: &str) -> bool {
    df.column(name).is_ok()
}

fn first_str(df: &DataFrame, name: &str) -> Option<String> {
    let c = df.column(name).ok()?;
    match c.get(0).ok()? {
        AnyValue::String(s) => Some(s.to_string()),
        AnyValue::StringOwned(s) => Some(s.to_string()),
        AnyValue::Null => None,
        v => Some(v.to_string()),
    }
}

/// The distinct values of a column, as text.
pub(crate) fn distinct(df: &DataFrame, name: &str) -> Vec<String> {
    let Ok(c) = df.column(name) else {
        return Vec::new();
    };
    let mut out: Vec<String> = Vec::new();
    for i in 0..c.len() {
        let s = c.get(i).map(|v| cell(&v)).unwrap_or_default();
        if !out.contains(&s) {
            out.push(s);
        }
    }
    out
}

/// The parameter columns of a runs table: the keys of its `params` JSON, as column names.
pub(crate) fn param_columns(df: &DataFrame) -> Vec<String> {
    let mut keys: Vec<String> = Vec::new();
    for p in distinct(df, "params") {
        if let Ok(serde_json::Value::Object(m)) = serde_json::from_str::<serde_json::Value>(&p) {
            for k in m.keys() {
                let c = crate::util::text::column_name(k);
                if !keys.contains(&c) {
                    keys.push(c);
                }
            }
        }
    }
    let mut ordered: Vec<String> = PREFERRED
        .iter()
        .map(|s| s.to_string())
        .filter(|p| keys.contains(p))
        .collect();
    ordered.extend(
        keys.into_iter()
            .filter(|k| !PREFERRED.contains(&k.as_str())),
    );
    ordered.retain(|c| has(df, c));
    ordered
}

/// The failed runs (`failed/*.json`): case, parameters and error, so a run that blew up in a
/// sweep (too large a step, too soft a contact) reads as unstable next to the finished ones.
fn failed_table(dir: &Path) -> String {
    let Ok(rd) = std::fs::read_dir(dir.join("failed")) else {
        return String::new();
    };
    let mut rows: Vec<(String, String, String, String)> = rd
        .flatten()
        .filter(|e| e.path().extension().is_some_and(|x| x == "json"))
        .filter_map(|e| {
            let v: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(e.path()).ok()?).ok()?;
            let s = |k: &str| v.get(k).and_then(|x| x.as_str()).unwrap_or("").to_string();
            let params = v.get("params").map(|p| p.to_string()).unwrap_or_default();
            // The error's last line is the numerical trouble itself (the context chain first).
            let err = s("error").replace('\n', " ").replace('|', "/");
            Some((s("case"), s("run_id"), params.replace('|', "/"), err))
        })
        .collect();
    if rows.is_empty() {
        return String::new();
    }
    rows.sort();
    let mut md =
        String::from("## Failed runs\n\n| case | run | parameters | error |\n|---|---|---|---|\n");
    for (c, id, p, e) in rows {
        let _ = writeln!(md, "| {c} | `{id}` | `{p}` | {e} |");
    }
    md.push('\n');
    md
}

fn render(dir: &Path, runs: &DataFrame) -> anyhow::Result<String> {
    let mut md = String::new();
    let name = first_str(runs, "experiment").unwrap_or_else(|| {
        dir.file_name()
            .map(|s| s.to_string_lossy().to_string())
            .unwrap_or_default()
    });
    let failed = std::fs::read_dir(dir.join("failed"))
        .map(|rd| {
            rd.flatten()
                .filter(|e| e.path().extension().is_some_and(|x| x == "json"))
                .count()
        })
        .unwrap_or(0);
    let _ = writeln!(md, "# Report: {name}\n");
    let _ = writeln!(
        md,
        "{} finished runs, {failed} failed (see `failed/`), from `{}`.\n",
        runs.height(),
        dir.display()
    );
    md.push_str(&failed_table(dir));
    if runs.height() == 0 {
        return Ok(md);
    }
    for (label, col) in [
        ("commit", "git_commit"),
        ("host", "host"),
        ("cpu", "cpu"),
        ("dembal", "dembal_version"),
    ] {
        let v = distinct(runs, col);
        if !v.is_empty() {
            let _ = writeln!(md, "- {label}: {}", v.join(", "));
        }
    }
    let dirty = distinct(runs, "git_dirty");
    if dirty.iter().any(|d| d == "true") {
        let _ = writeln!(
            md,
            "- some runs were made from a tree with uncommitted changes (git_dirty)"
        );
    }
    let time = if has(runs, "modelled_parallel_s") {
        "modelled_parallel_s"
    } else {
        "wall_s"
    };
    anyhow::ensure!(
        has(runs, time),
        "the runs table has neither modelled_parallel_s nor wall_s"
    );
    let _ = writeln!(
        md,
        "- time: `{time}`{}",
        if time == "wall_s" {
            " (no modelled parallel time in the table yet: wall time of one process, with `jobs` runs sharing the cores)"
        } else {
            " (modelled parallel time: sum over steps of the slowest rank, plus balancing)"
        }
    );
    let params = param_columns(runs);
    let mut keys = Vec::new();
    let mut fixed = Vec::new();
    for p in &params {
        let v = distinct(runs, p);
        if v.len() > 1 || p == "case" || p == SCHEME {
            keys.push(p.clone());
        } else {
            fixed.push(format!("{p} = {}", v.join("")));
        }
    }
    if !fixed.is_empty() {
        let _ = writeln!(md, "- same for every run: {}", fixed.join(", "));
    }
    md.push('\n');

    let table = summary(runs, &keys, time)?;
    md.push_str(&markdown_table(&table));
    md.push_str("\nColumns: `runs` repeats in the mean; `time_mean_s`, `time_std_s` mean and standard deviation over repeats");
    if keys.iter().any(|k| k == SCHEME) {
        md.push_str(
            "; `speedup` time of scheme none with the same other parameters over this time",
        );
    }
    if has(runs, "lb_time_s") {
        md.push_str("; `lb_share` balancing time over total time");
    }
    md.push_str(".\n");

    // The same, averaged over everything but case, scheme and ranks: the headline numbers.
    let coarse: Vec<String> = ["case", SCHEME, "balance_ranks"]
        .iter()
        .map(|s| s.to_string())
        .filter(|k| keys.contains(k))
        .collect();
    if keys.iter().any(|k| k == SCHEME) && coarse.len() < keys.len() {
        let mut aggs = vec![len().alias("combinations")];
        let mut cols = coarse.clone();
        cols.push("combinations".into());
        for c in [
            "time_mean_s",
            "speedup",
            "lb_count",
            "lb_share",
            "imbalance_mean",
        ] {
            if has(&table, c) {
                aggs.push(col(c).mean().alias(c));
                cols.push(c.into());
            }
        }
        let sort: Vec<PlSmallStr> = coarse
            .iter()
            .map(|k| PlSmallStr::from(k.as_str()))
            .collect();
        let t = table
            .clone()
            .lazy()
            .group_by(coarse.iter().map(|k| col(k.as_str())).collect::<Vec<_>>())
            .agg(aggs)
            .sort(sort, SortMultipleOptions::default())
            .select(cols.iter().map(|c| col(c.as_str())).collect::<Vec<_>>())
            .collect()?;
        md.push_str("\n## By scheme (means over the other parameters)\n\n");
        md.push_str(&markdown_table(&t));
    }

    let lb_path = dir.join("lb_events.parquet");
    let mut events = None;
    if lb_path.is_file() {
        let ev = read_parquet(&lb_path)?;
        if let Some(t) = lb_summary(runs, &ev, &keys)? {
            md.push_str("\n## Rebalances (lb_events)\n\n");
            md.push_str(&markdown_table(&t));
            md.push_str("\nColumns: `events` rebalances over all repeats; the others are means per event.\n");
        }
        events = Some(ev);
    }
    let steps_path = dir.join("steps.parquet");
    let steps = if steps_path.is_file() {
        Some(read_parquet(&steps_path)?)
    } else {
        None
    };

    let mut figs = figures::draw_all(dir, runs, steps.as_ref(), events.as_ref());
    if !figs.figures.is_empty() {
        md.push_str("\n## Figures\n\n");
        for f in &figs.figures {
            let _ = writeln!(md, "![{}]({})\n", f.caption, f.file);
        }
    }
    let cases = accuracy::analyse(runs)?;
    if !cases.is_empty() {
        md.push('\n');
        md.push_str(&accuracy::markdown(&cases));
        let mut acc = figures::Figures::default();
        accuracy::draw(dir, &cases, &mut acc);
        for f in &acc.figures {
            let _ = writeln!(md, "![{}]({})\n", f.caption, f.file);
        }
        figs.figures.extend(acc.figures);
        figs.notes.extend(acc.notes);
    }
    if !figs.notes.is_empty() {
        md.push_str("\nFigures not drawn:\n\n");
        for n in &figs.notes {
            let _ = writeln!(md, "- {n}");
        }
    }
    figures::remove_stale(dir, &figs.figures);
    Ok(md)
}

/// The grouped table: one row per combination of `keys`.
pub fn summary(runs: &DataFrame, keys: &[String], time: &str) -> anyhow::Result<DataFrame> {
    let mut aggs = vec![
        len().alias("runs"),
        col(time).mean().alias("time_mean_s"),
        col(time).std(1).alias("time_std_s"),
    ];
    let mut out_cols: Vec<String> = keys.to_vec();
    out_cols.extend(["runs", "time_mean_s", "time_std_s"].map(String::from));
    let has_scheme = keys.iter().any(|k| k == SCHEME);
    if has_scheme {
        out_cols.push("speedup".into());
    }
    if has(runs, "lb_count") {
        aggs.push(
            col("lb_count")
                .cast(DataType::Float64)
                .mean()
                .alias("lb_count"),
        );
        out_cols.push("lb_count".into());
    }
    if has(runs, "lb_time_s") {
        aggs.push((col("lb_time_s") / col(time)).mean().alias("lb_share"));
        out_cols.push("lb_share".into());
    }
    if has(runs, "imbalance_mean") {
        aggs.push(col("imbalance_mean").mean().alias("imbalance_mean"));
        out_cols.push("imbalance_mean".into());
    }
    if has(runs, "imbalance_max") {
        aggs.push(col("imbalance_max").max().alias("imbalance_max"));
        out_cols.push("imbalance_max".into());
    }
    if has(runs, "ghosts_mean") {
        aggs.push(col("ghosts_mean").mean().alias("ghosts_mean"));
        out_cols.push("ghosts_mean".into());
    }
    if time != "wall_s" && has(runs, "wall_s") {
        aggs.push(col("wall_s").mean().alias("wall_mean_s"));
        out_cols.push("wall_mean_s".into());
    }
    let group: Vec<Expr> = if keys.is_empty() {
        vec![lit(1).alias("__all")]
    } else {
        keys.iter().map(|k| col(k.as_str())).collect()
    };
    let mut agg = runs.clone().lazy().group_by(group).agg(aggs);
    if has_scheme {
        // The baseline: scheme none with the same other parameters (a constant key when none).
        let others: Vec<Expr> = keys
            .iter()
            .filter(|k| *k != SCHEME)
            .map(|k| col(k.as_str()))
            .chain(std::iter::once(lit(1).alias("__join")))
            .collect();
        let agg_k = agg.clone().with_column(lit(1).alias("__join"));
        let base = agg_k.clone().filter(col(SCHEME).eq(lit("none"))).select(
            others
                .iter()
                .cloned()
                .chain(std::iter::once(col("time_mean_s").alias("__base_s")))
                .collect::<Vec<_>>(),
        );
        let on: Vec<Expr> = keys
            .iter()
            .filter(|k| *k != SCHEME)
            .map(|k| col(k.as_str()))
            .chain(std::iter::once(col("__join")))
            .collect();
        agg = agg_k
            .join(
                base,
                on.clone(),
                on,
                JoinArgs {
                    nulls_equal: true,
                    ..JoinArgs::new(JoinType::Left)
                },
            )
            .with_column((col("__base_s") / col("time_mean_s")).alias("speedup"));
    }
    let sort: Vec<PlSmallStr> = keys.iter().map(|k| PlSmallStr::from(k.as_str())).collect();
    if !sort.is_empty() {
        agg = agg.sort(sort, SortMultipleOptions::default().with_nulls_last(true));
    }
    let select: Vec<Expr> = out_cols.iter().map(|c| col(c.as_str())).collect();
    Ok(agg.select(select).collect()?)
}

/// The rebalances per combination of `keys`: count and per-event means of what the events
/// table has (imbalance before/after, migrated particles, partition and migration times).
pub fn lb_summary(
    runs: &DataFrame,
    events: &DataFrame,
    keys: &[String],
) -> anyhow::Result<Option<DataFrame>> {
    if events.height() == 0 || !has(events, "run_id") || keys.is_empty() {
        return Ok(None);
    }
    let mut aggs = vec![len().alias("events")];
    let mut out_cols: Vec<String> = keys.to_vec();
    out_cols.push("events".into());
    for c in [
        "imbalance_before",
        "imbalance_after",
        "migrated_particles",
        "moved_cells",
        "partition_s",
        "migration_s",
        "rebuild_s",
    ] {
        if has(events, c) {
            aggs.push(col(c).cast(DataType::Float64).mean().alias(c));
            out_cols.push(c.into());
        }
    }
    let mut pick: Vec<Expr> = vec![col("run_id")];
    pick.extend(keys.iter().map(|k| col(k.as_str())));
    let params = runs.clone().lazy().select(pick);
    let joined = events.clone().lazy().select(
        std::iter::once(col("run_id"))
            .chain(
                out_cols
                    .iter()
                    .filter(|c| has(events, c) && !keys.contains(c))
                    .map(|c| col(c.as_str())),
            )
            .collect::<Vec<_>>(),
    );
    let joined = joined.join(
        params,
        [col("run_id")],
        [col("run_id")],
        JoinArgs::new(JoinType::Inner),
    );
    let group: Vec<Expr> = keys.iter().map(|k| col(k.as_str())).collect();
    let sort: Vec<PlSmallStr> = keys.iter().map(|k| PlSmallStr::from(k.as_str())).collect();
    let t = joined
        .group_by(group)
        .agg(aggs)
        .sort(sort, SortMultipleOptions::default().with_nulls_last(true))
        .select(out_cols.iter().map(|c| col(c.as_str())).collect::<Vec<_>>())
        .collect()?;
    Ok(Some(t))
}

/// A value for a table cell: floats with four significant digits, null as "–".
pub fn cell(v: &AnyValue) -> String {
    match v {
        AnyValue::Null => "–".into(),
        AnyValue::Float64(f) => sig4(*f),
        AnyValue::Float32(f) => sig4(*f as f64),
        AnyValue::String(s) => s.to_string(),
        AnyValue::StringOwned(s) => s.to_string(),
        other => other.to_string().trim_matches('"').to_string(),
    }
}

fn sig4(f: f64) -> String {
    if !f.is_finite() {
        return f.to_string();
    }
    if f == 0.0 {
        return "0".into();
    }
    let mag = f.abs().log10().floor() as i32;
    if (-3..5).contains(&mag) {
        let decimals = (3 - mag).max(0) as usize;
        format!("{f:.decimals$}")
    } else {
        format!("{f:.3e}")
    }
}

/// A frame as a markdown table.
pub fn markdown_table(df: &DataFrame) -> String {
    let names: Vec<String> = df
        .get_column_names()
        .iter()
        .map(|s| s.to_string())
        .collect();
    let mut rows: Vec<Vec<String>> = Vec::with_capacity(df.height());
    for i in 0..df.height() {
        rows.push(
            df.columns()
                .iter()
                .map(|c| c.get(i).map(|v| cell(&v)).unwrap_or_default())
                .collect(),
        );
    }
    let widths: Vec<usize> = (0..names.len())
        .map(|j| {
            rows.iter()
                .map(|r| r[j].chars().count())
                .chain(std::iter::once(names[j].len()))
                .max()
                .unwrap_or(3)
                .max(3)
        })
        .collect();
    let mut s = String::new();
    let line = |cells: &[String], s: &mut String| {
        s.push('|');
        for (c, w) in cells.iter().zip(&widths) {
            let _ = write!(s, " {c:<w$} |");
        }
        s.push('\n');
    };
    line(&names, &mut s);
    s.push('|');
    for w in &widths {
        let _ = write!(s, "{}|", "-".repeat(w + 2));
    }
    s.push('\n');
    for r in &rows {
        line(r, &mut s);
    }
    s
}
