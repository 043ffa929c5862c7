//! Experiment scenes that name a trace instead of a scene file (`[scenes]`
//! `drum = { replay = "traces/drum.trace" }`): their runs evaluate balancing configurations on
//! the recorded trajectory with `replay::replay` instead of simulating it. This module loads a
//! trace once per plan (every run of it shares the one copy), says which keys such a run may
//! change, resolves its scene, checks its balancing times against the trace's intervals and
//! runs it. Every refusal is a `ConfigError` naming the file and the key, before any run starts.

use crate::balance::cuts::CutCache;
use crate::config::scene::{parse_scene, Balance};
use crate::config::{ConfigError, Scene};
use crate::cost::CostModel;
use crate::replay::{self, ReplayOutcome};
use crate::trace::Trace;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// A trace as the runs of one replay scene use it.
pub struct Traced {
    pub file: PathBuf,
    pub trace: Trace,
    /// SHA-256 of the trace file's bytes, the part of the run ids that names the trajectory.
    /// The whole file, not its header and size: a trace recorded again after a change of
    /// the code has the same header (it holds the crate version, not the commit) and can have
    /// the same size, yet other counts. The bytes are read to decode the trace anyway, and
    /// hashing them costs a fraction of decoding.
    pub digest: String,
    /// The cost file the scene names (`None`: `CostModel::default_model()`).
    pub cost_model_file: Option<PathBuf>,
    pub model: CostModel,
    /// SHA-256 of the cost file's bytes, when there is one.
    pub model_digest: Option<String>,
    /// The traced scene document as TOML text, parsed again with each run's overrides.
    scene_text: String,
    /// The partitioner cuts the plan's runs share (`balance::cuts`): one trace, one grid.
    pub cuts: Arc<CutCache>,
}

impl std::fmt::Debug for Traced {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Traced")
            .field("file", &self.file)
            .field("digest", &self.digest)
            .field("intervals", &self.trace.intervals.len())
            .field("cost_model_file", &self.cost_model_file)
            .finish()
    }
}

fn err(file: &Path, key: &str, message: impl Into<String>) -> ConfigError {
    ConfigError {
        file: file.display().to_string(),
        key: key.to_string(),
        message: message.into(),
    }
}

impl Traced {
    /// Reads, hashes and decodes `file`, and loads the cost file if one is named.
    pub fn load(file: &Path, cost_model: Option<&Path>) -> Result<Self, ConfigError> {
        let bytes = std::fs::read(file).map_err(|e| err(file, "", format!("cannot read: {e}")))?;
        let digest = super::identity::digest(&bytes);
        let trace = crate::trace::file::decode(&bytes).map_err(|e| err(file, "", e))?;
        drop(bytes);
        let doc: toml::Value = serde_json::from_str(&trace.header.scene_doc).map_err(|e| {
            err(
                file,
                "",
                format!("the trace's scene document does not read: {e}"),
            )
        })?;
        let scene_text = toml::to_string(&doc).map_err(|e| err(file, "", e.to_string()))?;
        let (model, model_digest) = match cost_model {
            Some(p) => {
                let text = std::fs::read_to_string(p)
                    .map_err(|e| err(p, "", format!("cannot read: {e}")))?;
                (
                    CostModel::parse(&p.display().to_string(), &text)?,
                    Some(super::identity::digest(text.as_bytes())),
                )
            }
            None => (CostModel::default_model(), None),
        };
        Ok(Traced {
            file: file.to_path_buf(),
            trace,
            digest,
            cost_model_file: cost_model.map(Path::to_path_buf),
            model,
            model_digest,
            scene_text,
            cuts: Arc::default(),
        })
    }

    /// The traced scene with `sets` applied, after [`check_key`] passed every key.
    pub fn scene(&self, sets: &[String]) -> Result<Scene, ConfigError> {
        parse_scene(&self.file.display().to_string(), &self.scene_text, sets)
    }

    /// Refuses balancing times that fall inside an interval of the trace, naming the key: the
    /// trace holds what happened up to its interval ends and nothing in between. The steps
    /// are those `Balancer::new` computes (whole steps, the earliest 1); `replay::replay`
    /// checks the same again and stays the authority.
    pub fn check_schedule(&self, balance: &Balance) -> Result<(), ConfigError> {
        use crate::balance::Scheme;
        let h = &self.trace.header;
        let steps = |t: f64| crate::util::steps_in(t, h.dt).max(1);
        let ends = |s: u64| {
            self.trace
                .intervals
                .binary_search_by_key(&s, |iv| iv.last)
                .is_ok()
        };
        let (key, t, first_bad) = match balance.scheme {
            Scheme::None => return Ok(()),
            Scheme::Once { at } => {
                let s = steps(at);
                ("balance.at", at, (s <= h.steps && !ends(s)).then_some(s))
            }
            Scheme::Frequent { every }
            | Scheme::Dynamic { every, .. }
            | Scheme::CostAware { every } => {
                // Stops at the first step that is not an interval end: a schedule that fits
                // takes at most one iteration per interval.
                let e = steps(every);
                let bad = (1..=h.steps / e).map(|k| k * e).find(|&s| !ends(s));
                ("balance.every", every, bad)
            }
        };
        match first_bad {
            None => Ok(()),
            Some(s) => Err(err(
                &self.file,
                key,
                format!(
                    "= {t} s: due at step {s}, inside an interval of the trace (intervals of {} \
                     steps): a replay's balancing times must be multiples of the trace's \
                     interval, {} s",
                    h.every,
                    h.every as f64 * h.dt
                ),
            )),
        }
    }

    /// Replays `balance` on the trace.
    pub fn run(&self, balance: &Balance) -> Result<ReplayOutcome, String> {
        replay::replay_with_cuts(&self.trace, balance, &self.model, Some(&self.cuts))
    }

    /// The equivalent `dembal replay` command line.
    pub fn command(&self, sets: &[String]) -> String {
        let mut s = format!("dembal replay {}", self.file.display());
        if let Some(m) = &self.cost_model_file {
            s.push_str(&format!(" --cost-model {}", m.display()));
        }
        for set in sets {
            s.push_str(" --set '");
            s.push_str(set);
            s.push('\'');
        }
        s
    }
}

/// Why a replay run cannot change `key`, if it cannot: only balance keys leave the
/// trajectory as recorded, and `balance.cell_size` is the trace's grid.
pub fn refused_key(key: &str) -> Option<&'static str> {
    if key == "balance.cell_size" {
        Some(
            "a replay scene cannot change balance.cell_size: the background grid is the \
             trace's",
        )
    } else if !key.starts_with("balance.") {
        Some(
            "a replay scene can change only balance.* keys: every other key is another \
             trajectory (record another trace with `dembal sim --trace`)",
        )
    } else {
        None
    }
}
