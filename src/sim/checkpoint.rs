//! Checkpoints: a run's whole state at the end of a step, written atomically, and the checks
//! a restart makes before it continues from one.
//!
//! A checkpoint holds everything the rest of the run depends on: the domain
//! (`domain::DomainState`: particles with forces, contact history and positions at the last
//! build, clocks, removals, the owner map, an open trace interval), the insertion schedule
//! (`InserterState`: with batches seeded by their index, the whole random state), the
//! balancer's past (its events: the last one prices the cost-aware scheme's prediction; the
//! owner map is the domain's; the schemes are pure functions of the step), the ledger's
//! sums, the sampled series and events so far, a trace's closed intervals, and where it came
//! from (the scene document and the code version).
//!
//! File layout (little-endian):
//! ```text
//! magic     8 bytes  "DEMBALCK"
//! format    u32      FORMAT (this layout)
//! header    u32 length, then the Header
//! body      the Body, to the end of the file
//! ```
//! Header and body are serde structs in bincode's standard encoding (integers as varints,
//! floats as their exact 8 bytes, sequences length-prefixed). The header is read alone first,
//! so a checkpoint of another scene or code version is refused without decoding the rest.
//!
//! The scene a checkpoint belongs to is its physics: the resolved document without the
//! `balance` and `output` tables and `end_time`, hashed (SHA-256 of its canonical JSON). A
//! restart may change the rank count, partitioner, scheme or cell size (the decomposition
//! never changes the physics), the output and the end time; anything else is another scene.

use super::insertion::InserterState;
use super::ledger::LedgerState;
use super::{LbEvent, SimError, StepRecord};
use crate::config::Scene;
use crate::domain::DomainState;
use crate::util::text::canonical_json;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

pub const MAGIC: &[u8; 8] = b"DEMBALCK";
/// The layout version: bumped when the header or body changes shape.
pub const FORMAT: u32 = 2;
/// The format before the particles' order keys (`Body::keys`), still read: its particles get
/// keys at the restart's sort, so the run goes on in an order of its own.
pub const FORMAT_WITHOUT_KEYS: u32 = 1;
/// The version of the code, recorded in every checkpoint and compared at a restart.
pub const CODE_VERSION: &str = env!("CARGO_PKG_VERSION");
/// The file name extension of checkpoints.
pub const EXTENSION: &str = "ckpt";

/// Where a checkpoint came from.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub code_version: String,
    pub scene: String,
    /// SHA-256 of the scene's physics document (see the module doc).
    pub scene_hash: String,
    /// The resolved scene document, canonical JSON.
    pub scene_doc: String,
    pub step: u64,
    pub time: f64,
    pub ranks: usize,
    pub partitioner: String,
    /// The background grid of the owner map.
    pub grid_dims: [usize; 3],
}

/// A trace being recorded (`SimOptions::trace`): its interval in steps and the intervals
/// closed so far.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TraceState {
    pub every: u64,
    pub intervals: Vec<crate::trace::Interval>,
}

/// The state of the run.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Body {
    pub domain: DomainState,
    pub inserter: InserterState,
    pub ledger: LedgerState,
    pub lb_events: Vec<LbEvent>,
    pub records: Vec<StepRecord>,
    pub trace: Option<TraceState>,
    /// Every saved particle's order key (`domain.particles` order); last, so that the body
    /// of `FORMAT_WITHOUT_KEYS` is this one without it.
    pub keys: Vec<u64>,
}

impl Body {
    /// Puts `keys` back into the saved particles (`NO_KEY` where there are none).
    fn restore_keys(&mut self) {
        for (i, p) in self.domain.particles.iter_mut().enumerate() {
            p.key = self.keys.get(i).copied().unwrap_or(crate::dem::NO_KEY);
        }
    }
}

#[derive(Clone, Debug)]
pub struct Checkpoint {
    pub header: Header,
    pub body: Body,
}

/// The document that says which physics a scene is (see the module doc).
pub fn physics_doc(doc: &toml::Value) -> toml::Value {
    let mut d = doc.clone();
    if let Some(t) = d.as_table_mut() {
        for k in ["balance", "output", "end_time"] {
            t.remove(k);
        }
    }
    d
}

