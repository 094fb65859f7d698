// Stage 5, reduce: wall forces, wall contact counts, the die's radial force, the largest
// displacement since the last neighbour build and the force balance (Σ |net force|,
// Σ |contact force| from force.w, the fastest particle's speed), in two passes with a fixed summation order
// (per-workgroup tree, then one workgroup over the partials): deterministic, no float
// atomics. In a batch each tablet is reduced on its own: its workgroups cover only its
// particles, in the order of the tablet run alone, and reduce_final runs one workgroup per
// tablet. The twin of engine::cpu::reduce, max_displacement and
// force_balance. Needs types.wgsl.

@group(0) @binding(0) var<uniform> params: StepParams;
@group(0) @binding(1) var<storage, read> wall_force: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> pos_hi: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> pos_lo: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read> ref_hi: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read> ref_lo: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read_write> partials: array<Reduction>;
@group(0) @binding(7) var<storage, read_write> result: array<Reduction>;
@group(0) @binding(8) var<storage, read> tablets: array<TabletRange>;
@group(0) @binding(9) var<storage, read> force: array<vec4<f32>>;
@group(0) @binding(10) var<storage, read> vel: array<vec4<f32>>;

var<workgroup> scratch: array<Reduction, 64>;

fn zero_reduction() -> Reduction {
    return Reduction(array<vec4<f32>, 3>(vec4<f32>(0.0), vec4<f32>(0.0), vec4<f32>(0.0)), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
}

fn combine(a: Reduction, b: Reduction) -> Reduction {
    return Reduction(
        array<vec4<f32>, 3>(a.wall[0] + b.wall[0], a.wall[1] + b.wall[1], a.wall[2] + b.wall[2]),
        a.die_radial + b.die_radial,
        max(a.max_displacement, b.max_displacement),
        a.net_force + b.net_force,
        a.contact_force + b.contact_force,
        max(a.max_speed, b.max_speed),
        0.0,
        0.0,
        0.0,
    );
}

// Tree reduction of scratch[0..64] into scratch[0], same order on every run.
fn tree(t: u32) {
    for (var stride = 32u; stride > 0u; stride = stride / 2u) {
        workgroupBarrier();
        if (t < stride) {
            scratch[t] = combine(scratch[t], scratch[t + stride]);
        }
    }
    workgroupBarrier();
}

@compute @workgroup_size(64)
fn reduce_partials(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    // The tablet whose workgroups include this one (tablets are few: a linear search).
    var b = 0u;
    for (var k = 1u; k < params.n_tablets; k = k + 1u) {
        if (wid.x >= tablets[k].first_group) {
            b = k;
        }
    }
    let range = tablets[b];
    let local = (wid.x - range.first_group) * 64u + lid.x;
    let i = range.first + local;
    var r = zero_reduction();
    if (wid.x < range.first_group + range.groups && local < range.count) {
        for (var w = 0u; w < 3u; w = w + 1u) {
            let f = wall_force[3u * i + w].xyz;
            var touching = 0.0;
            if (any(f != vec3<f32>(0.0))) {
                touching = 1.0;
            }
            r.wall[w] = vec4<f32>(f, touching);
        }
        let radial = wall_force[3u * i + 2u].xy;
        r.die_radial = sqrt(dot(radial, radial));
        let d = (pos_hi[i].xyz - ref_hi[i].xyz) + (pos_lo[i].xyz - ref_lo[i].xyz);
        r.max_displacement = length(d) + abs(pos_hi[i].w - ref_hi[i].w);
        r.net_force = length(force[i].xyz);
        r.contact_force = force[i].w;
        r.max_speed = length(vel[i].xyz);
    }
    scratch[lid.x] = r;
    tree(lid.x);
    if (lid.x == 0u) {
        partials[wid.x] = scratch[0];
    }
}

// One workgroup per tablet: the tablet's partials in a fixed order.
@compute @workgroup_size(64)
fn reduce_final(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let range = tablets[wid.x];
    var r = zero_reduction();
    for (var g = lid.x; g < range.groups; g = g + 64u) {
        r = combine(r, partials[range.first_group + g]);
    }
    scratch[lid.x] = r;
    tree(lid.x);
    if (lid.x == 0u) {
        result[wid.x] = scratch[0];
    }
}
