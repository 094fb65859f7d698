//! `#[repr(C)]` Rust mirrors of the WGSL structs in `shaders/`, and their layouts for the
//! test that compares them with naga's layouter.

use bytemuck::{Pod, Zeroable};

use crate::engine::state::{NeighbourEntry, SimParams, Wall, WallShape};
use crate::physics::contact::{ContactHistory, WallLaw};
use crate::physics::geometry::ContactPoint;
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

/// Mirrors `Entry` in types.wgsl: a contact-list entry (or a wall slot) in f32, with the
/// tangential spring double-single (`shear + shear_lo`, 44 bytes an entry).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Pod, Zeroable)]
pub struct GpuEntry {
    pub partner: u32,
    pub active: u32,
    pub delta_max: f32,
    pub delta0: f32,
    pub delta_prev: f32,
    pub shear: [f32; 3],
    pub shear_lo: [f32; 3],
}

impl GpuEntry {
    /// From a history with the given partner index.
    pub fn new(partner: u32, h: &ContactHistory) -> Self {
        GpuEntry {
            partner,
            active: h.active as u32,
            delta_max: h.normal.delta_max as f32,
            delta0: h.normal.delta0 as f32,
            delta_prev: h.normal.delta_prev as f32,
            shear: h.shear.as_vec3().to_array(),
            shear_lo: (h.shear - h.shear.as_vec3().as_dvec3())
                .as_vec3()
                .to_array(),
        }
    }

    /// Back to an f64 history.
    pub fn history(&self) -> ContactHistory {
        ContactHistory {
            normal: NormalHistory {
                delta_max: self.delta_max as f64,
                delta0: self.delta0 as f64,
                delta_prev: self.delta_prev as f64,
            },
            shear: glam::Vec3::from_array(self.shear).as_dvec3()
                + glam::Vec3::from_array(self.shear_lo).as_dvec3(),
            active: self.active != 0,
        }
    }
}

impl From<&NeighbourEntry> for GpuEntry {
    fn from(e: &NeighbourEntry) -> Self {
        GpuEntry::new(e.partner, &e.history)
    }
}

/// Mirrors `Wall` in types.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Pod, Zeroable)]
pub struct GpuWall {
    pub shape: u32,
    pub enabled: u32,
    /// Position as double-single: `position + position_lo`.
    pub position: f32,
    pub position_lo: f32,
    pub velocity: f32,
    pub _pad: [f32; 3],
}

impl From<&Wall> for GpuWall {
    fn from(w: &Wall) -> Self {
        GpuWall {
            shape: match w.shape {
                WallShape::Floor => 0,
                WallShape::Ceiling => 1,
                WallShape::Cylinder => 2,
            },
            enabled: w.enabled as u32,
            position: w.position_m as f32,
            position_lo: (w.position_m - w.position_m as f32 as f64) as f32,
            velocity: w.velocity_m_per_s as f32,
            _pad: [0.0; 3],
        }
    }
}

/// Mirrors `StepParams` in types.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Pod, Zeroable)]
pub struct GpuStepParams {
    pub dt: f32,
    pub gravity_z: f32,
    pub mass_scaling: f32,
    pub local_damping: f32,
    pub drag_rate: f32,
    pub wall_law: u32,
    pub contact_point: u32,
    pub n_particles: u32,
    /// Materials of the pair table (n_tablets × materials_per_tablet).
    pub n_materials: u32,
    pub one: f32,
    pub materials_per_tablet: u32,
    pub n_tablets: u32,
}

impl GpuStepParams {
    /// From the CPU stage parameters and the counts, for a single tablet (a batch sets
    /// `n_materials`, `materials_per_tablet` and `n_tablets` after).
    pub fn new(p: &SimParams, n_particles: u32, n_materials: u32) -> Self {
        GpuStepParams {
            dt: p.dt_s as f32,
            gravity_z: p.gravity.z as f32,
            mass_scaling: p.mass_scaling as f32,
            local_damping: p.local_damping as f32,
            drag_rate: p.drag_rate_per_s as f32,
            wall_law: match p.wall_law {
                WallLaw::Elastic => 0,
                WallLaw::Luding => 1,
            },
            contact_point: match p.contact_point {
                ContactPoint::Radical => 0,
                ContactPoint::Midpoint => 1,
            },
            n_particles,
            n_materials,
            one: 1.0,
            materials_per_tablet: n_materials.max(1),
            n_tablets: 1,
        }
    }
}

