//! Stage 5, `reduce`: wall forces every step (fixed summation order, so the result does not
//! depend on the thread count), and at output intervals the diagnostics of SPEC §7.

use glam::DVec3;
use rayon::prelude::*;
use serde::Serialize;

use crate::engine::state::{
    ForceBalance, NeighbourList, Particles, StepForces, WallTotals, DIE_WALL,
};
use crate::physics::geometry::equivalent_radius;

/// Sums the per-particle wall reactions in index order.
pub fn reduce(forces: &StepForces) -> WallTotals {
    let mut t = WallTotals::default();
    for wf in &forces.wall_force {
        for (w, f) in wf.iter().enumerate() {
            if *f != DVec3::ZERO {
                t.force[w] += *f;
                t.contacts[w] += 1;
            }
        }
        let radial = wf[DIE_WALL];
        t.die_radial_n += (radial.x * radial.x + radial.y * radial.y).sqrt();
    }
    t
}

/// The force balance of a step's forces, summed in particle order (deterministic), and the
/// fastest particle's speed.
pub fn force_balance(forces: &StepForces, particles: &Particles) -> ForceBalance {
    let mut b = ForceBalance::default();
    for (f, c) in forces.force.iter().zip(&forces.contact_n) {
        b.net_n += f.length();
        b.contact_n += c;
    }
    b.max_speed_m_per_s = particles.vel.iter().fold(0.0f64, |m, v| m.max(v.length()));
    b
}

/// Largest displacement since the neighbour list was built, plus the largest radius change
/// (both in m).
pub fn max_displacement(particles: &Particles, list: &NeighbourList) -> f64 {
    if list.ref_pos.len() != particles.len() {
        return f64::INFINITY;
    }
    particles
        .pos
        .par_iter()
        .zip(&list.ref_pos)
        .zip(particles.radius.par_iter().zip(&list.ref_radius))
        .map(|((p, q), (r, r0))| (*p - *q).length() + (r - r0).abs())
        .reduce(|| 0.0, f64::max)
}

/// State diagnostics written at output intervals.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Diagnostics {
    /// Translational plus rotational kinetic energy with true masses (J).
    pub kinetic_energy_j: f64,
    /// Root-mean-square particle speed (m/s).
    pub rms_speed_m_per_s: f64,
    pub max_speed_m_per_s: f64,
    /// 99th percentile of the particle speeds (m/s): ignores the few spheres knocked off.
    pub p99_speed_m_per_s: f64,
    /// Particle–particle contacts (δ ≥ 0), each counted once.
    pub contacts: u64,
    /// Mean particle–particle contacts per particle, 2·contacts/N.
    pub coordination: f64,
    /// Mean and largest δ/R* over the contacts.
    pub mean_overlap_ratio: f64,
    pub max_overlap_ratio: f64,
}

/// Computes the diagnostics of the current state.
pub fn diagnostics(particles: &Particles, list: &NeighbourList) -> Diagnostics {
    let n = particles.len();
    if n == 0 {
        return Diagnostics::default();
    }
    let per: Vec<(f64, f64, f64, u64, f64, f64)> = (0..n)
        .into_par_iter()
        .map(|i| {
            let v2 = particles.vel[i].length_squared();
            let ke = 0.5 * particles.mass[i] * v2
                + 0.5 * particles.inertia[i] * particles.omega[i].length_squared();
            let (mut count, mut sum, mut max) = (0u64, 0.0, 0.0f64);
            if list.offsets.len() == n + 1 {
                for e in list.of(i) {
                    let j = e.partner as usize;
                    if particles.id[j] <= particles.id[i] {
                        continue;
                    }
                    let d = (particles.pos[j] - particles.pos[i]).length();
                    let overlap = particles.radius[i] + particles.radius[j] - d;
                    if overlap >= 0.0 {
                        let ratio =
                            overlap / equivalent_radius(particles.radius[i], particles.radius[j]);
                        count += 1;
                        sum += ratio;
                        max = max.max(ratio);
                    }
                }
            }
            (ke, v2, v2.sqrt(), count, sum, max)
        })
        .collect();
    let mut d = Diagnostics::default();
    let mut v2sum = 0.0;
    let mut ratio_sum = 0.0;
    let mut speeds: Vec<f64> = per.iter().map(|p| p.2).collect();
    let k = ((0.99 * (n - 1) as f64).round() as usize).min(n - 1);
    speeds.select_nth_unstable_by(k, f64::total_cmp);
    d.p99_speed_m_per_s = speeds[k];
    for (ke, v2, speed, count, sum, max) in per {
        d.kinetic_energy_j += ke;
        v2sum += v2;
        d.max_speed_m_per_s = d.max_speed_m_per_s.max(speed);
        d.contacts += count;
        ratio_sum += sum;
        d.max_overlap_ratio = d.max_overlap_ratio.max(max);
    }
    d.rms_speed_m_per_s = (v2sum / n as f64).sqrt();
    d.coordination = 2.0 * d.contacts as f64 / n as f64;
    if d.contacts > 0 {
        d.mean_overlap_ratio = ratio_sum / d.contacts as f64;
    }
    d
}
