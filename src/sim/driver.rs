//! The step loop of a run: steps the `Simulation` to the scene's end time, samples the time
//! series at `output.every`, writes VTU and grid frames at `output.vtu_every`, draws the rank
//! pictures asked for, shows progress and makes the summary.

use super::{rank_threads, SimError, SimOptions, SimOutcome, Simulation};
use crate::config::Scene;
use crate::domain::{InProcess, Transport};
use crate::output::grid::GridSeries;
use crate::output::vtk::VtuSeries;
use crate::trace::{Header, Trace};
use crate::util::progress::Steps;
use crate::util::steps_in;
use std::path::Path;
use std::time::Instant;

/// The `--picture-at` times, sorted: each finite, at or after 0 and at most the end time (a
/// picture that would never be drawn is an error, not silence).
fn picture_times(times: &[f64], end_time: f64, dt: f64) -> Result<Vec<f64>, SimError> {
    for &t in times {
        if !t.is_finite() || t < 0.0 || t > end_time + 0.5 * dt {
            return Err(SimError::Setup(format!(
                "--picture-at {t}: must be a finite time in [0, end_time = {end_time}] s"
            )));
        }
    }
    let mut t = times.to_vec();
    t.sort_by(f64::total_cmp);
    Ok(t)
}

/// Creates `output.dir`; an error names the folder (an existing file there is the usual one).
fn output_dir(scene: &Scene) -> Result<(), SimError> {
    let dir = Path::new(&scene.output.dir);
    if dir.exists() && !dir.is_dir() {
        return Err(SimError::Setup(format!(
            "{}: key `output.dir` = {:?}: is an existing file, not a folder",
            scene.file, scene.output.dir
        )));
    }
    std::fs::create_dir_all(dir).map_err(|e| {
        SimError::Setup(format!(
            "{}: key `output.dir` = {:?}: cannot create the folder: {e}",
            scene.file, scene.output.dir
        ))
    })
}

/// Runs a scene on `balance.ranks` virtual ranks (one rank: one subdomain, no ghosts).
pub fn run(scene: &Scene, opts: &SimOptions) -> Result<SimOutcome, SimError> {
    run_with(
        scene,
        opts,
        InProcess::new(scene.balance.ranks),
        rank_threads(),
    )
}