/// Mirrors `Reduction` in types.wgsl: wall totals and the largest displacement.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Pod, Zeroable)]
pub struct GpuReduction {
    /// Per wall: total force on it (xyz, N) and the number of particles touching it (w).
    pub wall: [[f32; 4]; 3],
    pub die_radial: f32,
    pub max_displacement: f32,
    /// The force balance: Σ |net force| and Σ |contact force| over the tablet (N), and
    /// the fastest particle's speed (m/s).
    pub net_force: f32,
    pub contact_force: f32,
    pub max_speed: f32,
    pub _pad: [f32; 3],
}

/// Mirrors `Grid` in types.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Pod, Zeroable)]
pub struct GpuGrid {
    pub origin: [f32; 3],
    pub cell: f32,
    pub dims: [u32; 3],
    pub n_cells: u32,
}

/// Mirrors `ListParams` in types.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Pod, Zeroable)]
pub struct GpuListParams {
    pub skin: f32,
    pub capacity: u32,
    pub chunk_len: u32,
    pub chunks: u32,
}

/// Mirrors `ListChunk` in types.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Pod, Zeroable)]
pub struct GpuListChunk {
    pub first: u32,
    pub count: u32,
    pub slot: u32,
    pub _pad: u32,
}

/// Mirrors `ScanParams` in scan.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Pod, Zeroable)]
pub struct GpuScanParams {
    pub len: u32,
    pub base: u32,
    pub _pad: [u32; 2],
}

/// Mirrors `ControlParams` in types.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Pod, Zeroable)]
pub struct GpuControlParams {
    pub dt: f32,
    pub area: f32,
    pub target_pa: f32,
    pub stroke_end: f32,
    pub mean_speed: f32,
    pub stroke_time: f32,
    pub floor_fraction: f32,
    pub half_skin: f32,
    pub profile: u32,
    pub punch: u32,
    pub groups_n: u32,
    pub groups_cells: u32,
    pub blocks_cells: u32,
    pub blocks_chunk: u32,
    pub groups_commit: u32,
    pub n_tablets: u32,
    pub groups_chunk: u32,
    pub _pad: [u32; 3],
}

/// Mirrors `TabletRange` in types.wgsl: a tablet's particles and reduce workgroups.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Pod, Zeroable)]
pub struct GpuTabletRange {
    pub first: u32,
    pub count: u32,
    pub first_group: u32,
    pub groups: u32,
}

/// Mirrors `Control` in types.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Pod, Zeroable)]
pub struct GpuControl {
    pub step: u32,
    pub phase: u32,
    pub phase_start: u32,
    pub turn_steps: u32,
    pub event: u32,
    pub halted: u32,
    pub rebuild: u32,
    pub builds: u32,
    pub needed: u32,
    pub _pad: u32,
    pub peak_pressure: f32,
    pub pressure: f32,
}

/// Mirrors `SwellParams` in swell.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Pod, Zeroable)]
pub struct GpuSwellParams {
    pub front_z: f32,
    pub interval: f32,
    pub water_density: f32,
    pub n_particles: u32,
    pub contact_point: u32,
    pub one: f32,
    pub _pad: [u32; 2],
}

/// Mirrors `SwellMaterial` in swell.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Pod, Zeroable)]
pub struct GpuSwellMaterial {
    pub density: f32,
    pub q_max: f32,
    pub diffusion: f32,
    pub _pad: f32,
}

/// Mirrors `MapsParams` in maps.wgsl: the grid and the slab of one maps submission.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Pod, Zeroable)]
pub struct GpuMapsParams {
    pub nx: u32,
    pub ny: u32,
    /// u32 words per voxel row along x.
    pub words: u32,
    /// First layer of the slab and its layer count.
    pub k0: u32,
    pub layers: u32,
    /// Fill items of the dispatch, and the rows each covers.
    pub items: u32,
    pub rows_per_item: u32,
    pub _pad: u32,
}

/// Mirrors `VoxelSphere` in maps.wgsl.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct GpuVoxelSphere {
    pub x: i32,
    pub y: i32,
    pub z: i32,
    pub r: i32,
}

