//! The experiment runner: matrix expansion, run identity, resume after a kill, failures,
//! bad experiment files. Small scenes in temporary folders; the binary where exit codes and
//! kills matter.

use dembal::runner::spec::{self, PlannedRun};
use dembal::runner::{execute, ExecOptions};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::scenes::{insertion, Material, SceneToml, Table};

/// A small packing: `count` spheres of 2 mm falling into a 30 mm box.
pub fn small_scene(name: &str, count: usize, end_time: f64) -> String {
    SceneToml::new(name, 1e-5, end_time)
        .key("case", "packing")
        .key("seed", 7)
        .key("allow_unsafe_dt", false)
        .domain([-0.015, -0.015, 0.0], [0.015, 0.015, 0.04])
        .material("glass", Material::new(1000.0, 1.0e6, 0.9, 0.3))
        .named_box_walls("box", "glass")
        .table(
            insertion(
                [-0.014, -0.014, 0.002],
                [0.014, 0.014, 0.038],
                count,
                "glass",
            )
            .key("diameter", 0.002)
            // No jitter: on the sparse lattice of a few particles it can push one
            // through a wall.
            .key("jitter", 0.0),
        )
        .table(Table::new("[output]").key("every", 0.002))
        .toml()
}

/// A temporary folder with `scenes/small.toml` and `exp.toml` (the given experiment text).
pub fn setup(exp: &str, count: usize, end_time: f64) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(dir.path().join("scenes")).unwrap();
    std::fs::write(
        dir.path().join("scenes/small.toml"),
        small_scene("small", count, end_time),
    )
    .unwrap();
    let path = dir.path().join("exp.toml");
    std::fs::write(&path, exp).unwrap();
    (dir, path)
}

fn v(s: &str) -> toml::Value {
    toml::from_str::<toml::Table>(&format!("v = {s}"))
        .unwrap()
        .remove("v")
        .unwrap()
}

fn planned(matrix: &str, case: &str, params: &[(&str, &str)], repeat: u32) -> PlannedRun {
    let params: BTreeMap<String, toml::Value> =
        params.iter().map(|(k, x)| (k.to_string(), v(x))).collect();
    PlannedRun {
        matrix: matrix.into(),
        case: case.into(),
        params,
        repeat,
    }
}

fn key(p: &PlannedRun) -> String {
    format!("{} {} {:?} {}", p.matrix, p.case, p.params, p.repeat)
}

fn sorted(mut v: Vec<PlannedRun>) -> Vec<PlannedRun> {
    v.sort_by_key(key);
    v
}

const EXPANSION: &str = r#"
name = "expansion"
[scenes]
a = "scenes/small.toml"
b = "scenes/small.toml"

[[matrix]]
name = "m"
[matrix.axes]
case = ["a", "b"]
dt = [1e-5, 2e-5]
[[matrix.zip]]
"neighbour.skin" = [0.0002, 0.0004]
end_time = [0.01, 0.02]
[[matrix.exclude]]
case = "b"
dt = 2e-5
[[matrix.include]]
case = "a"
dt = 5e-6

[[matrix]]
name = "r"
repeats = 2
[matrix.axes]
output.every = [0.001]
"#;

