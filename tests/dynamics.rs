//! Analytic checks of the CPU engine's dynamics (SPEC §13): an elastic collision conserves
//! energy, a sphere on a punch settles at the analytic overlap.

mod common;

use common::*;
use glam::DVec3;
use tabletdem::engine::state::{die_walls, Particles, LOWER_PUNCH};
use tabletdem::physics::timestep::critical_time_step;

fn kinetic(p: &Particles) -> f64 {
    (0..p.len())
        .map(|i| {
            0.5 * p.mass[i] * p.vel[i].length_squared()
                + 0.5 * p.inertia[i] * p.omega[i].length_squared()
        })
        .sum()
}

#[test]
fn undamped_frictionless_elastic_collision_conserves_energy() {
    // φf = 0 makes the Luding law linear elastic with stiffness kp (δlim = δ0 = 0).
    let m = material(1e4, 1.4e5, 1e3, 0.0, 0.0, 0.0, 0.41);
    let mut p = Particles::default();
    let r = 40e-6;
    // 0.1 µm apart, closing at 0.8 m/s.
    let half = 0.5 * (1.8 * r + 0.1e-6);
    p.push(DVec3::new(-half, 0.0, 0.0), r, 0, 1561.0);
    p.push(DVec3::new(half, 0.0, 0.0), 0.8 * r, 0, 1561.0);
    p.vel[0] = DVec3::new(0.5, 0.0, 0.0);
    p.vel[1] = DVec3::new(-0.3, 0.0, 0.0);
    let before = kinetic(&p);
    let momentum = p.mass[0] * p.vel[0] + p.mass[1] * p.vel[1];
    let reduced = p.mass[0] * p.mass[1] / (p.mass[0] + p.mass[1]);
    // Contact duration is π·sqrt(m*/kp); resolve it with 2000 steps.
    let contact_time = critical_time_step(reduced, 1.4e5);
    let dt = contact_time / 2000.0;
    let mut sim = simulation(p, no_walls(), m, bare_params(dt));
    let mut touched = false;
    for _ in 0..20_000 {
        sim.step();
        let d = sim.diagnostics();
        touched |= d.contacts > 0;
        if touched && d.contacts == 0 {
            break;
        }
    }
    assert!(touched, "the spheres must collide");
    let after = kinetic(&sim.particles);
    let err = (after - before).abs() / before;
    // Leapfrog is symplectic: with the contact resolved by 2000 steps the energy error of
    // the whole collision is O((dt/tc)²) ≈ 1e-7.
    assert!(err < 1e-6, "relative energy change {err:e}");
    let p = &sim.particles;
    let m_after = p.mass[0] * p.vel[0] + p.mass[1] * p.vel[1];
    assert!((m_after - momentum).length() < 1e-12 * momentum.length().max(1e-30) + 1e-24);
    assert!(p.vel[0].x < 0.0 && p.vel[1].x > 0.0, "they bounce back");
}

#[test]
fn sphere_resting_on_a_punch_reaches_the_analytic_overlap() {
    let kp = 1.4e5;
    let m = material(1e4, kp, 1e3, 0.999, 2e3, 2e-4, 0.41);
    let mut p = Particles::default();
    let r = 40e-6;
    p.push(DVec3::new(0.0, 0.0, r * 1.05), r, 0, 1561.0);
    let mass = p.mass[0];
    let mut params = bare_params(0.1 * critical_time_step(mass, kp));
    let g = 9.81;
    params.gravity = DVec3::new(0.0, 0.0, -g);
    params.local_damping = 0.2;
    let mut walls = die_walls(1e-3, 1.0);
    walls[LOWER_PUNCH].position_m = 0.0;
    let mut sim = simulation(p, walls, m, params);
    for _ in 0..400_000 {
        sim.step();
    }
    // Elastic wall law: kp·δ = m·g.
    let want = mass * g / kp;
    let overlap = r - sim.particles.pos[0].z;
    assert!(
        ((overlap - want) / want).abs() < 1e-6,
        "overlap {overlap:e} m vs m·g/kp = {want:e} m"
    );
    assert!(sim.particles.vel[0].length() < 1e-9);
    let reaction = -sim.wall_totals.force[LOWER_PUNCH].z;
    assert!(((reaction - mass * g) / (mass * g)).abs() < 1e-6);
}

#[test]
fn removing_a_far_sphere_leaves_the_others_stepping_bitwise() {
    // Spheres 0 and 2, side by side in a die narrower than two diameters, press on each
    // other and on the die wall and slide along it (normal, tangential and wall histories);
    // sphere 1, between them in index order, flies up the axis and, moving a skin's width
    // every few steps, makes the full simulation rebuild its list often. Carried off
    // (`Simulation::keeping`), the other two must step on exactly as before: same
    // positions, velocities and histories, bit for bit, whatever the rebuilds.
    let m = material(1e4, 1.4e5, 1e3, 0.9, 2e3, 2e-4, 0.41);
    let mut p = Particles::default();
    let r = 40e-6;
    p.push(DVec3::new(-0.99 * r, 0.0, 0.0), r, 0, 1561.0);
    p.push(DVec3::new(0.0, 0.0, 1e-3), 0.9 * r, 0, 1561.0);
    p.push(DVec3::new(0.99 * r, 0.0, 0.0), r, 0, 1561.0);
    p.vel[0] = DVec3::new(0.0, 0.02, 0.0);
    p.vel[1] = DVec3::new(0.0, 0.0, 2.0);
    p.vel[2] = DVec3::new(0.0, -0.02, 0.0);
    let mut walls = die_walls(1.98 * r, 1.0);
    walls[LOWER_PUNCH].enabled = false;
    let dt = 0.05 * critical_time_step(0.5 * p.mass[0], 1.4e5);
    let mut full = simulation(p, walls, m, bare_params(dt));
    for _ in 0..100 {
        full.step();
    }
    let mut kept = full.keeping(&[true, false, true]);
    assert_eq!(kept.particles.len(), 2);
    assert_eq!(kept.particles.id, vec![0, 1]);
    let pair_history = |s: &tabletdem::engine::Simulation, partner: u32| {
        s.neighbours
            .of(0)
            .iter()
            .find(|e| e.partner == partner)
            .map(|e| e.history)
            .expect("the pair's entry")
    };
    assert_eq!(pair_history(&kept, 1), pair_history(&full, 2));
    assert!(
        kept.neighbours.entries.iter().all(|e| e.partner < 2),
        "no entry names a removed sphere"
    );
    let builds = full.neighbours.builds;
    for _ in 0..3000 {
        full.step();
        kept.step();
    }
    assert!(
        full.neighbours.builds > builds + 10,
        "the flying sphere makes the full simulation rebuild ({} builds)",
        full.neighbours.builds - builds
    );
    for (a, b) in [(0, 0), (2, 1)] {
        assert_eq!(full.particles.pos[a], kept.particles.pos[b]);
        assert_eq!(full.particles.vel[a], kept.particles.vel[b]);
        assert_eq!(full.particles.omega[a], kept.particles.omega[b]);
        assert_eq!(full.wall_history[a], kept.wall_history[b]);
    }
    let h = pair_history(&kept, 1);
    assert_eq!(h, pair_history(&full, 2));
    assert!(h.active, "the pair still presses");
    assert!(
        h.shear.length() > 0.0 && kept.wall_history[0][2].shear.length() > 0.0,
        "the pair and the die wall hold loaded tangential springs"
    );
}
