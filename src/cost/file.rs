//! The cost file: a fitted `CostModel` as TOML, loaded with the same checks as every other input
//! (unknown keys and bad values are errors naming the file and the dotted key).
//!
//! ```toml
//! # written by `dembal calibrate` on <host> at <time>; fit figures below
//! [stages.forces]
//! steps = 1.2e-7
//! pair_checks = 3.1e-9
//! [balance]
//! migration = 2e-7
//! rebuild = 5e-7
//! [balance.partition.sfc-morton]
//! per_call = 1e-4
//! per_cell = 2e-8
//! log_k = 0.0
//! [fit]   # informational: R^2 per stage, relative errors per group
//! ```
//!
//! Every stage needs its table (a missing one would silently cost nothing); a feature missing
//! from a stage table has coefficient 0. `[fit]` is written for the reader and not checked.
//! Coefficients are written in Rust's shortest round-trip form, so save then load gives the
//! same model bit for bit.

use crate::util::Choice;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use serde::Deserialize;

use super::counts::{Feature, Stage};
use super::fit::FitReport;
use super::model::{feature_list, BalanceModel, CostModel, PartitionCost, StageModels};
use crate::config::{from_value, ConfigError};

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCostFile {
    stages: BTreeMap<String, BTreeMap<String, f64>>,
    balance: RawBalance,
    /// Informational figures of the fit; not part of the model.
    #[serde(default)]
    #[allow(dead_code)]
    fit: Option<toml::Value>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBalance {
    migration: f64,
    rebuild: f64,
    #[serde(default)]
    partition: BTreeMap<String, RawPartition>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPartition {
    per_call: f64,
    per_cell: f64,
    #[serde(default)]
    log_k: f64,
}

impl CostModel {
    /// Reads and validates a cost file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError {
            file: file.clone(),
            key: String::new(),
            message: format!("cannot read: {e}"),
        })?;
        Self::parse(&file, &text)
    }

    /// Parses cost-file text (`file` names it in errors).
    pub fn parse(file: &str, text: &str) -> Result<Self, ConfigError> {
        let doc: toml::Value = toml::from_str(text).map_err(|e| ConfigError {
            file: file.to_string(),
            key: String::new(),
            message: e.to_string(),
        })?;
        let raw: RawCostFile = from_value(file, doc)?;
        let err = |key: String, message: String| ConfigError {
            file: file.to_string(),
            key,
            message,
        };
        let coefficient = |key: String, v: f64| -> Result<f64, ConfigError> {
            if v.is_finite() && v >= 0.0 {
                Ok(v)
            } else {
                Err(err(
                    key,
                    format!("a cost coefficient must be finite and >= 0, got {v:e}"),
                ))
            }
        };

        let mut stages = StageModels::default();
        for (name, table) in &raw.stages {
            let key = format!("stages.{name}");
            let Some(stage) = Stage::parse(name) else {
                return Err(err(
                    key,
                    format!(
                        "unknown stage `{name}`; allowed: {}",
                        Stage::NAMES.join(", ")
                    ),
                ));
            };
            for (fname, &v) in table {
                let key = format!("stages.{name}.{fname}");
                let allowed = feature_list(stage);
                let Some(f) = Feature::parse(fname) else {
                    return Err(err(
                        key,
                        format!("unknown feature `{fname}`; allowed in stage `{name}`: {allowed}"),
                    ));
                };
                let v = coefficient(key.clone(), v)?;
                stages[stage].set(f, v).map_err(|m| err(key, m))?;
            }
        }
        if let Some(missing) = Stage::ALL
            .iter()
            .find(|s| !raw.stages.contains_key(s.name()))
        {
            return Err(err(
                format!("stages.{missing}"),
                format!(
                    "missing stage table (every stage needs one: {}); its features: {}",
                    Stage::NAMES.join(", "),
                    feature_list(*missing)
                ),
            ));
        }

        let b = raw.balance;
        let mut balance = BalanceModel {
            partition: BTreeMap::new(),
            migration: coefficient("balance.migration".into(), b.migration)?,
            rebuild: coefficient("balance.rebuild".into(), b.rebuild)?,
        };
        for (name, p) in b.partition {
            let key = format!("balance.partition.{name}");
            if !partitioners::NAMES.contains(&name.as_str()) {
                return Err(err(
                    key,
                    format!(
                        "unknown partitioner `{name}`; allowed: {}",
                        partitioners::NAMES.join(", ")
                    ),
                ));
            }
            let cost = PartitionCost {
                per_call: coefficient(format!("{key}.per_call"), p.per_call)?,
                per_cell: coefficient(format!("{key}.per_cell"), p.per_cell)?,
                log_k: coefficient(format!("{key}.log_k"), p.log_k)?,
            };
            balance.partition.insert(name, cost);
        }
        Ok(CostModel { stages, balance })
    }

    /// The model as cost-file text. `header` becomes the opening comment lines (the writer
    /// says who wrote it, where and when); `fit` adds the informational `[fit]` table.
    pub fn to_toml(&self, header: &str, fit: Option<&FitReport>) -> String {
        let mut out = String::new();
        for line in header.lines() {
            let _ = writeln!(out, "# {line}");
        }
        if !header.is_empty() {
            out.push('\n');
        }
        for stage in Stage::ALL {
            let _ = writeln!(out, "[stages.{stage}]");
            for (f, v) in self.stages[stage].coefficients() {
                let _ = writeln!(out, "{f} = {v:e}");
            }
            out.push('\n');
        }
        let _ = writeln!(out, "[balance]");
        let _ = writeln!(out, "migration = {:e}", self.balance.migration);
        let _ = writeln!(out, "rebuild = {:e}", self.balance.rebuild);
        for (name, p) in &self.balance.partition {
            let _ = writeln!(out, "\n[balance.partition.{}]", key(name));
            let _ = writeln!(out, "per_call = {:e}", p.per_call);
            let _ = writeln!(out, "per_cell = {:e}", p.per_cell);
            let _ = writeln!(out, "log_k = {:e}", p.log_k);
        }
        if let Some(r) = fit {
            write_fit(&mut out, r);
        }
        out
    }

    /// Writes the cost file atomically (see `to_toml`).
    pub fn save(&self, path: &Path, header: &str, fit: Option<&FitReport>) -> std::io::Result<()> {
        crate::util::atomic_write(path, self.to_toml(header, fit).as_bytes())
    }
}

