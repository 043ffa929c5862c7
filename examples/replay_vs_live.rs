//! Replay against live runs on the four scenes: each calibration scene (`dembal calibrate`'s:
//! packing, and the drum, silo and V-blender shrunk to 1 200-3 000 particles with their walls
//! moving) is recorded once at one rank, then 40 configurations (every partitioner x none,
//! once, frequent, dynamic x 8 and 64 ranks, the weight alternating linear / quadratic) are
//! run live and replayed. Prints, per configuration, the counted times, rebalances and
//! migrated particles of both, and per scene the worst counted-time error.
//!
//! `cargo run --release --example replay_vs_live` (from the project folder).
//! `CELL_FACTOR=2.2` makes the background cells that many neighbour cutoffs wide (the
//! paper-scale traces use 2-2.5), `SCENES=packing,drum` keeps only those scenes.

use dembal::config::load_scene;
use dembal::cost::CostModel;
use dembal::runner::calibrate::default_scenes;
use dembal::sim::{self, SimOptions};

fn main() {
    let root = std::env::current_dir().expect("a working folder");
    let model = CostModel::default_model();
    let dir = tempfile_dir();
    println!("scene     partitioner      scheme    R  weight     live_s     replay_s  ratio   lb live/replay  migrated live/replay");
    let factor: Option<f64> = std::env::var("CELL_FACTOR").ok().map(|v| {
        v.parse()
            .unwrap_or_else(|e| panic!("CELL_FACTOR={v}: not a number: {e}"))
    });
    let only = std::env::var("SCENES").ok();
    for mut sc in default_scenes(&root) {
        if only
            .as_deref()
            .is_some_and(|o| !o.split(',').any(|x| x == sc.label))
        {
            continue;
        }
        if let Some(f) = factor {
            let s = load_scene(&sc.file, &sc.sets).unwrap_or_else(|e| panic!("{e}"));
            let cutoff = 2.0 * s.phys.max_radius + s.phys.skin;
            sc.sets.push(format!("balance.cell_size={}", f * cutoff));
        }
        let base = load_scene(&sc.file, &sc.sets).unwrap_or_else(|e| panic!("{e}"));
        let window = sim::DEFAULT_COUNT_WINDOW as f64 * base.phys.dt;
        // Ten balancing intervals, each a whole number of counting windows.
        let every = ((base.end_time / 10.0 / window).round().max(1.0)) * window;
        let at = 5.0 * every;
        let trace = dir.join(format!("{}.trace", sc.label));
        let mut rec = sc.sets.clone();
        rec.extend(["balance.ranks=1".into(), "balance.scheme=\"none\"".into()]);
        let scene = load_scene(&sc.file, &rec).unwrap_or_else(|e| panic!("{e}"));
        let out = run(&scene, Some(trace.clone()));
        let (bytes, intervals, cells) = out.trace.expect("a trace");
        eprintln!(
            "{}: trace of {intervals} intervals, {cells} cell-samples, {:.1} MB ({:.1} MB per million cell-samples)",
            sc.label,
            bytes as f64 / 1e6,
            bytes as f64 / cells.max(1) as f64
        );
        let t = dembal::trace::file::read(&trace).expect("trace");
        let mut worst: f64 = 0.0;
        let mut k = 0;
        for p in partitioners::NAMES {
            for scheme in ["none", "once", "frequent", "dynamic"] {
                for ranks in [8, 64] {
                    let weight = ["linear", "quadratic"][k % 2];
                    k += 1;
                    let mut sets = sc.sets.clone();
                    sets.extend([
                        format!("balance.ranks={ranks}"),
                        format!("balance.partitioner=\"{p}\""),
                        format!("balance.scheme=\"{scheme}\""),
                        format!("balance.weight=\"{weight}\""),
                        format!("balance.every={every}"),
                        format!("balance.at={at}"),
                    ]);
                    let live_scene = load_scene(&sc.file, &sets).unwrap_or_else(|e| panic!("{e}"));
                    let live = run(&live_scene, None).summary;
                    let bsets: Vec<String> = sets
                        .iter()
                        // The grid is the trace's: cell_size is not a replay's to set.
                        .filter(|s| {
                            s.starts_with("balance.") && !s.starts_with("balance.cell_size")
                        })
                        .cloned()
                        .collect();
                    let rs = dembal::replay::scene_of(&t, &sc.label, &bsets).expect("scene");
                    let rep = dembal::replay::replay(&t, &rs.balance, &model)
                        .expect("replay")
                        .summary;
                    let ratio = rep.counted_parallel_s / live.counted_parallel_s;
                    worst = worst.max((ratio - 1.0).abs());
                    println!(
                        "{:<9} {p:<16} {scheme:<9} {ranks:>2}  {weight:<9} {:>9.5} {:>9.5}  {ratio:.4}  {:>3} / {:<3}  {:>7} / {:<7}",
                        sc.label,
                        live.counted_parallel_s,
                        rep.counted_parallel_s,
                        live.lb_count,
                        rep.lb_count,
                        live.migrated_particles,
                        rep.migrated_particles
                    );
                }
            }
        }
        println!(
            "{}: worst counted-time error {:.2} %",
            sc.label,
            100.0 * worst
        );
    }
}

/// One quiet run, recording a trace to `trace` if given.
fn run(scene: &dembal::config::Scene, trace: Option<std::path::PathBuf>) -> sim::SimOutcome {
    let opts = SimOptions {
        quiet: true,
        vtu: Some(false),
        trace,
        ..Default::default()
    };
    sim::run(scene, &opts).unwrap_or_else(|e| panic!("{}: {e}", scene.name))
}

fn tempfile_dir() -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("dembal-replay-vs-live-{}", std::process::id()));
    std::fs::create_dir_all(&d).expect("a temporary folder");
    d
}
