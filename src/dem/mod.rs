//! Physics only: particles (structure of arrays), materials and the pair table, the contact
//! law, walls, the integrator, neighbour search with contact history, insertion and the
//! time-step limits. Nothing here knows about ranks, files or experiments.

pub mod check;
pub mod contact;
pub mod forces;
pub mod insertion;
pub mod integrate;
pub mod lanes;
pub mod material;
pub mod memory;
pub mod neighbour;
pub mod order;
pub mod particles;
pub mod periodic;
pub mod stability;
pub mod system;
pub mod walls;

pub use particles::{ParticleState, Particles, NO_KEY, V3};
pub use system::{DemSystem, NumericalError, Physics, Store};