fn write_fit(out: &mut String, r: &FitReport) {
    let _ = writeln!(
        out,
        "\n# Informational, not read back: R^2 per stage; per group the median and 90th\n\
         # percentile of |modelled - measured| / measured step time and the signed error of the sum."
    );
    let _ = writeln!(out, "[fit]\nsamples = {}", r.samples);
    let _ = writeln!(out, "\n[fit.r2]");
    for s in &r.stages {
        if let Some(v) = s.r2 {
            let _ = writeln!(out, "{} = {v:.6}", s.stage);
        }
    }
    for g in r.groups.iter().chain([&r.all]) {
        let _ = writeln!(out, "\n[fit.groups.{}]", key(&g.group));
        let _ = writeln!(out, "samples = {}", g.samples);
        for (name, v) in [
            ("median", g.median),
            ("p90", g.p90),
            ("sum_error", g.sum_error),
        ] {
            if let Some(v) = v {
                let _ = writeln!(out, "{name} = {v:.6}");
            }
        }
    }
}

/// A TOML key: bare when it can be, else a quoted basic string.
fn key(s: &str) -> String {
    let bare = !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
    if bare {
        return s.to_string();
    }
    let mut q = String::from("\"");
    for c in s.chars() {
        match c {
            '"' => q.push_str("\\\""),
            '\\' => q.push_str("\\\\"),
            c if c.is_control() => {
                let _ = write!(q, "\\u{:04X}", c as u32);
            }
            c => q.push(c),
        }
    }
    q.push('"');
    q
}

/// The cost file committed for this project's machine (`assets/cost/default.toml`, written
/// by `dembal calibrate`): the model a run uses unless told otherwise. A user on another
/// machine runs `dembal calibrate` there and passes its file with `--cost-model`.
pub const DEFAULT_FILE: &str = "assets/cost/default.toml";

