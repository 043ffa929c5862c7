//! Checkpoint and restart: a run continued from a checkpoint ends in the state of the run
//! that was never interrupted (the state digest), and on the same decomposition with the
//! same balancing events, rebuilds and counted time too. A packing restarted at three
//! moments with insertion batches still to come, the drum while its mantle turns, the silo
//! after its stopper went, frequent, dynamic and cost-weighted balancing, restarts on
//! another rank count, the checkpoints a restart refuses, the driver's cadence and series, a
//! periodic bed tiled into a wider scene (`sim::tile`) moving as copies of itself,
//! and through the binary: `dembal run` killed with SIGKILL or stopped by SIGUSR1 resumes
//! from the checkpoint in its part folder, and `dembal sim` stopped by SIGUSR1 exits 75 with
//! one.

use dembal::config::scene::{load_scene, parse_scene};
use dembal::config::Scene;
use dembal::domain::InProcess;
use dembal::sim::{self, checkpoint, LbEvent, SimOptions, Simulation, StepRecord};
use dembal::util::steps_in;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::invariance::counted_event;
use crate::scenes::{balance_sets, insertion, Material, SceneToml, Table};
use crate::small_presets::{preset, shrink};

/// A packing of 400 spheres inserted in four batches of 100 (t = 0, 0.01, 0.02, 0.03 s)
/// into a 30 mm box, 0.05 s (5000 steps).
fn packing_toml() -> String {
    SceneToml::new("restart-packing", 1e-5, 0.05)
        .key("case", "packing")
        .key("seed", 11)
        .domain([-0.015, -0.015, 0.0], [0.015, 0.015, 0.04])
        .material("glass", Material::new(1000.0, 1.0e6, 0.9, 0.3).rolling(0.1))
        .table(Table::new("[contact]").key("rolling", "epsd"))
        .named_box_walls("box", "glass")
        .table(
            insertion([-0.014, -0.014, 0.002], [0.014, 0.014, 0.038], 400, "glass")
                .key("diameter", 0.002)
                .key("per_batch", 100)
                .key("first", 0.0)
                .key("every", 0.01),
        )
        .table(Table::new("[output]").key("every", 0.005))
        .toml()
}

fn packing(sets: &[String]) -> Scene {
    parse_scene("restart-packing.toml", &packing_toml(), sets).unwrap_or_else(|e| panic!("{e}"))
}

fn sets(v: &[&str]) -> Vec<String> {
    v.iter().map(|s| s.to_string()).collect()
}

/// What an end state is compared by: the digest (through the summary's helper), the
/// balancing events without their measured seconds, the neighbour builds and the counted
/// time's bits.
#[derive(Debug, PartialEq)]
struct End {
    digest: String,
    events: Vec<String>,
    rebuilds: u64,
    counted_bits: u64,
}

fn end_of(sim: &mut Simulation) -> End {
    sim.ledger.close_window();
    End {
        digest: sim.digest(),
        events: sim.lb_events.iter().map(counted_event).collect(),
        rebuilds: sim.dom.rebuilds,
        counted_bits: sim.ledger.counted_s().to_bits(),
    }
}

/// The uninterrupted run, writing a checkpoint after each step of `at` into `dir` (which
/// must not change it either); its end and the checkpoint files.
fn through(sc: &Scene, at: &[u64], dir: &Path) -> (End, Vec<PathBuf>) {
    let total = steps_in(sc.end_time, sc.phys.dt);
    let mut sim = Simulation::with_threads(sc, 1).expect("simulation");
    let mut files = Vec::new();
    for k in 1..=total {
        sim.step()
            .unwrap_or_else(|e| panic!("{}: step {k}: {e}", sc.name));
        if at.contains(&k) {
            let path = checkpoint::path_for(dir, &sc.name, k);
            checkpoint::write(&path, &sim.checkpoint(&[], None)).expect("checkpoint written");
            files.push(path);
        }
    }
    (end_of(&mut sim), files)
}

