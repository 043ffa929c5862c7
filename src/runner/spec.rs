//! Experiment files: which scenes, which matrix of scene keys, how many repeats. This module
//! reads the file, applies `--set` to it, expands the matrices into planned runs and resolves
//! every run into a validated scene with its id. It knows file formats, never physics: a scene
//! key is just a dotted path, validated by `config::scene` exactly as `dembal sim --set` would.
//!
//! ```toml
//! name = "quick"                      # folder name: results/<name> unless `output` is given
//! repeats = 1                         # per combination (a matrix may override)
//! seed_mode = "vary"                  # "vary": repeat r > 0 runs with seed + r; "fixed": same seed
//! [scenes]                            # the `case` axis values, paths relative to this file
//! packing = "scenes/packing-quick.toml"
//! drum = { replay = "traces/drum.trace" }   # a trace (`dembal sim --trace`): replayed runs
//! # drum = { replay = "...", cost_model = "cost.toml" }   (default: the committed model)
//! [set]                               # scene keys applied to every run
//! end_time = 0.02
//! [[matrix]]
//! name = "main"
//! [matrix.axes]                       # cartesian product; keys are dotted scene keys
//! "balance.scheme" = ["none", "once"]
//! balance.ranks = [2, 4]              # bare dotted keys are the same thing
//! [[matrix.zip]]                      # values that vary together (one axis)
//! "balance.alpha" = [1.0, 0.5]
//! "balance.beta" = [0.0, 0.5]
//! [[matrix.exclude]]                  # drop combinations matching all of these
//! "balance.scheme" = "none"
//! "balance.ranks" = 4
//! [[matrix.include]]                  # an extra run, exactly these keys
//! "balance.scheme" = "dynamic"
//! [limits]
//! runs = 100000                       # the most runs the matrices may expand to (default)
//! ```
//!
//! Rules:
//! - `--set key=value` edits this document before it is read (keys as in the file, e.g.
//!   `matrix.0.axes.balance.ranks=[2]`, `set.end_time=0.01`, `repeats=3`); a scene key for
//!   every run is therefore `--set set.<key>=value`. One rule, no guessing which file is meant.
//!   Keys follow TOML's key syntax (`config::overrides`); inside `set` and a matrix's tables a
//!   quoted dotted segment means the nested key, as in the file: `matrix.0.axes."balance.ranks"`.
//! - The runs are counted before any expansion (axes product plus include rows, times repeats)
//!   and refused past `[limits] runs`; an exclude that removes every combination is an error.
//! - A run's scene is its `[scenes]` file with `[set]`, then its matrix values, applied as
//!   `dembal sim --set` overrides; repeats of seed mode "vary" add `seed = seed + r`.
//! - No `case` axis: every scene of `[scenes]`. Exclude rows name axis keys only (a row that
//!   cannot match is a typo); include rows are extra runs with exactly their keys (and every
//!   scene when they name no `case`), not filtered by exclude rows.
//! - Combinations that resolve to the same scene (same id) run once.
//! - `output` (default `results/<name>`) is relative to the current directory.
//! - Every run's scene is loaded and validated by `plan` before anything runs.
//! - A `replay` scene's runs call `replay::replay` on the trace instead of `sim::run`; its
//!   scene is the traced one, and only `balance.*` keys (not `balance.cell_size`) may vary on
//!   it: any other key from `[set]`, an axis or an include row is refused naming it, and so
//!   are balancing times (`balance.every`, `balance.at`) that are not multiples of the trace's
//!   interval. A replay has no seed: its repeats replay the same configuration (what differs
//!   is the measured partitioner time). Its run id hashes the trace file (see `identity`).

use super::identity::{replay_run_id, run_id};
use super::traced::{refused_key, Traced};
use crate::config::{self, overrides, ConfigError, Scene};
use crate::util::text::canonical_json;
use serde::Deserialize;
use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// One assignment of values to dotted keys (a point of a matrix, or an exclude/include row).
pub type Assignment = BTreeMap<String, toml::Value>;

/// The special axis naming a scene of `[scenes]`.
pub const CASE: &str = "case";

#[derive(Deserialize, Debug)]
#[serde(deny_unknown_fields)]
struct RawExperiment {
    name: String,
    #[serde(default)]
    description: Option<String>,
    #[serde(default)]
    output: Option<String>,
    /// A scene file's path, or `{ replay = "trace", cost_model = "file" }`.
    #[serde(default)]
    scenes: BTreeMap<String, toml::Value>,
    #[serde(default)]
    set: toml::Table,
    #[serde(default)]
    repeats: Option<u32>,
    #[serde(default)]
    seed_mode: Option<String>,
    #[serde(default)]
    matrix: Vec<RawMatrix>,
    #[serde(default)]
    limits: RawExperimentLimits,
}

