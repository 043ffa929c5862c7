//! Text of numbers and tables, shared by the report, its figures and the speed-against-error
//! section: one number formatter ([`number`], its precision chosen by [`Digits`]), one markdown
//! table writer ([`markdown_table`]) and the file-name form of a value ([`slug`]). No polars
//! here: [`super::frame`] turns frame cells into text with these.

use std::fmt::Write as _;

/// How many digits [`number`] writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Digits {
    /// `n` significant digits, trailing zeros kept so a table column reads evenly (1.000,
    /// 0.02500); scientific notation outside [1e-3, 1e5) (1.234e5).
    Significant(usize),
    /// At most `n` significant digits, trailing zeros dropped: tick and category labels
    /// (0.25, 1e-4, 500).
    Short(usize),
    /// `n` digits after the point (percentages, ratios).
    Decimals(usize),
    /// As many digits as the value needs to read back exactly: parameter values, which name a
    /// configuration (0.2, 0.0005, 10).
    Exact,
}

/// A number as text. Non-finite values read as Rust writes them (NaN, inf).
pub fn number(v: f64, digits: Digits) -> String {
    match digits {
        Digits::Significant(n) => significant(v, n),
        Digits::Short(n) => trim_zeros(&significant(v, n)),
        Digits::Decimals(n) => format!("{v:.n$}"),
        Digits::Exact => format!("{v}"),
    }
}

fn significant(v: f64, n: usize) -> String {
    if !v.is_finite() {
        return v.to_string();
    }
    if v == 0.0 {
        return "0".into();
    }
    let n = n.max(1) as i32;
    let mag = v.abs().log10().floor() as i32;
    if (-3..5).contains(&mag) {
        let decimals = (n - 1 - mag).max(0) as usize;
        format!("{v:.decimals$}")
    } else {
        let decimals = (n - 1) as usize;
        format!("{v:.decimals$e}")
    }
}

/// Drops the trailing zeros of the mantissa (and a bare point): 0.2500 -> 0.25, 1.0e5 -> 1e5.
fn trim_zeros(s: &str) -> String {
    let (mantissa, exponent) = s.split_at(s.find('e').unwrap_or(s.len()));
    let mantissa = if mantissa.contains('.') {
        mantissa.trim_end_matches('0').trim_end_matches('.')
    } else {
        mantissa
    };
    format!("{mantissa}{exponent}")
}

/// A fraction as a percentage with `decimals` digits after the point: 0.0412 -> "4.12 %".
pub fn percent(fraction: f64, decimals: usize) -> String {
    format!("{} %", number(100.0 * fraction, Digits::Decimals(decimals)))
}

/// A file-name-safe version of a value: ASCII letters, digits and points kept, runs of
/// anything else one `-`, none at either end.
pub fn slug(s: &str) -> String {
    let mut out: String = s
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '.' {
                c
            } else {
                '-'
            }
        })
        .collect();
    while out.contains("--") {
        out = out.replace("--", "-");
    }
    out.trim_matches('-').to_string()
}

/// A markdown table, columns padded to their widest cell (at least 3) so the text lines up.
pub fn markdown_table(head: &[String], rows: &[Vec<String>]) -> String {
    let widths: Vec<usize> = (0..head.len())
        .map(|j| {
            rows.iter()
                .filter_map(|r| r.get(j))
                .chain(std::iter::once(&head[j]))
                .map(|c| c.chars().count())
                .max()
                .unwrap_or(3)
                .max(3)
        })
        .collect();
    let mut s = String::new();
    let line = |cells: &[String], s: &mut String| {
        s.push('|');
        for (c, w) in cells.iter().zip(&widths) {
            let _ = write!(s, " {c:<w$} |");
        }
        s.push('\n');
    };
    line(head, &mut s);
    s.push('|');
    for w in &widths {
        let _ = write!(s, "{}|", "-".repeat(w + 2));
    }
    s.push('\n');
    for r in rows {
        line(r, &mut s);
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn significant_digits_keep_their_zeros() {
        assert_eq!(number(0.1, Digits::Significant(4)), "0.1000");
        assert_eq!(number(12345.6, Digits::Significant(4)), "12346");
        assert_eq!(number(123456.0, Digits::Significant(4)), "1.235e5");
        assert_eq!(number(0.0001234, Digits::Significant(4)), "1.234e-4");
        assert_eq!(number(0.0, Digits::Significant(4)), "0");
        assert_eq!(number(f64::NAN, Digits::Significant(4)), "NaN");
    }

    #[test]
    fn short_numbers_drop_trailing_zeros() {
        assert_eq!(number(0.30000000000000004, Digits::Short(5)), "0.3");
        assert_eq!(number(1e-4, Digits::Short(5)), "1e-4");
        assert_eq!(number(2.5e5, Digits::Short(5)), "2.5e5");
        assert_eq!(number(500.0, Digits::Short(5)), "500");
        assert_eq!(number(1.0005, Digits::Short(5)), "1.0005");
    }

    #[test]
    fn exact_decimals_and_percent() {
        assert_eq!(number(0.0005, Digits::Exact), "0.0005");
        assert_eq!(number(10.0, Digits::Exact), "10");
        assert_eq!(number(2.0, Digits::Decimals(3)), "2.000");
        assert_eq!(percent(0.0412, 2), "4.12 %");
        assert_eq!(percent(0.05, 0), "5 %");
    }

    #[test]
    fn slugs_and_tables() {
        assert_eq!(slug("sfc hilbert/2"), "sfc-hilbert-2");
        let t = markdown_table(
            &["a".into(), "long name".into()],
            &[vec!["x".into(), "1".into()]],
        );
        assert_eq!(
            t,
            "| a   | long name |\n|-----|-----------|\n| x   | 1         |\n"
        );
    }
}
