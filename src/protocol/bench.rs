//! `tabletdem bench`: engine throughput in particle-steps per second against the particle
//! count, on the CPU engine and on a GPU, with the GPU's per-stage times from timestamp
//! queries (issue 9). Results go into `docs/performance.md`.
//!
//! The state is a dense lattice tablet ([`lattice_tablet`]), built in milliseconds at any
//! size, so that the ladder reaches 10⁶ particles and beyond without a packing and a
//! compaction (hours at that size on a CPU). Its list is as long as a compacted tablet's
//! (10–12 entries a sphere, against the 13.4 of the 10,000-sphere PH101 tablet at 100 MPa)
//! and most of it is loaded contacts, so a step costs what a compaction step costs; its
//! particles are stored shuffled (a random order, as insertion makes it), in the spatial
//! order the packing stage stores, or layer by layer.

use std::f64::consts::PI;
use std::path::Path;
use std::time::Instant;

use glam::DVec3;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::config::Setup;
use crate::engine::gpu::{Gpu, GpuSimulation};
use crate::engine::state::{die_walls, Particles, UPPER_PUNCH};
use crate::engine::Simulation;
use crate::error::{Error, Result};

/// Overlap of lattice neighbours as a fraction of the diameter: δ/R* = 0.08, a light load.
pub const LATTICE_OVERLAP: f64 = 0.02;
/// Relative spread of the lattice spheres' radii (uniform), so that contacts differ.
pub const LATTICE_RADIUS_SPREAD: f64 = 0.05;

/// A dense tablet of `n` spheres of the setup's first material (radius D50/2, ±5%) on a
/// face-centred cubic lattice whose neighbours overlap by [`LATTICE_OVERLAP`] of a diameter,
/// in a die as tall as its radius between the two punches, every wall touching the outer
/// spheres; the particles in `order` ([`Order`]; shuffled with the setup's seed). Step
/// parameters are the setup's (dt, mass scaling, damping, skin).
pub fn lattice_tablet(setup: &Setup, n: usize, order: Order) -> Result<Simulation> {
    lattice_tablet_shaped(setup, n, order, 1.0)
}

/// [`lattice_tablet`] with the tablet's height `height_over_radius` times its radius
/// (about: the height is whole layers), e.g. 0.4 for a 10 mm × 2 mm tablet's shape.
pub fn lattice_tablet_shaped(
    setup: &Setup,
    n: usize,
    order: Order,
    height_over_radius: f64,
) -> Result<Simulation> {
    if n == 0 {
        return Err(Error::option("particles", 0, "at least 1 particle"));
    }
    if !(height_over_radius.is_finite() && height_over_radius > 0.0) {
        return Err(Error::invalid(
            "height_over_radius",
            height_over_radius,
            "a positive number",
        ));
    }
    let m = &setup.materials[0];
    let r = 0.5 * m.d50_m;
    let d_nn = 2.0 * r * (1.0 - LATTICE_OVERLAP);
    let a = d_nn * std::f64::consts::SQRT_2;
    // 4 spheres per cube a³: centres within a cylinder of radius R and height h·R hold n
    // for π h R³ · 4/a³ = n; the die is a sphere radius wider.
    let h = height_over_radius;
    let radius = (n as f64 * a.powi(3) / (4.0 * PI * h)).cbrt() + r;
    let cells = (radius / a).ceil() as i64 + 1;
    let layers = 2 * ((h * radius / a).ceil() as i64 + 1);
    let basis = [
        DVec3::ZERO,
        DVec3::new(0.5, 0.5, 0.0),
        DVec3::new(0.5, 0.0, 0.5),
        DVec3::new(0.0, 0.5, 0.5),
    ];
    let mut sites = Vec::new();
    for k in 0..layers {
        for j in -cells..=cells {
            for i in -cells..=cells {
                for b in basis {
                    let p = (DVec3::new(i as f64, j as f64, k as f64) + b) * a
                        + DVec3::new(0.0, 0.0, r);
                    if p.truncate().length() <= radius - r {
                        sites.push(p);
                    }
                }
            }
        }
    }
    // The n lowest sites (a flat top), then a shuffled order.
    sites.sort_by(|p, q| {
        p.z.total_cmp(&q.z)
            .then(p.y.total_cmp(&q.y))
            .then(p.x.total_cmp(&q.x))
    });
    if sites.len() < n {
        return Err(Error::Run(format!(
            "the lattice holds {} sites, fewer than {n}",
            sites.len()
        )));
    }
    sites.truncate(n);
    let mut rng = ChaCha8Rng::seed_from_u64(setup.config.numerics.seed);
    if order != Order::Lattice {
        sites.shuffle(&mut rng);
    }
    let mut particles = Particles::default();
    for p in sites {
        let ri = r * (1.0 + LATTICE_RADIUS_SPREAD * (2.0 * rng.random::<f64>() - 1.0));
        particles.push(p, ri, 0, m.density_kg_per_m3);
    }
    if order == Order::Spatial {
        particles = particles.in_spatial_order();
    }
    let top = particles.top_m();
    let outer = particles
        .pos
        .iter()
        .zip(&particles.radius)
        .map(|(p, r)| p.truncate().length() + r)
        .fold(0.0, f64::max);
    let overlap = 2.0 * r * LATTICE_OVERLAP;
    let mut walls = die_walls(outer - overlap, top - overlap);
    walls[UPPER_PUNCH].enabled = true;
    walls[UPPER_PUNCH].velocity_m_per_s = 0.0;
    let r_min = particles
        .radius
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min);
    let params = crate::protocol::sim_params(setup, r_min);
    Ok(Simulation::new(
        particles,
        walls,
        setup.pairs.clone(),
        params,
    ))
}

