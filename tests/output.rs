//! Insertion batches and the VTK output: binary frames ParaView can open, checked structurally
//! here and read back by Python (meshio for the particle frames, a decoder written from VTK's
//! format description for the grid frames, which meshio does not read) when it is installed;
//! a frame's size stays small even for a large empty box.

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
    crate::scenes::assert_same_state(
        &crate::scenes::digests_of(&again.summary),
        &crate::scenes::digests_of(&out.summary),
        "the same seed",
    );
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
    // Binary frames: the XML header is text, the appended data is not.
    let vtu = std::fs::read(dir.path().join(file)).expect("frame written");
    let vtu = String::from_utf8_lossy(&vtu);
    assert!(
        vtu.contains("<AppendedData encoding=\"raw\">"),
        "a binary frame"
    );
    assert!(
        !dir.path().join("batches_grid.pvd").exists(),
        "one rank writes no grid frames unless asked for"
    );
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
         assert set(m.point_data) >= {{'id', 'radius', 'velocity', 'spin'}}, m.point_data.keys(); \
         assert sorted(m.point_data['id'].tolist()) == list(range(300)); print('ok')",
        dir.path().join(file).to_str().unwrap()
    );
    if let Some(out) = python(&script, "meshio") {
        assert!(out.contains("ok"), "{out}");
    }
}

/// Runs a Python script; `None` (with a notice) when python3 or `module` is missing outside
/// CI, a failure when the script fails.
fn python(script: &str, module: &str) -> Option<String> {
    match std::process::Command::new("python3")
        .args(["-c", script])
        .output()
    {
        Ok(o) if o.status.success() => Some(String::from_utf8_lossy(&o.stdout).to_string()),
        Ok(o) => {
            let err = String::from_utf8_lossy(&o.stderr);
            if err.contains(&format!("No module named '{module}'"))
                && std::env::var_os("CI").is_none()
            {
                eprintln!("{module} not installed: read-back skipped (CI installs it)");
                None
            } else {
                panic!("python could not read the frame: {err}");
            }
        }
        Err(e) => {
            assert!(
                std::env::var_os("CI").is_none(),
                "python3 missing in CI: {e}"
            );
            None
        }
    }
}

/// Every particle field of a binary VTU frame, read back by meshio, equals the exact bits
/// written (Python's repr of a float round-trips them), in the order written.
#[test]
fn vtu_frames_read_back_with_their_values() {
    use dembal::dem::{ParticleState, Particles, V3};
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("values.vtu");
    // Two stores (ranks), enough particles for several zlib blocks per array.
    let mut stores = [Particles::default(), Particles::default()];
    let mut expected = Vec::new();
    for k in 0..5000u64 {
        let f = k as f64;
        let st = ParticleState {
            id: 7 * k + 3,
            key: dembal::dem::NO_KEY,
            pos: V3::new(f * 1e-3, -f * 2.5e-4, 1.0 / (f + 1.0)),
            vel: V3::new(f.sin(), f.cos(), -0.5),
            omega: V3::new(1e3 * f, 0.0, -f.sqrt()),
            radius: 1e-3 * (1.0 + (k % 7) as f64 / 10.0),
            mass: 1.0,
            material: 0,
        };
        let r = (k % 2) as usize;
        stores[r].push_owned(&st);
        expected.push((r, st));
    }
    dembal::output::vtk::write_vtu(&path, &[&stores[0], &stores[1]]).unwrap();
    // In store order: rank 0's particles, then rank 1's.
    expected.sort_by_key(|(r, _)| *r);
    let script = format!(
        "import meshio\nm = meshio.read({:?})\nd = m.point_data\n\
         for i in range(len(m.points)):\n    \
         print(int(d['id'][i]), int(d['rank'][i]), repr(float(d['radius'][i])), \
         *[repr(float(x)) for x in list(m.points[i]) + list(d['velocity'][i]) + list(d['spin'][i])])\n",
        path.to_str().unwrap()
    );
    let Some(out) = python(&script, "meshio") else {
        return;
    };
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(lines.len(), expected.len());
    for (line, (r, st)) in lines.iter().zip(&expected) {
        let f: Vec<&str> = line.split_whitespace().collect();
        assert_eq!(f[0].parse::<u64>().unwrap(), st.id, "{line}");
        assert_eq!(f[1].parse::<usize>().unwrap(), *r, "{line}");
        let mut want = vec![st.radius];
        for v in [st.pos, st.vel, st.omega] {
            want.extend([v.x, v.y, v.z]);
        }
        let got: Vec<f64> = f[2..].iter().map(|x| x.parse().unwrap()).collect();
        assert_eq!(got.len(), want.len(), "{line}");
        for (g, w) in got.iter().zip(&want) {
            assert_eq!(g.to_bits(), w.to_bits(), "id {}: {line}", st.id);
        }
    }
}

