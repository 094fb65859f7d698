//! The GPU engine: every stage of SPEC §11 on the device, with the state in device buffers.
//! A step is a fixed sequence of dispatches; the control stage (shaders/control.wgsl) writes
//! the indirect arguments of the next step, so rebuild steps run the bin and neighbours
//! passes and other steps skip them, and an event of the compaction protocol (or a full
//! neighbour list) halts the device until the host resumes it. The host reads back only
//! the 48-byte control state after each submission and the full state at output times.
//! The neighbour list is split into chunks where one binding cannot hold it
//! ([`super::chunks`]); the stages that touch it run once per chunk.

use glam::{DVec3, Vec4};

use super::chunks::{join, split, ListLayout};
use super::device::Gpu;
use super::kernels::{read_buffer, storage, uniform, Kernel};
use super::layout::{
    GpuControl, GpuControlParams, GpuEntry, GpuGrid, GpuListChunk, GpuListParams, GpuPairParams,
    GpuReduction, GpuScanParams, GpuStepParams, GpuSwellMaterial, GpuSwellParams, GpuTabletRange,
    GpuWall,
};
use crate::config::SpeedProfile;
use crate::engine::control::{
    event_code, event_of_code, phase_of_code, ControlState, PunchControl, SPEED_FLOOR_FRACTION,
};
use crate::engine::sizing::{
    grid_shape, GPU_CELLS_PER_PARTICLE, GPU_LIST_GROWTH, GPU_MIN_ENTRIES_PER_PARTICLE,
    GPU_WORKGROUP,
};
use crate::engine::stages::{Runs, StageId, STEP};
use crate::engine::state::WallTotals;
use crate::engine::state::{ForceBalance, NeighbourEntry, NeighbourList, NUM_WALLS};
use crate::engine::Simulation;
use crate::error::{Error, Result};

/// Steps encoded per submission (each ends with a read-back of the control state).
pub const STEPS_PER_SUBMISSION: u64 = 500;
/// Workgroup size of the per-particle kernels.
const WG: u32 = GPU_WORKGROUP;
/// Workgroup size (and block length) of the scan.
const SCAN_BLOCK: u32 = 256;
/// Most workgroups a grid-stride kernel is dispatched with.
const MAX_STRIDE_GROUPS: u32 = 4096;
/// List capacity at upload: this many entries per particle at least.
const MIN_ENTRIES_PER_PARTICLE: usize = GPU_MIN_ENTRIES_PER_PARTICLE as usize;
/// Headroom when the list buffers grow.
const GROWTH: f64 = GPU_LIST_GROWTH;
/// Most cells per particle of the device grid.
const MAX_CELLS_PER_PARTICLE: f64 = GPU_CELLS_PER_PARTICLE as f64;
/// The device grid's cells are this much larger than the interaction range, so that f32
/// rounding of cell coordinates cannot separate two interacting particles by two cells.
const CELL_GUARD: f64 = 1.001;
/// Event code of a neighbour list larger than its buffers (types.wgsl, `Control.event`).
const EVENT_OVERFLOW: u32 = 4;

/// Indirect-argument slots (ARG_* in types.wgsl).
mod arg {
    pub const STEP: u64 = 0;
    pub const ONE: u64 = 1;
    pub const CELLS: u64 = 2;
    pub const REBUILD_N: u64 = 3;
    pub const SCAN_CELLS: u64 = 4;
    pub const SCAN_ONE: u64 = 5;
    pub const SCAN_N: u64 = 6;
    pub const COMMIT: u64 = 7;
    pub const CHUNK: u64 = 8;
    pub const REBUILD_CHUNK: u64 = 9;
    pub const SLOTS: usize = 10;
}

/// Splits f64 coordinates into double-single (hi, lo) f32 parts.
pub fn split_ds(v: DVec3) -> (glam::Vec3, glam::Vec3) {
    let hi = v.as_vec3();
    (hi, (v - hi.as_dvec3()).as_vec3())
}

/// Rounds the state of `sim` to exactly what the GPU holds (positions double-single, all
/// else f32), so that a CPU step from the result and a GPU step see identical inputs and
/// differ only by arithmetic precision.
pub fn round_to_gpu_state(sim: &mut Simulation) {
    let r32 = |x: f64| x as f32 as f64;
    let v32 = |v: DVec3| v.as_vec3().as_dvec3();
    let p = &mut sim.particles;
    for i in 0..p.len() {
        let (hi, lo) = split_ds(p.pos[i]);
        p.pos[i] = hi.as_dvec3() + lo.as_dvec3();
        p.vel[i] = v32(p.vel[i]);
        p.omega[i] = v32(p.omega[i]);
        p.radius[i] = r32(p.radius[i]);
        p.mass[i] = r32(p.mass[i]);
        p.inertia[i] = r32(p.inertia[i]);
    }
    for e in &mut sim.neighbours.entries {
        e.history = GpuEntry::from(&*e).history();
    }
    for w in &mut sim.wall_history {
        for h in w.iter_mut() {
            *h = GpuEntry::new(0, h).history();
        }
    }
}

fn dvec(v: &[f32; 4]) -> DVec3 {
    DVec3::new(v[0] as f64, v[1] as f64, v[2] as f64)
}

fn ds_vec(hi: &[f32; 4], lo: &[f32; 4]) -> DVec3 {
    dvec(hi) + dvec(lo)
}

/// What the forces stage produced, read back.
pub struct GpuForceResult {
    pub force: Vec<DVec3>,
    pub torque: Vec<DVec3>,
    pub entries: Vec<GpuEntry>,
    pub wall_hist: Vec<GpuEntry>,
    /// Reaction of each particle on each wall, `[particle * 3 + wall]`.
    pub wall_force: Vec<DVec3>,
}

/// One dispatch of a step.
struct Dispatch<'a> {
    stage: &'static str,
    kernel: &'a Kernel,
    bind: &'a wgpu::BindGroup,
    slot: Option<u64>,
}

/// Compiled kernels, one per entry point.
struct Kernels {
    bin_clear: Kernel,
    bin_count: Kernel,
    bin_scatter: Kernel,
    scan_blocks: Kernel,
    scan_sums: Kernel,
    scan_add: Kernel,
    neighbours_count: Kernel,
    neighbours_check: Kernel,
    neighbours_fill: Kernel,
    neighbours_commit: Kernel,
    forces: Kernel,
    integrate: Kernel,
    reduce_partials: Kernel,
    reduce_final: Kernel,
    control: Kernel,
    swell_rate: Kernel,
    swell_apply: Kernel,
}

impl Kernels {
    fn new(gpu: &Gpu) -> Result<Kernels> {
        Ok(Kernels {
            bin_clear: Kernel::new(gpu, "bin_clear")?,
            bin_count: Kernel::new(gpu, "bin_count")?,
            bin_scatter: Kernel::new(gpu, "bin_scatter")?,
            scan_blocks: Kernel::new(gpu, "scan_blocks")?,
            scan_sums: Kernel::new(gpu, "scan_sums")?,
            scan_add: Kernel::new(gpu, "scan_add")?,
            neighbours_count: Kernel::new(gpu, "neighbours_count")?,
            neighbours_check: Kernel::new(gpu, "neighbours_check")?,
            neighbours_fill: Kernel::new(gpu, "neighbours_fill")?,
            neighbours_commit: Kernel::new(gpu, "neighbours_commit")?,
            forces: Kernel::new(gpu, "forces")?,
            integrate: Kernel::new(gpu, "integrate")?,
            reduce_partials: Kernel::new(gpu, "reduce_partials")?,
            reduce_final: Kernel::new(gpu, "reduce_final")?,
            control: Kernel::new(gpu, "control")?,
            swell_rate: Kernel::new(gpu, "swell_rate")?,
            swell_apply: Kernel::new(gpu, "swell_apply")?,
        })
    }
}

/// Device buffers. Those whose size depends on the list capacity or the cell count are
/// replaced when these grow (and the bind groups rebuilt).
struct Buffers {
    params: wgpu::Buffer,
    grid: wgpu::Buffer,
    list: wgpu::Buffer,
    control_params: wgpu::Buffer,
    scan_cells: wgpu::Buffer,
    pos_hi: wgpu::Buffer,
    pos_lo: wgpu::Buffer,
    vel: wgpu::Buffer,
    omega: wgpu::Buffer,
    info: wgpu::Buffer,
    ref_hi: wgpu::Buffer,
    ref_lo: wgpu::Buffer,
    lists: ListBuffers,
    cell_start: wgpu::Buffer,
    cursor: wgpu::Buffer,
    cell_of: wgpu::Buffer,
    sorted: wgpu::Buffer,
    cell_sums: wgpu::Buffer,
    wall_hist: wgpu::Buffer,
    pairs: wgpu::Buffer,
    wall_pairs: wgpu::Buffer,
    walls: wgpu::Buffer,
    force: wgpu::Buffer,
    torque: wgpu::Buffer,
    wall_force: wgpu::Buffer,
    partials: wgpu::Buffer,
    reduction: wgpu::Buffer,
    ctrl: wgpu::Buffer,
    tablets: wgpu::Buffer,
    args: wgpu::Buffer,
    dry: wgpu::Buffer,
}

