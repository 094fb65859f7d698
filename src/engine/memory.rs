//! Memory a run needs, estimated before anything is allocated, so that a run too large for
//! the machine is refused with one clear line instead of failing deep inside an allocation.
//!
//! The estimate counts the arrays that grow with the particle count N, from the layouts in
//! [`crate::engine::state`] (CPU) and the buffers that `GpuSimulation::upload_batch` creates
//! (GPU), with [`NEIGHBOURS_PER_PARTICLE`] list entries per particle. Sizes are taken with
//! `size_of` of the real types, so the estimate follows a change of layout. Fixed costs
//! (the pair table, shaders, walls, a few uniforms) are a few kB and left out.

use std::mem::size_of;

use glam::{DVec3, Vec4};

use crate::engine::gpu::layout::{GpuEntry, GpuReduction};
use crate::engine::sizing::{
    self, CPU_CELLS_PER_PARTICLE, GPU_CELLS_PER_PARTICLE, GPU_LIST_GROWTH,
    GPU_MIN_ENTRIES_PER_PARTICLE, MIN_CELLS,
};
use crate::engine::state::{NeighbourEntry, NUM_WALLS};
use crate::error::{Error, Result};
use crate::physics::contact::ContactHistory;

/// Neighbour-list entries per particle (both directions stored) assumed by the estimate:
/// 13.4 were measured in a 10,000-sphere PH101 tablet at 100 MPa (docs/performance.md),
/// rounded up for denser tablets.
pub const NEIGHBOURS_PER_PARTICLE: u64 = 16;

/// Particles per workgroup of the GPU's per-particle kernels, one reduction partial each.
const GPU_WORKGROUP: u64 = sizing::GPU_WORKGROUP as u64;

/// Bytes of one engine's state for a run of N particles, by part.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MemoryEstimate {
    /// Particles.
    pub n_particles: u64,
    /// Per-particle arrays: position, velocity, spin, radii, mass, material, flags.
    pub particles: u64,
    /// The CSR neighbour list: offsets, entries with their contact histories, and the
    /// reference positions of the rebuild criterion.
    pub neighbours: u64,
    /// Particle–wall contact histories.
    pub wall_histories: u64,
    /// Forces, torques and per-wall forces of a step, and the reduction's partials.
    pub forces: u64,
    /// The cell grid: cell starts, the sorted order and each particle's cell.
    pub cell_grid: u64,
    /// What exists only while the list is rebuilt (CPU: the per-particle lists and the new
    /// list beside the old; GPU: one grown entries buffer above the current pair, which
    /// bounds the grown pair that replaces them).
    pub rebuild_peak: u64,
}

impl MemoryEstimate {
    /// Largest total while the run lasts (bytes).
    pub fn total(&self) -> u64 {
        self.particles
            + self.neighbours
            + self.wall_histories
            + self.forces
            + self.cell_grid
            + self.rebuild_peak
    }
}

fn bytes<T>() -> u64 {
    size_of::<T>() as u64
}

/// Estimated bytes of the CPU engine (`engine::Simulation`) for `n_particles`.
///
/// Per particle: id (u32), position, velocity and spin (3 × DVec3), radius, dry radius,
/// mass and inertia (4 × f64), material (u32) and wetted (bool); the list's offset (u32),
/// reference position and radius, and [`NEIGHBOURS_PER_PARTICLE`] entries of
/// `NeighbourEntry` (partner and `ContactHistory`) with the pair plan's index of each
/// (u32) and its offset (u32); three wall histories; force, torque and three wall forces
/// (5 × DVec3) and the summed contact force (f64), the forces stage's packed copy of the
/// kinematics (`Kinematics`) and one `PairResult` a pair (half the entries); the grid's
/// start (u32, up to 8 cells per particle, twice while the counting sort runs), sorted
/// index and cell (2 × u32). A rebuild holds the old list, the per-particle lists (a `Vec`
/// header each) and the new list, and the new reference positions and radii, at once (the
/// pair plan is made after the per-particle lists are freed, from 12 B an entry: less).
pub fn cpu_estimate(n_particles: usize) -> MemoryEstimate {
    cpu_estimate_with(n_particles, NEIGHBOURS_PER_PARTICLE as f64)
}

