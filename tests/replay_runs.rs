//! Experiment matrices over a trace: a `[scenes]` entry `{ replay = "bed.trace" }` runs its
//! matrix through `replay::replay` instead of simulating. The rows (mode, parameters, the
//! counted time bit for bit equal to a direct replay, the replayed balancing events, no steps
//! rows) sit in the same tables as a simulated run's, the report reads them, a second run
//! skips them, their ids follow the trace's bytes, and what a replay cannot change is refused
//! before anything runs, naming the key.

use dembal::config::ConfigError;
use dembal::cost::CostModel;
use dembal::results::frame::{num_or_none, text_or};
use dembal::results::tables::read_parquet;
use dembal::runner::spec::{self, RunKind};
use dembal::runner::{execute, ExecOptions};
use std::collections::BTreeMap;
use std::path::Path;

use crate::counted::{record, sets};
use crate::runner::small_scene;

/// The experiment: every partitioner x scheme x two rank counts replayed on the bed's trace,
/// and one simulated run of a small packing beside them (the tables mix both modes).
fn experiment() -> String {
    let partitioners: Vec<String> = partitioners::NAMES
        .iter()
        .map(|p| format!("\"{p}\""))
        .collect();
    format!(
        r#"
name = "replays"
[scenes]
bed = {{ replay = "bed.trace" }}
small = "scenes/small.toml"
[set]
"balance.every" = 0.002
"balance.at" = 0.005
"balance.threshold" = 0.3
[[matrix]]
name = "replay"
[matrix.axes]
case = ["bed"]
"balance.partitioner" = [{}]
"balance.scheme" = ["none", "once", "frequent", "dynamic"]
"balance.ranks" = [2, 4]
[[matrix]]
name = "sim"
[matrix.axes]
case = ["small"]
"balance.ranks" = [2]
"#,
        partitioners.join(", ")
    )
}

const REPLAYS: usize = 4 * 2 * 5;

/// A folder with the bed's trace (1 000 steps on one rank, intervals of 0.5 ms), the small
/// packing scene and the experiment file.
fn setup() -> (tempfile::TempDir, std::path::PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    record(
        dir.path(),
        &["end_time=0.01", "balance.scheme=\"none\""],
        Some(0.0005),
    );
    std::fs::create_dir_all(dir.path().join("scenes")).unwrap();
    std::fs::write(
        dir.path().join("scenes/small.toml"),
        small_scene("small", 20, 0.01),
    )
    .unwrap();
    let path = dir.path().join("exp.toml");
    std::fs::write(&path, experiment()).unwrap();
    (dir, path)
}

fn quiet() -> ExecOptions {
    ExecOptions {
        jobs: 2,
        threads: None,
        fail_fast: false,
        quiet: true,
    }
}

/// Run id by (case, params) of the experiment at `path`.
fn ids(path: &Path) -> BTreeMap<String, String> {
    let plan = spec::load(path, &[]).unwrap().plan().unwrap();
    plan.runs
        .iter()
        .map(|r| (r.params_json(), r.id.clone()))
        .collect()
}

