//! Dispatch helpers and the diagnostic kernels (law table, double-single advance).

use bytemuck::Pod;
use wgpu::util::DeviceExt;

use super::device::Gpu;
use super::layout::{GpuDsCase, GpuLawCase, GpuLawResult, GpuPairParams};
use super::shaders::module;
use crate::error::{Error, Result};

/// Workgroup size of the diagnostic kernels (`@workgroup_size(64)`).
const WORKGROUP: u32 = 64;

/// A storage buffer holding `data` (also copyable both ways).
pub fn storage<T: Pod>(gpu: &Gpu, label: &str, data: &[T]) -> wgpu::Buffer {
    gpu.device
        .create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(label),
            contents: bytemuck::cast_slice(data),
            usage: wgpu::BufferUsages::STORAGE
                | wgpu::BufferUsages::COPY_SRC
                | wgpu::BufferUsages::COPY_DST,
        })
}

/// A uniform buffer holding `value`.
pub fn uniform<T: Pod>(gpu: &Gpu, label: &str, value: &T) -> wgpu::Buffer {
    gpu.device
        .create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(label),
            contents: bytemuck::bytes_of(value),
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        })
}

/// A compiled compute pipeline of one module of [`super::shaders::MODULES`].
pub struct Kernel {
    pub name: &'static str,
    pipeline: wgpu::ComputePipeline,
}

impl Kernel {
    /// Compiles module `name` (its entry point has the same name).
    pub fn new(gpu: &Gpu, name: &'static str) -> Result<Kernel> {
        let src = module(name).ok_or_else(|| Error::Run(format!("no shader module {name}")))?;
        let shader = gpu
            .device
            .create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(name),
                source: wgpu::ShaderSource::Wgsl(src.source().into()),
            });
        let pipeline = gpu
            .device
            .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(name),
                layout: None,
                module: &shader,
                entry_point: Some(name),
                compilation_options: Default::default(),
                cache: None,
            });
        Ok(Kernel { name, pipeline })
    }

    /// A bind group with `buffers` at bindings 0, 1, ….
    pub fn bind(&self, gpu: &Gpu, buffers: &[&wgpu::Buffer]) -> wgpu::BindGroup {
        let numbered: Vec<(u32, &wgpu::Buffer)> = buffers
            .iter()
            .enumerate()
            .map(|(i, b)| (i as u32, *b))
            .collect();
        self.bind_at(gpu, &numbered)
    }

    /// A bind group with each buffer at its given binding (an entry point's automatic
    /// layout holds only the bindings it uses).
    pub fn bind_at(&self, gpu: &Gpu, buffers: &[(u32, &wgpu::Buffer)]) -> wgpu::BindGroup {
        let entries: Vec<wgpu::BindGroupEntry> = buffers
            .iter()
            .map(|(i, b)| wgpu::BindGroupEntry {
                binding: *i,
                resource: b.as_entire_binding(),
            })
            .collect();
        gpu.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(self.name),
            layout: &self.pipeline.get_bind_group_layout(0),
            entries: &entries,
        })
    }

    /// Records a dispatch of `n` invocations into a compute pass.
    pub fn dispatch(
        &self,
        gpu: &Gpu,
        encoder: &mut wgpu::CommandEncoder,
        bind: &wgpu::BindGroup,
        n: u32,
    ) -> Result<()> {
        let groups = n.div_ceil(WORKGROUP);
        if groups > gpu.limits.max_compute_workgroups_per_dimension {
            return Err(Error::Run(format!(
                "{n} invocations exceed the adapter's {} workgroups per dimension",
                gpu.limits.max_compute_workgroups_per_dimension
            )));
        }
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some(self.name),
            timestamp_writes: None,
        });
        self.record(&mut pass, bind, groups);
        Ok(())
    }

    /// Records a dispatch of `groups` workgroups into an open compute pass.
    pub fn record(&self, pass: &mut wgpu::ComputePass, bind: &wgpu::BindGroup, groups: u32) {
        pass.set_pipeline(&self.pipeline);
        pass.set_bind_group(0, bind, &[]);
        pass.dispatch_workgroups(groups, 1, 1);
    }

    /// Records an indirect dispatch (arguments at `offset` in `args`) into an open pass.
    pub fn record_indirect(
        &self,
        pass: &mut wgpu::ComputePass,
        bind: &wgpu::BindGroup,
        args: &wgpu::Buffer,
        offset: u64,
    ) {
        pass.set_pipeline(&self.pipeline);
        pass.set_bind_group(0, bind, &[]);
        pass.dispatch_workgroups_indirect(args, offset);
    }
}

