// Stage 4, integrate: leapfrog with rotation, Cundall local damping, background drag and
// double-single positions advanced with TwoSum; invocation 0 also moves the walls (of every tablet of a batch). The twin
// of engine::cpu::integrate. Needs types.wgsl, ds.wgsl.

@group(0) @binding(0) var<uniform> params: StepParams;
@group(0) @binding(1) var<storage, read_write> pos_hi: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> pos_lo: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> vel: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> omega: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read> force: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read> torque: array<vec4<f32>>;
@group(0) @binding(7) var<storage, read_write> walls: array<Wall>;

// F·(1 − λ·sign(F·v)) per component.
fn local_damping(f: vec3<f32>, v: vec3<f32>, lambda: f32) -> vec3<f32> {
    let fv = f * v;
    return f * (vec3<f32>(1.0) - lambda * sign(fv));
}

@compute @workgroup_size(64)
fn integrate(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    ds_one = params.one;
    let dt = params.dt;
    if (i == 0u) {
        for (var w = 0u; w < 3u * params.n_tablets; w = w + 1u) {
            let p = ds_add_f32(vec2<f32>(walls[w].position, walls[w].position_lo), walls[w].velocity * dt);
            walls[w].position = p.x;
            walls[w].position_lo = p.y;
        }
    }
    if (i >= params.n_particles) {
        return;
    }
    let m = vel[i].w * params.mass_scaling;
    let j = omega[i].w * params.mass_scaling;
    var v = vel[i].xyz;
    var w = omega[i].xyz;
    var f = force[i].xyz - v * (params.drag_rate * m);
    var t = torque[i].xyz - w * (params.drag_rate * j);
    if (params.local_damping > 0.0) {
        f = local_damping(f, v + f * (0.5 * dt / m), params.local_damping);
        t = local_damping(t, w + t * (0.5 * dt / j), params.local_damping);
    }
    v = v + f * (dt / m);
    w = w + t * (dt / j);
    let step = v * dt;
    let x = ds_add_f32(vec2<f32>(pos_hi[i].x, pos_lo[i].x), step.x);
    let y = ds_add_f32(vec2<f32>(pos_hi[i].y, pos_lo[i].y), step.y);
    let z = ds_add_f32(vec2<f32>(pos_hi[i].z, pos_lo[i].z), step.z);
    pos_hi[i] = vec4<f32>(x.x, y.x, z.x, pos_hi[i].w);
    // pos_lo.w: the radius's lo part (swell.wgsl), kept.
    pos_lo[i] = vec4<f32>(x.y, y.y, z.y, pos_lo[i].w);
    vel[i] = vec4<f32>(v, vel[i].w);
    omega[i] = vec4<f32>(w, omega[i].w);
}