/// The particles' order in memory.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Order {
    /// Random: a packing's insertion order, or a packing file's order when it is random.
    Shuffled,
    /// Shuffled, then [`Particles::in_spatial_order`] (Z order of cells): what the packing
    /// stage stores.
    Spatial,
    /// Lattice order, layer by layer (row-major: x, then y, then z).
    Lattice,
}

/// One measurement of the ladder.
#[derive(Debug, Clone, Serialize)]
pub struct BenchRow {
    /// `cpu` or the GPU adapter's name.
    pub engine: String,
    pub order: Order,
    pub particles: usize,
    /// Neighbour-list entries per particle (both directions stored).
    pub entries_per_particle: f64,
    pub steps: u64,
    /// Wall time of the timed steps (s).
    pub seconds: f64,
    pub particle_steps_per_s: f64,
    /// GPU only, with `--stages`: seconds per step of each stage, from timestamp queries
    /// around every dispatch (their sum is a little more than a step: timing each
    /// dispatch on its own adds to it).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub stages: Vec<(String, f64)>,
    /// Why a size did not run (e.g. it exceeds the adapter's storage binding).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub skipped: Option<String>,
    /// GPU only: the memory traffic a step implies at the measured rate (GB/s), from
    /// [`gpu_bytes_per_step`] — to set against the card's bandwidth.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub modelled_gb_per_s: Option<f64>,
}

/// Bytes a GPU step moves at least, modelled from the buffers each stage reads and writes
/// once with no cache reuse of partner data (issue 23's bandwidth figure): per list entry
/// the entry read and written back ([`GpuEntry`]) and the partner's double-single position,
/// velocity, spin and ids (4 × 16 + 8 B); per particle in the forces stage its own state
/// (4 × 16 + 8 B), three wall entries read and written, the force, torque and three wall
/// reactions written (5 × 16 B), and the integrate stage's state read and written with the
/// force and torque read (2 × 64 + 32 B) and the reduce stage's reads (2 × 16 B). Rebuilds
/// are not counted (rare at a loaded state).
pub fn gpu_bytes_per_step(particles: usize, entries_per_particle: f64) -> f64 {
    use crate::engine::gpu::layout::GpuEntry;
    let entry = std::mem::size_of::<GpuEntry>() as f64;
    let per_entry = 2.0 * entry + 4.0 * 16.0 + 8.0;
    let per_particle =
        (4.0 * 16.0 + 8.0) + 3.0 * 2.0 * entry + 5.0 * 16.0 + (2.0 * 64.0 + 32.0) + 2.0 * 16.0;
    particles as f64 * (entries_per_particle * per_entry + per_particle)
}

