//! The Parquet tables: rows built generically from anything serde can serialize, per-run part
//! files written atomically, and their merge into one table per kind with polars.
//!
//! Layout of an experiment folder (see results/README.md for the columns):
//!
//! ```text
//! results/<experiment>/
//!   parts/<run id>/steps.parquet      written first (simulated runs only)
//!   parts/<run id>/lb_events.parquet
//!   parts/<run id>/runs.parquet       written last: a readable one with rows marks the run finished
//!   failed/<run id>.json              a run that failed (error, parameters); retried next time
//!   runs.parquet steps.parquet lb_events.parquet   merged from every finished part; each
//!                                   carries the count of parts it came from (key-value
//!                                   metadata `dembal.parts`), so a stale merge shows
//!   manifest.json                     the planned runs of the last `dembal run`
//!   report.md                         `dembal report`
//! ```
//!
//! Flattening rules (so new fields of the simulator's records become columns by themselves):
//! numbers become Int64 (integers) or Float64, strings Utf8, booleans Boolean, arrays of numbers
//! List(Float64), other arrays their JSON text; a nested object `x` becomes columns `x_<key>`,
//! except `metrics`, whose entries become `metric_<name>`. Every file is written under a
//! temporary name and renamed, so no reader ever sees half a file.
//!
//! A part damaged by hand or by a full disk (truncated, empty, not Parquet, no rows in its
//! runs part) is not finished: `dembal run` removes and redoes it, the merge skips the run
//! with a warning naming the file instead of failing on it, and [`check_parts`] lists it.

use super::columns as c;
use crate::util::atomic_write;
use polars::prelude::*;
use std::path::{Path, PathBuf};

/// The three tables, in the order a run writes its parts (runs last: the commit marker).
pub const TABLES: [&str; 3] = ["steps", "lb_events", "runs"];

/// The columns an lb_events table has even when no run balanced (the table is then empty):
/// `balance::LbEvent`'s fields. A run that balanced writes whatever its events serialize to.
pub fn lb_event_schema() -> Vec<(&'static str, DataType)> {
    vec![
        (c::RUN_ID, DataType::String),
        (c::STEP, DataType::Int64),
        (c::TIME, DataType::Float64),
        (c::REASON, DataType::String),
        (c::IMBALANCE_BEFORE, DataType::Float64),
        (c::IMBALANCE_AFTER, DataType::Float64),
        (c::SPREAD_BEFORE, DataType::Float64),
        (c::MIGRATED_PARTICLES, DataType::Int64),
        (c::MOVED_CELLS, DataType::Int64),
        (c::PARTITION_S, DataType::Float64),
        (c::MIGRATION_S, DataType::Float64),
        (c::REBUILD_S, DataType::Float64),
        (c::REBUILT_PARTICLES, DataType::Int64),
        (c::MIGRANTS_MAX, DataType::Int64),
        (c::REBUILT_MAX, DataType::Int64),
        (c::COUNTED_S, DataType::Float64),
        (c::GIT_COMMIT, DataType::String),
        (c::GIT_DIRTY, DataType::Boolean),
        (c::HOST, DataType::String),
        (c::CPU, DataType::String),
        (c::DEMBAL_VERSION, DataType::String),
        (c::STARTED_UTC, DataType::String),
    ]
}

/// One value of a row.
#[derive(Clone, Debug, PartialEq)]
pub enum Cell {
    Null,
    Bool(bool),
    Int(i64),
    Float(f64),
    Str(String),
    List(Vec<f64>),
}

impl From<&toml::Value> for Cell {
    fn from(v: &toml::Value) -> Self {
        match v {
            toml::Value::String(s) => Cell::Str(s.clone()),
            toml::Value::Integer(i) => Cell::Int(*i),
            toml::Value::Float(f) => Cell::Float(*f),
            toml::Value::Boolean(b) => Cell::Bool(*b),
            toml::Value::Datetime(d) => Cell::Str(d.to_string()),
            other => Cell::Str(crate::util::text::canonical_json(other)),
        }
    }
}

/// A row: named cells in column order.
#[derive(Clone, Debug, Default)]
pub struct Row(pub Vec<(String, Cell)>);

