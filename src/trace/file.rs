//! The trace file: a compact binary layout, written whole under a temporary name and
//! renamed (a reader never sees half a trace), read back with its every field checked.
//!
//! Layout (all integers LEB128 varints unless said; f64 as 8 bytes little-endian):
//! ```text
//! "DEMBALTR"  8 bytes magic
//! version     u32 little-endian (5; 4 had no periodic axes, 3 one cubic cell_size)
//! header      u32 little-endian length, then that many bytes of JSON: scene, scene_doc,
//!             code_version, dt, every, dims [3], origin [3], cell_size [3] (the cell edge
//!             per axis), periodic [3] (booleans: the grid wraps around the axis), steps
//! intervals   repeated until the end marker:
//!   first, last                       steps (first..=last)
//!   time                              f64
//!   n_builds, then each build step - first
//!   n_cells, then per cell (ascending): cell - previous cell (the first: cell),
//!             particle_steps, wall_contacts, wall_checks, binned, now
//!   n_pairs, then per pair (ascending by (a, b)): a - previous a, b - a,
//!             slot_steps, contacts, listed
//!   n_image_pairs, then the pairs through a periodic face, the same way
//!   n_moves, then per move (ascending by (from, to)): from - previous from,
//!             zigzag(to - from), particles
//!   n_build_moves, then the same per move between consecutive builds
//! "DEMBALEN"  8 bytes end marker, then the number of intervals
//! ```
//! A cell or pair with nothing to say is not written. The size per million cell-samples
//! (occupied cells summed over intervals) is what `dembal sim --trace` prints at the end.

use super::{CellSums, Header, Interval, PairSums, Trace};
use std::path::Path;

const MAGIC: &[u8; 8] = b"DEMBALTR";
const END: &[u8; 8] = b"DEMBALEN";
const VERSION: u32 = 5;

fn varint(out: &mut Vec<u8>, mut v: u64) {
    loop {
        let b = (v & 0x7f) as u8;
        v >>= 7;
        if v == 0 {
            out.push(b);
            return;
        }
        out.push(b | 0x80);
    }
}

fn zigzag(v: i64) -> u64 {
    ((v << 1) ^ (v >> 63)) as u64
}

fn unzigzag(v: u64) -> i64 {
    ((v >> 1) as i64) ^ -((v & 1) as i64)
}

/// The bytes of `trace`.
pub fn encode(trace: &Trace) -> Vec<u8> {
    let mut out = Vec::new();
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&VERSION.to_le_bytes());
    let h = &trace.header;
    let json = serde_json::json!({
        "scene": h.scene, "scene_doc": h.scene_doc, "code_version": h.code_version,
        "dt": h.dt, "every": h.every, "dims": h.dims, "origin": h.origin,
        "cell_size": h.cell_size, "periodic": h.periodic, "steps": h.steps,
    })
    .to_string();
    out.extend_from_slice(&(json.len() as u32).to_le_bytes());
    out.extend_from_slice(json.as_bytes());
    for iv in &trace.intervals {
        varint(&mut out, iv.first);
        varint(&mut out, iv.last);
        out.extend_from_slice(&iv.time.to_le_bytes());
        varint(&mut out, iv.builds.len() as u64);
        for &b in &iv.builds {
            varint(&mut out, b - iv.first);
        }
        varint(&mut out, iv.cells.len() as u64);
        let mut prev = 0u64;
        for (&c, s) in &iv.cells {
            varint(&mut out, c as u64 - prev);
            prev = c as u64;
            for v in [
                s.particle_steps,
                s.wall_contacts,
                s.wall_checks,
                s.binned,
                s.now,
            ] {
                varint(&mut out, v);
            }
        }
        for pairs in [&iv.pairs, &iv.image_pairs] {
            varint(&mut out, pairs.len() as u64);
            let mut prev = 0u64;
            for (&(a, b), s) in pairs {
                varint(&mut out, a as u64 - prev);
                prev = a as u64;
                varint(&mut out, (b - a) as u64);
                for v in [s.slot_steps, s.contacts, s.listed] {
                    varint(&mut out, v);
                }
            }
        }
        for moves in [&iv.moves, &iv.build_moves] {
            varint(&mut out, moves.len() as u64);
            let mut prev = 0u64;
            for (&(from, to), &n) in moves {
                varint(&mut out, from as u64 - prev);
                prev = from as u64;
                varint(&mut out, zigzag(to as i64 - from as i64));
                varint(&mut out, n);
            }
        }
    }
    out.extend_from_slice(END);
    varint(&mut out, trace.intervals.len() as u64);
    out
}