/// Steps timed at `n` particles: about `budget` particle-steps, at least 3 and at most 1000.
pub fn steps_for(n: usize, budget: f64) -> u64 {
    ((budget / n as f64).round() as u64).clamp(3, 1000)
}

/// Times `steps` CPU steps of the lattice tablet of `n` spheres (after 2 steps that make
/// its contact histories); with `stages`, the per-stage times of as many more steps
/// (seconds a step, rebuilds amortised as they fall), and of one forced rebuild as
/// `rebuild`.
pub fn bench_cpu(
    setup: &Setup,
    n: usize,
    steps: u64,
    order: Order,
    stages: bool,
) -> Result<BenchRow> {
    use crate::engine::stages::STEP;
    let mut sim = lattice_tablet(setup, n, order)?;
    for _ in 0..2 {
        sim.step();
    }
    // On a worker of the thread pool, as `Engine::advance` steps the CPU engine.
    let seconds = rayon::scope(|_| {
        let start = Instant::now();
        for _ in 0..steps {
            sim.step();
        }
        start.elapsed().as_secs_f64()
    });
    let mut split = Vec::new();
    if stages {
        let mut s = [0.0; STEP.len()];
        rayon::scope(|_| {
            for _ in 0..steps {
                sim.step_profiled(&mut s);
            }
        });
        split = STEP
            .iter()
            .zip(s)
            .filter(|(_, t)| *t > 0.0)
            .map(|(id, t)| (id.name().to_string(), t / steps as f64))
            .collect();
        let start = Instant::now();
        sim.rebuild();
        split.push(("rebuild".to_string(), start.elapsed().as_secs_f64()));
    }
    Ok(BenchRow {
        engine: "cpu".into(),
        order,
        particles: n,
        entries_per_particle: sim.neighbours.entries.len() as f64 / n as f64,
        steps,
        seconds,
        particle_steps_per_s: (n as u64 * steps) as f64 / seconds,
        stages: split,
        skipped: None,
        modelled_gb_per_s: None,
    })
}

/// Times `steps` GPU steps (whole steps as runs take them: rebuild when flagged, forces,
/// integrate, reduce, control) of the lattice tablet of `n` spheres, after as many
/// warm-up steps; with `stages`, the per-stage times over 20 more.
pub fn bench_gpu(
    gpu: &Gpu,
    setup: &Setup,
    n: usize,
    steps: u64,
    stages: bool,
    order: Order,
) -> Result<BenchRow> {
    let sim = lattice_tablet(setup, n, order)?;
    let entries = sim.neighbours.entries.len() as f64 / n as f64;
    let mut row = BenchRow {
        engine: gpu.adapter.name.clone(),
        order,
        particles: n,
        entries_per_particle: entries,
        steps,
        seconds: f64::NAN,
        particle_steps_per_s: f64::NAN,
        stages: Vec::new(),
        skipped: None,
        modelled_gb_per_s: None,
    };
    let mut g = match GpuSimulation::upload(gpu, &sim, None, &Default::default()) {
        Ok(g) => g,
        Err(e @ (Error::Run(_) | Error::Device(_))) => {
            row.skipped = Some(e.to_string());
            return Ok(row);
        }
        Err(e) => return Err(e),
    };
    drop(sim);
    g.advance(gpu, steps)?;
    gpu.wait()?;
    let start = Instant::now();
    g.advance(gpu, steps)?;
    gpu.wait()?;
    row.seconds = start.elapsed().as_secs_f64();
    row.particle_steps_per_s = (n as u64 * steps) as f64 / row.seconds;
    row.modelled_gb_per_s = Some(gpu_bytes_per_step(n, entries) * steps as f64 / row.seconds / 1e9);
    if stages {
        if let Some(s) = g.profile(gpu, 20)? {
            row.stages = s.into_iter().map(|(k, t)| (k.to_string(), t)).collect();
        }
    }
    Ok(row)
}

