//! `dembal report results/<experiment>`: polars queries over the merged runs table, printed
//! as markdown tables and written to `report.md`.
//!
//! One row per combination of the varying parameters (case, partitioner, weight, scheme,
//! ranks, ... : whatever the experiment's matrix varied, read from the `params` column), with
//! the mean and standard deviation over repeats of the time (`modelled_parallel_s` when every
//! run has it, else `counted_parallel_s` when every run has that, as replayed runs do, else
//! `wall_s`), the speed-up against scheme `none` with the same other
//! parameters, the balancing count, the share of time spent balancing and the imbalance.
//! A column the table does not have yet is left out, not an error.
//!
//! Then the figures the data supports (`figures/*.png`, see [`super::figures`]), embedded as
//! `![caption](figures/x.png)`, and for experiments with reference runs the speed against
//! error analysis ([`super::accuracy`]).

use super::columns as c;
use super::figure_list::{remove_stale, Figures};
use super::format::markdown_table;
use super::frame::{self, distinct, first_text, has, param_columns, time_column};
use super::tables::{self, read_parquet};
use super::{accuracy, figures};
use anyhow::Context;
use polars::prelude::*;
use std::fmt::Write as _;
use std::path::Path;

const SCHEME: &str = c::BALANCE_SCHEME;

/// Merges the parts (when the folder has any), runs the queries and returns the markdown;
/// also writes it to `<dir>/report.md`. Parts the merge skipped, a merge that failed (the
/// last merge's tables are then reported) and tables older than their parts are said at the
/// top of the report and on stderr.
pub fn report(dir: &Path) -> anyhow::Result<String> {
    let mut notes = Vec::new();
    if dir.join("parts").is_dir() {
        match tables::merge(dir) {
            Ok(m) => {
                for (p, why) in &m.skipped {
                    notes.push(format!("part `{}` was skipped: {why}", p.display()));
                }
            }
            Err(e) => {
                let msg = format!(
                    "merging the parts of {} failed ({e:#}): the tables below are the last \
                     merge's",
                    dir.display()
                );
                eprintln!("warning: {msg}");
                notes.push(msg);
            }
        }
        let check = tables::check_parts(dir);
        if check.stale() {
            let from = check
                .merged_from
                .map_or("an unknown number of".to_string(), |n| n.to_string());
            let msg = format!(
                "the tables are stale: merged from {from} part(s), {} finished now, {} newer \
                 than the tables (run `dembal collect {}`)",
                check.finished,
                check.newer.len(),
                dir.display()
            );
            eprintln!("warning: {msg}");
            notes.push(msg);
        }
    }
    let path = dir.join("runs.parquet");
    anyhow::ensure!(
        path.is_file(),
        "no {} (run `dembal run EXPERIMENT.toml` first)",
        path.display()
    );
    let runs = read_parquet(&path)?;
    let mut md = render(dir, &runs)?;
    if !notes.is_empty() {
        // After the title line, before everything the notes qualify.
        let at = md.find("\n\n").map_or(0, |k| k + 2);
        let text: String = notes
            .iter()
            .map(|n| format!("> **Warning**: {n}\n\n"))
            .collect();
        md.insert_str(at, &text);
    }
    crate::util::atomic_write(&dir.join("report.md"), md.as_bytes())
        .context("writing report.md")?;
    Ok(md)
}

/// The failed runs' records (`failed/*.json`).
fn failed_files(dir: &Path) -> Vec<std::path::PathBuf> {
    std::fs::read_dir(dir.join("failed"))
        .map(|rd| {
            rd.flatten()
                .map(|e| e.path())
                .filter(|p| p.extension().is_some_and(|x| x == "json"))
                .collect()
        })
        .unwrap_or_default()
}