impl Row {
    pub fn has(&self, name: &str) -> bool {
        self.0.iter().any(|(k, _)| k == name)
    }
    /// Adds a cell; a name already taken gets the prefix `dup` (`dup_<name>`), so nothing is
    /// silently lost.
    pub fn push(&mut self, name: impl Into<String>, cell: Cell) {
        self.push_prefixed("dup_", name, cell)
    }
    fn push_prefixed(&mut self, prefix: &str, name: impl Into<String>, cell: Cell) {
        let mut name = name.into();
        while self.has(&name) {
            name = format!("{prefix}{name}");
        }
        self.0.push((name, cell));
    }
    pub fn str(&mut self, name: &str, v: impl Into<String>) {
        self.push(name, Cell::Str(v.into()));
    }
    /// Adds every field of a serialized record (an object) by the flattening rules; a field
    /// whose column is already taken (a parameter column) gets the prefix `summary_`.
    pub fn push_json(&mut self, v: &serde_json::Value) {
        let mut cells = Vec::new();
        flatten_json("", v, &mut cells);
        for (k, c) in cells {
            self.push_prefixed("summary_", k, c);
        }
    }
}

/// The flattening rules, for one value under column name `name`.
pub fn flatten_json(name: &str, v: &serde_json::Value, out: &mut Vec<(String, Cell)>) {
    use serde_json::Value as J;
    match v {
        J::Null => out.push((name.to_string(), Cell::Null)),
        J::Bool(b) => out.push((name.to_string(), Cell::Bool(*b))),
        J::Number(n) => {
            let c = match n.as_i64() {
                Some(i) => Cell::Int(i),
                None => Cell::Float(n.as_f64().unwrap_or(f64::NAN)),
            };
            out.push((name.to_string(), c));
        }
        J::String(s) => out.push((name.to_string(), Cell::Str(s.clone()))),
        J::Array(a) if a.iter().all(|x| x.is_number()) => out.push((
            name.to_string(),
            Cell::List(a.iter().map(|x| x.as_f64().unwrap_or(f64::NAN)).collect()),
        )),
        J::Array(_) => out.push((name.to_string(), Cell::Str(v.to_string()))),
        J::Object(m) => {
            for (k, x) in m {
                let sub = match name {
                    "" => k.clone(),
                    "metrics" => format!("{}{k}", c::METRIC_PREFIX),
                    p => format!("{p}_{k}"),
                };
                flatten_json(&sub, x, out);
            }
        }
    }
}

/// The dtype a column of cells gets (see the module docs); `None` when every cell is null.
fn column_dtype<'a>(cells: impl Iterator<Item = &'a Cell>) -> Option<DataType> {
    let mut t: Option<DataType> = None;
    for c in cells {
        let d = match c {
            Cell::Null => continue,
            Cell::Bool(_) => DataType::Boolean,
            Cell::Int(_) => DataType::Int64,
            Cell::Float(_) => DataType::Float64,
            Cell::Str(_) => DataType::String,
            Cell::List(_) => DataType::List(Box::new(DataType::Float64)),
        };
        t = Some(match t {
            None => d,
            Some(prev) => supertype(&prev, &d),
        });
    }
    t
}

/// The common type of two column types: equal stays, Int64 with Float64 is Float64, anything
/// else is String.
pub fn supertype(a: &DataType, b: &DataType) -> DataType {
    if a == b {
        return a.clone();
    }
    match (a, b) {
        (DataType::Null, x) | (x, DataType::Null) => x.clone(),
        (DataType::Int64, DataType::Float64) | (DataType::Float64, DataType::Int64) => {
            DataType::Float64
        }
        _ => DataType::String,
    }
}

fn cell_text(c: &Cell) -> Option<String> {
    match c {
        Cell::Null => None,
        Cell::Bool(b) => Some(b.to_string()),
        Cell::Int(i) => Some(i.to_string()),
        Cell::Float(f) => Some(f.to_string()),
        Cell::Str(s) => Some(s.clone()),
        Cell::List(l) => Some(serde_json::to_string(l).unwrap_or_default()),
    }
}