/// One row of the table.
pub fn line(r: &BenchRow) -> String {
    if let Some(why) = &r.skipped {
        return format!(
            "{} | {:?} | {} | — | — | — | — | skipped: {why} |",
            r.engine, r.order, r.particles
        );
    }
    // Shares of a step; a CPU row's one-off `rebuild` in ms after them.
    let per_step = || r.stages.iter().filter(|s| s.0 != "rebuild");
    let total: f64 = per_step().map(|s| s.1).sum();
    let mut stages: Vec<String> = per_step()
        .map(|(k, t)| format!("{k} {:.0}%", 100.0 * t / total))
        .collect();
    stages.extend(
        r.stages
            .iter()
            .filter(|s| s.0 == "rebuild")
            .map(|(_, t)| format!("one rebuild {:.1} ms", 1e3 * t)),
    );
    let traffic = r
        .modelled_gb_per_s
        .map_or("—".to_string(), |g| format!("{g:.1}"));
    format!(
        "{} | {:?} | {} | {:.1} | {} | {:.3} | {:.3e} | {traffic} | {}",
        r.engine,
        r.order,
        r.particles,
        r.entries_per_particle,
        r.steps,
        r.seconds,
        r.particle_steps_per_s,
        stages.join(", ")
    )
}

/// The ladder as a table (one line a row).
pub fn table(rows: &[BenchRow]) -> String {
    let mut out = String::from(
        "engine | order | particles | entries/particle | steps | seconds | particle-steps/s | modelled GB/s | stages\n",
    );
    for r in rows {
        out += &line(r);
        out.push('\n');
    }
    out
}

