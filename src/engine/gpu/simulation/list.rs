//! The neighbour list and the cell grid on the device: growth, relayout into chunks,
//! grid refits and the rebuild passes alone.

use super::*;

impl GpuSimulation {
    /// Grows the list buffers after a rebuild whose longest chunk list needed `needed`
    /// entries: room for that density with headroom, in more and shorter chunks where one
    /// binding cannot hold it, keeping the current list (the next rebuild carries its
    /// histories over).
    pub(super) fn grow_list(&mut self, gpu: &Gpu, needed: u32) -> Result<()> {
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
    pub(super) fn read_csr(&self, gpu: &Gpu) -> Result<(Vec<u32>, Vec<GpuEntry>)> {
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
    pub(super) fn set_layout(
        &mut self,
        gpu: &Gpu,
        layout: ListLayout,
        offsets: &[u32],
        entries: &[GpuEntry],
    ) {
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
}

/// A device grid over the bounding box of `pos` with one cell of margin on every side.
pub(super) fn device_grid(pos: &[DVec3], range_m: f64, n: usize) -> GpuGrid {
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
