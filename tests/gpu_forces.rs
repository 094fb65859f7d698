//! GPU forces stage against the CPU reference on a compacted packing (SPEC §11 parity):
//! one force evaluation from the same state.

mod common;

use glam::DVec3;
use tabletdem::engine::control::ControlState;
use tabletdem::engine::cpu;
use tabletdem::engine::gpu::simulation::{round_to_gpu_state, GpuSimulation};
use tabletdem::engine::{Device, Simulation};
use tabletdem::protocol::compaction::load_to_target;
use tabletdem::protocol::packing::generate_packing;

#[test]
fn double_single_positions_move_by_sub_ulp_steps_through_the_integrate_stage() {
    let Some(gpu) = common::gpu() else { return };
    // SPEC §5: z = 1.5 mm at 1 mm/s with dt = 1e-8 s advances 1e-11 m a step, below one f32
    // ulp (1.2e-10 m); after 100,000 steps the particle must have moved 1e-6 m.
    let mut p = tabletdem::engine::state::Particles::default();
    p.push(DVec3::new(0.0, 0.0, 1.5e-3), 40e-6, 0, 1561.0);
    p.vel[0] = DVec3::new(0.0, 0.0, 1e-3);
    let m = common::material(1e4, 1.4e5, 1e3, 0.999, 2e3, 0.0, 0.41);
    let sim = common::simulation(p, common::no_walls(), m, common::bare_params(1e-8));
    let g = GpuSimulation::upload(&gpu, &sim, None, &ControlState::default()).unwrap();
    g.raw_steps(&gpu, 100_000).unwrap();
    let (pos, vel) = g.read_motion(&gpu).unwrap();
    let moved = pos[0].z - (1.5e-3f32 as f64);
    assert!((moved - 1e-6).abs() <= 1e-4 * 1e-6, "moved {moved:e} m");
    assert_eq!(vel[0].z, 1e-3f32 as f64);
}

fn rms_relative(a: &[DVec3], b: &[DVec3]) -> f64 {
    let num: f64 = a
        .iter()
        .zip(b)
        .map(|(x, y)| (*x - *y).length_squared())
        .sum();
    let den: f64 = b.iter().map(|y| y.length_squared()).sum();
    (num / den).sqrt()
}

