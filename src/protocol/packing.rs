//! Loose packing in the die (SPEC §6): random sequential insertion in a column over the
//! lower punch, then settling under a raised gravity with a terminal fall speed until the
//! particles are at rest. The method and its parameters are explained in docs/packing.md.

use glam::{DVec2, DVec3};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::analysis::height::top_surface_height;
use crate::analysis::porosity::{voxel_porosity, Region, DEFAULT_VOXEL_M};
use crate::config::Setup;
use crate::engine::control::ControlState;
use crate::engine::cpu::bin::bin;
use crate::engine::state::{die_walls, Particles};
use crate::engine::{Device, Engine, Simulation};
use crate::error::{Error, Result};
use crate::io::packing::PackedSphere;
use crate::physics::timestep::critical_time_step;
use crate::protocol::progress::Progress;

/// Fraction of tc used as the settling time step (below the refusal limit 0.35).
const SETTLE_DT_FRACTION: f64 = 0.3;
/// Insertion attempts per sphere before the column is made taller.
const INSERTION_ATTEMPTS: usize = 500;
/// Solid fraction assumed for the settled packing when sizing the settling gravity.
const EXPECTED_SOLID_FRACTION: f64 = 0.58;
/// Steps between rest checks while settling.
const CHECK_INTERVAL: u64 = 100;

/// What the packing stage did.
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct PackingReport {
    pub particles: usize,
    /// Mean top-surface height over the inner 80% of the die radius (m).
    pub fill_height_m: f64,
    /// Highest sphere top, max(z + r) (m).
    pub max_top_m: f64,
    /// Bulk solid fraction: voxel solid fraction (2 µm) of the die cylinder from one mean
    /// diameter above the punch to one mean diameter below the fill height.
    pub solid_fraction: f64,
    /// Sphere volume / (π R² · fill height): the fraction that sets the fill height.
    pub fill_solid_fraction: f64,
    pub settle_steps: u64,
    pub settle_dt_s: f64,
    pub settle_gravity_m_per_s2: f64,
    pub terminal_speed_m_per_s: f64,
    pub generated: bool,
}

/// Draws the spheres of the formulation (radius, material index) in a seeded random order.
pub fn draw_spheres(setup: &Setup, rng: &mut ChaCha8Rng) -> Vec<(f64, u32)> {
    let mut spheres = Vec::new();
    for (m, (mat, &count)) in setup.materials.iter().zip(&setup.counts).enumerate() {
        for _ in 0..count {
            spheres.push((0.5 * mat.size.sample(rng), m as u32));
        }
    }
    spheres.shuffle(rng);
    spheres
}

/// Random sequential insertion of `spheres` without overlap into a column of radius
/// `die_radius_m` above z = 0, at about `solid_fraction`.
pub fn insert_spheres(
    spheres: &[(f64, u32)],
    setup: &Setup,
    solid_fraction: f64,
    rng: &mut ChaCha8Rng,
) -> Result<Particles> {
    let radius = setup.config.die.radius_m;
    let volume: f64 = spheres
        .iter()
        .map(|(r, _)| 4.0 / 3.0 * std::f64::consts::PI * r.powi(3))
        .sum();
    let mut height = volume / (solid_fraction * std::f64::consts::PI * radius * radius);
    let r_max = spheres.iter().map(|s| s.0).fold(0.0, f64::max);
    let cell = 2.0 * r_max;
    // Hash grid of placed spheres: cell → indices.
    let mut grid: std::collections::HashMap<(i64, i64, i64), Vec<u32>> =
        std::collections::HashMap::new();
    let key = |p: DVec3| {
        (
            (p.x / cell).floor() as i64,
            (p.y / cell).floor() as i64,
            (p.z / cell).floor() as i64,
        )
    };
    let mut particles = Particles::default();
    for (k, &(r, m)) in spheres.iter().enumerate() {
        if k % 1024 == 0 {
            crate::stop::check_stop_now()?;
        }
        let density = setup.materials[m as usize].density_kg_per_m3;
        loop {
            let mut placed = None;
            for _ in 0..INSERTION_ATTEMPTS {
                let rho = (radius - r) * rng.random::<f64>().sqrt();
                let phi = rng.random::<f64>() * std::f64::consts::TAU;
                let z = r + rng.random::<f64>() * (height - 2.0 * r).max(0.0);
                let p = DVec3::new(rho * phi.cos(), rho * phi.sin(), z);
                let (kx, ky, kz) = key(p);
                let free = (-1..=1).all(|dx| {
                    (-1..=1).all(|dy| {
                        (-1..=1).all(|dz| {
                            grid.get(&(kx + dx, ky + dy, kz + dz)).is_none_or(|v| {
                                v.iter().all(|&j| {
                                    let j = j as usize;
                                    (particles.pos[j] - p).length() >= r + particles.radius[j]
                                })
                            })
                        })
                    })
                });
                if free {
                    placed = Some(p);
                    break;
                }
            }
            match placed {
                Some(p) => {
                    grid.entry(key(p)).or_default().push(particles.len() as u32);
                    particles.push(p, r, m, density);
                    break;
                }
                None => height *= 1.05,
            }
        }
    }
    Ok(particles)
}