/// `[limits]` of an experiment: the most runs its matrices may expand to.
#[derive(Deserialize, Debug, Default)]
#[serde(deny_unknown_fields)]
struct RawExperimentLimits {
    runs: Option<f64>,
}

/// The most runs an experiment may plan unless its `[limits] runs` says otherwise: every run's
/// scene is loaded and validated before anything runs, and the plan is held in memory.
pub const DEFAULT_MAX_RUNS: u64 = 100_000;

#[derive(Deserialize, Debug)]
#[serde(deny_unknown_fields)]
struct RawMatrix {
    #[serde(default)]
    name: Option<String>,
    #[serde(default)]
    axes: toml::Table,
    #[serde(default)]
    zip: Vec<toml::Table>,
    #[serde(default)]
    exclude: Vec<toml::Table>,
    #[serde(default)]
    include: Vec<toml::Table>,
    #[serde(default)]
    repeats: Option<u32>,
}

/// How the repeats of one combination differ.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SeedMode {
    /// Repeat `r` runs with the scene's `seed + r` (repeat 0 is the scene as written).
    Vary,
    /// Every repeat runs the same scene: the spread is timing noise only.
    Fixed,
}

/// One axis of a matrix: a key with its values, or several keys zipped together.
#[derive(Clone, Debug, PartialEq)]
pub struct Axis {
    pub keys: Vec<String>,
    /// One row per point of the axis, a value per key.
    pub rows: Vec<Vec<toml::Value>>,
}

#[derive(Clone, Debug)]
pub struct Matrix {
    pub index: usize,
    pub name: String,
    pub axes: Vec<Axis>,
    pub exclude: Vec<Assignment>,
    pub include: Vec<Assignment>,
    pub repeats: u32,
}

/// What a `[scenes]` entry names: a scene file to simulate, or a trace to replay.
#[derive(Clone, Debug, PartialEq)]
pub enum SceneSource {
    File(PathBuf),
    Replay {
        trace: PathBuf,
        /// The cost model's file (`None`: the committed default model).
        cost_model: Option<PathBuf>,
    },
}

impl SceneSource {
    /// The scene file, or the trace.
    pub fn path(&self) -> &Path {
        match self {
            SceneSource::File(p) => p,
            SceneSource::Replay { trace, .. } => trace,
        }
    }
}

/// How a run computes.
#[derive(Clone, Debug)]
pub enum RunKind {
    /// `sim::run` of its scene.
    Sim,
    /// `replay::replay` of its scene's balancing on a trace (shared by every run of it).
    Replay(Arc<Traced>),
}

/// A validated experiment file.
#[derive(Clone, Debug)]
pub struct Experiment {
    pub file: PathBuf,
    pub name: String,
    pub description: String,
    pub output: PathBuf,
    /// Case name -> scene file or trace (resolved against the experiment file's folder).
    pub scenes: BTreeMap<String, SceneSource>,
    /// Scene keys set for every run, before the matrix values.
    pub set: Assignment,
    pub seed_mode: SeedMode,
    pub matrices: Vec<Matrix>,
}

/// A point of a matrix before its scene is loaded.
#[derive(Clone, Debug, PartialEq)]
pub struct PlannedRun {
    pub matrix: String,
    pub case: String,
    /// The matrix values of this run (without `case`).
    pub params: Assignment,
    pub repeat: u32,
}

/// A run ready to execute: its validated scene and its identity.
#[derive(Clone, Debug)]
pub struct RunSpec {
    pub id: String,
    /// The id of repeat 0 of the same combination: groups repeats.
    pub config_id: String,
    pub matrix: String,
    pub case: String,
    /// The scene file, or the trace of a replayed run.
    pub scene_file: PathBuf,
    pub params: Assignment,
    pub repeat: u32,
    pub seed: u64,
    /// The overrides, as `dembal sim SCENE --set ...` (or `dembal replay TRACE --set ...`)
    /// would take them.
    pub sets: Vec<String>,
    pub scene: Scene,
    pub kind: RunKind,
}