#[test]
fn a_matrix_over_a_trace_replays_into_the_tables() {
    let (d, path) = setup();
    let mut exp = spec::load(&path, &[]).unwrap();
    exp.output = d.path().join("res");
    let plan = exp.plan().unwrap();
    assert_eq!(plan.runs.len(), REPLAYS + 1);
    let replays = plan
        .runs
        .iter()
        .filter(|r| matches!(r.kind, RunKind::Replay(_)))
        .count();
    assert_eq!(replays, REPLAYS);
    assert!(plan
        .runs
        .iter()
        .any(|r| r.sim_command().starts_with("dembal replay ")));

    let out = execute(&exp, &plan, &quiet()).unwrap();
    assert!(out.all_passed(), "{:?}", out.failed);
    assert_eq!((out.passed, out.skipped), (REPLAYS + 1, 0));

    let runs = read_parquet(&exp.output.join("runs.parquet")).unwrap();
    for col in [
        "run_id",
        "config_id",
        "mode",
        "case",
        "balance_partitioner",
        "balance_scheme",
        "balance_ranks",
        "balance_every",
        "balance_at",
        "balance_threshold",
        "params",
        "scene_file",
        "sim_command",
        "counted_parallel_s",
        "counted_lb_s",
        "lb_count",
        "lb_time_s",
        "imbalance_mean",
        "imbalance_max",
        "migrated_particles",
        "ranks",
        "partitioner",
        "steps",
        "lb_partition_measured_s",
        "replay_wall_s",
        "run_wall_s",
        "finished_utc",
    ]
    .iter()
    .chain(crate::runner::PROVENANCE)
    {
        assert!(
            runs.column(col).is_ok(),
            "runs has no column {col}: {:?}",
            runs.get_column_names()
        );
    }
    assert_eq!(runs.height(), REPLAYS + 1);
    let mode = text_or(&runs, "mode", "");
    let case = text_or(&runs, "case", "");
    let run_id = text_or(&runs, "run_id", "");
    let part = text_or(&runs, "balance_partitioner", "");
    let scheme = text_or(&runs, "balance_scheme", "");
    let ranks = num_or_none(&runs, "balance_ranks");
    let counted = num_or_none(&runs, "counted_parallel_s");
    let lb_count = num_or_none(&runs, "lb_count");
    let modelled = num_or_none(&runs, "modelled_parallel_s");
    let t = dembal::trace::file::read(&d.path().join("bed.trace")).unwrap();
    let model = CostModel::default_model();
    let mut replay_ids = Vec::new();
    let mut events_expected = 0.0;
    for i in 0..runs.height() {
        if case[i] == "small" {
            assert_eq!(mode[i], "sim");
            assert!(modelled[i].is_some_and(|m| m > 0.0));
            continue;
        }
        assert_eq!(mode[i], "replay", "row {i}");
        // A replay has no measured time: the column is the simulated row's, null here.
        assert_eq!(modelled[i], None);
        let s = sets(&[
            &format!("balance.partitioner=\"{}\"", part[i]),
            &format!("balance.scheme=\"{}\"", scheme[i]),
            &format!("balance.ranks={}", ranks[i].unwrap()),
            "balance.every=0.002",
            "balance.at=0.005",
            "balance.threshold=0.3",
        ]);
        let scene = dembal::replay::scene_of(&t, "bed.trace", &s).unwrap();
        let direct = dembal::replay::replay(&t, &scene.balance, &model)
            .unwrap()
            .summary;
        assert_eq!(
            counted[i].unwrap().to_bits(),
            direct.counted_parallel_s.to_bits(),
            "{} {} R={:?}",
            part[i],
            scheme[i],
            ranks[i]
        );
        assert_eq!(lb_count[i], Some(direct.lb_count as f64));
        events_expected += direct.lb_count as f64;
        replay_ids.push(run_id[i].clone());
    }
    assert_eq!(replay_ids.len(), REPLAYS);
    assert!(events_expected > 0.0, "no replayed configuration balanced");

    // lb_events: the replayed events, one row each; steps: the simulated run's only.
    let events = read_parquet(&exp.output.join("lb_events.parquet")).unwrap();
    let ev_ids = text_or(&events, "run_id", "");
    let replayed_events = ev_ids.iter().filter(|id| replay_ids.contains(id)).count();
    assert_eq!(replayed_events as f64, events_expected);
    assert!(events.column("counted_s").is_ok() && events.column("git_commit").is_ok());
    let steps = read_parquet(&exp.output.join("steps.parquet")).unwrap();
    let step_ids = text_or(&steps, "run_id", "");
    assert!(!step_ids.is_empty());
    assert!(step_ids.iter().all(|id| !replay_ids.contains(id)));

    // The report reads the mixed table (by the counted time, the one both modes have).
    let md = dembal::results::report::report(&exp.output).unwrap();
    assert!(md.contains("counted_parallel_s"), "{md}");
    assert!(md.contains("| balance_partitioner"), "{md}");

    // A second run has nothing to do.
    let plan = exp.plan().unwrap();
    let again = execute(&exp, &plan, &quiet()).unwrap();
    assert_eq!((again.skipped, again.passed), (REPLAYS + 1, 0));
    assert_eq!(again.merged.runs, REPLAYS + 1);
}