#[test]
fn expansion_product_zip_exclude_include_repeats() {
    let (_d, path) = setup(EXPANSION, 10, 0.01);
    let exp = spec::load(&path, &[]).unwrap();
    let got = sorted(exp.expand());
    let mut want = Vec::new();
    for case in ["a", "b"] {
        for dt in ["1e-5", "2e-5"] {
            if case == "b" && dt == "2e-5" {
                continue;
            }
            for (skin, end) in [("0.0002", "0.01"), ("0.0004", "0.02")] {
                want.push(planned(
                    "m",
                    case,
                    &[("dt", dt), ("neighbour.skin", skin), ("end_time", end)],
                    0,
                ));
            }
        }
    }
    want.push(planned("m", "a", &[("dt", "5e-6")], 0));
    for case in ["a", "b"] {
        for r in 0..2 {
            want.push(planned("r", case, &[("output.every", "0.001")], r));
        }
    }
    assert_eq!(got.len(), 11);
    assert_eq!(got, sorted(want));

    // Scenes a and b are the same file: the product rows of a and b resolve to the same ids and
    // are dropped as duplicates; repeats differ by seed (seed_mode = "vary").
    let plan = exp.plan().unwrap();
    assert_eq!(plan.runs.len() + plan.duplicates, 11);
    assert_eq!(plan.duplicates, 2 + 2);
    let seeds: Vec<u64> = plan
        .runs
        .iter()
        .filter(|r| r.matrix == "r")
        .map(|r| r.seed)
        .collect();
    assert_eq!(seeds, vec![7, 8]);
    assert!(plan
        .runs
        .iter()
        .all(|r| r.id.len() == 12 && r.id.chars().all(|c| c.is_ascii_hexdigit())));
    let rep: Vec<&dembal::runner::RunSpec> = plan.runs.iter().filter(|r| r.matrix == "r").collect();
    assert_eq!(rep[0].config_id, rep[1].config_id);
    assert_ne!(rep[0].id, rep[1].id);
}

#[test]
fn fixed_seed_mode_and_set_override() {
    let exp_text = "name = \"s\"\nseed_mode = \"fixed\"\nrepeats = 3\n[scenes]\nsmall = \"scenes/small.toml\"\n[[matrix]]\n[matrix.axes]\n\"neighbour.skin\" = [0.0002, 0.0004]\n";
    let (_d, path) = setup(exp_text, 10, 0.01);
    let plan = spec::load(&path, &[]).unwrap().plan().unwrap();
    assert_eq!(plan.runs.len(), 6);
    assert!(plan.runs.iter().all(|r| r.seed == 7));
    // --set edits the experiment document: both spellings of an axis key are one key.
    let sets = vec![
        "matrix.0.axes.neighbour.skin=[0.0003]".to_string(),
        "repeats=1".into(),
        "set.end_time=0.005".into(),
    ];
    let plan = spec::load(&path, &sets).unwrap().plan().unwrap();
    assert_eq!(plan.runs.len(), 1);
    assert_eq!(plan.runs[0].scene.end_time, 0.005);
    assert_eq!(plan.runs[0].scene.phys.skin, 0.0003);
    assert!(plan.runs[0]
        .sim_command()
        .contains("--set 'neighbour.skin=0.0003'"));
}

#[test]
fn run_ids_do_not_depend_on_axis_or_key_order() {
    let a = "name = \"h\"\n[scenes]\nsmall = \"scenes/small.toml\"\n[[matrix]]\n[matrix.axes]\ndt = [1e-5, 2e-5]\n\"neighbour.skin\" = [0.0002, 0.0004]\n";
    let b = "[[matrix]]\naxes.neighbour.skin = [0.0004, 0.0002]\naxes.dt = [2e-5, 0.00001]\n[scenes]\nsmall = \"scenes/small.toml\"\n[set]\n";
    let b = format!("name = \"h\"\n{b}");
    let (_d, pa) = setup(a, 10, 0.01);
    let ids = |path: &Path| -> BTreeMap<String, String> {
        let plan = spec::load(path, &[]).unwrap().plan().unwrap();
        plan.runs
            .iter()
            .map(|r| (r.params_json(), r.id.clone()))
            .collect()
    };
    let ia = ids(&pa);
    std::fs::write(&pa, b).unwrap();
    let ib = ids(&pa);
    assert_eq!(ia.len(), 4);
    assert_eq!(ia, ib);
    // The scene file with its tables and keys in another order: the same ids.
    let scene = small_scene("small", 10, 0.01);
    let (head, rest) = scene.split_once("\n[domain]").unwrap();
    let mut lines: Vec<&str> = head.lines().collect();
    lines.reverse();
    let reordered = format!(
        "[output]\nevery = 0.002\n\n[domain]{}\n",
        rest.replace("[output]\nevery = 0.002\n", "")
    );
    let reordered = format!("{}\n{}", lines.join("\n"), reordered);
    std::fs::write(pa.parent().unwrap().join("scenes/small.toml"), reordered).unwrap();
    assert_eq!(ids(&pa), ia);
    // A different value: a different id.
    std::fs::write(
        pa.parent().unwrap().join("scenes/small.toml"),
        small_scene("small", 11, 0.01),
    )
    .unwrap();
    assert!(ids(&pa).values().all(|id| !ia.values().any(|x| x == id)));
}

