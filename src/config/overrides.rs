//! `--set key=value`: dotted keys into a TOML document, applied before deserializing so that an
//! override is validated exactly like the file it overrides.

use super::ConfigError;

/// Parses `a.b.c=value`; the value is read as TOML (number, bool, array, inline table, quoted
/// string) and taken as a bare string when it is none of those.
pub fn parse(arg: &str) -> Result<(String, toml::Value), String> {
    let (k, v) = arg
        .split_once('=')
        .ok_or_else(|| format!("--set {arg:?}: expected key=value"))?;
    let k = k.trim();
    if k.is_empty() {
        return Err(format!("--set {arg:?}: empty key"));
    }
    let v = v.trim();
    let value = match toml::from_str::<toml::Table>(&format!("v = {v}")) {
        Ok(mut t) => t.remove("v").expect("parsed key"),
        Err(_) => toml::Value::String(v.to_string()),
    };
    Ok((k.to_string(), value))
}

/// Sets `key` (dotted; numeric segments index arrays) in `doc`, creating missing tables.
pub fn apply(
    file: &str,
    doc: &mut toml::Value,
    key: &str,
    value: toml::Value,
) -> Result<(), ConfigError> {
    let err = |m: String| ConfigError::new(file, key, m);
    let parts: Vec<&str> = key.split('.').collect();
    let mut cur = doc;
    for (n, part) in parts.iter().enumerate() {
        let last = n + 1 == parts.len();
        cur = match cur {
            toml::Value::Table(t) => {
                if last {
                    t.insert(part.to_string(), value);
                    return Ok(());
                }
                t.entry(part.to_string())
                    .or_insert_with(|| toml::Value::Table(Default::default()))
            }
            toml::Value::Array(a) => {
                let i: usize = part
                    .parse()
                    .map_err(|_| err(format!("`{part}` indexes an array; use a number")))?;
                let len = a.len();
                let slot = a
                    .get_mut(i)
                    .ok_or_else(|| err(format!("index {i} out of range (array has {len})")))?;
                if last {
                    *slot = value;
                    return Ok(());
                }
                slot
            }
            _ => return Err(err(format!("`{}` is not a table", parts[..n].join(".")))),
        };
    }
    Ok(())
}

/// Applies a list of `key=value` strings.
pub fn apply_all(file: &str, doc: &mut toml::Value, sets: &[String]) -> Result<(), ConfigError> {
    for s in sets {
        let (k, v) = parse(s).map_err(|m| ConfigError::new(file, "", m))?;
        apply(file, doc, &k, v)?;
    }
    Ok(())
}