/// Writes `trace` to `path` (atomically).
pub fn write(path: &Path, trace: &Trace) -> std::io::Result<u64> {
    let bytes = encode(trace);
    crate::util::atomic_write(path, &bytes)?;
    Ok(bytes.len() as u64)
}

struct Rd<'a> {
    b: &'a [u8],
    at: usize,
}

impl Rd<'_> {
    fn take(&mut self, n: usize) -> Result<&[u8], String> {
        let s = self
            .b
            .get(self.at..self.at + n)
            .ok_or_else(|| format!("truncated at byte {}", self.at))?;
        self.at += n;
        Ok(s)
    }
    fn varint(&mut self) -> Result<u64, String> {
        let mut v = 0u64;
        for shift in (0..64).step_by(7) {
            let b = self.take(1)?[0];
            v |= ((b & 0x7f) as u64) << shift;
            if b & 0x80 == 0 {
                return Ok(v);
            }
        }
        Err(format!("a number longer than 64 bits at byte {}", self.at))
    }
    fn varints<const N: usize>(&mut self) -> Result<[u64; N], String> {
        let mut v = [0u64; N];
        for x in &mut v {
            *x = self.varint()?;
        }
        Ok(v)
    }
    fn u32(&mut self) -> Result<u32, String> {
        let v = self.varint()?;
        u32::try_from(v).map_err(|_| format!("cell index {v} out of range at byte {}", self.at))
    }
    fn f64(&mut self) -> Result<f64, String> {
        Ok(f64::from_le_bytes(
            self.take(8)?.try_into().expect("8 bytes"),
        ))
    }
}

/// Reads the trace in `bytes`; errors say what is wrong and where.
pub fn decode(bytes: &[u8]) -> Result<Trace, String> {
    let mut r = Rd { b: bytes, at: 0 };
    if r.take(8)? != MAGIC {
        return Err("not a dembal trace (no DEMBALTR magic)".into());
    }
    let version = u32::from_le_bytes(r.take(4)?.try_into().expect("4 bytes"));
    if version != VERSION {
        return Err(format!(
            "trace version {version}; this dembal reads version {VERSION}"
        ));
    }
    let len = u32::from_le_bytes(r.take(4)?.try_into().expect("4 bytes")) as usize;
    let json: serde_json::Value =
        serde_json::from_slice(r.take(len)?).map_err(|e| format!("header is not JSON: {e}"))?;
    let num = |k: &str| {
        json[k]
            .as_f64()
            .ok_or_else(|| format!("header field `{k}` missing"))
    };
    let arr = |k: &str| -> Result<[f64; 3], String> {
        let a = json[k]
            .as_array()
            .filter(|a| a.len() == 3)
            .ok_or_else(|| format!("header field `{k}` is not three numbers"))?;
        Ok([0, 1, 2].map(|i| a[i].as_f64().unwrap_or(f64::NAN)))
    };
    let text = |k: &str| json[k].as_str().unwrap_or_default().to_string();
    let dims = arr("dims")?;
    let header = Header {
        scene: text("scene"),
        scene_doc: text("scene_doc"),
        code_version: text("code_version"),
        dt: num("dt")?,
        every: num("every")? as u64,
        dims: dims.map(|x| x as usize),
        origin: arr("origin")?,
        cell_size: arr("cell_size")?,
        periodic: {
            let a = json["periodic"]
                .as_array()
                .filter(|a| a.len() == 3 && a.iter().all(|b| b.is_boolean()))
                .ok_or("header field `periodic` is not three booleans")?;
            [0, 1, 2].map(|i| a[i].as_bool() == Some(true))
        },
        steps: num("steps")? as u64,
    };
    let n_cells = header.n_cells() as u64;
    let mut intervals = Vec::new();
    loop {
        if r.b.get(r.at..r.at + 8) == Some(END.as_slice()) {
            r.at += 8;
            let n = r.varint()?;
            if n != intervals.len() as u64 {
                return Err(format!(
                    "end marker counts {n} intervals, the file holds {}",
                    intervals.len()
                ));
            }
            return Ok(Trace { header, intervals });
        }
        let mut iv = Interval {
            first: r.varint()?,
            last: r.varint()?,
            time: r.f64()?,
            ..Interval::default()
        };
        for _ in 0..r.varint()? {
            iv.builds.push(iv.first + r.varint()?);
        }
        let mut prev = 0u64;
        for _ in 0..r.varint()? {
            prev += r.u32()? as u64;
            if prev >= n_cells {
                return Err(format!("cell {prev} outside the {n_cells}-cell grid"));
            }
            let [particle_steps, wall_contacts, wall_checks, binned, now] = r.varints()?;
            let sums = CellSums {
                particle_steps,
                wall_contacts,
                wall_checks,
                binned,
                now,
            };
            iv.cells.insert(prev as u32, sums);
        }
        for pairs in [&mut iv.pairs, &mut iv.image_pairs] {
            let mut prev = 0u64;
            for _ in 0..r.varint()? {
                prev += r.u32()? as u64;
                let b = prev + r.u32()? as u64;
                if b >= n_cells {
                    return Err(format!("cell {b} outside the {n_cells}-cell grid"));
                }
                let [slot_steps, contacts, listed] = r.varints()?;
                let sums = PairSums {
                    slot_steps,
                    contacts,
                    listed,
                };
                pairs.insert((prev as u32, b as u32), sums);
            }
        }
        for moves in [&mut iv.moves, &mut iv.build_moves] {
            let mut prev = 0u64;
            for _ in 0..r.varint()? {
                prev += r.u32()? as u64;
                let to = prev as i64 + unzigzag(r.varint()?);
                if to < 0 || to as u64 >= n_cells {
                    return Err(format!("move to cell {to} outside the grid"));
                }
                let n = r.varint()?;
                moves.insert((prev as u32, to as u32), n);
            }
        }
        intervals.push(iv);
    }
}