fn load_err(exp_text: &str) -> dembal::config::ConfigError {
    let (_d, path) = setup(exp_text, 10, 0.01);
    match spec::load(&path, &[]).and_then(|e| e.plan()) {
        Ok(_) => panic!("expected an error for:\n{exp_text}"),
        Err(e) => e,
    }
}

const HEAD: &str = "name = \"bad\"\n[scenes]\nsmall = \"scenes/small.toml\"\n";

#[test]
fn bad_experiment_files_name_the_key() {
    let e = load_err(&format!(
        "{HEAD}[[matrix]]\n[matrix.axes]\nnosuch = [1, 2]\n"
    ));
    assert_eq!(e.key, "nosuch", "{e}");
    assert!(e.to_string().contains("exp.toml"), "{e}");

    let e = load_err(&format!(
        "{HEAD}[[matrix]]\n[matrix.axes]\n\"balance.partitioner\" = [\"sfc-morton\", \"nope\"]\n"
    ));
    assert_eq!(e.key, "balance.partitioner", "{e}");
    assert!(e.message.contains("nope"), "{e}");

    let e = load_err(&format!("{HEAD}[[matrix]]\nname = \"empty\"\n"));
    assert_eq!(e.key, "matrix.0", "{e}");
    let e = load_err(HEAD);
    assert_eq!(e.key, "matrix", "{e}");

    let e = load_err(&format!(
        "nosuch_top = 1\n{HEAD}[[matrix]]\n[matrix.axes]\ndt = [1e-5]\n"
    ));
    assert_eq!(e.key, "nosuch_top", "{e}");

    let e = load_err(&format!("{HEAD}[[matrix]]\n[matrix.axes]\ndt = 1e-5\n"));
    assert_eq!(e.key, "matrix.0.axes.dt", "{e}");
    let e = load_err(&format!(
        "{HEAD}[[matrix]]\n[[matrix.zip]]\ndt = [1e-5, 2e-5]\nend_time = [0.01]\n"
    ));
    assert_eq!(e.key, "matrix.0.zip.0.end_time", "{e}");
    let e = load_err(&format!(
        "{HEAD}[[matrix]]\n[matrix.axes]\ndt = [1e-5]\n[[matrix.exclude]]\nend_time = 0.01\n"
    ));
    assert_eq!(e.key, "matrix.0.exclude.0.end_time", "{e}");
    let e = load_err(&format!(
        "{HEAD}[[matrix]]\n[matrix.axes]\ncase = [\"small\", \"other\"]\n"
    ));
    assert_eq!(e.key, "matrix.0.axes.case", "{e}");
    let e = load_err("name = \"bad\"\n[scenes]\nsmall = \"scenes/missing.toml\"\n[[matrix]]\n[matrix.axes]\ndt = [1e-5]\n");
    assert_eq!(e.key, "scenes.small", "{e}");
    // An unsafe value is caught before anything runs, naming the scene key.
    let e = load_err(&format!(
        "{HEAD}[[matrix]]\n[matrix.axes]\ndt = [1e-5, 1e-2]\n"
    ));
    assert_eq!(e.key, "dt", "{e}");
}

/// The table `dir/NAME.parquet`, which must have every one of `columns`.
/// The provenance columns every row carries.
pub(crate) const PROVENANCE: &[&str] = &[
    "git_commit",
    "git_dirty",
    "host",
    "cpu",
    "dembal_version",
    "started_utc",
];

fn table_with(dir: &Path, name: &str, columns: &[&str]) -> polars::prelude::DataFrame {
    let path = dir.join(format!("{name}.parquet"));
    let df = dembal::results::tables::read_parquet(&path).unwrap();
    for c in columns {
        assert!(
            df.column(c).is_ok(),
            "{name} has no column {c}: {:?}",
            df.get_column_names()
        );
    }
    df
}

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_dembal"))
}