#[test]
fn replay_ids_follow_the_trace_bytes_and_the_balance_keys() {
    let (d, path) = setup();
    let before = ids(&path);
    assert_eq!(before.len(), REPLAYS + 1);
    assert_eq!(ids(&path), before, "the same trace and keys: the same ids");
    // Another balance value: another id for the runs it changes.
    let plan = spec::load(&path, &["set.balance.threshold=0.5".into()])
        .unwrap()
        .plan()
        .unwrap();
    let changed: Vec<&str> = plan.runs.iter().map(|r| r.id.as_str()).collect();
    assert!(changed.iter().all(|id| !before.values().any(|b| b == id)));

    // A cost file: its bytes are part of the replay ids (the sweep is priced by it).
    let cost = d.path().join("cost.toml");
    std::fs::copy(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/cost/default.toml"),
        &cost,
    )
    .unwrap();
    let priced = spec::load(&path, &["scenes.bed.cost_model=\"cost.toml\"".into()])
        .unwrap()
        .plan()
        .unwrap();
    let replayed: Vec<&dembal::runner::RunSpec> = priced
        .runs
        .iter()
        .filter(|r| matches!(r.kind, RunKind::Replay(_)))
        .collect();
    assert_eq!(replayed.len(), REPLAYS);
    assert!(replayed
        .iter()
        .all(|r| !before.values().any(|b| *b == r.id)));
    assert!(replayed[0].sim_command().contains("--cost-model"));

    // The same header and the same size, one count apart: every replay id changes, the
    // simulated run's stays.
    let file = d.path().join("bed.trace");
    let size = std::fs::metadata(&file).unwrap().len();
    let mut t = dembal::trace::file::read(&file).unwrap();
    // A varint grows a byte only when the value reaches a power of 128.
    let cell = t
        .intervals
        .last_mut()
        .unwrap()
        .cells
        .values_mut()
        .find(|c| c.particle_steps > 0 && c.particle_steps % 128 != 127)
        .expect("an occupied cell");
    cell.particle_steps += 1;
    dembal::trace::file::write(&file, &t).unwrap();
    assert_eq!(std::fs::metadata(&file).unwrap().len(), size);
    let after = ids(&path);
    for (k, id) in &after {
        if k.contains("\"small\"") {
            assert_eq!(id, &before[k]);
        } else {
            assert_ne!(id, &before[k], "{k}");
        }
    }
}

fn plan_err(path: &Path, set: &[&str]) -> ConfigError {
    let s: Vec<String> = set.iter().map(|s| s.to_string()).collect();
    match spec::load(path, &s).and_then(|e| e.plan()) {
        Ok(_) => panic!("expected an error for {set:?}"),
        Err(e) => e,
    }
}