#[test]
fn forces_and_steps_on_a_compacted_5000_particle_packing_match_the_cpu() {
    let Some(gpu) = common::gpu() else { return };
    // A PH101/CCS blend loaded to 100 MPa (mass scaling only to get there quickly).
    let setup = common::setup(&common::fast_tablet_toml(
        r#"{ material = "PH101", count = 4500 }, { material = "CCS", count = 500 }"#,
        1e-3,
        "",
        "",
    ));
    let (packing, _) = generate_packing(&setup, &Device::Cpu, false).unwrap();
    let mut sim = load_to_target(&setup, packing, &Device::Cpu, false).unwrap();
    // Small steps (mass scaling kept from the loading, so the state stays quiet) and a
    // fresh list, valid for the steps below.
    sim.params.dt_s = 1e-8;
    sim.rebuild();
    // Both engines start from the state the GPU can hold (f32 radii, double-single
    // positions): the comparison measures f32 against f64 arithmetic.
    round_to_gpu_state(&mut sim);
    let before = sim.clone();
    cpu::forces(
        &sim.particles,
        &mut sim.neighbours,
        &mut sim.wall_history,
        &sim.walls,
        &sim.pairs,
        &sim.params,
        &mut sim.forces,
    );
    let g = GpuSimulation::upload(&gpu, &before, None, &ControlState::default()).unwrap();
    g.forces(&gpu).unwrap();
    let out = g.read(&gpu).unwrap();

    // Identical contact sets (pairs and walls).
    let cpu_set: Vec<bool> = sim
        .neighbours
        .entries
        .iter()
        .map(|e| e.history.active)
        .collect();
    let gpu_set: Vec<bool> = out.entries.iter().map(|e| e.active != 0).collect();
    assert_eq!(cpu_set.len(), gpu_set.len());
    let contacts = cpu_set.iter().filter(|a| **a).count();
    assert!(
        contacts > 20_000,
        "{contacts} contact entries: a dense packing"
    );
    assert_eq!(cpu_set, gpu_set, "pair contact sets differ");
    let cpu_walls: Vec<bool> = sim
        .wall_history
        .iter()
        .flat_map(|w| w.iter().map(|h| h.active))
        .collect();
    let gpu_walls: Vec<bool> = out.wall_hist.iter().map(|e| e.active != 0).collect();
    assert_eq!(cpu_walls, gpu_walls, "wall contact sets differ");

    // Per-particle force and torque RMS relative difference ≤ 1e-4 (f32 has 6e-8).
    let f_err = rms_relative(&out.force, &sim.forces.force);
    let t_err = rms_relative(&out.torque, &sim.forces.torque);
    eprintln!(
        "forces: RMS relative difference {f_err:e}, torques {t_err:e}, {contacts} contact entries"
    );
    assert!(f_err <= 1e-4, "force RMS relative difference {f_err:e}");
    assert!(t_err <= 1e-4, "torque RMS relative difference {t_err:e}");
    // The reduce stage: wall totals and contact counts against the CPU's, and the same
    // bits on a second run (fixed summation order).
    let red = g.reduce(&gpu).unwrap();
    assert_eq!(g.reduce(&gpu).unwrap(), red, "reduce is deterministic");
    let cpu_red = cpu::reduce(&sim.forces);
    for w in 0..3 {
        let f = DVec3::new(
            red.wall[w][0] as f64,
            red.wall[w][1] as f64,
            red.wall[w][2] as f64,
        );
        let want = cpu_red.force[w];
        assert!(
            (f - want).length() <= 1e-4 * want.length() + 1e-12,
            "wall {w}: {f} vs {want}"
        );
        assert_eq!(
            red.wall[w][3] as u32, cpu_red.contacts[w],
            "wall {w} contacts"
        );
    }
    assert!(
        cpu_red.contacts.iter().all(|&c| c > 100),
        "{:?}",
        cpu_red.contacts
    );
    let radial = red.die_radial as f64;
    assert!((radial - cpu_red.die_radial_n).abs() <= 1e-4 * cpu_red.die_radial_n);

    // 200 full steps on both engines from the same state (the list stays valid: particles
    // move far less than half the skin at dt = 1e-8 s).
    let steps = 200;
    let mut cpu_sim = before.clone();
    let builds = cpu_sim.neighbours.builds;
    for _ in 0..steps {
        cpu_sim.step();
    }
    assert_eq!(
        cpu_sim.neighbours.builds, builds,
        "no rebuild within the test"
    );
    let stepper = GpuSimulation::upload(&gpu, &before, None, &ControlState::default()).unwrap();
    stepper.raw_steps(&gpu, steps).unwrap();
    let (pos, _) = stepper.read_motion(&gpu).unwrap();
    let moved_gpu: Vec<DVec3> = pos
        .iter()
        .zip(&before.particles.pos)
        .map(|(a, b)| *a - *b)
        .collect();
    let moved_cpu: Vec<DVec3> = cpu_sim
        .particles
        .pos
        .iter()
        .zip(&before.particles.pos)
        .map(|(a, b)| *a - *b)
        .collect();
    let x_err = rms_relative(&moved_gpu, &moved_cpu);
    eprintln!("after {steps} steps: displacement RMS relative difference {x_err:e}");
    // The displacement inherits at most the force stage's relative error (6e-5 measured,
    // bound 1e-4); the velocity part is exact up to f32 rounding.
    assert!(
        x_err <= 1e-4,
        "displacement RMS relative difference {x_err:e}"
    );
    // Largest displacement since the build, as the rebuild criterion sees it.
    let d_gpu = stepper.reduce(&gpu).unwrap().max_displacement as f64;
    let d_cpu = cpu::max_displacement(&cpu_sim.particles, &cpu_sim.neighbours);
    assert!(
        (d_gpu - d_cpu).abs() <= 1e-4 * d_cpu + 1e-12,
        "max displacement {d_gpu:e} vs {d_cpu:e}"
    );
    // Both copies of every contact carry the same history on the GPU (canonical order).
    let nl = &before.neighbours;
    for i in 0..before.particles.len() {
        for k in nl.offsets[i] as usize..nl.offsets[i + 1] as usize {
            let j = out.entries[k].partner as usize;
            let back = (nl.offsets[j] as usize..nl.offsets[j + 1] as usize)
                .find(|&m| out.entries[m].partner as usize == i)
                .expect("both directions stored");
            let (a, b) = (&out.entries[k], &out.entries[back]);
            assert_eq!(
                (
                    a.active,
                    a.delta_max.to_bits(),
                    a.delta0.to_bits(),
                    a.shear.map(f32::to_bits)
                ),
                (
                    b.active,
                    b.delta_max.to_bits(),
                    b.delta0.to_bits(),
                    b.shear.map(f32::to_bits)
                ),
                "histories of {i}–{j} differ"
            );
        }
    }
}

