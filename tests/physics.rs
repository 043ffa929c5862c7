//! Physics validation and the engine's own contracts: the verification suite (analytic
//! solutions, stated tolerances), forces independent of memory order and of neighbour-list
//! rebuild timing, numerical trouble reported with step and particle, and the packing-10k bed.

use dembal::config::scene::parse_scene;
use dembal::dem::{DemSystem, ParticleState};
use dembal::sim;
use std::path::Path;

use crate::scenes::{insertion, run_quiet, Material, SceneToml, Table};

#[test]
fn verification_suite_passes() {
    // Through `dembal validate --json`, so its exit code is tested with the same run: 0 when
    // every row passes, 1 with the count of failures on stderr otherwise.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_dembal"))
        .args(["validate", "--json"])
        .output()
        .unwrap();
    let rows: Vec<serde_json::Value> = serde_json::from_slice(&out.stdout).unwrap();
    let failed: Vec<String> = rows
        .iter()
        .filter(|r| r["pass"] != true)
        .map(|r| {
            format!(
                "{}: measured {} expected {}",
                r["case"], r["measured"], r["expected"]
            )
        })
        .collect();
    println!("{} rows, {} failed", rows.len(), failed.len());
    assert!(rows.len() >= 20, "suite lost cases: {} rows", rows.len());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        out.status.code(),
        Some(if failed.is_empty() { 0 } else { 1 }),
        "exit code against {} failed rows: {stderr}",
        failed.len()
    );
    if !failed.is_empty() {
        assert!(
            stderr.contains(&format!(
                "{} of {} verification cases failed",
                failed.len(),
                rows.len()
            )),
            "{stderr}"
        );
    }
    assert!(failed.is_empty(), "failed: {failed:?}");
}

/// A small, contact-rich scene: 600 spheres dropped into a box, with rolling resistance.
fn drop_scene(extra: &[&str]) -> dembal::config::Scene {
    let text = SceneToml::new("drop", 2e-6, 0.04)
        .key("case", "packing")
        .key("seed", 9)
        .domain([-0.01, -0.01, 0.0], [0.01, 0.01, 0.04])
        .table(Table::new("[neighbour]").key("skin", 0.0003))
        .material("glass", Material::new(2500.0, 5e7, 0.6, 0.4).rolling(0.05))
        .box_walls("glass")
        .table(
            insertion([-0.009, -0.009, 0.001], [0.009, 0.009, 0.012], 600, "glass")
                .key("radius_range", [0.0006, 0.0009])
                .key("velocity", [0.05, -0.02, -0.3]),
        )
        .toml();
    let sets: Vec<String> = extra.iter().map(|s| s.to_string()).collect();
    parse_scene("drop.toml", &text, &sets).expect("valid scene")
}

fn digest_after(
    scene: &dembal::config::Scene,
    order: impl Fn(Vec<ParticleState>) -> Vec<ParticleState>,
    steps: u64,
) -> (String, u64, u64) {
    // Place the insertion batch once, then feed it to the engine in the given order.
    let mut ins = sim::Inserter::new(scene);
    let parts = ins
        .due(0, scene.phys.dt, &scene.materials, &[])
        .expect("fits");
    let mut sys = DemSystem::new(scene.phys.clone());
    sys.insert(&order(parts));
    sys.prime();
    let mut contacts = 0;
    for _ in 0..steps {
        contacts = sys.step().expect("stable").forces.contacts;
    }
    (
        sim::state_digest(&[sys.particles()]),
        sys.rebuilds,
        contacts,
    )
}

#[test]
fn forces_do_not_depend_on_memory_order() {
    let sc = drop_scene(&[]);
    let (a, _, contacts) = digest_after(&sc, |v| v, 20000);
    assert!(
        contacts > 200,
        "the scene should be contact-rich, has {contacts} contacts"
    );
    let (b, _, _) = digest_after(
        &sc,
        |mut v| {
            v.reverse();
            v
        },
        20000,
    );
    let (c, _, _) = digest_after(
        &sc,
        |mut v| {
            // A fixed shuffle: interleave halves.
            let h = v.split_off(v.len() / 2);
            h.into_iter().zip(v).flat_map(|(x, y)| [x, y]).collect()
        },
        20000,
    );
    assert_eq!(a, b);
    assert_eq!(a, c);
}

#[test]
fn rebuild_timing_does_not_change_physics() {
    // Different skins rebuild the Verlet lists at different steps (and hold different
    // non-touching pairs); touching pairs and their history must be the same.
    let mut seen = Vec::new();
    for skin in ["0.0003", "0.00005", "0.0012"] {
        let sc = drop_scene(&[&format!("neighbour.skin={skin}")]);
        let (d, rebuilds, contacts) = digest_after(&sc, |v| v, 20000);
        assert!(contacts > 200, "contact-rich: {contacts}");
        seen.push((skin, d, rebuilds));
    }
    assert!(
        seen[1].2 > 2 * seen[0].2,
        "a thin skin must rebuild more often: {seen:?}"
    );
    assert!(
        seen.iter().all(|s| s.1 == seen[0].1),
        "digests differ: {seen:?}"
    );
}

