// Diagnostic kernel: the integer square root of maps.wgsl over a table of 64-bit values, so
// that tests can compare it with `analysis::maps::isqrt_below` across the whole range the
// maps use (the voxelisation itself rarely puts a chord end within one quantum of a voxel
// centre, so an off-by-one root would hide there). Needs maps.wgsl.

@group(0) @binding(8) var<storage, read> isqrt_cases: array<vec2<u32>>;
@group(0) @binding(9) var<storage, read_write> isqrt_roots: array<u32>;

@compute @workgroup_size(64)
fn isqrt_check(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if (i >= arrayLength(&isqrt_roots)) {
        return;
    }
    isqrt_roots[i] = isqrt_below(isqrt_cases[i]);
}
