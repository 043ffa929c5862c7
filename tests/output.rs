//! Insertion batches and the VTK output: frames ParaView can open (checked structurally here,
//! and read back by Python's meshio when it is installed).

use dembal::config::scene::parse_scene;
use dembal::sim::{self, SimOptions};

use crate::scenes::{insertion, run_quiet, Material, SceneToml, Table};

fn scene(dir: &str, extra: &[String]) -> dembal::config::Scene {
    let text = SceneToml::new("batches", 2e-6, 0.02)
        .domain([-0.01, -0.01, 0.0], [0.01, 0.01, 0.1])
        .material("m", Material::new(2500.0, 5e7, 0.5, 0.3))
        .box_walls("m")
        .table(
            insertion([-0.009, -0.009, 0.07], [0.009, 0.009, 0.095], 300, "m")
                .key("velocity", [0.0, 0.0, -3.0])
                .key("per_batch", 100)
                .key("first", 0.001)
                .key("every", 0.003)
                .key("diameter", 0.0015),
        )
        .table(
            Table::new("[output]")
                .key("every", 0.001)
                .key("vtu_every", 0.005)
                .key("dir", dir),
        )
        .toml();
    parse_scene("batches.toml", &text, extra).expect("valid")
}

#[test]
fn insertion_batches_fire_at_their_times() {
    let dir = tempfile::tempdir().unwrap();
    let sc = scene(dir.path().to_str().unwrap(), &[]);
    let out = run_quiet(&sc).unwrap();
    // Batch times 1, 4, 7, ... ms. The first batch finds the region empty and places all 100;
    // later ones place what fits between the falling particles and defer the rest, so the
    // count changes only right after batch times and reaches 300.
    assert_eq!(out.summary.particles, 300);
    let counts: Vec<(f64, usize)> = out.steps.iter().map(|r| (r.time, r.particles)).collect();
    for (t, n) in &counts {
        if *t < 0.001 - 1e-9 {
            assert_eq!(*n, 0, "{counts:?}");
        } else if *t < 0.004 - 1e-9 {
            assert_eq!(*n, 100, "{counts:?}");
        }
    }
    for w in counts.windows(2) {
        let (a, b) = (w[0], w[1]);
        assert!(b.1 >= a.1, "{counts:?}");
        if b.1 > a.1 {
            let k = ((b.0 - 0.001) / 0.003 + 1e-6).floor();
            let batch = 0.001 + k * 0.003;
            assert!(
                batch > a.0 - 1e-9 && batch <= b.0 + 1e-9,
                "count rose between {a:?} and {b:?} without a batch"
            );
        }
    }
    // The same seed places the same particles; another seed does not.
    let again = run_quiet(&sc).unwrap();
    assert_eq!(again.summary.state_digest, out.summary.state_digest);
    let other = scene(dir.path().to_str().unwrap(), &["seed=2".to_string()]);
    let other = run_quiet(&other).unwrap();
    assert_ne!(other.summary.state_digest, out.summary.state_digest);
}

#[test]
fn vtu_series_lists_frames_with_the_particle_fields() {
    let dir = tempfile::tempdir().unwrap();
    let sc = scene(dir.path().to_str().unwrap(), &[]);
    sim::run(
        &sc,
        &SimOptions {
            quiet: true,
            vtu: Some(true),
            rank_pictures: vec![sc.end_time],
            ..Default::default()
        },
    )
    .unwrap();
    // The rank picture at the end time: a PNG (signature, and a real image's size).
    let png = std::fs::read_dir(dir.path())
        .unwrap()
        .filter_map(|e| e.ok())
        .find(|e| e.file_name().to_string_lossy().contains("_ranks_"))
        .map(|e| std::fs::read(e.path()).unwrap())
        .expect("rank picture written");
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    assert!(png.len() > 5_000, "{} bytes: an empty picture?", png.len());
    let pvd = std::fs::read_to_string(dir.path().join("batches.pvd")).expect("pvd written");
    let frames: Vec<&str> = pvd.lines().filter(|l| l.contains("<DataSet")).collect();
    assert!(frames.len() >= 3, "{pvd}");
    let last = frames.last().unwrap();
    let file = last
        .split("file=\"")
        .nth(1)
        .unwrap()
        .split('"')
        .next()
        .unwrap();
    let vtu = std::fs::read_to_string(dir.path().join(file)).expect("frame written");
    assert!(
        vtu.contains("NumberOfPoints=\"300\""),
        "last frame holds the 300 particles"
    );
    for field in [
        "Name=\"id\"",
        "Name=\"radius\"",
        "Name=\"velocity\"",
        "Name=\"spin\"",
        "Name=\"rank\"",
    ] {
        assert!(vtu.contains(field), "missing {field}");
    }
    assert!(!dir.path().read_dir().unwrap().any(|e| e
        .unwrap()
        .path()
        .to_string_lossy()
        .ends_with(".tmp")));

    // Read it back as ParaView's reader would, with meshio, when Python has it.
    let script = format!(
        "import meshio; m = meshio.read({:?}); assert m.points.shape == (300, 3), m.points.shape; \
         assert set(m.point_data) >= {{'id', 'radius', 'velocity', 'spin'}}, m.point_data.keys(); print('ok')",
        dir.path().join(file).to_str().unwrap()
    );
    match std::process::Command::new("python3")
        .args(["-c", &script])
        .output()
    {
        Ok(o) if o.status.success() => assert!(String::from_utf8_lossy(&o.stdout).contains("ok")),
        Ok(o) => {
            let err = String::from_utf8_lossy(&o.stderr);
            if err.contains("No module named 'meshio'") && std::env::var_os("CI").is_none() {
                eprintln!("meshio not installed: VTU read-back skipped (CI installs it)");
            } else {
                panic!("meshio could not read the VTU: {err}");
            }
        }
        Err(e) => assert!(
            std::env::var_os("CI").is_none(),
            "python3 missing in CI: {e}"
        ),
    }
}