/// [`cpu_estimate`] with `entries_per_particle` list entries a particle (a measured
/// tablet's, to check the estimate against what a run allocates).
pub fn cpu_estimate_with(n_particles: usize, entries_per_particle: f64) -> MemoryEstimate {
    let n = n_particles as u64;
    let entries = (entries_per_particle * n as f64).ceil() as u64;
    let entry = bytes::<NeighbourEntry>();
    let reference = bytes::<DVec3>() + bytes::<f64>();
    let cells = (CPU_CELLS_PER_PARTICLE * n).max(MIN_CELLS) + 1;
    MemoryEstimate {
        n_particles: n,
        particles: n
            * (bytes::<u32>()
                + 3 * bytes::<DVec3>()
                + 4 * bytes::<f64>()
                + bytes::<u32>()
                + bytes::<bool>()),
        neighbours: 2 * (n + 1) * bytes::<u32>()
            + entries * (entry + bytes::<u32>())
            + n * reference,
        wall_histories: n * NUM_WALLS as u64 * bytes::<ContactHistory>(),
        forces: n
            * ((2 + NUM_WALLS as u64) * bytes::<DVec3>()
                + bytes::<f64>()
                + bytes::<crate::engine::state::Kinematics>())
            + entries.div_ceil(2) * bytes::<crate::engine::state::PairResult>(),
        // Cell starts and the scatter's cursor copy of them; sorted order and cell of each.
        cell_grid: 2 * cells * bytes::<u32>() + 2 * n * bytes::<u32>(),
        rebuild_peak: 2 * entries * entry + n * bytes::<Vec<NeighbourEntry>>() + n * reference,
    }
}

/// Estimated bytes of GPU memory of the GPU engine (`GpuSimulation`) for `n_particles`.
///
/// Per particle: double-single positions (hi, lo), velocity with mass, spin with inertia
/// (4 × `vec4<f32>`), info (2 × u32), dry radius, wetted, dry mass and inertia (4 × f32); reference positions
/// (2 × vec4), the current and the new offsets (2 × u32) and two entry buffers (current
/// and new) of [`NEIGHBOURS_PER_PARTICLE`] × 1.25 `GpuEntry` each; three wall entries;
/// force, torque and three wall forces (5 × vec4); the cell starts and cursor (2 × u32 on
/// up to 4 cells per particle), cell and sorted index (2 × u32); one reduction partial per
/// 64 particles. Growing the list reads it back and frees the old entry buffers before it
/// makes the grown pair (1.25 × each), so the peak, 2.5 × one buffer, stays under the
/// current pair plus one grown buffer that the estimate counts.
/// The host keeps its own copy of the state as well: check the CPU side with
/// [`cpu_estimate`] too.
pub fn gpu_estimate(n_particles: usize) -> MemoryEstimate {
    gpu_estimate_with(n_particles, NEIGHBOURS_PER_PARTICLE as f64)
}

/// [`gpu_estimate`] with `entries_per_particle` list entries a particle.
pub fn gpu_estimate_with(n_particles: usize, entries_per_particle: f64) -> MemoryEstimate {
    let n = n_particles as u64;
    let capacity = (entries_per_particle * n as f64 * GPU_LIST_GROWTH)
        .max((GPU_MIN_ENTRIES_PER_PARTICLE * n) as f64) as u64;
    let entry = bytes::<GpuEntry>();
    let vec4 = bytes::<Vec4>();
    let cells = (GPU_CELLS_PER_PARTICLE * n).max(MIN_CELLS) + 1;
    MemoryEstimate {
        n_particles: n,
        particles: n * (4 * vec4 + 2 * bytes::<u32>() + 4 * bytes::<f32>()),
        neighbours: n * 2 * vec4 + 2 * (n + 1) * bytes::<u32>() + 2 * capacity * entry,
        wall_histories: n * NUM_WALLS as u64 * entry,
        forces: n * (2 + NUM_WALLS as u64) * vec4
            + n.div_ceil(GPU_WORKGROUP).max(1) * bytes::<GpuReduction>(),
        cell_grid: 2 * cells * bytes::<u32>() + 2 * n * bytes::<u32>(),
        rebuild_peak: ((capacity as f64 * GPU_LIST_GROWTH) as u64) * entry,
    }
}

const GIB: f64 = (1u64 << 30) as f64;
/// Bytes in a MiB, for messages.
pub const MIB: f64 = (1u64 << 20) as f64;

