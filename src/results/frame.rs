//! Reading the merged tables: polars columns pulled out as plain vectors, cells as text, the
//! parameter columns of a runs table and the statistics over repeats. Shared by the report
//! tables, the figures and the speed-against-error analysis, so all three read a table the
//! same way (the same cell text, the same parameter order, the same "first" run).
//!
//! A column the table does not have is never an error here: the helpers say so with `None`
//! (or a filler) and the caller leaves out what needs it.

use super::columns as c;
use super::format::{self, Digits};
use polars::prelude::*;

/// Parameter columns shown first, in this order, when the experiment varies them.
const PREFERRED: [&str; 5] = [
    c::CASE,
    c::BALANCE_PARTITIONER,
    c::BALANCE_WEIGHT,
    c::BALANCE_SCHEME,
    c::BALANCE_RANKS,
];

/// True when the frame has the column.
pub fn has(df: &DataFrame, name: &str) -> bool {
    df.column(name).is_ok()
}

/// A value for a table cell: floats with four significant digits, null as "–".
pub fn cell(v: &AnyValue) -> String {
    match v {
        AnyValue::Null => "–".into(),
        AnyValue::Float64(f) => format::number(*f, Digits::Significant(4)),
        AnyValue::Float32(f) => format::number(*f as f64, Digits::Significant(4)),
        AnyValue::String(s) => s.to_string(),
        AnyValue::StringOwned(s) => s.to_string(),
        other => other.to_string().trim_matches('"').to_string(),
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

/// A column as numbers, every row None when the column is absent.
pub fn num_or_none(df: &DataFrame, name: &str) -> Vec<Option<f64>> {
    num(df, name).unwrap_or_else(|| vec![None; df.height()])
}

/// A column as text ([`cell`] formatting; null: None). None if absent.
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

/// A column as text with `missing` for a null cell, and for every row when it is absent.
pub fn text_or(df: &DataFrame, name: &str, missing: &str) -> Vec<String> {
    text(df, name)
        .map(|v| {
            v.into_iter()
                .map(|x| x.unwrap_or_else(|| missing.to_string()))
                .collect()
        })
        .unwrap_or_else(|| vec![missing.to_string(); df.height()])
}

/// The first row's value of a column as text (None: absent, empty or null).
pub fn first_text(df: &DataFrame, name: &str) -> Option<String> {
    text(df, name)?.into_iter().next().flatten()
}

/// True when the column holds numbers (integers or floats).
pub fn is_numeric(df: &DataFrame, name: &str) -> bool {
    df.column(name)
        .is_ok_and(|c| c.dtype().is_primitive_numeric())
}

/// The distinct values of a column as text ([`cell`] formatting), in first-seen order.
pub fn distinct(df: &DataFrame, name: &str) -> Vec<String> {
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

/// The parameter columns of a runs table: the keys of its `params` JSON, as column names,
/// [`PREFERRED`] ones first; keys without a column are left out.
pub fn param_columns(df: &DataFrame) -> Vec<String> {
    let mut keys: Vec<String> = Vec::new();
    for p in distinct(df, c::PARAMS) {
        if let Ok(serde_json::Value::Object(m)) = serde_json::from_str::<serde_json::Value>(&p) {
            for k in m.keys() {
                let name = crate::util::text::column_name(k);
                if !keys.contains(&name) {
                    keys.push(name);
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
    ordered.retain(|name| has(df, name));
    ordered
}

/// The time a runs table is compared by: the counted parallel time when every run has it
/// (deterministic: the cost model's price of each rank's counted work, what a replay gives
/// too), else the modelled parallel time when the table has it (measured: older tables), else
/// the wall time of the process. The report says which it used.
pub fn time_column(df: &DataFrame) -> &'static str {
    let complete = |name: &str| df.column(name).is_ok_and(|col| col.null_count() == 0);
    if complete(c::COUNTED_PARALLEL_S) {
        c::COUNTED_PARALLEL_S
    } else if has(df, c::MODELLED_PARALLEL_S) {
        c::MODELLED_PARALLEL_S
    } else {
        c::WALL_S
    }
}

/// The first run among `rows`: the lowest repeat (a missing one counts as 0), then the lowest
/// run id, so a figure or a reference names the same run whatever the table's row order.
pub fn first_run(
    rows: impl Iterator<Item = usize>,
    repeat: &[Option<f64>],
    run_id: &[String],
) -> Option<usize> {
    rows.min_by(|&a, &b| {
        repeat[a]
            .unwrap_or(0.0)
            .total_cmp(&repeat[b].unwrap_or(0.0))
            .then(run_id[a].cmp(&run_id[b]))
    })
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

/// A frame as a markdown table ([`format::markdown_table`], cells by [`cell`]).
pub fn markdown(df: &DataFrame) -> String {
    let head: Vec<String> = df
        .get_column_names()
        .iter()
        .map(|s| s.to_string())
        .collect();
    let rows: Vec<Vec<String>> = (0..df.height())
        .map(|i| {
            df.columns()
                .iter()
                .map(|c| c.get(i).map(|v| cell(&v)).unwrap_or_default())
                .collect()
        })
        .collect();
    format::markdown_table(&head, &rows)
}
