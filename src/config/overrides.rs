//! `--set key=value`: dotted keys into a TOML document, applied before deserializing so that an
//! override is validated exactly like the file it overrides.
//!
//! The key follows TOML's own key syntax, so any key a file can hold can be addressed: bare
//! segments (`A-Za-z0-9_-`), basic `"..."` and literal `'...'` quoted segments (a quoted
//! segment may hold dots: `matrix.0.axes."balance.ranks"`), separated by dots with optional
//! blanks around them. Beyond TOML, a segment can index an array, as `.0` or as `[0]` (the
//! form error messages name keys in: `particles[1].radius`).

use super::ConfigError;

/// One segment of a `--set` key.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Segment {
    /// A table key (bare or quoted); a bare number also indexes an array.
    Key(String),
    /// `[n]`: an array index only.
    Index(usize),
}

impl Segment {
    /// The segment as a key of a dotted path (an index as its number).
    pub fn text(&self) -> String {
        match self {
            Segment::Key(k) => k.clone(),
            Segment::Index(i) => i.to_string(),
        }
    }
}

/// The segments of a dotted key in TOML syntax (see the module doc); the error says what is
/// wrong and where.
pub fn parse_key(key: &str) -> Result<Vec<Segment>, String> {
    let chars: Vec<char> = key.chars().collect();
    let mut out = Vec::new();
    let mut i = 0;
    let skip_blanks = |i: &mut usize| {
        while *i < chars.len() && (chars[*i] == ' ' || chars[*i] == '\t') {
            *i += 1;
        }
    };
    // After a segment: a dot, a `[`, or the end.
    let mut expect_segment = true;
    loop {
        skip_blanks(&mut i);
        if i >= chars.len() {
            if expect_segment {
                return Err(if out.is_empty() {
                    "empty key".to_string()
                } else {
                    format!("key {key:?} ends with a dot")
                });
            }
            return Ok(out);
        }
        let c = chars[i];
        if !expect_segment {
            match c {
                '.' => {
                    i += 1;
                    expect_segment = true;
                    continue;
                }
                '[' => {}
                _ => {
                    return Err(format!(
                    "key {key:?}: unexpected {c:?} at character {} (segments are joined by dots)",
                    i + 1
                ))
                }
            }
        }
        match c {
            '[' => {
                let close = chars[i..]
                    .iter()
                    .position(|&c| c == ']')
                    .ok_or_else(|| format!("key {key:?}: `[` without `]`"))?;
                let inner: String = chars[i + 1..i + close].iter().collect();
                let n = inner.trim().parse::<usize>().map_err(|_| {
                    format!("key {key:?}: [{inner}] is not an array index (a whole number)")
                })?;
                if out.is_empty() {
                    return Err(format!("key {key:?}: an index needs an array before it"));
                }
                out.push(Segment::Index(n));
                i += close + 1;
                expect_segment = false;
            }
            '"' | '\'' => {
                let (text, next) = quoted(&chars, i)
                    .ok_or_else(|| format!("key {key:?}: unterminated or bad quoted segment"))?;
                out.push(Segment::Key(text));
                i = next;
                expect_segment = false;
            }
            c if is_bare(c) => {
                let start = i;
                while i < chars.len() && is_bare(chars[i]) {
                    i += 1;
                }
                out.push(Segment::Key(chars[start..i].iter().collect()));
                expect_segment = false;
            }
            '.' => {
                return Err(format!(
                    "key {key:?}: empty segment (two dots, or a leading dot)"
                ))
            }
            c => {
                return Err(format!(
                "key {key:?}: {c:?} cannot be in a bare key (use A-Za-z0-9_- or quote the segment)"
            ))
            }
        }
    }
}

fn is_bare(c: char) -> bool {
    c.is_ascii_alphanumeric() || c == '_' || c == '-'
}

/// A quoted segment starting at `chars[at]` (a `"` or `'`), read by TOML's own rules (escapes in
/// basic strings): its text and the index after the closing quote.
fn quoted(chars: &[char], at: usize) -> Option<(String, usize)> {
    let q = chars[at];
    let mut j = at + 1;
    while j < chars.len() {
        if chars[j] == '\\' && q == '"' {
            j += 2;
            continue;
        }
        if chars[j] == q {
            let lit: String = chars[at..=j].iter().collect();
            let mut t: toml::Table = toml::from_str(&format!("v = {lit}")).ok()?;
            let text = t.remove("v")?.as_str()?.to_string();
            return Some((text, j + 1));
        }
        j += 1;
    }
    None
}

