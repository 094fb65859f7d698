//! The GPU forces and integrate stages (shaders/forces.wgsl, shaders/integrate.wgsl) on a
//! state uploaded from a CPU simulation: the twins of [`crate::engine::cpu::forces`] and
//! [`crate::engine::cpu::integrate`]. The neighbour list is the uploaded one (the GPU bin
//! and neighbours stages are still to come), so steps are valid while no particle moves
//! more than half the skin.

use glam::{DVec3, Vec4};

use super::device::Gpu;
use super::kernels::{read_buffer, storage, uniform, Kernel};
use super::layout::{GpuEntry, GpuPairParams, GpuReduction, GpuStepParams, GpuWall};
use crate::engine::state::NUM_WALLS;
use crate::engine::Simulation;
use crate::error::Result;

/// Device buffers of the forces and integrate stages and their compiled kernels.
pub struct GpuForces {
    kernel: Kernel,
    bind: wgpu::BindGroup,
    integrate: Kernel,
    integrate_bind: wgpu::BindGroup,
    reduce_partials: Kernel,
    reduce_partials_bind: wgpu::BindGroup,
    reduce_final: Kernel,
    reduce_final_bind: wgpu::BindGroup,
    reduction: wgpu::Buffer,
    n: u32,
    pub pos_hi: wgpu::Buffer,
    pub pos_lo: wgpu::Buffer,
    pub vel: wgpu::Buffer,
    pub entries: wgpu::Buffer,
    pub wall_hist: wgpu::Buffer,
    pub force: wgpu::Buffer,
    pub torque: wgpu::Buffer,
    pub wall_force: wgpu::Buffer,
}

/// What the forces stage produced, read back.
pub struct GpuForceResult {
    pub force: Vec<DVec3>,
    pub torque: Vec<DVec3>,
    pub entries: Vec<GpuEntry>,
    pub wall_hist: Vec<GpuEntry>,
    /// Reaction of each particle on each wall, `[particle * 3 + wall]`.
    pub wall_force: Vec<DVec3>,
}

/// Splits f64 coordinates into double-single (hi, lo) f32 parts.
pub fn split_ds(v: DVec3) -> (glam::Vec3, glam::Vec3) {
    let hi = v.as_vec3();
    (hi, (v - hi.as_dvec3()).as_vec3())
}

/// Rounds the state of `sim` to exactly what the GPU holds (positions double-single, all
/// else f32), so that a CPU step from the result and a GPU step see identical inputs and
/// differ only by arithmetic precision.
pub fn round_to_gpu_state(sim: &mut Simulation) {
    let r32 = |x: f64| x as f32 as f64;
    let v32 = |v: DVec3| v.as_vec3().as_dvec3();
    let p = &mut sim.particles;
    for i in 0..p.len() {
        let (hi, lo) = split_ds(p.pos[i]);
        p.pos[i] = hi.as_dvec3() + lo.as_dvec3();
        p.vel[i] = v32(p.vel[i]);
        p.omega[i] = v32(p.omega[i]);
        p.radius[i] = r32(p.radius[i]);
        p.mass[i] = r32(p.mass[i]);
        p.inertia[i] = r32(p.inertia[i]);
    }
    for e in &mut sim.neighbours.entries {
        e.history = GpuEntry::from(&*e).history();
    }
    for w in &mut sim.wall_history {
        for h in w.iter_mut() {
            *h = GpuEntry::new(0, h).history();
        }
    }
}

fn dvec(v: &[f32; 4]) -> DVec3 {
    DVec3::new(v[0] as f64, v[1] as f64, v[2] as f64)
}

