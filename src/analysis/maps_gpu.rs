//! GPU driver of the cumulative porosity maps (SPEC §10.3, `shaders/maps.wgsl`): the same
//! integer voxelisation as the CPU reference [`crate::analysis::maps`], so the maps agree
//! exactly. The cuboid goes through in z-slabs whose bitmap fits one storage binding; per
//! slab one submission clears the bitmap, runs `voxel_fill` over the slab's fill items (a
//! sphere, a layer and a block of rows each) and adds the slab to the three count buffers
//! (`voxel_count_z`, `voxel_count_y`, `voxel_count_x`), which are read back once at the end.

use glam::DVec3;

use crate::analysis::maps::{quantise, PorosityMaps, SolidCounts, VoxelSphere, VoxelSpheres};
use crate::engine::gpu::device::Gpu;
use crate::engine::gpu::kernels::{read_buffer, storage, uniform, Kernel};
use crate::engine::gpu::layout::{GpuFillItem, GpuMapsParams, GpuVoxelSphere};
use crate::error::{Error, Result};

impl From<&VoxelSphere> for GpuVoxelSphere {
    fn from(s: &VoxelSphere) -> Self {
        GpuVoxelSphere {
            x: s.x,
            y: s.y,
            z: s.z,
            r: s.r,
        }
    }
}

/// `@workgroup_size` of the maps kernels.
const WORKGROUP: u64 = 64;

/// Loop iterations one invocation may run: llvmpipe (lavapipe) ends an invocation after
/// 65,535 in all; the rest is margin.
const LOOP_BUDGET: u32 = 60_000;

/// Loop iterations of a `voxel_fill` row besides its words: the row loop and the square
/// root's corrections (a step or two each way after its Newton step), with margin.
const ROW_LOOPS: u32 = 8;

/// Bytes of one indirect dispatch's arguments (x, y, z workgroup counts).
const ARGS_BYTES: u64 = 12;

/// Cumulative porosity maps of the cuboid [`min`, `max`] on the GPU: the same arguments and
/// the same result as [`crate::analysis::maps::porosity_maps`], errors included.
pub fn porosity_maps_gpu(
    gpu: &Gpu,
    pos: &[DVec3],
    radius: &[f64],
    min: DVec3,
    max: DVec3,
    voxel_m: f64,
) -> Result<PorosityMaps> {
    let v = quantise(pos, radius, min, max, voxel_m)?;
    Ok(solid_counts_gpu(gpu, &v, u64::MAX, u32::MAX)?.into_maps(voxel_m, min))
}