/// A sphere pressed on the floor (elastic wall law, Fn = kp·δ = 2 N) slides at 1 mm/s with
/// its tangential spring loaded to 0.4 N, below the Coulomb cap (μ·Fn = 0.87 N): at
/// dt = 1e-8 s each step adds ks·v·dt = 2e-8 N, two thirds of one f32 ulp of the spring
/// (3e-8 N). Mass scaling 1e16 keeps the slip constant to 1e-8 relative over the run.
fn loaded_sliding_sphere() -> Simulation {
    let (r, overlap) = (40e-6, 2e-6);
    let mut p = tabletdem::engine::state::Particles::default();
    p.push(DVec3::new(0.0, 0.0, r - overlap), r, 0, 1561.0);
    p.vel[0] = DVec3::new(1e-3, 0.0, 0.0);
    let m = common::material(1e5, 1e6, 1e3, 0.999, 2e3, 0.0, 0.41);
    let mut walls = common::no_walls();
    walls[0].enabled = true;
    let mut params = common::bare_params(1e-8);
    params.mass_scaling = 1e16;
    let mut sim = common::simulation(p, walls, m, params);
    sim.wall_history[0][0].shear = DVec3::new(-0.4, 0.0, 0.0);
    sim.wall_history[0][0].active = true;
    sim
}

#[test]
fn a_loaded_spring_accumulates_sub_ulp_increments_on_the_gpu_as_on_the_cpu() {
    let Some(gpu) = common::gpu() else { return };
    // Issue 23: 10⁵ steps at dt = 1e-8 s grow the spring by 2e-3 N; an f32 spring rounds
    // every increment to one ulp and gains 3e-3 N (2.4e-3 relative off).
    let steps = 100_000;
    let mut cpu_sim = loaded_sliding_sphere();
    round_to_gpu_state(&mut cpu_sim);
    let start = cpu_sim.clone();
    for _ in 0..steps {
        cpu_sim.step();
    }
    let g = GpuSimulation::upload(&gpu, &start, None, &ControlState::default()).unwrap();
    g.raw_steps(&gpu, steps).unwrap();
    let out = g.read(&gpu).unwrap();
    let want = cpu_sim.wall_history[0][0].shear;
    assert!(
        (want.x + 0.402).abs() < 1e-5,
        "the CPU spring grew by ks·v·t: {want}"
    );
    let got = out.wall_hist[0].history().shear;
    let spring_err = (got - want).length() / want.length();
    // The floor's reaction (the tangential force with the normal one) of the last step.
    let (f_got, f_want) = (out.wall_force[0], cpu_sim.forces.wall_force[0][0]);
    let force_err = (f_got - f_want).length() / f_want.length();
    eprintln!("spring GPU {got} CPU {want}: {spring_err:e} relative; force {force_err:e}");
    assert!(spring_err <= 1e-4, "spring {got} vs {want}: {spring_err:e}");
    assert!(
        force_err <= 1e-4,
        "force {f_got} vs {f_want}: {force_err:e}"
    );
}

#[test]
fn a_slow_separation_on_the_adhesive_branch_gives_the_cpu_force_at_every_step() {
    let Some(gpu) = common::gpu() else { return };
    // Issue 23: two equal spheres (r = 40 µm, r* = 40 µm) loaded to δmax = 4 µm, now at
    // δ = 2.3 µm and separating at 1e-5 m/s through the adhesive region: at the first step
    // Luding's "still separating" branch (δ < δprev, F = −kc·δ, the history moved onto it),
    // then attractive on the new k2 line. At dt = 1e-8 s a step takes 1e-13 m off δ, less
    // than one f32 ulp of 2.3 µm (2.3e-13 m), for 2,000 steps.
    let (r, overlap, dt) = (40e-6, 2.3e-6, 1e-8);
    let (k1, kp, kc, phi_f) = (1e4, 5e4, 1e3, 0.2);
    let mut p = tabletdem::engine::state::Particles::default();
    p.push(DVec3::ZERO, r, 0, 1561.0);
    p.push(DVec3::new(2.0 * r - overlap, 0.0, 0.0), r, 0, 1561.0);
    p.vel[1] = DVec3::new(1e-5, 0.0, 0.0);
    let m = common::material(k1, kp, kc, phi_f, 2e3, 0.0, 0.41);
    let mut params = common::bare_params(dt);
    params.mass_scaling = 1e16;
    let mut sim = common::simulation(p, common::no_walls(), m, params);
    let (delta_max, r_star) = (4e-6, r);
    let lim = kp / (kp - k1) * phi_f * r_star;
    let k2 = k1 + (kp - k1) * delta_max / lim;
    assert_eq!(
        sim.neighbours.entries.len(),
        2,
        "one pair, listed from both sides"
    );
    for e in &mut sim.neighbours.entries {
        e.history.active = true;
        e.history.normal.delta_max = delta_max;
        e.history.normal.delta0 = ((1.0 - k1 / k2) * delta_max).min(phi_f * r_star);
        e.history.normal.delta_prev = overlap + 1e-13;
    }
    round_to_gpu_state(&mut sim);
    let g = GpuSimulation::upload(&gpu, &sim, None, &ControlState::default()).unwrap();
    let (mut worst, mut on_limit) = (0.0f64, 0);
    for step in 0..2000 {
        sim.step();
        g.raw_steps(&gpu, 1).unwrap();
        let got = g.read(&gpu).unwrap().force[0];
        let want = sim.forces.force[0];
        let delta = sim.neighbours.entries[0].history.normal.delta_prev;
        assert!(want.x > 0.0, "step {step}: the pair attracts: {want}");
        if (want.x - kc * delta).abs() <= 1e-9 * want.x {
            on_limit += 1;
        }
        let err = (got - want).length() / want.length();
        worst = worst.max(err);
        assert!(err <= 1e-4, "step {step}: GPU {got} CPU {want}: {err:e}");
    }
    eprintln!(
        "largest relative force difference over 2,000 steps: {worst:e}; {on_limit} steps on F = −kc·δ"
    );
    // The moved history (a new δmax, so a new k2) puts the pair back on the k2 line, which
    // it then follows inside the adhesive region: the limit is met at the first step.
    assert!(on_limit >= 1, "{on_limit} steps on the separating branch");
}

