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
/// step: a cadence below one step is sampled every step, with a warning), VTU frames every
/// `output.vtu_every` (default: with the samples), files under `output.dir` (default
/// `out/<scene's file stem>`; never empty), checkpoints every `output.checkpoint_every` if
/// set.
pub(super) fn resolve(
    c: &Check,
    raw: &RawOutput,
    stem: &str,
    end_time: f64,
    dt: f64,
    warnings: &mut Vec<String>,
) -> Result<Output, ConfigError> {
    let mut cadence = |key: &str, v: Option<f64>, default: f64| -> Result<f64, ConfigError> {
        let Some(v) = v else {
            return Ok(default.max(dt));
        };
        c.positive(key, v)?;
        if v < dt {
            warnings.push(format!(
                "{key} = {v}: below one step (dt = {dt}); sampled every step"
            ));
        }
        Ok(v.max(dt))
    };
    let every = cadence("output.every", raw.every, end_time / 100.0)?;
    let vtu_every = cadence("output.vtu_every", raw.vtu_every, every)?;
    let dir = match &raw.dir {
        Some(d) if d.trim().is_empty() => {
            return Err(c.err(
                "output.dir",
                "is empty: give a folder (relative to the current directory), or leave the \
                 key out for out/<scene name>",
            ))
        }
        Some(d) => d.clone(),
        None => format!("out/{stem}"),
    };
    if let Some(t) = raw.checkpoint_every {
        c.positive("output.checkpoint_every", t)?;
    }
    Ok(Output {
        every,
        vtu: raw.vtu,
        vtu_every,
        grid: raw.grid,
        dir,
        checkpoint_every: raw.checkpoint_every,
    })
}

/// The scene's name as a file stem (the output files are `<stem>...`): every character but
/// letters, digits, `-`, `_` and `.` becomes `_`, and a leading `.` too, so that a name can
/// never lead a file out of `output.dir` nor hide it (`../../x` becomes `_._.._x`).
pub fn file_stem(name: &str) -> String {
    let mut s: String = name
        .chars()
        .map(|ch| {
            if ch.is_ascii_alphanumeric() || "-_.".contains(ch) {
                ch
            } else {
                '_'
            }
        })
        .collect();
    if s.starts_with('.') {
        s.replace_range(0..1, "_");
    }
    s
}

#[cfg(test)]
mod tests {
    use super::file_stem;

    #[test]
    fn a_file_stem_has_no_separator_and_no_leading_dot() {
        assert_eq!(file_stem("packing-quick"), "packing-quick");
        assert_eq!(file_stem("../../x"), "_._.._x");
        assert_eq!(file_stem("a b/c\\d"), "a_b_c_d");
        assert_eq!(file_stem(".hidden"), "_hidden");
    }
}
