//! Single stages run on their own (the forces, a few raw steps, the reduce) for the
//! parity tests and the force balance of the equilibrium coupling.

use super::*;

impl GpuSimulation {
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
    pub(super) fn dispatch_forces(
        &self,
        gpu: &Gpu,
        encoder: &mut wgpu::CommandEncoder,
    ) -> Result<()> {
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
            max_speed_m_per_s: r.max_speed as f64,
        })
    }
}
