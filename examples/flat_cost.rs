//! The sizes of benches/dense_scaling.sh stepped in turn in one process: every bed restored
//! from its checkpoint side by side, then, round after round, each stepped for about the same
//! number of particle-steps (a fraction of a second) on the one thread. So every size runs
//! within the same second of the machine: on a VM whose speed drifts by a third within
//! minutes, runs of one size after another (the bench's sweep, a few minutes apart) compare
//! the hours as much as the sizes.
//!
//! ```text
//! cargo run --release --example flat_cost -- SCENE ROUNDS WORK CKPT [--set K=V ...] [CKPT ...]
//! ```
//!
//! Each CKPT starts a bed: the scene with the `--set` overrides that follow it, restored from
//! CKPT. A first round of one step each is not timed (the restart's own first step); then
//! ROUNDS rounds are timed, each bed stepping WORK / its particle count steps per turn (at
//! least one; fixed by the counts, so two builds run the same steps and end in the same
//! digests). Printed: each round's ns per particle-step (wall clock of the turn,
//! the step loop's figure of `dembal sim`; `*` where the turn rebuilt the neighbour lists) and
//! ratio to the first bed; then per bed the median
//! and fastest over the rounds and the median and range of the ratio, and the state digest at
//! the end (after one more step, untimed, that leaves the state as a run's last step does).
//!
//! A turn's first step finds the caches full of the other beds' state: a few hundred steps of
//! the small beds per turn (WORK of a few million particle-steps, a few tenths of a second)
//! keep that below a part in a thousand.

use dembal::config::load_scene;
use dembal::domain::InProcess;
use dembal::sim::{checkpoint, Simulation};
use std::io::Write;
use std::path::Path;

/// The binary's allocator (large blocks on huge pages), so that the beds sit in memory as
/// they do under `dembal sim`.
#[global_allocator]
static ALLOCATOR: dembal::util::hugepages::HugePages = dembal::util::hugepages::HugePages;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let fail = |m: String| -> ! {
        eprintln!("flat_cost: {m}");
        std::process::exit(2)
    };
    if args.len() < 4 {
        fail("usage: flat_cost SCENE ROUNDS WORK CKPT [--set K=V ...] [CKPT ...]".into());
    }
    let rounds: usize = args[1].parse().ok().filter(|&r| r >= 1).unwrap_or_else(|| {
        fail(format!(
            "ROUNDS = '{}': a whole number, at least 1",
            args[1]
        ))
    });
    let work: f64 = args[2]
        .parse()
        .ok()
        .filter(|&w: &f64| w >= 1.0)
        .unwrap_or_else(|| fail(format!("WORK = '{}': particle-steps, at least 1", args[2])));
    // (checkpoint, its overrides)
    let mut beds: Vec<(String, Vec<String>)> = Vec::new();
    let mut rest = args[3..].iter();
    while let Some(a) = rest.next() {
        if a == "--set" {
            let kv = rest
                .next()
                .unwrap_or_else(|| fail("--set needs KEY=VALUE".into()));
            match beds.last_mut() {
                Some(b) => b.1.push(kv.clone()),
                None => fail("a --set before the first CKPT".into()),
            }
        } else {
            beds.push((a.clone(), Vec::new()));
        }
    }
    let scene_path = Path::new(&args[0]);
    let scenes: Vec<_> = beds
        .iter()
        .map(|(_, sets)| load_scene(scene_path, sets).unwrap_or_else(|e| fail(e.to_string())))
        .collect();
    let mut sims: Vec<Simulation> = beds
        .iter()
        .zip(&scenes)
        .map(|((ck, _), scene)| {
            let ck = checkpoint::load_for(Path::new(ck), scene, false)
                .unwrap_or_else(|e| fail(format!("{ck}: {e}")));
            Simulation::from_checkpoint(scene, InProcess::new(scene.balance.ranks), 1, &ck)
                .unwrap_or_else(|e| fail(e.to_string()))
        })
        .collect();
    let n: Vec<usize> = sims.iter().map(|s| s.dom.n_particles()).collect();

    // One untimed step each: the restart's own.
    for s in sims.iter_mut() {
        s.step_then(true).unwrap_or_else(|e| fail(e.to_string()));
    }
    let per_turn: Vec<usize> = n
        .iter()
        .map(|&n| ((work / n as f64).round() as usize).max(1))
        .collect();
    println!(
        "{}",
        n.iter()
            .zip(&per_turn)
            .map(|(n, k)| format!("{n} particles x {k} steps"))
            .collect::<Vec<_>>()
            .join(", ")
    );

    // With FLAT_COST_TURNS=FILE, each timed turn as "bed start end" in CLOCK_MONOTONIC ns:
    // a profile taken with that clock (`perf record -k CLOCK_MONOTONIC`) splits by bed.
    let mut turns = std::env::var_os("FLAT_COST_TURNS").map(|f| {
        std::io::BufWriter::new(std::fs::File::create(&f).unwrap_or_else(|e| fail(e.to_string())))
    });
    let mut ns = vec![Vec::with_capacity(rounds); sims.len()];
    for round in 1..=rounds {
        let mut line = format!("round {round:3}:");
        for (b, s) in sims.iter_mut().enumerate() {
            let t0 = monotonic_ns();
            let mut rebuilt = false;
            for _ in 0..per_turn[b] {
                rebuilt |= s
                    .step_then(true)
                    .unwrap_or_else(|e| fail(e.to_string()))
                    .rebuilt;
            }
            // One clock for the turn's time and its span (the one `Instant` reads on Linux).
            let t1 = monotonic_ns();
            let x = (t1 - t0) as f64 / (n[b] * per_turn[b]) as f64;
            ns[b].push(x);
            if let Some(f) = turns.as_mut() {
                writeln!(f, "{b} {t0} {t1}").unwrap_or_else(|e| fail(e.to_string()));
            }
            line += &format!(" {x:7.1}{}", if rebuilt { '*' } else { ' ' });
        }
        for b in 1..sims.len() {
            line += &format!("  {:.3}", ns[b][round - 1] / ns[0][round - 1]);
        }
        println!("{line}");
    }

    println!(" particles  median_ns fastest_ns  ratio to the first bed: median      range  digest");
    for (b, s) in sims.iter_mut().enumerate() {
        // One more step that does not fuse the next one's drift: the state a run ends in.
        s.step_then(false).unwrap_or_else(|e| fail(e.to_string()));
        let ratio: Vec<f64> = ns[b].iter().zip(&ns[0]).map(|(x, y)| x / y).collect();
        let lo = ratio.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = ratio.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let fastest = ns[b].iter().copied().fold(f64::INFINITY, f64::min);
        println!(
            "{:10} {:10.1} {:10.1} {:30.3} {:5.2}-{:<4.2}  {}",
            n[b],
            median(&ns[b]),
            fastest,
            median(&ratio),
            lo,
            hi,
            s.digest()
        );
    }
}

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let m = s.len() / 2;
    if s.len() % 2 == 1 {
        s[m]
    } else {
        0.5 * (s[m - 1] + s[m])
    }
}

fn monotonic_ns() -> u64 {
    let mut t = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `t` is a valid timespec to write; CLOCK_MONOTONIC exists on every Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut t) };
    t.tv_sec as u64 * 1_000_000_000 + t.tv_nsec as u64
}