/// Copies `buffer` back to the host as `T`s (waits for the GPU).
pub fn read_buffer<T: Pod>(gpu: &Gpu, buffer: &wgpu::Buffer) -> Result<Vec<T>> {
    let size = buffer.size();
    let staging = gpu.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("readback"),
        size,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let mut encoder = gpu
        .device
        .create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("readback"),
        });
    encoder.copy_buffer_to_buffer(buffer, 0, &staging, 0, size);
    gpu.queue.submit([encoder.finish()]);
    let slice = staging.slice(..);
    slice.map_async(wgpu::MapMode::Read, |_| {});
    let polled = gpu
        .device
        .poll(wgpu::PollType::wait_indefinitely())
        .map_err(|e| Error::Device(format!("poll failed: {e}")));
    gpu.check()?;
    polled?;
    let view = slice
        .get_mapped_range()
        .map_err(|e| Error::Device(format!("read-back failed: {e}")))?;
    let out = bytemuck::cast_slice(&view).to_vec();
    drop(view);
    staging.unmap();
    Ok(out)
}

/// Runs module `name` once over `n` invocations with `buffers` bound at 0, 1, …, then reads
/// back buffer `read`.
fn dispatch_and_read<T: Pod>(
    gpu: &Gpu,
    name: &'static str,
    buffers: &[&wgpu::Buffer],
    n: u32,
    read: usize,
) -> Result<Vec<T>> {
    let kernel = Kernel::new(gpu, name)?;
    let bind = kernel.bind(gpu, buffers);
    let mut encoder = gpu
        .device
        .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some(name) });
    kernel.dispatch(gpu, &mut encoder, &bind, n)?;
    gpu.queue.submit([encoder.finish()]);
    read_buffer(gpu, buffers[read])
}

/// Evaluates the WGSL normal law for every case (`law_table` kernel).
pub fn run_law_table(
    gpu: &Gpu,
    cases: &[GpuLawCase],
    pairs: &[GpuPairParams],
) -> Result<Vec<GpuLawResult>> {
    if cases.is_empty() || pairs.is_empty() {
        return Ok(Vec::new());
    }
    let c = storage(gpu, "law cases", cases);
    let p = storage(gpu, "pair params", pairs);
    let r = storage(
        gpu,
        "law results",
        &vec![GpuLawResult::default(); cases.len()],
    );
    dispatch_and_read(gpu, "law_table", &[&c, &p, &r], cases.len() as u32, 2)
}

/// Most loop iterations one `ds_advance` invocation runs: llvmpipe (lavapipe) ends an
/// invocation after 65,535 loop iterations in all, so longer runs take several dispatches.
const DS_ITERATIONS_PER_DISPATCH: u32 = 20_000;

/// Advances every double-single value `count` times by `step` (`ds_advance` kernel).
pub fn run_ds_advance(gpu: &Gpu, cases: &[GpuDsCase]) -> Result<Vec<GpuDsCase>> {
    if cases.is_empty() {
        return Ok(Vec::new());
    }
    let mut state = cases.to_vec();
    let mut left: Vec<u32> = cases.iter().map(|c| c.count).collect();
    while left.iter().any(|&n| n > 0) {
        for (c, n) in state.iter_mut().zip(&left) {
            c.count = (*n).min(DS_ITERATIONS_PER_DISPATCH);
        }
        let buffer = storage(gpu, "ds cases", &state);
        state = dispatch_and_read(gpu, "ds_advance", &[&buffer], cases.len() as u32, 0)?;
        for (c, n) in state.iter().zip(left.iter_mut()) {
            *n -= c.count;
        }
    }
    for (c, original) in state.iter_mut().zip(cases) {
        c.count = original.count;
    }
    Ok(state)
}
