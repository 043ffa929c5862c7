//! Run identity: a short hex id that is a pure function of what a run computes.
//!
//! A simulated run's id hashes the canonical JSON of the resolved scene document (every
//! table's keys sorted, so neither the order of keys in a file nor the order of axes in an
//! experiment matters) and the repeat index. The scene file's path, the experiment's name and
//! the code version are not part of it: moving a file or changing the code does not invalidate
//! finished runs (the code version is recorded in the provenance columns instead). Nor is
//! `output.checkpoint_every`: how often a run saves its state changes none of its rows, so
//! turning checkpoints on for a study keeps its finished runs.
//!
//! A replayed run computes from a trace, not from its scene alone: its id hashes the trace
//! file's digest (and the cost file's, when the scene names one) with the resolved scene
//! document (the traced scene with the run's balance keys) and the repeat index, under its own
//! tag, so that it never equals the id of the simulated run of the same scene.

use crate::util::text::canonical_json;
use sha2::{Digest, Sha256};
use std::fmt::Write as _;

/// Length of a run id in hex digits (48 bits: collisions are negligible for any matrix).
pub const ID_LEN: usize = 12;

/// The id of the run that computes `scene_doc` as repeat `repeat`.
pub fn run_id(scene_doc: &toml::Value, repeat: u32) -> String {
    let mut doc = scene_doc.clone();
    if let Some(out) = doc.get_mut("output").and_then(|o| o.as_table_mut()) {
        if out.remove("checkpoint_every").is_some() && out.is_empty() {
            doc.as_table_mut().map(|t| t.remove("output"));
        }
    }
    let mut h = Sha256::new();
    h.update(b"dembal-run-v1\n");
    h.update(canonical_json(&doc).as_bytes());
    h.update(format!("\nrepeat={repeat}").as_bytes());
    hex(&h.finalize(), ID_LEN)
}

/// The id of the run that replays `scene_doc`'s balancing on the trace whose bytes hash to
/// `trace_digest`, priced by the cost file whose bytes hash to `model_digest` (`None`: the
/// committed default model, which is code like the simulator and versioned with it).
pub fn replay_run_id(
    trace_digest: &str,
    model_digest: Option<&str>,
    scene_doc: &toml::Value,
    repeat: u32,
) -> String {
    let mut h = Sha256::new();
    h.update(b"dembal-replay-v1\n");
    h.update(format!("trace={trace_digest}\n").as_bytes());
    if let Some(m) = model_digest {
        h.update(format!("cost_model={m}\n").as_bytes());
    }
    h.update(canonical_json(scene_doc).as_bytes());
    h.update(format!("\nrepeat={repeat}").as_bytes());
    hex(&h.finalize(), ID_LEN)
}

/// SHA-256 of `bytes` in full hex.
pub fn digest(bytes: &[u8]) -> String {
    hex(&Sha256::digest(bytes), 64)
}

/// The first `len` hex digits of `bytes`.
fn hex(bytes: &[u8], len: usize) -> String {
    let mut s = String::with_capacity(len);
    for b in bytes.iter().take(len.div_ceil(2)) {
        let _ = write!(s, "{b:02x}");
    }
    s.truncate(len);
    s
}
