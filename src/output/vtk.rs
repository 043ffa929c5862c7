//! VTK XML output that ParaView opens: one `.vtu` (unstructured grid of vertex cells) per frame
//! with the particle fields, the `.pvd` collection (shared by every series) listing the frames
//! with their times, and the binary encoding every frame shares ([`Appended`]).
//!
//! Frames are binary, not ASCII: every array is little-endian raw bytes, zlib-compressed in
//! blocks of 32 KiB (VTK's `vtkZLibDataCompressor` layout, UInt64 headers), in one
//! `<AppendedData encoding="raw">` section at the end of the file. ParaView and meshio read
//! it; an ASCII frame of the same data was five to ten times larger, and the per-cell grid
//! frames, mostly zeros, shrink by three orders of magnitude.

use crate::dem::Particles;
use crate::util::atomic_write;
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};

/// Uncompressed bytes per zlib block (VTK's default block size).
const BLOCK: usize = 32 * 1024;

/// The arrays of one VTK XML file, encoded as they are added: `array` returns the
/// `<DataArray .../>` element that points into the appended section, `finish` the section.
#[derive(Default)]
pub struct Appended {
    data: Vec<u8>,
}

/// Little-endian bytes of a VTK scalar type.
pub trait VtkScalar: Copy {
    const NAME: &'static str;
    fn put(self, out: &mut Vec<u8>);
}

macro_rules! vtk_scalar {
    ($($t:ty => $name:literal),*) => {$(
        impl VtkScalar for $t {
            const NAME: &'static str = $name;
            fn put(self, out: &mut Vec<u8>) {
                out.extend_from_slice(&self.to_le_bytes());
            }
        }
    )*};
}
vtk_scalar!(f64 => "Float64", i64 => "Int64", i32 => "Int32", u8 => "UInt8");

impl Appended {
    /// Encodes `values` (`components` per tuple) and returns its DataArray element.
    pub fn array<T: VtkScalar>(
        &mut self,
        name: Option<&str>,
        components: usize,
        values: impl IntoIterator<Item = T>,
    ) -> String {
        let mut raw = Vec::new();
        for v in values {
            v.put(&mut raw);
        }
        let offset = self.data.len();
        self.compressed(&raw);
        let name = name.map(|n| format!(" Name=\"{n}\"")).unwrap_or_default();
        let comps = if components > 1 {
            format!(" NumberOfComponents=\"{components}\"")
        } else {
            String::new()
        };
        format!(
            "<DataArray type=\"{}\"{name}{comps} format=\"appended\" offset=\"{offset}\"/>",
            T::NAME
        )
    }

    /// The header (blocks, block size, last block's size, each block's compressed size) and
    /// the compressed blocks.
    fn compressed(&mut self, raw: &[u8]) {
        let blocks: Vec<Vec<u8>> = raw
            .chunks(BLOCK)
            .map(|b| {
                let mut z =
                    flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::fast());
                // Writing to a Vec cannot fail.
                let _ = z.write_all(b);
                z.finish().unwrap_or_default()
            })
            .collect();
        let last = raw.len() % BLOCK;
        for h in [blocks.len(), BLOCK, last]
            .into_iter()
            .chain(blocks.iter().map(|b| b.len()))
        {
            self.data.extend_from_slice(&(h as u64).to_le_bytes());
        }
        for b in &blocks {
            self.data.extend_from_slice(b);
        }
    }

    /// The file: `xml` (the document up to, not including, `</VTKFile>`), the appended
    /// section, the closing tag.
    pub fn finish(self, xml: &str) -> Vec<u8> {
        let mut out = Vec::with_capacity(xml.len() + self.data.len() + 64);
        out.extend_from_slice(xml.as_bytes());
        out.extend_from_slice(b"  <AppendedData encoding=\"raw\">\n_");
        out.extend_from_slice(&self.data);
        // A reader finds the data's end at the last newline before the closing tag.
        out.extend_from_slice(b"\n  </AppendedData>\n</VTKFile>\n");
        out
    }
}

/// The root element every binary frame opens with.
pub fn vtk_file_open(kind: &str) -> String {
    format!(
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"{kind}\" version=\"1.0\" \
         byte_order=\"LittleEndian\" header_type=\"UInt64\" compressor=\"vtkZLibDataCompressor\">\n"
    )
}

/// A `.pvd` collection: the frames of one series with their times, rewritten (atomically)
/// after every frame so ParaView can open a run that is still going or was stopped.
pub struct Pvd {
    path: PathBuf,
    frames: Vec<(f64, String)>,
}