impl RunSpec {
    /// `case=packing balance.ranks=4 ...`: a one-line label for logs.
    pub fn label(&self) -> String {
        let mut s = format!("{CASE}={}", self.case);
        for (k, v) in &self.params {
            s.push(' ');
            s.push_str(k);
            s.push('=');
            s.push_str(&short_value(v));
        }
        if self.repeat > 0 {
            s.push_str(&format!(" repeat={}", self.repeat));
        }
        s
    }

    /// `"sim"` or `"replay"`: the runs table's `mode` column.
    pub fn mode(&self) -> &'static str {
        match self.kind {
            RunKind::Sim => "sim",
            RunKind::Replay(_) => "replay",
        }
    }

    /// The equivalent single-run command line (`dembal sim ...` or `dembal replay ...`).
    pub fn sim_command(&self) -> String {
        if let RunKind::Replay(t) = &self.kind {
            return t.command(&self.sets);
        }
        let mut s = format!("dembal sim {}", self.scene_file.display());
        for set in &self.sets {
            s.push_str(" --set '");
            s.push_str(set);
            s.push('\'');
        }
        s
    }

    /// The matrix values as canonical JSON, `case` included (the `params` column).
    pub fn params_json(&self) -> String {
        let mut t = toml::Table::new();
        t.insert(CASE.to_string(), toml::Value::String(self.case.clone()));
        for (k, v) in &self.params {
            t.insert(k.clone(), v.clone());
        }
        canonical_json(&toml::Value::Table(t))
    }
}

/// Every run of an experiment, deduplicated by id, in matrix order.
#[derive(Clone, Debug)]
pub struct Plan {
    pub runs: Vec<RunSpec>,
    /// Combinations that resolved to the id of an earlier one and were dropped.
    pub duplicates: usize,
    /// Every dotted scene key that an axis, an include row or `[set]` names, in order: the
    /// parameter columns of the runs table.
    pub param_keys: Vec<String>,
}

fn short_value(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}

fn err(file: &str, key: impl Into<String>, message: impl Into<String>) -> ConfigError {
    ConfigError {
        file: file.to_string(),
        key: key.into(),
        message: message.into(),
    }
}

/// Reads an experiment file and applies `--set` overrides to it.
pub fn load(path: &Path, sets: &[String]) -> Result<Experiment, ConfigError> {
    let file = path.display().to_string();
    let text =
        std::fs::read_to_string(path).map_err(|e| err(&file, "", format!("cannot read: {e}")))?;
    parse(path, &text, sets)
}

/// Parses experiment text; `path` names the file and anchors its relative scene paths.
pub fn parse(path: &Path, text: &str, sets: &[String]) -> Result<Experiment, ConfigError> {
    let file = path.display().to_string();
    let mut doc: toml::Value = toml::from_str(text).map_err(|e| err(&file, "", e.to_string()))?;
    normalize(&file, &mut doc)?;
    for s in sets {
        let (k, v) = overrides::parse(s).map_err(|m| err(&file, "", m))?;
        let parts = overrides::parse_key(&k).map_err(|m| err(&file, k.as_str(), m))?;
        overrides::apply_path(&file, &mut doc, &k, &scene_key_segments(parts), v)?;
    }
    let raw: RawExperiment = config::from_value(&file, doc).map_err(|mut e| {
        if sets.iter().any(|s| s.split(['.', '=']).next().map(str::trim) == Some(e.key.as_str())) {
            e.message.push_str(" (--set edits the experiment file; a scene key for every run is --set set.KEY=VALUE)");
        }
        e
    })?;
    resolve(path, &file, raw)
}

/// The tables whose keys are dotted scene keys.
fn key_tables(doc: &mut toml::Value) -> Vec<(String, &mut toml::Value)> {
    let mut out = Vec::new();
    let Some(top) = doc.as_table_mut() else {
        return out;
    };
    for (name, v) in top.iter_mut() {
        match name.as_str() {
            "set" => out.push(("set".to_string(), v)),
            "matrix" => {
                let Some(ms) = v.as_array_mut() else { continue };
                for (i, m) in ms.iter_mut().enumerate() {
                    let Some(mt) = m.as_table_mut() else { continue };
                    for (part, pv) in mt.iter_mut() {
                        match (part.as_str(), pv) {
                            ("axes", pv) => out.push((format!("matrix.{i}.axes"), pv)),
                            (p @ ("zip" | "exclude" | "include"), toml::Value::Array(rows)) => {
                                for (j, row) in rows.iter_mut().enumerate() {
                                    out.push((format!("matrix.{i}.{p}.{j}"), row));
                                }
                            }
                            _ => {}
                        }
                    }
                }
            }
            _ => {}
        }
    }
    out
}

