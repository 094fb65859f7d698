//! GPU forces stage against the CPU reference on a compacted packing (SPEC §11 parity):
//! one force evaluation from the same state.

mod common;

use glam::DVec3;
use tabletdem::engine::control::ControlState;
use tabletdem::engine::cpu;
use tabletdem::engine::gpu::simulation::{round_to_gpu_state, GpuSimulation};
use tabletdem::engine::Device;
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
