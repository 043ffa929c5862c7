//! The verification suite (`dembal validate`, also run by `cargo test`): analytic checks of
//! the contact law, the integrator and the rolling models. Placeholder, filled below.
use serde::Serialize;

#[derive(Clone, Debug, Serialize)]
pub struct Row {
    pub case: String,
    pub expected: f64,
    pub measured: f64,
    pub tolerance: f64,
    pub pass: bool,
}

pub fn run_all() -> Vec<Row> {
    Vec::new()
}

pub fn table(rows: &[Row]) -> String {
    let mut s = format!("{:<48} {:>14} {:>14} {:>10} {:>5}\n", "case", "expected", "measured", "tolerance", "pass");
    for r in rows {
        s += &format!("{:<48} {:>14.6e} {:>14.6e} {:>10.1e} {:>5}\n", r.case, r.expected, r.measured, r.tolerance, if r.pass { "yes" } else { "NO" });
    }
    s
}
