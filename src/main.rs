//! The dembal command line. Subcommands: `sim` (run one scene), `validate` (the physics
//! verification suite). Errors go to stderr with the exit code set; results go to stdout.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use std::path::PathBuf;

#[derive(Parser)]
#[command(name = "dembal", version, about = "Load-balancing laboratory for parallel DEM simulations")]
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
        Cmd::Sim { scene, set, json, quiet, vtu } => {
            let sc = dembal::config::load_scene(&scene, &set)?;
            let opts = dembal::sim::SimOptions { quiet, vtu: vtu.then_some(true) };
            let out = dembal::sim::run(&sc, &opts).with_context(|| format!("running {}", scene.display()))?;
            if json {
                println!("{}", serde_json::to_string_pretty(&out.summary)?);
            } else {
                let s = &out.summary;
                println!(
                    "{}: {} particles, {} steps in {:.2} s ({:.3e} particle-steps/s), digest {}",
                    s.scene, s.particles, s.steps, s.wall_s, s.particle_steps_per_s, s.state_digest
                );
                for (k, v) in &s.metrics {
                    println!("  {k} = {v:.6}");
                }
            }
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
            anyhow::ensure!(failed == 0, "{failed} of {} verification cases failed", rows.len());
            Ok(())
        }
    }
}