/// `sc` continued from the checkpoint `path` to its end.
fn resumed(sc: &Scene, path: &Path) -> End {
    let ck = checkpoint::load_for(path, sc, false).unwrap_or_else(|e| panic!("{e}"));
    let mut sim = Simulation::from_checkpoint(sc, InProcess::new(sc.balance.ranks), 1, &ck)
        .expect("restarted simulation");
    assert_eq!(sim.dom.step, ck.header.step);
    let total = steps_in(sc.end_time, sc.phys.dt);
    for k in sim.dom.step + 1..=total {
        sim.step()
            .unwrap_or_else(|e| panic!("{}: step {k}: {e}", sc.name));
    }
    end_of(&mut sim)
}

/// Restarts `sc` at each of `at` on the same decomposition: everything the same.
fn assert_restarts_match(sc: &Scene, at: &[u64]) -> End {
    let dir = tempfile::tempdir().unwrap();
    let (end, files) = through(sc, at, dir.path());
    let (plain, _) = through(sc, &[], dir.path());
    assert_eq!(
        end, plain,
        "{}: writing checkpoints changed the run",
        sc.name
    );
    for (k, f) in at.iter().zip(&files) {
        assert_eq!(
            resumed(sc, f),
            end,
            "{}: restarted at step {k} it ends elsewhere",
            sc.name
        );
    }
    end
}

#[test]
fn a_packing_restarted_at_three_moments_with_batches_pending_ends_the_same() {
    let sc = packing(&balance_sets(
        2, "rcb", "linear", "dynamic", 0.002, 0.0, 0.05,
    ));
    // Before the second, third and fourth batch; the last one mid-settling.
    let end = assert_restarts_match(&sc, &[700, 1500, 2999]);
    assert!(
        !end.events.is_empty(),
        "the dynamic scheme never rebalanced"
    );
}

#[test]
fn the_drum_restarted_while_its_mantle_turns_ends_the_same() {
    let mut s = shrink("drum");
    s.extend(balance_sets(
        3, "rcb", "linear", "frequent", 0.005, 0.0, 0.0,
    ));
    let sc = load_scene(&preset("drum"), &s).unwrap_or_else(|e| panic!("{e}"));
    assert!(!sc.phys.walls.is_empty());
    assert_restarts_match(&sc, &[3000]);
}

#[test]
fn the_silo_restarted_after_its_stopper_went_ends_the_same() {
    let mut s = shrink("silo");
    s.push("end_time=0.05".into());
    s.extend(balance_sets(
        2,
        "sfc-morton",
        "linear",
        "dynamic",
        0.004,
        0.0,
        0.05,
    ));
    let sc = load_scene(&preset("silo"), &s).unwrap_or_else(|e| panic!("{e}"));
    // The stopper's window ends at 0.02 s: step 1000 at dt = 2e-5.
    assert_restarts_match(&sc, &[1500]);
}

/// The periodic bed (`tests/periodic.rs`): particles wrapping through the faces, contacts
/// through images; restarted mid-run on 3 ranks it ends the same.
#[test]
fn a_periodic_bed_restarted_mid_run_ends_the_same() {
    let text = crate::periodic::periodic_bed().key("end_time", 0.01).toml();
    let s = balance_sets(3, "rcb", "linear", "frequent", 0.001, 0.0, 0.0);
    let sc = parse_scene("pbed.toml", &text, &s).unwrap_or_else(|e| panic!("{e}"));
    assert!(sc.phys.periodic.is_some());
    let end = assert_restarts_match(&sc, &[333, 777]);
    assert!(!end.events.is_empty());
}

#[test]
fn frequent_dynamic_and_cost_weighted_balancing_give_the_same_events_after_a_restart() {
    for s in [
        balance_sets(4, "rcb", "linear", "frequent", 0.001, 0.0, 0.0),
        balance_sets(3, "sfc-morton", "quadratic", "dynamic", 0.001, 0.0, 0.02),
        balance_sets(3, "rcb", "cost", "dynamic", 0.002, 0.0, 0.02),
        balance_sets(2, "rcb", "linear", "cost-aware", 0.002, 0.0, 0.0),
    ] {
        let sc = packing(&s);
        let end = assert_restarts_match(&sc, &[1234, 2550]);
        assert!(!end.events.is_empty(), "{s:?}: no rebalance");
    }
}

