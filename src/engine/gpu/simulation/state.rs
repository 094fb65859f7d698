//! The state between host and device: double-single positions, the rounding to the GPU's
//! precision, and every read-back (motion, forces, the list, the whole state).

use super::*;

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
        let (r_hi, r_lo) = split_radius(p.radius[i]);
        p.radius[i] = r_hi as f64 + r_lo as f64;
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

/// A radius as the GPU holds it: double-single, `hi + lo` (pos_hi.w, pos_lo.w).
pub fn split_radius(r: f64) -> (f32, f32) {
    let hi = r as f32;
    (hi, (r - hi as f64) as f32)
}

pub(super) fn dvec(v: &[f32; 4]) -> DVec3 {
    DVec3::new(v[0] as f64, v[1] as f64, v[2] as f64)
}

pub(super) fn ds_vec(hi: &[f32; 4], lo: &[f32; 4]) -> DVec3 {
    dvec(hi) + dvec(lo)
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

impl GpuSimulation {
    /// Positions (hi + lo, in f64) and velocities read back.
    pub fn read_motion(&self, gpu: &Gpu) -> Result<(Vec<DVec3>, Vec<DVec3>)> {
        let n = self.n as usize;
        let hi: Vec<[f32; 4]> = read_buffer(gpu, &self.b.pos_hi)?;
        let lo: Vec<[f32; 4]> = read_buffer(gpu, &self.b.pos_lo)?;
        let vel: Vec<[f32; 4]> = read_buffer(gpu, &self.b.vel)?;
        let pos = (0..n).map(|i| ds_vec(&hi[i], &lo[i])).collect();
        Ok((pos, vel[..n].iter().map(dvec).collect()))
    }

    /// Reads forces, torques, histories and wall reactions back.
    pub fn read(&self, gpu: &Gpu) -> Result<GpuForceResult> {
        let n = self.n as usize;
        let force: Vec<[f32; 4]> = read_buffer(gpu, &self.b.force)?;
        let torque: Vec<[f32; 4]> = read_buffer(gpu, &self.b.torque)?;
        let wall_force: Vec<[f32; 4]> = read_buffer(gpu, &self.b.wall_force)?;
        let (_, entries) = self.read_csr(gpu)?;
        Ok(GpuForceResult {
            force: force[..n].iter().map(dvec).collect(),
            torque: torque[..n].iter().map(dvec).collect(),
            entries,
            wall_hist: read_buffer(gpu, &self.b.wall_hist)?,
            wall_force: wall_force[..NUM_WALLS * n].iter().map(dvec).collect(),
        })
    }

    /// The current neighbour list with its histories, read back.
    pub fn read_list(&self, gpu: &Gpu) -> Result<NeighbourList> {
        let n = self.n as usize;
        let (offsets, entries) = self.read_csr(gpu)?;
        let ref_hi: Vec<[f32; 4]> = read_buffer(gpu, &self.b.ref_hi)?;
        let ref_lo: Vec<[f32; 4]> = read_buffer(gpu, &self.b.ref_lo)?;
        Ok(NeighbourList {
            offsets,
            entries: entries
                .iter()
                .map(|e| NeighbourEntry {
                    partner: e.partner,
                    history: e.history(),
                })
                .collect(),
            ref_pos: (0..n).map(|i| ds_vec(&ref_hi[i], &ref_lo[i])).collect(),
            ref_radius: ref_hi[..n].iter().map(|r| r[3] as f64).collect(),
            builds: self.base_builds[0] + self.control[0].builds as u64,
            plan: Default::default(),
        })
    }

    /// Copies the device state into `sim` (positions, velocities, list and histories,
    /// walls, the last step's wall totals, step count and time).
    pub fn download(&mut self, gpu: &Gpu, sim: &mut Simulation) -> Result<()> {
        self.download_tablets(gpu, std::slice::from_mut(sim))
    }

    /// Copies the device state of each tablet into its simulation (`sims[t]` for tablet
    /// t, as uploaded): particles, its part of the list (partners as its own indices),
    /// its walls and wall totals, step count and time.
    pub fn download_tablets(&mut self, gpu: &Gpu, sims: &mut [Simulation]) -> Result<()> {
        if sims.len() != self.tablets.len()
            || sims
                .iter()
                .zip(&self.tablets)
                .any(|(s, r)| s.particles.len() != r.count as usize)
        {
            return Err(Error::Run(format!(
                "download into {} simulations that do not match the {} uploaded tablets",
                sims.len(),
                self.tablets.len()
            )));
        }
        self.read_control(gpu)?;
        let hi: Vec<[f32; 4]> = read_buffer(gpu, &self.b.pos_hi)?;
        let lo: Vec<[f32; 4]> = read_buffer(gpu, &self.b.pos_lo)?;
        let vel: Vec<[f32; 4]> = read_buffer(gpu, &self.b.vel)?;
        let omega: Vec<[f32; 4]> = read_buffer(gpu, &self.b.omega)?;
        let dry: Vec<[f32; 4]> = read_buffer(gpu, &self.b.dry)?;
        let (offsets, entries) = self.read_csr(gpu)?;
        let ref_hi: Vec<[f32; 4]> = read_buffer(gpu, &self.b.ref_hi)?;
        let ref_lo: Vec<[f32; 4]> = read_buffer(gpu, &self.b.ref_lo)?;
        let wall_hist: Vec<GpuEntry> = read_buffer(gpu, &self.b.wall_hist)?;
        let walls: Vec<GpuWall> = read_buffer(gpu, &self.b.walls)?;
        let totals: Vec<GpuReduction> = read_buffer(gpu, &self.b.reduction)?;
        let steps = self.base_steps + self.control[0].step as u64;
        for (t, sim) in sims.iter_mut().enumerate() {
            let range = self.tablets[t];
            let o = range.first as usize;
            let m = range.count as usize;
            let p = &mut sim.particles;
            for i in 0..m {
                let g = o + i;
                p.pos[i] = ds_vec(&hi[g], &lo[g]);
                p.vel[i] = dvec(&vel[g]);
                p.omega[i] = dvec(&omega[g]);
                p.radius[i] = hi[g][3] as f64 + lo[g][3] as f64;
                p.mass[i] = vel[g][3] as f64;
                p.inertia[i] = omega[g][3] as f64;
                p.wetted[i] = dry[g][1] != 0.0;
            }
            let base = offsets[o];
            let end = offsets[o + m];
            sim.neighbours = NeighbourList {
                offsets: offsets[o..=o + m].iter().map(|k| k - base).collect(),
                entries: entries[base as usize..end as usize]
                    .iter()
                    .map(|e| NeighbourEntry {
                        partner: e.partner - o as u32,
                        history: e.history(),
                    })
                    .collect(),
                ref_pos: (o..o + m).map(|g| ds_vec(&ref_hi[g], &ref_lo[g])).collect(),
                ref_radius: ref_hi[o..o + m].iter().map(|r| r[3] as f64).collect(),
                builds: self.base_builds[t] + self.control[0].builds as u64,
                plan: Default::default(),
            };
            for (i, h) in sim.wall_history.iter_mut().enumerate() {
                for (k, slot) in h.iter_mut().enumerate() {
                    *slot = wall_hist[NUM_WALLS * (o + i) + k].history();
                }
            }
            for (w, g) in sim.walls.iter_mut().zip(&walls[NUM_WALLS * t..]) {
                w.position_m = g.position as f64 + g.position_lo as f64;
                w.velocity_m_per_s = g.velocity as f64;
                w.enabled = g.enabled != 0;
            }
            let r = &totals[t];
            let mut wt = WallTotals::default();
            for k in 0..NUM_WALLS {
                wt.force[k] = dvec(&r.wall[k]);
                wt.contacts[k] = r.wall[k][3] as u32;
            }
            wt.die_radial_n = r.die_radial as f64;
            sim.wall_totals = wt;
            sim.steps = steps;
            sim.time_s = steps as f64 * self.dt_s;
        }
        let all: Vec<DVec3> = sims
            .iter()
            .flat_map(|s| s.particles.pos.iter().copied())
            .collect();
        self.refit_grid(gpu, &all);
        Ok(())
    }
}
