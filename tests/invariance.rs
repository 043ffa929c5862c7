//! Decomposition never changes physics (ARCHITECTURE.md invariant 1): R virtual ranks, any
//! partitioner, weight and scheme give particle states bit-identical to one rank at every
//! step, including the steps right after a rebalance and its migration; contact history
//! crosses ranks with its particle; the dynamic scheme rebalances only when its criterion
//! holds. The ranks run on 1, 2 or 3 threads in turn, and a run on several threads gives the
//! one-thread run's states, balancing events and counted work bit for bit.

use dembal::balance::{dynamic_criterion, Balancer, Due, LbEvent, Scheme, WeightModel, Weights};
use dembal::config::scene::parse_scene;
use dembal::dem::neighbour::CellGrid;
use dembal::domain::{Decomposition, Domain, InProcess};
use dembal::sim::Simulation;

use crate::scenes::{assert_same_state, balance_sets, insertion, Material, SceneToml};
use dembal::sim::Digests;

/// A bed in the making, the contact-rich scene both the invariance and the MPI tests run: two
/// streams of particles thrown at each other and at the floor of a small box, with rolling
/// resistance. Soft material so a large dt is stable; gravity of 100 m/s^2 and low restitution
/// so the bed forms within the test's 2000 steps (coordination number about 2.3 at step 1200
/// and 3 at step 2000), while particles cross subdomain boundaries all along.
pub(crate) fn bed() -> SceneToml {
    let stream = |min: [f64; 3], max: [f64; 3], velocity: [f64; 3]| {
        insertion(min, max, 350, "m")
            .key("diameter", 0.0018)
            .key("velocity", velocity)
    };
    SceneToml::new("bed", 1e-5, 0.02)
        .key("seed", 11)
        .key("gravity", [0.0, 0.0, -100.0])
        .domain([0.0; 3], [0.02, 0.02, 0.03])
        .material("m", Material::new(1000.0, 1.0e6, 0.2, 0.4).rolling(0.1))
        .box_walls("m")
        .table(stream(
            [0.0005, 0.0005, 0.0005],
            [0.0195, 0.01, 0.02],
            [0.3, 0.4, -0.5],
        ))
        .table(
            stream(
                [0.0005, 0.0105, 0.0005],
                [0.0195, 0.0195, 0.02],
                [-0.3, -0.4, -0.5],
            )
            .key("first", 0.001),
        )
}

const STEPS: u64 = 2000;

/// What a run on the bed did, step by step: the digest after every step, the balancing
/// events, the particles migrated, every rank's counted work of every step, and the ranks'
/// measured CPU seconds summed over the run.
struct Run {
    digests: Vec<Digests>,
    lb_events: Vec<LbEvent>,
    migrated: u64,
    counted: Vec<Vec<[u64; 14]>>,
    counted_s: f64,
    rank_cpu_s: f64,
}

/// One rank's counted work of a step: every counter of its `RankWork` (no clock).
fn counters(w: &dembal::domain::RankWork) -> [u64; 14] {
    [
        w.owned as u64,
        w.ghosts as u64,
        w.pair_checks,
        w.contacts,
        w.wall_contacts,
        w.wall_checks,
        w.messages,
        w.cells as u64,
        w.peers as u64,
        w.binned,
        w.listed,
        w.build_checks,
        w.bytes,
        w.migrants,
    ]
}

/// A balancing event without its clocks: everything that must not depend on threads (nor on
/// a restart).
pub(crate) fn counted_event(e: &LbEvent) -> String {
    format!(
        "{} {} {} {:?} {:?} {:?} {} {} {} {} {} {:?}",
        e.step,
        e.time,
        e.reason,
        e.imbalance_before,
        e.imbalance_after,
        e.spread_before,
        e.migrated_particles,
        e.moved_cells,
        e.rebuilt_particles,
        e.migrants_max,
        e.rebuilt_max,
        e.counted_s
    )
}

