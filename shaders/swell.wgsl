// Stage 6, swell: one update of the single-particle swelling model (SPEC §9, Eq. 4–12).
// `swell_rate` marks the particles the front has passed (their centre at or above the front
// plane; permanent) and computes each wetted particle's growth factor from its free surface
// fraction fw (cap heights r − dc on the contact plane of every touching pair, wall overlaps
// for the walls) with the state before the update; `swell_apply` then scales radius × f,
// mass × f³, inertia × f⁵ and divides the velocities by f³ and f⁵ (momentum kept). The twin
// of engine::cpu::swell. The radius is double-single (pos_hi.w + pos_lo.w) and the stage
// keeps the growth's excess f − 1, not f: a growth far below one f32 ulp of the radius (a
// short interval, or a particle near Qmax) still accumulates, where 1 + f − 1 would round
// to 1 (issue 23). Mass and inertia follow from the dry values, m0·(r/r0)³ and I0·(r/r0)⁵,
// so that they never lag the radius by lost roundings. `swell_rate` reads the list, so it runs once per chunk of it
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
@group(0) @binding(2) var<storage, read_write> pos_lo: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> vel: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> omega: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read> info: array<vec2<u32>>;
@group(0) @binding(6) var<storage, read> offsets: array<u32>;
@group(0) @binding(7) var<storage, read> entries: array<Entry>;
@group(0) @binding(8) var<storage, read> walls: array<Wall, 3>;
@group(0) @binding(9) var<storage, read> swell_materials: array<SwellMaterial>;
// Dry radius, wetted flag (1.0 once wetted), dry mass and dry inertia of each particle.
@group(0) @binding(10) var<storage, read_write> dry: array<vec4<f32>>;
// The growth excess f − 1 of each particle this update.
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
    var g = 0.0;
    if (state.y != 0.0) {
        let m = swell_materials[info[i].y];
        let r = pos_hi[i].w + pos_lo[i].w;
        let r0 = state.x;
        let q = uptake(r, r0, m);
        if (q < m.q_max) {
            // Eq. 4 and 10–11, capped at the Qmax radius: f − 1 = min(Δt·rate/r, rmax/r − 1).
            let rate = free_fraction(i, chunk.slot + l) * m.diffusion * (m.density / sp.water_density) / r * (m.q_max - q) / q;
            let r_max = r0 * pow(1.0 + (m.q_max - 1.0) * m.density / sp.water_density, 1.0 / 3.0);
            g = max(min(sp.interval * rate / r, ((r_max - pos_hi[i].w) - pos_lo[i].w) / r), 0.0);
        }
    }
    growth[i] = g;
}

@compute @workgroup_size(64)
fn swell_apply(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if (i >= sp.n_particles) {
        return;
    }
    let g = growth[i];
    if (g == 0.0) {
        return;
    }
    ds_one = sp.one;
    // r·f = r + r·(f − 1), added error-free to the double-single radius.
    let r = ds_add_f32(vec2<f32>(pos_hi[i].w, pos_lo[i].w), pos_hi[i].w * g);
    pos_hi[i].w = r.x;
    pos_lo[i].w = r.y;
    let state = dry[i];
    let x = (r.x + r.y) / state.x;
    let x2 = x * x;
    let mass = state.z * x2 * x;
    let inertia = state.w * x2 * x2 * x;
    // Momentum and angular momentum kept: v·m_old/m_new, ω·I_old/I_new.
    vel[i] = vec4<f32>(vel[i].xyz * (vel[i].w / mass), mass);
    omega[i] = vec4<f32>(omega[i].xyz * (omega[i].w / inertia), inertia);
}
