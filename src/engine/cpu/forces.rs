//! Stage 3, `forces`: one task per particle gathers over its neighbour list and the walls.
//! Each pair is evaluated in canonical order (smaller id as body a), so both copies of a
//! contact see bitwise-identical inputs: exact action–reaction and identical histories
//! without atomics (SPEC §11). The stage first packs what it reads of every particle
//! (position, radius, velocity, spin, id, material) into one array, so that a partner is
//! one and a half cache lines, not six arrays, and one bounds check, not seven.

use glam::DVec3;
use rayon::prelude::*;

use crate::engine::state::{
    Kinematics, NeighbourEntry, NeighbourList, Particles, SimParams, StepForces, Walls, NUM_WALLS,
};
use crate::physics::contact::{pair_contact, wall_contact, Body, ContactHistory};
use crate::physics::params::PairTable;

/// Computes every particle's force, torque and per-wall reaction, updating the contact
/// histories in `list` and `wall_history`.
pub fn forces(
    particles: &Particles,
    list: &mut NeighbourList,
    wall_history: &mut [[ContactHistory; NUM_WALLS]],
    walls: &Walls,
    pairs: &PairTable,
    params: &SimParams,
    out: &mut StepForces,
) {
    let n = particles.len();
    out.force.resize(n, DVec3::ZERO);
    out.torque.resize(n, DVec3::ZERO);
    out.wall_force.resize(n, [DVec3::ZERO; NUM_WALLS]);
    out.contact_n.resize(n, 0.0);
    let kin = &mut out.kinematics;
    kin.resize(n, Kinematics::default());
    kin.par_iter_mut().enumerate().for_each(|(i, k)| {
        *k = Kinematics {
            pos: particles.pos[i],
            radius_m: particles.radius[i],
            vel: particles.vel[i],
            omega: particles.omega[i],
            id: particles.id[i],
            material: particles.material[i],
        }
    });
    let kin = &out.kinematics;
    let slices = split_csr_mut(&mut list.entries, &list.offsets);
    slices
        .into_par_iter()
        .zip(wall_history.par_iter_mut())
        .zip(out.force.par_iter_mut())
        .zip(out.torque.par_iter_mut())
        .zip(
            out.wall_force
                .par_iter_mut()
                .zip(out.contact_n.par_iter_mut()),
        )
        .enumerate()
        .for_each(
            |(i, ((((entries, walls_h), f_out), t_out), (wf_out, c_out)))| {
                let got =
                    particle_forces(i, particles, kin, entries, walls_h, walls, pairs, params);
                *f_out = got.force;
                *t_out = got.torque;
                *wf_out = got.reactions;
                *c_out = got.contact_n;
            },
        );
}

/// What the forces stage gives one particle.
struct ParticleForces {
    force: DVec3,
    torque: DVec3,
    /// Its reaction on each wall.
    reactions: [DVec3; NUM_WALLS],
    /// Σ |contact force| over its particle and wall contacts (N).
    contact_n: f64,
}

fn body(k: &Kinematics) -> Body {
    Body {
        radius_m: k.radius_m,
        velocity: k.vel,
        angular_velocity: k.omega,
    }
}

/// Force and torque on particle `i`, its reactions on the walls and its summed contact
/// force magnitudes.
#[allow(clippy::too_many_arguments)]
fn particle_forces(
    i: usize,
    p: &Particles,
    kin: &[Kinematics],
    entries: &mut [NeighbourEntry],
    wall_h: &mut [ContactHistory; NUM_WALLS],
    walls: &Walls,
    pairs: &PairTable,
    params: &SimParams,
) -> ParticleForces {
    let mut force = params.gravity * p.mass[i];
    let mut torque = DVec3::ZERO;
    let mut contact_n = 0.0;
    for e in entries.iter_mut() {
        let (own, other) = (&kin[i], &kin[e.partner as usize]);
        let i_is_a = own.id < other.id;
        let (a, b) = if i_is_a { (own, other) } else { (other, own) };
        let rel = b.pos - a.pos;
        let reach = a.radius_m + b.radius_m;
        if rel.length_squared() > reach * reach {
            // A candidate out of contact: no force, and any history is deleted.
            if e.history.active {
                e.history = ContactHistory::default();
            }
            continue;
        }
        let params_ab = pairs.pair(a.material, b.material);
        if let Some(c) = pair_contact(
            rel,
            &body(a),
            &body(b),
            params_ab,
            &mut e.history,
            params.dt_s,
            params.contact_point,
        ) {
            contact_n += c.force_a.length();
            if i_is_a {
                force += c.force_a;
                torque += c.torque_a;
            } else {
                force -= c.force_a;
                torque += c.torque_b;
            }
        }
    }
    let mut reactions = [DVec3::ZERO; NUM_WALLS];
    let k = &kin[i];
    let own = body(k);
    for (w, wall) in walls.iter().enumerate() {
        let Some((overlap, normal)) = wall.overlap(k.pos, k.radius_m) else {
            wall_h[w] = ContactHistory::default();
            continue;
        };
        if let Some(c) = wall_contact(
            overlap,
            normal,
            &own,
            wall.velocity(),
            pairs.wall(k.material),
            params.wall_law,
            &mut wall_h[w],
            params.dt_s,
            params.contact_point,
        ) {
            force += c.force;
            torque += c.torque;
            contact_n += c.force.length();
            reactions[w] = -c.force;
        }
    }
    ParticleForces {
        force,
        torque,
        reactions,
        contact_n,
    }
}

/// Splits CSR entries into one mutable slice per row.
fn split_csr_mut<'a, T>(mut entries: &'a mut [T], offsets: &[u32]) -> Vec<&'a mut [T]> {
    let mut rows = Vec::with_capacity(offsets.len().saturating_sub(1));
    for w in offsets.windows(2) {
        let (row, rest) = entries.split_at_mut((w[1] - w[0]) as usize);
        rows.push(row);
        entries = rest;
    }
    rows
}