/// Generates the loose packing of `setup` (SPEC §6), its spheres in spatial order
/// ([`Particles::in_spatial_order`]). Deterministic for a given seed.
pub fn generate_packing(
    setup: &Setup,
    device: &Device,
    show_progress: bool,
) -> Result<(Particles, PackingReport)> {
    crate::stop::test_signal_at("packing");
    let cfg = &setup.config;
    let pk = &cfg.packing;
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.numerics.seed);
    let spheres = draw_spheres(setup, &mut rng);
    // Stored in spatial order (ids renumbered) before settling and again after it: the
    // insertion order is random, and touching spheres at distant indices cost a cache miss
    // per contact (docs/performance.md).
    let particles =
        insert_spheres(&spheres, setup, pk.insertion_solid_fraction, &mut rng)?.in_spatial_order();
    let die_r = cfg.die.radius_m;

    // Settling parameters (docs/packing.md).
    let r_min = particles
        .radius
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min);
    let m_min = particles.mass.iter().copied().fold(f64::INFINITY, f64::min);
    let mut sorted_mass = particles.mass.clone();
    sorted_mass.sort_by(f64::total_cmp);
    let m_med = sorted_mass[sorted_mass.len() / 2];
    let k1_min = setup
        .materials
        .iter()
        .map(|m| m.contact.k1)
        .fold(f64::INFINITY, f64::min);
    let tc = critical_time_step(m_min, setup.pairs.max_stiffness());
    let dt = SETTLE_DT_FRACTION * tc;
    let terminal = pk.impact_overlap_fraction * r_min / (m_med / k1_min).sqrt();
    let volume = particles.sphere_volume_m3();
    let fill_estimate = volume / (EXPECTED_SOLID_FRACTION * std::f64::consts::PI * die_r * die_r);
    let d_med = 2.0 * (m_med / sorted_mass[0]).cbrt() * r_min;
    let layers = (fill_estimate / d_med).max(1.0);
    let gravity = pk.weight_overlap_fraction * r_min * k1_min / (layers * m_med);
    let drag = gravity / terminal;
    let column_top = particles.top_m();
    // The top spheres fall from the column top to about the fill height at ≤ the terminal
    // speed; rest is not checked before half that time.
    let fall_time = 0.5 * (column_top - fill_estimate).max(0.0) / terminal;

    let mut params = crate::protocol::sim_params(setup, r_min);
    params.dt_s = dt;
    params.gravity = DVec3::new(0.0, 0.0, -gravity);
    params.mass_scaling = 1.0;
    params.local_damping = pk.settle_local_damping;
    params.drag_rate_per_s = drag;
    let walls = die_walls(die_r, column_top);
    let sim = Simulation::new(particles, walls, setup.pairs.clone(), params);
    let mut engine = Engine::new(device, sim, None, ControlState::default())?;
    let progress = Progress::new("settling", (4.0 * fall_time / dt) as u64, show_progress);
    loop {
        engine.advance(CHECK_INTERVAL)?;
        let sim = engine.sync()?;
        if let Some(i) = sim.first_non_finite() {
            return Err(Error::Run(format!(
                "packing blew up: particle {i} has a non-finite state at settling step {}",
                sim.steps
            )));
        }
        let d = sim.diagnostics();
        progress.update(sim.steps, || {
            format!(
                "t = {:.3e} s, rms speed {:.2e} m/s",
                sim.time_s, d.rms_speed_m_per_s
            )
        });
        if sim.time_s >= fall_time && d.rms_speed_m_per_s < pk.settle_speed_fraction * terminal {
            break;
        }
        if sim.steps >= pk.max_settle_steps {
            progress.finish();
            return Err(Error::Run(format!(
                "packing did not settle within packing.max_settle_steps = {} (rms speed {:.3e} m/s, \
                 threshold {:.3e} m/s)",
                pk.max_settle_steps,
                d.rms_speed_m_per_s,
                pk.settle_speed_fraction * terminal
            )));
        }
    }
    progress.finish();
    let sim = engine.into_simulation()?;
    let mut particles = sim.particles.in_spatial_order();
    for v in particles.vel.iter_mut().chain(particles.omega.iter_mut()) {
        *v = DVec3::ZERO;
    }
    let report = PackingReport {
        settle_steps: sim.steps,
        settle_dt_s: dt,
        settle_gravity_m_per_s2: gravity,
        terminal_speed_m_per_s: terminal,
        generated: true,
        ..measure_packing(&particles, die_r)
    };
    Ok((particles, report))
}

