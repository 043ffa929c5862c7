//! The run's files for looking at it, written from the current state: VTU particle frames,
//! background-grid frames of the decomposition, and rank pictures. Collective under MPI (the
//! states are gathered); only the process holding the series (rank 0) writes. The formats
//! are `output`'s.

use super::Simulation;
use crate::dem::Particles;
use crate::domain::Transport;
use crate::output::grid::GridSeries;
use crate::output::pictures::rank_picture;
use crate::output::vtk::VtuSeries;
use std::path::Path;

impl<T: Transport> Simulation<'_, T> {
    /// Draws every particle coloured by its owning rank to `path` (only `root` draws).
    pub(super) fn rank_picture(&mut self, path: &Path, root: bool) -> std::io::Result<()> {
        let per_rank = self.dom.gather_rank_states();
        if !root {
            return Ok(());
        }
        let title = format!(
            "{}: particles by owning rank at t = {:.3} s ({} ranks, {})",
            self.scene.name,
            self.dom.time,
            self.balancer.ranks,
            self.balancer.partitioner_name()
        );
        rank_picture(path, &title, self.scene.phys.bounds, &per_rank)
    }

    /// Writes a VTU frame of the particles and, when `grid` is given, a .vti frame of the
    /// background grid of the current decomposition (CellData "rank", "weight" and
    /// "particles"). The cell counts are gathered either way: collective under MPI, where
    /// only rank 0 holds the series.
    pub(super) fn write_frame(
        &mut self,
        vtu: Option<&mut VtuSeries>,
        grid: Option<&mut GridSeries>,
    ) -> std::io::Result<()> {
        let time = self.dom.time;
        if self.dom.distributed() {
            let per_rank: Vec<Particles> = self
                .dom
                .gather_rank_states()
                .iter()
                .map(|states| {
                    let mut p = Particles::default();
                    for s in states {
                        p.push_owned(s);
                    }
                    p
                })
                .collect();
            if let Some(v) = vtu {
                v.write(time, &per_rank.iter().collect::<Vec<_>>())?;
            }
        } else if let Some(v) = vtu {
            v.write(time, &self.dom.stores())?;
        }
        let counts = self.dom.cell_counts();
        let weights = self.balancer.weights.cells(&counts);
        if let Some(g) = grid {
            g.write(
                time,
                &self.dom.decomp.grid,
                &self.dom.decomp.owner,
                &weights,
                &counts,
            )?;
        }
        Ok(())
    }
}