fn build_column(name: &str, cells: &[&Cell], dtype: &DataType) -> Column {
    let name = PlSmallStr::from(name);
    match dtype {
        DataType::Boolean => Column::new(
            name,
            cells
                .iter()
                .map(|c| {
                    if let Cell::Bool(b) = c {
                        Some(*b)
                    } else {
                        None
                    }
                })
                .collect::<Vec<_>>(),
        ),
        DataType::Int64 => Column::new(
            name,
            cells
                .iter()
                .map(|c| if let Cell::Int(i) = c { Some(*i) } else { None })
                .collect::<Vec<_>>(),
        ),
        DataType::Float64 => Column::new(
            name,
            cells
                .iter()
                .map(|c| match c {
                    Cell::Float(f) => Some(*f),
                    Cell::Int(i) => Some(*i as f64),
                    _ => None,
                })
                .collect::<Vec<_>>(),
        ),
        DataType::List(_) => {
            let v: Vec<Option<Series>> = cells
                .iter()
                .map(|c| {
                    if let Cell::List(l) = c {
                        Some(Series::new(PlSmallStr::EMPTY, l.as_slice()))
                    } else {
                        None
                    }
                })
                .collect();
            let mut s = Series::new(name.clone(), v);
            if s.dtype() != dtype {
                s = s.cast(dtype).unwrap_or(s);
            }
            s.into()
        }
        _ => Column::new(name, cells.iter().map(|c| cell_text(c)).collect::<Vec<_>>()),
    }
}

/// A frame of rows: columns in order of first appearance, a cell missing from a row is null.
/// `fixed` gives the type of columns that may be all null (and adds them when absent).
pub fn frame(rows: &[Row], fixed: &[(&str, DataType)]) -> PolarsResult<DataFrame> {
    let mut names: Vec<String> = Vec::new();
    for (n, _) in fixed {
        names.push(n.to_string());
    }
    for r in rows {
        for (k, _) in &r.0 {
            if !names.contains(k) {
                names.push(k.clone());
            }
        }
    }
    let null = Cell::Null;
    let mut columns = Vec::with_capacity(names.len());
    for name in &names {
        let cells: Vec<&Cell> = rows
            .iter()
            .map(|r| {
                r.0.iter()
                    .find(|(k, _)| k == name)
                    .map(|(_, c)| c)
                    .unwrap_or(&null)
            })
            .collect();
        let fixed_type = fixed
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, t)| t.clone());
        let dtype = match (column_dtype(cells.iter().copied()), fixed_type) {
            (Some(d), _) => d,
            (None, Some(f)) => f,
            (None, None) => DataType::Float64,
        };
        columns.push(build_column(name, &cells, &dtype));
    }
    DataFrame::new(rows.len(), columns)
}

/// Writes a frame as Parquet (zstd, polars' default) under a temporary name, then renames it
/// into place.
pub fn write_parquet(path: &Path, df: &mut DataFrame) -> anyhow::Result<()> {
    write_merged(path, df, None)
}

/// The key-value metadata key of a merged table: how many parts it came from.
pub const PARTS_KEY: &str = "dembal.parts";

/// [`write_parquet`], with the count of parts a merged table came from as metadata.
fn write_merged(path: &Path, df: &mut DataFrame, parts: Option<usize>) -> anyhow::Result<()> {
    let mut buf = Vec::new();
    let kv = parts.map(|n| KeyValueMetadata::from_static(vec![(PARTS_KEY.into(), n.to_string())]));
    ParquetWriter::new(&mut buf)
        .with_key_value_metadata(kv)
        .finish(df)?;
    atomic_write(path, &buf).map_err(|e| anyhow::anyhow!("writing {}: {e}", path.display()))
}

/// The count of parts a merged table came from (its `dembal.parts` metadata); `None` for a
/// table without it (merged by an older dembal) or one that cannot be read.
pub fn merged_parts(path: &Path) -> Option<usize> {
    let f = std::fs::File::open(path).ok()?;
    let mut r = ParquetReader::new(f);
    let md = r.get_metadata().ok()?;
    md.key_value_metadata()
        .as_ref()?
        .iter()
        .find(|kv| kv.key == PARTS_KEY)?
        .value
        .as_ref()?
        .parse()
        .ok()
}