/// Bytes of the GPU neighbour list the estimate assumes for `n_particles`
/// ([`NEIGHBOURS_PER_PARTICLE`] `GpuEntry`s a particle). The engine splits it into chunks
/// where one storage binding cannot hold it (`engine::gpu::chunks`).
pub fn gpu_list_bytes(n_particles: u64) -> u64 {
    n_particles
        .saturating_mul(NEIGHBOURS_PER_PARTICLE)
        .saturating_mul(bytes::<GpuEntry>())
}

/// Chunks the GPU list of `n_particles` takes at its usual capacity ([`gpu_list_bytes`]
/// with the growth room) under a binding limit of `max_binding_bytes`.
pub fn gpu_list_chunks(n_particles: u64, max_binding_bytes: u64) -> u64 {
    let usual = (gpu_list_bytes(n_particles) as f64 * GPU_LIST_GROWTH) as u64;
    usual.div_ceil(max_binding_bytes.max(1)).max(1)
}

/// Bytes of the largest GPU buffer that is not split, for `n_particles`: the particle–wall
/// contact histories (three `GpuEntry`s a particle). It must fit one storage binding.
pub fn gpu_unsplit_bytes(n_particles: u64) -> u64 {
    n_particles
        .saturating_mul(NUM_WALLS as u64)
        .saturating_mul(bytes::<GpuEntry>())
}

/// What a GPU offers the estimate: its name and its largest storage binding (bytes).
#[derive(Debug, Clone, Copy)]
pub struct GpuLimits<'a> {
    pub name: &'a str,
    pub max_binding_bytes: u64,
}

/// The estimate of a run of `n_particles` in words, as `run` prints it before allocating:
/// bytes per particle and per neighbour-list entry (a contact or near pair), the total
/// against the host's available memory and, on a GPU, the neighbour list
/// ([`gpu_list_bytes`], and at its usual capacity) with the chunks it takes under the
/// adapter's largest storage binding, and the largest buffer that is not split
/// ([`gpu_unsplit_bytes`]) against that binding.
pub fn describe(n_particles: usize, host_available: Option<u64>, gpu: Option<GpuLimits>) -> String {
    let cpu = cpu_estimate(n_particles);
    let per = |e: &MemoryEstimate| e.total() as f64 / n_particles.max(1) as f64;
    let mut line = format!(
        "memory estimate for {n_particles} particles ({NEIGHBOURS_PER_PARTICLE} list entries \
         each): host {:.1} MiB ({:.0} B/particle, {} B/list entry)",
        cpu.total() as f64 / MIB,
        per(&cpu),
        bytes::<NeighbourEntry>(),
    );
    if let Some(available) = host_available {
        line += &format!(" of {:.1} GiB available", available as f64 / GIB);
    }
    if let Some(g) = gpu {
        let e = gpu_estimate(n_particles);
        // The list and its entry buffer at its usual capacity (the list × the growth
        // factor), split into chunks of at most one binding; the wall histories, which
        // must fit one binding (`run` refuses the tablet otherwise).
        let n = n_particles as u64;
        let list = gpu_list_bytes(n);
        let usual = (list as f64 * GPU_LIST_GROWTH) as u64;
        let chunks = gpu_list_chunks(n, g.max_binding_bytes);
        line += &format!(
            "; {} {:.1} MiB ({:.0} B/particle, {} B/list entry), neighbour list {:.1} MiB, \
             {:.1} MiB with its growth room, in {chunks} chunk{} under the {:.1} MiB \
             storage-binding limit; wall histories (the largest buffer not split) {:.1} MiB",
            g.name,
            e.total() as f64 / MIB,
            per(&e),
            bytes::<GpuEntry>(),
            list as f64 / MIB,
            usual as f64 / MIB,
            if chunks == 1 { "" } else { "s" },
            g.max_binding_bytes as f64 / MIB,
            gpu_unsplit_bytes(n) as f64 / MIB,
        );
    }
    line
}