/// The neighbour list's buffers, made together for one [`ListLayout`] and replaced together
/// when it changes.
struct ListBuffers {
    /// Chunk-local CSR offsets of every slot: the current list and the one being rebuilt.
    offsets: wgpu::Buffer,
    new_offsets: wgpu::Buffer,
    /// Each chunk's entries: the current list and the one being rebuilt.
    entries: Vec<wgpu::Buffer>,
    new_entries: Vec<wgpu::Buffer>,
    /// Each chunk's `ListChunk` and the scan parameters over its list lengths.
    chunk: Vec<wgpu::Buffer>,
    scan: Vec<wgpu::Buffer>,
    /// Block sums of that scan (shared: the chunks scan one after the other).
    sums: wgpu::Buffer,
}

impl ListBuffers {
    /// Buffers for `layout` holding the chunked list `slots`, `entries` (from [`split`]).
    fn new(gpu: &Gpu, layout: &ListLayout, slots: &[u32], entries: &[Vec<GpuEntry>]) -> Self {
        let entry = std::mem::size_of::<GpuEntry>();
        let (mut chunk, mut scan) = (Vec::new(), Vec::new());
        for c in 0..layout.chunks {
            let (first, count) = layout.chunk(c);
            let slot = layout.slot(c);
            let own = GpuListChunk {
                first,
                count,
                slot,
                _pad: 0,
            };
            chunk.push(uniform(gpu, "list chunk", &own));
            let params = GpuScanParams {
                len: count,
                base: slot,
                _pad: [0; 2],
            };
            scan.push(uniform(gpu, "scan list chunk", &params));
        }
        ListBuffers {
            offsets: storage(gpu, "offsets", slots),
            new_offsets: zeroed(gpu, "new offsets", layout.slots(), 4),
            entries: entries.iter().map(|e| storage(gpu, "entries", e)).collect(),
            new_entries: entries
                .iter()
                .map(|_| zeroed(gpu, "new entries", layout.capacity as usize, entry))
                .collect(),
            chunk,
            scan,
            sums: zeroed(
                gpu,
                "list block sums",
                groups(layout.chunk_len as u64, SCAN_BLOCK) as usize,
                4,
            ),
        }
    }

    fn all(&self) -> impl Iterator<Item = &wgpu::Buffer> {
        [&self.offsets, &self.new_offsets, &self.sums]
            .into_iter()
            .chain(&self.entries)
            .chain(&self.new_entries)
            .chain(&self.chunk)
            .chain(&self.scan)
    }

    /// Frees the device memory of the entry buffers now (they are about to be replaced;
    /// the bind groups that still name them are replaced too before any use).
    fn destroy_entries(&self) {
        for b in self.entries.iter().chain(&self.new_entries) {
            b.destroy();
        }
    }
}

/// Bind groups of every dispatch (an automatic pipeline layout fits only its own pipeline).
struct Binds {
    bin_clear: wgpu::BindGroup,
    bin_count: wgpu::BindGroup,
    bin_scatter: wgpu::BindGroup,
    /// scan_blocks, scan_sums, scan_add over the cell counts.
    scan_cells: [wgpu::BindGroup; 3],
    /// The same over each chunk's list lengths.
    scan_n: Vec<[wgpu::BindGroup; 3]>,
    /// Per chunk of the list, like every bind group that names its entries.
    neighbours_count: Vec<wgpu::BindGroup>,
    neighbours_check: wgpu::BindGroup,
    neighbours_fill: Vec<wgpu::BindGroup>,
    neighbours_commit: Vec<wgpu::BindGroup>,
    forces: Vec<wgpu::BindGroup>,
    integrate: wgpu::BindGroup,
    reduce_partials: wgpu::BindGroup,
    reduce_final: wgpu::BindGroup,
    control: wgpu::BindGroup,
}

/// A simulation whose state lives on the GPU.
pub struct GpuSimulation {
    kernels: Kernels,
    b: Buffers,
    binds: Binds,
    n: u32,
    /// How the neighbour list is split, and the most entries one chunk's buffer may hold
    /// (the binding limit).
    layout: ListLayout,
    max_entries: u64,
    /// Changes of the list layout so far (the swell stage's bind groups follow them).
    layout_changes: u64,
    /// Cells the cell buffers hold.
    cell_capacity: u32,
    grid: GpuGrid,
    interaction_range_m: f64,
    list: GpuListParams,
    /// Control parameters of each tablet (element 0 also holds the dispatch counts).
    control_params: Vec<GpuControlParams>,
    /// Host copy of the device control state of each tablet as last read or written
    /// (element 0 also holds the step, halt, rebuild and build counters).
    control: Vec<GpuControl>,
    /// Each tablet's particles and reduce workgroups.
    tablets: Vec<GpuTabletRange>,
    /// Workgroups of the reduce stage (each tablet's rounded up on its own).
    reduce_groups: u32,
    /// Steps of the uploaded simulations and builds of each (the device counts from zero).
    base_steps: u64,
    base_builds: Vec<u64>,
    dt_s: f64,
    /// Buffers of the swell stage, made at its first use.
    swelling: Option<SwellBuffers>,
}

/// Buffers and bind groups of the swell stage.
struct SwellBuffers {
    params: wgpu::Buffer,
    /// Per chunk of the list.
    rate: Vec<wgpu::BindGroup>,
    apply: wgpu::BindGroup,
    /// The list layout the bind groups were made with (`layout_changes`).
    layout: u64,
}

fn indirect_storage(gpu: &Gpu, label: &str, data: &[u32]) -> wgpu::Buffer {
    use wgpu::util::DeviceExt;
    gpu.device
        .create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(label),
            contents: bytemuck::cast_slice(data),
            usage: wgpu::BufferUsages::STORAGE
                | wgpu::BufferUsages::INDIRECT
                | wgpu::BufferUsages::COPY_SRC
                | wgpu::BufferUsages::COPY_DST,
        })
}

/// An uninitialised (zeroed) storage buffer of `len` elements of `size` bytes.
fn zeroed(gpu: &Gpu, label: &str, len: usize, size: usize) -> wgpu::Buffer {
    gpu.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: (len.max(1) * size) as u64,
        usage: wgpu::BufferUsages::STORAGE
            | wgpu::BufferUsages::COPY_SRC
            | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    })
}

fn groups(count: u64, per_group: u32) -> u32 {
    count.div_ceil(per_group as u64).max(1) as u32
}

impl GpuSimulation {
    /// Uploads the state of `sim` (positions as double-single, f32 elsewhere), its current
    /// neighbour list as the list the first GPU rebuild carries histories over from, and
    /// the control stage's state; `punch` puts the upper punch under force control.
    pub fn upload(
        gpu: &Gpu,
        sim: &Simulation,
        punch: Option<&PunchControl>,
        control: &ControlState,
    ) -> Result<GpuSimulation> {
        GpuSimulation::upload_batch(
            gpu,
            std::slice::from_ref(sim),
            &[punch.copied()],
            std::slice::from_ref(control),
        )
    }

    /// Uploads several independent tablets into one set of buffers (a batch, SPEC §11):
    /// tablet t's particles follow tablet t − 1's, its materials are copies with its own
    /// pair parameters, it has its own three walls, punch control, control state and
    /// wall totals, and the neighbour search pairs only particles of the same tablet. The
    /// tablets share the step (and dt, and every other stage parameter, which must be
    /// equal), so an event of one halts all (see [`GpuSimulation::advance`]).
    pub fn upload_batch(
        gpu: &Gpu,
        sims: &[Simulation],
        punches: &[Option<PunchControl>],
        controls: &[ControlState],
    ) -> Result<GpuSimulation> {
        let limit = gpu.limits.max_storage_buffer_binding_size;
        GpuSimulation::upload_batch_with_binding_limit(gpu, sims, punches, controls, limit)
    }

