// Stage 1, bin: the cell of every particle and a counting sort by cell (atomic counts, the
// prefix scan of scan.wgsl, atomic scatter), as SPEC §11 describes. The order of particles
// within a cell depends on the scheduling of the scatter's atomics; nothing downstream
// depends on it, because the neighbours stage sorts every list by partner id. The twin of
// engine::cpu::bin. Needs types.wgsl, cells.wgsl.

@group(0) @binding(0) var<uniform> params: StepParams;
@group(0) @binding(1) var<uniform> grid: Grid;
@group(0) @binding(2) var<storage, read> pos_hi: array<vec4<f32>>;
// Counts per cell, then (after the scan) the cell starts; n_cells + 1 long.
@group(0) @binding(3) var<storage, read_write> cell_start: array<atomic<u32>>;
@group(0) @binding(4) var<storage, read_write> cell_of: array<u32>;
@group(0) @binding(5) var<storage, read_write> cursor: array<atomic<u32>>;
@group(0) @binding(6) var<storage, read_write> sorted: array<u32>;

// Zeroes the counts and cursors (grid-stride loop: the cell count may exceed one
// dimension of workgroups).
@compute @workgroup_size(64)
fn bin_clear(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    for (var k = gid.x; k <= grid.n_cells; k = k + groups.x * 64u) {
        atomicStore(&cell_start[k], 0u);
        atomicStore(&cursor[k], 0u);
    }
}

@compute @workgroup_size(64)
fn bin_count(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if (i >= params.n_particles) {
        return;
    }
    let c = cell_index(cell_coords(pos_hi[i].xyz));
    cell_of[i] = c;
    atomicAdd(&cell_start[c], 1u);
}

@compute @workgroup_size(64)
fn bin_scatter(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if (i >= params.n_particles) {
        return;
    }
    let c = cell_of[i];
    let slot = atomicLoad(&cell_start[c]) + atomicAdd(&cursor[c], 1u);
    sorted[slot] = i;
}