/// The bed under `sets` on `threads` threads.
fn run(sets: &[String], threads: usize) -> Run {
    let sc = parse_scene("<bed>", &bed().toml(), sets).unwrap_or_else(|e| panic!("{e}"));
    let mut sim = Simulation::with_threads(&sc, threads).expect("simulation");
    assert_eq!(sim.dom.threads(), threads.min(sc.balance.ranks));
    let mut out = Run {
        digests: Vec::with_capacity(STEPS as usize),
        lb_events: Vec::new(),
        migrated: 0,
        counted: Vec::with_capacity(STEPS as usize),
        counted_s: 0.0,
        rank_cpu_s: 0.0,
    };
    for _ in 0..STEPS {
        let o = sim.step().unwrap_or_else(|e| panic!("{sets:?}: {e}"));
        out.migrated += o.migrated;
        out.digests.push(sim.digests());
        out.counted
            .push(sim.dom.ranks.iter().map(|r| counters(&r.work)).collect());
    }
    out.lb_events = std::mem::take(&mut sim.lb_events);
    out.counted_s = sim.ledger.counted_s();
    out.rank_cpu_s = sim.ledger.rank_cpu_s;
    out
}

/// The digest after every step (plus the balancing steps and migrations seen).
fn digests(sets: &[String], threads: usize) -> (Vec<Digests>, usize, u64) {
    let r = run(sets, threads);
    (r.digests, r.lb_events.len(), r.migrated)
}

fn reference() -> &'static Vec<Digests> {
    static REF: std::sync::OnceLock<Vec<Digests>> = std::sync::OnceLock::new();
    REF.get_or_init(|| digests(&[], 1).0)
}

fn assert_same(sets: &[String], threads: usize) -> (usize, u64) {
    let r = reference();
    let (d, events, migrated) = digests(sets, threads);
    assert_eq!(d.len(), r.len());
    for (k, (a, b)) in r.iter().zip(&d).enumerate() {
        assert_same_state(
            a,
            b,
            &format!(
                "{sets:?} on {threads} thread(s): vs one rank at step {}",
                k + 1
            ),
        );
    }
    (events, migrated)
}

fn sets(ranks: usize, partitioner: &str, weight: &str, scheme: &str) -> Vec<String> {
    // Short intervals: a rebalance (or a check) every 25 steps, `once` at step 300; a dynamic
    // threshold low enough that the check fires on this strongly changing bed.
    let mut v = balance_sets(ranks, partitioner, weight, scheme, 2.5e-4, 3e-3, 0.3);
    if weight == "quadratic" {
        v.push("balance.alpha=3".into());
    }
    v
}

/// Every partitioner x every scheme (20 runs), with the rank count taken in turn from `ranks`
/// and the weight model alternating, so each partitioner meets several rank counts and both
/// weights: (partitioner, scheme, ranks, weight).
pub(crate) fn decompositions(
    ranks: &[usize],
) -> Vec<(&'static str, &'static str, usize, &'static str)> {
    let partitioners = [
        "sfc-morton",
        "sfc-hilbert",
        "rcb",
        "metis-kway",
        "metis-recursive",
    ];
    let schemes = ["none", "once", "frequent", "dynamic"];
    let weights = ["linear", "quadratic"];
    let mut out = Vec::new();
    for (i, p) in partitioners.iter().enumerate() {
        for (j, s) in schemes.iter().enumerate() {
            out.push((
                *p,
                *s,
                ranks[(i + j) % ranks.len()],
                weights[(i + 2 * j) % 2],
            ));
        }
    }
    out
}

/// Every partitioner x every scheme, with the rank count (2, 3, 7, 16), the weight model and
/// the thread count (1, 2, 3) rotated, each compared with one rank on one thread at every
/// one of 2000 steps.
#[test]
fn any_decomposition_gives_the_one_rank_states() {
    let mut n = 0;
    for (p, s, r, w) in decompositions(&[2, 3, 7, 16]) {
        let threads = [1, 2, 3][n % 3];
        let (events, migrated) = assert_same(&sets(r, p, w, s), threads);
        match s {
            "none" => assert_eq!(events, 0),
            "once" => assert_eq!(events, 1, "{p} {s}"),
            "frequent" => assert_eq!(events, (STEPS / 25) as usize, "{p} {s}"),
            _ => assert!(events >= 1, "{p} {s}: the dynamic check never fired"),
        }
        assert!(migrated > 0, "{p} {s} R={r}: no particle ever changed rank");
        n += 1;
    }
    assert_eq!(n, 20);
}

/// One rank with balancing switched on is still one rank (the balancing rebuilds change when
/// lists are rebuilt, never the forces).
#[test]
fn one_rank_with_frequent_balancing_matches() {
    let (events, migrated) = assert_same(&sets(1, "sfc-hilbert", "linear", "frequent"), 1);
    // The balancing happened (every 25 steps), and on one rank nothing can migrate.
    assert_eq!(events, (STEPS / 25) as usize);
    assert_eq!(migrated, 0);
}