/// Reads the trace at `path`.
pub fn read(path: &Path) -> Result<Trace, String> {
    let bytes = std::fs::read(path).map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
    decode(&bytes).map_err(|e| format!("{}: {e}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Trace {
        let mut iv = Interval {
            first: 1,
            last: 100,
            time: 1e-3,
            builds: vec![1, 40, 77],
            ..Interval::default()
        };
        iv.cells.insert(
            3,
            CellSums {
                particle_steps: 500,
                wall_contacts: 7,
                wall_checks: 40,
                binned: 15,
                now: 5,
            },
        );
        iv.cells.insert(
            900,
            CellSums {
                particle_steps: 1 << 40,
                ..CellSums::default()
            },
        );
        iv.pairs.insert(
            (3, 3),
            PairSums {
                slot_steps: 1000,
                contacts: 300,
                listed: 30,
            },
        );
        iv.pairs.insert(
            (3, 4),
            PairSums {
                slot_steps: 10,
                contacts: 0,
                listed: 1,
            },
        );
        iv.image_pairs.insert(
            (3, 900),
            PairSums {
                slot_steps: 40,
                contacts: 12,
                listed: 2,
            },
        );
        iv.moves.insert((4, 3), 2);
        iv.build_moves.insert((3, 4), 5);
        iv.moves.insert((900, 899), 1);
        Trace {
            header: Header {
                scene: "s".into(),
                scene_doc: "{\"a\":1}".into(),
                code_version: "0.1.0".into(),
                dt: 1e-5,
                every: 100,
                dims: [10, 10, 10],
                origin: [0.0, -1.0, 0.5],
                cell_size: [0.01, 0.012, 0.01],
                periodic: [false, true, false],
                steps: 100,
            },
            intervals: vec![
                iv.clone(),
                Interval {
                    first: 101,
                    last: 200,
                    ..iv
                },
            ],
        }
    }

    #[test]
    fn a_trace_reads_back_equal() {
        let t = sample();
        assert_eq!(decode(&encode(&t)).expect("valid"), t);
    }

    #[test]
    fn a_truncated_or_foreign_file_is_refused() {
        let b = encode(&sample());
        for cut in [0, 5, 20, b.len() / 2, b.len() - 1] {
            assert!(decode(&b[..cut]).is_err(), "cut at {cut} read as a trace");
        }
        let mut other = b.clone();
        other[0] = b'X';
        assert!(decode(&other).unwrap_err().contains("magic"));
    }
}
