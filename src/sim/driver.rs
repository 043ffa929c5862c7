//! The step loop of a run: steps the `Simulation` to the scene's end time, samples the time
//! series at `output.every`, writes VTU and grid frames at `output.vtu_every`, draws the rank
//! pictures asked for, shows progress, writes checkpoints (every `output.checkpoint_every`,
//! keeping the last two, and one on SIGUSR1, after which the run stops) and makes the
//! summary. A restart (`SimOptions::restart`) continues the loop from a checkpoint's step
//! with its sampled series, events and sums.

use super::checkpoint::{self, TraceState};
use super::{default_threads, SimError, SimOptions, SimOutcome, Simulation};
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

/// Runs a scene on `balance.ranks` virtual ranks (one rank: one subdomain, no ghosts), on
/// `opts.threads` threads (default: `default_threads(1)`).
pub fn run(scene: &Scene, opts: &SimOptions) -> Result<SimOutcome, SimError> {
    let threads = opts.threads.unwrap_or_else(|| default_threads(1));
    run_with(scene, opts, InProcess::new(scene.balance.ranks), threads)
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
    let restart = match &opts.restart {
        Some(p) => Some((p.clone(), checkpoint::load_for(p, scene, opts.force)?)),
        None => None,
    };
    let mut sim = match &restart {
        Some((_, ck)) => Simulation::from_checkpoint(scene, transport, threads, ck)?,
        None => Simulation::with_transport(scene, transport, threads)?,
    };
    let first = sim.dom.step + 1;
    // A checkpoint carries the particle steps of the run so far; this process's rate counts
    // only its own.
    let particle_steps_before = sim.ledger.particle_steps;
    let restarted_at = restart.as_ref().map(|(_, ck)| ck.header.step);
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
    // The per-cell grid shows the decomposition: on one rank only when asked for.
    let grid_on = opts.grid.unwrap_or(scene.output.grid) || scene.balance.ranks > 1;
    let mut grid_series = vtu
        .as_ref()
        .filter(|_| grid_on)
        .map(|_| GridSeries::new(out_dir, &scene.stem));
    let mut progress = Steps::new(&scene.name, total, opts.quiet || !root);
    let mut records = Vec::new();
    // Pictures of times before a restart were drawn by the interrupted run.
    pictures.retain(|&t| sim.dom.time < t - 0.5 * dt);
    let ck_dir = opts
        .checkpoint_dir
        .clone()
        .unwrap_or_else(|| Path::new(&scene.output.dir).to_path_buf());
    let ck_every = scene
        .output
        .checkpoint_every
        .map_or(0, |t| steps_in(t, dt).max(1));
    // The checkpoints of this run still kept (the one restarted from counts if it is here).
    let mut kept: Vec<std::path::PathBuf> = Vec::new();
    let mut saved_trace = None;
    if let Some((path, ck)) = restart {
        records = ck.body.records;
        saved_trace = ck.body.trace;
        if path.parent() == Some(ck_dir.as_path())
            && path == checkpoint::path_for(&ck_dir, &scene.stem, ck.header.step)
        {
            kept.push(path.clone());
        }
        if !opts.quiet && root {
            eprintln!(
                "restart: {} at step {} (t = {} s)",
                path.display(),
                ck.header.step,
                ck.header.time
            );
        }
    }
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
        Some(_) if restarted_at.is_some() => match saved_trace.take() {
            // A trace must cover the run from its start: the checkpoint's closed intervals
            // and its open one (restored with the domain) continue it.
            Some(t) => {
                let asked = opts.trace_every.map(|e| steps_in(e, dt).max(1));
                if asked.is_some_and(|a| a != t.every) {
                    return Err(SimError::Setup(format!(
                        "--trace-every: the checkpoint's trace has intervals of {} steps, \
                         not {}",
                        t.every,
                        asked.unwrap_or(0)
                    )));
                }
                saved_trace = Some(t);
                saved_trace.as_ref().map_or(0, |t| t.every)
            }
            None => {
                return Err(SimError::Setup(
                    "--trace with --restart: the checkpoint was written without a trace, and \
                     a trace must cover the run from its start"
                        .into(),
                ))
            }
        },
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
    let mut intervals = saved_trace.map(|t| t.intervals).unwrap_or_default();
    let hosted = sim.dom.ranks.len();
    let loop_start = Instant::now();
    for step in first..=total {
        // What reads the state after this step, decided before it: when nothing does, its
        // force pass does the next step's opening kick and drift too (`Domain::end_step`).
        // Under MPI the signal is read at sampling steps only, which read the state anyway.
        let sample = step % sample_every == 0 || step == total;
        let trace_end = trace_every > 0 && (step % trace_every == 0 || step == total);
        let frame = vtu_on && (step % vtu_every == 0 || step == total);
        let scheduled_ck = ck_every > 0 && step % ck_every == 0 && step < total;
        let picture = pictures
            .first()
            .is_some_and(|&t| step as f64 * dt >= t - 0.5 * dt);
        let signal = !sim.dom.distributed() && crate::util::signal::checkpoint_requested();
        let read =
            step == total || sample || trace_end || frame || scheduled_ck || picture || signal;
        sim.step_then(!read)?;
        if trace_end {
            intervals.extend(sim.dom.trace_close());
        }
        if sample {
            records.push(sim.record(start.elapsed().as_secs_f64()));
            progress.update(step, total, sim.dom.time, sim.dom.n_particles());
        }
        if frame {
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
        // SIGUSR1: under MPI every process must agree, so it is reduced, and only at
        // sampling steps (a collective per step would cost more than it saves).
        let stop = if sim.dom.distributed() {
            step % sample_every == 0 && {
                let flag = crate::util::signal::checkpoint_requested() as u8 as f64;
                sim.dom.transport.max(&vec![flag; hosted]) > 0.0
            }
        } else {
            // A request that came after this step drifted the next is taken at the next.
            crate::util::signal::checkpoint_requested() && !sim.dom.drifted()
        };
        if stop || scheduled_ck {
            let path = checkpoint::path_for(&ck_dir, &scene.stem, step);
            let t0 = Instant::now();
            let trace = (trace_every > 0).then(|| TraceState {
                every: trace_every,
                intervals: intervals.clone(),
            });
            let ck = sim.checkpoint(&records, trace);
            if root {
                let bytes = checkpoint::write(&path, &ck)?;
                if !opts.quiet {
                    let n = sim.dom.n_particles();
                    eprintln!(
                        "checkpoint: {} at step {step} ({bytes} bytes, {:.0} bytes per \
                         particle, {:.3} s)",
                        path.display(),
                        bytes as f64 / n.max(1) as f64,
                        t0.elapsed().as_secs_f64()
                    );
                }
            }
            kept.retain(|p| p != &path);
            kept.push(path.clone());
            while kept.len() > 2 {
                let old = kept.remove(0);
                if root {
                    let _ = std::fs::remove_file(&old);
                }
            }
            if stop {
                progress.finish();
                return Err(SimError::Interrupted { step, path });
            }
        }
    }
    progress.finish();
    let loop_wall = loop_start.elapsed().as_secs_f64();
    let wall = start.elapsed().as_secs_f64();
    let mut summary = sim.summary(wall, loop_wall, &records);
    summary.particle_steps_per_s =
        (sim.ledger.particle_steps - particle_steps_before) as f64 / wall.max(1e-12);
    summary.checkpoints = kept.iter().map(|p| p.display().to_string()).collect();
    summary.restarted_from_step = restarted_at;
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
                    cell_size: grid.size.into(),
                    periodic: sim.dom.decomp.periodic.map_or([false; 3], |p| p.axes),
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