/// Why a part file is not a usable part: unreadable, not Parquet, or (`need_rows`) no rows.
/// Reads only the footer, not the data.
pub fn part_problem(path: &Path, need_rows: bool) -> Option<String> {
    let f = match std::fs::File::open(path) {
        Ok(f) => f,
        Err(e) => return Some(format!("cannot open it: {e}")),
    };
    match f.metadata() {
        Ok(m) if m.len() == 0 => return Some("empty file (0 bytes)".into()),
        Err(e) => return Some(format!("cannot stat it: {e}")),
        _ => {}
    }
    match ParquetReader::new(f).num_rows() {
        Err(e) => Some(format!("not a readable Parquet file ({e})")),
        Ok(0) if need_rows => Some("no rows".into()),
        Ok(_) => None,
    }
}

/// Writes a part file like [`write_parquet`], but uncompressed and on the calling thread: a
/// part holds one run's few rows, is read once by the merge, and a sweep of short runs writes
/// thousands of them, where a compressor set up per column and a hand-off to polars' thread
/// pool cost more than the run's bytes (the merged tables are compressed).
fn write_part(path: &Path, df: &mut DataFrame) -> anyhow::Result<()> {
    let mut buf = Vec::new();
    ParquetWriter::new(&mut buf)
        .with_compression(ParquetCompression::Uncompressed)
        .set_parallel(false)
        .finish(df)?;
    atomic_write(path, &buf).map_err(|e| anyhow::anyhow!("writing {}: {e}", path.display()))
}

pub fn read_parquet(path: &Path) -> anyhow::Result<DataFrame> {
    read_with(path, ParallelStrategy::Auto)
}

/// Reads a part file on the calling thread (a handful of rows: nothing to share out).
fn read_part(path: &Path) -> anyhow::Result<DataFrame> {
    read_with(path, ParallelStrategy::None)
}

fn read_with(path: &Path, parallel: ParallelStrategy) -> anyhow::Result<DataFrame> {
    let f = std::fs::File::open(path)
        .map_err(|e| anyhow::anyhow!("opening {}: {e}", path.display()))?;
    ParquetReader::new(f)
        .read_parallel(parallel)
        .finish()
        .map_err(|e| anyhow::anyhow!("reading {}: {e}", path.display()))
}

/// The folder of one run's part files.
pub fn part_dir(dir: &Path, id: &str) -> PathBuf {
    dir.join("parts").join(id)
}

/// True when the run's parts are complete: its runs part, written last, exists, and every
/// part file is readable Parquet, the runs part with at least one row (an empty or truncated
/// one is a run to redo, or the merge would leave it out for good). Reads footers only.
pub fn part_finished(dir: &Path, id: &str) -> bool {
    let pd = part_dir(dir, id);
    pd.join("runs.parquet").is_file() && id_problems(&pd).is_empty()
}

/// Writes one run's part files in [`TABLES`] order, the runs part last. A run without a
/// steps series (a replay) writes no steps part: each file costs a write and a sync.
pub fn write_parts(
    dir: &Path,
    id: &str,
    steps: Option<&mut DataFrame>,
    lb_events: &mut DataFrame,
    runs: &mut DataFrame,
) -> anyhow::Result<()> {
    let pd = part_dir(dir, id);
    std::fs::create_dir_all(&pd)?;
    if let Some(steps) = steps {
        write_part(&pd.join("steps.parquet"), steps)?;
    }
    write_part(&pd.join("lb_events.parquet"), lb_events)?;
    write_part(&pd.join("runs.parquet"), runs)
}

/// Removes what an interrupted run left behind: temporary files, and part folders without
/// a finished runs part (an unfinished run, or one whose runs part is empty or damaged; it is
/// redone), except the files named `*.<keep>` in them (the interrupted run's checkpoints,
/// which it resumes from); a folder left with none goes. Returns how many folders were
/// cleaned.
pub fn clean_partial(dir: &Path, keep: &str) -> std::io::Result<usize> {
    let mut removed = 0;
    if let Ok(entries) = std::fs::read_dir(dir) {
        for e in entries.flatten() {
            if e.file_name().to_string_lossy().ends_with(".tmp") {
                std::fs::remove_file(e.path())?;
            }
        }
    }
    let parts = dir.join("parts");
    if let Ok(entries) = std::fs::read_dir(&parts) {
        for e in entries.flatten() {
            let p = e.path();
            let id = e.file_name().to_string_lossy().to_string();
            if p.is_dir() && !part_finished(dir, &id) {
                clean_unfinished(&p, keep)?;
                removed += 1;
            }
        }
    }
    Ok(removed)
}

