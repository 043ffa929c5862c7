//! Canonical text of values and the column names of parameter keys, shared by the runner (run
//! ids, parameter columns) and the results (table cells, report columns).

use std::fmt::Write as _;

/// The canonical JSON text of a TOML value: keys sorted, no whitespace, floats in Rust's
/// shortest round-trip form (so `1e-6` and `0.000001` are the same value and the same text).
pub fn canonical_json(v: &toml::Value) -> String {
    let mut s = String::new();
    write_canonical(v, &mut s);
    s
}

fn write_canonical(v: &toml::Value, out: &mut String) {
    match v {
        toml::Value::String(s) => {
            out.push_str(&serde_json::to_string(s).expect("a string serializes"))
        }
        toml::Value::Integer(i) => {
            let _ = write!(out, "{i}");
        }
        toml::Value::Float(f) => {
            if f.is_finite() {
                let _ = write!(out, "{f:?}");
            } else {
                let _ = write!(out, "\"{f}\"");
            }
        }
        toml::Value::Boolean(b) => {
            let _ = write!(out, "{b}");
        }
        toml::Value::Datetime(d) => {
            out.push_str(&serde_json::to_string(&d.to_string()).expect("a string serializes"))
        }
        toml::Value::Array(a) => {
            out.push('[');
            for (n, x) in a.iter().enumerate() {
                if n > 0 {
                    out.push(',');
                }
                write_canonical(x, out);
            }
            out.push(']');
        }
        toml::Value::Table(t) => {
            let mut keys: Vec<&String> = t.keys().collect();
            keys.sort();
            out.push('{');
            for (n, k) in keys.into_iter().enumerate() {
                if n > 0 {
                    out.push(',');
                }
                out.push_str(&serde_json::to_string(k).expect("a string serializes"));
                out.push(':');
                write_canonical(&t[k], out);
            }
            out.push('}');
        }
    }
}

/// The column name of a dotted parameter key: dots become underscores.
pub fn column_name(key: &str) -> String {
    key.replace('.', "_")
}