/// Refuses a run of `n_particles` that would not fit in `available_bytes`.
///
/// `what` names the memory, as the message shows it: a name that contains "GPU" (`"GPU"`,
/// `"the GPU (NVIDIA H100)"`) is checked against [`gpu_estimate`], any other (`"CPU"`)
/// against [`cpu_estimate`]. The error says how much the run needs, how much there is and
/// how many particles would fit.
pub fn check_fits(n_particles: usize, available_bytes: u64, what: &str) -> Result<()> {
    let (estimate, engine): (fn(usize) -> MemoryEstimate, &str) = if what.contains("GPU") {
        (gpu_estimate, "GPU")
    } else {
        (cpu_estimate, "CPU")
    };
    let needed = estimate(n_particles).total();
    if needed <= available_bytes {
        return Ok(());
    }
    // The most particles that fit: the estimate grows with N, so bisect.
    let (mut fits, mut over) = (0usize, n_particles);
    while over - fits > 1 {
        let mid = fits + (over - fits) / 2;
        if estimate(mid).total() <= available_bytes {
            fits = mid;
        } else {
            over = mid;
        }
    }
    Err(Error::Run(format!(
        "the {engine} engine needs about {:.1} GiB for {n_particles} particles, the {what} has \
         {:.1} GiB available: use at most about {fits} particles",
        needed as f64 / GIB,
        available_bytes as f64 / GIB,
    )))
}

/// Memory the system can give a new allocation without swapping (bytes): `MemAvailable`
/// of /proc/meminfo on Linux; `None` elsewhere or where it cannot be read.
pub fn available_system_memory() -> Option<u64> {
    if cfg!(target_os = "linux") {
        parse_meminfo(&std::fs::read_to_string("/proc/meminfo").ok()?)
    } else {
        None
    }
}

