//! The small presets of the drum, the silo and the V-blender (experiments/scenes/*-small.toml)
//! through the decomposition: every partitioner x every scheme on several virtual ranks, each
//! compared with one rank (ARCHITECTURE.md invariant 1) at a checkpoint every 250 steps, with the
//! drum's mantle and caps and the V-blender's vessel rotating and the silo's stopper removed
//! mid-run; the runs take 1, 2 or 3 threads in turn. The presets are the files a user runs, shrunk only in particle count, filling
//! region and time (the `--set` overrides below) so the 63 runs take seconds, not hours.

use dembal::config::scene::load_scene;
use dembal::sim::Simulation;
use std::path::PathBuf;

use crate::scenes::{assert_same_state, balance_sets};

const CHECK_EVERY: u64 = 250;

pub(crate) fn preset(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("experiments/scenes")
        .join(format!("{name}-small.toml"))
}

/// The shrinking overrides of each preset: fewer particles, inserted close to where they
/// settle, walls moving from the start, and a short run.
pub(crate) fn shrink(name: &str) -> Vec<String> {
    let v: &[&str] = match name {
        // 600 particles dropped from 1 cm above the mantle, which turns 6x faster than the
        // preset's (surface speed 0.6 m/s) so the bed is dragged along within the run.
        "drum" => &[
            "insertion.0.count=600",
            "insertion.0.per_batch=600",
            "insertion.0.region={ min = [-0.0165, -0.02, -0.05], max = [0.0165, 0.02, -0.01] }",
            "walls.0.rotate.omega=10.0",
            "end_time=0.06",
        ],
        // 600 particles in the upper hopper; the stopper goes at 0.02 s, they reach the outlet
        // at about 0.15 s and start to flow out.
        "silo" => &[
            "insertion.0.count=600",
            "insertion.0.per_batch=600",
            "insertion.0.region={ min = [-0.07, 0.003, 0.12], max = [0.07, 0.027, 0.22] }",
            "walls.7.active=[0.0, 0.02]",
            "end_time=0.2",
        ],
        // 300 particles of each colour; the vessel turns from t = 0 at 120 rpm (0.2 turns).
        "vblender" => &[
            "insertion.0.count=300",
            "insertion.0.per_batch=300",
            "insertion.1.count=300",
            "insertion.1.per_batch=300",
            "walls.0.rotate.rpm=120.0",
            "walls.0.rotate.start=0.0",
            "end_time=0.1",
        ],
        other => panic!("no preset {other}"),
    };
    v.iter().map(|s| s.to_string()).collect()
}

struct Trace {
    digests: Vec<dembal::sim::Digests>,
    lb_events: usize,
    events: Vec<dembal::sim::LbEvent>,
    migrated: u64,
    /// Moving-wall evidence: the fastest particle at the end (m/s).
    max_speed: f64,
}

fn trace(name: &str, extra: &[String], threads: usize) -> Trace {
    let mut sets = shrink(name);
    sets.extend_from_slice(extra);
    let sc = load_scene(&preset(name), &sets).unwrap_or_else(|e| panic!("{e}"));
    let steps = (sc.end_time / sc.phys.dt).round() as u64;
    let mut sim = Simulation::with_threads(&sc, threads).expect("simulation");
    let mut digests = Vec::new();
    let mut migrated = 0;
    for k in 1..=steps {
        let o = sim
            .step()
            .unwrap_or_else(|e| panic!("{name} {extra:?}: {e}"));
        migrated += o.migrated;
        if k % CHECK_EVERY == 0 || k == steps {
            digests.push(sim.digests());
        }
    }
    let max_speed = sim
        .dom
        .all_states()
        .iter()
        .map(|s| s.vel.norm())
        .fold(0.0, f64::max);
    Trace {
        digests,
        lb_events: sim.lb_events.len(),
        events: sim.lb_events.clone(),
        migrated,
        max_speed,
    }
}

fn check_preset(name: &str) {
    let base = load_scene(&preset(name), &shrink(name)).unwrap_or_else(|e| panic!("{e}"));
    let (dt, end) = (base.phys.dt, base.end_time);
    let reference = trace(name, &["balance.ranks=1".into()], 1);
    assert!(
        reference.max_speed > 0.05,
        "{name}: nothing moves (max speed {})",
        reference.max_speed
    );
    // Runs in which some particle changed rank: not every one must (a symmetric split of
    // the V-blender at R = 2 keeps both arms whole), but most must, or nothing was tested.
    let mut migrating = 0;
    let mut dynamic_events = 0;
    for (i, (p, s, r, w)) in crate::invariance::decompositions(&[2, 3, 5, 8])
        .into_iter()
        .enumerate()
    {
        // A rebalance (or a dynamic check) every 100 steps, `once` a third of the way in.
        let threads = [2, 1, 3][i % 3];
        let t = trace(
            name,
            &balance_sets(r, p, w, s, 100.0 * dt, end / 3.0, 0.2),
            threads,
        );
        for (k, (a, b)) in reference.digests.iter().zip(&t.digests).enumerate() {
            assert_same_state(
                a,
                b,
                &format!("{name} {p} {s} {w} R={r} on {threads} thread(s): vs one rank at checkpoint {k}"),
            );
        }
        assert_eq!(t.digests.len(), reference.digests.len());
        match s {
            "none" => assert_eq!(t.lb_events, 0),
            "once" => assert_eq!(t.lb_events, 1, "{name} {p} {s}"),
            "frequent" => assert!(t.lb_events >= 5, "{name} {p} {s}: {}", t.lb_events),
            _ => {
                // Only at its checks (every 100 steps) and only when its criterion held:
                // spread (L_max - L_min) / L_avg over the threshold 0.2.
                for e in &t.events {
                    assert_eq!(e.reason, "dynamic", "{name} {p} R={r}: {e:?}");
                    assert!(e.step.is_multiple_of(100), "{name} {p} R={r}: {e:?}");
                    assert!(e.spread_before > 0.2, "{name} {p} R={r}: {e:?}");
                }
                dynamic_events += t.lb_events;
            }
        }
        migrating += (t.migrated > 0) as usize;
    }
    // Falling, then flowing beds change the loads enough for the check to fire somewhere.
    assert!(
        dynamic_events > 0,
        "{name}: the dynamic scheme never rebalanced in 5 runs"
    );
    assert!(
        migrating >= 12,
        "{name}: only {migrating} of 20 runs moved a particle between ranks"
    );
}

#[test]
fn drum_small_any_decomposition_gives_the_one_rank_states() {
    check_preset("drum");
}

#[test]
fn silo_small_any_decomposition_gives_the_one_rank_states() {
    check_preset("silo");
}

#[test]
fn vblender_small_any_decomposition_gives_the_one_rank_states() {
    check_preset("vblender");
}