/// Decodes a binary .vti frame from VTK's format description (appended raw data, UInt64
/// headers, zlib blocks) and prints its extent and every cell array as JSON.
const VTI_READER: &str = r#"
import json, sys, zlib, re
import xml.etree.ElementTree as ET
raw = open(sys.argv[1], 'rb').read()
m = re.search(rb'<AppendedData encoding="raw">\s*_', raw)
head = raw[:m.start()].decode() + '</VTKFile>'
data = raw[m.end():raw.rindex(b'\n', 0, raw.rindex(b'</AppendedData>'))]
root = ET.fromstring(head)
assert root.get('header_type') == 'UInt64' and root.get('compressor') == 'vtkZLibDataCompressor'
img = root.find('ImageData')
fmt = {'Int32': 'i', 'Float64': 'd'}
size = {'Int32': 4, 'Float64': 8}
import struct
out = {'extent': [int(x) for x in img.get('WholeExtent').split()],
       'origin': [float(x) for x in img.get('Origin').split()],
       'spacing': float(img.get('Spacing').split()[0])}
for a in img.iter('DataArray'):
    o = int(a.get('offset'))
    nb, bs, last = struct.unpack_from('<3Q', data, o)
    cs = struct.unpack_from('<%dQ' % nb, data, o + 24)
    p = o + 24 + 8 * nb
    b = b''
    for c in cs:
        b += zlib.decompress(data[p:p + c]); p += c
    t = a.get('type')
    out[a.get('Name')] = list(struct.unpack('<%d%s' % (len(b) // size[t], fmt[t]), b))
print(json.dumps(out))
"#;

/// The 1 m box with 2 particles and VTU frames (the issue's 36.6 MB per frame in ASCII):
/// under 1 MB per frame on one rank (no grid frames) and on two ranks (grid frames over the
/// occupied cells' bounding box, here the whole grid: the particles sit in opposite
/// corners). The grid frames read back: the extent of the box, one rank per cell, the two
/// particles in the two corner cells.
#[test]
fn a_large_empty_box_writes_small_frames_and_grid_frames_read_back() {
    for ranks in [1usize, 2] {
        let dir = tempfile::tempdir().unwrap();
        let text = SceneToml::new("big", 1e-5, 2e-3)
            .key("gravity", [0.0; 3])
            .domain([0.0; 3], [1.0; 3])
            .material("m", Material::new(2500.0, 5e7, 0.5, 0.3))
            .particle([0.006, 0.006, 0.006], [0.0; 3], 0.005, "m")
            .particle([0.994, 0.994, 0.994], [0.0; 3], 0.005, "m")
            .table(
                Table::new("[output]")
                    .key("every", 1e-3)
                    .key("dir", dir.path().to_str().unwrap()),
            )
            .toml();
        let sets = vec![format!("balance.ranks={ranks}")];
        let sc = parse_scene("big.toml", &text, &sets).expect("valid");
        sim::run(
            &sc,
            &SimOptions {
                quiet: true,
                vtu: Some(true),
                ..Default::default()
            },
        )
        .unwrap();
        let mut frames: Vec<(String, u64)> = std::fs::read_dir(dir.path())
            .unwrap()
            .flatten()
            .map(|e| {
                let n = e.file_name().to_string_lossy().to_string();
                (n, e.metadata().unwrap().len())
            })
            .filter(|(n, _)| n.ends_with(".vtu") || n.ends_with(".vti"))
            .collect();
        frames.sort();
        let vti: Vec<&String> = frames
            .iter()
            .map(|(n, _)| n)
            .filter(|n| n.ends_with(".vti"))
            .collect();
        assert_eq!(frames.len() - vti.len(), 2, "R={ranks}: {frames:?}");
        assert_eq!(vti.len(), if ranks == 1 { 0 } else { 2 }, "{frames:?}");
        for (n, len) in &frames {
            assert!(*len < 1_000_000, "R={ranks}: {n} is {len} bytes");
        }
        let Some(last) = vti.last() else { continue };
        let grid = dembal::dem::neighbour::CellGrid::new(
            sc.phys.bounds.0,
            sc.phys.bounds.1,
            sc.balance.cell_size,
        );
        assert!(grid.n_cells() > 100_000, "a fine grid: {:?}", grid.dims);
        let Some(out) = python_file(VTI_READER, &dir.path().join(last)) else {
            continue;
        };
        let v: serde_json::Value = serde_json::from_str(&out).expect("json");
        let [nx, ny, nz] = grid.dims;
        let ext: Vec<usize> = serde_json::from_value(v["extent"].clone()).unwrap();
        // The particles sit in the first and the last cell: the box is the whole grid.
        assert_eq!(ext, vec![0, nx, 0, ny, 0, nz]);
        let counts: Vec<u32> = serde_json::from_value(v["particles"].clone()).unwrap();
        let rank: Vec<u32> = serde_json::from_value(v["rank"].clone()).unwrap();
        let weight: Vec<f64> = serde_json::from_value(v["weight"].clone()).unwrap();
        assert_eq!(counts.len(), grid.n_cells());
        assert_eq!((rank.len(), weight.len()), (counts.len(), counts.len()));
        let occupied: Vec<usize> = (0..counts.len()).filter(|&c| counts[c] > 0).collect();
        let corner = |x: [f64; 3]| grid.cell_of(&dembal::dem::V3::new(x[0], x[1], x[2]));
        assert_eq!(occupied, vec![corner([0.006; 3]), corner([0.994; 3])]);
        assert_eq!(counts.iter().sum::<u32>(), 2);
        assert!(rank.iter().all(|&r| r < 2) && rank.contains(&0) && rank.contains(&1));
        assert!(occupied.iter().all(|&c| weight[c] > 0.0), "linear weights");
    }
}

/// The occupied cells' bounding box: a grid frame of a bed in a corner covers that corner
/// only, and its extent and cell values agree with the cells the particles are in.
#[test]
fn grid_frames_cover_the_occupied_cells_only() {
    let dir = tempfile::tempdir().unwrap();
    let sc = scene(
        dir.path().to_str().unwrap(),
        &["output.grid=true".to_string()],
    );
    sim::run(
        &sc,
        &SimOptions {
            quiet: true,
            vtu: Some(true),
            ..Default::default()
        },
    )
    .unwrap();
    let pvd = std::fs::read_to_string(dir.path().join("batches_grid.pvd")).expect("grid pvd");
    let last = pvd
        .lines()
        .rfind(|l| l.contains("<DataSet"))
        .and_then(|l| l.split("file=\"").nth(1))
        .and_then(|l| l.split('"').next())
        .expect("a grid frame")
        .to_string();
    let Some(text) = python_file(VTI_READER, &dir.path().join(&last)) else {
        return;
    };
    let v: serde_json::Value = serde_json::from_str(&text).expect("json");
    let ext: Vec<usize> = serde_json::from_value(v["extent"].clone()).unwrap();
    let counts: Vec<u32> = serde_json::from_value(v["particles"].clone()).unwrap();
    let cells = (ext[1] - ext[0]) * (ext[3] - ext[2]) * (ext[5] - ext[4]);
    assert_eq!(counts.len(), cells);
    assert_eq!(counts.iter().sum::<u32>(), 300, "every particle in the box");
    let grid = dembal::dem::neighbour::CellGrid::new(
        sc.phys.bounds.0,
        sc.phys.bounds.1,
        sc.balance.cell_size,
    );
    assert!(cells < grid.n_cells(), "the bed fills part of the box only");
    // Every face of the box touches an occupied cell (it is the tightest box).
    let nx = ext[1] - ext[0];
    let ny = ext[3] - ext[2];
    let at = |x: usize, y: usize, z: usize| counts[(z * ny + y) * nx + x];
    let faces = [
        (0..ny).any(|y| (0..ext[5] - ext[4]).any(|z| at(0, y, z) > 0)),
        (0..ny).any(|y| (0..ext[5] - ext[4]).any(|z| at(nx - 1, y, z) > 0)),
        (0..nx).any(|x| (0..ny).any(|y| at(x, y, 0) > 0)),
        (0..nx).any(|x| (0..ny).any(|y| at(x, y, ext[5] - ext[4] - 1) > 0)),
    ];
    assert!(
        faces.iter().all(|&f| f),
        "{ext:?}: a face of the box has no particle"
    );
}

fn python_file(script: &str, file: &std::path::Path) -> Option<String> {
    let wrapped = format!(
        "import sys; sys.argv = ['x', {:?}]\n{script}",
        file.to_str().unwrap()
    );
    python(&wrapped, "zlib")
}