#[test]
fn the_force_pass_doing_the_next_drift_changes_nothing() {
    // The run driver has a step's force pass do the next step's opening kick and drift when
    // nothing reads the state in between (`Domain::end_step`): sampled at every step the run
    // never fuses them, sampled every 500 steps it fuses all the others. The same end state,
    // on one rank and on two; and the run's own rebuild count.
    let (mut seen, mut integrate) = (Vec::new(), Vec::new());
    for every in ["2e-6", "1e-3"] {
        for ranks in ["1", "2"] {
            let sc = drop_scene(&[
                &format!("output.every={every}"),
                &format!("balance.ranks={ranks}"),
                "end_time=0.04",
            ]);
            let out = run_quiet(&sc).expect("stable");
            assert_eq!(out.summary.steps, 20_000);
            let contacts = out.summary.metrics["contacts"];
            assert!(contacts > 150.0, "contact-rich: {contacts}");
            let integrate_s = out.summary.stage_integrate_s;
            seen.push((every, ranks, out.summary.state_digest, out.summary.rebuilds));
            integrate.push(integrate_s);
        }
    }
    // The fused runs did run fused: their integration stage (booked only where the opening
    // kick and drift run by themselves) saw 40 of the 20 000 steps, not all.
    assert!(
        integrate[2] < integrate[0] && integrate[3] < integrate[1],
        "no step fused: integration seconds {integrate:?}"
    );
    assert!(
        seen.iter().all(|s| (&s.2, s.3) == (&seen[0].2, seen[0].3)),
        "fusing the drift changed the run: {seen:?}"
    );
}

#[test]
fn runaway_is_reported_with_step_and_particle() {
    let text = SceneToml::new("runaway", 1e-6, 1e-3)
        .key("gravity", [0.0; 3])
        .domain([-0.01; 3], [0.01; 3])
        .material("m", Material::new(2500.0, 1e8, 0.9, 0.3))
        .table(Table::new("[safety]").key("max_speed", 1.0))
        .particle([0.0; 3], [0.0; 3], 0.001, "m")
        .particle([0.005, 0.0, 0.0], [2.0, 0.0, 0.0], 0.001, "m")
        .toml();
    let sc = parse_scene("runaway.toml", &text, &[]).unwrap();
    let err = match run_quiet(&sc) {
        Err(e) => e.to_string(),
        Ok(_) => panic!("the runaway check must trip"),
    };
    assert!(err.contains("runaway speed"), "{err}");
    assert!(err.contains("at step 1 "), "{err}");
    assert!(err.contains("particle ids [1]"), "{err}");
}

#[test]
fn time_step_far_over_the_limit_is_detected_when_forced() {
    // Stiff spheres pressed together by a fast impact with dt = 2 T_R: the override lets the
    // scene through; the run must then stop cleanly with the step and particles, not write NaN.
    let text = SceneToml::new("blowup", 2e-5, 2e-3)
        .key("allow_unsafe_dt", true)
        .key("gravity", [0.0; 3])
        .domain([-0.01; 3], [0.01; 3])
        .material("m", Material::new(2500.0, 1e9, 1.0, 0.3))
        .particle([-0.0011, 0.0, 0.0], [1.0, 0.0, 0.0], 0.001, "m")
        .particle([0.0011, 0.0, 0.0], [-1.0, 0.0, 0.0], 0.001, "m")
        .toml();
    let sc = parse_scene("blowup.toml", &text, &[]).unwrap();
    assert!(
        sc.phys.dt > sc.limits.rayleigh_s,
        "the case must be over the Rayleigh limit"
    );
    // Forced: the step check must catch it (kinetic energy over its bound at step 6 when
    // written); a run that completes is the detector failing, whatever its energy.
    let e = match run_quiet(&sc) {
        Err(e) => e,
        Ok(out) => panic!(
            "dt = 2 T_R ran to the end undetected (kinetic energy {} J)",
            out.summary.metrics["kinetic_energy_j"]
        ),
    };
    let msg = e.to_string();
    assert!(
        msg.contains("numerical trouble") && msg.contains("particle ids"),
        "{msg}"
    );
    // And it was caught before the state went non-finite.
    assert!(!msg.contains("NaN or infinite"), "{msg}");
}

#[test]
fn packing_10k_ends_with_a_dense_core() {
    let sc =
        dembal::config::load_scene(Path::new("experiments/scenes/packing-10k.toml"), &[]).unwrap();
    let out = run_quiet(&sc).unwrap();
    let phi = out.summary.metrics["core_solid_fraction"];
    println!(
        "packing-10k core solid fraction {phi:.4}, {:.3e} particle-steps/s",
        out.summary.particle_steps_per_s
    );
    assert!((0.55..=0.64).contains(&phi), "core solid fraction {phi}");
    assert!(out.summary.metrics["max_overlap_over_d"] < 0.02);
}