/// Runs `dembal run` to the end; returns (success, stdout, stderr).
fn run_bin(args: &[&str]) -> (bool, String, String) {
    let out = bin()
        .arg("run")
        .args(args)
        .stdin(Stdio::null())
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).to_string(),
        String::from_utf8_lossy(&out.stderr).to_string(),
    )
}

fn all_files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    if let Ok(rd) = std::fs::read_dir(dir) {
        for e in rd.flatten() {
            let p = e.path();
            if p.is_dir() {
                out.extend(all_files(&p));
            } else {
                out.push(p);
            }
        }
    }
    out
}

const RESUME: &str = r#"
name = "resume"
output = "out"
[scenes]
small = "scenes/small.toml"
[[matrix]]
[matrix.axes]
"neighbour.skin" = [0.0002, 0.0003, 0.0004, 0.0005, 0.0006]
"#;

#[test]
fn resume_after_kill_skips_finished_runs() {
    let (d, path) = setup(RESUME, 600, 0.2);
    let out = d.path().join("out");
    let exp = path.to_str().unwrap();
    let mut child = bin()
        .args(["run", exp, "--jobs", "1", "--output", out.to_str().unwrap()])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    let mut lock_tried = false;
    loop {
        // The folder lock between two real processes: once the first has written its
        // manifest (after taking the lock), a second `dembal run` on the folder is refused
        // at once and leaves the first one's files alone.
        if !lock_tried && out.join("manifest.json").is_file() {
            let (ok, _, stderr) = run_bin(&[exp, "--output", out.to_str().unwrap()]);
            assert!(!ok, "a second run on a locked folder must fail");
            assert!(
                stderr.contains("another `dembal run` is using") && stderr.contains(".lock"),
                "{stderr}"
            );
            lock_tried = true;
        }
        let finished = dembal::results::tables::finished_parts(&out);
        if !finished.is_empty() {
            break;
        }
        assert!(
            child.try_wait().unwrap().is_none(),
            "the run ended before it could be killed"
        );
        // Bounded by the child's progress (it ends, or it finishes a run); the time limit
        // only turns a hang into a failure, generous because a run of this scene that takes
        // seconds on a quiet machine has taken minutes on a loaded two-core one.
        assert!(
            t0.elapsed() < Duration::from_secs(1800),
            "no run finished in 30 minutes: hung?"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(lock_tried, "the lock was tried while the first run held it");
    child.kill().unwrap();
    child.wait().unwrap();
    let finished = dembal::results::tables::finished_parts(&out);
    assert!(
        !finished.is_empty() && finished.len() < 5,
        "killed too late: {finished:?}"
    );
    // No corrupt file: everything under a final name reads back; parts of finished runs are whole.
    for f in all_files(&out) {
        let name = f.to_string_lossy().to_string();
        if name.ends_with(".parquet") {
            dembal::results::tables::read_parquet(&f).unwrap_or_else(|e| panic!("{name}: {e}"));
        } else if name.ends_with(".json") {
            serde_json::from_str::<serde_json::Value>(&std::fs::read_to_string(&f).unwrap())
                .unwrap();
        }
    }
    for id in &finished {
        for t in ["runs", "steps", "lb_events"] {
            let df = dembal::results::tables::read_parquet(
                &out.join("parts").join(id).join(format!("{t}.parquet")),
            )
            .unwrap();
            if t == "runs" {
                assert_eq!(df.height(), 1);
            }
        }
    }
    let mtime = |id: &str| {
        std::fs::metadata(out.join("parts").join(id).join("runs.parquet"))
            .unwrap()
            .modified()
            .unwrap()
    };
    let before: Vec<_> = finished.iter().map(|id| mtime(id)).collect();

    let (ok, stdout, stderr) = run_bin(&[exp, "--jobs", "2", "--output", out.to_str().unwrap()]);
    assert!(ok, "{stdout}\n{stderr}");
    assert!(
        stdout.contains(&format!("{} finished before", finished.len())),
        "{stdout}"
    );
    assert!(
        stdout.contains(&format!("{} passed, 0 failed", 5 - finished.len())),
        "{stdout}"
    );
    let after: Vec<_> = finished.iter().map(|id| mtime(id)).collect();
    assert_eq!(before, after, "finished runs were redone");
    assert_eq!(dembal::results::tables::finished_parts(&out).len(), 5);
    let runs = dembal::results::tables::read_parquet(&out.join("runs.parquet")).unwrap();
    assert_eq!(runs.height(), 5);
    assert!(all_files(&out)
        .iter()
        .all(|f| !f.to_string_lossy().ends_with(".tmp")));
    // A third invocation has nothing to do.
    let (ok, stdout, _) = run_bin(&[exp, "--output", out.to_str().unwrap()]);
    assert!(
        ok && stdout.contains("5 finished before, 0 passed"),
        "{stdout}"
    );
}

const FAILING: &str = r#"
name = "failing"
[scenes]
small = "scenes/small.toml"
[[matrix]]
[matrix.axes]
# 0.05 m/s is reached after 5 ms of free fall: the runaway check stops that run.
"safety.max_speed" = [10.0, 0.05, 20.0]
"#;

#[test]
fn a_failing_run_does_not_stop_the_others_and_is_retried() {
    let (d, path) = setup(FAILING, 40, 0.02);
    let out = d.path().join("out");
    let args = [
        path.to_str().unwrap(),
        "--jobs",
        "2",
        "--output",
        out.to_str().unwrap(),
    ];
    let (ok, stdout, stderr) = run_bin(&args);
    assert!(
        !ok,
        "the exit code must say a run failed\n{stdout}\n{stderr}"
    );
    assert!(stdout.contains("2 passed, 1 failed"), "{stdout}");
    assert!(
        stderr.contains("FAILED"),
        "the failure is printed when it happens: {stderr}"
    );
    let failed: Vec<PathBuf> = all_files(&out.join("failed"));
    assert_eq!(failed.len(), 1);
    let marker: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&failed[0]).unwrap()).unwrap();
    assert!(
        marker["error"].as_str().unwrap().contains("numerical"),
        "{marker}"
    );
    assert_eq!(marker["params"]["safety.max_speed"], 0.05);
    let runs = dembal::results::tables::read_parquet(&out.join("runs.parquet")).unwrap();
    assert_eq!(runs.height(), 2, "a failed run is never a result");
    let id = marker["run_id"].as_str().unwrap();
    assert!(!dembal::results::tables::finished_parts(&out).contains(&id.to_string()));

    // Next time: the two passing runs are skipped, the failed one is tried again (and fails).
    let (ok, stdout, _) = run_bin(&args);
    assert!(!ok);
    assert!(
        stdout.contains("2 finished before, 0 passed, 1 failed"),
        "{stdout}"
    );

    // --fail-fast on a fresh folder: stops starting runs after the first failure.
    let out2 = d.path().join("out2");
    let (ok, stdout, _) = run_bin(&[
        path.to_str().unwrap(),
        "--jobs",
        "1",
        "--fail-fast",
        "--output",
        out2.to_str().unwrap(),
        "--set",
        "matrix.0.axes.safety.max_speed=[0.05, 10.0, 20.0]",
    ]);
    assert!(!ok);
    assert!(
        stdout.contains("0 passed, 1 failed, 2 not started"),
        "{stdout}"
    );
}