/// Rewrites quoted dotted keys (`"balance.ranks" = ..`) as nested tables (`balance.ranks`), so
/// that both spellings mean one thing and `--set matrix.0.axes.balance.ranks=..` replaces either.
fn normalize(file: &str, doc: &mut toml::Value) -> Result<(), ConfigError> {
    for (at, table) in key_tables(doc) {
        let toml::Value::Table(t) = table else {
            continue;
        };
        let mut flat = Vec::new();
        flatten_into("", std::mem::take(t), &mut flat);
        let mut nested = toml::Table::new();
        for (key, value) in flat {
            let dotted = format!("{at}.{key}");
            let parts: Vec<&str> = key.split('.').collect();
            if parts.iter().any(|p| p.is_empty()) {
                return Err(err(file, dotted, "empty segment in a dotted key"));
            }
            let mut cur = &mut nested;
            for p in &parts[..parts.len() - 1] {
                let slot = cur
                    .entry(p.to_string())
                    .or_insert_with(|| toml::Value::Table(Default::default()));
                cur = match slot {
                    toml::Value::Table(t) => t,
                    _ => return Err(err(file, dotted, "given twice (as a value and as a table)")),
                };
            }
            let last = parts[parts.len() - 1];
            if cur.contains_key(last) {
                return Err(err(file, dotted, "given twice"));
            }
            cur.insert(last.to_string(), value);
        }
        *t = nested;
    }
    Ok(())
}

/// The segments of a `--set` key with every segment inside a table of dotted scene keys
/// (`set`, a matrix's `axes`, `zip`, `exclude` and `include` rows) split at its dots, as
/// `normalize` nests the file's keys: `matrix.0.axes."balance.ranks"` is
/// `matrix.0.axes.balance.ranks`, the key the file's `"balance.ranks" = [..]` became.
fn scene_key_segments(parts: Vec<overrides::Segment>) -> Vec<overrides::Segment> {
    use overrides::Segment;
    let text: Vec<String> = parts.iter().map(Segment::text).collect();
    let is_index = |n: usize| text.get(n).is_some_and(|t| t.parse::<usize>().is_ok());
    let prefix = match text.first().map(String::as_str) {
        Some("set") => 1,
        Some("matrix") if is_index(1) => match text.get(2).map(String::as_str) {
            Some("axes") => 3,
            Some("zip" | "exclude" | "include") if is_index(3) => 4,
            _ => return parts,
        },
        _ => return parts,
    };
    let mut out: Vec<Segment> = parts[..prefix.min(parts.len())].to_vec();
    for p in parts.into_iter().skip(prefix) {
        match p {
            Segment::Key(k) if k.contains('.') => {
                out.extend(k.split('.').map(|s| Segment::Key(s.to_string())))
            }
            other => out.push(other),
        }
    }
    out
}

/// Flattens nested tables into `(dotted key, leaf)` pairs; a leaf is any value but a table.
fn flatten_into(prefix: &str, t: toml::Table, out: &mut Vec<(String, toml::Value)>) {
    for (k, v) in t {
        let key = if prefix.is_empty() {
            k
        } else {
            format!("{prefix}.{k}")
        };
        match v {
            toml::Value::Table(sub) => flatten_into(&key, sub, out),
            leaf => out.push((key, leaf)),
        }
    }
}

fn flatten(t: toml::Table) -> Vec<(String, toml::Value)> {
    let mut out = Vec::new();
    flatten_into("", t, &mut out);
    out
}

