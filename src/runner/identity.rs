//! Run identity: a short hex id that is a pure function of what a run computes.
//!
//! The id hashes the canonical JSON of the resolved scene document (every table's keys sorted,
//! so neither the order of keys in a file nor the order of axes in an experiment matters) and
//! the repeat index. The scene file's path, the experiment's name and the code version are not
//! part of it: moving a file or changing the code does not invalidate finished runs (the code
//! version is recorded in the provenance columns instead).

use sha2::{Digest, Sha256};
use std::fmt::Write as _;

/// Length of a run id in hex digits (48 bits: collisions are negligible for any matrix).
pub const ID_LEN: usize = 12;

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

/// The id of the run that computes `scene_doc` as repeat `repeat`.
pub fn run_id(scene_doc: &toml::Value, repeat: u32) -> String {
    let mut h = Sha256::new();
    h.update(b"dembal-run-v1\n");
    h.update(canonical_json(scene_doc).as_bytes());
    h.update(format!("\nrepeat={repeat}").as_bytes());
    let digest = h.finalize();
    let mut s = String::with_capacity(ID_LEN);
    for b in digest.iter().take(ID_LEN / 2) {
        let _ = write!(s, "{b:02x}");
    }
    s
}
