//! Issue 9's scale test: a 50,000-sphere tablet made from the full-size PH101 ε0 = 15%
//! config compacts alike on the GPU engine (lavapipe in CI) and on the CPU engine, within
//! the GPU issue's parity tolerances (porosity 0.005 at every output, peak pressure 1%).
//!
//! The full-size config is scaled down for the test's cost on CI's two cores, in three ways:
//! - the tablet is a dense lattice of 50,000 spheres of the config's PH101 (D50/2 ± 5%,
//!   `protocol::bench::lattice_tablet_shaped`) in the full-size tablet's shape (thickness
//!   0.4 × the radius) in place of a settled packing: settling 50,000 spheres takes ~10⁹
//!   particle-steps, this compaction ~10⁸;
//! - the step is mass-scaled (mass scaling 10⁴ at dt = 10⁻⁶ s, as the reduced parity test's:
//!   the config's dt = 10⁻⁸ s needs 100× the steps);
//! - the punch moves at 0.5 m/s instead of 0.026 m/s, which would take ~30,000 loading
//!   steps here (0.5 µm a step, 1/50 of a radius; 2,700 steps at 0.25 m/s took 10.5 min).
//!
//! Contact law, stiffnesses, friction, target pressure and the control stage's loading (to
//! the target) and unloading (until the punch loses contact) are the config's.
//!
//! The unloading is compared at the same time since the turn, not at the same step: the
//! turn is a threshold crossing, and where the pressure passes the target within a few
//! 1e-5 of it in one step, f32 against f64 sums may turn one step apart (1,151 against
//! 1,152, measured once the GPU's tangential spring became double-single); the punch then
//! retracts a step later, and the unloading, which drops ~2.6 MPa a step, compared step
//! by step would differ by far more than the engines do. The turns must be at most one
//! step apart.

mod common;

use std::f64::consts::PI;
use std::path::PathBuf;

use tabletdem::config::{Config, SpeedProfile};
use tabletdem::engine::control::{ControlState, Event, Phase, PunchControl, PunchProfile};
use tabletdem::engine::state::{DIE_WALL, UPPER_PUNCH};
use tabletdem::engine::{Device, Engine, Simulation};
use tabletdem::protocol::bench::{lattice_tablet_shaped, Order};
use tabletdem::protocol::compaction::stage_volume;

const SPHERES: usize = 50_000;
/// Steps between outputs.
const EVERY: u64 = 50;
/// Most steps a run may take (this one loads and unloads in about 1,400).
const STEPS_CAP: u64 = 10_000;

/// One output: step, punch pressure (MPa), bulk porosity of the tablet, and the steps since
/// the start of its phase (loading from step 0, unloading from the turn) with the phase
/// (0 loading, 1 unloading).
type Output = (u64, f64, f64, (u8, u64));

/// Bulk porosity of the tablet in the die, 1 − sphere volume / (π R² · H) with H the top
/// surface of the spheres (`stage_volume`'s definition 1, as the compaction protocol
/// measures a tablet after unloading), so that it comes from the particles on both
/// engines, not from the punch's position. Overlaps are counted twice: it turns negative
/// once their volume exceeds the pores' (this law's tablets at 170 MPa stand at ~0.78 of
/// their dense height).
fn bulk_porosity(sim: &Simulation) -> f64 {
    let (r, h) = stage_volume(sim, sim.walls[DIE_WALL].position_m, 1);
    1.0 - sim.particles.sphere_volume_m3() / (PI * r * r * h)
}

/// A run's outputs, the step it turned at and its peak pressure (MPa).
struct Run {
    outputs: Vec<Output>,
    turn_step: u64,
    peak_mpa: f64,
}

/// Loads the tablet at `speed` to `target_pa` under the control stage, then unloads it
/// until the punch loses contact; an output every [`EVERY`] steps of each phase (from
/// step 0, then from the turn) and at both events.
fn compact(device: &Device, mut sim: Simulation, target_pa: f64, speed: f64) -> Run {
    let r = sim.walls[DIE_WALL].position_m;
    let punch = PunchControl {
        profile: PunchProfile {
            kind: SpeedProfile::Constant,
            mean_speed_m_per_s: speed,
            stroke_time_s: 1.0,
        },
        area_m2: PI * r * r,
        target_pa,
        stroke_end_m: 0.0,
    };
    sim.walls[UPPER_PUNCH].velocity_m_per_s = -speed;
    let mut engine = Engine::new(device, sim, Some(punch), ControlState::loading(0)).unwrap();
    let mut outputs = vec![(0, 0.0, bulk_porosity(engine.sync().unwrap()), (0, 0))];
    let (mut turn_step, mut phase) = (0, 0u8);
    loop {
        let since = engine.control().step - turn_step;
        engine.advance(EVERY - since % EVERY).unwrap();
        let c = *engine.control();
        outputs.push((
            c.step,
            c.pressure_pa / 1e6,
            bulk_porosity(engine.sync().unwrap()),
            (phase, c.step - turn_step),
        ));
        match c.event {
            Some(Event::TargetReached) => {
                turn_step = c.step;
                phase = 1;
                engine.set_control(ControlState {
                    event: None,
                    phase: Phase::Unloading,
                    phase_start: c.step,
                    turn_steps: c.step - c.phase_start,
                    ..c
                });
            }
            Some(Event::LostContact) => {
                return Run {
                    outputs,
                    turn_step,
                    peak_mpa: c.peak_pressure_pa / 1e6,
                }
            }
            Some(Event::StrokeEnd) => panic!("stroke end at step {}", c.step),
            None => {}
        }
        assert!(
            c.step < STEPS_CAP,
            "no loss of contact within {STEPS_CAP} steps"
        );
    }
}