fn resolve(path: &Path, file: &str, raw: RawExperiment) -> Result<Experiment, ConfigError> {
    let name = raw.name.trim().to_string();
    if name.is_empty()
        || !name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c))
        || name.starts_with('.')
    {
        return Err(err(
            file,
            "name",
            format!("{name:?}: use letters, digits, '-', '_' or '.' (it names the results folder)"),
        ));
    }
    let base = path.parent().unwrap_or(Path::new("."));
    if raw.scenes.is_empty() {
        return Err(err(
            file,
            "scenes",
            "no scenes: give [scenes] with case = \"path/to/scene.toml\"",
        ));
    }
    let mut scenes = BTreeMap::new();
    for (case, entry) in &raw.scenes {
        scenes.insert(case.clone(), scene_source(file, base, case, entry)?);
    }
    let seed_mode = match raw.seed_mode.as_deref().unwrap_or("vary") {
        "vary" => SeedMode::Vary,
        "fixed" => SeedMode::Fixed,
        other => {
            return Err(err(
                file,
                "seed_mode",
                format!("unknown seed_mode \"{other}\"; allowed: vary, fixed"),
            ))
        }
    };
    let repeats = raw.repeats.unwrap_or(1);
    if repeats == 0 {
        return Err(err(file, "repeats", "must be at least 1"));
    }
    let mut set = Assignment::new();
    for (k, v) in flatten(raw.set) {
        if k == CASE {
            return Err(err(
                file,
                "set.case",
                "`case` picks a scene of [scenes]: make it an axis",
            ));
        }
        set.insert(k, v);
    }
    if raw.matrix.is_empty() {
        return Err(err(file, "matrix", "no [[matrix]]: nothing to run"));
    }
    let max_runs = match raw.limits.runs {
        None => DEFAULT_MAX_RUNS,
        Some(v) if (1.0..1.8e19).contains(&v) => v.round() as u64,
        Some(v) => {
            return Err(err(
                file,
                "limits.runs",
                format!("= {v}: must be a finite number >= 1"),
            ))
        }
    };
    let mut matrices = Vec::new();
    let mut total = 0.0;
    for (i, m) in raw.matrix.into_iter().enumerate() {
        let m = resolve_matrix(file, i, m, repeats, &scenes)?;
        // Counted before anything is expanded: the product of the axes, the include rows
        // (each for every scene when it names none), times the repeats.
        let product: f64 = m.axes.iter().map(|a| a.rows.len() as f64).product();
        let product = if m.axes.is_empty() { 0.0 } else { product };
        let included: f64 = m
            .include
            .iter()
            .map(|r| {
                if r.contains_key(CASE) {
                    1.0
                } else {
                    scenes.len() as f64
                }
            })
            .sum();
        let runs = (product + included) * m.repeats as f64;
        total += runs;
        if runs > max_runs as f64 || total > max_runs as f64 {
            let key = if (m.repeats as f64) > max_runs as f64 {
                if raw.repeats == Some(m.repeats) {
                    "repeats".to_string()
                } else {
                    format!("matrix.{i}.repeats")
                }
            } else {
                format!("matrix.{i}")
            };
            return Err(err(
                file,
                key,
                format!(
                    "matrix {} expands to {} points x {} repeats = {} runs ({} with the matrices \
                     before it), above the limit of {max_runs} runs (limits.runs); raise [limits] \
                     runs in the experiment file to allow it",
                    m.name,
                    crate::config::scene::limits::figure_text(product + included),
                    m.repeats,
                    crate::config::scene::limits::figure_text(runs),
                    crate::config::scene::limits::figure_text(total),
                ),
            ));
        }
        if !m.axes.is_empty() && !m.exclude.is_empty() && m.product_points().is_empty() {
            return Err(err(
                file,
                format!("matrix.{i}.exclude"),
                format!(
                    "the exclude rows remove every one of the {} combinations of the axes",
                    crate::config::scene::limits::figure_text(product)
                ),
            ));
        }
        matrices.push(m);
    }
    let output = match raw.output {
        Some(o) => PathBuf::from(o),
        None => PathBuf::from("results").join(&name),
    };
    Ok(Experiment {
        file: path.to_path_buf(),
        name,
        description: raw.description.unwrap_or_default(),
        output,
        scenes,
        set,
        seed_mode,
        matrices,
    })
}

/// One `[scenes]` entry: a path, or a table naming a trace (`replay`) and optionally a cost
/// file (`cost_model`), paths relative to the experiment file.
fn scene_source(
    file: &str,
    base: &Path,
    case: &str,
    entry: &toml::Value,
) -> Result<SceneSource, ConfigError> {
    let at = format!("scenes.{case}");
    let existing = |key: &str, v: &toml::Value, what: &str| -> Result<PathBuf, ConfigError> {
        let Some(p) = v.as_str() else {
            return Err(err(
                file,
                key,
                format!("{v}: give the {what}'s path as a string"),
            ));
        };
        let full = base.join(p);
        if !full.is_file() {
            return Err(err(file, key, format!("no {what} at {}", full.display())));
        }
        Ok(full)
    };
    match entry {
        toml::Value::String(_) => Ok(SceneSource::File(existing(&at, entry, "scene file")?)),
        toml::Value::Table(t) => {
            for k in t.keys() {
                if k != "replay" && k != "cost_model" {
                    return Err(err(
                        file,
                        format!("{at}.{k}"),
                        "unknown key; allowed: replay, cost_model",
                    ));
                }
            }
            let Some(trace) = t.get("replay") else {
                return Err(err(
                    file,
                    at,
                    "a scene table names a trace: { replay = \"path/to/run.trace\" }",
                ));
            };
            let trace = existing(&format!("{at}.replay"), trace, "trace")?;
            let cost_model = t
                .get("cost_model")
                .map(|v| existing(&format!("{at}.cost_model"), v, "cost file"))
                .transpose()?;
            Ok(SceneSource::Replay { trace, cost_model })
        }
        other => Err(err(
            file,
            at,
            format!("{other}: give a scene file's path, or {{ replay = \"path/to/run.trace\" }}"),
        )),
    }
}