#[test]
fn tables_report_and_dry_run() {
    let exp_text = "name = \"tables\"\nrepeats = 2\n[scenes]\nsmall = \"scenes/small.toml\"\n[[matrix]]\n[matrix.axes]\n\"neighbour.skin\" = [0.0002, 0.0004]\n";
    let (d, path) = setup(exp_text, 20, 0.01);
    let mut exp = spec::load(&path, &[]).unwrap();
    exp.output = d.path().join("res");
    let plan = exp.plan().unwrap();
    let listing = dembal::runner::listing(&exp, &plan);
    assert_eq!(
        listing.lines().filter(|l| l.contains(" todo ")).count(),
        4,
        "{listing}"
    );
    let out = execute(
        &exp,
        &plan,
        &ExecOptions {
            jobs: 2,
            threads: None,
            fail_fast: false,
            quiet: true,
        },
    )
    .unwrap();
    assert!(out.all_passed());
    assert_eq!((out.merged.runs, out.merged.lb_events), (4, 0));
    let runs = table_with(
        &exp.output,
        "runs",
        &[
            "run_id",
            "config_id",
            "case",
            "repeat",
            "seed",
            "neighbour_skin",
            "params",
            "wall_s",
            "particles",
        ]
        .into_iter()
        .chain(PROVENANCE.iter().copied())
        .collect::<Vec<_>>(),
    );
    assert!(runs
        .get_column_names()
        .iter()
        .any(|c| c.starts_with("metric_")));
    let steps = dembal::results::tables::read_parquet(&exp.output.join("steps.parquet")).unwrap();
    assert!(
        steps.height() >= 4 * 5
            && steps.column("run_id").is_ok()
            && steps.column("git_commit").is_ok()
    );
    table_with(&exp.output, "lb_events", &["imbalance_before"]);
    let listing = dembal::runner::listing(&exp, &plan);
    assert_eq!(
        listing.lines().filter(|l| l.contains(" done ")).count(),
        4,
        "{listing}"
    );

    let md = dembal::results::report::report(&exp.output).unwrap();
    assert!(md.contains("| neighbour_skin"), "{md}");
    assert!(md.contains("time_std_s"), "{md}");
    assert!(exp.output.join("report.md").is_file());
}

