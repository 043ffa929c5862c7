//! The Parquet tables read back by Python (pyarrow): the files are standard Parquet that the
//! analysis notebooks can open. Skipped with a notice when pyarrow is missing, unless `CI` is
//! set (the CI script installs pyarrow and polars from PyPI).

use crate::runner::setup;
use dembal::runner::{execute, spec, ExecOptions};
use std::process::Command;

#[test]
fn python_reads_the_three_tables() {
    let has_pyarrow = Command::new("python3")
        .args(["-c", "import pyarrow"])
        .output()
        .map(|o| o.status.success())
        .unwrap_or(false);
    if !has_pyarrow {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI is set but python3 cannot import pyarrow (pip install pyarrow polars)"
        );
        eprintln!("notice: python3 cannot import pyarrow; skipping python_reads_the_three_tables (pip install pyarrow)");
        return;
    }
    let exp_text = "name = \"py\"\n[scenes]\nsmall = \"scenes/small.toml\"\n[[matrix]]\n[matrix.axes]\n\"neighbour.skin\" = [0.0002, 0.0004]\n";
    let (d, path) = setup(exp_text, 20, 0.01);
    let mut exp = spec::load(&path, &[]).unwrap();
    exp.output = d.path().join("res");
    let plan = exp.plan().unwrap();
    let out = execute(
        &exp,
        &plan,
        &ExecOptions {
            jobs: 1,
            threads: None,
            fail_fast: false,
            quiet: true,
        },
    )
    .unwrap();
    assert!(out.all_passed());
    let script = r#"
import sys, pyarrow.parquet as pq
d = sys.argv[1]
runs = pq.read_table(d + "/runs.parquet")
steps = pq.read_table(d + "/steps.parquet")
lb = pq.read_table(d + "/lb_events.parquet")
for c in ["run_id", "case", "neighbour_skin", "wall_s", "git_commit", "host", "cpu", "started_utc"]:
    assert c in runs.column_names, (c, runs.column_names)
assert runs.num_rows == 2, runs.num_rows
assert sorted(set(steps.column("run_id").to_pylist())) == sorted(runs.column("run_id").to_pylist())
assert "time" in steps.column_names and "kinetic_energy" in steps.column_names
assert lb.num_rows == 0 and "imbalance_before" in lb.column_names
assert str(runs.schema.field("neighbour_skin").type) == "double"
print(runs.num_rows, steps.num_rows, lb.num_rows)
"#;
    let o = Command::new("python3")
        .arg("-c")
        .arg(script)
        .arg(&exp.output)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "python failed:\n{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    let counts: Vec<usize> = String::from_utf8_lossy(&o.stdout)
        .split_whitespace()
        .map(|s| s.parse().unwrap())
        .collect();
    assert_eq!(
        counts,
        vec![out.merged.runs, out.merged.steps, out.merged.lb_events]
    );
}