fn resolve_matrix(
    file: &str,
    i: usize,
    m: RawMatrix,
    repeats: u32,
    scenes: &BTreeMap<String, SceneSource>,
) -> Result<Matrix, ConfigError> {
    let at = format!("matrix.{i}");
    let check_case = |key: &str, v: &toml::Value| -> Result<(), ConfigError> {
        match v.as_str() {
            Some(s) if scenes.contains_key(s) => Ok(()),
            _ => {
                let names: Vec<&str> = scenes.keys().map(|s| s.as_str()).collect();
                Err(err(
                    file,
                    key,
                    format!(
                        "{v}: not a scene of [scenes]; allowed: {}",
                        names.join(", ")
                    ),
                ))
            }
        }
    };
    let mut axes: Vec<Axis> = Vec::new();
    let mut seen: HashSet<String> = HashSet::new();
    for (k, v) in flatten(m.axes) {
        let key = format!("{at}.axes.{k}");
        let values = match v {
            toml::Value::Array(a) if !a.is_empty() => a,
            _ => return Err(err(file, key, "an axis needs a non-empty array of values")),
        };
        if k == CASE {
            for v in &values {
                check_case(&key, v)?;
            }
        }
        seen.insert(k.clone());
        axes.push(Axis {
            keys: vec![k],
            rows: values.into_iter().map(|v| vec![v]).collect(),
        });
    }
    for (j, z) in m.zip.into_iter().enumerate() {
        let zat = format!("{at}.zip.{j}");
        let cols = flatten(z);
        if cols.is_empty() {
            return Err(err(file, zat, "an empty zip group"));
        }
        let mut len = None;
        let mut keys = Vec::new();
        let mut columns = Vec::new();
        for (k, v) in cols {
            let key = format!("{zat}.{k}");
            let values = match v {
                toml::Value::Array(a) if !a.is_empty() => a,
                _ => {
                    return Err(err(
                        file,
                        key,
                        "a zipped axis needs a non-empty array of values",
                    ))
                }
            };
            match len {
                None => len = Some(values.len()),
                Some(n) if n != values.len() => {
                    return Err(err(
                        file,
                        key,
                        format!(
                            "has {} values; the other keys of this zip group have {n}",
                            values.len()
                        ),
                    ))
                }
                _ => {}
            }
            if k == CASE {
                for v in &values {
                    check_case(&key, v)?;
                }
            }
            if !seen.insert(k.clone()) {
                return Err(err(file, key, "this key is already an axis of the matrix"));
            }
            keys.push(k);
            columns.push(values);
        }
        let n = len.unwrap_or(0);
        let rows = (0..n)
            .map(|r| columns.iter().map(|c| c[r].clone()).collect())
            .collect();
        axes.push(Axis { keys, rows });
    }
    if axes.is_empty() && m.include.is_empty() {
        return Err(err(
            file,
            at,
            "an empty matrix: give axes, zip or include rows",
        ));
    }
    if !axes.is_empty() && !seen.contains(CASE) {
        // No `case` axis: every scene, as an axis of its own (so exclude rows can name it).
        let rows = scenes
            .keys()
            .map(|c| vec![toml::Value::String(c.clone())])
            .collect();
        axes.insert(
            0,
            Axis {
                keys: vec![CASE.to_string()],
                rows,
            },
        );
        seen.insert(CASE.to_string());
    }
    let mut exclude = Vec::new();
    for (j, row) in m.exclude.into_iter().enumerate() {
        let mut a = Assignment::new();
        for (k, v) in flatten(row) {
            if !seen.contains(&k) {
                return Err(err(
                    file,
                    format!("{at}.exclude.{j}.{k}"),
                    "not an axis of this matrix (an exclude row matches axis values)",
                ));
            }
            a.insert(k, v);
        }
        if a.is_empty() {
            return Err(err(
                file,
                format!("{at}.exclude.{j}"),
                "an empty exclude row would drop every run",
            ));
        }
        exclude.push(a);
    }
    let mut include = Vec::new();
    for (j, row) in m.include.into_iter().enumerate() {
        let mut a = Assignment::new();
        for (k, v) in flatten(row) {
            if k == CASE {
                check_case(&format!("{at}.include.{j}.case"), &v)?;
            }
            a.insert(k, v);
        }
        include.push(a);
    }
    let repeats = m.repeats.unwrap_or(repeats);
    if repeats == 0 {
        return Err(err(file, format!("{at}.repeats"), "must be at least 1"));
    }
    Ok(Matrix {
        index: i,
        name: m.name.unwrap_or_else(|| i.to_string()),
        axes,
        exclude,
        include,
        repeats,
    })
}