/// SHA-256 (hex) of a scene's physics document.
pub fn scene_hash(doc: &toml::Value) -> String {
    use sha2::{Digest, Sha256};
    let h = Sha256::digest(canonical_json(&physics_doc(doc)).as_bytes());
    h.iter().map(|b| format!("{b:02x}")).collect()
}

/// The file of the checkpoint at `step` of scene `name` in `dir`.
pub fn path_for(dir: &Path, name: &str, step: u64) -> PathBuf {
    dir.join(format!("{name}_step{step:010}.{EXTENSION}"))
}

/// The checkpoint files in `dir` (any scene), by step, latest last.
pub fn list(dir: &Path) -> Vec<(u64, PathBuf)> {
    let mut out: Vec<(u64, PathBuf)> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().to_string();
            let stem = name.strip_suffix(&format!(".{EXTENSION}"))?;
            let (_, step) = stem.rsplit_once("_step")?;
            Some((step.parse().ok()?, e.path()))
        })
        .collect();
    out.sort();
    out
}

fn config() -> bincode::config::Configuration {
    bincode::config::standard()
}

fn bad(path: &Path, what: impl std::fmt::Display) -> SimError {
    SimError::Checkpoint(format!("{}: {what}", path.display()))
}

/// The file's bytes: magic, format, header, body.
pub fn encode(ck: &Checkpoint) -> Vec<u8> {
    let header = bincode::serde::encode_to_vec(&ck.header, config()).expect("header encodes");
    let body = bincode::serde::encode_to_vec(&ck.body, config()).expect("body encodes");
    let mut out = Vec::with_capacity(16 + header.len() + body.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&FORMAT.to_le_bytes());
    out.extend_from_slice(&(header.len() as u32).to_le_bytes());
    out.extend_from_slice(&header);
    out.extend_from_slice(&body);
    out
}

/// Writes `ck` to `path` atomically; returns its size in bytes.
pub fn write(path: &Path, ck: &Checkpoint) -> Result<u64, SimError> {
    let bytes = encode(ck);
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d).map_err(SimError::Io)?;
    }
    crate::util::atomic_write(path, &bytes).map_err(SimError::Io)?;
    Ok(bytes.len() as u64)
}

/// Reads the header of a checkpoint file, checking magic and format; returns it and the
/// bytes of the file and where the body starts.
fn read_header(path: &Path) -> Result<(Header, Vec<u8>, usize, u32), SimError> {
    let bytes = std::fs::read(path).map_err(|e| bad(path, format!("cannot read: {e}")))?;
    if bytes.len() < 16 || &bytes[..8] != MAGIC {
        return Err(bad(path, "not a dembal checkpoint (no DEMBALCK magic)"));
    }
    let format = u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes"));
    if format != FORMAT && format != FORMAT_WITHOUT_KEYS {
        return Err(bad(
            path,
            format!(
                "checkpoint format {format}, this dembal reads formats \
                 {FORMAT_WITHOUT_KEYS} and {FORMAT} only"
            ),
        ));
    }
    let len = u32::from_le_bytes(bytes[12..16].try_into().expect("4 bytes")) as usize;
    let end = 16usize
        .checked_add(len)
        .filter(|&e| e <= bytes.len())
        .ok_or_else(|| bad(path, "truncated header"))?;
    let (header, used): (Header, usize) =
        bincode::serde::decode_from_slice(&bytes[16..end], config())
            .map_err(|e| bad(path, format!("unreadable header: {e}")))?;
    if used != len {
        return Err(bad(path, "header length does not match"));
    }
    Ok((header, bytes, end, format))
}

/// Reads a whole checkpoint file.
pub fn read(path: &Path) -> Result<Checkpoint, SimError> {
    let (header, bytes, at, format) = read_header(path)?;
    decode_body(path, header, &bytes, at, format)
}

fn decode_body(
    path: &Path,
    header: Header,
    bytes: &[u8],
    at: usize,
    format: u32,
) -> Result<Checkpoint, SimError> {
    let unreadable = |e: bincode::error::DecodeError| {
        bad(
            path,
            format!("unreadable body (truncated or damaged?): {e}"),
        )
    };
    let (mut body, used): (Body, usize) = if format == FORMAT_WITHOUT_KEYS {
        // A struct is encoded as its fields in order: the older body is the tuple of them.
        type Older = (
            DomainState,
            InserterState,
            LedgerState,
            Vec<LbEvent>,
            Vec<StepRecord>,
            Option<TraceState>,
        );
        let ((domain, inserter, ledger, lb_events, records, trace), used): (Older, usize) =
            bincode::serde::decode_from_slice(&bytes[at..], config()).map_err(unreadable)?;
        let body = Body {
            domain,
            inserter,
            ledger,
            lb_events,
            records,
            trace,
            keys: Vec::new(),
        };
        (body, used)
    } else {
        bincode::serde::decode_from_slice(&bytes[at..], config()).map_err(unreadable)?
    };
    if at + used != bytes.len() {
        return Err(bad(path, "trailing bytes after the body"));
    }
    body.restore_keys();
    Ok(Checkpoint { header, body })
}

