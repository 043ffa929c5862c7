//! What the domain layer costs: one scene run three ways in one process, on the same physics
//! core: the single-domain engine `dem::DemSystem` (what `dembal sim` ran before virtual
//! ranks), the domain path on one rank, and the domain path on the scene's `balance.ranks`.
//! Prints thread CPU seconds and state digests (all three digests must agree).
//!
//! ```text
//! cargo run --release --example domain_overhead -- experiments/scenes/packing-10k.toml \
//!     end_time=0.02 balance.ranks=8
//! ```

mod common;

use dembal::dem::{DemSystem, V3};
use dembal::sim::{state_digest, Inserter, Simulation};
use dembal::util::thread_cpu_time;

fn main() {
    let sc = common::scene_from_args("domain_overhead");
    let dt = sc.phys.dt;
    let total = (sc.end_time / dt).round() as u64;

    // The single-domain engine, driven like the old `sim::run` loop.
    let t0 = thread_cpu_time();
    let mut sys = DemSystem::new(sc.phys.clone());
    sys.insert(&sc.particles);
    let mut ins = Inserter::new(&sc);
    let mut insert = |sys: &mut DemSystem, step: u64| {
        if ins.is_due(step, dt) {
            let p = sys.particles();
            let occ: Vec<(V3, f64)> = (0..p.n_owned).map(|i| (p.pos[i], p.radius[i])).collect();
            let new = ins.due(step, dt, &sc.materials, &occ).expect("insertion");
            sys.insert(&new);
        }
    };
    insert(&mut sys, 0);
    sys.prime();
    for step in 1..=total {
        insert(&mut sys, step);
        sys.step().expect("step");
    }
    let dem_cpu = thread_cpu_time() - t0;
    let dem_digest = state_digest(&[sys.particles()]);

    let run = |ranks: usize| {
        let mut sc = sc.clone();
        sc.balance.ranks = ranks;
        let t0 = thread_cpu_time();
        let mut sim = Simulation::with_threads(&sc, 1).expect("simulation");
        for _ in 0..total {
            sim.step().expect("step");
        }
        let cpu = thread_cpu_time() - t0;
        (
            cpu,
            sim.ledger.rank_cpu_s,
            sim.modelled_s(),
            sim.digest(),
            sim.lb_events.len(),
        )
    };
    let (one_cpu, one_rank_cpu, _, one_digest, _) = run(1);
    let r = sc.balance.ranks;
    let (r_cpu, r_rank_cpu, r_modelled, r_digest, r_events) = run(r);
    println!("scene {} ({} steps)", sc.name, total);
    println!("DemSystem (single domain):   process-thread CPU {dem_cpu:.3} s, digest {dem_digest}");
    println!("domain, 1 rank:              process-thread CPU {one_cpu:.3} s, summed rank CPU {one_rank_cpu:.3} s, digest {one_digest}");
    println!(
        "domain, {r} ranks:             process-thread CPU {r_cpu:.3} s, summed rank CPU {r_rank_cpu:.3} s, modelled parallel {r_modelled:.3} s, {r_events} rebalances, digest {r_digest}"
    );
    println!(
        "ratios: 1 rank / DemSystem = {:.3}; {r} ranks summed rank CPU / 1 rank = {:.3}",
        one_cpu / dem_cpu,
        r_rank_cpu / one_rank_cpu
    );
    assert_eq!(
        dem_digest, one_digest,
        "one rank must match the single-domain engine"
    );
    assert_eq!(one_digest, r_digest, "R ranks must match one rank");
}