impl Pvd {
    pub fn new(path: PathBuf) -> Self {
        Pvd {
            path,
            frames: Vec::new(),
        }
    }

    /// Frames listed so far.
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// Lists `file` (a name in the collection's folder) at `time` and rewrites the collection.
    pub fn push(&mut self, time: f64, file: String) -> std::io::Result<()> {
        self.frames.push((time, file));
        let mut s = String::from("<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\" byte_order=\"LittleEndian\">\n  <Collection>\n");
        for (t, f) in &self.frames {
            let _ = writeln!(
                s,
                "    <DataSet timestep=\"{t:e}\" group=\"\" part=\"0\" file=\"{f}\"/>"
            );
        }
        s.push_str("  </Collection>\n</VTKFile>\n");
        atomic_write(&self.path, s.as_bytes())
    }
}

/// A series of particle frames in one folder.
pub struct VtuSeries {
    dir: PathBuf,
    stem: String,
    pvd: Pvd,
}

impl VtuSeries {
    pub fn new(dir: &Path, stem: &str) -> std::io::Result<Self> {
        std::fs::create_dir_all(dir)?;
        Ok(VtuSeries {
            dir: dir.to_path_buf(),
            stem: stem.to_string(),
            pvd: Pvd::new(dir.join(format!("{stem}.pvd"))),
        })
    }

    /// Writes the owned particles of `stores` (a rank field gives the store index) at `time`.
    pub fn write(&mut self, time: f64, stores: &[&Particles]) -> std::io::Result<PathBuf> {
        let name = format!("{}_{:05}.vtu", self.stem, self.pvd.len());
        let path = self.dir.join(&name);
        write_vtu(&path, stores)?;
        self.pvd.push(time, name)?;
        Ok(path)
    }
}

/// One VTU file of the owned particles of every store, in store order (ParaView needs none):
/// point data id, radius, rank (the store index), velocity and spin; one vertex cell per
/// particle.
pub fn write_vtu(path: &Path, stores: &[&Particles]) -> std::io::Result<()> {
    let n: usize = stores.iter().map(|p| p.n_owned).sum();
    let owned = || {
        stores
            .iter()
            .enumerate()
            .flat_map(|(r, p)| (0..p.n_owned).map(move |i| (r, *p, i)))
    };
    let mut a = Appended::default();
    let mut s = vtk_file_open("UnstructuredGrid");
    let _ = write!(
        s,
        "  <UnstructuredGrid>\n    <Piece NumberOfPoints=\"{n}\" NumberOfCells=\"{n}\">\n      \
         <PointData Scalars=\"radius\" Vectors=\"velocity\">\n"
    );
    let line = |s: &mut String, e: String| {
        let _ = writeln!(s, "        {e}");
    };
    line(
        &mut s,
        a.array(Some("id"), 1, owned().map(|(_, p, i)| p.id[i] as i64)),
    );
    line(
        &mut s,
        a.array(Some("radius"), 1, owned().map(|(_, p, i)| p.radius[i])),
    );
    line(
        &mut s,
        a.array(Some("rank"), 1, owned().map(|(r, _, _)| r as i32)),
    );
    line(
        &mut s,
        a.array(
            Some("velocity"),
            3,
            owned().flat_map(|(_, p, i)| [p.vel[i].x, p.vel[i].y, p.vel[i].z]),
        ),
    );
    line(
        &mut s,
        a.array(
            Some("spin"),
            3,
            owned().flat_map(|(_, p, i)| [p.omega[i].x, p.omega[i].y, p.omega[i].z]),
        ),
    );
    s.push_str("      </PointData>\n      <Points>\n");
    line(
        &mut s,
        a.array(
            None,
            3,
            owned().flat_map(|(_, p, i)| [p.pos[i].x, p.pos[i].y, p.pos[i].z]),
        ),
    );
    s.push_str("      </Points>\n      <Cells>\n");
    line(
        &mut s,
        a.array(Some("connectivity"), 1, (0..n).map(|k| k as i64)),
    );
    line(
        &mut s,
        a.array(Some("offsets"), 1, (0..n).map(|k| k as i64 + 1)),
    );
    // VTK_VERTEX.
    line(&mut s, a.array(Some("types"), 1, (0..n).map(|_| 1u8)));
    s.push_str("      </Cells>\n    </Piece>\n  </UnstructuredGrid>\n");
    atomic_write(path, &a.finish(&s))
}
