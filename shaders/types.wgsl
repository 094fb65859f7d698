// Types shared by the WGSL stages. Each struct is mirrored by a #[repr(C)] Rust type in
// src/engine/gpu/layout.rs; a test checks sizes and offsets through naga's layouter.

// Combined parameters of one contact (mirrors physics::params::PairParams, in f32).
struct PairParams {
    k1: f32,
    kp: f32,
    kc: f32,
    phi_f: f32,
    ks: f32,
    g0: f32,
    mu: f32,
    _pad: f32,
}

// The normal part of a contact's history (mirrors physics::luding::NormalHistory).
struct NormalHistory {
    delta_max: f32,
    delta0: f32,
    delta_prev: f32,
    _pad: f32,
}

// One contact-list entry: the partner and the contact history (mirrors
// engine::state::NeighbourEntry in f32). Wall histories use the same struct.
struct Entry {
    partner: u32,
    in_contact: u32,
    delta_max: f32,
    delta0: f32,
    delta_prev: f32,
    shear_x: f32,
    shear_y: f32,
    shear_z: f32,
}

// An analytic wall (mirrors engine::state::Wall): shape 0 floor, 1 ceiling, 2 cylinder.
// Position as double-single (position + position_lo), like particle positions.
struct Wall {
    shape: u32,
    enabled: u32,
    position: f32,
    position_lo: f32,
    velocity: f32,
    _pad0: f32,
    _pad1: f32,
    _pad2: f32,
}

// Stage parameters (mirrors engine::state::SimParams plus counts).
struct StepParams {
    dt: f32,
    gravity_z: f32,
    mass_scaling: f32,
    local_damping: f32,
    drag_rate: f32,
    // 0 elastic (kp·δ), 1 full Luding law with R* = 2r.
    wall_law: u32,
    // 0 radical plane, 1 midpoint.
    contact_point: u32,
    n_particles: u32,
    n_materials: u32,
    // 1.0, for ds_one (see ds.wgsl).
    one: f32,
    _pad0: u32,
    _pad1: u32,
}
