//! The GPU engine: every stage of SPEC §11 on the device, with the state in device buffers.
//! A step is a fixed sequence of dispatches; the control stage (shaders/control.wgsl) writes
//! the indirect arguments of the next step, so rebuild steps run the bin and neighbours
//! passes and other steps skip them, and an event of the compaction protocol (or a full
//! neighbour list) halts the device until the host resumes it. The host reads back only
//! the 48-byte control state after each submission and the full state at output times.
//! The neighbour list is split into chunks where one binding cannot hold it
//! ([`super::chunks`]); the stages that touch it run once per chunk.
//!
//! The host side by concern: this file holds [`GpuSimulation`] and its upload; `buffers`
//! the device buffers, `binds` the kernels and bind groups, `dispatch` a step's dispatches
//! in the order of [`crate::engine::stages::STEP`] with their submission, profile and the
//! control stage's state, `list` the neighbour list's growth and the grid, `swell` the swell
//! stage's driver, `single` the stages run alone for the parity tests, `state` the
//! read-backs.

mod binds;
mod buffers;
mod dispatch;
mod list;
mod single;
mod state;
mod swell;

use binds::*;
use buffers::*;
use dispatch::*;
use list::*;
pub use state::{round_to_gpu_state, split_ds, split_radius, GpuForceResult};
use swell::*;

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
    /// Steps of the next submission: at most [`STEPS_PER_SUBMISSION`], fewer where a
    /// submission takes longer than [`SUBMISSION_TARGET_S`] (a stop is checked between two).
    submission_steps: u64,
}

/// Wall time a submission should take at most: a stop request (a signal) waits for the
/// running submission, and must be honoured within a second.
pub const SUBMISSION_TARGET_S: f64 = 0.25;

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
        let mut dry: Vec<[f32; 4]> = Vec::with_capacity(n);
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
                let (r_hi, r_lo) = split_radius(p.radius[i]);
                hi.push(h.extend(r_hi));
                lo.push(l.extend(r_lo));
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
                // The dry mass and inertia that give this particle's m and I at its radius
                // (m ∝ r³, I ∝ r⁵ under swelling).
                let x = p.radius_dry[i] / p.radius[i];
                dry.push([
                    p.radius_dry[i] as f32,
                    p.wetted[i] as u32 as f32,
                    (p.mass[i] * x.powi(3)) as f32,
                    (p.inertia[i] * x.powi(5)) as f32,
                ]);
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
            submission_steps: STEPS_PER_SUBMISSION,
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
}