/// Mirrors `FillItem` in maps.wgsl: one `voxel_fill` invocation's sphere, layer and first
/// row.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct GpuFillItem {
    pub sphere: u32,
    pub layer: u32,
    pub row0: u32,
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
            "forces",
            layout!(GpuEntry, "Entry", [partner => "partner", active => "in_contact",
                delta_max => "delta_max", delta0 => "delta0", delta_prev => "delta_prev"]),
        ),
        (
            "forces",
            layout!(GpuWall, "Wall", [shape => "shape", enabled => "enabled",
                position => "position", position_lo => "position_lo", velocity => "velocity"]),
        ),
        (
            "forces",
            layout!(GpuStepParams, "StepParams", [dt => "dt", gravity_z => "gravity_z",
                mass_scaling => "mass_scaling", local_damping => "local_damping",
                drag_rate => "drag_rate", wall_law => "wall_law",
                contact_point => "contact_point", n_particles => "n_particles",
                n_materials => "n_materials", one => "one",
                materials_per_tablet => "materials_per_tablet", n_tablets => "n_tablets"]),
        ),
        (
            "forces",
            layout!(GpuPairParams, "PairParams", [k1 => "k1", mu => "mu"]),
        ),
        (
            "reduce_partials",
            layout!(GpuReduction, "Reduction", [wall => "wall", die_radial => "die_radial",
                max_displacement => "max_displacement", net_force => "net_force",
                contact_force => "contact_force", max_speed => "max_speed"]),
        ),
        (
            "reduce_partials",
            layout!(GpuTabletRange, "TabletRange", [first => "first", count => "count",
                first_group => "first_group", groups => "groups"]),
        ),
        (
            "bin_count",
            layout!(GpuGrid, "Grid", [origin => "origin", cell => "cell", dims => "dims",
                n_cells => "n_cells"]),
        ),
        (
            "neighbours_fill",
            layout!(GpuListParams, "ListParams", [skin => "skin", capacity => "capacity",
                chunk_len => "chunk_len", chunks => "chunks"]),
        ),
        (
            "neighbours_fill",
            layout!(GpuListChunk, "ListChunk", [first => "first", count => "count",
                slot => "slot"]),
        ),
        (
            "scan_blocks",
            layout!(GpuScanParams, "ScanParams", [len => "len", base => "base"]),
        ),
        (
            "control",
            layout!(GpuControlParams, "ControlParams", [dt => "dt", area => "area",
                target_pa => "target_pa", stroke_end => "stroke_end",
                mean_speed => "mean_speed", stroke_time => "stroke_time",
                floor_fraction => "floor_fraction", half_skin => "half_skin",
                profile => "profile", punch => "punch", groups_n => "groups_n",
                groups_cells => "groups_cells", blocks_cells => "blocks_cells",
                blocks_chunk => "blocks_chunk", groups_commit => "groups_commit",
                n_tablets => "n_tablets", groups_chunk => "groups_chunk"]),
        ),
        (
            "control",
            layout!(GpuControl, "Control", [step => "step", phase => "phase",
                phase_start => "phase_start", turn_steps => "turn_steps", event => "event",
                halted => "halted", rebuild => "rebuild", builds => "builds",
                needed => "needed", peak_pressure => "peak_pressure",
                pressure => "pressure"]),
        ),
        (
            "control",
            layout!(GpuReduction, "Reduction", [wall => "wall", die_radial => "die_radial",
                max_displacement => "max_displacement", net_force => "net_force",
                contact_force => "contact_force", max_speed => "max_speed"]),
        ),
        (
            "swell_rate",
            layout!(GpuSwellParams, "SwellParams", [front_z => "front_z",
                interval => "interval", water_density => "water_density",
                n_particles => "n_particles", contact_point => "contact_point", one => "one"]),
        ),
        (
            "swell_rate",
            layout!(GpuSwellMaterial, "SwellMaterial", [density => "density",
                q_max => "q_max", diffusion => "diffusion", _pad => "_pad"]),
        ),
        (
            "voxel_fill",
            layout!(GpuMapsParams, "MapsParams", [nx => "nx", ny => "ny", words => "words",
                k0 => "k0", layers => "layers", items => "items",
                rows_per_item => "rows_per_item", _pad => "_pad"]),
        ),
        (
            "voxel_fill",
            layout!(GpuVoxelSphere, "VoxelSphere", [x => "x", y => "y", z => "z", r => "r"]),
        ),
        (
            "voxel_fill",
            layout!(GpuFillItem, "FillItem", [sphere => "sphere", layer => "layer",
                row0 => "row0"]),
        ),
        (
            "ds_advance",
            layout!(GpuDsCase, "DsCase", [hi => "hi", lo => "lo", step => "step",
                count => "count", one => "one"]),
        ),
    ]
}