    /// [`GpuSimulation::upload_batch`] with no list buffer larger than `binding_limit` bytes
    /// (nor the adapter's limits): a smaller limit than the adapter's splits the neighbour
    /// list into more chunks, which tests use to run the split path on small tablets.
    pub fn upload_batch_with_binding_limit(
        gpu: &Gpu,
        sims: &[Simulation],
        punches: &[Option<PunchControl>],
        controls: &[ControlState],
        binding_limit: u64,
    ) -> Result<GpuSimulation> {
        let first = sims
            .first()
            .ok_or_else(|| Error::Run("a GPU batch needs at least one tablet".into()))?;
        if punches.len() != sims.len() || controls.len() != sims.len() {
            return Err(Error::Run(format!(
                "a GPU batch of {} tablets got {} punch controls and {} control states",
                sims.len(),
                punches.len(),
                controls.len()
            )));
        }
        let nm = first.pairs.materials();
        for (t, sim) in sims.iter().enumerate() {
            let p = &sim.particles;
            if p.is_empty() {
                return Err(Error::Run(format!(
                    "the GPU engine needs at least one particle (tablet {t} has none)"
                )));
            }
            if p.id.iter().enumerate().any(|(i, &id)| id as usize != i) {
                return Err(Error::Run(
                    "the GPU engine needs particle ids equal to their indices".into(),
                ));
            }
            if sim.params != first.params || sim.pairs.materials() != nm || sim.steps != first.steps
            {
                return Err(Error::Run(format!(
                    "tablet {t} of a GPU batch differs from tablet 0 in its stage parameters \
                     (dt, damping, skin, …), material count or step: batch members share them"
                )));
            }
        }
        let n: usize = sims.iter().map(|s| s.particles.len()).sum();
        let n_tablets = sims.len();
        let max_entries = max_list_entries(gpu, binding_limit);
        let listed: usize = sims.iter().map(|s| s.neighbours.entries.len()).sum();

        let mut hi = Vec::with_capacity(n);
        let mut lo = Vec::with_capacity(n);
        let mut ref_hi = Vec::with_capacity(n);
        let mut ref_lo = Vec::with_capacity(n);
        let mut vel: Vec<Vec4> = Vec::with_capacity(n);
        let mut omega: Vec<Vec4> = Vec::with_capacity(n);
        let mut info: Vec<[u32; 2]> = Vec::with_capacity(n);
        let mut offsets: Vec<u32> = Vec::with_capacity(n + 1);
        let mut entries: Vec<GpuEntry> = Vec::with_capacity(listed);
        let mut wall_hist: Vec<GpuEntry> = Vec::with_capacity(NUM_WALLS * n);
        let mut dry: Vec<[f32; 2]> = Vec::with_capacity(n);
        let mut walls: Vec<GpuWall> = Vec::with_capacity(NUM_WALLS * n_tablets);
        let mut wall_pairs: Vec<GpuPairParams> = Vec::with_capacity(nm * n_tablets);
        let mut pairs = vec![GpuPairParams::default(); (nm * n_tablets).pow(2)];
        let mut tablets = Vec::with_capacity(n_tablets);
        let mut group = 0u32;
        for (t, sim) in sims.iter().enumerate() {
            let p = &sim.particles;
            let m = p.len();
            let o = hi.len();
            let has_ref = sim.neighbours.ref_pos.len() == m && sim.neighbours.ref_radius.len() == m;
            for i in 0..m {
                let (h, l) = split_ds(p.pos[i]);
                hi.push(h.extend(p.radius[i] as f32));
                lo.push(l.extend(0.0));
                let (rp, rr) = if has_ref {
                    (sim.neighbours.ref_pos[i], sim.neighbours.ref_radius[i])
                } else {
                    (p.pos[i], p.radius[i])
                };
                let (h, l) = split_ds(rp);
                ref_hi.push(h.extend(rr as f32));
                ref_lo.push(l.extend(0.0));
                vel.push(p.vel[i].as_vec3().extend(p.mass[i] as f32));
                omega.push(p.omega[i].as_vec3().extend(p.inertia[i] as f32));
                info.push([(o + i) as u32, (t * nm) as u32 + p.material[i]]);
                dry.push([p.radius_dry[i] as f32, p.wetted[i] as u32 as f32]);
            }
            let base = entries.len() as u32;
            if sim.neighbours.offsets.len() == m + 1 {
                offsets.extend(sim.neighbours.offsets[..m].iter().map(|k| base + k));
                entries.extend(sim.neighbours.entries.iter().map(|e| GpuEntry {
                    partner: e.partner + o as u32,
                    ..GpuEntry::from(e)
                }));
            } else {
                offsets.extend(std::iter::repeat_n(base, m));
            }
            wall_hist.extend(
                sim.wall_history
                    .iter()
                    .flat_map(|w| (0..NUM_WALLS).map(move |k| GpuEntry::new(k as u32, &w[k]))),
            );
            walls.extend(sim.walls.iter().map(GpuWall::from));
            wall_pairs.extend(sim.pairs.wall_list().iter().map(GpuPairParams::from));
            let row = nm * n_tablets;
            for a in 0..nm {
                for b in 0..nm {
                    pairs[(t * nm + a) * row + t * nm + b] =
                        GpuPairParams::from(sim.pairs.pair(a as u32, b as u32));
                }
            }
            let g = groups(m as u64, WG);
            tablets.push(GpuTabletRange {
                first: o as u32,
                count: m as u32,
                first_group: group,
                groups: g,
            });
            group += g;
        }
        offsets.push(entries.len() as u32);
        let wanted = ((listed as f64 * GROWTH) as usize)
            .max(MIN_ENTRIES_PER_PARTICLE * n)
            .max(n + 1);
        let layout = ListLayout::fit(n as u32, &offsets, wanted as f64 / n as f64, max_entries)?;
        let (slots, chunk_entries) = split(&layout, &offsets, &entries);
        let reduce_groups = group;
        let mut params = GpuStepParams::new(&first.params, n as u32, (nm * n_tablets) as u32);
        params.materials_per_tablet = nm.max(1) as u32;
        params.n_tablets = n_tablets as u32;
        let r_max = sims
            .iter()
            .flat_map(|s| s.particles.radius.iter().copied())
            .fold(0.0, f64::max);
        let range = 2.0 * r_max + first.params.skin_m;
        let all_pos: Vec<DVec3> = sims
            .iter()
            .flat_map(|s| s.particles.pos.iter().copied())
            .collect();
        let grid = device_grid(&all_pos, range, n);
        let cells = grid.n_cells as usize;
        let list = GpuListParams {
            skin: first.params.skin_m as f32,
            capacity: layout.capacity,
            chunk_len: layout.chunk_len,
            chunks: layout.chunks,
        };
        let control_params: Vec<GpuControlParams> = punches
            .iter()
            .map(|punch| {
                let mut cp = control_params(punch.as_ref(), &first.params, &layout, grid.n_cells);
                cp.groups_n = reduce_groups.max(cp.groups_n);
                cp.n_tablets = n_tablets as u32;
                cp
            })
            .collect();
        let rebuild = sims.iter().any(|s| s.needs_rebuild()) as u32;
        let control_state: Vec<GpuControl> = controls
            .iter()
            .map(|control| GpuControl {
                step: 0,
                phase: control.phase as u32,
                phase_start: (control.phase_start as i64 - first.steps as i64) as u32,
                turn_steps: control.turn_steps as u32,
                event: event_code(control.event),
                halted: 0,
                rebuild,
                builds: 0,
                needed: 0,
                _pad: 0,
                peak_pressure: control.peak_pressure_pa as f32,
                pressure: control.pressure_pa as f32,
            })
            .collect();
        let vec4 = std::mem::size_of::<Vec4>();
        let b = Buffers {
            params: uniform(gpu, "params", &params),
            grid: uniform(gpu, "grid", &grid),
            list: uniform(gpu, "list", &list),
            control_params: storage(gpu, "control params", &control_params),
            scan_cells: uniform(
                gpu,
                "scan cells",
                &GpuScanParams {
                    len: grid.n_cells,
                    base: 0,
                    _pad: [0; 2],
                },
            ),
            pos_hi: storage(gpu, "pos_hi", &hi),
            pos_lo: storage(gpu, "pos_lo", &lo),
            vel: storage(gpu, "vel", &vel),
            omega: storage(gpu, "omega", &omega),
            info: storage(gpu, "info", &info),
            ref_hi: storage(gpu, "ref_hi", &ref_hi),
            ref_lo: storage(gpu, "ref_lo", &ref_lo),
            lists: ListBuffers::new(gpu, &layout, &slots, &chunk_entries),
            cell_start: zeroed(gpu, "cell start", cells + 1, 4),
            cursor: zeroed(gpu, "cursor", cells + 1, 4),
            cell_of: zeroed(gpu, "cell of", n, 4),
            sorted: zeroed(gpu, "sorted", n, 4),
            cell_sums: zeroed(
                gpu,
                "cell block sums",
                groups(cells as u64, SCAN_BLOCK) as usize,
                4,
            ),
            wall_hist: storage(gpu, "wall_hist", &wall_hist),
            pairs: storage(gpu, "pairs", &pairs),
            wall_pairs: storage(gpu, "wall_pairs", &wall_pairs),
            walls: storage(gpu, "walls", &walls),
            force: zeroed(gpu, "force", n, vec4),
            torque: zeroed(gpu, "torque", n, vec4),
            wall_force: zeroed(gpu, "wall_force", NUM_WALLS * n, vec4),
            partials: zeroed(
                gpu,
                "partials",
                reduce_groups as usize,
                std::mem::size_of::<GpuReduction>(),
            ),
            reduction: storage(gpu, "reduction", &vec![GpuReduction::default(); n_tablets]),
            ctrl: storage(gpu, "control", &control_state),
            tablets: storage(gpu, "tablets", &tablets),
            args: indirect_storage(gpu, "indirect args", &[0u32; 3 * arg::SLOTS]),
            dry: storage(gpu, "dry radius, wetted", &dry),
        };
        let kernels = Kernels::new(gpu)?;
        let binds = make_binds(gpu, &kernels, &b);
        let sim_gpu = GpuSimulation {
            kernels,
            b,
            binds,
            n: n as u32,
            layout,
            max_entries,
            layout_changes: 0,
            cell_capacity: grid.n_cells,
            grid,
            interaction_range_m: range,
            list,
            control_params,
            control: control_state,
            tablets,
            reduce_groups,
            base_steps: first.steps,
            base_builds: sims.iter().map(|s| s.neighbours.builds).collect(),
            dt_s: first.params.dt_s,
            swelling: None,
        };
        sim_gpu.write_args(gpu);
        Ok(sim_gpu)
    }