/// The solid counts of a quantised cuboid (as [`crate::analysis::maps::solid_counts`]),
/// with slabs of at most `max_slab_bytes` of bitmap and fill items of at most
/// `max_rows_per_item` rows, besides the adapter's limits and the loop budget (tests pass
/// small values to exercise many slabs and items).
pub fn solid_counts_gpu(
    gpu: &Gpu,
    v: &VoxelSpheres,
    max_slab_bytes: u64,
    max_rows_per_item: u32,
) -> Result<SolidCounts> {
    let [nx, ny, nz] = v.dims;
    let words = nx.div_ceil(32);
    let binding = gpu
        .limits
        .max_storage_buffer_binding_size
        .min(gpu.limits.max_buffer_size);
    let fits = |what: &str, bytes: usize| -> Result<()> {
        if bytes as u64 > binding {
            return Err(Error::invalid(
                "voxel_m",
                v.voxel_m,
                format!(
                    "{what} ({bytes} B) must fit the adapter's storage binding of {binding} B: \
                     a larger voxel or a smaller cuboid"
                ),
            ));
        }
        Ok(())
    };
    let layer_bytes = ny * words * 4;
    fits("one voxel layer's bitmap", layer_bytes)?;
    fits("the counts along z", nx * ny * 4)?;
    fits("the counts along y", nz * nx * 4)?;
    fits("the counts along x", nz * ny * 4)?;
    fits("the spheres", v.spheres.len() * size_of::<GpuVoxelSphere>())?;
    let slab_layers = (max_slab_bytes.min(binding) / layer_bytes as u64)
        .clamp(1, nz.min(LOOP_BUDGET as usize) as u64) as usize;
    let rows_per_item = (LOOP_BUDGET / (words as u32 + ROW_LOOPS))
        .min(max_rows_per_item)
        .max(1);
    let item_capacity = binding as usize / size_of::<GpuFillItem>();

    let fill = Kernel::new(gpu, "voxel_fill")?;
    let count_z = Kernel::new(gpu, "voxel_count_z")?;
    let count_y = Kernel::new(gpu, "voxel_count_y")?;
    let count_x = Kernel::new(gpu, "voxel_count_x")?;

    let mut spheres: Vec<GpuVoxelSphere> = v.spheres.iter().map(Into::into).collect();
    if spheres.is_empty() {
        spheres.push(GpuVoxelSphere::default()); // no empty bindings
    }
    let spheres = storage(gpu, "map spheres", &spheres);
    // The fill items of every slab: host work of one item per layer and block of rows of a
    // sphere, against the kernel's one chord per row.
    let slabs: Vec<(usize, usize)> = (0..nz)
        .step_by(slab_layers)
        .map(|k0| (k0, (k0 + slab_layers).min(nz)))
        .collect();
    let mut slab_items: Vec<Vec<GpuFillItem>> = vec![Vec::new(); slabs.len()];
    for (sphere, s) in v.spheres.iter().enumerate() {
        let Some([_, (j0, j1), (a, b)]) = s.bounds(v.dims) else {
            continue;
        };
        for layer in a..=b {
            for row0 in (j0..=j1).step_by(rows_per_item as usize) {
                slab_items[layer / slab_layers].push(GpuFillItem {
                    sphere: sphere as u32,
                    layer: layer as u32,
                    row0: row0 as u32,
                });
            }
        }
    }
    let most_items = slab_items
        .iter()
        .map(Vec::len)
        .max()
        .unwrap_or(0)
        .clamp(1, item_capacity);

    let params = uniform(gpu, "maps params", &GpuMapsParams::default());
    let items = buffer(gpu, "fill items", most_items * size_of::<GpuFillItem>());
    let bitmap = buffer(gpu, "slab bitmap", slab_layers * layer_bytes);
    let zeros = |n: usize| storage(gpu, "solid counts", &vec![0u32; n]);
    let (counts_z, counts_y, counts_x) = (zeros(nx * ny), zeros(nz * nx), zeros(nz * ny));
    let args = gpu.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("maps dispatch arguments"),
        size: 4 * ARGS_BYTES,
        usage: wgpu::BufferUsages::INDIRECT | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let bind_fill = fill.bind_at(
        gpu,
        &[(0, &params), (1, &spheres), (2, &items), (3, &bitmap)],
    );
    // The count stages, in dispatch-argument slots 1, 2, 3 (slot 0: voxel_fill).
    let counters = [
        (&count_z, 5, &counts_z),
        (&count_y, 6, &counts_y),
        (&count_x, 7, &counts_x),
    ]
    .map(|(k, at, c)| (k, k.bind_at(gpu, &[(0, &params), (4, &bitmap), (at, c)])));

    let max_groups = gpu.limits.max_compute_workgroups_per_dimension;
    for ((k0, k1), all) in slabs.into_iter().zip(slab_items) {
        let batches: Vec<&[GpuFillItem]> = if all.is_empty() {
            vec![&[]]
        } else {
            all.chunks(item_capacity).collect()
        };
        let layers = k1 - k0;
        for (b, batch) in batches.iter().enumerate() {
            let last = b + 1 == batches.len();
            let p = GpuMapsParams {
                nx: nx as u32,
                ny: ny as u32,
                words: words as u32,
                k0: k0 as u32,
                layers: layers as u32,
                items: batch.len() as u32,
                rows_per_item,
                _pad: 0,
            };
            let mut a: Vec<u32> = Vec::with_capacity(12);
            for n in [batch.len(), nx * ny, nx * layers, ny * layers] {
                a.extend(groups_2d(n as u64, max_groups)?);
            }
            gpu.queue.write_buffer(&params, 0, bytemuck::bytes_of(&p));
            gpu.queue.write_buffer(&args, 0, bytemuck::cast_slice(&a));
            if !batch.is_empty() {
                gpu.queue
                    .write_buffer(&items, 0, bytemuck::cast_slice(batch));
            }
            let mut encoder = gpu
                .device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                    label: Some("maps slab"),
                });
            if b == 0 {
                encoder.clear_buffer(&bitmap, 0, None);
            }
            {
                let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: Some("maps slab"),
                    timestamp_writes: None,
                });
                fill.record_indirect(&mut pass, &bind_fill, &args, 0);
                if last {
                    for (slot, (k, bind)) in counters.iter().enumerate() {
                        k.record_indirect(&mut pass, bind, &args, ARGS_BYTES * (slot as u64 + 1));
                    }
                }
            }
            gpu.queue.submit([encoder.finish()]);
        }
    }
    Ok(SolidCounts {
        dims: v.dims,
        along_z: read_buffer(gpu, &counts_z)?,
        along_y: read_buffer(gpu, &counts_y)?,
        along_x: read_buffer(gpu, &counts_x)?,
    })
}

/// An uninitialised (zeroed by wgpu) storage buffer of at least 4 bytes.
fn buffer(gpu: &Gpu, label: &str, bytes: usize) -> wgpu::Buffer {
    gpu.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: bytes.max(4) as u64,
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    })
}

/// Workgroup counts (x, y, 1) covering `n` invocations with x and y under `max` (the kernels
/// unfold the index with `flat_index`).
fn groups_2d(n: u64, max: u32) -> Result<[u32; 3]> {
    let groups = n.div_ceil(WORKGROUP);
    let x = groups.min(max as u64);
    let y = if x == 0 { 0 } else { groups.div_ceil(x) };
    if y > max as u64 {
        return Err(Error::Run(format!(
            "{n} invocations exceed the adapter's {max} × {max} workgroups"
        )));
    }
    Ok([x as u32, y as u32, 1])
}

/// The WGSL `isqrt_below` of every value (`isqrt_check` kernel): the largest w with w² < d,
/// for 0 < d < 2^60.
pub fn run_isqrt_check(gpu: &Gpu, values: &[u64]) -> Result<Vec<u32>> {
    if values.is_empty() {
        return Ok(Vec::new());
    }
    let halves: Vec<[u32; 2]> = values
        .iter()
        .map(|&d| [d as u32, (d >> 32) as u32])
        .collect();
    let cases = storage(gpu, "isqrt cases", &halves);
    let roots = storage(gpu, "isqrt roots", &vec![0u32; values.len()]);
    let kernel = Kernel::new(gpu, "isqrt_check")?;
    let bind = kernel.bind_at(gpu, &[(8, &cases), (9, &roots)]);
    let mut encoder = gpu
        .device
        .create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("isqrt_check"),
        });
    kernel.dispatch(gpu, &mut encoder, &bind, values.len() as u32)?;
    gpu.queue.submit([encoder.finish()]);
    read_buffer(gpu, &roots)
}
