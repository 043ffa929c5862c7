//! The experiment runner: reads experiment files (`spec`), gives every run an id (`identity`),
//! executes the runs with resume and progress (`exec`, with `util::progress`) and hands the records to
//! `results` for the tables; `calibrate` fits the cost model (`dembal calibrate`). It knows
//! specs and files, never physics: a scene key is a dotted path that `config` validates, and a
//! run is one call of `sim::run`, or of `replay::replay` for a scene that names a trace
//! (`traced`), or its own MPI job of `dembal run-one` (`launch`, `--transport mpi`).

pub mod calibrate;
pub mod exec;
pub mod identity;
pub mod launch;
pub mod slurm;
pub mod spec;
pub mod traced;

pub use exec::{
    execute, execute_with, run_planned, run_planned_on, ExecOptions, ExecOutcome, Interrupted,
    SingleOutcome,
};
pub use launch::{Launch, Launcher};
pub use spec::{load, Experiment, Plan, RunSpec};

use std::fmt::Write as _;

/// The `--dry-run` listing: one line per run (id, state, matrix, parameters).
pub fn listing(exp: &Experiment, plan: &Plan) -> String {
    let mut s = String::new();
    let mut done = 0;
    for r in &plan.runs {
        let finished = crate::results::tables::part_finished(&exp.output, &r.id);
        let failed = exp
            .output
            .join("failed")
            .join(format!("{}.json", r.id))
            .is_file();
        done += usize::from(finished);
        let state = if finished {
            "done"
        } else if failed {
            "failed"
        } else {
            "todo"
        };
        let _ = writeln!(
            s,
            "{}  {state:<6}  matrix {}  {}",
            r.id,
            r.matrix,
            r.label()
        );
    }
    let _ = writeln!(
        s,
        "{}: {} runs ({} finished, {} to do){} -> {}",
        exp.name,
        plan.runs.len(),
        done,
        plan.runs.len() - done,
        if plan.duplicates > 0 {
            format!(", {} duplicate combination(s) dropped", plan.duplicates)
        } else {
            String::new()
        },
        exp.output.display()
    );
    s
}