/// TOML values equal as experiment values: integers and floats compare by number.
pub fn same_value(a: &toml::Value, b: &toml::Value) -> bool {
    use toml::Value::{Float, Integer};
    match (a, b) {
        (Integer(x), Float(y)) | (Float(y), Integer(x)) => (*x as f64) == *y,
        (toml::Value::Array(x), toml::Value::Array(y)) => {
            x.len() == y.len() && x.iter().zip(y).all(|(a, b)| same_value(a, b))
        }
        _ => a == b,
    }
}

impl Matrix {
    /// The points of this matrix: the product of its axes less the excluded ones, then the
    /// include rows; `case` still inside each assignment (absent: every scene).
    pub fn points(&self) -> Vec<Assignment> {
        let mut points = self.product_points();
        points.extend(self.include.iter().cloned());
        points
    }

    /// The product of the axes less the excluded points (none without axes).
    pub fn product_points(&self) -> Vec<Assignment> {
        let mut points = Vec::new();
        if !self.axes.is_empty() {
            let mut acc: Vec<Assignment> = vec![Assignment::new()];
            for axis in &self.axes {
                let mut next = Vec::with_capacity(acc.len() * axis.rows.len());
                for a in &acc {
                    for row in &axis.rows {
                        let mut b = a.clone();
                        for (k, v) in axis.keys.iter().zip(row) {
                            b.insert(k.clone(), v.clone());
                        }
                        next.push(b);
                    }
                }
                acc = next;
            }
            acc.retain(|p| {
                !self.exclude.iter().any(|ex| {
                    ex.iter()
                        .all(|(k, v)| p.get(k).is_some_and(|pv| same_value(pv, v)))
                })
            });
            points.extend(acc);
        }
        points
    }
}

impl Experiment {
    /// Every run of every matrix, before any scene is read.
    pub fn expand(&self) -> Vec<PlannedRun> {
        let mut out = Vec::new();
        for m in &self.matrices {
            for mut p in m.points() {
                let cases: Vec<String> = match p.remove(CASE) {
                    Some(toml::Value::String(c)) => vec![c],
                    _ => self.scenes.keys().cloned().collect(),
                };
                for case in cases {
                    for repeat in 0..m.repeats {
                        out.push(PlannedRun {
                            matrix: m.name.clone(),
                            case: case.clone(),
                            params: p.clone(),
                            repeat,
                        });
                    }
                }
            }
        }
        out
    }

    /// Loads and validates the scene of every planned run (all of them, before any run
    /// starts), computes the ids and drops duplicates.
    pub fn plan(&self) -> Result<Plan, ConfigError> {
        let exp_file = self.file.display().to_string();
        let mut texts: HashMap<String, String> = HashMap::new();
        let mut traces = Traces::new();
        let mut runs = Vec::new();
        let mut ids = HashSet::new();
        let mut duplicates = 0;
        let mut param_keys: Vec<String> = self.set.keys().cloned().collect();
        for planned in self.expand() {
            for k in planned.params.keys() {
                if !param_keys.contains(k) {
                    param_keys.push(k.clone());
                }
            }
            let spec = match &self.scenes[&planned.case] {
                SceneSource::File(f) => self.resolve_run(&exp_file, f, &mut texts, planned)?,
                SceneSource::Replay { trace, cost_model } => {
                    let key = (trace.clone(), cost_model.clone());
                    if !traces.contains_key(&key) {
                        let t = Traced::load(trace, cost_model.as_deref())
                            .map_err(|e| wrap_err(&exp_file, &planned, e))?;
                        traces.insert(key.clone(), Arc::new(t));
                    }
                    self.resolve_replay(&exp_file, &traces[&key], planned)?
                }
            };
            if ids.insert(spec.id.clone()) {
                runs.push(spec);
            } else {
                duplicates += 1;
            }
        }
        Ok(Plan {
            runs,
            duplicates,
            param_keys,
        })
    }