/// Empties an unfinished part folder but for its `*.<keep>` files; removes it if none.
pub fn clean_unfinished(part: &Path, keep: &str) -> std::io::Result<()> {
    let suffix = format!(".{keep}");
    let mut kept = false;
    for e in std::fs::read_dir(part)?.flatten() {
        let p = e.path();
        if p.is_file() && e.file_name().to_string_lossy().ends_with(&suffix) {
            kept = true;
        } else if p.is_dir() {
            std::fs::remove_dir_all(&p)?;
        } else {
            std::fs::remove_file(&p)?;
        }
    }
    if !kept {
        std::fs::remove_dir(part)?;
    }
    Ok(())
}

/// The ids of every part folder in an experiment folder whose runs part exists (finished or
/// damaged: the merge and the check tell them apart), sorted.
fn part_ids(dir: &Path) -> Vec<String> {
    let mut ids: Vec<String> = std::fs::read_dir(dir.join("parts"))
        .map(|rd| {
            rd.flatten()
                .filter(|e| e.path().join("runs.parquet").is_file())
                .map(|e| e.file_name().to_string_lossy().to_string())
                .collect()
        })
        .unwrap_or_default();
    ids.sort();
    ids
}

/// The ids of every finished part in an experiment folder, sorted.
pub fn finished_parts(dir: &Path) -> Vec<String> {
    part_ids(dir)
        .into_iter()
        .filter(|id| part_finished(dir, id))
        .collect()
}

/// What `dembal collect --check` finds in an experiment folder.
#[derive(Clone, Debug, Default)]
pub struct PartsCheck {
    /// Finished parts (readable, with rows).
    pub finished: usize,
    /// Part files that are empty, truncated or not Parquet, or runs parts without rows, with
    /// the reason: the merge skips their runs, `dembal run` redoes them.
    pub broken: Vec<(PathBuf, String)>,
    /// Part folders without a runs part (a run going on, or killed; redone by `dembal run`).
    pub unfinished: Vec<String>,
    /// The count of parts the merged runs table came from (`None`: no table, or none
    /// recorded).
    pub merged_from: Option<usize>,
    /// Finished parts whose runs part is newer than the merged runs table.
    pub newer: Vec<String>,
}

impl PartsCheck {
    /// Whether the merged tables miss something a merge now would add or drop.
    pub fn stale(&self) -> bool {
        self.merged_from != Some(self.finished) || !self.newer.is_empty()
    }
}

/// Checks every part of an experiment folder and the merged tables against them, reading
/// only the parts' footers.
pub fn check_parts(dir: &Path) -> PartsCheck {
    let mut out = PartsCheck::default();
    let table = dir.join("runs.parquet");
    let merged_at = std::fs::metadata(&table).and_then(|m| m.modified()).ok();
    out.merged_from = merged_parts(&table);
    let mut ids: Vec<String> = std::fs::read_dir(dir.join("parts"))
        .map(|rd| {
            rd.flatten()
                .filter(|e| e.path().is_dir())
                .map(|e| e.file_name().to_string_lossy().to_string())
                .collect()
        })
        .unwrap_or_default();
    ids.sort();
    for id in ids {
        let pd = part_dir(dir, &id);
        if !pd.join("runs.parquet").is_file() {
            out.unfinished.push(id);
            continue;
        }
        let problems = id_problems(&pd);
        if problems.is_empty() {
            out.finished += 1;
            let at = std::fs::metadata(pd.join("runs.parquet")).and_then(|m| m.modified());
            if let (Ok(at), Some(merged)) = (at, merged_at) {
                if at > merged {
                    out.newer.push(id);
                }
            }
        }
        out.broken.extend(problems);
    }
    out
}

/// The problems of one run's part files (the runs part must have rows; a missing steps part
/// is a replay's).
fn id_problems(pd: &Path) -> Vec<(PathBuf, String)> {
    TABLES
        .iter()
        .map(|t| pd.join(format!("{t}.parquet")))
        .filter(|p| p.is_file())
        .filter_map(|p| {
            let need_rows = p.ends_with("runs.parquet");
            part_problem(&p, need_rows).map(|why| (p, why))
        })
        .collect()
}

