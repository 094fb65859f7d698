// Voxelisation of the cumulative porosity maps (SPEC §10.3), mirroring
// `analysis::maps::voxel_fill` and `analysis::maps::voxel_count`. Integer-exact: spheres come
// quantised in units of h/Q (Q = 4096) from the cuboid's corner, voxel centre i sits at
// i·Q + Q/2, and a voxel is solid when dx² + dy² + dz² < r² (see the module docs of
// `analysis::maps` for the argument and the ranges). WGSL has no 64-bit integers: squares
// (below 2^58) are u32 pairs. The cuboid is processed in z-slabs of `layers` layers from
// `k0`; the slab bitmap holds per layer `ny` rows of `words` u32, bit i of a row is voxel i.
// Needs nothing else.
//
// llvmpipe ends an invocation after 65,535 loop iterations in all; the host sizes the work
// (rows per fill item, layers per slab, the 32,768-voxel axis limit) to stay well below.

struct MapsParams {
    nx: u32,
    ny: u32,
    // u32 words per voxel row along x.
    words: u32,
    // First layer of the slab and its layer count.
    k0: u32,
    layers: u32,
    // Fill items of this dispatch, and the rows each covers.
    items: u32,
    rows_per_item: u32,
    _pad: u32,
}

// A sphere in quantised coordinates (h/Q from the cuboid's min corner).
struct VoxelSphere {
    x: i32,
    y: i32,
    z: i32,
    r: i32,
}

// One `voxel_fill` invocation: sphere `sphere` on layer `layer` (of the whole grid), rows
// row0 .. row0 + rows_per_item − 1 of its disc.
struct FillItem {
    sphere: u32,
    layer: u32,
    row0: u32,
}

const Q: i32 = 4096;
const HALF_Q: i32 = 2048;
// log2(Q): for i32, `>>` is arithmetic, so a >> Q_SHIFT is ⌊a / Q⌋ for either sign.
const Q_SHIFT: u32 = 12u;
const WORKGROUP: u32 = 64u;

@group(0) @binding(0) var<uniform> maps: MapsParams;
@group(0) @binding(1) var<storage, read> spheres: array<VoxelSphere>;
@group(0) @binding(2) var<storage, read> items: array<FillItem>;
// The slab bitmap, written by voxel_fill and read by the counts.
@group(0) @binding(3) var<storage, read_write> bitmap_fill: array<atomic<u32>>;
@group(0) @binding(4) var<storage, read> bitmap: array<u32>;
// Solid counts: along z per (j, i) over all slabs; along y per (k, i); along x per (k, j).
@group(0) @binding(5) var<storage, read_write> counts_z: array<u32>;
@group(0) @binding(6) var<storage, read_write> counts_y: array<u32>;
@group(0) @binding(7) var<storage, read_write> counts_x: array<u32>;

// Invocation index of a dispatch folded into two dimensions (the host keeps each under the
// adapter's workgroups per dimension).
fn flat_index(gid: vec3<u32>, groups: vec3<u32>) -> u32 {
    return gid.x + gid.y * groups.x * WORKGROUP;
}

// ---- 64-bit unsigned arithmetic on vec2<u32>(low, high) ----

// a·b exactly, from 16-bit halves.
fn mul_wide(a: u32, b: u32) -> vec2<u32> {
    let a0 = a & 0xffffu;
    let a1 = a >> 16u;
    let b0 = b & 0xffffu;
    let b1 = b >> 16u;
    let p00 = a0 * b0;
    let p01 = a0 * b1;
    let mid = p01 + a1 * b0;
    let mid_carry = select(0u, 0x10000u, mid < p01);
    let lo = p00 + (mid << 16u);
    let lo_carry = select(0u, 1u, lo < p00);
    return vec2<u32>(lo, a1 * b1 + (mid >> 16u) + mid_carry + lo_carry);
}

fn square(d: i32) -> vec2<u32> {
    let a = u32(abs(d));
    return mul_wide(a, a);
}

// a − b for a ≥ b.
fn sub_wide(a: vec2<u32>, b: vec2<u32>) -> vec2<u32> {
    return vec2<u32>(a.x - b.x, a.y - b.y - select(0u, 1u, a.x < b.x));
}

fn less_wide(a: vec2<u32>, b: vec2<u32>) -> bool {
    return a.y < b.y || (a.y == b.y && a.x < b.x);
}

fn wide_to_f32(a: vec2<u32>) -> f32 {
    return f32(a.y) * 4294967296.0 + f32(a.x);
}

