//! Adapter and device selection.

use serde::Serialize;
use std::sync::{Arc, Mutex};

use crate::error::{Error, Result};

/// What `tabletdem devices` prints for one adapter.
#[derive(Debug, Clone, Serialize)]
pub struct AdapterSummary {
    pub name: String,
    pub backend: String,
    pub device_type: String,
    pub driver: String,
    pub max_storage_buffers_per_shader_stage: u32,
    pub max_storage_buffer_binding_size_bytes: u64,
    pub max_buffer_size_bytes: u64,
    pub max_compute_invocations_per_workgroup: u32,
    pub max_compute_workgroups_per_dimension: u32,
    /// Whether the adapter can time passes (per-stage benchmark breakdown).
    pub timestamp_queries: bool,
}

/// Vulkan, Metal and DX12: the compute backends (GL lacks what the kernels need).
fn instance() -> wgpu::Instance {
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
    desc.backends = wgpu::Backends::PRIMARY;
    wgpu::Instance::new(desc)
}

/// Preference order: discrete, integrated, virtual GPU, then a CPU (software) device.
fn rank(t: wgpu::DeviceType) -> u8 {
    match t {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Cpu => 3,
        wgpu::DeviceType::Other => 4,
    }
}

fn summary(a: &wgpu::Adapter) -> AdapterSummary {
    let info = a.get_info();
    let l = a.limits();
    AdapterSummary {
        name: info.name,
        backend: format!("{:?}", info.backend),
        device_type: format!("{:?}", info.device_type),
        driver: format!("{} {}", info.driver, info.driver_info)
            .trim()
            .to_string(),
        max_storage_buffers_per_shader_stage: l.max_storage_buffers_per_shader_stage,
        max_storage_buffer_binding_size_bytes: l.max_storage_buffer_binding_size,
        max_buffer_size_bytes: l.max_buffer_size,
        max_compute_invocations_per_workgroup: l.max_compute_invocations_per_workgroup,
        max_compute_workgroups_per_dimension: l.max_compute_workgroups_per_dimension,
        timestamp_queries: a.features().contains(wgpu::Features::TIMESTAMP_QUERY),
    }
}

/// Every adapter wgpu can see, best first.
pub fn list_adapters() -> Vec<AdapterSummary> {
    sorted_adapters().iter().map(summary).collect()
}

fn sorted_adapters() -> Vec<wgpu::Adapter> {
    let mut adapters = pollster::block_on(instance().enumerate_adapters(wgpu::Backends::PRIMARY));
    adapters.sort_by_key(|a| rank(a.get_info().device_type));
    adapters
}

/// A device and queue on the best adapter, with that adapter's limits.
pub struct Gpu {
    pub adapter: AdapterSummary,
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub limits: wgpu::Limits,
    /// Whether timestamp queries were enabled (the adapter offers them).
    pub timestamps: bool,
    /// The first error the device reported outside an error scope, or its loss: wgpu's
    /// default would panic; the engine turns it into [`Error::Device`] at its next wait or
    /// read-back, so a lost GPU stops the run cleanly with its checkpoints kept.
    fault: Arc<Mutex<Option<String>>>,
}

impl Gpu {
    /// Blocks until all submitted work has finished.
    pub fn wait(&self) -> Result<()> {
        let polled = self
            .device
            .poll(wgpu::PollType::wait_indefinitely())
            .map(|_| ())
            .map_err(|e| Error::Device(format!("poll failed: {e}")));
        self.check()?;
        polled
    }

    /// The device's fault (an error outside an error scope, or its loss), if it had one.
    pub fn check(&self) -> Result<()> {
        match self.fault.lock().map(|f| f.clone()) {
            Ok(None) => Ok(()),
            Ok(Some(why)) => Err(Error::Device(why)),
            Err(_) => Err(Error::Device("the fault record was poisoned".into())),
        }
    }

    /// Opens the best adapter, software ones (lavapipe) included; `Ok(None)` when there is
    /// none.
    pub fn new() -> Result<Option<Gpu>> {
        Gpu::open(true)
    }

    /// Opens the best hardware adapter; `Ok(None)` when there is none (a software adapter
    /// such as lavapipe runs the kernels on the CPU, slower than the CPU engine).
    pub fn new_hardware() -> Result<Option<Gpu>> {
        Gpu::open(false)
    }

    fn open(software: bool) -> Result<Option<Gpu>> {
        let Some(adapter) = sorted_adapters().into_iter().find(|a| {
            let t = a.get_info().device_type;
            t != wgpu::DeviceType::Other && (software || t != wgpu::DeviceType::Cpu)
        }) else {
            return Ok(None);
        };
        let limits = adapter.limits();
        let timestamps = adapter.features().contains(wgpu::Features::TIMESTAMP_QUERY);
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("tabletdem"),
            required_features: if timestamps {
                wgpu::Features::TIMESTAMP_QUERY
            } else {
                wgpu::Features::empty()
            },
            required_limits: limits.clone(),
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        }))
        .map_err(|e| {
            Error::Run(format!(
                "cannot open GPU device {}: {e}",
                adapter.get_info().name
            ))
        })?;
        let fault: Arc<Mutex<Option<String>>> = Arc::new(Mutex::new(None));
        // The first error is kept; a loss, the likelier cause of what follows, replaces it.
        let record = |fault: &Arc<Mutex<Option<String>>>, why: String, replace: bool| {
            if let Ok(mut f) = fault.lock() {
                if replace || f.is_none() {
                    *f = Some(why);
                }
            }
        };
        let f = fault.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            let text = format!("{e}");
            let lines: Vec<&str> = text
                .lines()
                .map(str::trim)
                .filter(|l| !l.is_empty())
                .collect();
            record(&f, lines.join(": "), false)
        }));
        let f = fault.clone();
        device.set_device_lost_callback(move |reason, message| {
            let detail = if message.is_empty() {
                String::new()
            } else {
                format!(": {message}")
            };
            record(&f, format!("device lost ({reason:?}){detail}"), true)
        });
        Ok(Some(Gpu {
            adapter: summary(&adapter),
            device,
            queue,
            limits,
            timestamps,
            fault,
        }))
    }
}