    /// Bytes of GPU memory the engine's buffers hold now (the sum of their sizes; the swell
    /// stage's few small buffers and the read-back staging buffers not counted), to compare
    /// with [`crate::engine::memory::gpu_estimate`].
    pub fn allocated_bytes(&self) -> u64 {
        let b = &self.b;
        [
            &b.params,
            &b.grid,
            &b.list,
            &b.control_params,
            &b.scan_cells,
            &b.pos_hi,
            &b.pos_lo,
            &b.vel,
            &b.omega,
            &b.info,
            &b.ref_hi,
            &b.ref_lo,
            &b.cell_start,
            &b.cursor,
            &b.cell_of,
            &b.sorted,
            &b.cell_sums,
            &b.wall_hist,
            &b.pairs,
            &b.wall_pairs,
            &b.walls,
            &b.force,
            &b.torque,
            &b.wall_force,
            &b.partials,
            &b.reduction,
            &b.ctrl,
            &b.tablets,
            &b.args,
            &b.dry,
        ]
        .into_iter()
        .chain(b.lists.all())
        .map(|buffer| buffer.size())
        .sum()
    }

    /// Particles on the device.
    pub fn len(&self) -> usize {
        self.n as usize
    }

    /// Whether there are none (never: upload refuses an empty state).
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// Neighbour-list builds on the device so far (as of the last read-back).
    pub fn builds(&self) -> u64 {
        self.control[0].builds as u64
    }

    /// Tablets in the buffers (1 unless uploaded as a batch).
    pub fn tablets(&self) -> usize {
        self.tablets.len()
    }

    /// Entries each chunk's neighbour-list buffers hold now.
    pub fn list_capacity(&self) -> u32 {
        self.layout.capacity
    }

    /// How the neighbour list is split now.
    pub fn list_layout(&self) -> ListLayout {
        self.layout
    }

    /// Writes the indirect arguments of the next step from the host copy of the control
    /// state (used after upload and when resuming).
    fn write_args(&self, gpu: &Gpu) {
        let cp = &self.control_params[0];
        let rebuild = self.control[0].rebuild;
        let mut a = [0u32; 3 * arg::SLOTS];
        let mut set = |slot: u64, g: u32| {
            a[3 * slot as usize] = g;
            a[3 * slot as usize + 1] = 1;
            a[3 * slot as usize + 2] = 1;
        };
        if self.control[0].halted == 0 {
            set(arg::STEP, cp.groups_n);
            set(arg::ONE, cp.n_tablets);
            set(arg::CELLS, rebuild * cp.groups_cells);
            set(arg::REBUILD_N, rebuild * cp.groups_n);
            set(arg::SCAN_CELLS, rebuild * cp.blocks_cells);
            set(arg::SCAN_ONE, rebuild);
            set(arg::SCAN_N, rebuild * cp.blocks_chunk);
            set(arg::COMMIT, rebuild * cp.groups_commit);
            set(arg::CHUNK, cp.groups_chunk);
            set(arg::REBUILD_CHUNK, rebuild * cp.groups_chunk);
        }
        gpu.queue
            .write_buffer(&self.b.args, 0, bytemuck::cast_slice(&a));
    }

    fn write_control(&self, gpu: &Gpu) {
        gpu.queue
            .write_buffer(&self.b.ctrl, 0, bytemuck::cast_slice(&self.control));
    }

    fn write_control_params(&self, gpu: &Gpu) {
        gpu.queue.write_buffer(
            &self.b.control_params,
            0,
            bytemuck::cast_slice(&self.control_params),
        );
    }

