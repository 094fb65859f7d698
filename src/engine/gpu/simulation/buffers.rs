//! The device buffers: the state's, the neighbour list's (made together for one
//! [`ListLayout`]), and the helpers that make and size them.

use super::*;

/// Device buffers. Those whose size depends on the list capacity or the cell count are
/// replaced when these grow (and the bind groups rebuilt).
pub(super) struct Buffers {
    pub(super) params: wgpu::Buffer,
    pub(super) grid: wgpu::Buffer,
    pub(super) list: wgpu::Buffer,
    pub(super) control_params: wgpu::Buffer,
    pub(super) scan_cells: wgpu::Buffer,
    pub(super) pos_hi: wgpu::Buffer,
    pub(super) pos_lo: wgpu::Buffer,
    pub(super) vel: wgpu::Buffer,
    pub(super) omega: wgpu::Buffer,
    pub(super) info: wgpu::Buffer,
    pub(super) ref_hi: wgpu::Buffer,
    pub(super) ref_lo: wgpu::Buffer,
    pub(super) lists: ListBuffers,
    pub(super) cell_start: wgpu::Buffer,
    pub(super) cursor: wgpu::Buffer,
    pub(super) cell_of: wgpu::Buffer,
    pub(super) sorted: wgpu::Buffer,
    pub(super) cell_sums: wgpu::Buffer,
    pub(super) wall_hist: wgpu::Buffer,
    pub(super) pairs: wgpu::Buffer,
    pub(super) wall_pairs: wgpu::Buffer,
    pub(super) walls: wgpu::Buffer,
    pub(super) force: wgpu::Buffer,
    pub(super) torque: wgpu::Buffer,
    pub(super) wall_force: wgpu::Buffer,
    pub(super) partials: wgpu::Buffer,
    pub(super) reduction: wgpu::Buffer,
    pub(super) ctrl: wgpu::Buffer,
    pub(super) tablets: wgpu::Buffer,
    pub(super) args: wgpu::Buffer,
    pub(super) dry: wgpu::Buffer,
}

/// The neighbour list's buffers, made together for one [`ListLayout`] and replaced together
/// when it changes.
pub(super) struct ListBuffers {
    /// Chunk-local CSR offsets of every slot: the current list and the one being rebuilt.
    pub(super) offsets: wgpu::Buffer,
    pub(super) new_offsets: wgpu::Buffer,
    /// Each chunk's entries: the current list and the one being rebuilt.
    pub(super) entries: Vec<wgpu::Buffer>,
    pub(super) new_entries: Vec<wgpu::Buffer>,
    /// Each chunk's `ListChunk` and the scan parameters over its list lengths.
    pub(super) chunk: Vec<wgpu::Buffer>,
    pub(super) scan: Vec<wgpu::Buffer>,
    /// Block sums of that scan (shared: the chunks scan one after the other).
    pub(super) sums: wgpu::Buffer,
}

impl ListBuffers {
    /// Buffers for `layout` holding the chunked list `slots`, `entries` (from [`split`]).
    pub(super) fn new(
        gpu: &Gpu,
        layout: &ListLayout,
        slots: &[u32],
        entries: &[Vec<GpuEntry>],
    ) -> Self {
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

    pub(super) fn all(&self) -> impl Iterator<Item = &wgpu::Buffer> {
        [&self.offsets, &self.new_offsets, &self.sums]
            .into_iter()
            .chain(&self.entries)
            .chain(&self.new_entries)
            .chain(&self.chunk)
            .chain(&self.scan)
    }

    /// Frees the device memory of the entry buffers now (they are about to be replaced;
    /// the bind groups that still name them are replaced too before any use).
    pub(super) fn destroy_entries(&self) {
        for b in self.entries.iter().chain(&self.new_entries) {
            b.destroy();
        }
    }
}

pub(super) fn indirect_storage(gpu: &Gpu, label: &str, data: &[u32]) -> wgpu::Buffer {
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
pub(super) fn zeroed(gpu: &Gpu, label: &str, len: usize, size: usize) -> wgpu::Buffer {
    gpu.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: (len.max(1) * size) as u64,
        usage: wgpu::BufferUsages::STORAGE
            | wgpu::BufferUsages::COPY_SRC
            | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    })
}

pub(super) fn groups(count: u64, per_group: u32) -> u32 {
    count.div_ceil(per_group as u64).max(1) as u32
}

/// Grid-stride workgroups for `count` invocations.
pub(super) fn stride_groups(count: u64) -> u32 {
    groups(count, WG).min(MAX_STRIDE_GROUPS)
}

/// The most `GpuEntry`s one list buffer may hold: `binding_limit` bytes, within the
/// adapter's binding and buffer limits.
pub(super) fn max_list_entries(gpu: &Gpu, binding_limit: u64) -> u64 {
    let bytes = binding_limit
        .min(gpu.limits.max_storage_buffer_binding_size)
        .min(gpu.limits.max_buffer_size);
    bytes / std::mem::size_of::<GpuEntry>() as u64
}
