//! tabletdem — discrete element simulation of pharmaceutical tablet compaction and
//! disintegration (see `../shared/SPEC.md`).
//!
//! The crate is layered the way SPEC §11 and STYLE.md describe:
//! - [`config`]: TOML configuration, validation, material and formulation presets;
//! - [`physics`]: pure laws (Luding normal law, tangential friction, contact geometry,
//!   critical time step);
//! - [`engine`]: the particle state, the contact list and the stages of one step (listed
//!   once, in order, in [`engine::stages`]), with the CPU reference stages in
//!   [`engine::cpu`] and the GPU host in [`engine::gpu`];
//! - [`protocol`]: what drives a run (size sampling, loose packing, die compaction, ejection);
//! - [`analysis`]: diagnostics that only read the state (voxel porosity, tablet height);
//! - [`io`]: CSV and JSON outputs, written atomically;
//! - [`stop`]: the stop request of a signal, which every layer's long loops ask.

pub mod analysis;
pub mod config;
pub mod engine;
pub mod error;
pub mod io;
pub mod physics;
pub mod protocol;
pub mod stop;

pub use error::{Error, Result};
