//! The compiled kernels (one per entry point) and the bind groups of every dispatch.

use super::*;

/// Compiled kernels, one per entry point.
pub(super) struct Kernels {
    pub(super) bin_clear: Kernel,
    pub(super) bin_count: Kernel,
    pub(super) bin_scatter: Kernel,
    pub(super) scan_blocks: Kernel,
    pub(super) scan_sums: Kernel,
    pub(super) scan_add: Kernel,
    pub(super) neighbours_count: Kernel,
    pub(super) neighbours_check: Kernel,
    pub(super) neighbours_fill: Kernel,
    pub(super) neighbours_commit: Kernel,
    pub(super) forces: Kernel,
    pub(super) integrate: Kernel,
    pub(super) reduce_partials: Kernel,
    pub(super) reduce_final: Kernel,
    pub(super) control: Kernel,
    pub(super) swell_rate: Kernel,
    pub(super) swell_apply: Kernel,
}

impl Kernels {
    pub(super) fn new(gpu: &Gpu) -> Result<Kernels> {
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

/// Bind groups of every dispatch (an automatic pipeline layout fits only its own pipeline).
pub(super) struct Binds {
    pub(super) bin_clear: wgpu::BindGroup,
    pub(super) bin_count: wgpu::BindGroup,
    pub(super) bin_scatter: wgpu::BindGroup,
    /// scan_blocks, scan_sums, scan_add over the cell counts.
    pub(super) scan_cells: [wgpu::BindGroup; 3],
    /// The same over each chunk's list lengths.
    pub(super) scan_n: Vec<[wgpu::BindGroup; 3]>,
    /// Per chunk of the list, like every bind group that names its entries.
    pub(super) neighbours_count: Vec<wgpu::BindGroup>,
    pub(super) neighbours_check: wgpu::BindGroup,
    pub(super) neighbours_fill: Vec<wgpu::BindGroup>,
    pub(super) neighbours_commit: Vec<wgpu::BindGroup>,
    pub(super) forces: Vec<wgpu::BindGroup>,
    pub(super) integrate: wgpu::BindGroup,
    pub(super) reduce_partials: wgpu::BindGroup,
    pub(super) reduce_final: wgpu::BindGroup,
    pub(super) control: wgpu::BindGroup,
}

pub(super) fn make_binds(gpu: &Gpu, k: &Kernels, b: &Buffers) -> Binds {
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
                (10, &b.vel),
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
