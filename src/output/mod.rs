//! Files a run writes while it runs, for looking at it: VTK series that ParaView opens (the
//! particles as `.vtu` frames, the background grid's ranks and weights as `.vti` frames, each
//! series with its `.pvd`) and pictures of the particles coloured by owning rank. The tables
//! of results are `results`'; this room only draws the state of one run.

pub mod grid;
pub mod pictures;
pub mod vtk;
