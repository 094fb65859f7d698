// Stage 2, neighbours: the Verlet list in CSR form with a skin (SPEC §11). Four passes run
// only on steps that rebuild: `neighbours_count` counts each particle's partners within
// ri + rj + skin (the 27 cells around it), scan.wgsl turns the counts into offsets,
// `neighbours_check` refuses a list larger than the buffers (the control stage halts and the
// host grows them: nothing is dropped), `neighbours_fill` writes each list sorted by partner
// id and carries every history over from the previous list by binary search on the partner,
// and `neighbours_commit` makes the new list current and records the reference positions
// of the displacement criterion. The list is split by particle into chunks (ListParams in
// types.wgsl): count, fill and commit run once per chunk with that chunk's entry buffers
// bound and `chunk` saying which particles they are; the check covers every chunk. Particle
// ids equal indices on the device. The twin of engine::cpu::neighbours. Needs types.wgsl,
// cells.wgsl.

@group(0) @binding(0) var<uniform> params: StepParams;
@group(0) @binding(1) var<uniform> grid: Grid;
@group(0) @binding(2) var<uniform> list: ListParams;
@group(0) @binding(3) var<storage, read> pos_hi: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read> pos_lo: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read> cell_start: array<u32>;
@group(0) @binding(6) var<storage, read> sorted: array<u32>;
@group(0) @binding(7) var<storage, read_write> offsets: array<u32>;
@group(0) @binding(8) var<storage, read_write> entries: array<Entry>;
@group(0) @binding(9) var<storage, read_write> new_offsets: array<u32>;
@group(0) @binding(10) var<storage, read_write> new_entries: array<Entry>;
@group(0) @binding(11) var<storage, read_write> ctrl: Control;
@group(0) @binding(12) var<storage, read_write> args: array<u32>;
@group(0) @binding(13) var<storage, read_write> ref_hi: array<vec4<f32>>;
@group(0) @binding(14) var<storage, read_write> ref_lo: array<vec4<f32>>;
@group(0) @binding(15) var<storage, read> info: array<vec2<u32>>;     // id, material
@group(0) @binding(16) var<uniform> chunk: ListChunk;

// Inserts partner j into the sorted list of `count` partners at `base`.
fn insert_sorted(base: u32, count: u32, j: u32) {
    var k = count;
    loop {
        if (k == 0u) {
            break;
        }
        let previous = new_entries[base + k - 1u].partner;
        if (previous < j) {
            break;
        }
        new_entries[base + k].partner = previous;
        k = k - 1u;
    }
    new_entries[base + k].partner = j;
}

// Counts the partners of i within reach; with `fill`, also inserts them at `base`.
fn gather(i: u32, fill: bool, base: u32) -> u32 {
    let hi = pos_hi[i];
    let lo = pos_lo[i].xyz;
    let c = cell_coords(hi.xyz);
    // The tablets of a batch share the space; only partners of the same tablet count.
    let tablet = tablet_of(info[i].y, params.materials_per_tablet);
    var count = 0u;
    for (var dz = -1; dz <= 1; dz = dz + 1) {
        for (var dy = -1; dy <= 1; dy = dy + 1) {
            for (var dx = -1; dx <= 1; dx = dx + 1) {
                let q = c + vec3<i32>(dx, dy, dz);
                if (any(q < vec3<i32>(0)) || any(q >= vec3<i32>(grid.dims))) {
                    continue;
                }
                let cell = cell_index(q);
                for (var s = cell_start[cell]; s < cell_start[cell + 1u]; s = s + 1u) {
                    let j = sorted[s];
                    if (j == i || tablet_of(info[j].y, params.materials_per_tablet) != tablet) {
                        continue;
                    }
                    let d = (pos_hi[j].xyz - hi.xyz) + (pos_lo[j].xyz - lo);
                    let reach = hi.w + pos_hi[j].w + list.skin;
                    if (dot(d, d) < reach * reach) {
                        if (fill) {
                            insert_sorted(base, count, j);
                        }
                        count = count + 1u;
                    }
                }
            }
        }
    }
    return count;
}

// Index of partner j in the previous list of the particle at offset slot s, or -1.
fn previous_entry(s: u32, j: u32) -> i32 {
    var lo = offsets[s];
    var hi = offsets[s + 1u];
    while (lo < hi) {
        let mid = (lo + hi) / 2u;
        let p = entries[mid].partner;
        if (p == j) {
            return i32(mid);
        }
        if (p < j) {
            lo = mid + 1u;
        } else {
            hi = mid;
        }
    }
    return -1;
}

@compute @workgroup_size(64)
fn neighbours_count(@builtin(global_invocation_id) gid: vec3<u32>) {
    let l = gid.x;
    if (l >= chunk.count) {
        return;
    }
    new_offsets[chunk.slot + l] = gather(chunk.first + l, false, 0u);
}

@compute @workgroup_size(1)
fn neighbours_check() {
    if (ctrl.halted != 0u || ctrl.rebuild == 0u) {
        return;
    }
    // The longest chunk list decides (every chunk's buffers hold `capacity` entries).
    var longest = 0u;
    for (var c = 0u; c < list.chunks; c = c + 1u) {
        let count = min(list.chunk_len, params.n_particles - c * list.chunk_len);
        longest = max(longest, new_offsets[c * (list.chunk_len + 1u) + count]);
    }
    if (longest > list.capacity) {
        ctrl.event = 4u;
        ctrl.halted = 1u;
        ctrl.needed = longest;
        for (var k = 0u; k < 3u * ARG_SLOTS; k = k + 1u) {
            args[k] = 0u;
        }
    }
}

@compute @workgroup_size(64)
fn neighbours_fill(@builtin(global_invocation_id) gid: vec3<u32>) {
    let l = gid.x;
    if (l >= chunk.count) {
        return;
    }
    let s = chunk.slot + l;
    let base = new_offsets[s];
    let count = gather(chunk.first + l, true, base);
    for (var k = base; k < base + count; k = k + 1u) {
        let j = new_entries[k].partner;
        let old = previous_entry(s, j);
        var e = Entry(j, 0u, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        if (old >= 0) {
            e = entries[u32(old)];
        }
        new_entries[k] = e;
    }
}

@compute @workgroup_size(64)
fn neighbours_commit(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) groups: vec3<u32>) {
    let n = chunk.count;
    let total = new_offsets[chunk.slot + n];
    if (gid.x == 0u && chunk.first == 0u) {
        ctrl.builds = ctrl.builds + 1u;
    }
    for (var k = gid.x; k < max(total, n + 1u); k = k + groups.x * 64u) {
        if (k < total) {
            entries[k] = new_entries[k];
        }
        if (k <= n) {
            offsets[chunk.slot + k] = new_offsets[chunk.slot + k];
        }
        if (k < n) {
            ref_hi[chunk.first + k] = pos_hi[chunk.first + k];
            ref_lo[chunk.first + k] = pos_lo[chunk.first + k];
        }
    }
}
