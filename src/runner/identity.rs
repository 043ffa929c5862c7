//! Run identity: a short hex id that is a pure function of what a run computes.
//!
//! The id hashes the canonical JSON of the resolved scene document (every table's keys sorted,
//! so neither the order of keys in a file nor the order of axes in an experiment matters) and
//! the repeat index. The scene file's path, the experiment's name and the code version are not
//! part of it: moving a file or changing the code does not invalidate finished runs (the code
//! version is recorded in the provenance columns instead).

use crate::util::text::canonical_json;
use sha2::{Digest, Sha256};
use std::fmt::Write as _;

/// Length of a run id in hex digits (48 bits: collisions are negligible for any matrix).
pub const ID_LEN: usize = 12;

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
