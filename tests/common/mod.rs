//! Helpers shared by the integration tests.
#![allow(dead_code)]

use glam::DVec3;
use tabletdem::config::{Config, Setup};
use tabletdem::engine::gpu::Gpu;
use tabletdem::engine::state::{die_walls, Particles, SimParams, Walls};
use tabletdem::engine::Simulation;
use tabletdem::physics::contact::WallLaw;
use tabletdem::physics::geometry::ContactPoint;
use tabletdem::physics::params::{MaterialContact, PairTable};

/// A setup from TOML text (panics on error: the text is the test's own).
pub fn setup(text: &str) -> Setup {
    Config::from_toml(text, "test").unwrap().validate().unwrap()
}

/// A small PH101 tablet: `count` spheres in a die of radius `radius_mm`, the article's
/// contact law, mass scaling 100, punch at 0.25 m/s (dt = 1e-7 s).
pub fn small_tablet(count: u64, radius_mm: f64, target_mpa: f64) -> Setup {
    setup(&format!(
        r#"
        name = "small"
        [formulation]
        components = [{{ material = "PH101", count = {count} }}]
        [die]
        radius_m = {r}
        [compaction]
        mean_speed_m_per_s = 0.25
        target_pressure_mpa = {target_mpa}
        [numerics]
        dt_s = 1e-7
        mass_scaling = 100
        output_interval_s = 1e-5
        "#,
        r = radius_mm * 1e-3
    ))
}

/// One material with the given contact parameters.
pub fn material(
    k1: f64,
    kp: f64,
    kc: f64,
    phi_f: f64,
    ks: f64,
    g0: f64,
    angle: f64,
) -> MaterialContact {
    MaterialContact {
        k1,
        kp,
        kc,
        phi_f,
        ks,
        g0,
        friction_angle_rad: angle,
    }
}

/// Parameters without gravity or damping.
pub fn bare_params(dt_s: f64) -> SimParams {
    SimParams {
        dt_s,
        gravity: DVec3::ZERO,
        mass_scaling: 1.0,
        local_damping: 0.0,
        drag_rate_per_s: 0.0,
        wall_law: WallLaw::Elastic,
        contact_point: ContactPoint::Radical,
        skin_m: 5e-6,
    }
}

/// Walls that are all switched off.
pub fn no_walls() -> Walls {
    let mut w = die_walls(1.0, 1.0);
    for wall in &mut w {
        wall.enabled = false;
    }
    w
}

/// A simulation of `particles` with one material.
pub fn simulation(
    particles: Particles,
    walls: Walls,
    m: MaterialContact,
    params: SimParams,
) -> Simulation {
    Simulation::new(particles, walls, PairTable::new(&[m], None), params)
}

/// The best GPU adapter, or `None` with a visible SKIPPED message; with
/// TABLETDEM_REQUIRE_GPU=1 a missing adapter fails the test instead.
pub fn gpu() -> Option<Gpu> {
    let gpu = Gpu::new().expect("opening the adapter");
    if gpu.is_none() {
        if std::env::var("TABLETDEM_REQUIRE_GPU").is_ok_and(|v| v == "1") {
            panic!("no GPU adapter found and TABLETDEM_REQUIRE_GPU=1");
        }
        eprintln!("SKIPPED: no GPU adapter found (install mesa-vulkan-drivers for lavapipe)");
    }
    gpu
}

/// The GPU as a run's device (see [`gpu`] for the skip rule).
pub fn gpu_device() -> Option<tabletdem::engine::Device> {
    gpu().map(|g| tabletdem::engine::Device::Gpu(Box::new(g)))
}

/// TOML of a tablet compacted quickly: the blend `components` (the body of a TOML array),
/// die radius `radius_m`, punch at 0.25 m/s to 100 MPa, mass scaling 1e4 with dt = 1e-6 s,
/// outputs every 1e-4 s; `numerics_extra` goes into `[numerics]`, `tail` after it.
pub fn fast_tablet_toml(
    components: &str,
    radius_m: f64,
    numerics_extra: &str,
    tail: &str,
) -> String {
    format!(
        r#"
        name = "fast"
        [formulation]
        components = [{components}]
        [die]
        radius_m = {radius_m:e}
        [compaction]
        mean_speed_m_per_s = 0.25
        target_pressure_mpa = 100
        [numerics]
        dt_s = 1e-6
        mass_scaling = 1e4
        output_interval_s = 1e-4
        {numerics_extra}
        {tail}
        "#
    )
}