/// Leaf keys (dotted) whose values differ between two JSON documents, at most `limit`.
fn differing_keys(a: &serde_json::Value, b: &serde_json::Value, limit: usize) -> Vec<String> {
    fn walk(p: &str, a: &serde_json::Value, b: &serde_json::Value, out: &mut Vec<String>) {
        use serde_json::Value as J;
        match (a, b) {
            (J::Object(x), J::Object(y)) => {
                let mut keys: Vec<&String> = x.keys().chain(y.keys()).collect();
                keys.sort();
                keys.dedup();
                for k in keys {
                    let q = if p.is_empty() {
                        k.clone()
                    } else {
                        format!("{p}.{k}")
                    };
                    match (x.get(k), y.get(k)) {
                        (Some(u), Some(v)) => walk(&q, u, v, out),
                        _ => out.push(q),
                    }
                }
            }
            _ if a != b => out.push(p.to_string()),
            _ => {}
        }
    }
    let mut out = Vec::new();
    walk("", a, b, &mut out);
    out.truncate(limit);
    out
}

/// Whether `header` may be restarted as `scene`: the same physics (else the keys that
/// differ are named), the same code version unless `force`, a step before the end.
pub fn check(path: &Path, header: &Header, scene: &Scene, force: bool) -> Result<(), SimError> {
    let hash = scene_hash(&scene.doc);
    if header.scene_hash != hash {
        let theirs = serde_json::from_str::<serde_json::Value>(&header.scene_doc)
            .map(|d| {
                let mut d = d;
                if let Some(m) = d.as_object_mut() {
                    for k in ["balance", "output", "end_time"] {
                        m.remove(k);
                    }
                }
                d
            })
            .unwrap_or_default();
        let ours =
            serde_json::from_str::<serde_json::Value>(&canonical_json(&physics_doc(&scene.doc)))
                .unwrap_or_default();
        let keys = differing_keys(&theirs, &ours, 8);
        return Err(bad(
            path,
            format!(
                "written by another scene ('{}', physics hash {}), not by {} ('{}', hash {}): \
                 they differ at {}; only balance.*, output.* and end_time may change at a \
                 restart",
                header.scene,
                &header.scene_hash[..12.min(header.scene_hash.len())],
                scene.file,
                scene.name,
                &hash[..12],
                if keys.is_empty() {
                    "(no key: the documents differ in form)".to_string()
                } else {
                    keys.join(", ")
                }
            ),
        ));
    }
    if header.code_version != CODE_VERSION && !force {
        return Err(bad(
            path,
            format!(
                "written by dembal {}, this is dembal {CODE_VERSION}: the physics may differ; \
                 pass --force to restart from it anyway",
                header.code_version
            ),
        ));
    }
    let total = crate::util::steps_in(scene.end_time, scene.phys.dt);
    if header.step > total {
        return Err(bad(
            path,
            format!(
                "taken at step {} (t = {} s), past the scene's end_time = {} s ({total} steps)",
                header.step, header.time, scene.end_time
            ),
        ));
    }
    Ok(())
}

/// The header of a checkpoint, checked for a restart of `scene` (see `check`), without
/// decoding the body.
pub fn peek(path: &Path, scene: &Scene, force: bool) -> Result<Header, SimError> {
    let (header, _, _, _) = read_header(path)?;
    check(path, &header, scene, force)?;
    Ok(header)
}

/// Reads and checks a checkpoint for a restart of `scene` (see `check`).
pub fn load_for(path: &Path, scene: &Scene, force: bool) -> Result<Checkpoint, SimError> {
    let (header, bytes, at, format) = read_header(path)?;
    check(path, &header, scene, force)?;
    decode_body(path, header, &bytes, at, format)
}
