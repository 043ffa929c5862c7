//! A snapshot of the merged tables' schemas (runs, steps, lb_events: every column's name and
//! type, in order), so that a renamed, dropped or retyped column is noticed here rather than
//! by a user's analysis script. The experiment is fixed (one small packing on two ranks with
//! frequent balancing), so its parameter and metric columns are fixed too. A deliberate
//! change of the tables is recorded with `DEMBAL_UPDATE_SNAPSHOTS=1 cargo test --release
//! schema` and reviewed in the diff of tests/snapshots/table_schema.txt.

use dembal::results::tables::read_parquet;
use dembal::runner::{execute, spec, ExecOptions};
use std::fmt::Write as _;
use std::path::Path;

use crate::runner::setup;

const EXP: &str = r#"
name = "schema"
[scenes]
small = "scenes/small.toml"
[set]
"balance.ranks" = 2
"balance.scheme" = "frequent"
"balance.every" = 0.002
[[matrix]]
name = "one"
[matrix.axes]
"balance.partitioner" = ["rcb"]
"#;

/// `table.column: type`, one line per column of each merged table.
fn schema_text(dir: &Path) -> String {
    let mut text = String::new();
    for table in ["runs", "steps", "lb_events"] {
        let df = read_parquet(&dir.join(format!("{table}.parquet")))
            .unwrap_or_else(|e| panic!("{table}: {e}"));
        assert!(df.height() > 0, "{table}: no rows to speak of");
        for (name, dtype) in df.schema().iter() {
            writeln!(text, "{table}.{name}: {dtype}").unwrap();
        }
    }
    text
}

#[test]
fn merged_tables_keep_their_schema() {
    let (d, path) = setup(EXP, 40, 0.01);
    let mut exp = spec::load(&path, &[]).unwrap();
    exp.output = d.path().join("res");
    let plan = exp.plan().unwrap();
    let opts = ExecOptions {
        jobs: 1,
        threads: Some(1),
        fail_fast: false,
        quiet: true,
    };
    let out = execute(&exp, &plan, &opts).unwrap();
    assert_eq!(out.passed, 1, "{:?}", out.failed);
    let got = schema_text(&exp.output);
    let snap = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/snapshots/table_schema.txt");
    if std::env::var_os("DEMBAL_UPDATE_SNAPSHOTS").is_some() {
        std::fs::write(&snap, &got).unwrap();
        return;
    }
    let want = std::fs::read_to_string(&snap).unwrap_or_else(|e| {
        panic!(
            "{}: {e} (write it with DEMBAL_UPDATE_SNAPSHOTS=1)",
            snap.display()
        )
    });
    if want != got {
        let w: Vec<&str> = want.lines().collect();
        let g: Vec<&str> = got.lines().collect();
        let gone: Vec<&&str> = w.iter().filter(|l| !g.contains(l)).collect();
        let new: Vec<&&str> = g.iter().filter(|l| !w.contains(l)).collect();
        panic!(
            "the merged tables' schema changed (if on purpose: DEMBAL_UPDATE_SNAPSHOTS=1, and \
             say so in results/README.md)\n  gone or retyped: {gone:?}\n  new or retyped: {new:?}\n  \
             (same columns in another order: {})",
            gone.is_empty() && new.is_empty()
        );
    }
}
