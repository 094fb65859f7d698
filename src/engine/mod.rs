//! The simulation engine: particle state, contact list and the stage pipeline of SPEC §11.
//!
//! The stages and their one order are [`stages::STAGES`] and [`stages::STEP`]: both engines
//! follow that list ([`pipeline::Simulation::step`] with the CPU twins in [`cpu`], the GPU
//! host in [`gpu`] with the WGSL kernels of `shaders/`).

pub mod backend;
pub mod control;
pub mod cpu;
pub mod gpu;
pub mod memory;
pub mod pipeline;
pub mod sizing;
pub mod stages;
pub mod state;

pub use backend::{Backend, Device, Engine};
pub use pipeline::{SimState, Simulation};
pub use state::*;