    /// The dispatches of one step in order, each with its stage and its indirect-argument
    /// slot (`None`: one workgroup, direct). The rebuild dispatches (bin, scan, neighbours)
    /// dispatch nothing unless the control stage flagged a rebuild; with `rebuild_only` the
    /// list ends after them.
    fn step_dispatches(&self, rebuild_only: bool) -> Vec<Dispatch<'_>> {
        let k = &self.kernels;
        let bd = &self.binds;
        let mut list = Vec::new();
        for stage in STEP {
            let runs = stage.stage().runs;
            if rebuild_only && runs != Runs::AtRebuild {
                continue;
            }
            let d = |kernel, bind, slot| Dispatch {
                stage: stage.name(),
                kernel,
                bind,
                slot,
            };
            match stage {
                StageId::Bin => list.extend([
                    d(&k.bin_clear, &bd.bin_clear, Some(arg::CELLS)),
                    d(&k.bin_count, &bd.bin_count, Some(arg::REBUILD_N)),
                    d(&k.scan_blocks, &bd.scan_cells[0], Some(arg::SCAN_CELLS)),
                    d(&k.scan_sums, &bd.scan_cells[1], Some(arg::SCAN_ONE)),
                    d(&k.scan_add, &bd.scan_cells[2], Some(arg::SCAN_CELLS)),
                    d(&k.bin_scatter, &bd.bin_scatter, Some(arg::REBUILD_N)),
                ]),
                // Chunk by chunk: count, scan each chunk's lengths, check them all, then
                // fill and commit.
                StageId::Neighbours => {
                    for bind in &bd.neighbours_count {
                        list.push(d(&k.neighbours_count, bind, Some(arg::REBUILD_CHUNK)));
                    }
                    for scan in &bd.scan_n {
                        list.extend([
                            d(&k.scan_blocks, &scan[0], Some(arg::SCAN_N)),
                            d(&k.scan_sums, &scan[1], Some(arg::SCAN_ONE)),
                            d(&k.scan_add, &scan[2], Some(arg::SCAN_N)),
                        ]);
                    }
                    list.push(d(&k.neighbours_check, &bd.neighbours_check, None));
                    for bind in &bd.neighbours_fill {
                        list.push(d(&k.neighbours_fill, bind, Some(arg::REBUILD_CHUNK)));
                    }
                    for bind in &bd.neighbours_commit {
                        list.push(d(&k.neighbours_commit, bind, Some(arg::COMMIT)));
                    }
                }
                StageId::Forces => {
                    for bind in &bd.forces {
                        list.push(d(&k.forces, bind, Some(arg::CHUNK)));
                    }
                }
                StageId::Integrate => {
                    list.push(d(&k.integrate, &bd.integrate, Some(arg::STEP)));
                }
                StageId::Reduce => list.extend([
                    d(&k.reduce_partials, &bd.reduce_partials, Some(arg::STEP)),
                    d(&k.reduce_final, &bd.reduce_final, Some(arg::ONE)),
                ]),
                StageId::Control => list.push(d(&k.control, &bd.control, None)),
                // Not a step's stage: `swell` dispatches it once per update.
                StageId::Swell => {}
            }
        }
        list
    }

    /// The stage of each dispatch of a step (with the rebuild passes), in order: what the
    /// tests compare with [`STEP`].
    pub fn step_stages(&self) -> Vec<&'static str> {
        self.step_dispatches(false)
            .iter()
            .map(|d| d.stage)
            .collect()
    }

    /// Records dispatches into one pass (wgpu orders the dispatches of a pass with
    /// barriers).
    fn record(&self, pass: &mut wgpu::ComputePass, dispatches: &[Dispatch<'_>]) {
        for d in dispatches {
            match d.slot {
                Some(slot) => d
                    .kernel
                    .record_indirect(pass, d.bind, &self.b.args, 12 * slot),
                None => d.kernel.record(pass, d.bind, 1),
            }
        }
    }

    /// Records `steps` steps into one encoder.
    fn encode_steps(&self, encoder: &mut wgpu::CommandEncoder, steps: u64, rebuild_only: bool) {
        let dispatches = self.step_dispatches(rebuild_only);
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("steps"),
            timestamp_writes: None,
        });
        for _ in 0..steps {
            self.record(&mut pass, &dispatches);
        }
    }

    /// GPU time per step of each stage over `steps` steps (rebuilds amortised as they
    /// fall), from timestamp queries around every dispatch; `None` when the adapter has no
    /// timestamp queries. Timing every dispatch separately adds a little to each, so the
    /// sum exceeds the plain step time slightly.
    pub fn profile(&mut self, gpu: &Gpu, steps: u64) -> Result<Option<Vec<(&'static str, f64)>>> {
        if !gpu.timestamps {
            return Ok(None);
        }
        let per_step = self.step_dispatches(false).len() as u64;
        let chunk = (4096 / (2 * per_step)).max(1);
        let mut totals: Vec<(&'static str, f64)> = Vec::new();
        let period_s = gpu.queue.get_timestamp_period() as f64 * 1e-9;
        let mut done = 0;
        while done < steps {
            let k = chunk.min(steps - done);
            let count = (2 * per_step * k) as u32;
            let set = gpu.device.create_query_set(&wgpu::QuerySetDescriptor {
                label: Some("stage timestamps"),
                ty: wgpu::QueryType::Timestamp,
                count,
            });
            let resolve = gpu.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("timestamps"),
                size: 8 * count as u64,
                usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
                mapped_at_creation: false,
            });
            let mut encoder = gpu
                .device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                    label: Some("profile"),
                });
            let dispatches = self.step_dispatches(false);
            let mut q = 0u32;
            for _ in 0..k {
                for d in &dispatches {
                    let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                        label: Some(d.kernel.name),
                        timestamp_writes: Some(wgpu::ComputePassTimestampWrites {
                            query_set: &set,
                            beginning_of_pass_write_index: Some(q),
                            end_of_pass_write_index: Some(q + 1),
                        }),
                    });
                    self.record(&mut pass, std::slice::from_ref(d));
                    q += 2;
                }
            }
            encoder.resolve_query_set(&set, 0..count, &resolve, 0);
            gpu.queue.submit([encoder.finish()]);
            let ticks: Vec<u64> = read_buffer(gpu, &resolve)?;
            for (i, pair) in ticks.chunks(2).enumerate() {
                let stage = dispatches[i % dispatches.len()].stage;
                let t = pair[1].saturating_sub(pair[0]) as f64 * period_s;
                match totals.iter_mut().find(|(s, _)| *s == stage) {
                    Some(entry) => entry.1 += t,
                    None => totals.push((stage, t)),
                }
            }
            self.read_control(gpu)?;
            if self.control[0].halted != 0 {
                break;
            }
            done += k;
        }
        for t in &mut totals {
            t.1 /= done.max(1) as f64;
        }
        Ok(Some(totals))
    }

    /// Reads the device control state into the host copy; returns element 0 (the
    /// step, halt and overflow fields).
    fn read_control(&mut self, gpu: &Gpu) -> Result<GpuControl> {
        self.control = read_buffer::<GpuControl>(gpu, &self.b.ctrl)?;
        Ok(self.control[0])
    }

    /// Runs up to `steps` steps; stops early at an event of the control stage (of any
    /// tablet of a batch). A full neighbour list is not an event: the buffers grow and the
    /// step is repeated. Returns the steps done.
    pub fn advance(&mut self, gpu: &Gpu, steps: u64) -> Result<u64> {
        if self.control[0].halted != 0 {
            return Ok(0);
        }
        let mut done = 0u64;
        let mut left = steps;
        while left > 0 {
            let k = left.min(STEPS_PER_SUBMISSION);
            let before = self.control[0].step;
            let mut encoder = gpu
                .device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                    label: Some("steps"),
                });
            self.encode_steps(&mut encoder, k, false);
            gpu.queue.submit([encoder.finish()]);
            let c = self.read_control(gpu)?;
            let ran = c.step.wrapping_sub(before) as u64;
            done += ran;
            left -= ran;
            if c.halted != 0 {
                if c.event == EVENT_OVERFLOW {
                    self.grow_list(gpu, c.needed)?;
                    self.control[0].event = 0;
                    self.control[0].halted = 0;
                    self.write_control(gpu);
                    self.write_args(gpu);
                    continue;
                }
                break;
            }
            self.rebase_steps(gpu);
        }
        Ok(done)
    }

    /// Keeps the device's u32 step counter far from wrapping (a swelling run at the
    /// article's dt takes billions of steps): past 2³¹ its count moves into `base_steps`
    /// and the phase start with it.
    fn rebase_steps(&mut self, gpu: &Gpu) {
        let step = self.control[0].step;
        if step < 1 << 31 {
            return;
        }
        self.base_steps += step as u64;
        for c in &mut self.control {
            c.phase_start = c.phase_start.wrapping_sub(step);
        }
        self.control[0].step = 0;
        self.write_control(gpu);
    }

    /// The control state as the host sees it after the last read-back (of tablet 0).
    pub fn control_state(&self) -> ControlState {
        self.tablet_control(0)
    }

    /// The control state of tablet `t` after the last read-back.
    pub fn tablet_control(&self, t: usize) -> ControlState {
        let c = &self.control[t];
        ControlState {
            step: self.base_steps + self.control[0].step as u64,
            phase: phase_of_code(c.phase),
            phase_start: (self.base_steps as i64 + c.phase_start as i32 as i64) as u64,
            turn_steps: c.turn_steps as u64,
            event: event_of_code(c.event),
            peak_pressure_pa: c.peak_pressure as f64,
            pressure_pa: c.pressure as f64,
        }
    }

    /// Clears a halt and sets the control state (phase, event, …) from the host.
    pub fn set_control(&mut self, gpu: &Gpu, state: &ControlState) {
        self.set_tablet_control(gpu, 0, state);
    }

    /// Sets tablet `t`'s control state (phase, event, …) from the host; the device stays
    /// halted while any tablet's event is still set.
    pub fn set_tablet_control(&mut self, gpu: &Gpu, t: usize, state: &ControlState) {
        let c = &mut self.control[t];
        c.phase = state.phase as u32;
        c.phase_start = (state.phase_start as i64 - self.base_steps as i64) as u32;
        c.turn_steps = state.turn_steps as u32;
        c.event = event_code(state.event);
        c.peak_pressure = state.peak_pressure_pa as f32;
        c.pressure = state.pressure_pa as f32;
        let pending = self.control.iter().any(|c| c.event != 0);
        self.control[0].halted = pending as u32;
        self.write_control(gpu);
        self.write_args(gpu);
    }

    /// Replaces the walls (enabled flags, positions, velocities).
    pub fn set_walls(&self, gpu: &Gpu, walls: &crate::engine::state::Walls) {
        self.set_tablet_walls(gpu, 0, walls);
    }

    /// Replaces tablet `t`'s walls.
    pub fn set_tablet_walls(&self, gpu: &Gpu, t: usize, walls: &crate::engine::state::Walls) {
        let w: Vec<GpuWall> = walls.iter().map(GpuWall::from).collect();
        let at = (t * NUM_WALLS * std::mem::size_of::<GpuWall>()) as u64;
        gpu.queue
            .write_buffer(&self.b.walls, at, bytemuck::cast_slice(&w));
    }

    /// Grows the list buffers after a rebuild whose longest chunk list needed `needed`
    /// entries: room for that density with headroom, in more and shorter chunks where one
    /// binding cannot hold it, keeping the current list (the next rebuild carries its
    /// histories over).
    fn grow_list(&mut self, gpu: &Gpu, needed: u32) -> Result<()> {
        let (offsets, entries) = self.read_csr(gpu)?;
        let per_particle = needed as f64 * GROWTH / self.layout.chunk_len as f64;
        let layout = ListLayout::fit(self.n, &offsets, per_particle, self.max_entries)?;
        if layout.chunk_len == self.layout.chunk_len && layout.capacity <= self.layout.capacity {
            return Err(Error::Run(format!(
                "the neighbour list needs {needed} entries for {} particles, more than the \
                 adapter's largest storage binding holds ({} entries)",
                self.layout.chunk_len, self.max_entries
            )));
        }
        self.set_layout(gpu, layout, &offsets, &entries);
        Ok(())
    }

    /// Re-allocates the list buffers for `capacity` entries a chunk (at least the longest
    /// chunk list now and its particles + 1), keeping the current list and its split. Tests
    /// use it to force a growth.
    pub fn resize_list(&mut self, gpu: &Gpu, capacity: u32) -> Result<()> {
        let (offsets, entries) = self.read_csr(gpu)?;
        let layout = ListLayout {
            capacity,
            ..self.layout
        };
        let longest = layout.longest(&offsets);
        if capacity < longest || capacity < layout.chunk_len + 1 {
            return Err(Error::Run(format!(
                "list capacity {capacity} is below the longest chunk list ({longest} entries) \
                 or its particles + 1"
            )));
        }
        self.set_layout(gpu, layout, &offsets, &entries);
        Ok(())
    }

    /// The current neighbour list as plain CSR (n + 1 offsets, the entries in particle
    /// order), read back and joined from its chunks.
    fn read_csr(&self, gpu: &Gpu) -> Result<(Vec<u32>, Vec<GpuEntry>)> {
        let slots: Vec<u32> = read_buffer(gpu, &self.b.lists.offsets)?;
        let parts = self
            .b
            .lists
            .entries
            .iter()
            .map(|b| read_buffer::<GpuEntry>(gpu, b))
            .collect::<Result<Vec<_>>>()?;
        Ok(join(&self.layout, &slots, &parts))
    }

    /// Moves the list (`offsets`, `entries` as plain CSR) into new buffers of `layout`: the
    /// old entry buffers are freed first, so the device holds one list at a time.
    fn set_layout(&mut self, gpu: &Gpu, layout: ListLayout, offsets: &[u32], entries: &[GpuEntry]) {
        let (slots, parts) = split(&layout, offsets, entries);
        self.b.lists.destroy_entries();
        self.b.lists = ListBuffers::new(gpu, &layout, &slots, &parts);
        self.layout = layout;
        self.layout_changes += 1;
        self.list.capacity = layout.capacity;
        self.list.chunk_len = layout.chunk_len;
        self.list.chunks = layout.chunks;
        for cp in &mut self.control_params {
            set_list_groups(cp, &layout);
        }
        gpu.queue
            .write_buffer(&self.b.list, 0, bytemuck::bytes_of(&self.list));
        self.write_control_params(gpu);
        self.binds = make_binds(gpu, &self.kernels, &self.b);
    }

    /// Makes the cell grid fit particles of radius up to `radius_m` (swelling grows them);
    /// `pos` are the current positions.
    pub fn set_max_radius(&mut self, gpu: &Gpu, radius_m: f64, skin_m: f64, pos: &[DVec3]) {
        self.interaction_range_m = self.interaction_range_m.max(2.0 * radius_m + skin_m);
        self.refit_grid(gpu, pos);
    }

    /// One update of the swell stage (shaders/swell.wgsl), then a rebuild of the
    /// neighbour list with the new radii.
    pub fn swell(&mut self, gpu: &Gpu, step: &crate::engine::state::SwellStep<'_>) -> Result<()> {
        if self.tablets() > 1 {
            return Err(Error::Run(
                "the swell stage runs on a single tablet, not on a GPU batch".into(),
            ));
        }
        if self
            .swelling
            .as_ref()
            .is_none_or(|s| s.layout != self.layout_changes)
        {
            let mats: Vec<GpuSwellMaterial> = step
                .materials
                .iter()
                .map(|m| GpuSwellMaterial {
                    density: m.solid_density_kg_per_m3 as f32,
                    q_max: m.q_max as f32,
                    diffusion: m.diffusion_m2_per_s as f32,
                    _pad: 0.0,
                })
                .collect();
            let params = uniform(gpu, "swell params", &GpuSwellParams::default());
            let materials = storage(gpu, "swell materials", &mats);
            let growth = zeroed(gpu, "growth", self.n as usize, 4);
            let b = &self.b;
            let rate = b
                .lists
                .entries
                .iter()
                .zip(&b.lists.chunk)
                .map(|(entries, chunk)| {
                    self.kernels.swell_rate.bind_at(
                        gpu,
                        &[
                            (0, &params),
                            (1, &b.pos_hi),
                            (2, &b.pos_lo),
                            (5, &b.info),
                            (6, &b.lists.offsets),
                            (7, entries),
                            (8, &b.walls),
                            (9, &materials),
                            (10, &b.dry),
                            (11, &growth),
                            (12, chunk),
                        ],
                    )
                })
                .collect();
            let apply = self.kernels.swell_apply.bind_at(
                gpu,
                &[
                    (0, &params),
                    (1, &b.pos_hi),
                    (3, &b.vel),
                    (4, &b.omega),
                    (11, &growth),
                ],
            );
            self.swelling = Some(SwellBuffers {
                params,
                rate,
                apply,
                layout: self.layout_changes,
            });
        }
        let sw = self.swelling.as_ref().expect("made above");
        let params = GpuSwellParams {
            front_z: step.front_z_m as f32,
            interval: step.interval_s as f32,
            water_density: step.water_density_kg_per_m3 as f32,
            n_particles: self.n,
            contact_point: match step.contact_point {
                crate::physics::geometry::ContactPoint::Radical => 0,
                crate::physics::geometry::ContactPoint::Midpoint => 1,
            },
            one: 1.0,
            _pad: [0; 2],
        };
        gpu.queue
            .write_buffer(&sw.params, 0, bytemuck::bytes_of(&params));
        let mut encoder = gpu
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("swell"),
            });
        for (c, bind) in sw.rate.iter().enumerate() {
            let (_, count) = self.layout.chunk(c as u32);
            self.kernels
                .swell_rate
                .dispatch(gpu, &mut encoder, bind, count)?;
        }
        self.kernels
            .swell_apply
            .dispatch(gpu, &mut encoder, &sw.apply, self.n)?;
        gpu.queue.submit([encoder.finish()]);
        self.rebuild(gpu)
    }

    /// Re-fits the cell grid to `pos` (the current positions); takes effect at the next
    /// rebuild. Particles outside the grid stay correct (clamped), only slower.
    pub fn refit_grid(&mut self, gpu: &Gpu, pos: &[DVec3]) {
        let grid = device_grid(pos, self.interaction_range_m, self.n as usize);
        if grid.n_cells > self.cell_capacity {
            let cells = grid.n_cells as usize;
            self.b.cell_start = zeroed(gpu, "cell start", cells + 1, 4);
            self.b.cursor = zeroed(gpu, "cursor", cells + 1, 4);
            self.b.cell_sums = zeroed(
                gpu,
                "cell block sums",
                groups(cells as u64, SCAN_BLOCK) as usize,
                4,
            );
            self.cell_capacity = grid.n_cells;
            self.binds = make_binds(gpu, &self.kernels, &self.b);
        }
        self.grid = grid;
        gpu.queue
            .write_buffer(&self.b.grid, 0, bytemuck::bytes_of(&grid));
        gpu.queue.write_buffer(
            &self.b.scan_cells,
            0,
            bytemuck::bytes_of(&GpuScanParams {
                len: grid.n_cells,
                base: 0,
                _pad: [0; 2],
            }),
        );
        for cp in &mut self.control_params {
            cp.groups_cells = stride_groups(grid.n_cells as u64 + 1);
            cp.blocks_cells = groups(grid.n_cells as u64, SCAN_BLOCK);
        }
        self.write_control_params(gpu);
        if self.control[0].halted == 0 {
            self.write_args(gpu);
        }
    }

    /// Rebuilds the neighbour list now with the GPU bin and neighbours stages (growing the
    /// buffers if needed), whatever the displacement.
    pub fn rebuild(&mut self, gpu: &Gpu) -> Result<()> {
        loop {
            self.control[0].rebuild = 1;
            self.control[0].halted = 0;
            self.control[0].event = 0;
            self.write_control(gpu);
            self.write_args(gpu);
            let mut encoder = gpu
                .device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                    label: Some("rebuild"),
                });
            self.encode_steps(&mut encoder, 1, true);
            gpu.queue.submit([encoder.finish()]);
            let c = self.read_control(gpu)?;
            if c.event == EVENT_OVERFLOW {
                self.grow_list(gpu, c.needed)?;
                continue;
            }
            self.control[0].rebuild = 0;
            self.write_control(gpu);
            self.write_args(gpu);
            return Ok(());
        }
    }

    /// One dispatch of the forces stage on the current list (no integration).
    pub fn forces(&self, gpu: &Gpu) -> Result<()> {
        let mut encoder = gpu
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("forces"),
            });
        self.dispatch_forces(gpu, &mut encoder)?;
        gpu.queue.submit([encoder.finish()]);
        Ok(())
    }

    /// Records the forces stage, once per chunk of the list.
    fn dispatch_forces(&self, gpu: &Gpu, encoder: &mut wgpu::CommandEncoder) -> Result<()> {
        for (c, bind) in self.binds.forces.iter().enumerate() {
            let (_, count) = self.layout.chunk(c as u32);
            self.kernels.forces.dispatch(gpu, encoder, bind, count)?;
        }
        Ok(())
    }

    /// `steps` bare steps (forces then integrate) on the current list, without rebuilds,
    /// reduction or control: valid while no particle moves more than half the skin.
    pub fn raw_steps(&self, gpu: &Gpu, steps: u64) -> Result<()> {
        let mut left = steps;
        while left > 0 {
            let k = left.min(1000);
            let mut encoder = gpu
                .device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                    label: Some("raw steps"),
                });
            for _ in 0..k {
                self.dispatch_forces(gpu, &mut encoder)?;
                self.kernels.integrate.dispatch(
                    gpu,
                    &mut encoder,
                    &self.binds.integrate,
                    self.n,
                )?;
            }
            gpu.queue.submit([encoder.finish()]);
            left -= k;
        }
        Ok(())
    }

    /// The reduce stage over the current wall reactions and positions, read back (tablet
    /// 0's totals).
    pub fn reduce(&self, gpu: &Gpu) -> Result<GpuReduction> {
        let mut encoder = gpu
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("reduce"),
            });
        {
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("reduce"),
                timestamp_writes: None,
            });
            self.kernels.reduce_partials.record(
                &mut pass,
                &self.binds.reduce_partials,
                self.reduce_groups,
            );
            self.kernels.reduce_final.record(
                &mut pass,
                &self.binds.reduce_final,
                self.tablets() as u32,
            );
        }
        gpu.queue.submit([encoder.finish()]);
        self.last_reduction(gpu)
    }

    /// The reduction of the last step, read back (tablet 0's totals).
    pub fn last_reduction(&self, gpu: &Gpu) -> Result<GpuReduction> {
        Ok(read_buffer::<GpuReduction>(gpu, &self.b.reduction)?[0])
    }

    /// The force balance of the last step, read back (tablet 0's).
    pub fn force_balance(&self, gpu: &Gpu) -> Result<ForceBalance> {
        let r = self.last_reduction(gpu)?;
        Ok(ForceBalance {
            net_n: r.net_force as f64,
            contact_n: r.contact_force as f64,
        })
    }

    /// Positions (hi + lo, in f64) and velocities read back.
    pub fn read_motion(&self, gpu: &Gpu) -> Result<(Vec<DVec3>, Vec<DVec3>)> {
        let n = self.n as usize;
        let hi: Vec<[f32; 4]> = read_buffer(gpu, &self.b.pos_hi)?;
        let lo: Vec<[f32; 4]> = read_buffer(gpu, &self.b.pos_lo)?;
        let vel: Vec<[f32; 4]> = read_buffer(gpu, &self.b.vel)?;
        let pos = (0..n).map(|i| ds_vec(&hi[i], &lo[i])).collect();
        Ok((pos, vel[..n].iter().map(dvec).collect()))
    }

    /// Reads forces, torques, histories and wall reactions back.
    pub fn read(&self, gpu: &Gpu) -> Result<GpuForceResult> {
        let n = self.n as usize;
        let force: Vec<[f32; 4]> = read_buffer(gpu, &self.b.force)?;
        let torque: Vec<[f32; 4]> = read_buffer(gpu, &self.b.torque)?;
        let wall_force: Vec<[f32; 4]> = read_buffer(gpu, &self.b.wall_force)?;
        let (_, entries) = self.read_csr(gpu)?;
        Ok(GpuForceResult {
            force: force[..n].iter().map(dvec).collect(),
            torque: torque[..n].iter().map(dvec).collect(),
            entries,
            wall_hist: read_buffer(gpu, &self.b.wall_hist)?,
            wall_force: wall_force[..NUM_WALLS * n].iter().map(dvec).collect(),
        })
    }

    /// The current neighbour list with its histories, read back.
    pub fn read_list(&self, gpu: &Gpu) -> Result<NeighbourList> {
        let n = self.n as usize;
        let (offsets, entries) = self.read_csr(gpu)?;
        let ref_hi: Vec<[f32; 4]> = read_buffer(gpu, &self.b.ref_hi)?;
        let ref_lo: Vec<[f32; 4]> = read_buffer(gpu, &self.b.ref_lo)?;
        Ok(NeighbourList {
            offsets,
            entries: entries
                .iter()
                .map(|e| NeighbourEntry {
                    partner: e.partner,
                    history: e.history(),
                })
                .collect(),
            ref_pos: (0..n).map(|i| ds_vec(&ref_hi[i], &ref_lo[i])).collect(),
            ref_radius: ref_hi[..n].iter().map(|r| r[3] as f64).collect(),
            builds: self.base_builds[0] + self.control[0].builds as u64,
        })
    }

    /// Copies the device state into `sim` (positions, velocities, list and histories,
    /// walls, the last step's wall totals, step count and time).
    pub fn download(&mut self, gpu: &Gpu, sim: &mut Simulation) -> Result<()> {
        self.download_tablets(gpu, std::slice::from_mut(sim))
    }

    /// Copies the device state of each tablet into its simulation (`sims[t]` for tablet
    /// t, as uploaded): particles, its part of the list (partners as its own indices),
    /// its walls and wall totals, step count and time.
    pub fn download_tablets(&mut self, gpu: &Gpu, sims: &mut [Simulation]) -> Result<()> {
        if sims.len() != self.tablets.len()
            || sims
                .iter()
                .zip(&self.tablets)
                .any(|(s, r)| s.particles.len() != r.count as usize)
        {
            return Err(Error::Run(format!(
                "download into {} simulations that do not match the {} uploaded tablets",
                sims.len(),
                self.tablets.len()
            )));
        }
        self.read_control(gpu)?;
        let hi: Vec<[f32; 4]> = read_buffer(gpu, &self.b.pos_hi)?;
        let lo: Vec<[f32; 4]> = read_buffer(gpu, &self.b.pos_lo)?;
        let vel: Vec<[f32; 4]> = read_buffer(gpu, &self.b.vel)?;
        let omega: Vec<[f32; 4]> = read_buffer(gpu, &self.b.omega)?;
        let dry: Vec<[f32; 2]> = read_buffer(gpu, &self.b.dry)?;
        let (offsets, entries) = self.read_csr(gpu)?;
        let ref_hi: Vec<[f32; 4]> = read_buffer(gpu, &self.b.ref_hi)?;
        let ref_lo: Vec<[f32; 4]> = read_buffer(gpu, &self.b.ref_lo)?;
        let wall_hist: Vec<GpuEntry> = read_buffer(gpu, &self.b.wall_hist)?;
        let walls: Vec<GpuWall> = read_buffer(gpu, &self.b.walls)?;
        let totals: Vec<GpuReduction> = read_buffer(gpu, &self.b.reduction)?;
        let steps = self.base_steps + self.control[0].step as u64;
        for (t, sim) in sims.iter_mut().enumerate() {
            let range = self.tablets[t];
            let o = range.first as usize;
            let m = range.count as usize;
            let p = &mut sim.particles;
            for i in 0..m {
                let g = o + i;
                p.pos[i] = ds_vec(&hi[g], &lo[g]);
                p.vel[i] = dvec(&vel[g]);
                p.omega[i] = dvec(&omega[g]);
                p.radius[i] = hi[g][3] as f64;
                p.mass[i] = vel[g][3] as f64;
                p.inertia[i] = omega[g][3] as f64;
                p.wetted[i] = dry[g][1] != 0.0;
            }
            let base = offsets[o];
            let end = offsets[o + m];
            sim.neighbours = NeighbourList {
                offsets: offsets[o..=o + m].iter().map(|k| k - base).collect(),
                entries: entries[base as usize..end as usize]
                    .iter()
                    .map(|e| NeighbourEntry {
                        partner: e.partner - o as u32,
                        history: e.history(),
                    })
                    .collect(),
                ref_pos: (o..o + m).map(|g| ds_vec(&ref_hi[g], &ref_lo[g])).collect(),
                ref_radius: ref_hi[o..o + m].iter().map(|r| r[3] as f64).collect(),
                builds: self.base_builds[t] + self.control[0].builds as u64,
            };
            for (i, h) in sim.wall_history.iter_mut().enumerate() {
                for (k, slot) in h.iter_mut().enumerate() {
                    *slot = wall_hist[NUM_WALLS * (o + i) + k].history();
                }
            }
            for (w, g) in sim.walls.iter_mut().zip(&walls[NUM_WALLS * t..]) {
                w.position_m = g.position as f64 + g.position_lo as f64;
                w.velocity_m_per_s = g.velocity as f64;
                w.enabled = g.enabled != 0;
            }
            let r = &totals[t];
            let mut wt = WallTotals::default();
            for k in 0..NUM_WALLS {
                wt.force[k] = dvec(&r.wall[k]);
                wt.contacts[k] = r.wall[k][3] as u32;
            }
            wt.die_radial_n = r.die_radial as f64;
            sim.wall_totals = wt;
            sim.steps = steps;
            sim.time_s = steps as f64 * self.dt_s;
        }
        let all: Vec<DVec3> = sims
            .iter()
            .flat_map(|s| s.particles.pos.iter().copied())
            .collect();
        self.refit_grid(gpu, &all);
        Ok(())
    }
}

