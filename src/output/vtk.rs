//! VTK XML output that ParaView opens: one `.vtu` (unstructured grid of vertex cells) per frame
//! with the particle fields, and a `.pvd` collection listing the frames with their times.

use crate::dem::Particles;
use crate::util::atomic_write;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// A series of frames in one folder.
pub struct VtuSeries {
    dir: PathBuf,
    stem: String,
    frames: Vec<(f64, String)>,
}

impl VtuSeries {
    pub fn new(dir: &Path, stem: &str) -> std::io::Result<Self> {
        std::fs::create_dir_all(dir)?;
        Ok(VtuSeries {
            dir: dir.to_path_buf(),
            stem: stem.to_string(),
            frames: Vec::new(),
        })
    }

    /// Writes the owned particles of `stores` (a rank field gives the store index) at `time`.
    pub fn write(&mut self, time: f64, stores: &[&Particles]) -> std::io::Result<PathBuf> {
        let name = format!("{}_{:05}.vtu", self.stem, self.frames.len());
        let path = self.dir.join(&name);
        write_vtu(&path, stores)?;
        self.frames.push((time, name));
        self.write_pvd()?;
        Ok(path)
    }

    fn write_pvd(&self) -> std::io::Result<()> {
        let mut s = String::from("<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\" byte_order=\"LittleEndian\">\n  <Collection>\n");
        for (t, f) in &self.frames {
            let _ = writeln!(
                s,
                "    <DataSet timestep=\"{t:e}\" group=\"\" part=\"0\" file=\"{f}\"/>"
            );
        }
        s.push_str("  </Collection>\n</VTKFile>\n");
        atomic_write(&self.dir.join(format!("{}.pvd", self.stem)), s.as_bytes())
    }
}

/// One VTU file of the owned particles of every store, sorted by nothing: ParaView needs none.
pub fn write_vtu(path: &Path, stores: &[&Particles]) -> std::io::Result<()> {
    let n: usize = stores.iter().map(|p| p.n_owned).sum();
    let mut s = String::with_capacity(200 * n + 1024);
    let _ = write!(
        s,
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"UnstructuredGrid\" version=\"0.1\" byte_order=\"LittleEndian\">\n  <UnstructuredGrid>\n    <Piece NumberOfPoints=\"{n}\" NumberOfCells=\"{n}\">\n      <PointData Scalars=\"radius\" Vectors=\"velocity\">\n"
    );
    let each = |s: &mut String, f: &dyn Fn(&mut String, &Particles, usize, usize)| {
        for (r, p) in stores.iter().enumerate() {
            for i in 0..p.n_owned {
                f(s, p, i, r);
            }
        }
    };
    s.push_str("        <DataArray type=\"Int64\" Name=\"id\" format=\"ascii\">\n");
    each(&mut s, &|s, p, i, _| {
        let _ = writeln!(s, "{}", p.id[i]);
    });
    s.push_str("        </DataArray>\n        <DataArray type=\"Float64\" Name=\"radius\" format=\"ascii\">\n");
    each(&mut s, &|s, p, i, _| {
        let _ = writeln!(s, "{:e}", p.radius[i]);
    });
    s.push_str(
        "        </DataArray>\n        <DataArray type=\"Int32\" Name=\"rank\" format=\"ascii\">\n",
    );
    each(&mut s, &|s, _, _, r| {
        let _ = writeln!(s, "{r}");
    });
    for (name, field) in [("velocity", 0), ("spin", 1)] {
        let _ = writeln!(s, "        </DataArray>\n        <DataArray type=\"Float64\" Name=\"{name}\" NumberOfComponents=\"3\" format=\"ascii\">");
        each(&mut s, &|s, p, i, _| {
            let v = if field == 0 { p.vel[i] } else { p.omega[i] };
            let _ = writeln!(s, "{:e} {:e} {:e}", v.x, v.y, v.z);
        });
    }
    s.push_str("        </DataArray>\n      </PointData>\n      <Points>\n        <DataArray type=\"Float64\" NumberOfComponents=\"3\" format=\"ascii\">\n");
    each(&mut s, &|s, p, i, _| {
        let x = p.pos[i];
        let _ = writeln!(s, "{:e} {:e} {:e}", x.x, x.y, x.z);
    });
    s.push_str("        </DataArray>\n      </Points>\n      <Cells>\n        <DataArray type=\"Int64\" Name=\"connectivity\" format=\"ascii\">\n");
    for k in 0..n {
        let _ = writeln!(s, "{k}");
    }
    s.push_str("        </DataArray>\n        <DataArray type=\"Int64\" Name=\"offsets\" format=\"ascii\">\n");
    for k in 0..n {
        let _ = writeln!(s, "{}", k + 1);
    }
    s.push_str("        </DataArray>\n        <DataArray type=\"UInt8\" Name=\"types\" format=\"ascii\">\n");
    for _ in 0..n {
        s.push_str("1\n");
    }
    s.push_str(
        "        </DataArray>\n      </Cells>\n    </Piece>\n  </UnstructuredGrid>\n</VTKFile>\n",
    );
    atomic_write(path, s.as_bytes())
}