impl GpuForces {
    /// Uploads the state of `sim` (positions as double-single, f32 elsewhere).
    pub fn upload(gpu: &Gpu, sim: &Simulation) -> Result<GpuForces> {
        let p = &sim.particles;
        let n = p.len();
        let mut hi = Vec::with_capacity(n);
        let mut lo = Vec::with_capacity(n);
        for i in 0..n {
            let (h, l) = split_ds(p.pos[i]);
            hi.push(h.extend(p.radius[i] as f32));
            lo.push(l.extend(0.0));
        }
        let vel: Vec<Vec4> = (0..n)
            .map(|i| p.vel[i].as_vec3().extend(p.mass[i] as f32))
            .collect();
        let omega: Vec<Vec4> = (0..n)
            .map(|i| p.omega[i].as_vec3().extend(p.inertia[i] as f32))
            .collect();
        let info: Vec<[u32; 2]> = (0..n).map(|i| [p.id[i], p.material[i]]).collect();
        let entries: Vec<GpuEntry> = sim.neighbours.entries.iter().map(GpuEntry::from).collect();
        let wall_hist: Vec<GpuEntry> = sim
            .wall_history
            .iter()
            .flat_map(|w| (0..NUM_WALLS).map(move |k| GpuEntry::new(k as u32, &w[k])))
            .collect();
        let pairs: Vec<GpuPairParams> = sim
            .pairs
            .pair_list()
            .iter()
            .map(GpuPairParams::from)
            .collect();
        let wall_pairs: Vec<GpuPairParams> = sim
            .pairs
            .wall_list()
            .iter()
            .map(GpuPairParams::from)
            .collect();
        let walls: Vec<GpuWall> = sim.walls.iter().map(GpuWall::from).collect();
        let params = GpuStepParams::new(&sim.params, n as u32, sim.pairs.materials() as u32);

        let zeros = vec![Vec4::ZERO; n.max(1)];
        // Storage bindings may not be empty: pad empty arrays with one element.
        let pad = |v: Vec<GpuEntry>| {
            if v.is_empty() {
                vec![GpuEntry::default()]
            } else {
                v
            }
        };
        let b_params = uniform(gpu, "params", &params);
        let b_hi = storage(gpu, "pos_hi", &hi);
        let b_lo = storage(gpu, "pos_lo", &lo);
        let b_vel = storage(gpu, "vel", &vel);
        let b_omega = storage(gpu, "omega", &omega);
        let b_info = storage(gpu, "info", &info);
        let b_offsets = storage(gpu, "offsets", &sim.neighbours.offsets);
        let b_entries = storage(gpu, "entries", &pad(entries));
        let b_wall_hist = storage(gpu, "wall_hist", &pad(wall_hist));
        let b_pairs = storage(gpu, "pairs", &pairs);
        let b_wall_pairs = storage(gpu, "wall_pairs", &wall_pairs);
        let b_walls = storage(gpu, "walls", &walls);
        let b_force = storage(gpu, "force", &zeros);
        let b_torque = storage(gpu, "torque", &zeros);
        let b_wall_force = storage(gpu, "wall_force", &vec![Vec4::ZERO; (NUM_WALLS * n).max(1)]);
        let kernel = Kernel::new(gpu, "forces")?;
        let bind = kernel.bind(
            gpu,
            &[
                &b_params,
                &b_hi,
                &b_lo,
                &b_vel,
                &b_omega,
                &b_info,
                &b_offsets,
                &b_entries,
                &b_wall_hist,
                &b_pairs,
                &b_wall_pairs,
                &b_walls,
                &b_force,
                &b_torque,
                &b_wall_force,
            ],
        );
        // Reference positions and radii of the last neighbour build (for max displacement).
        let (mut ref_hi, mut ref_lo) = (Vec::with_capacity(n), Vec::with_capacity(n));
        for i in 0..n {
            let (pos, r) = match (
                sim.neighbours.ref_pos.get(i),
                sim.neighbours.ref_radius.get(i),
            ) {
                (Some(p), Some(r)) => (*p, *r),
                _ => (p.pos[i], p.radius[i]),
            };
            let (h, l) = split_ds(pos);
            ref_hi.push(h.extend(r as f32));
            ref_lo.push(l.extend(0.0));
        }
        let b_ref_hi = storage(gpu, "ref_hi", &ref_hi);
        let b_ref_lo = storage(gpu, "ref_lo", &ref_lo);
        let b_partials = storage(
            gpu,
            "partials",
            &vec![GpuReduction::default(); n.div_ceil(64).max(1)],
        );
        let b_reduction = storage(gpu, "reduction", &[GpuReduction::default()]);
        let reduce_partials = Kernel::new(gpu, "reduce_partials")?;
        let reduce_partials_bind = reduce_partials.bind(
            gpu,
            &[
                &b_params,
                &b_wall_force,
                &b_hi,
                &b_lo,
                &b_ref_hi,
                &b_ref_lo,
                &b_partials,
            ],
        );
        let reduce_final = Kernel::new(gpu, "reduce_final")?;
        let reduce_final_bind =
            reduce_final.bind_at(gpu, &[(0, &b_params), (6, &b_partials), (7, &b_reduction)]);
        let integrate = Kernel::new(gpu, "integrate")?;
        let integrate_bind = integrate.bind(
            gpu,
            &[
                &b_params, &b_hi, &b_lo, &b_vel, &b_omega, &b_force, &b_torque, &b_walls,
            ],
        );
        Ok(GpuForces {
            kernel,
            bind,
            integrate,
            integrate_bind,
            reduce_partials,
            reduce_partials_bind,
            reduce_final,
            reduce_final_bind,
            reduction: b_reduction,
            n: n as u32,
            pos_hi: b_hi,
            pos_lo: b_lo,
            vel: b_vel,
            entries: b_entries,
            wall_hist: b_wall_hist,
            force: b_force,
            torque: b_torque,
            wall_force: b_wall_force,
        })
    }

