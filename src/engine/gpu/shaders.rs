//! WGSL sources: shared pieces and the modules composed from them.

/// Shared struct definitions (mirrored in [`super::layout`]).
pub const TYPES: &str = include_str!("../../../shaders/types.wgsl");
/// Double-single arithmetic.
pub const DS: &str = include_str!("../../../shaders/ds.wgsl");
/// The Luding normal law.
pub const LUDING: &str = include_str!("../../../shaders/luding.wgsl");
/// One pair or wall contact (geometry, law, friction, torques).
pub const CONTACT: &str = include_str!("../../../shaders/contact.wgsl");
/// Cell arithmetic shared by the bin and neighbours stages.
pub const CELLS: &str = include_str!("../../../shaders/cells.wgsl");
/// Exclusive prefix scan (entry points `scan_blocks`, `scan_sums`, `scan_add`).
pub const SCAN: &str = include_str!("../../../shaders/scan.wgsl");
/// Stage 1: bin (entry points `bin_clear`, `bin_count`, `bin_scatter`).
pub const BIN: &str = include_str!("../../../shaders/bin.wgsl");
/// Stage 2: neighbours (entry points `neighbours_count`, `neighbours_check`,
/// `neighbours_fill`, `neighbours_commit`).
pub const NEIGHBOURS: &str = include_str!("../../../shaders/neighbours.wgsl");
/// Stage 3: forces.
pub const FORCES: &str = include_str!("../../../shaders/forces.wgsl");
/// Stage 4: integrate.
pub const INTEGRATE: &str = include_str!("../../../shaders/integrate.wgsl");
/// Stage 5: reduce (two entry points, `reduce_partials` and `reduce_final`).
pub const REDUCE: &str = include_str!("../../../shaders/reduce.wgsl");
/// Stage 6: swell (entry points `swell_rate`, `swell_apply`).
pub const SWELL: &str = include_str!("../../../shaders/swell.wgsl");
/// Control stage: punch force control, rebuild criterion, indirect arguments.
pub const CONTROL: &str = include_str!("../../../shaders/control.wgsl");
/// Voxelisation of the cumulative porosity maps (entry points `voxel_fill`,
/// `voxel_count_z`, `voxel_count_y`, `voxel_count_x`).
pub const MAPS: &str = include_str!("../../../shaders/maps.wgsl");
/// Diagnostic kernel: the normal law over a table of cases.
pub const LAW_TABLE: &str = include_str!("../../../shaders/law_table.wgsl");
/// Diagnostic kernel: the maps' integer square root over a table of values.
pub const MAPS_CHECK: &str = include_str!("../../../shaders/maps_check.wgsl");
/// Diagnostic kernel: double-single accumulation.
pub const DS_CHECK: &str = include_str!("../../../shaders/ds_check.wgsl");

/// A compute module: its name (also its entry point) and the pieces it is composed of.
#[derive(Debug, Clone, Copy)]
pub struct ModuleSource {
    pub name: &'static str,
    pub parts: &'static [&'static str],
}

/// Every module the engine builds.
pub const MODULES: &[ModuleSource] = &[
    ModuleSource {
        name: "bin_clear",
        parts: &[TYPES, CELLS, BIN],
    },
    ModuleSource {
        name: "bin_count",
        parts: &[TYPES, CELLS, BIN],
    },
    ModuleSource {
        name: "bin_scatter",
        parts: &[TYPES, CELLS, BIN],
    },
    ModuleSource {
        name: "scan_blocks",
        parts: &[SCAN],
    },
    ModuleSource {
        name: "scan_sums",
        parts: &[SCAN],
    },
    ModuleSource {
        name: "scan_add",
        parts: &[SCAN],
    },
    ModuleSource {
        name: "neighbours_count",
        parts: &[TYPES, CELLS, NEIGHBOURS],
    },
    ModuleSource {
        name: "neighbours_check",
        parts: &[TYPES, CELLS, NEIGHBOURS],
    },
    ModuleSource {
        name: "neighbours_fill",
        parts: &[TYPES, CELLS, NEIGHBOURS],
    },
    ModuleSource {
        name: "neighbours_commit",
        parts: &[TYPES, CELLS, NEIGHBOURS],
    },
    ModuleSource {
        name: "forces",
        parts: &[TYPES, DS, LUDING, CONTACT, FORCES],
    },
    ModuleSource {
        name: "integrate",
        parts: &[TYPES, DS, INTEGRATE],
    },
    ModuleSource {
        name: "reduce_partials",
        parts: &[TYPES, REDUCE],
    },
    ModuleSource {
        name: "reduce_final",
        parts: &[TYPES, REDUCE],
    },
    ModuleSource {
        name: "control",
        parts: &[TYPES, CONTROL],
    },
    ModuleSource {
        name: "swell_rate",
        parts: &[TYPES, DS, LUDING, CONTACT, SWELL],
    },
    ModuleSource {
        name: "swell_apply",
        parts: &[TYPES, DS, LUDING, CONTACT, SWELL],
    },
    ModuleSource {
        name: "voxel_fill",
        parts: &[MAPS],
    },
    ModuleSource {
        name: "voxel_count_z",
        parts: &[MAPS],
    },
    ModuleSource {
        name: "voxel_count_y",
        parts: &[MAPS],
    },
    ModuleSource {
        name: "voxel_count_x",
        parts: &[MAPS],
    },
    ModuleSource {
        name: "law_table",
        parts: &[TYPES, LUDING, LAW_TABLE],
    },
    ModuleSource {
        name: "ds_advance",
        parts: &[DS, DS_CHECK],
    },
    ModuleSource {
        name: "isqrt_check",
        parts: &[MAPS, MAPS_CHECK],
    },
];

impl ModuleSource {
    /// The composed WGSL text.
    pub fn source(&self) -> String {
        self.parts.join("\n")
    }
}

/// Looks a module up by name.
pub fn module(name: &str) -> Option<&'static ModuleSource> {
    MODULES.iter().find(|m| m.name == name)
}

/// Parses and validates WGSL with naga; the error text carries the source location.
pub fn validate(name: &str, source: &str) -> Result<naga::Module, String> {
    let module = naga::front::wgsl::parse_str(source)
        .map_err(|e| e.emit_to_string_with_path(source, name))?;
    naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::empty(),
    )
    .validate(&module)
    .map_err(|e| e.emit_to_string_with_path(source, name))?;
    Ok(module)
}