#[test]
fn a_growth_far_below_one_ulp_of_the_radius_accumulates_on_the_gpu() {
    let Some(gpu) = common::gpu() else { return };
    // Issue 23: a lone wetted PH101 sphere (r = 40 µm, fw = 1) swollen 2,000 times with an
    // interval that makes each growth f − 1 = 1e-8, a sixth of one f32 ulp of 1: a factor
    // 1 + 1e-8 rounds to 1 in f32, so an f32 radius would not grow at all; the CPU's grows
    // by 2e-5 (relative).
    use tabletdem::engine::state::SwellStep;
    use tabletdem::physics::swelling::{growth_factor, SwellingMaterial};
    let material = SwellingMaterial {
        solid_density_kg_per_m3: 1561.0,
        q_max: 1.45,
        diffusion_m2_per_s: 396.39e-12,
    };
    let r = 40e-6;
    let mut p = tabletdem::engine::state::Particles::default();
    p.push(DVec3::new(0.0, 0.0, 1e-3), r, 0, 1561.0);
    let m = common::material(1e4, 1.4e5, 1e3, 0.999, 2e3, 0.0, 0.41);
    let mut sim = common::simulation(p, common::no_walls(), m, common::bare_params(1e-8));
    round_to_gpu_state(&mut sim);
    let per_second = growth_factor(r, r, 1.0, 1.0, &material, 1000.0) - 1.0;
    let step = SwellStep {
        materials: &[material],
        water_density_kg_per_m3: 1000.0,
        front_z_m: 0.0,
        interval_s: 1e-8 / per_second,
        contact_point: tabletdem::physics::geometry::ContactPoint::Radical,
    };
    let mut g = GpuSimulation::upload(&gpu, &sim, None, &ControlState::default()).unwrap();
    let (r0, m0) = (sim.particles.radius[0], sim.particles.mass[0]);
    for _ in 0..2000 {
        cpu::swell(&mut sim.particles, &sim.neighbours, &sim.walls, &step);
        g.swell(&gpu, &step).unwrap();
    }
    let mut out = sim.clone();
    g.download(&gpu, &mut out).unwrap();
    let (want, got) = (sim.particles.radius[0] - r0, out.particles.radius[0] - r0);
    eprintln!("radius growth: GPU {got:e} m, CPU {want:e} m");
    assert!(
        (want / r0 - 2e-5).abs() < 1e-8,
        "the CPU grew by {want:e} m"
    );
    assert!(
        (got - want).abs() <= 1e-3 * want,
        "GPU {got:e} m, CPU {want:e} m"
    );
    // Mass and inertia follow the radius: m ∝ r³ (f32, 1e-6 relative).
    let mass = out.particles.mass[0];
    assert!(
        (mass / sim.particles.mass[0] - 1.0).abs() <= 1e-6,
        "mass {mass:e} against {:e} (dry {m0:e})",
        sim.particles.mass[0]
    );
    assert!(
        (out.particles.inertia[0] / sim.particles.inertia[0] - 1.0).abs() <= 1e-6,
        "inertia"
    );
}
