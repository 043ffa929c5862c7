//! Output: VTK files for ParaView (and, with the runner, the Parquet tables and reports).

pub mod vtk;
