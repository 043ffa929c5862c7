//! The background grid of the decomposition as VTK ImageData (`.vti`) frames: per cell the
//! owning rank, the balancer's weight and the particle count, for ParaView's pictures of the
//! subdomains, with the series' `.pvd`.

use super::vtk::Pvd;
use crate::dem::neighbour::CellGrid;
use crate::util::atomic_write;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// A series of .vti frames of the background grid (rank and weight per cell) and its .pvd.
pub struct GridSeries {
    dir: PathBuf,
    stem: String,
    pvd: Pvd,
}

impl GridSeries {
    pub fn new(dir: &Path, stem: &str) -> Self {
        GridSeries {
            dir: dir.to_path_buf(),
            stem: stem.to_string(),
            pvd: Pvd::new(dir.join(format!("{stem}_grid.pvd"))),
        }
    }

    pub fn write(
        &mut self,
        time: f64,
        grid: &CellGrid,
        owner: &[u32],
        weights: &[f64],
        counts: &[u32],
    ) -> std::io::Result<()> {
        let name = format!("{}_grid_{:05}.vti", self.stem, self.pvd.len());
        let [nx, ny, nz] = grid.dims;
        let (o, h) = (grid.origin, grid.size);
        let mut s = String::with_capacity(owner.len() * 24 + 1024);
        let _ = write!(
            s,
            "<?xml version=\"1.0\"?>\n<VTKFile type=\"ImageData\" version=\"0.1\" byte_order=\"LittleEndian\">\n  \
             <ImageData WholeExtent=\"0 {nx} 0 {ny} 0 {nz}\" Origin=\"{:e} {:e} {:e}\" Spacing=\"{h:e} {h:e} {h:e}\">\n    \
             <Piece Extent=\"0 {nx} 0 {ny} 0 {nz}\">\n      <CellData Scalars=\"rank\">\n        \
             <DataArray type=\"Int32\" Name=\"rank\" format=\"ascii\">\n",
            o.x, o.y, o.z
        );
        // VTK orders cells x fastest, then y, then z: the CellGrid index order.
        for r in owner {
            let _ = writeln!(s, "{r}");
        }
        s.push_str("        </DataArray>\n        <DataArray type=\"Float64\" Name=\"weight\" format=\"ascii\">\n");
        for w in weights {
            let _ = writeln!(s, "{w:e}");
        }
        s.push_str("        </DataArray>\n        <DataArray type=\"Int32\" Name=\"particles\" format=\"ascii\">\n");
        for c in counts {
            let _ = writeln!(s, "{c}");
        }
        s.push_str(
            "        </DataArray>\n      </CellData>\n    </Piece>\n  </ImageData>\n</VTKFile>\n",
        );
        atomic_write(&self.dir.join(&name), s.as_bytes())?;
        self.pvd.push(time, name)
    }
}