#[test]
fn a_restart_on_another_rank_count_or_partitioner_gives_the_same_physics() {
    let four = packing(&balance_sets(
        4, "rcb", "linear", "dynamic", 0.002, 0.0, 0.05,
    ));
    let one = packing(&balance_sets(1, "rcb", "linear", "none", 0.002, 0.0, 0.0));
    let dir = tempfile::tempdir().unwrap();
    let (end4, f4) = through(&four, &[1800], dir.path());
    let sub = dir.path().join("one");
    let (end1, f1) = through(&one, &[1800], &sub);
    assert_eq!(
        end4.digest, end1.digest,
        "the decomposition changed the physics"
    );
    // The 4-rank run's checkpoint on 1 rank, the 1-rank run's on 4 ranks (and on another
    // partitioner and scheme).
    assert_eq!(resumed(&one, &f4[0]).digest, end1.digest);
    assert_eq!(resumed(&four, &f1[0]).digest, end1.digest);
    let other = packing(&balance_sets(
        3,
        "metis-kway",
        "linear",
        "frequent",
        0.003,
        0.0,
        0.0,
    ));
    assert_eq!(resumed(&other, &f4[0]).digest, end1.digest);
}

#[test]
fn a_checkpoint_of_another_scene_is_refused_naming_the_keys() {
    let sc = packing(&[]);
    let dir = tempfile::tempdir().unwrap();
    let (_, files) = through(&sc, &[100], dir.path());
    let other = packing(&sets(&["materials.glass.friction=0.5", "seed=12"]));
    let e = checkpoint::load_for(&files[0], &other, true)
        .expect_err("refused")
        .to_string();
    assert!(
        e.contains("another scene")
            && e.contains("materials.glass.friction")
            && e.contains("seed")
            && e.contains(&files[0].display().to_string()),
        "{e}"
    );
    // The output, the end time and balance.* are not the scene.
    let same = packing(&sets(&[
        "end_time=0.02",
        "output.every=0.001",
        "balance.ranks=3",
    ]));
    checkpoint::load_for(&files[0], &same, false).expect("accepted");
    // Not a checkpoint at all, and a truncated one.
    let junk = dir.path().join("junk.ckpt");
    std::fs::write(&junk, b"not a checkpoint at all").unwrap();
    let e = checkpoint::load_for(&junk, &sc, false)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("not a dembal checkpoint"), "{e}");
    let bytes = std::fs::read(&files[0]).unwrap();
    std::fs::write(&junk, &bytes[..bytes.len() / 2]).unwrap();
    let e = checkpoint::load_for(&junk, &sc, false)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("unreadable body"), "{e}");
    // A checkpoint past the end.
    let short = packing(&sets(&["end_time=0.0005"]));
    let e = checkpoint::load_for(&files[0], &short, false)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("past the scene's end_time"), "{e}");
}

#[test]
fn a_checkpoint_of_another_code_version_is_refused_unless_forced() {
    let sc = packing(&balance_sets(
        2, "rcb", "linear", "frequent", 0.002, 0.0, 0.0,
    ));
    let dir = tempfile::tempdir().unwrap();
    let (end, files) = through(&sc, &[1000], dir.path());
    let mut ck = checkpoint::read(&files[0]).unwrap();
    ck.header.code_version = "0.0.0-elsewhere".into();
    let old = dir.path().join("old.ckpt");
    checkpoint::write(&old, &ck).unwrap();
    let e = checkpoint::load_for(&old, &sc, false)
        .expect_err("refused")
        .to_string();
    assert!(
        e.contains("0.0.0-elsewhere") && e.contains("--force"),
        "{e}"
    );
    let forced = checkpoint::load_for(&old, &sc, true).expect("forced");
    let mut sim = Simulation::from_checkpoint(&sc, InProcess::new(2), 1, &forced).unwrap();
    for _ in sim.dom.step..steps_in(sc.end_time, sc.phys.dt) {
        sim.step().unwrap();
    }
    assert_eq!(end_of(&mut sim), end);
}