/// Writes `bench.json`, `bench.csv` and `bench.svg` (log₁₀ particle-steps/s against log₁₀
/// particles, one line an engine) into `dir`.
pub fn write_outputs(dir: &Path, rows: &[BenchRow]) -> Result<()> {
    use crate::io::svg::Plot;
    use crate::io::{write_atomic, write_json};
    std::fs::create_dir_all(dir).map_err(|e| Error::io("creating", dir, e))?;
    write_json(&dir.join("bench.json"), &rows)?;
    let mut csv =
        String::from("engine,particles,entries_per_particle,steps,seconds,particle_steps_per_s\n");
    for r in rows {
        csv += &format!(
            "{},{},{},{},{},{}\n",
            r.engine.replace(',', ";"),
            r.particles,
            r.entries_per_particle,
            r.steps,
            r.seconds,
            r.particle_steps_per_s
        );
    }
    write_atomic(&dir.join("bench.csv"), csv.as_bytes())?;
    let mut plot = Plot::new(
        "Engine throughput (dense lattice tablet)",
        "log₁₀ particles",
        "log₁₀ particle-steps per second",
    );
    let mut engines: Vec<(&str, Order)> =
        rows.iter().map(|r| (r.engine.as_str(), r.order)).collect();
    engines.sort_unstable_by_key(|e| (e.0, e.1 as u8));
    engines.dedup();
    for (e, order) in engines {
        let points: Vec<(f64, f64)> = rows
            .iter()
            .filter(|r| r.engine == e && r.order == order && r.particle_steps_per_s.is_finite())
            .map(|r| ((r.particles as f64).log10(), r.particle_steps_per_s.log10()))
            .collect();
        if !points.is_empty() {
            plot = plot.line_with_markers(format!("{e}, {order:?} order"), points);
        }
    }
    plot.write(&dir.join("bench.svg"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    #[test]
    fn a_shaped_lattice_tablet_has_the_asked_height_over_radius() {
        let setup = Config::quickstart().validate().unwrap();
        for h in [0.4, 1.0, 2.0] {
            let sim = lattice_tablet_shaped(&setup, 20_000, Order::Spatial, h).unwrap();
            assert_eq!(sim.particles.len(), 20_000);
            let radius = sim.walls[crate::engine::state::DIE_WALL].position_m;
            let height = sim.walls[UPPER_PUNCH].position_m;
            // Whole layers and the lattice's cut at the die wall: within 15%.
            let got = height / radius;
            assert!((got / h - 1.0).abs() < 0.15, "asked {h}, got {got}");
        }
        assert!(lattice_tablet_shaped(&setup, 10, Order::Spatial, 0.0).is_err());
        assert!(lattice_tablet_shaped(&setup, 10, Order::Spatial, f64::NAN).is_err());
    }

    #[test]
    fn the_lattice_tablet_is_dense_touching_and_of_the_asked_size() {
        let setup = Config::quickstart().validate().unwrap();
        for n in [1, 50, 2_000] {
            let mut sim = lattice_tablet(&setup, n, Order::Shuffled).unwrap();
            assert_eq!(sim.particles.len(), n);
            if n < 2_000 {
                continue;
            }
            // 12 lattice neighbours inside, fewer at the surface; the radius spread (±5%)
            // leaves some apart: 8.6 loaded contacts a sphere at this size, about the
            // compacted quick-start tablet's.
            let entries = sim.neighbours.entries.len() as f64 / n as f64;
            sim.step();
            let d = sim.diagnostics();
            assert!((9.0..=14.0).contains(&entries), "{entries}");
            assert!(d.coordination > 8.0, "{}", d.coordination);
            // The walls touch the outer spheres: both punches and the die carry force.
            for w in 0..3 {
                assert!(sim.wall_totals.contacts[w] > 0, "wall {w}");
            }
        }
        assert!(lattice_tablet(&setup, 0, Order::Shuffled).is_err());
        // Seeded: the same setup gives the same order.
        let a = lattice_tablet(&setup, 500, Order::Shuffled).unwrap();
        let b = lattice_tablet(&setup, 500, Order::Shuffled).unwrap();
        let c = lattice_tablet(&setup, 500, Order::Lattice).unwrap();
        assert_ne!(a.particles.pos, c.particles.pos);
        let sorted = |p: &[glam::DVec3]| {
            let mut v: Vec<[u64; 3]> = p
                .iter()
                .map(|q| [q.x.to_bits(), q.y.to_bits(), q.z.to_bits()])
                .collect();
            v.sort_unstable();
            v
        };
        assert_eq!(sorted(&a.particles.pos), sorted(&c.particles.pos));
        assert_eq!(a.particles.pos, b.particles.pos);
        // The spatial order holds the shuffled tablet's spheres (positions with their radii).
        let d = lattice_tablet(&setup, 500, Order::Spatial).unwrap();
        let spheres = |p: &Particles| {
            let mut v: Vec<[u64; 4]> = (0..p.len())
                .map(|i| {
                    let q = p.pos[i];
                    [
                        q.x.to_bits(),
                        q.y.to_bits(),
                        q.z.to_bits(),
                        p.radius[i].to_bits(),
                    ]
                })
                .collect();
            v.sort_unstable();
            v
        };
        assert_eq!(spheres(&a.particles), spheres(&d.particles));
        assert_ne!(a.particles.pos, d.particles.pos);
        assert_eq!(d.particles.id, (0..500).collect::<Vec<u32>>());
    }

    #[test]
    fn a_cpu_row_counts_particle_steps() {
        let setup = Config::quickstart().validate().unwrap();
        let row = bench_cpu(&setup, 300, 5, Order::Shuffled, false).unwrap();
        assert_eq!(row.steps, 5);
        assert!(row.seconds > 0.0);
        let want = 300.0 * 5.0 / row.seconds;
        assert!((row.particle_steps_per_s / want - 1.0).abs() < 1e-12);
        assert!(table(&[row]).contains("cpu | Shuffled | 300 |"));
        assert_eq!(steps_for(1_000, 1e6), 1000);
        assert_eq!(steps_for(1_000_000, 1e6), 3);
        assert_eq!(steps_for(100_000, 1e6), 10);
        // With stages: the step's stages (no rebuild falls in 5 steps of the loaded
        // lattice), each a positive time per step, and one rebuild.
        let row = bench_cpu(&setup, 300, 5, Order::Shuffled, true).unwrap();
        let names: Vec<&str> = row.stages.iter().map(|s| s.0.as_str()).collect();
        assert_eq!(
            names,
            ["forces", "integrate", "reduce", "rebuild"],
            "{:?}",
            row.stages
        );
        assert!(row.stages.iter().all(|s| s.1 > 0.0));
        assert!(line(&row).contains("one rebuild"), "{}", line(&row));
    }

    #[test]
    fn the_modelled_gpu_traffic_is_a_hand_count() {
        // A 44-byte entry: 2·44 + 64 + 8 = 160 B an entry; a particle 72 + 6·44 + 80 + 160
        // + 32 = 608 B. 1,000 particles with 12 entries each: 2.528 MB a step.
        assert_eq!(
            gpu_bytes_per_step(1000, 12.0),
            1000.0 * (12.0 * 160.0 + 608.0)
        );
    }
}
