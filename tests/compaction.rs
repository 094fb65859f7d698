//! Die compaction of a small tablet (SPEC §7) and thread-count determinism (SPEC §11).

mod common;

use common::*;
use tabletdem::engine::Device;
use tabletdem::protocol::compaction::{compact, COLUMNS};
use tabletdem::protocol::packing::generate_packing;

fn column(series: &tabletdem::io::series::Series, name: &str) -> Vec<f64> {
    assert!(COLUMNS.contains(&name));
    series.column(name).unwrap()
}

#[test]
fn small_compaction_reaches_target_and_unloads_out_of_contact() {
    let s = small_tablet(600, 0.4, 100.0);
    let (packing, _) = generate_packing(&s, &Device::Cpu, false).unwrap();
    let out = compact(&s, packing, &Device::Cpu, false).unwrap();
    let sum = &out.summary;
    // Force control turns on the first step at or above the target: within one step's rise.
    assert!(
        sum.peak_pressure_mpa >= 100.0 && sum.peak_pressure_mpa < 101.0,
        "{}",
        sum.peak_pressure_mpa
    );

    let phase = column(&out.series, "phase");
    let porosity = column(&out.series, "porosity");
    let pressure = column(&out.series, "pressure_mpa");
    let contacts = column(&out.series, "upper_punch_contacts");
    let punch = column(&out.series, "upper_punch_z_m");
    // Porosity falls monotonically while loading, compared between rows at least two voxels
    // of punch travel apart (below one voxel the count cannot resolve the volume change).
    let voxel = s.config.numerics.porosity_voxel_m;
    let mut loading: Vec<(f64, f64)> = Vec::new();
    for k in (0..phase.len()).filter(|&k| phase[k] == 0.0) {
        if loading
            .last()
            .is_none_or(|&(z, _)| z - punch[k] >= 2.0 * voxel)
        {
            loading.push((punch[k], porosity[k]));
        }
    }
    assert!(loading.len() > 20, "{} loading rows", loading.len());
    for w in loading.windows(2) {
        assert!(
            w[1].1 < w[0].1,
            "porosity rose while loading: {:?} → {:?}",
            w[0],
            w[1]
        );
    }
    let loading: Vec<f64> = loading.iter().map(|r| r.1).collect();
    assert!(sum.at_peak.porosity < loading[0] - 0.2);
    // Unloading ends with the punch out of contact; ejection follows.
    let first_ejection = phase
        .iter()
        .position(|p| *p == 2.0)
        .expect("an ejection row");
    assert_eq!(contacts[first_ejection], 0.0);
    assert_eq!(pressure[first_ejection], 0.0);
    assert!(phase[..first_ejection].contains(&1.0), "an unloading row");
    // Elastic recovery: porosity grows after the peak.
    assert!(sum.after_unloading.porosity > sum.at_peak.porosity);
    assert!(sum.after_ejection.porosity > 0.0 && sum.after_ejection.porosity < 0.5);
}

#[test]
fn one_and_two_threads_give_identical_results() {
    let s = small_tablet(300, 0.35, 60.0);
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let (packing, _) = generate_packing(&s, &Device::Cpu, false).unwrap();
            compact(&s, packing, &Device::Cpu, false).unwrap()
        })
    };
    let (a, b) = (run(1), run(2));
    assert_eq!(a.sim.particles, b.sim.particles);
    assert_eq!(a.series.rows.len(), b.series.rows.len());
    for (ra, rb) in a.series.rows.iter().zip(&b.series.rows) {
        let bits = |r: &Vec<f64>| r.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(ra), bits(rb));
    }
}
