//! Engine throughput on a dense compacted packing (~10,000 PH101 spheres loaded to ~100 MPa
//! in the 1 mm die), in particle-steps per second: the CPU step and neighbour rebuild, the
//! whole GPU step (when an adapter exists) on the in-die state and on 1, 10 and 100 ejected
//! tablets side by side (10k, 100k, 1M particles) with a per-stage breakdown from timestamp
//! queries, the voxel porosity and the cumulative porosity maps (CPU and GPU). Results go
//! into docs/performance.md.
//!
//! The dense state is built once (packing, then loading with mass scaling) and cached under
//! target/bench-cache/; the timed steps use the article's dt = 1e-8 s without mass scaling.

use std::path::PathBuf;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use glam::{DVec2, DVec3};
use tabletdem::analysis::maps::porosity_maps;
use tabletdem::analysis::maps_gpu::porosity_maps_gpu;
use tabletdem::analysis::porosity::{voxel_porosity, Region};
use tabletdem::config::{Config, Setup};
use tabletdem::engine::gpu::{Gpu, GpuSimulation};
use tabletdem::engine::state::{
    die_walls, NeighbourEntry, NeighbourList, Particles, SimParams, DIE_WALL, UPPER_PUNCH,
};
use tabletdem::engine::Device;
use tabletdem::engine::Simulation;
use tabletdem::io::packing::{read_packing, write_packing};
use tabletdem::protocol::compaction::{compact, load_to_target};
use tabletdem::protocol::packing::{generate_packing, to_packed};

const N: u64 = 10_000;

fn setup() -> Setup {
    Config::from_toml(
        &format!(
            r#"
            name = "bench"
            [formulation]
            components = [{{ material = "PH101", count = {N} }}]
            [compaction]
            mean_speed_m_per_s = 0.25
            target_pressure_mpa = 100
            [numerics]
            dt_s = 1e-6
            mass_scaling = 1e4
            output_interval_s = 1e-4
            "#
        ),
        "bench",
    )
    .and_then(|c| c.validate())
    .expect("bench config")
}

/// The dense state: particles and the upper punch position.
fn dense_state(setup: &Setup) -> (Particles, f64) {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("target/bench-cache");
    let file = dir.join("dense-10k.csv");
    let punch = dir.join("dense-10k.punch");
    if let (Ok(spheres), Ok(z)) = (read_packing(&file), std::fs::read_to_string(&punch)) {
        let mut p = Particles::default();
        for s in &spheres {
            p.push(s.pos, s.radius_m, 0, setup.materials[0].density_kg_per_m3);
        }
        if let Ok(z) = z.trim().parse() {
            return (p, z);
        }
    }
    eprintln!(
        "building the dense 10k state (once; cached in {})",
        dir.display()
    );
    let (packing, _) = generate_packing(setup, &Device::Cpu, false).expect("packing");
    let sim = load_to_target(setup, packing, &Device::Cpu, false).expect("loading");
    std::fs::create_dir_all(&dir).expect("cache dir");
    write_packing(&file, &to_packed(&sim.particles, setup)).expect("cache");
    let z = sim.walls[UPPER_PUNCH].position_m;
    std::fs::write(&punch, format!("{z:e}")).expect("cache");
    (sim.particles, z)
}

/// The ejected 10k tablet, relaxed on the lower punch, with its contact histories (which a
/// packing file does not hold: without them the unloaded contacts would be re-loaded on the
/// plastic branch and the tablet would burst). Built at every run (a few minutes).
fn ejected_state(setup: &Setup) -> Simulation {
    eprintln!("building the ejected 10k tablet (compaction with mass scaling 10⁴)");
    let (packing, _) = generate_packing(setup, &Device::Cpu, false).expect("packing");
    compact(setup, packing, &Device::Cpu, false)
        .expect("compaction")
        .sim
}

/// `copies` copies of the ejected tablet side by side on the lower punch (a square grid,
/// 2.1 die radii apart, die and upper punch off), each with the tablet's contact list and
/// histories: a dense compacted state of any size, at rest.
fn tablets(tablet: &Simulation, params: SimParams, copies: usize) -> Simulation {
    let side = (copies as f64).sqrt().ceil() as usize;
    let pitch = 2.1 * tablet.walls[DIE_WALL].position_m;
    let n = tablet.particles.len();
    let (q, nl) = (&tablet.particles, &tablet.neighbours);
    let mut p = Particles::default();
    let mut list = NeighbourList {
        offsets: vec![0],
        ..Default::default()
    };
    let mut wall_history = Vec::with_capacity(copies * n);
    for k in 0..copies {
        let offset = DVec3::new(
            (k % side) as f64 - 0.5 * (side - 1) as f64,
            (k / side) as f64 - 0.5 * (side - 1) as f64,
            0.0,
        ) * pitch;
        for i in 0..n {
            let idx = p.len();
            p.push(q.pos[i] + offset, q.radius[i], q.material[i], 1.0);
            p.vel[idx] = q.vel[i];
            p.omega[idx] = q.omega[i];
            p.mass[idx] = q.mass[i];
            p.inertia[idx] = q.inertia[i];
            for e in nl.of(i) {
                list.entries.push(NeighbourEntry {
                    partner: e.partner + (k * n) as u32,
                    history: e.history,
                });
            }
            list.offsets.push(list.entries.len() as u32);
            list.ref_pos.push(nl.ref_pos[i] + offset);
            list.ref_radius.push(nl.ref_radius[i]);
            wall_history.push(tablet.wall_history[i]);
        }
    }
    Simulation {
        particles: p,
        walls: tablet.walls,
        wall_history,
        neighbours: list,
        grid: Default::default(),
        pairs: tablet.pairs.clone(),
        params,
        forces: Default::default(),
        wall_totals: Default::default(),
        time_s: 0.0,
        steps: 0,
    }
}