#[test]
fn a_50k_sphere_full_size_tablet_compacts_alike_on_the_gpu_and_the_cpu() {
    let Some(device) = common::gpu_device() else {
        return;
    };
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("configs/full-size/ph101_eps15.toml");
    let text = std::fs::read_to_string(&path)
        .unwrap()
        .replace("dt_s = 1e-8\n", "dt_s = 1e-6\nmass_scaling = 1e4\n")
        .replace("mean_speed_m_per_s = 0.026", "mean_speed_m_per_s = 0.5");
    let setup = Config::from_toml(&text, "scaled full-size")
        .unwrap()
        .validate()
        .unwrap();
    let cfg = &setup.config;
    assert_eq!(
        (
            cfg.numerics.dt_s,
            cfg.numerics.mass_scaling,
            cfg.compaction.mean_speed_m_per_s
        ),
        (1e-6, 1e4, 0.5)
    );
    let shape = cfg.formulation.tablet.as_ref().unwrap().thickness_m / cfg.die.radius_m;
    let (target, speed) = (
        cfg.compaction.target_pressure_mpa * 1e6,
        cfg.compaction.mean_speed_m_per_s,
    );
    let sim = lattice_tablet_shaped(&setup, SPHERES, Order::Spatial, shape).unwrap();

    let clock = std::time::Instant::now();
    let cpu = compact(&Device::Cpu, sim.clone(), target, speed);
    let cpu_s = clock.elapsed().as_secs_f64();
    let clock = std::time::Instant::now();
    let gpu = compact(&device, sim, target, speed);
    let gpu_s = clock.elapsed().as_secs_f64();

    let (mut worst, mut worst_mpa) = (0.0f64, 0.0f64);
    let mut common_steps = 0;
    for x in &cpu.outputs {
        let Some(y) = gpu.outputs.iter().find(|y| y.3 == x.3) else {
            continue;
        };
        common_steps += 1;
        worst = worst.max((x.2 - y.2).abs());
        worst_mpa = worst_mpa.max((x.1 - y.1).abs());
        assert!(
            (x.2 - y.2).abs() <= 0.005,
            "step {} (phase {:?}): porosity {} (CPU) vs {} (GPU)",
            x.0,
            x.3,
            x.2,
            y.2
        );
        assert!(
            (x.1 - y.1).abs() <= 0.01 * cpu.peak_mpa,
            "step {} (phase {:?}): pressure {} (CPU) vs {} (GPU) MPa",
            x.0,
            x.3,
            x.1,
            y.1
        );
    }
    let (first, at_turn) = (
        cpu.outputs[0].2,
        cpu.outputs.iter().find(|o| o.0 == cpu.turn_step).unwrap().2,
    );
    eprintln!(
        "{SPHERES} spheres: CPU {} steps in {cpu_s:.0} s, GPU {} in {gpu_s:.0} s; turned at \
         {} vs {}; peak {:.2} vs {:.2} MPa; porosity {first:.3} → {at_turn:.3} at the turn; \
         {common_steps} common outputs, largest differences {worst:.2e} in porosity and \
         {worst_mpa:.3} MPa",
        cpu.outputs.last().unwrap().0,
        gpu.outputs.last().unwrap().0,
        cpu.turn_step,
        gpu.turn_step,
        cpu.peak_mpa,
        gpu.peak_mpa
    );
    // It compacted: the target was reached and the tablet densified well past the
    // tolerance; the two runs' outputs line up.
    assert!(cpu.peak_mpa >= 0.999 * target / 1e6, "{}", cpu.peak_mpa);
    assert!(first - at_turn > 0.1, "{first} → {at_turn}");
    assert!(
        common_steps + 2 >= cpu.outputs.len().max(gpu.outputs.len()),
        "output steps differ"
    );
    assert!(
        cpu.turn_step.abs_diff(gpu.turn_step) <= 1,
        "turned at {} (CPU) and {} (GPU)",
        cpu.turn_step,
        gpu.turn_step
    );
    assert!(
        (cpu.peak_mpa - gpu.peak_mpa).abs() <= 0.01 * cpu.peak_mpa,
        "peak pressure {} vs {} MPa",
        cpu.peak_mpa,
        gpu.peak_mpa
    );
}
