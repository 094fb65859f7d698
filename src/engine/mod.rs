//! The simulation engine: particle state, contact list and the stage pipeline of SPEC §11.
//!
//! [`pipeline::Simulation::step`] runs the stages in order; each stage is a function of the
//! same name in [`cpu`] (`bin`, `neighbours`, `forces`, `integrate`, `reduce`), the CPU
//! reference that the WGSL kernels mirror.

pub mod backend;
pub mod control;
pub mod cpu;
pub mod gpu;
pub mod memory;
pub mod pipeline;
pub mod sizing;
pub mod state;

pub use backend::{Backend, Device, Engine};
pub use pipeline::{SimState, Simulation};
pub use state::*;
