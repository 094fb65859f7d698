//! `#[repr(C)]` Rust mirrors of the WGSL structs in `shaders/`, and their layouts for the
//! test that compares them with naga's layouter.

use bytemuck::{Pod, Zeroable};

use crate::physics::luding::NormalHistory;
use crate::physics::params::PairParams;

/// Mirrors `PairParams` in types.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Pod, Zeroable)]
pub struct GpuPairParams {
    pub k1: f32,
    pub kp: f32,
    pub kc: f32,
    pub phi_f: f32,
    pub ks: f32,
    pub g0: f32,
    pub mu: f32,
    pub _pad: f32,
}

impl From<&PairParams> for GpuPairParams {
    fn from(p: &PairParams) -> Self {
        GpuPairParams {
            k1: p.luding.k1 as f32,
            kp: p.luding.kp as f32,
            kc: p.luding.kc as f32,
            phi_f: p.luding.phi_f as f32,
            ks: p.ks as f32,
            g0: p.g0 as f32,
            mu: p.mu as f32,
            _pad: 0.0,
        }
    }
}

/// Mirrors `NormalHistory` in types.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Pod, Zeroable)]
pub struct GpuNormalHistory {
    pub delta_max: f32,
    pub delta0: f32,
    pub delta_prev: f32,
    pub _pad: f32,
}

impl From<&NormalHistory> for GpuNormalHistory {
    fn from(h: &NormalHistory) -> Self {
        GpuNormalHistory {
            delta_max: h.delta_max as f32,
            delta0: h.delta0 as f32,
            delta_prev: h.delta_prev as f32,
            _pad: 0.0,
        }
    }
}

impl From<&GpuNormalHistory> for NormalHistory {
    fn from(h: &GpuNormalHistory) -> Self {
        NormalHistory {
            delta_max: h.delta_max as f64,
            delta0: h.delta0 as f64,
            delta_prev: h.delta_prev as f64,
        }
    }
}

/// Mirrors `LawCase` in law_table.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Pod, Zeroable)]
pub struct GpuLawCase {
    pub delta: f32,
    pub r_star: f32,
    pub pair: u32,
    pub _pad: u32,
    pub history: GpuNormalHistory,
}

/// Mirrors `LawResult` in law_table.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Pod, Zeroable)]
pub struct GpuLawResult {
    pub force: f32,
    pub _pad: [f32; 3],
    pub history: GpuNormalHistory,
}

/// Mirrors `DsCase` in ds_check.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Pod, Zeroable)]
pub struct GpuDsCase {
    pub hi: f32,
    pub lo: f32,
    pub step: f32,
    pub count: u32,
    /// Must be 1.0 (see `ds_one` in ds.wgsl).
    pub one: f32,
    pub _pad: [f32; 3],
}

impl GpuDsCase {
    /// A value hi + lo to be advanced `count` times by `step`.
    pub fn new(hi: f32, lo: f32, step: f32, count: u32) -> Self {
        GpuDsCase {
            hi,
            lo,
            step,
            count,
            one: 1.0,
            _pad: [0.0; 3],
        }
    }
}

/// Size and field offsets of a Rust mirror, named as in WGSL.
#[derive(Debug, Clone, PartialEq)]
pub struct RustLayout {
    pub wgsl_name: &'static str,
    pub size: usize,
    /// (WGSL member name, offset); padding fields named `_pad*` are included.
    pub fields: Vec<(&'static str, usize)>,
}

macro_rules! layout {
    ($ty:ty, $name:literal, [$($field:ident => $wgsl:literal),* $(,)?]) => {
        RustLayout {
            wgsl_name: $name,
            size: std::mem::size_of::<$ty>(),
            fields: vec![$(($wgsl, std::mem::offset_of!($ty, $field))),*],
        }
    };
}

/// Every mirrored struct, with the module that defines it in WGSL.
pub fn rust_layouts() -> Vec<(&'static str, RustLayout)> {
    vec![
        (
            "law_table",
            layout!(GpuPairParams, "PairParams", [k1 => "k1", kp => "kp", kc => "kc",
                phi_f => "phi_f", ks => "ks", g0 => "g0", mu => "mu", _pad => "_pad"]),
        ),
        (
            "law_table",
            layout!(GpuNormalHistory, "NormalHistory", [delta_max => "delta_max",
                delta0 => "delta0", delta_prev => "delta_prev", _pad => "_pad"]),
        ),
        (
            "law_table",
            layout!(GpuLawCase, "LawCase", [delta => "delta", r_star => "r_star",
                pair => "pair", _pad => "_pad", history => "history"]),
        ),
        (
            "law_table",
            layout!(GpuLawResult, "LawResult", [force => "force", history => "history"]),
        ),
        (
            "ds_advance",
            layout!(GpuDsCase, "DsCase", [hi => "hi", lo => "lo", step => "step",
                count => "count", one => "one"]),
        ),
    ]
}