#[test]
fn a_checkpoint_of_the_format_before_order_keys_still_restarts() {
    let sc = packing(&balance_sets(
        2, "rcb", "linear", "frequent", 0.002, 0.0, 0.0,
    ));
    let dir = tempfile::tempdir().unwrap();
    let (_, files) = through(&sc, &[1500], dir.path());
    // The older body is this one without its last field, the keys: written with none (one
    // byte, the empty list's length), that byte cut, and the older format number.
    let mut ck = checkpoint::read(&files[0]).unwrap();
    assert_eq!(ck.body.keys.len(), ck.body.domain.particles.len());
    assert!(ck.body.keys.iter().all(|&k| k != dembal::dem::NO_KEY));
    ck.body.keys.clear();
    let mut bytes = checkpoint::encode(&ck);
    assert_eq!(
        bytes.pop(),
        Some(0),
        "an empty list of keys is one zero byte"
    );
    bytes[8..12].copy_from_slice(&checkpoint::FORMAT_WITHOUT_KEYS.to_le_bytes());
    let old = dir.path().join("format-1.ckpt");
    std::fs::write(&old, &bytes).unwrap();
    let back = checkpoint::load_for(&old, &sc, false).expect("the older format reads");
    assert!(back
        .body
        .domain
        .particles
        .iter()
        .all(|p| p.key == dembal::dem::NO_KEY));
    let mut sim = Simulation::from_checkpoint(&sc, InProcess::new(2), 1, &back).unwrap();
    // The restart's sort gave every particle a key; the run goes on to its end.
    for r in &sim.dom.ranks {
        assert!(r.store.p.key.iter().all(|&k| k != dembal::dem::NO_KEY));
    }
    let at_restart = back.body.domain.particles.len();
    for _ in sim.dom.step..steps_in(sc.end_time, sc.phys.dt) {
        sim.step().unwrap();
    }
    assert!(
        sim.dom.all_states().len() > at_restart,
        "the later batches are inserted"
    );
}

/// The fields of a sampled step that are not measured seconds.
fn record_key(r: &StepRecord) -> String {
    format!(
        "{} {:?} {} {:?} {} {} {:?} {:?} {:?} {:?} {} {:?} {} {} {:?}",
        r.step,
        r.time,
        r.particles,
        r.kinetic_energy,
        r.contacts,
        r.rebuilds,
        r.weight_max,
        r.weight_mean,
        r.weight_min,
        r.weight_imbalance,
        r.ghosts,
        r.counted_s,
        r.lb_count,
        r.removed_particles,
        r.metrics
    )
}

#[test]
fn the_driver_keeps_two_checkpoints_and_a_restart_continues_its_series_and_trace() {
    let mut s = balance_sets(3, "rcb", "linear", "dynamic", 0.002, 0.0, 0.05);
    s.push("output.checkpoint_every=0.011".into());
    let sc = packing(&s);
    let dir = tempfile::tempdir().unwrap();
    let opts = |ck: &str, restart: Option<PathBuf>, trace: &str| SimOptions {
        quiet: true,
        checkpoint_dir: Some(dir.path().join(ck)),
        restart,
        trace: Some(dir.path().join(trace)),
        ..Default::default()
    };
    let full = sim::run(&sc, &opts("a", None, "a.trace")).unwrap();
    // Checkpoints at steps 1100, 2200, 3300 and 4400; the last two are kept.
    let kept: Vec<String> = [3300u64, 4400]
        .iter()
        .map(|&k| {
            checkpoint::path_for(&dir.path().join("a"), &sc.name, k)
                .display()
                .to_string()
        })
        .collect();
    assert_eq!(full.summary.checkpoints, kept);
    let on_disk: Vec<u64> = checkpoint::list(&dir.path().join("a"))
        .into_iter()
        .map(|x| x.0)
        .collect();
    assert_eq!(on_disk, [3300, 4400]);
    assert_eq!(full.summary.restarted_from_step, None);
    let first = PathBuf::from(&kept[0]);
    let again = sim::run(&sc, &opts("b", Some(first), "b.trace")).unwrap();
    assert_eq!(again.summary.restarted_from_step, Some(3300));
    assert_eq!(again.summary.state_digest, full.summary.state_digest);
    assert_eq!(
        again.summary.counted_parallel_s,
        full.summary.counted_parallel_s
    );
    // (Debug text: a metric may be NaN, which equals itself only as text.)
    assert_eq!(
        format!("{:?}", again.summary.metrics),
        format!("{:?}", full.summary.metrics)
    );
    let keys = |v: &[StepRecord]| v.iter().map(record_key).collect::<Vec<_>>();
    assert_eq!(keys(&again.steps), keys(&full.steps));
    let ev = |v: &[LbEvent]| v.iter().map(counted_event).collect::<Vec<_>>();
    assert_eq!(ev(&again.lb_events), ev(&full.lb_events));
    // The trace of the restarted run is the uninterrupted run's, byte for byte.
    assert_eq!(
        std::fs::read(dir.path().join("b.trace")).unwrap(),
        std::fs::read(dir.path().join("a.trace")).unwrap()
    );
    // The restarted run wrote the checkpoint after its start into its own folder.
    assert_eq!(
        again.summary.checkpoints,
        [checkpoint::path_for(&dir.path().join("b"), &sc.name, 4400)
            .display()
            .to_string()]
    );
}

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_dembal"))
}

