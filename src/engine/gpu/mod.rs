//! GPU engine (wgpu 30 + WGSL, SPEC §5, §11).
//!
//! In place so far: adapter and device selection (the adapter's own limits are requested),
//! shader composition from the shared WGSL pieces in `shaders/`, `#[repr(C)]` mirrors of
//! the WGSL structs, and diagnostic kernels that run the WGSL contact law and the
//! double-single arithmetic on a table of inputs so that tests compare them with the CPU
//! reference. The stage kernels (bin, neighbours, forces, integrate, reduce) build on these.

pub mod device;
pub mod forces;
pub mod kernels;
pub mod layout;
pub mod shaders;

pub use device::{list_adapters, AdapterSummary, Gpu};