// The largest w with w² < d, for 0 < d ≤ 2^60 (`analysis::maps::isqrt_below`). The f32 guess
// is within a few hundred of the root near 2^58; one Newton step on the exact residual d − w²
// brings it within one (a Newton step never lands below a square root, and rounding it
// loses at most ½, so mostly the first loop steps down once); the loops make it exact.
fn isqrt_below(d: vec2<u32>) -> u32 {
    var w = u32(sqrt(wide_to_f32(d)));
    if (w > 0u) {
        let w2 = mul_wide(w, w);
        var e = 0.0;
        if (less_wide(w2, d)) {
            e = wide_to_f32(sub_wide(d, w2));
        } else {
            e = -wide_to_f32(sub_wide(w2, d));
        }
        w = u32(max(i32(w) + i32(round(e / (2.0 * f32(w)))), 0));
    }
    loop {
        if (less_wide(mul_wide(w, w), d)) {
            break;
        }
        w = w - 1u;
    }
    loop {
        if (!less_wide(mul_wide(w + 1u, w + 1u), d)) {
            break;
        }
        w = w + 1u;
    }
    return w;
}

// ---- voxel geometry (`analysis::maps::voxel_centre`, `centre_span`) ----

fn voxel_centre(i: u32) -> i32 {
    return i32(i) * Q + HALF_Q;
}

// The voxels among 0..n whose centres lie in [c − w, c + w], as (first, last); empty when
// first > last. |c| < 2^30 and w < 2^29 keep every sum inside i32.
fn centre_span(c: i32, w: i32, n: u32) -> vec2<i32> {
    let first = -((HALF_Q + w - c) >> Q_SHIFT);
    let last = (c + w - HALF_Q) >> Q_SHIFT;
    return vec2<i32>(max(first, 0), min(last, i32(n) - 1));
}

// ORs bits a..=b into the bitmap row starting at word `row`.
fn set_bits(row: u32, a: u32, b: u32) {
    let wa = a / 32u;
    let wb = b / 32u;
    let first = 0xffffffffu << (a % 32u);
    let last = 0xffffffffu >> (31u - b % 32u);
    if (wa == wb) {
        atomicOr(&bitmap_fill[row + wa], first & last);
        return;
    }
    atomicOr(&bitmap_fill[row + wa], first);
    for (var w = wa + 1u; w < wb; w = w + 1u) {
        atomicOr(&bitmap_fill[row + w], 0xffffffffu);
    }
    atomicOr(&bitmap_fill[row + wb], last);
}

// One invocation per fill item: the chords of one sphere on the rows of one layer.
@compute @workgroup_size(64)
fn voxel_fill(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let n = flat_index(gid, groups);
    if (n >= maps.items) {
        return;
    }
    let item = items[n];
    let s = spheres[item.sphere];
    let r2 = square(s.r);
    let dz2 = square(voxel_centre(item.layer) - s.z);
    if (!less_wide(dz2, r2)) {
        return;
    }
    let disc = sub_wide(r2, dz2);
    let rows = centre_span(s.y, i32(isqrt_below(disc)), maps.ny);
    let j0 = max(rows.x, i32(item.row0));
    let j1 = min(rows.y, i32(item.row0 + maps.rows_per_item) - 1);
    let layer = (item.layer - maps.k0) * maps.ny * maps.words;
    for (var j = j0; j <= j1; j = j + 1) {
        // dy² < disc on these rows: every one has a chord.
        let d = sub_wide(disc, square(voxel_centre(u32(j)) - s.y));
        let span = centre_span(s.x, i32(isqrt_below(d)), maps.nx);
        if (span.x <= span.y) {
            set_bits(layer + u32(j) * maps.words, u32(span.x), u32(span.y));
        }
    }
}

fn solid_bit(l: u32, j: u32, i: u32) -> u32 {
    return (bitmap[(l * maps.ny + j) * maps.words + i / 32u] >> (i % 32u)) & 1u;
}

// One invocation per column (i, j): its solid voxels in the slab, added to counts_z.
@compute @workgroup_size(64)
fn voxel_count_z(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let n = flat_index(gid, groups);
    if (n >= maps.nx * maps.ny) {
        return;
    }
    let i = n % maps.nx;
    let j = n / maps.nx;
    var c = 0u;
    for (var l = 0u; l < maps.layers; l = l + 1u) {
        c = c + solid_bit(l, j, i);
    }
    counts_z[n] = counts_z[n] + c;
}

// One invocation per (layer, i): the solid voxels along y.
@compute @workgroup_size(64)
fn voxel_count_y(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let n = flat_index(gid, groups);
    if (n >= maps.nx * maps.layers) {
        return;
    }
    let i = n % maps.nx;
    let l = n / maps.nx;
    var c = 0u;
    for (var j = 0u; j < maps.ny; j = j + 1u) {
        c = c + solid_bit(l, j, i);
    }
    let out = (maps.k0 + l) * maps.nx + i;
    counts_y[out] = counts_y[out] + c;
}

// One invocation per (layer, j): the solid voxels along x, a word at a time.
@compute @workgroup_size(64)
fn voxel_count_x(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let n = flat_index(gid, groups);
    if (n >= maps.ny * maps.layers) {
        return;
    }
    let j = n % maps.ny;
    let l = n / maps.ny;
    let row = (l * maps.ny + j) * maps.words;
    var c = 0u;
    for (var w = 0u; w < maps.words; w = w + 1u) {
        c = c + countOneBits(bitmap[row + w]);
    }
    let out = (maps.k0 + l) * maps.ny + j;
    counts_x[out] = counts_x[out] + c;
}
