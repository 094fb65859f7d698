//! The swell stage's driver: its buffers and bind groups (made at first use, remade when
//! the list layout changes) and one swelling update.

use super::*;

/// Buffers and bind groups of the swell stage.
pub(super) struct SwellBuffers {
    pub(super) params: wgpu::Buffer,
    /// Per chunk of the list.
    pub(super) rate: Vec<wgpu::BindGroup>,
    pub(super) apply: wgpu::BindGroup,
    /// The list layout the bind groups were made with (`layout_changes`).
    pub(super) layout: u64,
}

impl GpuSimulation {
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
                    (2, &b.pos_lo),
                    (3, &b.vel),
                    (4, &b.omega),
                    (10, &b.dry),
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
}