/// Parses `a.b.c=value`; the value is read as TOML (number, bool, array, inline table, quoted
/// string) and taken as a bare string when it is none of those. The `=` that ends the key is the
/// first one outside a quoted segment. A value holding a line break is refused: TOML would read
/// what follows as further keys, which a `--set` does not mean.
pub fn parse(arg: &str) -> Result<(String, toml::Value), String> {
    let eq = key_end(arg).ok_or_else(|| format!("--set {arg:?}: expected key=value"))?;
    let (k, v) = (&arg[..eq], &arg[eq + 1..]);
    let k = k.trim();
    if k.is_empty() {
        return Err(format!("--set {arg:?}: empty key"));
    }
    parse_key(k).map_err(|e| format!("--set {arg:?}: {e}"))?;
    let v = v.trim();
    if v.contains(['\n', '\r']) {
        return Err(format!(
            "--set {arg:?}: the value holds a line break; give one value per --set"
        ));
    }
    let value = match toml::from_str::<toml::Table>(&format!("v = {v}")) {
        Ok(mut t) if t.len() == 1 => t.remove("v").expect("parsed key"),
        _ => toml::Value::String(v.to_string()),
    };
    Ok((k.to_string(), value))
}

/// The byte index of the `=` that ends the key of `arg`: the first outside quotes.
fn key_end(arg: &str) -> Option<usize> {
    let mut quote: Option<char> = None;
    let mut escaped = false;
    for (i, c) in arg.char_indices() {
        match quote {
            Some(q) => {
                if escaped {
                    escaped = false;
                } else if c == '\\' && q == '"' {
                    escaped = true;
                } else if c == q {
                    quote = None;
                }
            }
            None => match c {
                '"' | '\'' => quote = Some(c),
                '=' => return Some(i),
                _ => {}
            },
        }
    }
    None
}

/// Sets `key` (TOML key syntax, see the module doc) in `doc`, creating missing tables.
pub fn apply(
    file: &str,
    doc: &mut toml::Value,
    key: &str,
    value: toml::Value,
) -> Result<(), ConfigError> {
    let parts = parse_key(key).map_err(|m| ConfigError::new(file, key, m))?;
    apply_path(file, doc, key, &parts, value)
}

/// Sets the value at `parts` (the segments of `key`, which names it in errors) in `doc`.
pub fn apply_path(
    file: &str,
    doc: &mut toml::Value,
    key: &str,
    parts: &[Segment],
    value: toml::Value,
) -> Result<(), ConfigError> {
    let err = |m: String| ConfigError::new(file, key, m);
    let path = |n: usize| {
        parts[..n]
            .iter()
            .map(Segment::text)
            .collect::<Vec<_>>()
            .join(".")
    };
    let mut cur = doc;
    let mut value = Some(value);
    for (n, part) in parts.iter().enumerate() {
        let last = n + 1 == parts.len();
        cur = match (cur, part) {
            (toml::Value::Table(t), Segment::Key(k)) => {
                if last {
                    t.insert(k.clone(), value.take().expect("set once"));
                    return Ok(());
                }
                t.entry(k.clone())
                    .or_insert_with(|| toml::Value::Table(Default::default()))
            }
            (toml::Value::Table(_), Segment::Index(i)) => {
                return Err(err(format!(
                    "`{}` is a table, not an array: [{i}] cannot index it",
                    path(n)
                )))
            }
            (toml::Value::Array(a), part) => {
                let i: usize = match part {
                    Segment::Index(i) => *i,
                    Segment::Key(k) => k
                        .parse()
                        .map_err(|_| err(format!("`{k}` indexes an array; use a number")))?,
                };
                let len = a.len();
                let slot = a
                    .get_mut(i)
                    .ok_or_else(|| err(format!("index {i} out of range (array has {len})")))?;
                if last {
                    *slot = value.take().expect("set once");
                    return Ok(());
                }
                slot
            }
            _ => return Err(err(format!("`{}` is not a table", path(n)))),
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

#[cfg(test)]
mod tests {
    use super::{parse, parse_key, Segment};

    fn keys(k: &str) -> Vec<String> {
        parse_key(k).unwrap().iter().map(Segment::text).collect()
    }

    #[test]
    fn keys_follow_toml_key_syntax() {
        assert_eq!(keys("a.b.c"), ["a", "b", "c"]);
        assert_eq!(keys("a . b"), ["a", "b"]);
        assert_eq!(
            keys("matrix.0.axes.\"balance.ranks\""),
            ["matrix", "0", "axes", "balance.ranks"]
        );
        assert_eq!(keys("x.'a.b'.c"), ["x", "a.b", "c"]);
        assert_eq!(keys("particles[1].radius"), ["particles", "1", "radius"]);
        assert_eq!(keys("m[0][2]"), ["m", "0", "2"]);
        assert_eq!(keys("\"a\\\"b\""), ["a\"b"]);
        for bad in [
            "", "a..b", ".a", "a.", "a b", "\"a", "[0]", "a[x]", "a[1", "a/b",
        ] {
            assert!(parse_key(bad).is_err(), "{bad:?} accepted");
        }
    }

    #[test]
    fn the_key_ends_at_the_first_equals_sign_outside_quotes() {
        let (k, v) = parse("a.\"x=y\"=3").unwrap();
        assert_eq!((k.as_str(), v), ("a.\"x=y\"", toml::Value::Integer(3)));
        let (_, v) = parse("name=a=b").unwrap();
        assert_eq!(v, toml::Value::String("a=b".into()));
    }

    #[test]
    fn a_value_with_a_line_break_is_refused() {
        let e = parse("end_time=1\nseed = 3").unwrap_err();
        assert!(e.contains("line break"), "{e}");
    }
}