#[test]
fn a_replay_scene_refuses_what_would_be_another_trajectory() {
    let (d, path) = setup();
    // A non-balance axis, a non-balance key for every run, the trace's grid.
    for (set, key) in [
        ("matrix.0.axes.dt=[1e-5, 2e-5]", "dt"),
        ("set.end_time=0.005", "end_time"),
        ("set.balance.cell_size=0.004", "balance.cell_size"),
        ("matrix.0.include=[{ case = \"bed\", seed = 3 }]", "seed"),
    ] {
        let e = plan_err(&path, &[set]);
        assert_eq!(e.key, key, "{set}: {e}");
        let text = e.to_string();
        assert!(
            text.contains("exp.toml") && text.contains("bed.trace"),
            "{text}"
        );
        assert!(e.message.contains("replay"), "{e}");
    }
    // Balancing times off the trace's interval ends, refused at planning.
    let e = plan_err(&path, &["set.balance.every=0.0012"]);
    assert_eq!(e.key, "balance.every", "{e}");
    assert!(
        e.message.contains("multiples of the trace's interval"),
        "{e}"
    );
    let e = plan_err(
        &path,
        &[
            "set.balance.at=0.0012",
            "matrix.0.axes.balance.scheme=[\"once\"]",
        ],
    );
    assert_eq!(e.key, "balance.at", "{e}");
    // A missing trace, an unknown key of a scene table.
    let e = plan_err(&path, &["scenes.bed.replay=\"missing.trace\""]);
    assert_eq!(e.key, "scenes.bed.replay", "{e}");
    let e = plan_err(&path, &["scenes.bed.trace=\"bed.trace\""]);
    assert_eq!(e.key, "scenes.bed.trace", "{e}");
    // A file that is not a trace.
    std::fs::write(d.path().join("x.trace"), b"not a trace").unwrap();
    let e = plan_err(&path, &["scenes.bed.replay=\"x.trace\""]);
    assert!(e.to_string().contains("not a dembal trace"), "{e}");
}

/// Replays sharing a cut cache (what a plan's runs do) give every figure and every event of
/// replays without one, bit for bit, whatever order they run in; and the cache is used: the
/// unit-weight start and the rebalances at shared check times are computed once.
#[test]
fn shared_cuts_change_no_figure() {
    use dembal::balance::cuts::CutCache;
    use std::sync::Arc;
    let (d, _) = setup();
    let t = dembal::trace::file::read(&d.path().join("bed.trace")).unwrap();
    let model = CostModel::default_model();
    let cuts = Arc::new(CutCache::default());
    let mut configs = Vec::new();
    for p in partitioners::NAMES {
        for scheme in ["dynamic", "frequent", "once", "none"] {
            for weight in ["linear", "quadratic"] {
                configs.push(sets(&[
                    &format!("balance.partitioner=\"{p}\""),
                    &format!("balance.scheme=\"{scheme}\""),
                    &format!("balance.weight=\"{weight}\""),
                    "balance.ranks=4",
                    "balance.every=0.002",
                    "balance.at=0.004",
                    "balance.threshold=0.1",
                ]));
            }
        }
    }
    let mut rebalances = 0;
    for s in &configs {
        let scene = dembal::replay::scene_of(&t, "bed.trace", s).unwrap();
        let plain = dembal::replay::replay(&t, &scene.balance, &model).unwrap();
        let shared =
            dembal::replay::replay_with_cuts(&t, &scene.balance, &model, Some(&cuts)).unwrap();
        let (a, b) = (&plain.summary, &shared.summary);
        assert_eq!(
            a.counted_parallel_s.to_bits(),
            b.counted_parallel_s.to_bits(),
            "{s:?}"
        );
        assert_eq!(a.imbalance_max.to_bits(), b.imbalance_max.to_bits());
        assert_eq!(a.migrated_particles, b.migrated_particles);
        assert_eq!(a.lb_count, b.lb_count, "{s:?}");
        for (x, y) in plain.lb_events.iter().zip(&shared.lb_events) {
            assert_eq!((x.step, x.moved_cells), (y.step, y.moved_cells), "{s:?}");
            assert_eq!(x.imbalance_after.to_bits(), y.imbalance_after.to_bits());
            assert_eq!(x.counted_s.to_bits(), y.counted_s.to_bits());
        }
        rebalances += a.lb_count;
    }
    let st = cuts.stats();
    // One start per partitioner, the rest shared: "once" at 4 ms and dynamic's rebalances fall
    // on frequent's check times with the same weights.
    assert!(rebalances > 20, "too few rebalances to test: {rebalances}");
    assert!(
        st.hits as usize >= configs.len() - partitioners::NAMES.len(),
        "{st:?}"
    );
    assert_eq!(
        st.hits + st.misses,
        (configs.len() + rebalances) as u64,
        "{st:?}"
    );
}