/// Waits until `dir` holds a checkpoint, while `child` runs (the wait is bounded by the
/// child's progress: it fails if the child ends first).
pub(crate) fn wait_for_checkpoint(child: &mut std::process::Child, dir: &Path) -> u64 {
    let t0 = Instant::now();
    loop {
        if let Some((step, _)) = checkpoint::list(dir).pop() {
            return step;
        }
        assert!(
            child.try_wait().unwrap().is_none(),
            "the run ended before it wrote a checkpoint"
        );
        // Only a guard against a hung child, far above any run's length here.
        assert!(
            t0.elapsed() < Duration::from_secs(600),
            "no checkpoint in 600 s"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

const KILLED: &str = r#"
name = "killed"
[scenes]
packing = "scenes/packing.toml"
[set]
"output.checkpoint_every" = 0.005
"balance.ranks" = 2
"balance.scheme" = "dynamic"
"balance.every" = 0.002
"balance.threshold" = 0.05
[[matrix]]
[matrix.axes]
"neighbour.skin" = [0.0003]
"#;

/// Columns of the steps and lb_events tables that are measured seconds or say when a run
/// started.
const TIMING: &[&str] = &[
    "wall_s",
    "load_max_s",
    "load_mean_s",
    "load_min_s",
    "load_imbalance",
    "modelled_s",
    "partition_s",
    "migration_s",
    "rebuild_s",
    "started_utc",
];

pub(crate) fn untimed(df: polars::prelude::DataFrame) -> polars::prelude::DataFrame {
    let keep: Vec<String> = df
        .get_column_names()
        .iter()
        .map(|c| c.to_string())
        .filter(|c| !TIMING.contains(&c.as_str()))
        .collect();
    df.select(keep).unwrap()
}

#[test]
fn a_run_killed_mid_run_resumes_from_its_checkpoint_with_the_same_rows() {
    resumes_after(libc::SIGKILL);
}

/// As a kill, SIGUSR1 to an in-process `dembal run`: the run checkpoints, the runner exits
/// 75 saying so, and the next `dembal run` resumes it.
#[test]
fn a_run_stopped_by_sigusr1_resumes_from_its_checkpoint_with_the_same_rows() {
    resumes_after(libc::SIGUSR1);
}

/// `dembal run` stopped by `signal` once its run has a checkpoint, then run again: the run
/// resumes from its last checkpoint and ends with the rows of a run never stopped.
fn resumes_after(signal: i32) {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(dir.path().join("scenes")).unwrap();
    // 0.1 s: twenty checkpoints' worth of steps, so the kill comes long before the end.
    let scene = packing_toml().replace("end_time = 0.05", "end_time = 0.1");
    std::fs::write(dir.path().join("scenes/packing.toml"), scene).unwrap();
    let exp = dir.path().join("exp.toml");
    std::fs::write(&exp, KILLED).unwrap();
    let (killed, plain) = (dir.path().join("killed"), dir.path().join("plain"));
    let run = |out: &Path| {
        let mut c = bin();
        c.args([
            "run",
            exp.to_str().unwrap(),
            "--output",
            out.to_str().unwrap(),
        ])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
        c
    };
    let mut child = run(&killed).spawn().unwrap();
    let plan = dembal::runner::load(&exp, &[]).unwrap().plan().unwrap();
    let id = plan.runs[0].id.clone();
    let part = killed.join("parts").join(&id);
    let first = wait_for_checkpoint(&mut child, &part);
    // SAFETY: kill(2) on the child's pid.
    assert_eq!(unsafe { libc::kill(child.id() as i32, signal) }, 0);
    let out = child.wait_with_output().unwrap();
    if signal == libc::SIGUSR1 {
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert_eq!(out.status.code(), Some(75), "{stdout}");
        assert!(
            stdout.contains("stopped by SIGUSR1 with a checkpoint"),
            "{stdout}"
        );
    }
    assert!(
        !part.join("runs.parquet").exists(),
        "the run finished before the kill"
    );
    let at = checkpoint::list(&part)
        .pop()
        .expect("a checkpoint survives")
        .0;
    assert!(at >= first && at < 10_000, "checkpoint at step {at}");

    let out = run(&killed).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains("resuming from") && stderr.contains(&format!("at step {at}")),
        "{stderr}"
    );
    assert!(
        checkpoint::list(&part).is_empty(),
        "checkpoints left after the run"
    );
    let out = run(&plain).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let table = |d: &Path, t: &str| {
        dembal::results::tables::read_parquet(&d.join(format!("{t}.parquet"))).unwrap()
    };
    let runs = table(&killed, "runs");
    let resumed_at = runs.column("restarted_from_step").unwrap();
    assert_eq!(
        resumed_at.get(0).unwrap().try_extract::<u64>().unwrap(),
        at,
        "the run started over"
    );
    let digest = |d: &Path| {
        table(d, "runs")
            .column("state_digest")
            .unwrap()
            .get(0)
            .unwrap()
            .to_string()
    };
    assert_eq!(digest(&killed), digest(&plain));
    for t in ["steps", "lb_events"] {
        let (a, b) = (untimed(table(&killed, t)), untimed(table(&plain, t)));
        assert!(a.height() > 0, "{t}: no rows");
        assert!(a.equals_missing(&b), "{t} differs:\n{a}\n{b}");
    }
}

#[test]
fn sigusr1_makes_dembal_sim_checkpoint_and_exit_75_and_the_restart_ends_the_same() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("packing.toml");
    std::fs::write(
        &scene,
        packing_toml().replace("end_time = 0.05", "end_time = 0.1"),
    )
    .unwrap();
    let out_dir = dir.path().join("out");
    let set = |k: &str| ["--set".to_string(), k.to_string()];
    let mut args: Vec<String> = vec![
        "sim".into(),
        scene.to_str().unwrap().into(),
        "--json".into(),
    ];
    args.extend(set(&format!("output.dir={:?}", out_dir.to_str().unwrap())));
    args.extend(set("balance.ranks=2"));
    let mut child = bin()
        .args(&args)
        .args(set("output.checkpoint_every=0.01"))
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Signalled once it is stepping (its first periodic checkpoint is there).
    let first = wait_for_checkpoint(&mut child, &out_dir);
    // SAFETY: kill(2) on the child's pid.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGUSR1) }, 0);
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(75), "{stderr}");
    assert!(stderr.contains("interrupted by SIGUSR1"), "{stderr}");
    let (at, path) = checkpoint::list(&out_dir).pop().unwrap();
    assert!(at > first && at < 10_000, "{at} after {first}");
    let digest = |out: &std::process::Output| -> String {
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        v["state_digest"].as_str().unwrap().to_string()
    };
    let restarted = bin()
        .args(&args)
        .args(["--restart", path.to_str().unwrap(), "-q"])
        .output()
        .unwrap();
    assert!(
        restarted.status.success(),
        "{}",
        String::from_utf8_lossy(&restarted.stderr)
    );
    let plain = bin().args(&args).arg("-q").output().unwrap();
    assert!(plain.status.success());
    assert_eq!(digest(&restarted), digest(&plain));
}

