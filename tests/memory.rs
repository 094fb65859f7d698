//! The memory estimate that `run` prints and checks before allocating
//! (`engine::memory`, issue 9) against the bytes the engines hold: three tablet sizes
//! loaded to 100 MPa on the CPU engine, and the same dense states uploaded to the GPU
//! (lavapipe in CI; skipped visibly without an adapter unless TABLETDEM_REQUIRE_GPU=1).
//!
//! The estimate is given the tablet's own list length (entries per particle), the one
//! quantity it cannot know before the run (`run` assumes 16, more than the 11–14 of these
//! tablets); everything else is its layout accounting, which must be within 10% of the
//! allocation.

mod common;

use tabletdem::engine::control::ControlState;
use tabletdem::engine::gpu::GpuSimulation;
use tabletdem::engine::memory::{cpu_estimate_with, gpu_estimate_with, MemoryEstimate};
use tabletdem::engine::{Device, Simulation};
use tabletdem::protocol::compaction::load_to_target;
use tabletdem::protocol::packing::generate_packing;

/// Bound on |estimate / allocated − 1| (the issue's 10%).
const TOLERANCE: f64 = 0.10;

/// `count` PH101 spheres in a die of the 300-sphere tablet's aspect, at 100 MPa.
fn dense(count: u64) -> Simulation {
    let radius = 0.3e-3 * (count as f64 / 300.0).cbrt();
    let setup = common::setup(&common::fast_tablet_toml(
        &format!(r#"{{ material = "PH101", count = {count} }}"#),
        radius,
        "",
        "[analysis]\nenabled = false",
    ));
    let (packing, _) = generate_packing(&setup, &Device::Cpu, false).unwrap();
    load_to_target(&setup, packing, &Device::Cpu, false).unwrap()
}

/// The estimate's part that stays for the whole run (the rebuild peak is transient).
fn steady(e: &MemoryEstimate) -> u64 {
    e.total() - e.rebuild_peak
}

fn check(what: &str, n: usize, estimate: u64, allocated: u64) {
    let ratio = estimate as f64 / allocated as f64;
    eprintln!(
        "{what}, {n} particles: estimate {estimate} B, allocated {allocated} B ({:.0} B/particle), ratio {ratio:.3}",
        allocated as f64 / n as f64
    );
    assert!(
        (ratio - 1.0).abs() <= TOLERANCE,
        "{what}, {n} particles: estimate {estimate} B against {allocated} B allocated"
    );
}

#[test]
fn the_estimate_is_within_ten_percent_of_what_each_engine_allocates() {
    let gpu = common::gpu();
    for count in [300, 1_000, 3_000] {
        let sim = dense(count);
        let n = sim.particles.len();
        let per = sim.neighbours.entries.len() as f64 / n as f64;
        eprintln!("{n} particles at 100 MPa: {per:.1} list entries a particle");
        check(
            "CPU engine",
            n,
            steady(&cpu_estimate_with(n, per)),
            sim.allocated_bytes(),
        );
        if let Some(gpu) = &gpu {
            let g = GpuSimulation::upload(gpu, &sim, None, &ControlState::default()).unwrap();
            check(
                "GPU engine",
                n,
                steady(&gpu_estimate_with(n, per)),
                g.allocated_bytes(),
            );
        }
    }
}
