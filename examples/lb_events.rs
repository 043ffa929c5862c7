//! Runs a scene like `dembal sim` and prints what the JSON summary leaves out: every
//! balancing event (one JSON line each) and, per sample, the weight imbalance (deterministic)
//! next to the measured CPU imbalance.
//!
//! ```text
//! cargo run --release --example lb_events -- experiments/scenes/packing-1e5.toml \
//!     end_time=0.005 balance.every=0.001
//! ```

mod common;

use dembal::sim::{run, SimOptions};

fn main() {
    let sc = common::scene_from_args("lb_events");
    let out = run(
        &sc,
        &SimOptions {
            quiet: true,
            vtu: Some(false),
            ..Default::default()
        },
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let s = &out.summary;
    let per_step = (s.modelled_parallel_s - s.lb_time_s) / s.steps.max(1) as f64;
    println!(
        "{}: R = {}, {}, {} steps; modelled {:.3} s ({:.3} ms a step), rank CPU {:.3} s, {} rebalances: partition {:.4} s, migration {:.4} s, rebuild {:.4} s (total {:.4} s = {:.0} steps a rebalance)",
        s.scene,
        s.ranks,
        s.partitioner,
        s.steps,
        s.modelled_parallel_s,
        per_step * 1e3,
        s.rank_cpu_s,
        s.lb_count,
        s.lb_partition_s,
        s.lb_migration_s,
        s.lb_rebuild_s,
        s.lb_time_s,
        if s.lb_count > 0 { s.lb_time_s / s.lb_count as f64 / per_step } else { 0.0 }
    );
    for e in &out.lb_events {
        println!("event {}", serde_json::to_string(e).expect("serializable"));
    }
    for r in &out.steps {
        println!(
            "sample t={:.4} weight_imbalance={:.3} load_imbalance={:.3} ghosts={} contacts={}",
            r.time, r.weight_imbalance, r.load_imbalance, r.ghosts, r.contacts
        );
    }
}