fn engine(c: &mut Criterion) {
    let setup = setup();
    let (particles, punch_z) = dense_state(&setup);
    let mut params = tabletdem::protocol::sim_params(&setup, 22.5e-6);
    params.dt_s = 1e-8;
    params.mass_scaling = 1.0;
    let mut walls = die_walls(setup.config.die.radius_m, punch_z);
    walls[UPPER_PUNCH].enabled = true;
    let mut sim = Simulation::new(particles.clone(), walls, setup.pairs.clone(), params);
    for _ in 0..20 {
        sim.step(); // create the contact histories
    }
    let d = sim.diagnostics();
    eprintln!(
        "dense state: {} particles, coordination {:.2}, pressure {:.1} MPa, {} list entries",
        sim.particles.len(),
        d.coordination,
        sim.wall_totals.force[UPPER_PUNCH].z / (std::f64::consts::PI * 1e-6) / 1e6,
        sim.neighbours.entries.len()
    );
    let mut g = c.benchmark_group("cpu_engine");
    g.sample_size(10);
    g.throughput(Throughput::Elements(sim.particles.len() as u64));
    g.bench_function("step_dense_10k", |b| b.iter(|| sim.step()));
    g.bench_function("rebuild_dense_10k", |b| b.iter(|| sim.rebuild()));
    g.finish();

    if let Ok(Some(gpu)) = tabletdem::engine::gpu::Gpu::new() {
        eprintln!(
            "GPU adapter: {} ({}), timestamp queries: {}",
            gpu.adapter.name, gpu.adapter.device_type, gpu.timestamps
        );
        let mut g = c.benchmark_group("gpu_engine");
        g.sample_size(10);
        let ejected = ejected_state(&setup);
        let cases: Vec<(String, usize)> = vec![
            ("step_in_die_10k".into(), 0),
            ("step_tablets_10k".into(), 1),
            ("step_tablets_100k".into(), 10),
            ("step_tablets_1m".into(), 100),
        ];
        for (name, copies) in cases {
            let state = if copies == 0 {
                sim.clone()
            } else {
                tablets(&ejected, sim.params, copies)
            };
            let n = state.particles.len();
            let mut gs = match GpuSimulation::upload(&gpu, &state, None, &Default::default()) {
                Ok(gs) => gs,
                Err(e) => {
                    eprintln!("GPU {name}: skipped ({e})");
                    continue;
                }
            };
            drop(state);
            // Whole steps (rebuild passes, forces, integrate, reduce, control), as runs do;
            // fewer per iteration for the larger states.
            let steps = (1_000_000 / n as u64).clamp(10, 100);
            gs.advance(&gpu, steps).expect("warm-up");
            if let Ok(Some(stages)) = gs.profile(&gpu, 50) {
                let total: f64 = stages.iter().map(|s| s.1).sum();
                let line: Vec<String> = stages
                    .iter()
                    .map(|(s, t)| format!("{s} {:.1}%", 100.0 * t / total))
                    .collect();
                eprintln!(
                    "GPU {name} ({n} particles): {total:.3e} s per step timed per dispatch, \
                     {} builds so far ({})",
                    gs.builds(),
                    line.join(", ")
                );
            }
            g.throughput(Throughput::Elements(steps * n as u64));
            g.bench_function(name, |b| {
                b.iter(|| {
                    gs.advance(&gpu, steps).expect("steps");
                    gpu.wait().expect("wait");
                })
            });
        }
        g.finish();
    } else {
        eprintln!("no GPU adapter: GPU benchmarks skipped");
    }

    let mut g = c.benchmark_group("analysis");
    g.sample_size(10);
    let top = sim.walls[UPPER_PUNCH].position_m;
    let region = Region::Cylinder {
        center_xy: DVec2::ZERO,
        radius_m: setup.config.die.radius_m,
        z0_m: 0.0,
        z1_m: top,
    };
    let pos: Vec<DVec3> = sim.particles.pos.clone();
    let rad = sim.particles.radius.clone();
    g.bench_function("voxel_porosity_2um_dense_10k", |b| {
        b.iter(|| voxel_porosity(&pos, &rad, &region, 2e-6))
    });
    // Cumulative porosity maps (SPEC §10.3) of a 400 × 400 × 200-voxel cuboid at mid-height.
    let centre = DVec3::new(0.0, 0.0, top / 2.0);
    let half = DVec3::new(400e-6, 400e-6, 200e-6);
    let (min, max) = (centre - half, centre + half);
    g.bench_function("porosity_maps_cpu_400x400x200", |b| {
        b.iter(|| porosity_maps(&pos, &rad, min, max, 2e-6))
    });
    if let Ok(Some(gpu)) = Gpu::new() {
        g.bench_function("porosity_maps_gpu_400x400x200", |b| {
            b.iter(|| porosity_maps_gpu(&gpu, &pos, &rad, min, max, 2e-6).expect("GPU maps"))
        });
    }
    g.finish();
}

criterion_group!(benches, engine);
criterion_main!(benches);
