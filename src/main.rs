//! The dembal command line. Subcommands: `sim` (run one scene), `run` (an experiment matrix),
//! `report` (an experiment's tables), `validate` (the physics verification suite). Errors go to
//! stderr with the exit code set; results go to stdout.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use std::path::PathBuf;

#[derive(Parser)]
#[command(
    name = "dembal",
    version,
    about = "Load-balancing laboratory for parallel DEM simulations"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run one scene file.
    Sim {
        scene: PathBuf,
        /// Override a key of the scene file: dotted path, TOML value (e.g. end_time=0.01).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Print one JSON summary object on stdout.
        #[arg(long)]
        json: bool,
        /// No progress output.
        #[arg(long, short)]
        quiet: bool,
        /// Write VTU frames (overrides output.vtu).
        #[arg(long)]
        vtu: bool,
    },
    /// Run an experiment matrix: every unfinished run, results under results/<name>/.
    Run {
        experiment: PathBuf,
        /// Override a key of the experiment file: dotted path, TOML value (e.g.
        /// `matrix.0.axes.balance.ranks=[2]`, `repeats=3`; a scene key of every run:
        /// `set.end_time=0.01`).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// List the runs and their ids (and which finished) without running anything.
        #[arg(long)]
        dry_run: bool,
        /// Runs at once (threads; each run is single-threaded).
        #[arg(long, short, default_value_t = 1)]
        jobs: usize,
        /// Stop starting runs after the first failure.
        #[arg(long)]
        fail_fast: bool,
        /// Results folder (default: the experiment's `output`, else results/<name>).
        #[arg(long)]
        output: Option<PathBuf>,
        /// No progress output (failures and the summary are still printed).
        #[arg(long, short)]
        quiet: bool,
    },
    /// Merge an experiment's parts and print its report (also written to DIR/report.md).
    Report {
        /// The results folder (results/<name>), or the experiment file.
        dir: PathBuf,
    },
    /// Run the physics verification suite and print its table.
    Validate {
        /// Print the results as JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
}

fn main() {
    let cli = Cli::parse();
    if let Err(e) = run(cli) {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.cmd {
        Cmd::Sim {
            scene,
            set,
            json,
            quiet,
            vtu,
        } => {
            let sc = dembal::config::load_scene(&scene, &set)?;
            let opts = dembal::sim::SimOptions {
                quiet,
                vtu: vtu.then_some(true),
            };
            let out = dembal::sim::run(&sc, &opts)
                .with_context(|| format!("running {}", scene.display()))?;
            if json {
                println!("{}", serde_json::to_string_pretty(&out.summary)?);
            } else {
                let s = &out.summary;
                println!(
                    "{}: {} particles, {} steps in {:.2} s ({:.3e} particle-steps/s), digest {}",
                    s.scene, s.particles, s.steps, s.wall_s, s.particle_steps_per_s, s.state_digest
                );
                println!(
                    "  {} virtual rank(s), {}: modelled parallel time {:.3} s ({}), {} rebalance(s) costing {:.3} s, imbalance mean {:.3} max {:.3}",
                    s.ranks, s.partitioner, s.modelled_parallel_s, s.modelled_parallel_note, s.lb_count, s.lb_time_s, s.imbalance_mean, s.imbalance_max
                );
                for (k, v) in &s.metrics {
                    println!("  {k} = {v:.6}");
                }
            }
            Ok(())
        }
        Cmd::Run {
            experiment,
            set,
            dry_run,
            jobs,
            fail_fast,
            output,
            quiet,
        } => {
            let mut exp = dembal::runner::load(&experiment, &set)?;
            if let Some(o) = output {
                exp.output = o;
            }
            let plan = exp.plan()?;
            if dry_run {
                print!("{}", dembal::runner::listing(&exp, &plan));
                return Ok(());
            }
            let opts = dembal::runner::ExecOptions {
                jobs: jobs.max(1),
                fail_fast,
                quiet,
            };
            let out = dembal::runner::execute(&exp, &plan, &opts)?;
            println!(
                "{}: {} runs: {} finished before, {} passed, {} failed{} in {:.1} s; tables: {} runs, {} steps, {} lb_events rows in {}",
                exp.name,
                out.planned,
                out.skipped,
                out.passed,
                out.failed.len(),
                if out.not_run > 0 { format!(", {} not started (--fail-fast)", out.not_run) } else { String::new() },
                out.wall_s,
                out.merged.runs,
                out.merged.steps,
                out.merged.lb_events,
                exp.output.display()
            );
            for f in &out.failed {
                println!("  FAILED {} [{}]: {}", f.id, f.label, f.error);
            }
            anyhow::ensure!(
                out.all_passed(),
                "{} of {} runs failed (recorded in {}/failed/, retried next time)",
                out.failed.len() + out.not_run,
                out.planned,
                exp.output.display()
            );
            Ok(())
        }
        Cmd::Report { dir } => {
            // An experiment file stands for its results folder.
            let dir = if dir.is_file() {
                dembal::runner::load(&dir, &[])?.output
            } else {
                dir
            };
            print!("{}", dembal::results::report::report(&dir)?);
            Ok(())
        }
        Cmd::Validate { json } => {
            let rows = dembal::validate::run_all();
            if json {
                println!("{}", serde_json::to_string_pretty(&rows)?);
            } else {
                print!("{}", dembal::validate::table(&rows));
            }
            let failed = rows.iter().filter(|r| !r.pass).count();
            anyhow::ensure!(
                failed == 0,
                "{failed} of {} verification cases failed",
                rows.len()
            );
            Ok(())
        }
    }
}
