// Stage 6, swell: one update of the single-particle swelling model (SPEC §9, Eq. 4–12).
// `swell_rate` marks the particles the front has passed (their centre at or above the front
// plane; permanent) and computes each wetted particle's growth factor from its free surface
// fraction fw (cap heights r − dc on the contact plane of every touching pair, wall overlaps
// for the walls) with the state before the update; `swell_apply` then scales radius × f,
// mass × f³, inertia × f⁵ and divides the velocities by f³ and f⁵ (momentum kept). The twin
// of engine::cpu::swell. `swell_rate` reads the list, so it runs once per chunk of it
// (ListParams in types.wgsl) with that chunk's entries bound. Needs types.wgsl, ds.wgsl, luding.wgsl, contact.wgsl.

// Mirrors engine::gpu::layout::GpuSwellParams.
struct SwellParams {
    front_z: f32,
    // Process time of the update interval (s).
    interval: f32,
    water_density: f32,
    n_particles: u32,
    // 0 radical plane, 1 midpoint.
    contact_point: u32,
    // 1.0, for ds_one.
    one: f32,
    _pad0: u32,
    _pad1: u32,
}

// Mirrors engine::gpu::layout::GpuSwellMaterial.
struct SwellMaterial {
    density: f32,
    q_max: f32,
    diffusion: f32,
    _pad: f32,
}

@group(0) @binding(0) var<uniform> sp: SwellParams;
@group(0) @binding(1) var<storage, read_write> pos_hi: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> pos_lo: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> vel: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> omega: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read> info: array<vec2<u32>>;
@group(0) @binding(6) var<storage, read> offsets: array<u32>;
@group(0) @binding(7) var<storage, read> entries: array<Entry>;
@group(0) @binding(8) var<storage, read> walls: array<Wall, 3>;
@group(0) @binding(9) var<storage, read> swell_materials: array<SwellMaterial>;
// Dry radius and wetted flag (1.0 once wetted) of each particle.
@group(0) @binding(10) var<storage, read_write> dry: array<vec2<f32>>;
@group(0) @binding(11) var<storage, read_write> growth: array<f32>;
@group(0) @binding(12) var<uniform> chunk: ListChunk;

// Eq. 5: Q(r) = 1 + (ρw/ρs)·((r/r0)³ − 1).
fn uptake(r: f32, r0: f32, m: SwellMaterial) -> f32 {
    let x = r / r0;
    return 1.0 + sp.water_density / m.density * (x * x * x - 1.0);
}

// Eq. 6–9: fw from the cap heights of the touching contacts and walls, clamped (particle i,
// its row at offset slot s).
fn free_fraction(i: u32, s: u32) -> f32 {
    let hi = pos_hi[i];
    let lo = pos_lo[i].xyz;
    let r = hi.w;
    var covered = 0.0;
    for (var k = offsets[s]; k < offsets[s + 1u]; k = k + 1u) {
        let j = entries[k].partner;
        let d = length((pos_hi[j].xyz - hi.xyz) + (pos_lo[j].xyz - lo));
        let rj = pos_hi[j].w;
        if (d > 0.0 && d <= r + rj) {
            var dc = (d * d + r * r - rj * rj) / (2.0 * d);
            if (sp.contact_point == 1u) {
                dc = r - 0.5 * (r + rj - d);
            }
            covered = covered + clamp(r - dc, 0.0, 2.0 * r) / (2.0 * r);
        }
    }
    for (var w = 0u; w < 3u; w = w + 1u) {
        let o = wall_overlap(walls[w], hi.xyz, lo, r);
        if (o.w >= 0.0) {
            covered = covered + clamp(o.w, 0.0, 2.0 * r) / (2.0 * r);
        }
    }
    return clamp(1.0 - covered, 0.0, 1.0);
}

@compute @workgroup_size(64)
fn swell_rate(@builtin(global_invocation_id) gid: vec3<u32>) {
    let l = gid.x;
    if (l >= chunk.count) {
        return;
    }
    let i = chunk.first + l;
    ds_one = sp.one;
    var state = dry[i];
    if (pos_hi[i].z + pos_lo[i].z >= sp.front_z) {
        state.y = 1.0;
        dry[i] = state;
    }
    var f = 1.0;
    if (state.y != 0.0) {
        let m = swell_materials[info[i].y];
        let r = pos_hi[i].w;
        let r0 = state.x;
        let q = uptake(r, r0, m);
        if (q < m.q_max) {
            // Eq. 4 and 10–11, capped at the Qmax radius.
            let rate = free_fraction(i, chunk.slot + l) * m.diffusion * (m.density / sp.water_density) / r * (m.q_max - q) / q;
            let r_max = r0 * pow(1.0 + (m.q_max - 1.0) * m.density / sp.water_density, 1.0 / 3.0);
            f = max(min(1.0 + sp.interval * rate / r, r_max / r), 1.0);
        }
    }
    growth[i] = f;
}

@compute @workgroup_size(64)
fn swell_apply(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if (i >= sp.n_particles) {
        return;
    }
    let f = growth[i];
    if (f == 1.0) {
        return;
    }
    let f3 = f * f * f;
    let f5 = f3 * f * f;
    pos_hi[i].w = pos_hi[i].w * f;
    vel[i] = vec4<f32>(vel[i].xyz / f3, vel[i].w * f3);
    omega[i] = vec4<f32>(omega[i].xyz / f5, omega[i].w * f5);
}
