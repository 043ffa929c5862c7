//! Where a result came from: git commit and dirty flag of the source tree the binary was built
//! from, host, CPU model, dembal version, and UTC timestamps. Gathered once per `dembal run`
//! and written on every row of every table. Anything that cannot be found is "unknown" (the
//! dirty flag: null), never an error.

use serde::Serialize;
use std::path::Path;
use std::process::Command;
use std::time::{SystemTime, UNIX_EPOCH};

#[derive(Clone, Debug, Serialize)]
pub struct Provenance {
    pub git_commit: String,
    /// Uncommitted changes in the source tree (null when git is unavailable).
    pub git_dirty: Option<bool>,
    pub host: String,
    pub cpu: String,
    pub dembal_version: String,
}

impl Provenance {
    /// Asks git about the source tree this binary was built from (the crate folder), the
    /// kernel about the host name and /proc/cpuinfo about the CPU.
    pub fn gather() -> Self {
        let tree = Path::new(env!("CARGO_MANIFEST_DIR"));
        let git = |args: &[&str]| -> Option<String> {
            let out = Command::new("git")
                .arg("-C")
                .arg(tree)
                .args(args)
                .output()
                .ok()?;
            out.status
                .success()
                .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
        };
        let git_commit = git(&["rev-parse", "HEAD"])
            .filter(|s| !s.is_empty())
            .unwrap_or_else(|| "unknown".into());
        let git_dirty = if git_commit == "unknown" {
            None
        } else {
            // Tracked files only: the results a run writes into the tree are not changes to
            // the code that produced them.
            git(&["status", "--porcelain", "--untracked-files=no"]).map(|s| !s.is_empty())
        };
        Provenance {
            git_commit,
            git_dirty,
            host: host_name(),
            cpu: cpu_model(),
            dembal_version: env!("CARGO_PKG_VERSION").to_string(),
        }
    }
}

fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .or_else(|_| std::fs::read_to_string("/etc/hostname"))
        .map(|s| s.trim().to_string())
        .ok()
        .filter(|s| !s.is_empty())
        .or_else(|| std::env::var("HOSTNAME").ok())
        .unwrap_or_else(|| "unknown".into())
}

fn cpu_model() -> String {
    let Ok(text) = std::fs::read_to_string("/proc/cpuinfo") else {
        return "unknown".into();
    };
    text.lines()
        .find_map(|l| {
            let (k, v) = l.split_once(':')?;
            matches!(k.trim(), "model name" | "Model" | "cpu model").then(|| v.trim().to_string())
        })
        .unwrap_or_else(|| "unknown".into())
}

/// Now, as `2026-12-12T07:03:26Z`.
pub fn utc_now() -> String {
    let secs = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    utc_iso(secs)
}

/// Seconds since the Unix epoch as an ISO 8601 UTC timestamp (civil-from-days, proleptic
/// Gregorian calendar).
pub fn utc_iso(secs: u64) -> String {
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z",
        rem / 3600,
        rem / 60 % 60,
        rem % 60
    )
}