/// Runs a scene on `transport` (its rank count must be `balance.ranks`). Every process of a
/// distributed transport calls this and gets the same outcome; only the process hosting rank
/// 0 writes files and shows progress.
pub fn run_with<T: Transport>(
    scene: &Scene,
    opts: &SimOptions,
    transport: T,
    threads: usize,
) -> Result<SimOutcome, SimError> {
    let start = Instant::now();
    let dt = scene.phys.dt;
    let total = steps_in(scene.end_time, dt);
    let root = transport.hosted().start == 0;
    let mut sim = Simulation::with_transport(scene, transport, threads)?;
    if let Some(m) = &opts.cost_model {
        sim.ledger.model = m.clone();
    }
    if opts.collect_samples {
        sim.ledger.collect_samples();
    }
    sim.ledger.window = opts
        .count_window
        .unwrap_or(super::DEFAULT_COUNT_WINDOW)
        .max(1);
    let sample_every = steps_in(scene.output.every, dt).max(1);
    let vtu_on = opts.vtu.unwrap_or(scene.output.vtu);
    let vtu_every = steps_in(scene.output.vtu_every, dt).max(1);
    // `--vtu` can turn frames on after the scene was checked: the output is checked again.
    if let Some(msg) = scene.resources.output_refusal(vtu_on) {
        return Err(SimError::Setup(format!("{}: {msg}", scene.file)));
    }
    let mut pictures = picture_times(&opts.rank_pictures, scene.end_time, dt)?;
    let out_dir = Path::new(&scene.output.dir);
    if (vtu_on || !pictures.is_empty()) && root {
        output_dir(scene)?;
    }
    let output_bytes = scene.resources.estimate.output_bytes(vtu_on);
    if root && !opts.quiet {
        eprintln!(
            "{}: {total} steps of {dt:e} s, {} particles at most; expected output {}{}",
            scene.name,
            scene.resources.estimate.particles,
            crate::config::scene::limits::bytes_text(output_bytes),
            if vtu_on {
                format!(
                    " ({} VTU frames in {})",
                    scene.resources.estimate.frames, scene.output.dir
                )
            } else {
                String::new()
            }
        );
        for w in &scene.warnings {
            eprintln!("warning: {}: {w}", scene.file);
        }
    }
    let mut vtu = if vtu_on && root {
        Some(VtuSeries::new(out_dir, &scene.stem).map_err(SimError::Io)?)
    } else {
        None
    };
    let mut grid_series = vtu.as_ref().map(|_| GridSeries::new(out_dir, &scene.stem));
    let mut progress = Steps::new(&scene.name, total, opts.quiet || !root);
    let mut records = Vec::new();
    let trace_every = match &opts.trace {
        Some(_) if scene.balance.weights.model == crate::balance::WeightModel::Cost => {
            return Err(SimError::Setup(
                "--trace records the work of one trajectory, which no weight changes: record \
                 it with balance.weight = \"linear\" and replay the cost weight on it"
                    .into(),
            ))
        }
        Some(_) if sim.dom.distributed() => {
            return Err(SimError::Setup(
                "--trace records in process only (run it without --transport mpi)".into(),
            ))
        }
        Some(_) => {
            let every = opts.trace_every.unwrap_or(sim.ledger.window as f64 * dt);
            if !(every.is_finite() && every > 0.0) {
                return Err(SimError::Setup(format!(
                    "--trace-every must be a positive number of seconds, not {every}"
                )));
            }
            sim.dom.trace_on();
            steps_in(every, dt).max(1)
        }
        None => 0,
    };
    let mut intervals = Vec::new();
    let loop_start = Instant::now();
    for step in 1..=total {
        sim.step()?;
        if trace_every > 0 && (step % trace_every == 0 || step == total) {
            intervals.extend(sim.dom.trace_close());
        }
        if step % sample_every == 0 || step == total {
            records.push(sim.record(start.elapsed().as_secs_f64()));
            progress.update(step, total, sim.dom.time, sim.dom.n_particles());
        }
        if vtu_on && (step % vtu_every == 0 || step == total) {
            sim.write_frame(vtu.as_mut(), grid_series.as_mut())
                .map_err(SimError::Io)?;
        }
        while pictures
            .first()
            .is_some_and(|&t| sim.dom.time >= t - 0.5 * dt)
        {
            let t = pictures.remove(0);
            let path = out_dir.join(format!("{}_ranks_{t}s.png", scene.stem));
            sim.rank_picture(&path, root).map_err(SimError::Io)?;
        }
    }
    progress.finish();
    let loop_wall = loop_start.elapsed().as_secs_f64();
    let wall = start.elapsed().as_secs_f64();
    let mut summary = sim.summary(wall, loop_wall, &records);
    summary.output_bytes_expected = output_bytes;
    let trace = match &opts.trace {
        Some(path) if root => {
            let grid = &sim.dom.decomp.grid;
            let t = Trace {
                header: Header {
                    scene: scene.name.clone(),
                    scene_doc: crate::util::text::canonical_json(&scene.doc),
                    code_version: env!("CARGO_PKG_VERSION").to_string(),
                    dt,
                    every: trace_every,
                    dims: grid.dims,
                    origin: [grid.origin.x, grid.origin.y, grid.origin.z],
                    cell_size: grid.size,
                    steps: total,
                },
                intervals,
            };
            let n = t.intervals.len();
            let cell_samples = t.intervals.iter().map(|i| i.cells.len() as u64).sum();
            let bytes = crate::trace::file::write(path, &t).map_err(SimError::Io)?;
            Some((bytes, n, cell_samples))
        }
        _ => None,
    };
    Ok(SimOutcome {
        summary,
        steps: records,
        lb_events: sim.lb_events,
        trace,
        samples: std::mem::take(&mut sim.ledger.samples),
    })
}