/// Grid-stride workgroups for `count` invocations.
fn stride_groups(count: u64) -> u32 {
    groups(count, WG).min(MAX_STRIDE_GROUPS)
}

/// The most `GpuEntry`s one list buffer may hold: `binding_limit` bytes, within the
/// adapter's binding and buffer limits.
fn max_list_entries(gpu: &Gpu, binding_limit: u64) -> u64 {
    let bytes = binding_limit
        .min(gpu.limits.max_storage_buffer_binding_size)
        .min(gpu.limits.max_buffer_size);
    bytes / std::mem::size_of::<GpuEntry>() as u64
}

/// Sets the dispatch counts of the per-chunk stages for `layout`.
fn set_list_groups(cp: &mut GpuControlParams, layout: &ListLayout) {
    cp.blocks_chunk = groups(layout.chunk_len as u64, SCAN_BLOCK);
    cp.groups_commit = stride_groups(layout.capacity.max(layout.chunk_len + 1) as u64);
    cp.groups_chunk = groups(layout.chunk_len as u64, WG);
}

/// Control parameters for `layout.n` particles.
fn control_params(
    punch: Option<&PunchControl>,
    params: &crate::engine::state::SimParams,
    layout: &ListLayout,
    cells: u32,
) -> GpuControlParams {
    let n = layout.n;
    let mut cp = GpuControlParams {
        dt: params.dt_s as f32,
        half_skin: (0.5 * params.skin_m) as f32,
        floor_fraction: SPEED_FLOOR_FRACTION as f32,
        groups_n: groups(n as u64, WG),
        groups_cells: stride_groups(cells as u64 + 1),
        blocks_cells: groups(cells as u64, SCAN_BLOCK),
        area: 1.0,
        ..Default::default()
    };
    set_list_groups(&mut cp, layout);
    if let Some(p) = punch {
        cp.punch = 1;
        cp.area = p.area_m2 as f32;
        cp.target_pa = p.target_pa as f32;
        cp.stroke_end = p.stroke_end_m as f32;
        cp.mean_speed = p.profile.mean_speed_m_per_s as f32;
        cp.stroke_time = p.profile.stroke_time_s as f32;
        cp.profile = match p.profile.kind {
            SpeedProfile::Constant => 0,
            SpeedProfile::Sinusoidal => 1,
        };
    }
    cp
}

