//! Reading scene files: `scene` turns a scene TOML (with its `--set` overrides, `overrides`)
//! into a validated `Scene`; `ConfigError` and `from_value` serve every file reader, the
//! experiment files of `runner` too. Two levels, ripgrep-style: raw serde structs that mirror
//! the file (unknown keys rejected), then a resolve step that validates every value and
//! produces plain types the simulator uses without guessing. Every error names the file, the
//! key and what is allowed, and comes before any work starts.

pub mod overrides;
pub mod scene;

pub use scene::{load_scene, Scene};

use std::fmt;

/// A configuration error: the file, the dotted key and what went wrong.
#[derive(Debug, Clone, PartialEq)]
pub struct ConfigError {
    pub file: String,
    pub key: String,
    pub message: String,
}

impl ConfigError {
    /// An error at `key` of `file` (an empty key: the file as a whole).
    pub fn new(file: &str, key: impl Into<String>, message: impl Into<String>) -> Self {
        ConfigError {
            file: file.to_string(),
            key: key.into(),
            message: message.into(),
        }
    }
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.key.is_empty() {
            write!(f, "{}: {}", self.file, self.message)
        } else {
            write!(f, "{}: key `{}`: {}", self.file, self.key, self.message)
        }
    }
}

impl std::error::Error for ConfigError {}

/// Deserializes a TOML value into a raw struct, turning serde's error into one that names the
/// dotted path of the offending key.
pub fn from_value<T: serde::de::DeserializeOwned>(
    file: &str,
    v: toml::Value,
) -> Result<T, ConfigError> {
    from_value_at(file, "", v)
}

/// `from_value` of a value found at the dotted key `at` of its file (empty: the whole file):
/// the error's key is the full path from the file's top.
pub fn from_value_at<T: serde::de::DeserializeOwned>(
    file: &str,
    at: &str,
    v: toml::Value,
) -> Result<T, ConfigError> {
    let under = |key: String| match (at.is_empty(), key.is_empty()) {
        (true, _) => key,
        (false, true) => at.to_string(),
        (false, false) => format!("{at}.{key}"),
    };
    serde_path_to_error::deserialize(v).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner().to_string();
        // serde reports an unknown key at the path of its parent table; name the key itself.
        // A missing key is reported at its table's path: name the key itself too.
        let missing = inner
            .strip_prefix("missing field `")
            .and_then(|r| r.split('`').next());
        let key = match unknown_field(&inner).or(missing) {
            Some(k) if path == "." || path.is_empty() => k.to_string(),
            // Newer serde_path_to_error versions already end the path with the unknown key.
            Some(k) if path == k || path.ends_with(&format!(".{k}")) => path,
            Some(k) => format!("{path}.{k}"),
            None if path == "." => String::new(),
            None => path,
        };
        ConfigError::new(file, under(key), inner.trim())
    })
}

fn unknown_field(msg: &str) -> Option<&str> {
    let rest = msg.strip_prefix("unknown field `")?;
    rest.split('`').next()
}
