//! What a state looks like, for the outputs: the touching pairs with their normal forces,
//! contact statistics, and the ParaView frame of a state (compaction and disintegration
//! alike).

use crate::engine::Simulation;
use crate::io::vtu::ParticleFrame;
use crate::physics::geometry::equivalent_radius;
use crate::physics::luding::luding_normal_force;
use crate::physics::swelling::{uptake, SwellingMaterial};

/// Calls `visit(i, j, |Fn|)` for every touching pair i < j of a state, with the normal
/// force from the contact's history (the law evaluated without advancing it).
fn touching_pairs(sim: &Simulation, mut visit: impl FnMut(usize, usize, f64)) {
    let p = &sim.particles;
    let nl = &sim.neighbours;
    if nl.offsets.len() != p.len() + 1 {
        return;
    }
    for i in 0..p.len() {
        for e in nl.of(i) {
            let j = e.partner as usize;
            if j <= i {
                continue;
            }
            let d = (p.pos[j] - p.pos[i]).length();
            let overlap = p.radius[i] + p.radius[j] - d;
            if overlap < 0.0 {
                continue;
            }
            let law = &sim.pairs.pair(p.material[i], p.material[j]).luding;
            let r_star = equivalent_radius(p.radius[i], p.radius[j]);
            let mut h = e.history.normal;
            visit(
                i,
                j,
                luding_normal_force(overlap, r_star, law, &mut h).abs(),
            );
        }
    }
}

/// Contact statistics of a state: mean and largest interparticle normal force (N) over the
/// touching pairs, from each contact's history (the law evaluated without advancing it).
pub fn normal_force_stats(sim: &Simulation) -> (f64, f64) {
    let (mut sum, mut max, mut count) = (0.0, 0.0f64, 0usize);
    touching_pairs(sim, |_, _, f| {
        sum += f;
        max = max.max(f);
        count += 1;
    });
    (if count > 0 { sum / count as f64 } else { 0.0 }, max)
}

/// A ParaView frame of a state at `time_s`; `swelling` (the materials' swelling properties
/// and the water density) gives each particle's uptake Q, which is 1 without it (dry).
pub fn particle_frame(
    sim: &Simulation,
    time_s: f64,
    swelling: Option<(&[SwellingMaterial], f64)>,
) -> ParticleFrame {
    let p = &sim.particles;
    let n = p.len();
    let mut contacts = vec![0u32; n];
    let mut normal_force_n = vec![0.0; n];
    touching_pairs(sim, |i, j, f| {
        contacts[i] += 1;
        contacts[j] += 1;
        normal_force_n[i] += f;
        normal_force_n[j] += f;
    });
    let uptake_q = (0..n)
        .map(|i| {
            swelling.map_or(1.0, |(m, water)| {
                uptake(
                    p.radius[i],
                    p.radius_dry[i],
                    &m[p.material[i] as usize],
                    water,
                )
            })
        })
        .collect();
    ParticleFrame {
        time_s,
        pos: p.pos.clone(),
        radius_m: p.radius.clone(),
        radius_dry_m: p.radius_dry.clone(),
        material: p.material.clone(),
        wetted: p.wetted.clone(),
        uptake_q,
        contacts,
        normal_force_n,
    }
}
