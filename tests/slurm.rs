//! `dembal slurm` / `run-one` / `collect`: the generated array scripts, manifests, collect job
//! and submit.sh for a small matrix, one array task run locally as Slurm would run it (a fake
//! `srun` on PATH), the merge, and `--submit` against a fake `sbatch`.

use crate::runner::setup;
use std::collections::BTreeSet;
use std::path::Path;
use std::process::{Command, Output, Stdio};

/// 5 runs: ranks 2 x 3 skins, ranks 3 x 2 skins.
const EXP: &str = r#"name = "slurmy"
[scenes]
small = "scenes/small.toml"
[[matrix]]
[matrix.axes]
"balance.ranks" = [2, 3]
"neighbour.skin" = [0.0002, 0.0004, 0.0006]
[[matrix.exclude]]
"balance.ranks" = 3
"neighbour.skin" = 0.0006
"#;

fn dembal(cwd: &Path, path_env: Option<&str>, args: &[&str]) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_dembal"));
    c.current_dir(cwd).args(args).stdin(Stdio::null());
    if let Some(p) = path_env {
        c.env("PATH", p);
    }
    c.output().unwrap()
}

fn ok(o: &Output) -> String {
    let out = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(
        o.status.success(),
        "failed: {out}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    out
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// The run ids of the manifest's lines, in order.
fn manifest_ids(p: &Path) -> Vec<String> {
    let text = read(p);
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split('\t').collect();
    let c = header.iter().position(|h| *h == "run_id").unwrap();
    lines
        .map(|l| l.split('\t').nth(c).unwrap().to_string())
        .collect()
}

fn write_exe(p: &Path, text: &str) {
    use std::os::unix::fs::PermissionsExt;
    std::fs::write(p, text).unwrap();
    std::fs::set_permissions(p, std::fs::Permissions::from_mode(0o755)).unwrap();
}

#[test]
fn slurm_scripts_run_one_task_and_collect() {
    let (d, _exp) = setup(EXP, 100, 0.004);
    let dir = d.path();
    let res = dir.join("res");

    // The ids `dembal run --dry-run` plans.
    let dry = ok(&dembal(
        dir,
        None,
        &["run", "exp.toml", "--output", "res", "--dry-run"],
    ));
    let dry_ids: BTreeSet<String> = dry
        .lines()
        .filter(|l| l.contains(" todo "))
        .map(|l| l.split_whitespace().next().unwrap().to_string())
        .collect();
    assert_eq!(dry_ids.len(), 5, "{dry}");

    let gen = [
        "slurm",
        "exp.toml",
        "--out",
        "slurm",
        "--output",
        "res",
        "--max-array",
        "2",
        "--throttle",
        "1",
        "--partition",
        "debug",
        "--time",
        "00:10:00",
    ];
    let out = ok(&dembal(dir, None, &gen));
    assert!(out.contains("5 pending -> 3 array script(s)"), "{out}");
    let sd = dir.join("slurm");

    // Array scripts: ranks 2 split into 2 + 1, ranks 3 in one.
    for (name, range, ranks) in [
        ("r2-0", "0-1%1", 2),
        ("r2-1", "0-0%1", 2),
        ("r3", "0-1%1", 3),
    ] {
        let s = read(&sd.join(format!("{name}.sbatch")));
        assert!(s.starts_with("#!/bin/bash\n"), "{s}");
        for want in [
            format!("#SBATCH --array={range}\n"),
            format!("#SBATCH --job-name=dembal-slurmy-{name}\n"),
            "#SBATCH --ntasks=1\n".into(),
            "#SBATCH --cpus-per-task=1\n".into(),
            "#SBATCH --time=00:10:00\n".into(),
            "#SBATCH --partition=debug\n".into(),
            format!(
                "#SBATCH --output={}/logs/dembal-slurmy-{name}-%A_%a.out\n",
                sd.display()
            ),
            format!(
                "#SBATCH --error={}/logs/dembal-slurmy-{name}-%A_%a.err\n",
                sd.display()
            ),
            format!("balance.ranks = {ranks}"),
            format!(
                "run-one --manifest '{}/{name}.tsv' --index \"$SLURM_ARRAY_TASK_ID\"\n",
                sd.display()
            ),
        ] {
            assert!(s.contains(&want), "{name}.sbatch lacks {want:?}:\n{s}");
        }
    }
    assert!(sd.join("logs").is_dir());
    let collect = read(&sd.join("collect.sbatch"));
    assert!(
        collect.contains(&format!(" collect '{}'\n", res.display())),
        "{collect}"
    );
    assert!(!collect.contains("--array"), "{collect}");
    let submit = read(&sd.join("submit.sh"));
    for want in [
        "sbatch --parsable r2-0.sbatch",
        "sbatch --parsable r2-1.sbatch",
        "sbatch --parsable r3.sbatch",
        "sbatch --parsable --dependency=afterany:\"$dep\" collect.sbatch",
    ] {
        assert!(submit.contains(want), "submit.sh lacks {want:?}:\n{submit}");
    }

    // Manifests: the same ids as the dry run, each once; per array 0-based indices.
    let all = manifest_ids(&sd.join("manifest.tsv"));
    assert_eq!(all.len(), 5);
    assert_eq!(all.iter().cloned().collect::<BTreeSet<_>>(), dry_ids);
    let m = read(&sd.join("r2-0.tsv"));
    assert!(
        m.starts_with("index\trun_id\tranks\tresults\texperiment\tsets\n"),
        "{m}"
    );
    let lines: Vec<&str> = m.lines().skip(1).collect();
    assert_eq!(lines.len(), 2);
    assert!(lines[1].starts_with("1\t"), "{m}");
    assert!(
        lines[1].contains(&format!("\t2\t{}\t", res.display())),
        "{m}"
    );
    let task_id = manifest_ids(&sd.join("r2-0.tsv"))[1].clone();

    // One array task as Slurm would run it: the script's srun line, a fake srun on PATH.
    let fake = dir.join("fakebin");
    std::fs::create_dir_all(&fake).unwrap();
    write_exe(&fake.join("srun"), "#!/bin/sh\nexec \"$@\"\n");
    let path_env = format!("{}:{}", fake.display(), std::env::var("PATH").unwrap());
    let script = read(&sd.join("r2-0.sbatch"));
    let srun = script.lines().find(|l| l.starts_with("srun ")).unwrap();
    let task = Command::new("bash")
        .args(["-c", srun])
        .current_dir(dir)
        .env("PATH", &path_env)
        .env("SLURM_ARRAY_TASK_ID", "1")
        .env("SLURM_ARRAY_JOB_ID", "4242")
        .env("SLURM_JOB_ID", "4244")
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let task_out = ok(&task);
    assert!(
        task_out.contains(&format!("{task_id} [")) && task_out.contains("passed"),
        "{task_out}"
    );
    assert!(res
        .join("parts")
        .join(&task_id)
        .join("runs.parquet")
        .is_file());
    assert!(!res.join("runs.parquet").exists(), "run-one merges nothing");

    let out = ok(&dembal(dir, None, &["collect", "res"]));
    assert!(out.contains("1 runs"), "{out}");
    let runs = dembal::results::tables::read_parquet(&res.join("runs.parquet")).unwrap();
    assert_eq!(runs.height(), 1);
    let col = runs.column("run_id").unwrap().str().unwrap();
    assert_eq!(col.get(0), Some(task_id.as_str()));

    // Again: skipped. A missing index: an error naming it.
    let m0 = sd.join("r2-0.tsv");
    let m0 = m0.to_str().unwrap();
    let again = ok(&dembal(
        dir,
        None,
        &["run-one", "--manifest", m0, "--index", "1"],
    ));
    assert!(again.contains("already finished"), "{again}");
    let bad = dembal(dir, None, &["run-one", "--manifest", m0, "--index", "7"]);
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("no index 7"));

    // --submit without sbatch on PATH: a clear error, nothing run.
    let no = dembal(
        dir,
        Some("/nonexistent"),
        &gen.iter().copied().chain(["--submit"]).collect::<Vec<_>>(),
    );
    assert!(!no.status.success());
    let err = String::from_utf8_lossy(&no.stderr);
    assert!(err.contains("`sbatch` is not on PATH"), "{err}");

    // --submit with a fake sbatch: the finished run is skipped (4 pending: ranks 2 and 3 each
    // in one array of 2), the arrays go first, the collect job after them (afterany).
    let log = dir.join("sbatch.log");
    write_exe(
        &fake.join("sbatch"),
        &format!(
            "#!/bin/bash\necho \"$*\" >> '{}'\nn=$(wc -l < '{}')\necho \"$((1000 + n));cluster\"\n",
            log.display(),
            log.display()
        ),
    );
    let out = ok(&dembal(
        dir,
        Some(&path_env),
        &gen.iter().copied().chain(["--submit"]).collect::<Vec<_>>(),
    ));
    assert!(
        out.contains("1 finished, 4 pending -> 2 array script(s)"),
        "{out}"
    );
    assert!(
        out.contains("collect.sbatch: job 1003 (after 1001:1002)"),
        "{out}"
    );
    let calls = read(&log);
    let calls: Vec<&str> = calls.lines().collect();
    assert_eq!(
        calls,
        vec![
            "--parsable r2.sbatch",
            "--parsable r3.sbatch",
            "--parsable --dependency=afterany:1001:1002 collect.sbatch"
        ]
    );
    assert!(
        !sd.join("r2-0.sbatch").exists() && !sd.join("r2-1.tsv").exists(),
        "stale"
    );
    assert_eq!(manifest_ids(&sd.join("manifest.tsv")).len(), 4);
    assert!(!manifest_ids(&sd.join("manifest.tsv")).contains(&task_id));
}

/// A run that fails in its array task: exit code, `failed/<id>.json`, no part, no row; the
/// experiment's `--set` reaches the task through the manifest.
#[test]
fn slurm_failing_task_is_recorded() {
    let exp = "name = \"slurmfail\"\n[scenes]\nsmall = \"scenes/small.toml\"\n[[matrix]]\n\
               [matrix.axes]\n\"safety.max_speed\" = [10.0]\n";
    let (d, _) = setup(exp, 40, 0.02);
    let dir = d.path();
    // 0.05 m/s is reached after 5 ms of free fall: the runaway check stops the run.
    let set = "matrix.0.axes.safety.max_speed=[0.05]";
    let gen = [
        "slurm", "exp.toml", "--out", "s", "--output", "res", "--set", set,
    ];
    let out = ok(&dembal(dir, None, &gen));
    assert!(out.contains("1 pending -> 1 array script(s)"), "{out}");
    let all = read(&dir.join("s/manifest.tsv"));
    let line = all.lines().nth(1).unwrap();
    let script = line.split('\t').next().unwrap();
    assert!(
        line.contains("\"matrix.0.axes.safety.max_speed=[0.05]\""),
        "{line}"
    );
    assert!(read(&dir.join("s").join(script)).contains("#SBATCH --array=0-0\n"));
    let manifest = dir.join("s").join(script.replace(".sbatch", ".tsv"));
    let id = manifest_ids(&manifest)[0].clone();
    let task = dembal(
        dir,
        None,
        &[
            "run-one",
            "--manifest",
            manifest.to_str().unwrap(),
            "--index",
            "0",
        ],
    );
    assert!(!task.status.success(), "the exit code says the run failed");
    let err = String::from_utf8_lossy(&task.stderr);
    assert!(
        err.contains(&format!("run {id} [")) && err.contains("failed (recorded in"),
        "{err}"
    );
    let marker: serde_json::Value =
        serde_json::from_str(&read(&dir.join(format!("res/failed/{id}.json")))).unwrap();
    assert!(
        marker["error"].as_str().unwrap().contains("numerical"),
        "{marker}"
    );
    assert!(!dembal::results::tables::part_finished(
        &dir.join("res"),
        &id
    ));
    let out = ok(&dembal(dir, None, &["collect", "res"]));
    assert!(
        out.contains("0 runs") && out.contains("1 failed run(s)"),
        "{out}"
    );
}