impl CostModel {
    /// The committed default model (see `DEFAULT_FILE`), compiled in.
    pub fn default_model() -> CostModel {
        CostModel::parse(DEFAULT_FILE, include_str!("../../assets/cost/default.toml"))
            .expect("the committed cost file is valid (a test reads it)")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cost::fit::{
        fit,
        tests::{known_model, synthetic},
    };

    fn full_model() -> CostModel {
        let mut m = known_model();
        m.balance.migration = 2e-7;
        m.balance.rebuild = 5.25e-7;
        m.balance.partition.insert(
            "sfc-morton".into(),
            PartitionCost {
                per_call: 1e-4,
                per_cell: 2e-8,
                log_k: 0.0,
            },
        );
        m.balance.partition.insert(
            "metis-kway".into(),
            PartitionCost {
                per_call: 3.3e-4,
                per_cell: 1.0 / 3.0 * 1e-7,
                log_k: 0.7,
            },
        );
        m
    }

    fn parse(text: &str) -> Result<CostModel, ConfigError> {
        CostModel::parse("machine.toml", text)
    }

    const MINIMAL: &str = "[stages.integrate]\n[stages.forces]\n[stages.neighbour]\n\
                           [stages.exchange]\n[balance]\nmigration = 0\nrebuild = 0\n";

    #[test]
    fn save_then_load_gives_the_same_model() {
        let m = full_model();
        let mut samples = synthetic(&m, "packing-10k/r4", 30, 0.02, 1);
        samples.extend(synthetic(&m, "drum \"big\"", 30, 0.02, 2));
        let (_, report) = fit(&samples).unwrap();
        let text = m.to_toml("written by a test\nsecond line", Some(&report));
        assert!(
            text.starts_with("# written by a test\n# second line\n"),
            "{text}"
        );
        assert!(text.contains("[balance.partition.sfc-morton]"), "{text}");
        assert!(text.contains("[fit.groups.\"drum \\\"big\\\"\"]"), "{text}");
        assert_eq!(parse(&text).unwrap(), m);

        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("machine.toml");
        m.save(&path, "", None).unwrap();
        assert_eq!(CostModel::load(&path).unwrap(), m);
        // A model of zeros (nothing fitted yet) survives too.
        let zero = CostModel::default();
        assert_eq!(parse(&zero.to_toml("", None)).unwrap(), zero);
    }

    #[test]
    fn the_documented_example_loads() {
        let text = "# written by `dembal calibrate` on host at time; fit figures below\n\
                    [stages.integrate]\n[stages.neighbour]\n[stages.exchange]\n\
                    [stages.forces]\nsteps = 1.2e-7\npair_checks = 3.1e-9\n\
                    [balance]\nmigration = 2e-7\nrebuild = 5e-7\n\
                    [balance.partition.sfc-morton]\nper_call = 1e-4\nper_cell = 2e-8\nlog_k = 0.0\n\
                    [fit]\nanything = \"goes\"\n";
        let m = parse(text).unwrap();
        assert_eq!(m.stages[Stage::Forces].get(Feature::Steps), 1.2e-7);
        assert_eq!(m.stages[Stage::Forces].get(Feature::PairChecks), 3.1e-9);
        assert_eq!(m.stages[Stage::Forces].get(Feature::Owned), 0.0);
        assert_eq!(m.balance.partition["sfc-morton"].per_cell, 2e-8);
        // Integers are numbers too.
        let m = parse(&format!(
            "{MINIMAL}[balance.partition.rcb]\nper_call = 1\nper_cell = 0\n"
        ))
        .unwrap();
        assert_eq!(m.balance.partition["rcb"].per_call, 1.0);
    }

    fn error(text: &str) -> ConfigError {
        parse(text).expect_err("must be refused")
    }

    #[test]
    fn an_unknown_feature_is_an_error_naming_the_key_and_the_allowed_names() {
        let e = error(&MINIMAL.replace("[stages.forces]\n", "[stages.forces]\nparticles = 1e-8\n"));
        assert_eq!(e.file, "machine.toml");
        assert_eq!(e.key, "stages.forces.particles");
        assert!(
            e.message
                .contains("steps, owned, pair_checks, contacts, wall_contacts"),
            "{e}"
        );
        // A known feature that does not drive the stage.
        let e = error(&MINIMAL.replace("[stages.integrate]\n", "[stages.integrate]\nbytes = 1\n"));
        assert_eq!(e.key, "stages.integrate.bytes");
        assert!(e.message.contains("steps, owned"), "{e}");
    }

    #[test]
    fn unknown_stages_partitioners_and_keys_are_errors() {
        let e = error(&format!("{MINIMAL}[stages.collide]\nsteps = 1\n"));
        assert_eq!(e.key, "stages.collide");
        assert!(
            e.message.contains("integrate, forces, neighbour, exchange"),
            "{e}"
        );
        let e = error(&format!(
            "{MINIMAL}[balance.partition.zoltan]\nper_call = 1\nper_cell = 1\n"
        ));
        assert_eq!(e.key, "balance.partition.zoltan");
        assert!(e.message.contains("sfc-morton"), "{e}");
        let e = error(&format!("{MINIMAL}[extra]\n"));
        assert_eq!(e.key, "extra");
        let e = error(&MINIMAL.replace("rebuild = 0\n", "rebuild = 0\nmigrate = 1\n"));
        assert_eq!(e.key, "balance.migrate");
        let e = error(&MINIMAL.replace("[stages.exchange]\n", ""));
        assert_eq!(e.key, "stages.exchange");
        let e = error("[stages.integrate\n");
        assert!(e.to_string().starts_with("machine.toml: "), "{e}");
    }

    #[test]
    fn a_negative_or_non_finite_coefficient_is_an_error_naming_the_key_and_value() {
        let e = error(&MINIMAL.replace("[stages.forces]\n", "[stages.forces]\ncontacts = -3e-8\n"));
        assert_eq!(e.key, "stages.forces.contacts");
        assert!(e.message.contains("got -3e-8"), "{e}");
        assert!(e.to_string().contains("stages.forces.contacts"), "{e}");
        let e = error(&MINIMAL.replace("migration = 0", "migration = nan"));
        assert_eq!(e.key, "balance.migration");
        assert!(e.message.contains("NaN"), "{e}");
        let e = error(&format!(
            "{MINIMAL}[balance.partition.rcb]\nper_call = 1\nper_cell = inf\n"
        ));
        assert_eq!(e.key, "balance.partition.rcb.per_cell");
        assert!(e.message.contains("inf"), "{e}");
        let e =
            error(&MINIMAL.replace("[stages.exchange]\n", "[stages.exchange]\nbytes = \"x\"\n"));
        assert_eq!(e.key, "stages.exchange.bytes");
    }
}
