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
// engine::state::NeighbourEntry in f32). Wall histories use the same struct. The tangential
// spring is double-single, shear + shear_lo per component (see `tangential` in
// contact.wgsl): a loaded spring takes increments far below one f32 ulp.
struct Entry {
    partner: u32,
    in_contact: u32,
    delta_max: f32,
    delta0: f32,
    delta_prev: f32,
    shear_x: f32,
    shear_y: f32,
    shear_z: f32,
    shear_lo_x: f32,
    shear_lo_y: f32,
    shear_lo_z: f32,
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
    // Materials of the pair table: n_tablets × materials_per_tablet (a batch gives each
    // tablet its own copies of the materials, so its own parameters).
    n_materials: u32,
    // 1.0, for ds_one (see ds.wgsl).
    one: f32,
    materials_per_tablet: u32,
    // Independent tablets in the buffers (a batch, SPEC §11); 1 for a single run.
    n_tablets: u32,
}

// The tablet of particle `material` (its global material index); its walls are
// walls[3 * tablet + k].
fn tablet_of(material: u32, materials_per_tablet: u32) -> u32 {
    return material / materials_per_tablet;
}

// Particles and reduce workgroups of one tablet of a batch (mirrors
// engine::gpu::layout::GpuTabletRange). A tablet's particles are contiguous, and its
// reduce workgroups cover only them, so its sums are those of the tablet run alone.
struct TabletRange {
    first: u32,
    count: u32,
    first_group: u32,
    groups: u32,
}

// Per-workgroup partial sums, and the final result (mirrors engine::gpu::layout::GpuReduction).
struct Reduction {
    // xyz: total force on wall k, w: number of particles touching it.
    wall: array<vec4<f32>, 3>,
    die_radial: f32,
    max_displacement: f32,
    // The force balance (engine::state::ForceBalance): Σ |net force| and Σ |contact force|,
    // and the fastest particle's speed.
    net_force: f32,
    contact_force: f32,
    max_speed: f32,
    _pad0: f32,
    _pad1: f32,
    _pad2: f32,
}

// The cell grid of the bin stage (mirrors engine::gpu::layout::GpuGrid). Positions outside
// it are clamped into the border cells, which keeps every pair within one cell of each
// other (clamping is 1-Lipschitz), so the search stays complete.
struct Grid {
    origin: vec3<f32>,
    cell: f32,
    dims: vec3<u32>,
    n_cells: u32,
}

// Parameters of the neighbours stage (mirrors engine::gpu::layout::GpuListParams). The list
// is split by particle into `chunks` chunks of `chunk_len` particles (the last may hold
// fewer), each with its own entry buffers of `capacity` entries, so that no binding exceeds
// the adapter's limit; one chunk (chunk_len = N) where the whole list fits one binding.
// The offsets of chunk c are local to its entry buffers and take chunk_len + 1 slots from
// slot c·(chunk_len + 1): particle i's row is offsets[s] .. offsets[s + 1] with s = i + c.
struct ListParams {
    skin: f32,
    // Entries each chunk's list buffers hold.
    capacity: u32,
    chunk_len: u32,
    chunks: u32,
}

// The chunk a per-chunk dispatch works on (mirrors engine::gpu::layout::GpuListChunk):
// its particles first .. first + count and the offset slot of its first particle.
struct ListChunk {
    first: u32,
    count: u32,
    slot: u32,
    _pad: u32,
}

// Host-set parameters of the control stage (mirrors engine::gpu::layout::GpuControlParams),
// one per tablet of a batch: the punch fields are the tablet's; the dispatch counts and
// n_tablets are read from element 0.
struct ControlParams {
    dt: f32,
    // Die cross-section (m²), target pressure (Pa), planned stroke end (m).
    area: f32,
    target_pa: f32,
    stroke_end: f32,
    mean_speed: f32,
    stroke_time: f32,
    floor_fraction: f32,
    half_skin: f32,
    // 0 constant, 1 sinusoidal.
    profile: u32,
    // 1 while the upper punch is under the loading/unloading control.
    punch: u32,
    // Workgroup counts of the indirect dispatches (see ARG_* in control.wgsl).
    groups_n: u32,
    groups_cells: u32,
    blocks_cells: u32,
    // Per chunk of the list: scan blocks, commit workgroups and particle workgroups.
    blocks_chunk: u32,
    groups_commit: u32,
    n_tablets: u32,
    groups_chunk: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

// Device-side state of the control stage (mirrors engine::gpu::layout::GpuControl), one per
// tablet of a batch: phase, phase_start, turn_steps, event, peak_pressure and pressure are
// the tablet's; step, halted, rebuild, builds, needed and the list-overflow event (4) live
// in element 0 (the neighbours stage binds element 0 alone).
struct Control {
    // Steps done.
    step: u32,
    // 0 loading, 1 unloading, 2 free (no punch control).
    phase: u32,
    phase_start: u32,
    // Loading steps before the turn.
    turn_steps: u32,
    // 0 none, 1 target reached, 2 punch lost contact, 3 stroke end, 4 list overflow.
    event: u32,
    halted: u32,
    // Rebuild the neighbour list at the start of the next step.
    rebuild: u32,
    builds: u32,
    // Entries a rebuild needed when it overflowed.
    needed: u32,
    _pad0: u32,
    peak_pressure: f32,
    pressure: f32,
}

// Indirect dispatch arguments written by the control stage for the next step, three u32
// (x, y, z workgroups) per slot; x = 0 skips the dispatch. Halting zeroes every slot.
const ARG_STEP: u32 = 0u;          // integrate, reduce_partials: groups_n
const ARG_ONE: u32 = 1u;           // reduce_final: n_tablets
const ARG_CELLS: u32 = 2u;         // bin_clear: groups_cells      (rebuild steps only)
const ARG_REBUILD_N: u32 = 3u;     // bin_count, bin_scatter: groups_n
const ARG_SCAN_CELLS: u32 = 4u;    // scan_blocks, scan_add over the cells: blocks_cells
const ARG_SCAN_ONE: u32 = 5u;      // scan_sums: 1
const ARG_SCAN_N: u32 = 6u;        // scan_blocks, scan_add over a chunk's list lengths: blocks_chunk
const ARG_COMMIT: u32 = 7u;        // neighbours_commit (per chunk): groups_commit
const ARG_CHUNK: u32 = 8u;         // forces (per chunk): groups_chunk
const ARG_REBUILD_CHUNK: u32 = 9u; // neighbours_count/fill (per chunk): groups_chunk
const ARG_SLOTS: u32 = 10u;