/// The dense-bed bench's scene (experiments/scenes/bench-dense.toml) on a floor of `k` times
/// 8 x 8 lattice sites (k x k copies of a 20 mm square, periodic along x and y) with 6
/// layers: 384 beads a copy.
pub(crate) fn dense_bed(k: u64, end_time: f64) -> Scene {
    let (side, region) = (k as f64 * 0.02, k as f64 * 0.02 - 0.0005);
    let s = vec![
        format!("domain.max=[{side}, {side}, 0.03]"),
        format!("insertion.0.region.max=[{region}, {region}, 0.0145]"),
        format!("insertion.0.count={}", k * k * 384),
        format!("end_time={end_time}"),
    ];
    load_scene(
        &PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("experiments/scenes/bench-dense.toml"),
        &s,
    )
    .unwrap_or_else(|e| panic!("{e}"))
}

/// `sim::tile` (what benches/dense_scaling.sh times): a periodic bed, its beads fallen into
/// contact, copied 2 x 2 into the wider scene, moves on as four copies of itself. After 1 000
/// more steps every copy's bead is where the source's is, shifted by the copy's offset
/// (modulo the source's period), within 1e-9 m: a contact the copies lost or a spring of the
/// wrong sign (the contacts through the source's faces join two copies, some with their
/// pair's ends swapped) moves a bead by about 1e-6 m in that time (a tenth of its weight over
/// 1 ms). The sums run in another order in the wider box, so the bits may differ.
#[test]
fn a_tiled_periodic_bed_moves_as_copies_of_itself() {
    let (settle, more) = (60_000u64, 1_000u64);
    let src_scene = dense_bed(1, (settle + more) as f64 * 1e-6);
    let mut sim = Simulation::with_threads(&src_scene, 1).expect("simulation");
    for _ in 0..settle {
        sim.step().unwrap();
    }
    let source = sim.checkpoint(&[], None);
    let n = source.body.domain.particles.len() as u64;
    let across = source
        .body
        .domain
        .particles
        .iter()
        .flat_map(|p| p.contacts.iter().map(move |c| (p, c.0)))
        .filter(|(p, b)| {
            let q = &source.body.domain.particles[*b as usize];
            (p.pos[0] - q.pos[0]).abs() > 0.01 || (p.pos[1] - q.pos[1]).abs() > 0.01
        })
        .count();
    assert!(
        across > 10,
        "the bed should touch through its periodic faces: {across} contacts"
    );
    let wide = dense_bed(2, (1 + more) as f64 * 1e-6);
    let mut t = Simulation::with_threads(&wide, 1).expect("wide simulation");
    t.step().unwrap();
    let template = t.checkpoint(&[], None);
    let tiled = sim::tile::tile(&source, template, 2).unwrap_or_else(|e| panic!("{e}"));
    for _ in 0..more {
        sim.step().unwrap();
    }
    let want = sim.dom.all_states();
    let mut t = Simulation::from_checkpoint(&wide, InProcess::new(1), 1, &tiled)
        .expect("restart of the tiled bed");
    for _ in 0..more {
        t.step().unwrap();
    }
    let got = t.dom.all_states();
    assert_eq!(got.len() as u64, 4 * n);
    let mut worst: f64 = 0.0;
    for g in &got {
        let (c, i) = (g.id / n, (g.id % n) as usize);
        let s = &want[i];
        assert_eq!(s.id, i as u64);
        let shift = [(c / 2) as f64 * 0.02, (c % 2) as f64 * 0.02, 0.0];
        for (a, off) in shift.iter().enumerate() {
            let mut d = g.pos[a] - s.pos[a] - off;
            if a < 2 {
                d -= 0.02 * (d / 0.02).round();
            }
            worst = worst.max(d.abs());
        }
    }
    assert!(
        worst < 1e-9,
        "a copy's bead is {worst:e} m from the source's"
    );
}