/// The failed runs: case, parameters and error, so a run that blew up in a sweep (too large a
/// step, too soft a contact) reads as unstable next to the finished ones.
fn failed_table(failed: &[std::path::PathBuf]) -> String {
    let mut rows: Vec<Vec<String>> = failed
        .iter()
        .filter_map(|p| {
            let v: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(p).ok()?).ok()?;
            let s = |k: &str| v.get(k).and_then(|x| x.as_str()).unwrap_or("").to_string();
            let params = v.get(c::PARAMS).map(|p| p.to_string()).unwrap_or_default();
            // The error's last line is the numerical trouble itself (the context chain first).
            let err = s("error").replace('\n', " ").replace('|', "/");
            Some(vec![
                s(c::CASE),
                format!("`{}`", s(c::RUN_ID)),
                format!("`{}`", params.replace('|', "/")),
                err,
            ])
        })
        .collect();
    if rows.is_empty() {
        return String::new();
    }
    rows.sort();
    let head = ["case", "run", "parameters", "error"].map(String::from);
    format!("## Failed runs\n\n{}\n", markdown_table(&head, &rows))
}

fn render(dir: &Path, runs: &DataFrame) -> anyhow::Result<String> {
    let mut md = String::new();
    let name = first_text(runs, c::EXPERIMENT).unwrap_or_else(|| {
        dir.file_name()
            .map(|s| s.to_string_lossy().to_string())
            .unwrap_or_default()
    });
    let failed = failed_files(dir);
    let _ = writeln!(md, "# Report: {name}\n");
    let _ = writeln!(
        md,
        "{} finished runs, {} failed (see `failed/`), from `{}`.\n",
        runs.height(),
        failed.len(),
        dir.display()
    );
    md.push_str(&failed_table(&failed));
    if runs.height() == 0 {
        return Ok(md);
    }
    for (label, col) in [
        ("commit", c::GIT_COMMIT),
        ("host", c::HOST),
        ("cpu", c::CPU),
        ("dembal", c::DEMBAL_VERSION),
    ] {
        let v = distinct(runs, col);
        if !v.is_empty() {
            let _ = writeln!(md, "- {label}: {}", v.join(", "));
        }
    }
    let dirty = distinct(runs, c::GIT_DIRTY);
    if dirty.iter().any(|d| d == "true") {
        let _ = writeln!(
            md,
            "- some runs were made from a tree with uncommitted changes (git_dirty)"
        );
    }
    let time = time_column(runs);
    anyhow::ensure!(
        has(runs, time),
        "the runs table has none of modelled_parallel_s, counted_parallel_s, wall_s"
    );
    let _ = writeln!(
        md,
        "- time: `{time}`{}",
        match time {
            c::WALL_S => " (no modelled parallel time in the table yet: wall time of one process, with `jobs` runs sharing the cores)",
            c::COUNTED_PARALLEL_S => " (counted parallel time: the cost model's price of the slowest rank's work per counting window, plus balancing; deterministic; `modelled_parallel_s` is the measured one)",
            _ => " (modelled parallel time, measured: sum over steps of the slowest rank's CPU time, plus balancing; this table has no counted time)",
        }
    );
    let params = param_columns(runs);
    let mut keys = Vec::new();
    let mut fixed = Vec::new();
    for p in &params {
        let v = distinct(runs, p);
        if v.len() > 1 || p == c::CASE || p == SCHEME {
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
    md.push_str(&frame::markdown(&table));
    md.push_str("\nColumns: `runs` repeats in the mean; `time_mean_s`, `time_std_s` mean and standard deviation over repeats");
    if keys.iter().any(|k| k == SCHEME) {
        md.push_str(
            "; `speedup` time of scheme none with the same other parameters over this time",
        );
    }
    if has(runs, c::LB_TIME_S) {
        md.push_str("; `lb_share` balancing time over total time");
    }
    md.push_str(".\n");
    if let Some(t) = by_scheme(&table, &keys)? {
        md.push_str("\n## By scheme (means over the other parameters)\n\n");
        md.push_str(&frame::markdown(&t));
    }

    let lb_path = dir.join("lb_events.parquet");
    let mut events = None;
    if lb_path.is_file() {
        let ev = read_parquet(&lb_path)?;
        if let Some(t) = lb_summary(runs, &ev, &keys)? {
            md.push_str("\n## Rebalances (lb_events)\n\n");
            md.push_str(&frame::markdown(&t));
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
    embed(&mut md, "\n## Figures\n\n", &figs);
    let cases = accuracy::analyse(runs)?;
    if !cases.is_empty() {
        md.push('\n');
        md.push_str(&accuracy::markdown(&cases));
        let mut acc = Figures::default();
        accuracy::draw(dir, &cases, &mut acc);
        embed(&mut md, "", &acc);
        figs.extend(acc);
    }
    if !figs.notes.is_empty() {
        md.push_str("\nFigures not drawn:\n\n");
        for n in &figs.notes {
            let _ = writeln!(md, "- {n}");
        }
    }
    remove_stale(dir, &figs.figures);
    Ok(md)
}

/// Embeds the drawn figures as `![caption](figures/x.png)`, after `heading` (nothing at all
/// when none was drawn).
fn embed(md: &mut String, heading: &str, figs: &Figures) {
    if figs.figures.is_empty() {
        return;
    }
    md.push_str(heading);
    for f in &figs.figures {
        let _ = writeln!(md, "![{}]({})\n", f.caption, f.file);
    }
}

/// The summary averaged over everything but case, scheme and ranks: the headline numbers.
/// None when the scheme does not vary or nothing else would be averaged over.
fn by_scheme(table: &DataFrame, keys: &[String]) -> anyhow::Result<Option<DataFrame>> {
    let coarse: Vec<String> = [c::CASE, SCHEME, c::BALANCE_RANKS]
        .iter()
        .map(|s| s.to_string())
        .filter(|k| keys.contains(k))
        .collect();
    if !keys.iter().any(|k| k == SCHEME) || coarse.len() >= keys.len() {
        return Ok(None);
    }
    let (aggs, cols) = count_and_means(
        table,
        &coarse,
        c::COMBINATIONS,
        &[
            c::TIME_MEAN_S,
            c::SPEEDUP,
            c::LB_COUNT,
            c::LB_SHARE,
            c::IMBALANCE_MEAN,
        ],
    );
    let t = table
        .clone()
        .lazy()
        .group_by(exprs(&coarse))
        .agg(aggs)
        .sort(names(&coarse), SortMultipleOptions::default())
        .select(exprs(&cols))
        .collect()?;
    Ok(Some(t))
}

/// The aggregations of a table grouped by `keys`: its row count as `count`, then the mean of
/// each of `names` the table has (as Float64); and the output columns, `keys` first.
fn count_and_means(
    df: &DataFrame,
    keys: &[String],
    count: &str,
    names: &[&str],
) -> (Vec<Expr>, Vec<String>) {
    let mut aggs = vec![len().alias(count)];
    let mut cols = keys.to_vec();
    cols.push(count.into());
    for &name in names {
        if has(df, name) {
            aggs.push(col(name).cast(DataType::Float64).mean().alias(name));
            cols.push(name.into());
        }
    }
    (aggs, cols)
}

/// Column expressions of `names`.
fn exprs(names: &[String]) -> Vec<Expr> {
    names.iter().map(|k| col(k.as_str())).collect()
}

/// `names` as polars' sort keys.
fn names(names: &[String]) -> Vec<PlSmallStr> {
    names.iter().map(|k| PlSmallStr::from(k.as_str())).collect()
}

/// The grouped table: one row per combination of `keys`.
pub fn summary(runs: &DataFrame, keys: &[String], time: &str) -> anyhow::Result<DataFrame> {
    let mut aggs = vec![
        len().alias(c::RUN_COUNT),
        col(time).mean().alias(c::TIME_MEAN_S),
        col(time).std(1).alias(c::TIME_STD_S),
    ];
    let mut out_cols: Vec<String> = keys.to_vec();
    out_cols.extend([c::RUN_COUNT, c::TIME_MEAN_S, c::TIME_STD_S].map(String::from));
    let has_scheme = keys.iter().any(|k| k == SCHEME);
    if has_scheme {
        out_cols.push(c::SPEEDUP.into());
    }
    // The balancing time and mean imbalance of the same kind as the time compared by: the
    // modelled (counted) ones beside the counted time, the measured ones otherwise.
    let (lb_time, imbalance_mean) = if time == c::COUNTED_PARALLEL_S {
        (c::COUNTED_LB_S, c::COUNTED_IMBALANCE_MEAN)
    } else {
        (c::LB_TIME_S, c::IMBALANCE_MEAN)
    };
    // Per-run figures over the repeats, each when the table has its column.
    let mut per_run: Vec<(&str, &str, Expr)> = vec![
        (
            c::LB_COUNT,
            c::LB_COUNT,
            col(c::LB_COUNT).cast(DataType::Float64).mean(),
        ),
        (lb_time, c::LB_SHARE, (col(lb_time) / col(time)).mean()),
        (
            imbalance_mean,
            c::IMBALANCE_MEAN,
            col(imbalance_mean).mean(),
        ),
        (
            c::IMBALANCE_MAX,
            c::IMBALANCE_MAX,
            col(c::IMBALANCE_MAX).max(),
        ),
        (c::GHOSTS_MEAN, c::GHOSTS_MEAN, col(c::GHOSTS_MEAN).mean()),
    ];
    if time != c::WALL_S {
        // The wall time next to the modelled time (it is the time column otherwise).
        per_run.push((c::WALL_S, c::WALL_MEAN_S, col(c::WALL_S).mean()));
    }
    for (from, name, agg) in per_run {
        if has(runs, from) {
            aggs.push(agg.alias(name));
            out_cols.push(name.into());
        }
    }
    let group: Vec<Expr> = if keys.is_empty() {
        vec![lit(1).alias("__all")]
    } else {
        exprs(keys)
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
                .chain(std::iter::once(col(c::TIME_MEAN_S).alias("__base_s")))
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
            .with_column((col("__base_s") / col(c::TIME_MEAN_S)).alias(c::SPEEDUP));
    }
    if !keys.is_empty() {
        agg = agg.sort(
            names(keys),
            SortMultipleOptions::default().with_nulls_last(true),
        );
    }
    Ok(agg.select(exprs(&out_cols)).collect()?)
}

/// The rebalances per combination of `keys`: count and per-event means of what the events
/// table has (imbalance before/after, migrated particles, partition and migration times).
pub fn lb_summary(
    runs: &DataFrame,
    events: &DataFrame,
    keys: &[String],
) -> anyhow::Result<Option<DataFrame>> {
    if events.height() == 0 || !has(events, c::RUN_ID) || keys.is_empty() {
        return Ok(None);
    }
    let (aggs, out_cols) = count_and_means(
        events,
        keys,
        c::EVENTS,
        &[
            c::IMBALANCE_BEFORE,
            c::IMBALANCE_AFTER,
            c::MIGRATED_PARTICLES,
            c::MOVED_CELLS,
            c::PARTITION_S,
            c::MIGRATION_S,
            c::REBUILD_S,
        ],
    );
    let mut pick: Vec<Expr> = vec![col(c::RUN_ID)];
    pick.extend(exprs(keys));
    let params = runs.clone().lazy().select(pick);
    let joined = events.clone().lazy().select(
        std::iter::once(col(c::RUN_ID))
            .chain(
                out_cols
                    .iter()
                    .filter(|name| has(events, name) && !keys.contains(name))
                    .map(|name| col(name.as_str())),
            )
            .collect::<Vec<_>>(),
    );
    let joined = joined.join(
        params,
        [col(c::RUN_ID)],
        [col(c::RUN_ID)],
        JoinArgs::new(JoinType::Inner),
    );
    let t = joined
        .group_by(exprs(keys))
        .agg(aggs)
        .sort(
            names(keys),
            SortMultipleOptions::default().with_nulls_last(true),
        )
        .select(exprs(&out_cols))
        .collect()?;
    Ok(Some(t))
}