    fn resolve_run(
        &self,
        exp_file: &str,
        scene_file: &Path,
        texts: &mut HashMap<String, String>,
        planned: PlannedRun,
    ) -> Result<RunSpec, ConfigError> {
        let scene_file = scene_file.to_path_buf();
        let scene_name = scene_file.display().to_string();
        if !texts.contains_key(&scene_name) {
            let text = std::fs::read_to_string(&scene_file)
                .map_err(|e| err(&scene_name, "", format!("cannot read: {e}")))?;
            texts.insert(scene_name.clone(), text);
        }
        let text = &texts[&scene_name];
        let mut sets = self.sets_of(&planned);
        let wrap = |e: ConfigError| wrap_err(exp_file, &planned, e);
        let scene0 = config::scene::parse_scene(&scene_name, text, &sets).map_err(wrap)?;
        let config_id = run_id(&scene0.doc, 0);
        let scene = if planned.repeat == 0 || self.seed_mode == SeedMode::Fixed {
            scene0
        } else {
            sets.push(format!(
                "seed={}",
                scene0.seed.wrapping_add(planned.repeat as u64)
            ));
            config::scene::parse_scene(&scene_name, text, &sets).map_err(wrap)?
        };
        Ok(RunSpec {
            id: run_id(&scene.doc, planned.repeat),
            config_id,
            matrix: planned.matrix,
            case: planned.case,
            scene_file,
            params: planned.params,
            repeat: planned.repeat,
            seed: scene.seed,
            sets,
            scene,
            kind: RunKind::Sim,
        })
    }

    /// `[set]` then the run's matrix values, as `--set key=value` overrides.
    fn sets_of(&self, planned: &PlannedRun) -> Vec<String> {
        let mut merged = self.set.clone();
        for (k, v) in &planned.params {
            merged.insert(k.clone(), v.clone());
        }
        merged.iter().map(|(k, v)| format!("{k}={v}")).collect()
    }

    /// A run of a replay scene: only balance keys, balancing times on the trace's interval
    /// ends, no seed (see the module docs).
    fn resolve_replay(
        &self,
        exp_file: &str,
        traced: &Arc<Traced>,
        planned: PlannedRun,
    ) -> Result<RunSpec, ConfigError> {
        let wrap = |e: ConfigError| wrap_err(exp_file, &planned, e);
        let trace_file = traced.file.display().to_string();
        for key in self.set.keys().chain(planned.params.keys()) {
            if let Some(why) = refused_key(key) {
                return Err(wrap(err(&trace_file, key.clone(), why)));
            }
        }
        let sets = self.sets_of(&planned);
        let scene = traced.scene(&sets).map_err(wrap)?;
        traced.check_schedule(&scene.balance).map_err(wrap)?;
        let id = |repeat| {
            replay_run_id(
                &traced.digest,
                traced.model_digest.as_deref(),
                &scene.doc,
                repeat,
            )
        };
        Ok(RunSpec {
            id: id(planned.repeat),
            config_id: id(0),
            matrix: planned.matrix,
            case: planned.case,
            scene_file: traced.file.clone(),
            params: planned.params,
            repeat: planned.repeat,
            seed: scene.seed,
            sets,
            scene,
            kind: RunKind::Replay(traced.clone()),
        })
    }
}

/// The traces of a plan by (trace, cost file): each read once.
type Traces = HashMap<(PathBuf, Option<PathBuf>), Arc<Traced>>;

/// A scene's error as one of the experiment's: which matrix and run it came from.
fn wrap_err(exp_file: &str, planned: &PlannedRun, e: ConfigError) -> ConfigError {
    let mut label = format!("case={}", planned.case);
    for (k, v) in &planned.params {
        label.push_str(&format!(" {k}={}", short_value(v)));
    }
    ConfigError {
        file: format!(
            "{exp_file}: matrix {} run [{label}]: {}",
            planned.matrix, e.file
        ),
        key: e.key,
        message: e.message,
    }
}

/// The value at a dotted path of a TOML document (numeric segments index arrays).
pub fn lookup<'a>(doc: &'a toml::Value, key: &str) -> Option<&'a toml::Value> {
    let mut cur = doc;
    for part in key.split('.') {
        cur = match cur {
            toml::Value::Table(t) => t.get(part)?,
            toml::Value::Array(a) => a.get(part.parse::<usize>().ok()?)?,
            _ => return None,
        };
    }
    Some(cur)
}