/// `MemAvailable` (bytes) from the text of /proc/meminfo (`MemAvailable:  123456 kB`).
pub fn parse_meminfo(text: &str) -> Option<u64> {
    let line = text.lines().find_map(|l| l.strip_prefix("MemAvailable:"))?;
    let mut parts = line.split_whitespace();
    let value: u64 = parts.next()?.parse().ok()?;
    let scale = match parts.next() {
        Some("kB") => 1024,
        None => 1,
        Some(_) => return None,
    };
    value.checked_mul(scale)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_estimate_matches_a_hand_count() {
        // 1000 particles, 16 entries each.
        // Particles: 4 + 3·24 + 4·8 + 4 + 1 = 113 B.
        // Entry: partner 4 + history (3·8 + 24 + 1 → 56, align 8) = 60 → 64 B.
        // List: offsets 1001·4, entries 16 000·64, reference 1000·(24 + 8); pair plan
        // 1001·4 offsets and 16 000·4 pair indices.
        // Walls: 3·56 B. Forces: 5·24 + 8 B, kinematics 3·24 + 8 + 2·4 = 88 B, and 8000
        // pair results of 3·24 + 8 + 56 = 136 B.
        // Grid: cells 8001 (+ cursor), 2·8001·4 + 2·1000·4.
        // Rebuild: 2·16 000·64 + 1000·24 (Vec headers) + 1000·32.
        let e = cpu_estimate(1000);
        assert_eq!(e.particles, 113_000);
        assert_eq!(e.neighbours, 4004 + 1_024_000 + 32_000 + 4004 + 64_000);
        assert_eq!(e.wall_histories, 168_000);
        assert_eq!(e.forces, 216_000 + 1_088_000);
        assert_eq!(e.cell_grid, 64_008 + 8000);
        assert_eq!(e.rebuild_peak, 2_048_000 + 24_000 + 32_000);
        assert_eq!(
            e.total(),
            113_000 + 1_128_008 + 168_000 + 1_304_000 + 72_008 + 2_104_000
        );
        // The grid's 64-cell floor at a few particles.
        assert_eq!(cpu_estimate(2).cell_grid, 2 * 65 * 4 + 2 * 2 * 4);
    }

    #[test]
    fn gpu_estimate_matches_a_hand_count() {
        // 1000 particles: capacity 16 000·1.25 = 20 000 entries of 44 B (the tangential
        // spring double-single), two buffers. Particles: 4·16 + 8 + 16 = 88 B. Reference
        // 2·16, offsets 2·1001·4. Walls 3·44. Forces 5·16 + 16 partials of 80 B. Grid
        // 2·4001·4 + 2·1000·4. Growth: a 25 000-entry buffer beside the current two.
        let e = gpu_estimate(1000);
        assert_eq!(e.particles, 88_000);
        assert_eq!(e.neighbours, 32_000 + 8008 + 1_760_000);
        assert_eq!(e.wall_histories, 132_000);
        assert_eq!(e.forces, 80_000 + 16 * 80);
        assert_eq!(e.cell_grid, 32_008 + 8000);
        assert_eq!(e.rebuild_peak, 1_100_000);
    }

    #[test]
    fn a_hundred_million_particles_need_over_400_gib_on_the_cpu() {
        // 4889 B a particle: far more than a workstation has; a million fit in 5 GiB.
        let gib = cpu_estimate(100_000_000).total() as f64 / GIB;
        assert!((400.0..500.0).contains(&gib), "{gib}");
        assert!(cpu_estimate(1_000_000).total() < 5 << 30);
    }

    #[test]
    fn check_fits_says_what_is_needed_and_what_is_there() {
        check_fits(1000, 1 << 30, "CPU").unwrap();
        check_fits(1000, 1 << 30, "GPU").unwrap();
        let e = check_fits(100_000_000, 16 << 30, "CPU")
            .unwrap_err()
            .to_string();
        assert!(e.contains("the CPU engine needs about"), "{e}");
        assert!(e.contains("GiB for 100000000 particles"), "{e}");
        assert!(e.contains("the CPU has 16.0 GiB available"), "{e}");
        let fits: u64 = e.rsplit("at most about ").next().unwrap()[..]
            .split(' ')
            .next()
            .unwrap()
            .parse()
            .unwrap();
        assert!(cpu_estimate(fits as usize).total() <= 16 << 30, "{e}");
        assert!(cpu_estimate(fits as usize + 1).total() > 16 << 30, "{e}");
        let e = check_fits(100_000_000, 80 << 30, "the GPU (NVIDIA H100)")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("the GPU engine needs about")
                && e.contains("the GPU (NVIDIA H100) has 80.0 GiB"),
            "{e}"
        );
        assert!(!e.contains('\n'));
    }

    #[test]
    fn the_printed_estimate_gives_the_sizes_per_particle_and_per_entry() {
        let text = describe(
            1000,
            Some(16 << 30),
            Some(GpuLimits {
                name: "the GPU (llvmpipe)",
                max_binding_bytes: 128 << 20,
            }),
        );
        let cpu = cpu_estimate(1000).total();
        let gpu = gpu_estimate(1000).total();
        for want in [
            "memory estimate for 1000 particles (16 list entries each)".to_string(),
            format!(
                "host {:.1} MiB ({:.0} B/particle, 64 B/list entry)",
                cpu as f64 / MIB,
                cpu as f64 / 1000.0
            ),
            "of 16.0 GiB available".to_string(),
            format!(
                "the GPU (llvmpipe) {:.1} MiB ({:.0} B/particle, 44 B/list entry)",
                gpu as f64 / MIB,
                gpu as f64 / 1000.0
            ),
            // 16 · 1000 entries of 44 B, and × 1.25; 3 · 1000 wall histories of 44 B.
            format!(
                "neighbour list {:.1} MiB, {:.1} MiB with its growth room, in 1 chunk under \
                 the 128.0 MiB storage-binding limit; wall histories (the largest buffer not \
                 split) {:.1} MiB",
                16_000.0 * 44.0 / MIB,
                20_000.0 * 44.0 / MIB,
                3_000.0 * 44.0 / MIB
            ),
        ] {
            assert!(text.contains(&want), "{want:?} in {text}");
        }
        assert!(!describe(10, None, None).contains("GPU"));
        // The full-size PH101 ε0 = 15% tablet on lavapipe: 420.9 MiB of list in four chunks.
        let full = describe(
            501_484,
            None,
            Some(GpuLimits {
                name: "lavapipe",
                max_binding_bytes: 128 << 20,
            }),
        );
        assert!(
            full.contains("420.9 MiB with its growth room, in 4 chunks under the 128.0 MiB"),
            "{full}"
        );
        assert_eq!(gpu_list_chunks(1000, 128 << 20), 1);
        assert_eq!(gpu_list_chunks(1000, 20_000 * 44), 1);
        assert_eq!(gpu_list_chunks(1000, 20_000 * 44 - 1), 2);
        assert_eq!(gpu_unsplit_bytes(1000), 132_000);
    }

    #[test]
    fn meminfo_gives_mem_available_in_bytes() {
        let text = "MemTotal:       24582380 kB\nMemFree:         1234 kB\n\
                    MemAvailable:   12345678 kB\nBuffers: 1 kB\n";
        assert_eq!(parse_meminfo(text), Some(12_345_678 * 1024));
        assert_eq!(parse_meminfo("MemTotal: 1 kB\n"), None);
        assert_eq!(parse_meminfo("MemAvailable: x kB\n"), None);
        if cfg!(target_os = "linux") {
            assert!(available_system_memory().is_some_and(|b| b > 0));
        }
    }
}