#[test]
fn balancing_runs_fill_lb_events_and_the_report_speedup() {
    let exp_text = r#"
name = "lb"
[scenes]
small = "scenes/small.toml"
[set]
"balance.ranks" = 2
"balance.every" = 0.002
[[matrix]]
[matrix.axes]
"balance.scheme" = ["none", "frequent"]
"#;
    let (d, path) = setup(exp_text, 200, 0.02);
    let mut exp = spec::load(&path, &[]).unwrap();
    exp.output = d.path().join("res");
    let plan = exp.plan().unwrap();
    let opts = ExecOptions {
        jobs: 2,
        threads: None,
        fail_fast: false,
        quiet: true,
    };
    let out = execute(&exp, &plan, &opts).unwrap();
    assert!(out.all_passed());
    assert!(out.merged.lb_events > 0);
    table_with(
        &exp.output,
        "lb_events",
        &[
            "run_id",
            "step",
            "reason",
            "imbalance_before",
            "migrated_particles",
            "git_commit",
        ],
    );
    table_with(
        &exp.output,
        "runs",
        &[
            "balance_scheme",
            "balance_ranks",
            "balance_every",
            "modelled_parallel_s",
            "lb_count",
        ],
    );
    let md = dembal::results::report::report(&exp.output).unwrap();
    assert!(md.contains("speedup") && md.contains("Rebalances"), "{md}");
    assert!(md.contains("modelled_parallel_s"), "{md}");
}

/// `dembal run --transport mpi` is refused before any work: without the `mpi` feature (the
/// runs would start this binary under mpirun), or, with it, when the launcher is not on PATH.
#[test]
fn run_transport_mpi_is_refused_before_any_work() {
    let (d, _) = setup(RESUME, 20, 0.002);
    let res = d.path().join("res");
    let out = bin()
        .current_dir(d.path())
        .args(["run", "exp.toml", "--output", "res", "--transport", "mpi"])
        .env("PATH", "/nonexistent")
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    let want = if cfg!(feature = "mpi") {
        "`mpirun` is not on PATH"
    } else {
        "this dembal was built without MPI"
    };
    assert!(err.contains(want), "{err}");
    assert!(!res.exists(), "nothing written");
}

const DAMAGE: &str = r#"
name = "damage"
[scenes]
small = "scenes/small.toml"
[[matrix]]
[matrix.axes]
"neighbour.skin" = [0.0002, 0.0003, 0.0004]
"#;

