//! Centres and adjacency graph of a regular 3D grid of cells.
//!
//! The DEM side bins particles into a regular background grid; these helpers give that grid in
//! the form the partitioners read. Cells are numbered x fastest: `c = i + nx * (j + ny * k)`,
//! which is also the order of [`grid_centres`]. Neighbour lists are sorted ascending.

use crate::{Graph, PartitionError};

/// Which cells count as neighbours in [`grid_graph`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Stencil {
    /// The 6 face neighbours (what a halo of face-sharing cells needs; METIS's usual graph).
    #[default]
    Face6,
    /// All 26 cells sharing a face, edge or corner (what a DEM contact search touches).
    Full26,
}

/// An owned CSR graph (see [`Graph`] for the layout).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct CsrGraph {
    /// Row offsets, `cells + 1` entries.
    pub xadj: Vec<usize>,
    /// Concatenated neighbour lists.
    pub adjncy: Vec<usize>,
}

impl CsrGraph {
    /// Borrows the graph for a [`crate::Problem`].
    pub fn as_graph(&self) -> Graph<'_> {
        Graph {
            xadj: &self.xadj,
            adjncy: &self.adjncy,
        }
    }

    /// The vertex count.
    pub fn cells(&self) -> usize {
        self.xadj.len().saturating_sub(1)
    }
}

/// The index of cell `(i, j, k)` in a grid of `dims` cells (x fastest).
pub fn cell_index(dims: [usize; 3], ijk: [usize; 3]) -> usize {
    ijk[0] + dims[0] * (ijk[1] + dims[1] * ijk[2])
}

/// The centres of a `dims[0] x dims[1] x dims[2]` grid whose lowest corner is `origin` and whose
/// cells measure `cell` along each axis, in cell-index order. Fails with
/// [`PartitionError::GridTooLarge`] if the cell count overflows `usize`.
pub fn grid_centres(
    dims: [usize; 3],
    origin: [f64; 3],
    cell: [f64; 3],
) -> Result<Vec<[f64; 3]>, PartitionError> {
    let n = cell_count(dims)?;
    let mut out = Vec::with_capacity(n);
    for k in 0..dims[2] {
        let z = origin[2] + (k as f64 + 0.5) * cell[2];
        for j in 0..dims[1] {
            let y = origin[1] + (j as f64 + 0.5) * cell[1];
            for i in 0..dims[0] {
                out.push([origin[0] + (i as f64 + 0.5) * cell[0], y, z]);
            }
        }
    }
    Ok(out)
}

fn cell_count(dims: [usize; 3]) -> Result<usize, PartitionError> {
    dims[0]
        .checked_mul(dims[1])
        .and_then(|v| v.checked_mul(dims[2]))
        .ok_or(PartitionError::GridTooLarge { dims })
}

/// The CSR adjacency graph of a `dims` grid with the given stencil (no periodicity: boundary
/// cells have fewer neighbours). Fails with [`PartitionError::GridTooLarge`] if the cell or edge
/// count overflows `usize`.
pub fn grid_graph(dims: [usize; 3], stencil: Stencil) -> Result<CsrGraph, PartitionError> {
    periodic_grid_graph(dims, stencil, [false; 3])
}

/// [`grid_graph`] of a grid that wraps around the axes marked in `periodic`: a cell on a
/// periodic face neighbours the cells on the opposite face, as the particles across it do.
/// Each neighbour is listed once and no cell is its own neighbour (along a periodic axis of
/// one or two cells the wrap reaches the cell itself or the same neighbour twice), so the
/// graph stays simple, as METIS requires; each list is sorted.
pub fn periodic_grid_graph(
    dims: [usize; 3],
    stencil: Stencil,
    periodic: [bool; 3],
) -> Result<CsrGraph, PartitionError> {
    let n = cell_count(dims)?;
    let per_cell = match stencil {
        Stencil::Face6 => 6,
        Stencil::Full26 => 26,
    };
    let max_edges = n
        .checked_mul(per_cell)
        .ok_or(PartitionError::GridTooLarge { dims })?;
    // Offsets in x/y/z order of the flattened index, so each list comes out sorted.
    let offsets: Vec<[isize; 3]> = match stencil {
        Stencil::Face6 => vec![
            [0, 0, -1],
            [0, -1, 0],
            [-1, 0, 0],
            [1, 0, 0],
            [0, 1, 0],
            [0, 0, 1],
        ],
        Stencil::Full26 => {
            let mut v = Vec::with_capacity(26);
            for dz in -1..=1isize {
                for dy in -1..=1isize {
                    for dx in -1..=1isize {
                        if (dx, dy, dz) != (0, 0, 0) {
                            v.push([dx, dy, dz]);
                        }
                    }
                }
            }
            v
        }
    };
    let mut xadj = Vec::with_capacity(n + 1);
    let mut adjncy = Vec::with_capacity(max_edges);
    xadj.push(0);
    let d = dims.map(|d| d as isize);
    // An index along an axis, wrapped where the axis is periodic; None outside the grid.
    let wrap = |x: isize, k: usize| -> Option<isize> {
        if (0..d[k]).contains(&x) {
            Some(x)
        } else if periodic[k] && d[k] > 0 {
            Some(x.rem_euclid(d[k]))
        } else {
            None
        }
    };
    let wraps = periodic.iter().zip(&dims).any(|(&p, &n)| p && n > 0);
    for k in 0..d[2] {
        for j in 0..d[1] {
            for i in 0..d[0] {
                let me = (i + d[0] * (j + d[1] * k)) as usize;
                let start = adjncy.len();
                for o in &offsets {
                    if let (Some(a), Some(b), Some(c)) =
                        (wrap(i + o[0], 0), wrap(j + o[1], 1), wrap(k + o[2], 2))
                    {
                        let nb = (a + d[0] * (b + d[1] * c)) as usize;
                        if nb != me {
                            adjncy.push(nb);
                        }
                    }
                }
                if wraps {
                    // Wrapped neighbours break the offsets' order and may repeat.
                    adjncy[start..].sort_unstable();
                    let mut w = start;
                    for r in start..adjncy.len() {
                        if w == start || adjncy[r] != adjncy[w - 1] {
                            adjncy[w] = adjncy[r];
                            w += 1;
                        }
                    }
                    adjncy.truncate(w);
                }
                xadj.push(adjncy.len());
            }
        }
    }
    Ok(CsrGraph { xadj, adjncy })
}
