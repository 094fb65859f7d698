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