/// Fill height, top and solid fraction of a packing in a die of radius `die_radius_m`.
pub fn measure_packing(particles: &Particles, die_radius_m: f64) -> PackingReport {
    let mean_d = 2.0 * particles.radius.iter().sum::<f64>() / particles.len().max(1) as f64;
    let fill = top_surface_height(
        &particles.pos,
        &particles.radius,
        DVec2::ZERO,
        0.8 * die_radius_m,
        2.0 * mean_d,
        0.0,
    )
    .unwrap_or(0.0);
    let top = particles.top_m();
    let area = std::f64::consts::PI * die_radius_m * die_radius_m;
    let bulk = Region::Cylinder {
        center_xy: DVec2::ZERO,
        radius_m: die_radius_m,
        z0_m: mean_d,
        z1_m: (fill - mean_d).max(mean_d),
    };
    PackingReport {
        particles: particles.len(),
        fill_height_m: fill,
        max_top_m: top,
        solid_fraction: 1.0
            - voxel_porosity(&particles.pos, &particles.radius, &bulk, DEFAULT_VOXEL_M).porosity,
        fill_solid_fraction: if fill > 0.0 {
            particles.sphere_volume_m3() / (area * fill)
        } else {
            0.0
        },
        settle_steps: 0,
        settle_dt_s: 0.0,
        settle_gravity_m_per_s2: 0.0,
        terminal_speed_m_per_s: 0.0,
        generated: false,
    }
}

/// The particles as packing-file rows (material by name).
pub fn to_packed(particles: &Particles, setup: &Setup) -> Vec<PackedSphere> {
    (0..particles.len())
        .map(|i| PackedSphere {
            id: particles.id[i],
            pos: particles.pos[i],
            radius_m: particles.radius[i],
            material: setup.materials[particles.material[i] as usize].name.clone(),
        })
        .collect()
}

/// Where the spheres of an imported packing must lie.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Placement {
    /// A loose packing: inside the die, above the lower punch (tolerance 1% of a radius).
    InDie,
    /// An ejected tablet: above the lower punch only (tolerance 10% of a radius, the
    /// overlap a resting tablet may keep with the punch).
    OnPunch,
}

