//! One calibration round (SPEC §8, §11): 8 candidate stiffnesses compacted from the same
//! seeded packing of 100 PH101 spheres, batched vs one by one, on each backend present.
//! Batched is `compact_batch` (the CPU engine runs the tablets in parallel, a GPU runs them
//! as one batch in one engine); one by one is `compact` in turn. The tablet is the fast
//! quasi-static test tablet (punch 0.25 m/s, mass scaling 1e4, dt 1e-6 s, about 4,000
//! steps). Results go into docs/performance.md.

use criterion::{criterion_group, criterion_main, Criterion};
use tabletdem::config::{Config, Setup};
use tabletdem::engine::gpu::Gpu;
use tabletdem::engine::Device;
use tabletdem::protocol::calibrate::with_stiffness;
use tabletdem::protocol::compaction::{compact, compact_batch};
use tabletdem::protocol::packing::generate_packing;

/// Candidates of the round: k1 on a log grid over 2,000–12,000 N/m, kp = 14·k1 (soft
/// enough that every candidate keeps the config's dt, as a batch requires).
const CANDIDATES: usize = 8;

fn setups() -> Vec<Setup> {
    let config = Config::from_toml(
        r#"
        name = "round"
        [formulation]
        components = [{ material = "PH101", count = 100 }]
        [die]
        radius_m = 0.22e-3
        [compaction]
        mean_speed_m_per_s = 0.25
        target_pressure_mpa = 100
        [numerics]
        dt_s = 1e-6
        mass_scaling = 1e4
        output_interval_s = 1e-4
        "#,
        "round",
    )
    .expect("bench config");
    (0..CANDIDATES)
        .map(|k| {
            let k1 = 2000.0 * 6f64.powf(k as f64 / (CANDIDATES - 1) as f64);
            let s = with_stiffness(&config, k1, 14.0 * k1).expect("candidate");
            assert_eq!(s.config.numerics.dt_s, 1e-6, "every candidate keeps dt");
            s
        })
        .collect()
}

fn round(c: &mut Criterion) {
    let setups = setups();
    let refs: Vec<&Setup> = setups.iter().collect();
    let (packing, _) = generate_packing(&setups[0], &Device::Cpu, false).expect("packing");
    let mut devices = vec![("cpu", Device::Cpu)];
    match Gpu::new() {
        Ok(Some(gpu)) => {
            eprintln!(
                "GPU adapter: {} ({})",
                gpu.adapter.name, gpu.adapter.device_type
            );
            devices.push(("gpu", Device::Gpu(Box::new(gpu))));
        }
        _ => eprintln!("no GPU adapter: GPU rounds skipped"),
    }
    // A candidate too soft to reach the target within the stroke fails, as in a real
    // round (a failure is a result of the round, not an error of it); say which, once.
    let probe =
        compact_batch(&refs, vec![packing.clone(); CANDIDATES], &Device::Cpu).expect("round");
    for (s, o) in setups.iter().zip(&probe) {
        if let Err(e) = o {
            eprintln!(
                "candidate k1 = {:.0} N/m fails: {e}",
                s.config.contact.k1_n_per_m
            );
        }
    }
    let mut g = c.benchmark_group("calibration_round_8");
    g.sample_size(10);
    for (name, device) in &devices {
        g.bench_function(format!("{name}_batched"), |b| {
            b.iter(|| {
                compact_batch(&refs, vec![packing.clone(); CANDIDATES], device).expect("round")
            })
        });
        g.bench_function(format!("{name}_one_by_one"), |b| {
            b.iter(|| {
                refs.iter()
                    .map(|s| compact(s, packing.clone(), device, false).is_ok())
                    .collect::<Vec<_>>()
            })
        });
    }
    g.finish();
}

criterion_group!(benches, round);
criterion_main!(benches);