/// A part damaged by hand (a truncated steps part, a runs part emptied to 0 bytes) blocks
/// nothing: the merge skips those runs naming the files, the tables record the parts they
/// came from, `dembal collect --check` lists the damage and exits 1, `dembal run` redoes the
/// two runs; a part newer than the tables makes them stale, and a report whose merge fails
/// says so.
#[test]
fn damaged_parts_are_skipped_listed_and_redone() {
    use dembal::results::tables;
    let (d, path) = setup(DAMAGE, 20, 0.01);
    let mut exp = spec::load(&path, &[]).unwrap();
    exp.output = d.path().join("res");
    let dir = exp.output.clone();
    let plan = exp.plan().unwrap();
    let opts = ExecOptions {
        jobs: 1,
        threads: None,
        fail_fast: false,
        quiet: true,
    };
    let out = execute(&exp, &plan, &opts).unwrap();
    assert_eq!((out.passed, out.merged.runs, out.merged.parts), (3, 3, 3));
    assert_eq!(tables::merged_parts(&dir.join("runs.parquet")), Some(3));
    assert_eq!(tables::merged_parts(&dir.join("steps.parquet")), Some(3));
    let ids = tables::finished_parts(&dir);
    let steps_a = tables::part_dir(&dir, &ids[0]).join("steps.parquet");
    let runs_b = tables::part_dir(&dir, &ids[1]).join("runs.parquet");
    let bytes = std::fs::read(&steps_a).unwrap();
    std::fs::write(&steps_a, &bytes[..bytes.len() / 2]).unwrap();
    std::fs::write(&runs_b, b"").unwrap();
    assert!(
        !tables::part_finished(&dir, &ids[0]),
        "a truncated steps part"
    );
    assert!(!tables::part_finished(&dir, &ids[1]), "an empty runs part");
    assert!(tables::part_finished(&dir, &ids[2]));

    let m = tables::merge(&dir).expect("a damaged part does not block the merge");
    assert_eq!((m.runs, m.parts), (1, 1));
    let skipped: Vec<&PathBuf> = m.skipped.iter().map(|(p, _)| p).collect();
    assert_eq!(skipped, vec![&steps_a, &runs_b]);
    assert_eq!(tables::merged_parts(&dir.join("runs.parquet")), Some(1));
    let check = tables::check_parts(&dir);
    assert_eq!(check.finished, 1);
    assert_eq!(check.broken.len(), 2, "{:?}", check.broken);
    assert!(!check.stale(), "merged just now: {check:?}");
    assert!(check.broken[1].1.contains("empty"), "{:?}", check.broken);

    // The binary: the merge's warning names the file; --check lists both and fails.
    let collect = |check: bool| {
        let mut c = bin();
        c.arg("collect").arg(&dir);
        if check {
            c.arg("--check");
        }
        c.output().unwrap()
    };
    let o = collect(false);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("warning") && err.contains(&runs_b.display().to_string()),
        "{err}"
    );
    let o = collect(true);
    let text = String::from_utf8_lossy(&o.stdout);
    assert_eq!(o.status.code(), Some(1), "{text}");
    for p in [&steps_a, &runs_b] {
        assert!(text.contains(&p.display().to_string()), "{text}");
    }

    // A rerun redoes exactly the two damaged runs.
    let again = execute(&exp, &plan, &opts).unwrap();
    assert_eq!((again.skipped, again.passed), (1, 2));
    assert_eq!((again.merged.runs, again.merged.parts), (3, 3));
    assert!(again.merged.skipped.is_empty());
    let o = collect(true);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );

    // A part newer than the tables: stale, and a report whose merge fails says so.
    std::thread::sleep(Duration::from_millis(20));
    let runs_c = tables::part_dir(&dir, &ids[2]).join("runs.parquet");
    let b = std::fs::read(&runs_c).unwrap();
    std::fs::write(&runs_c, b).unwrap();
    let check = tables::check_parts(&dir);
    assert!(
        check.stale() && check.newer == vec![ids[2].clone()],
        "{check:?}"
    );
    let o = collect(true);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stdout).contains("stale"));
    // The merge writes steps.parquet first: a folder in its place makes it fail.
    std::fs::remove_file(dir.join("steps.parquet")).unwrap();
    std::fs::create_dir(dir.join("steps.parquet")).unwrap();
    let md = dembal::results::report::report(&dir).expect("a report from the last tables");
    assert!(
        md.contains("the tables are stale") && md.contains("1 newer"),
        "{md}"
    );
    assert!(md.contains("merging the parts"), "{md}");
}
