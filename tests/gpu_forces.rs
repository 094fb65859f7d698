//! GPU forces stage against the CPU reference on a compacted packing (SPEC §11 parity):
//! one force evaluation from the same state.

mod common;

use glam::DVec3;
use tabletdem::engine::cpu;
use tabletdem::engine::gpu::forces::{round_to_gpu_state, GpuForces};
use tabletdem::engine::gpu::Gpu;
use tabletdem::protocol::compaction::load_to_target;
use tabletdem::protocol::packing::generate_packing;

fn gpu() -> Option<Gpu> {
    let gpu = Gpu::new().expect("opening the adapter");
    if gpu.is_none() {
        if std::env::var("TABLETDEM_REQUIRE_GPU").is_ok_and(|v| v == "1") {
            panic!("no GPU adapter found and TABLETDEM_REQUIRE_GPU=1");
        }
        eprintln!("SKIPPED: no GPU adapter found (install mesa-vulkan-drivers for lavapipe)");
    }
    gpu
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
fn one_force_evaluation_on_a_compacted_5000_particle_packing_matches_the_cpu() {
    let Some(gpu) = gpu() else { return };
    // A PH101/CCS blend loaded to 100 MPa (mass scaling only to get there quickly).
    let setup = common::setup(
        r#"
        [formulation]
        components = [{ material = "PH101", count = 4500 }, { material = "CCS", count = 500 }]
        [compaction]
        mean_speed_m_per_s = 0.25
        target_pressure_mpa = 100
        [numerics]
        dt_s = 1e-6
        mass_scaling = 1e4
        output_interval_s = 1e-4
        "#,
    );
    let (packing, _) = generate_packing(&setup, false).unwrap();
    let mut sim = load_to_target(&setup, packing, false).unwrap();
    sim.params.dt_s = 1e-8;
    sim.params.mass_scaling = 1.0;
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
    let g = GpuForces::upload(&gpu, &before).unwrap();
    g.run(&gpu).unwrap();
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
