//! Stage 4, `integrate`: leapfrog with rotation, Cundall local damping, background drag
//! (settling only) and wall motion (SPEC §5).

use glam::DVec3;
use rayon::prelude::*;

use crate::engine::state::{Particles, SimParams, StepForces, Walls};

/// Cundall local damping of one force component: F·(1 − λ·sign(F·v)).
pub fn local_damping(force: DVec3, velocity: DVec3, lambda: f64) -> DVec3 {
    let damp = |f: f64, v: f64| {
        let fv = f * v;
        if fv > 0.0 {
            f * (1.0 - lambda)
        } else if fv < 0.0 {
            f * (1.0 + lambda)
        } else {
            f
        }
    };
    DVec3::new(
        damp(force.x, velocity.x),
        damp(force.y, velocity.y),
        damp(force.z, velocity.z),
    )
}

/// Advances velocities (half step ahead) and positions by one step, then moves the walls.
/// The damping sign uses the velocity predicted at the current time, v + a·dt/2.
pub fn integrate(
    particles: &mut Particles,
    forces: &StepForces,
    walls: &mut Walls,
    params: &SimParams,
) {
    let dt = params.dt_s;
    let s = params.mass_scaling;
    let lambda = params.local_damping;
    let drag = params.drag_rate_per_s;
    let Particles {
        pos,
        vel,
        omega,
        mass,
        inertia,
        ..
    } = particles;
    pos.par_iter_mut()
        .zip(vel.par_iter_mut())
        .zip(omega.par_iter_mut())
        .enumerate()
        .for_each(|(i, ((x, v), w))| {
            let m = mass[i] * s;
            let j = inertia[i] * s;
            let mut f = forces.force[i] - *v * (drag * m);
            let mut t = forces.torque[i] - *w * (drag * j);
            if lambda > 0.0 {
                f = local_damping(f, *v + f * (0.5 * dt / m), lambda);
                t = local_damping(t, *w + t * (0.5 * dt / j), lambda);
            }
            *v += f * (dt / m);
            *w += t * (dt / j);
            *x += *v * dt;
        });
    for wall in walls.iter_mut() {
        wall.position_m += wall.velocity_m_per_s * dt;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn local_damping_reduces_force_along_motion_only() {
        let f = local_damping(DVec3::new(1.0, -2.0, 3.0), DVec3::new(1.0, 1.0, 0.0), 0.2);
        assert_eq!(f, DVec3::new(0.8, -2.4, 3.0));
    }
}
