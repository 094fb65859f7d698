// Stage 3, forces: one invocation per particle gathers over its CSR row and its tablet's walls,
// dispatched once per chunk of the list (ListParams in types.wgsl) with that chunk's entries. Each
// pair is evaluated in canonical order (smaller id as body a), so both copies of a contact
// compute bitwise-identical forces and histories: no atomics (SPEC §11). The twin of
// engine::cpu::forces. Needs types.wgsl, ds.wgsl, luding.wgsl, contact.wgsl.

@group(0) @binding(0) var<uniform> params: StepParams;
@group(0) @binding(1) var<storage, read> pos_hi: array<vec4<f32>>;   // xyz, radius
@group(0) @binding(2) var<storage, read> pos_lo: array<vec4<f32>>;   // xyz low parts
@group(0) @binding(3) var<storage, read> vel: array<vec4<f32>>;      // xyz, true mass
@group(0) @binding(4) var<storage, read> omega: array<vec4<f32>>;    // xyz, true inertia
@group(0) @binding(5) var<storage, read> info: array<vec2<u32>>;     // id, material
@group(0) @binding(6) var<storage, read> offsets: array<u32>;
@group(0) @binding(7) var<storage, read_write> entries: array<Entry>;
@group(0) @binding(8) var<storage, read_write> wall_hist: array<Entry>;
@group(0) @binding(9) var<storage, read> pairs: array<PairParams>;
@group(0) @binding(10) var<storage, read> wall_pairs: array<PairParams>;
@group(0) @binding(11) var<storage, read> walls: array<Wall>;
@group(0) @binding(12) var<storage, read_write> force: array<vec4<f32>>;
@group(0) @binding(13) var<storage, read_write> torque: array<vec4<f32>>;
@group(0) @binding(14) var<storage, read_write> wall_force: array<vec4<f32>>;
@group(0) @binding(15) var<uniform> chunk: ListChunk;

fn body(k: u32) -> Body {
    return Body(pos_hi[k].w, vel[k].xyz, omega[k].xyz);
}

@compute @workgroup_size(64)
fn forces(@builtin(global_invocation_id) gid: vec3<u32>) {
    let l = gid.x;
    if (l >= chunk.count) {
        return;
    }
    let i = chunk.first + l;
    let s = chunk.slot + l;
    ds_one = params.one;
    let id_i = info[i].x;
    var f = vec3<f32>(0.0, 0.0, params.gravity_z * vel[i].w);
    var t = vec3<f32>(0.0);
    // Σ |contact force| over the particle's contacts: force.w, the scale of the reduce
    // stage's force balance.
    var contact_sum = 0.0;
    for (var k = offsets[s]; k < offsets[s + 1u]; k = k + 1u) {
        var e = entries[k];
        let j = e.partner;
        let i_is_a = id_i < info[j].x;
        var a = j;
        var b = i;
        if (i_is_a) {
            a = i;
            b = j;
        }
        // Centre difference as hi (exact: nearby values) and lo parts.
        let rel_hi = pos_hi[b].xyz - pos_hi[a].xyz;
        let rel_lo = pos_lo[b].xyz - pos_lo[a].xyz;
        let rel = rel_hi + rel_lo;
        let dist = length(rel);
        let overlap = precise_overlap(rel_hi, rel_lo, pos_hi[a].w, pos_hi[b].w, dist);
        if (overlap < 0.0 || dist <= 0.0) {
            if (e.in_contact != 0u) {
                reset_history(&e);
                entries[k] = e;
            }
            continue;
        }
        let p = pairs[info[a].y * params.n_materials + info[b].y];
        let c = pair_contact(rel, overlap, body(a), body(b), p, &e, params.dt, params.contact_point);
        entries[k] = e;
        contact_sum = contact_sum + length(c.force_a);
        if (i_is_a) {
            f = f + c.force_a;
            t = t + c.torque_a;
        } else {
            f = f - c.force_a;
            t = t + c.torque_b;
        }
    }
    let own = body(i);
    let first_wall = 3u * tablet_of(info[i].y, params.materials_per_tablet);
    for (var w = 0u; w < 3u; w = w + 1u) {
        var e = wall_hist[3u * i + w];
        let wall = walls[first_wall + w];
        let o = wall_overlap(wall, pos_hi[i].xyz, pos_lo[i].xyz, own.radius);
        var reaction = vec3<f32>(0.0);
        if (o.w < 0.0) {
            if (e.in_contact != 0u) {
                reset_history(&e);
            }
        } else {
            var wv = vec3<f32>(0.0);
            if (wall.shape != 2u) {
                wv = vec3<f32>(0.0, 0.0, wall.velocity);
            }
            let c = wall_contact(o.w, o.xyz, own, wv, wall_pairs[info[i].y], params.wall_law, &e, params.dt, params.contact_point);
            f = f + c.force;
            t = t + c.torque;
            contact_sum = contact_sum + length(c.force);
            reaction = -c.force;
        }
        wall_hist[3u * i + w] = e;
        wall_force[3u * i + w] = vec4<f32>(reaction, 0.0);
    }
    force[i] = vec4<f32>(f, contact_sum);
    torque[i] = vec4<f32>(t, 0.0);
}