/// Concatenates frames whose columns may differ: a missing column is null, a column whose
/// type differs between frames gets the common type (all-null columns do not vote).
pub fn concat(frames: Vec<DataFrame>) -> PolarsResult<DataFrame> {
    let mut types: Vec<(PlSmallStr, DataType)> = Vec::new();
    for df in &frames {
        for c in df.columns() {
            let voting = c.null_count() < c.len() || c.is_empty();
            match types.iter_mut().find(|(n, _)| n == c.name()) {
                None => types.push((
                    c.name().clone(),
                    if voting {
                        c.dtype().clone()
                    } else {
                        DataType::Null
                    },
                )),
                Some((_, t)) if voting => *t = supertype(t, c.dtype()),
                _ => {}
            }
        }
    }
    let mut out = Vec::with_capacity(frames.len());
    for mut df in frames {
        for (name, t) in &types {
            let t = if *t == DataType::Null {
                DataType::Float64
            } else {
                t.clone()
            };
            if let Some(c) = df.column(name.as_str()).ok().cloned() {
                if c.dtype() != &t {
                    let cast = c.cast(&t)?;
                    df.replace(name.as_str(), cast)?;
                }
            }
        }
        out.push(df);
    }
    if out.is_empty() {
        return Ok(DataFrame::empty());
    }
    polars::functions::concat_df_diagonal(&out)
}

/// Row counts of the merged tables, and the parts left out.
#[derive(Clone, Debug, Default)]
pub struct Merged {
    pub runs: usize,
    pub steps: usize,
    pub lb_events: usize,
    /// Parts merged (one per finished run).
    pub parts: usize,
    /// Part files that could not be read or were empty, with the reason: their runs were
    /// left out of every table (a warning on stderr names each).
    pub skipped: Vec<(PathBuf, String)>,
}

/// Merges every finished part into `runs.parquet`, `steps.parquet` and `lb_events.parquet`.
/// A run whose part files cannot be read, or whose runs part is empty, is left out of all
/// three tables with a warning naming the file, never an error: one damaged part must not
/// block every later merge. Each table records how many parts it came from.
pub fn merge(dir: &Path) -> anyhow::Result<Merged> {
    let mut merged = Merged::default();
    // Every run's parts read first, so a run with one bad file leaves every table.
    let mut parts: Vec<Vec<Option<DataFrame>>> = Vec::new();
    for id in part_ids(dir) {
        let pd = part_dir(dir, &id);
        let mut frames = Vec::new();
        let mut bad = None;
        for table in TABLES {
            let p = pd.join(format!("{table}.parquet"));
            if !p.is_file() {
                frames.push(None);
                continue;
            }
            match read_part(&p) {
                Ok(df) if df.height() == 0 && table == "runs" => {
                    bad = Some((p, "no rows".to_string()));
                    break;
                }
                Ok(df) => frames.push(Some(df)),
                Err(e) => {
                    bad = Some((p, format!("{e:#}")));
                    break;
                }
            }
        }
        match bad {
            Some((p, why)) => {
                eprintln!(
                    "warning: merge: skipping run {id}: part {} is unusable ({why}); \
                     `dembal run` redoes it",
                    p.display()
                );
                merged.skipped.push((p, why));
            }
            None => parts.push(frames),
        }
    }
    merged.parts = parts.len();
    for (k, table) in TABLES.into_iter().enumerate() {
        let mut frames: Vec<DataFrame> = parts.iter_mut().filter_map(|f| f[k].take()).collect();
        // Empty parts add nothing but their columns; keep them only if all are empty.
        if frames.iter().any(|f| f.height() > 0) {
            frames.retain(|f| f.height() > 0);
        } else {
            frames.truncate(1);
        }
        let mut df = if frames.is_empty() {
            let fixed: Vec<(&str, DataType)> = match table {
                "lb_events" => lb_event_schema(),
                _ => vec![(c::RUN_ID, DataType::String)],
            };
            frame(&[], &fixed)?
        } else {
            concat(frames)?
        };
        match table {
            "runs" => merged.runs = df.height(),
            "steps" => merged.steps = df.height(),
            _ => merged.lb_events = df.height(),
        }
        write_merged(
            &dir.join(format!("{table}.parquet")),
            &mut df,
            Some(merged.parts),
        )?;
    }
    Ok(merged)
}