    /// One dispatch of the forces stage.
    pub fn run(&self, gpu: &Gpu) -> Result<()> {
        let mut encoder = gpu
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("forces"),
            });
        self.kernel
            .dispatch(gpu, &mut encoder, &self.bind, self.n)?;
        gpu.queue.submit([encoder.finish()]);
        Ok(())
    }

    /// `steps` full steps (forces then integrate), encoded up to 1,000 per submission.
    pub fn steps(&self, gpu: &Gpu, steps: u64) -> Result<()> {
        const PER_SUBMISSION: u64 = 1000;
        let mut left = steps;
        while left > 0 {
            let k = left.min(PER_SUBMISSION);
            let mut encoder = gpu
                .device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                    label: Some("steps"),
                });
            for _ in 0..k {
                self.kernel
                    .dispatch(gpu, &mut encoder, &self.bind, self.n)?;
                self.integrate
                    .dispatch(gpu, &mut encoder, &self.integrate_bind, self.n.max(1))?;
            }
            gpu.queue.submit([encoder.finish()]);
            left -= k;
        }
        Ok(())
    }

    /// The reduce stage over the current wall reactions and positions, read back.
    pub fn reduce(&self, gpu: &Gpu) -> Result<GpuReduction> {
        let mut encoder = gpu
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("reduce"),
            });
        self.reduce_partials.dispatch(
            gpu,
            &mut encoder,
            &self.reduce_partials_bind,
            self.n.max(1),
        )?;
        self.reduce_final
            .dispatch(gpu, &mut encoder, &self.reduce_final_bind, 1)?;
        gpu.queue.submit([encoder.finish()]);
        Ok(read_buffer::<GpuReduction>(gpu, &self.reduction)?[0])
    }

    /// Positions (hi + lo, in f64) and velocities read back.
    pub fn read_motion(&self, gpu: &Gpu) -> Result<(Vec<DVec3>, Vec<DVec3>)> {
        let n = self.n as usize;
        let hi: Vec<[f32; 4]> = read_buffer(gpu, &self.pos_hi)?;
        let lo: Vec<[f32; 4]> = read_buffer(gpu, &self.pos_lo)?;
        let vel: Vec<[f32; 4]> = read_buffer(gpu, &self.vel)?;
        let pos = (0..n).map(|i| dvec(&hi[i]) + dvec(&lo[i])).collect();
        Ok((pos, vel[..n].iter().map(dvec).collect()))
    }

    /// Reads forces, torques, histories and wall reactions back.
    pub fn read(&self, gpu: &Gpu) -> Result<GpuForceResult> {
        let n = self.n as usize;
        let force: Vec<[f32; 4]> = read_buffer(gpu, &self.force)?;
        let torque: Vec<[f32; 4]> = read_buffer(gpu, &self.torque)?;
        let wall_force: Vec<[f32; 4]> = read_buffer(gpu, &self.wall_force)?;
        Ok(GpuForceResult {
            force: force[..n].iter().map(dvec).collect(),
            torque: torque[..n].iter().map(dvec).collect(),
            entries: read_buffer(gpu, &self.entries)?,
            wall_hist: read_buffer(gpu, &self.wall_hist)?,
            wall_force: wall_force[..NUM_WALLS * n].iter().map(dvec).collect(),
        })
    }
}