/// Threads change nothing but the wall clock: the same decomposition on 1, 2 and 4 threads
/// (more threads than cores too) gives the same state after every step, the same balancing
/// events (all but their clocks), every rank's counted work of every step and the counted
/// time bit for bit; and each rank's measured CPU seconds stay its own (summed over the run,
/// the same order of magnitude on any thread count, not zero, not counted twice).
#[test]
fn threads_give_the_one_thread_states_events_and_counted_work() {
    for (p, s, r, w) in [
        ("metis-kway", "dynamic", 7, "quadratic"),
        ("rcb", "frequent", 16, "linear"),
    ] {
        let sets = sets(r, p, w, s);
        let one = run(&sets, 1);
        assert!(
            !one.lb_events.is_empty(),
            "{p} {s}: no rebalance to compare"
        );
        for threads in [2, 4] {
            let many = run(&sets, threads);
            let what = format!("{p} {s} R={r} on {threads} threads");
            for (k, (a, b)) in one.digests.iter().zip(&many.digests).enumerate() {
                assert_eq!(a, b, "{what}: state differs at step {}", k + 1);
            }
            assert_eq!(one.digests.len(), many.digests.len());
            let events = |r: &Run| r.lb_events.iter().map(counted_event).collect::<Vec<_>>();
            assert_eq!(events(&one), events(&many), "{what}: balancing events");
            assert_eq!(one.migrated, many.migrated, "{what}: migrants");
            for (k, (a, b)) in one.counted.iter().zip(&many.counted).enumerate() {
                assert_eq!(a, b, "{what}: the ranks' counted work at step {}", k + 1);
            }
            assert_eq!(
                one.counted_s.to_bits(),
                many.counted_s.to_bits(),
                "{what}: counted time"
            );
            let ratio = many.rank_cpu_s / one.rank_cpu_s;
            assert!(
                (0.25..4.0).contains(&ratio),
                "{what}: the ranks' CPU seconds {} against {} on one thread",
                many.rank_cpu_s,
                one.rank_cpu_s
            );
        }
    }
}

/// Two particles in sliding contact across a cell boundary; mid-contact, a hand-made
/// rebalance moves one of them to the other's rank, later another moves the other one away.
/// The tangential history must continue exactly as on one rank.
#[test]
fn contact_history_survives_migration_mid_contact() {
    let text = SceneToml::new("pair", 1e-5, 1e-3)
        .key("gravity", [0.0; 3])
        .domain([-0.01; 3], [0.01; 3])
        .material("m", Material::new(1000.0, 1.0e6, 0.7, 0.5).rolling(0.05))
        .particle([-0.00102, 0.0001, 0.0], [0.1, 0.3, 0.0], 0.001, "m")
        .particle([0.00102, -0.0001, 0.0], [-0.05, 0.0, 0.0], 0.001, "m")
        .toml();
    let sc = parse_scene("<pair>", &text, &[]).expect("scene");
    let grid = CellGrid::new(sc.phys.bounds.0, sc.phys.bounds.1, sc.balance.cell_size);
    assert!(grid.dims[0].is_multiple_of(2), "a cell boundary at x = 0");
    let half = |left: u32, right: u32| -> Vec<u32> {
        let mut o = vec![0u32; grid.n_cells()];
        for z in 0..grid.dims[2] {
            for y in 0..grid.dims[1] {
                for x in 0..grid.dims[0] {
                    o[grid.index([x, y, z])] = if x < grid.dims[0] / 2 { left } else { right };
                }
            }
        }
        o
    };
    let make = |ranks: usize, owner: Vec<u32>| {
        let d = Decomposition::new(grid.clone(), ranks, owner);
        let mut dom = Domain::new(sc.phys.clone(), d, InProcess::new(ranks), 1);
        dom.insert(&sc.particles);
        dom.prime();
        dom
    };
    let mut one = make(1, vec![0; grid.n_cells()]);
    let mut two = make(2, half(0, 1));
    assert_eq!(
        (two.rank_of(0), two.rank_of(1)),
        (Some(0), Some(1)),
        "the pair starts split"
    );
    let mut touched = 0;
    let mut moves = 0;
    let mut active_at_move = Vec::new();
    for step in 1..=100u64 {
        one.begin_step();
        two.begin_step();
        let ha = one.history_of(0).expect("particle 0");
        let in_contact = !ha.contacts.is_empty();
        // Mid-contact: at its 5th step particle 1 joins particle 0 on rank 0; at its 15th,
        // particle 0 leaves for rank 1 and particle 1 stays on rank 0.
        if in_contact && (touched == 5 || touched == 15) {
            let owner = if touched == 5 {
                vec![0; grid.n_cells()]
            } else {
                half(1, 0)
            };
            two.repartition(owner);
            active_at_move.push(ha.contacts[0].1.tangential.norm());
            moves += 1;
        }
        one.end_step(false).expect("one rank");
        let info = two.end_step(false).expect("two ranks");
        if moves > 0 && active_at_move.len() == moves && info.migrated > 0 {
            assert_eq!(info.migrated, 1, "step {step}: one particle changes rank");
        }
        assert_eq!(
            one.gather_states(),
            two.gather_states(),
            "step {step}: states differ"
        );
        for id in [0, 1] {
            assert_eq!(
                one.history_of(id),
                two.history_of(id),
                "step {step}: history of particle {id} differs"
            );
        }
        if !one.history_of(0).expect("0").contacts.is_empty() {
            touched += 1;
        }
    }
    assert_eq!(moves, 2, "both migrations happened mid-contact");
    assert!(
        active_at_move.iter().all(|&t| t > 0.0),
        "tangential history was non-zero at each move: {active_at_move:?}"
    );
    assert_eq!(
        (two.rank_of(0), two.rank_of(1)),
        (Some(1), Some(0)),
        "the pair ends split the other way round"
    );
    assert!(touched > 20, "a long contact ({touched} steps)");
}

