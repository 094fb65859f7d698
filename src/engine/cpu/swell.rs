//! Stage 6, `swell`: one update of the single-particle swelling model (SPEC §9, Eq. 4–12),
//! the twin of `shaders/swell.wgsl`. A particle is wetted once the liquid front (a plane at
//! height `front_z_m`, moving down from the initial top surface) has passed its centre;
//! a wetted particle grows by the factor of [`growth_factor`] with its free surface fraction
//! fw from its current contacts (cap heights on the contact plane of SPEC §4; wall contacts
//! count). Every factor is computed from the state before the update (so the order of
//! particles does not matter), then applied: radius × f, mass × f³, inertia × f⁵, and the
//! velocities divided by f³ and f⁵ so that momentum and angular momentum are unchanged.

use rayon::prelude::*;

use crate::engine::state::{NeighbourList, Particles, SwellStep, Walls};
use crate::physics::geometry::{contact_distance, ContactPoint};
use crate::physics::swelling::{free_fraction, growth_factor};

/// Free surface fraction of particle `i` from its touching contacts and walls.
pub fn particle_free_fraction(
    particles: &Particles,
    list: &NeighbourList,
    walls: &Walls,
    i: usize,
    mode: ContactPoint,
) -> f64 {
    let (pi, ri) = (particles.pos[i], particles.radius[i]);
    let pairs = list.of(i).iter().filter_map(|e| {
        let j = e.partner as usize;
        let d = (particles.pos[j] - pi).length();
        let rj = particles.radius[j];
        (d > 0.0 && d <= ri + rj).then(|| ri - contact_distance(ri, rj, d, mode))
    });
    let walls = walls
        .iter()
        .filter_map(|w| w.overlap(pi, ri))
        .filter(|(overlap, _)| *overlap >= 0.0)
        .map(|(overlap, _)| overlap);
    free_fraction(ri, pairs.chain(walls))
}

/// One swelling update of every particle; returns the number of wetted particles.
pub fn swell(
    particles: &mut Particles,
    list: &NeighbourList,
    walls: &Walls,
    step: &SwellStep<'_>,
) -> usize {
    let n = particles.len();
    for i in 0..n {
        if particles.pos[i].z >= step.front_z_m {
            particles.wetted[i] = true;
        }
    }
    let growth: Vec<f64> = (0..n)
        .into_par_iter()
        .map(|i| {
            if !particles.wetted[i] {
                return 1.0;
            }
            let m = &step.materials[particles.material[i] as usize];
            let fw = particle_free_fraction(particles, list, walls, i, step.contact_point);
            growth_factor(
                particles.radius[i],
                particles.radius_dry[i],
                fw,
                step.interval_s,
                m,
                step.water_density_kg_per_m3,
            )
        })
        .collect();
    for (i, f) in growth.into_iter().enumerate() {
        if f == 1.0 {
            continue;
        }
        let (f3, f5) = (f * f * f, f * f * f * f * f);
        particles.radius[i] *= f;
        particles.mass[i] *= f3;
        particles.inertia[i] *= f5;
        particles.vel[i] /= f3;
        particles.omega[i] /= f5;
    }
    particles.wetted.iter().filter(|w| **w).count()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::cpu::{bin, neighbours};
    use crate::engine::state::die_walls;
    use crate::physics::swelling::SwellingMaterial;
    use glam::DVec3;

    const PH101: SwellingMaterial = SwellingMaterial {
        solid_density_kg_per_m3: 1561.0,
        q_max: 1.45,
        diffusion_m2_per_s: 396.39e-12,
    };

    fn walls_off() -> Walls {
        let mut w = die_walls(1.0, 1.0);
        for wall in &mut w {
            wall.enabled = false;
        }
        w
    }

    #[test]
    fn only_particles_behind_the_front_swell_and_momentum_is_kept() {
        let mut p = Particles::default();
        p.push(DVec3::new(0.0, 0.0, 1e-3), 40e-6, 0, 1561.0);
        p.push(DVec3::new(1e-3, 0.0, 0.5e-3), 40e-6, 0, 1561.0);
        p.vel[0] = DVec3::new(1e-3, 0.0, -2e-3);
        p.omega[0] = DVec3::new(0.0, 5.0, 0.0);
        let (m0, j0) = (p.mass[0], p.inertia[0]);
        let (mom, ang) = (p.vel[0] * m0, p.omega[0] * j0);
        let list = neighbours(&p, &bin(&p.pos, 1e-4), &NeighbourList::default(), 1e-5);
        let step = SwellStep {
            materials: &[PH101],
            water_density_kg_per_m3: 1000.0,
            front_z_m: 0.75e-3,
            interval_s: 0.05,
            contact_point: ContactPoint::Radical,
        };
        assert_eq!(swell(&mut p, &list, &walls_off(), &step), 1);
        let f = p.radius[0] / 40e-6;
        assert!(f > 1.0);
        assert_eq!(p.radius[1], 40e-6, "the particle below the front stays dry");
        assert!((p.mass[0] / m0 - f.powi(3)).abs() < 1e-12);
        assert!((p.inertia[0] / j0 - f.powi(5)).abs() < 1e-12);
        assert!((p.vel[0] * p.mass[0] - mom).length() <= 1e-15 * mom.length());
        assert!((p.omega[0] * p.inertia[0] - ang).length() <= 1e-15 * ang.length());
        // Wetting is permanent: the front moving back does not dry the particle.
        let r = p.radius[0];
        let back = SwellStep {
            front_z_m: 2e-3,
            ..step
        };
        swell(&mut p, &list, &walls_off(), &back);
        assert!(p.radius[0] > r);
    }

    #[test]
    fn contacts_and_walls_cover_the_surface() {
        let mut p = Particles::default();
        p.push(DVec3::new(0.0, 0.0, 38e-6), 40e-6, 0, 1561.0);
        p.push(DVec3::new(70e-6, 0.0, 38e-6), 30e-6, 0, 1561.0);
        let list = neighbours(&p, &bin(&p.pos, 1e-4), &NeighbourList::default(), 1e-5);
        let mut walls = walls_off();
        walls[0].enabled = true; // the floor at z = 0: overlap 2 µm with sphere 0
        let fw = particle_free_fraction(&p, &list, &walls, 0, ContactPoint::Radical);
        let dc = contact_distance(40e-6, 30e-6, 70e-6, ContactPoint::Radical);
        let want = 1.0 - (40e-6 - dc) / 80e-6 - 2e-6 / 80e-6;
        assert!((fw - want).abs() < 1e-12, "{fw} vs {want}");
    }
}