/// A device grid over the bounding box of `pos` with one cell of margin on every side.
fn device_grid(pos: &[DVec3], range_m: f64, n: usize) -> GpuGrid {
    let (lo, hi) = pos.iter().fold(
        (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)),
        |(lo, hi), p| (lo.min(*p), hi.max(*p)),
    );
    let min_cell = range_m * CELL_GUARD;
    let (cell, dims) = grid_shape(
        (hi - lo).max(DVec3::ZERO) + DVec3::splat(2.0 * min_cell),
        min_cell,
        MAX_CELLS_PER_PARTICLE * n as f64,
    );
    let origin = lo - DVec3::splat(cell);
    GpuGrid {
        origin: origin.as_vec3().to_array(),
        cell: cell as f32,
        dims: [dims[0] as u32, dims[1] as u32, dims[2] as u32],
        n_cells: (dims[0] * dims[1] * dims[2]) as u32,
    }
}

fn make_binds(gpu: &Gpu, k: &Kernels, b: &Buffers) -> Binds {
    let scan = |params: &wgpu::Buffer, data: &wgpu::Buffer, sums: &wgpu::Buffer| {
        let at = [(0, params), (1, data), (2, sums)];
        [
            k.scan_blocks.bind_at(gpu, &at),
            k.scan_sums.bind_at(gpu, &at),
            k.scan_add.bind_at(gpu, &at),
        ]
    };
    let l = &b.lists;
    // Per chunk: its ListChunk, entries and new entries.
    let chunks: Vec<_> = l
        .chunk
        .iter()
        .zip(&l.entries)
        .zip(&l.new_entries)
        .map(|((chunk, entries), new_entries)| (chunk, entries, new_entries))
        .collect();
    let search = |chunk, new_entries| {
        vec![
            (0, &b.params),
            (1, &b.grid),
            (2, &b.list),
            (3, &b.pos_hi),
            (4, &b.pos_lo),
            (5, &b.cell_start),
            (6, &b.sorted),
            (9, &l.new_offsets),
            (10, new_entries),
            (15, &b.info),
            (16, chunk),
        ]
    };
    Binds {
        neighbours_count: chunks
            .iter()
            .map(|&(chunk, _, new)| k.neighbours_count.bind_at(gpu, &search(chunk, new)))
            .collect(),
        neighbours_fill: chunks
            .iter()
            .map(|&(chunk, entries, new)| {
                let mut at = search(chunk, new);
                at.extend([(7, &l.offsets), (8, entries)]);
                k.neighbours_fill.bind_at(gpu, &at)
            })
            .collect(),
        neighbours_commit: chunks
            .iter()
            .map(|&(chunk, entries, new)| {
                k.neighbours_commit.bind_at(
                    gpu,
                    &[
                        (3, &b.pos_hi),
                        (4, &b.pos_lo),
                        (7, &l.offsets),
                        (8, entries),
                        (9, &l.new_offsets),
                        (10, new),
                        (11, &b.ctrl),
                        (13, &b.ref_hi),
                        (14, &b.ref_lo),
                        (16, chunk),
                    ],
                )
            })
            .collect(),
        forces: chunks
            .iter()
            .map(|&(chunk, entries, _)| {
                k.forces.bind(
                    gpu,
                    &[
                        &b.params,
                        &b.pos_hi,
                        &b.pos_lo,
                        &b.vel,
                        &b.omega,
                        &b.info,
                        &l.offsets,
                        entries,
                        &b.wall_hist,
                        &b.pairs,
                        &b.wall_pairs,
                        &b.walls,
                        &b.force,
                        &b.torque,
                        &b.wall_force,
                        chunk,
                    ],
                )
            })
            .collect(),
        scan_n: l
            .scan
            .iter()
            .map(|params| scan(params, &l.new_offsets, &l.sums))
            .collect(),
        bin_clear: k
            .bin_clear
            .bind_at(gpu, &[(1, &b.grid), (3, &b.cell_start), (5, &b.cursor)]),
        bin_count: k.bin_count.bind_at(
            gpu,
            &[
                (0, &b.params),
                (1, &b.grid),
                (2, &b.pos_hi),
                (3, &b.cell_start),
                (4, &b.cell_of),
            ],
        ),
        bin_scatter: k.bin_scatter.bind_at(
            gpu,
            &[
                (0, &b.params),
                (3, &b.cell_start),
                (4, &b.cell_of),
                (5, &b.cursor),
                (6, &b.sorted),
            ],
        ),
        scan_cells: scan(&b.scan_cells, &b.cell_start, &b.cell_sums),
        neighbours_check: k.neighbours_check.bind_at(
            gpu,
            &[
                (0, &b.params),
                (2, &b.list),
                (9, &l.new_offsets),
                (11, &b.ctrl),
                (12, &b.args),
            ],
        ),
        integrate: k.integrate.bind(
            gpu,
            &[
                &b.params, &b.pos_hi, &b.pos_lo, &b.vel, &b.omega, &b.force, &b.torque, &b.walls,
            ],
        ),
        reduce_partials: k.reduce_partials.bind_at(
            gpu,
            &[
                (0, &b.params),
                (1, &b.wall_force),
                (2, &b.pos_hi),
                (3, &b.pos_lo),
                (4, &b.ref_hi),
                (5, &b.ref_lo),
                (6, &b.partials),
                (8, &b.tablets),
                (9, &b.force),
            ],
        ),
        reduce_final: k
            .reduce_final
            .bind_at(gpu, &[(6, &b.partials), (7, &b.reduction), (8, &b.tablets)]),
        control: k.control.bind(
            gpu,
            &[&b.control_params, &b.ctrl, &b.reduction, &b.walls, &b.args],
        ),
    }
}