/// The dynamic criterion on hand-built loads: L_max - L_min > eps L_avg, strictly.
#[test]
fn dynamic_criterion_on_hand_built_loads() {
    assert!(!dynamic_criterion(&[1.0, 1.0, 1.0, 1.0], 0.0));
    assert!(dynamic_criterion(&[1.0, 1.0, 1.0, 1.1], 0.0));
    // spread 0.8 of the mean 1.0: not above the threshold 0.8, but above 0.79.
    assert!(!dynamic_criterion(&[1.4, 1.0, 0.6], 0.8));
    assert!(dynamic_criterion(&[1.4, 1.0, 0.6], 0.79));
    assert!(dynamic_criterion(&[2.0, 1.0, 1.0, 0.0], 0.8));
    assert!(!dynamic_criterion(&[], 0.8));

    // The balancer checks only every `every` and rebalances only when the criterion holds.
    let w = Weights {
        model: WeightModel::Linear,
        alpha: 1.0,
        beta: 0.0,
    };
    let b = Balancer::new(
        Scheme::Dynamic {
            every: 1e-4,
            threshold: 0.5,
        },
        w,
        "rcb",
        2,
        [4, 4, 4],
        [0.0; 3],
        [1.0; 3],
        [false; 3],
        1e-5,
    )
    .expect("balancer");
    let checks: Vec<u64> = (1..=40).filter(|&s| b.due(s).is_some()).collect();
    assert_eq!(checks, vec![10, 20, 30, 40]);
    assert_eq!(b.due(10), Some(Due::Check));
    assert_eq!(b.decide(Due::Check, &[1.0, 1.2], Default::default()), None);
    assert_eq!(
        b.decide(Due::Check, &[1.0, 2.0], Default::default()),
        Some("dynamic")
    );
}

/// Through the whole driver: a threshold no load reaches never rebalances, a zero threshold
/// rebalances at every check where the loads differ at all.
#[test]
fn dynamic_scheme_rebalances_only_when_the_criterion_holds() {
    let run = |threshold: &str| {
        let mut s = sets(4, "sfc-morton", "linear", "dynamic");
        s.push(format!("balance.threshold={threshold}"));
        let sc = parse_scene("<bed>", &bed().toml(), &s).expect("scene");
        let mut sim = Simulation::with_threads(&sc, 2).expect("simulation");
        for _ in 0..300 {
            sim.step().expect("step");
        }
        sim.lb_events.clone()
    };
    assert!(run("1e9").is_empty());
    let ev = run("0");
    assert!(!ev.is_empty());
    for e in &ev {
        assert_eq!(e.reason, "dynamic");
        assert!(e.step.is_multiple_of(25), "only at check steps");
        assert!(e.spread_before > 0.0);
        assert!(e.imbalance_after <= e.imbalance_before + 1e-12, "{e:?}");
    }
}
