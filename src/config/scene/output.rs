//! `[output]`: the sampling cadence (time series, progress, VTU frames), the checkpoint
//! cadence and where files go.

use super::check::Check;
use super::raw::RawOutput;
use crate::config::ConfigError;

#[derive(Clone, Debug)]
pub struct Output {
    /// Simulated seconds between samples.
    pub every: f64,
    /// Whether VTU frames are written.
    pub vtu: bool,
    /// Simulated seconds between VTU frames.
    pub vtu_every: f64,
    /// Whether the background grid's frames go with the VTU frames on one rank too (with
    /// more than one rank they always do).
    pub grid: bool,
    pub dir: String,
    /// Simulated seconds between checkpoints (`sim::checkpoint`; None: no checkpoints but
    /// the one SIGUSR1 asks for).
    pub checkpoint_every: Option<f64>,
}

/// Samples every `output.every` (default a hundredth of the run, never more often than once a
/// step), VTU frames every `output.vtu_every` (default: with the samples), files under
/// `output.dir` (default `out/<scene name>`), checkpoints every `output.checkpoint_every` if
/// set.
pub(super) fn resolve(
    c: &Check,
    raw: &RawOutput,
    name: &str,
    end_time: f64,
    dt: f64,
) -> Result<Output, ConfigError> {
    let every = raw.every.unwrap_or(end_time / 100.0).max(dt);
    c.positive("output.every", every)?;
    let vtu_every = raw.vtu_every.unwrap_or(every);
    c.positive("output.vtu_every", vtu_every)?;
    if let Some(t) = raw.checkpoint_every {
        c.positive("output.checkpoint_every", t)?;
    }
    Ok(Output {
        every,
        vtu: raw.vtu,
        vtu_every,
        grid: raw.grid,
        dir: raw.dir.clone().unwrap_or_else(|| format!("out/{name}")),
        checkpoint_every: raw.checkpoint_every,
    })
}
