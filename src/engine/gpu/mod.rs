//! GPU engine (wgpu 30 + WGSL, SPEC §5, §11): adapter and device selection (the adapter's
//! own limits are requested), shader composition from the shared WGSL pieces in `shaders/`,
//! `#[repr(C)]` mirrors of the WGSL structs, and [`GpuSimulation`], which runs every stage
//! (bin, neighbours, forces, integrate, reduce, control) on the device; [`maps`] voxelises
//! the cumulative porosity maps (SPEC §10.3); [`chunks`] splits the neighbour list where one
//! binding cannot hold it. Diagnostic kernels run the WGSL contact law
//! and the double-single arithmetic on tables of inputs so that tests compare them with the
//! CPU reference.

pub mod chunks;
pub mod device;
pub mod kernels;
pub mod layout;
pub mod shaders;
pub mod simulation;

pub use device::{list_adapters, AdapterSummary, Gpu};
pub use simulation::GpuSimulation;
