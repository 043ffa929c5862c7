//! `Check`: the value checks every section of a scene shares. Each returns the `ConfigError`
//! that names the file, the key and what is allowed, so the sections only say which key holds
//! which value.

use crate::config::ConfigError;
use crate::dem::V3;
use crate::util::Choice;
use std::collections::BTreeMap;

pub(super) struct Check<'a> {
    pub file: &'a str,
}

impl Check<'_> {
    pub fn err(&self, key: impl Into<String>, message: impl Into<String>) -> ConfigError {
        ConfigError::new(self.file, key, message)
    }
    pub fn positive(&self, key: &str, v: f64) -> Result<(), ConfigError> {
        if v.is_finite() && v > 0.0 {
            Ok(())
        } else {
            Err(self.err(key, format!("= {v}: must be a finite number > 0")))
        }
    }
    pub fn non_negative(&self, key: &str, v: f64) -> Result<(), ConfigError> {
        if v.is_finite() && v >= 0.0 {
            Ok(())
        } else {
            Err(self.err(key, format!("= {v}: must be a finite number >= 0")))
        }
    }
    pub fn range(
        &self,
        key: &str,
        v: f64,
        lo: f64,
        hi: f64,
        what: &str,
    ) -> Result<(), ConfigError> {
        if v.is_finite() && v >= lo && v <= hi {
            Ok(())
        } else {
            Err(self.err(key, format!("= {v}: {what}")))
        }
    }
    pub fn finite3(&self, key: &str, v: [f64; 3]) -> Result<V3, ConfigError> {
        if v.iter().all(|x| x.is_finite()) {
            Ok(V3::from(v))
        } else {
            Err(self.err(key, format!("= {v:?}: all three components must be finite")))
        }
    }
    /// A finite non-zero vector, normalised.
    pub fn unit(&self, key: &str, v: [f64; 3]) -> Result<V3, ConfigError> {
        let x = self.finite3(key, v)?;
        if x.norm() == 0.0 {
            return Err(self.err(key, "must not be the zero vector"));
        }
        Ok(x.normalize())
    }
    /// Unit vector `v` (at `key`) perpendicular to unit vector `to` (`what`, for the message).
    pub fn perpendicular(&self, key: &str, v: V3, to: V3, what: &str) -> Result<(), ConfigError> {
        let dot = v.dot(&to);
        if dot.abs() > 1e-9 {
            return Err(self.err(
                key,
                format!("= {v:?}: must be perpendicular to {what} (dot product {dot:e})"),
            ));
        }
        Ok(())
    }
    /// A box `min`/`max` (at `{key}.min` and `{key}.max`) below each other on every axis.
    pub fn region(&self, key: &str, min: [f64; 3], max: [f64; 3]) -> Result<(V3, V3), ConfigError> {
        let (a, b) = (
            self.finite3(&format!("{key}.min"), min)?,
            self.finite3(&format!("{key}.max"), max)?,
        );
        if (0..3).any(|k| a[k] >= b[k]) {
            return Err(self.err(
                key,
                format!("min {min:?} must be below max {max:?} on every axis"),
            ));
        }
        Ok((a, b))
    }
    /// The named choice `s` at `key`; an unknown name is refused with the allowed ones.
    pub fn choice<T: Choice>(&self, key: &str, s: &str) -> Result<T, ConfigError> {
        T::parse(s).ok_or_else(|| {
            self.err(
                key,
                format!(
                    "unknown {} \"{s}\"; allowed: {}",
                    T::WHAT,
                    T::NAMES.join(", ")
                ),
            )
        })
    }
    /// The named choice at `key`, or `default` when the key is absent.
    pub fn choice_or<T: Choice>(
        &self,
        key: &str,
        s: Option<&str>,
        default: T,
    ) -> Result<T, ConfigError> {
        s.map_or(Ok(default), |s| self.choice(key, s))
    }
    /// The index of material `name`; an unknown name is refused with the defined ones.
    pub fn material(
        &self,
        key: &str,
        name: &str,
        index: &BTreeMap<String, u16>,
    ) -> Result<u16, ConfigError> {
        index.get(name).copied().ok_or_else(|| {
            let names: Vec<&str> = index.keys().map(|s| s.as_str()).collect();
            self.err(
                key,
                format!("unknown material \"{name}\"; defined: {}", names.join(", ")),
            )
        })
    }
}
