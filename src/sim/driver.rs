//! The step loop of a run: steps the `Simulation` to the scene's end time, samples the time
//! series at `output.every`, writes VTU and grid frames at `output.vtu_every`, draws the rank
//! pictures asked for, shows progress and makes the summary.

use super::{rank_threads, SimError, SimOptions, SimOutcome, Simulation};
use crate::config::Scene;
use crate::domain::{InProcess, Transport};
use crate::output::grid::GridSeries;
use crate::output::vtk::VtuSeries;
use crate::util::progress::Steps;
use crate::util::steps_in;
use std::path::Path;
use std::time::Instant;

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
    let sample_every = steps_in(scene.output.every, dt).max(1);
    let vtu_on = opts.vtu.unwrap_or(scene.output.vtu);
    let vtu_every = steps_in(scene.output.vtu_every, dt).max(1);
    let mut vtu = if vtu_on && root {
        Some(VtuSeries::new(Path::new(&scene.output.dir), &scene.name).map_err(SimError::Io)?)
    } else {
        None
    };
    let mut grid_series = vtu
        .as_ref()
        .map(|_| GridSeries::new(Path::new(&scene.output.dir), &scene.name));
    let mut progress = Steps::new(&scene.name, total, opts.quiet || !root);
    let mut records = Vec::new();
    let mut pictures = opts.rank_pictures.clone();
    pictures.sort_by(f64::total_cmp);
    let loop_start = Instant::now();
    for step in 1..=total {
        sim.step()?;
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
            let path = Path::new(&scene.output.dir).join(format!("{}_ranks_{t}s.png", scene.name));
            sim.rank_picture(&path, root).map_err(SimError::Io)?;
        }
    }
    progress.finish();
    let loop_wall = loop_start.elapsed().as_secs_f64();
    let wall = start.elapsed().as_secs_f64();
    let summary = sim.summary(wall, loop_wall, &records);
    Ok(SimOutcome {
        summary,
        steps: records,
        lb_events: sim.lb_events,
    })
}
