// Cell arithmetic of the uniform grid shared by the bin and neighbours stages. The stage
// declares `grid: Grid` (types.wgsl).

// Integer cell coordinates of a position, clamped into the grid.
fn cell_coords(p: vec3<f32>) -> vec3<i32> {
    let c = vec3<i32>(floor((p - grid.origin) / grid.cell));
    return clamp(c, vec3<i32>(0), vec3<i32>(grid.dims) - vec3<i32>(1));
}

// Linear index of cell coordinates (x fastest).
fn cell_index(c: vec3<i32>) -> u32 {
    let u = vec3<u32>(c);
    return u.x + grid.dims.x * (u.y + grid.dims.y * u.z);
}
