//! Sizes that both engines and the memory estimate ([`crate::engine::memory`]) share: the
//! cell grid's shape and its cell budget, and the GPU list's capacity rules. One definition
//! each, so that the estimate cannot drift from what the engines allocate.

use glam::DVec3;

/// Fewest cells a grid is allowed at any particle count.
pub const MIN_CELLS: u64 = 64;
/// Most cells per particle of the CPU cell grid (`engine::cpu::bin`) before the cell size is
/// enlarged (keeps memory bounded when a few particles fly far away).
pub const CPU_CELLS_PER_PARTICLE: u64 = 8;
/// Most cells per particle of the GPU's device grid.
pub const GPU_CELLS_PER_PARTICLE: u64 = 4;
/// Headroom when the GPU list buffers grow: capacity over the list they hold.
pub const GPU_LIST_GROWTH: f64 = 1.25;
/// The GPU list's capacity at upload: this many entries per particle at least.
pub const GPU_MIN_ENTRIES_PER_PARTICLE: u64 = 12;
/// Workgroup size of the GPU's per-particle kernels (`@workgroup_size(64)` in `shaders/`),
/// one reduction partial each.
pub const GPU_WORKGROUP: u32 = 64;

/// Cell size (at least `min_cell_m`, enlarged by 1.25 at a time until the grid has at most
/// `max_cells` cells, and at least [`MIN_CELLS`] are allowed) and cells per axis of a grid
/// over a box of size `extent`.
pub fn grid_shape(extent: DVec3, min_cell_m: f64, max_cells: f64) -> (f64, [u64; 3]) {
    let dims_for = |cell: f64| {
        [
            (extent.x / cell).floor() as u64 + 1,
            (extent.y / cell).floor() as u64 + 1,
            (extent.z / cell).floor() as u64 + 1,
        ]
    };
    let limit = max_cells.max(MIN_CELLS as f64);
    let mut cell = min_cell_m;
    let mut d = dims_for(cell);
    while (d[0] * d[1] * d[2]) as f64 > limit {
        cell *= 1.25;
        d = dims_for(cell);
    }
    (cell, d)
}