/// Particles from packing-file rows: materials must be those of the formulation, and every
/// sphere must lie where `placement` says.
pub fn from_packed(
    spheres: &[PackedSphere],
    setup: &Setup,
    origin: &str,
    placement: Placement,
) -> Result<Particles> {
    let die_r = setup.config.die.radius_m;
    let err = |message: String| Error::Packing {
        path: origin.to_string(),
        message,
    };
    let mut particles = Particles::default();
    for s in spheres {
        if !(s.pos.is_finite() && s.radius_m.is_finite() && s.radius_m > 0.0) {
            return Err(err(format!(
                "sphere id {} at ({:e}, {:e}, {:e}) m, r = {:e} m: the position must be finite \
                 and the radius finite and greater than 0",
                s.id, s.pos.x, s.pos.y, s.pos.z, s.radius_m
            )));
        }
        if s.radius_m > die_r {
            return Err(err(format!(
                "sphere id {}: r = {:e} m is larger than the die (radius {die_r:e} m)",
                s.id, s.radius_m
            )));
        }
        let m = setup
            .materials
            .iter()
            .position(|m| m.name == s.material)
            .ok_or_else(|| {
                err(format!(
                    "sphere id {}: material = {:?}: must be one of the formulation's ({})",
                    s.id,
                    s.material,
                    setup
                        .materials
                        .iter()
                        .map(|m| m.name.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                ))
            })?;
        let rho = (s.pos.x * s.pos.x + s.pos.y * s.pos.y).sqrt();
        let tol = 0.01 * s.radius_m;
        if placement == Placement::OnPunch {
            if s.pos.z - s.radius_m < -10.0 * tol {
                return Err(err(format!(
                    "sphere id {} at z = {:e} m, r = {:e} m lies below the lower punch (z = 0)",
                    s.id, s.pos.z, s.radius_m
                )));
            }
        } else if rho + s.radius_m > die_r + tol || s.pos.z - s.radius_m < -tol {
            return Err(err(format!(
                "sphere id {} at ({:e}, {:e}, {:e}) m, r = {:e} m lies outside the die \
                 (radius {die_r:e} m, lower punch at z = 0)",
                s.id, s.pos.x, s.pos.y, s.pos.z, s.radius_m
            )));
        }
        particles.push(
            s.pos,
            s.radius_m,
            m as u32,
            setup.materials[m].density_kg_per_m3,
        );
        let (mass, inertia) = (
            particles.mass[particles.len() - 1],
            particles.inertia[particles.len() - 1],
        );
        if !(mass.is_finite() && mass > 0.0 && inertia.is_finite() && inertia > 0.0) {
            return Err(err(format!(
                "sphere id {}: r = {:e} m gives mass {mass:e} kg and moment of inertia \
                 {inertia:e} kg·m²: both must be finite and greater than 0",
                s.id, s.radius_m
            )));
        }
    }
    check_geometry(spheres, placement, origin)?;
    Ok(particles)
}

/// The geometry a packing must have wherever it is read (a run's import and `analyze`):
/// no sphere far from the others ([`MAX_SPAN_DIAMETERS`]), no two overlapping beyond what
/// `placement` allows (20% of the smaller radius in a loose packing, the smaller diameter —
/// one sphere inside the other, coincident centres included — in a tablet). Positions and
/// radii are taken as already finite.
pub fn check_geometry(spheres: &[PackedSphere], placement: Placement, origin: &str) -> Result<()> {
    let pos: Vec<DVec3> = spheres.iter().map(|s| s.pos).collect();
    let radius: Vec<f64> = spheres.iter().map(|s| s.radius_m).collect();
    check_span(spheres, &pos, &radius, origin)?;
    // Overlaps beyond 20% of the smaller radius mean a broken loose packing; in a compacted
    // tablet (plastic overlaps may approach R*), only a sphere wholly inside another.
    let (limit, what) = match placement {
        Placement::InDie => (0.2, "20% of the smaller radius: not a loose packing"),
        Placement::OnPunch => (2.0, "the smaller diameter (one sphere inside another)"),
    };
    let r_max = radius.iter().copied().fold(0.0, f64::max);
    let grid = bin(&pos, 2.0 * r_max);
    for i in 0..pos.len() {
        let c = grid.coords(pos[i]);
        for dz in -1..=1 {
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let q = [c[0] + dx, c[1] + dy, c[2] + dz];
                    if (0..3).any(|k| q[k] < 0 || q[k] >= grid.dims[k] as i64) {
                        continue;
                    }
                    for &j in grid.cell(grid.index(q)) {
                        let j = j as usize;
                        if j <= i {
                            continue;
                        }
                        let overlap = radius[i] + radius[j] - (pos[j] - pos[i]).length();
                        if overlap >= limit * radius[i].min(radius[j]) {
                            return Err(Error::Packing {
                                path: origin.to_string(),
                                message: format!(
                                    "spheres {} and {} overlap by {overlap:e} m, more than {what}",
                                    spheres[i].id, spheres[j].id
                                ),
                            });
                        }
                    }
                }
            }
        }
    }
    Ok(())
}

/// Most largest-sphere diameters that a packing may span along an axis: a cell grid of the
/// interaction range then has at most 10⁵ cells an axis, far inside the u64 cell count of
/// the engine's bin stage (a flat single layer of `MAX_PARTICLES` spheres spans ~10⁴).
pub const MAX_SPAN_DIAMETERS: f64 = 1e5;

/// Refuses spheres so far from the others that the packing spans more than
/// [`MAX_SPAN_DIAMETERS`] largest diameters along an axis, naming the sphere farthest from
/// the median along that axis.
fn check_span(spheres: &[PackedSphere], pos: &[DVec3], radius: &[f64], origin: &str) -> Result<()> {
    let d_max = 2.0 * radius.iter().copied().fold(0.0, f64::max);
    for axis in 0..3 {
        let coord = |i: usize| pos[i][axis];
        let (lo, hi) = (0..pos.len()).fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), i| {
            (lo.min(coord(i)), hi.max(coord(i)))
        });
        let span = hi - lo;
        if span <= MAX_SPAN_DIAMETERS * d_max {
            continue;
        }
        let mut sorted: Vec<f64> = (0..pos.len()).map(coord).collect();
        sorted.sort_by(f64::total_cmp);
        let median = sorted[sorted.len() / 2];
        let far = (0..pos.len())
            .max_by(|&a, &b| {
                (coord(a) - median)
                    .abs()
                    .total_cmp(&(coord(b) - median).abs())
            })
            .unwrap_or(0);
        let name = ["x", "y", "z"][axis];
        return Err(Error::Packing {
            path: origin.to_string(),
            message: format!(
                "sphere id {} at {name} = {:e} m lies far from the others (median {name} = \
                 {median:e} m): the packing spans {span:e} m along {name}, more than \
                 {MAX_SPAN_DIAMETERS:e} diameters of its largest sphere ({d_max:e} m)",
                spheres[far].id,
                coord(far)
            ),
        });
    }
    Ok(())
}
