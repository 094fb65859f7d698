//! Swelling-driven disintegration (SPEC §9) on small tablets: the front and wetting, the
//! ordering of materials and fronts, and CPU against GPU.

mod common;

use tabletdem::config::Setup;
use tabletdem::engine::{Device, Simulation};
use tabletdem::protocol::compaction::compact;
use tabletdem::protocol::disintegration::{disintegrate, SwellOutcome};
use tabletdem::protocol::packing::generate_packing;

/// A 300-sphere tablet of `material`, compacted quickly, with a swelling stage of `end` s at
/// time scaling 1000 (mass scaling 1e4, dt = 1e-6 s: 100 steps per 0.1 s update). The pore
/// analysis is off: tests/pores.rs covers it.
fn setup(material: &str, front: &str, end: f64) -> Setup {
    common::setup(&common::fast_tablet_toml(
        &format!(r#"{{ material = "{material}", count = 300 }}"#),
        0.3e-3,
        "time_scaling = 1e3",
        &format!(
            "[swelling]\ncoupling = \"time_scaled\"\nfront = {front}\nupdate_interval_s = 0.1\n\
             output_interval_s = 0.5\nend_time_s = {end}\n[analysis]\nenabled = false"
        ),
    ))
}

fn ejected(s: &Setup) -> Simulation {
    let (packing, _) = generate_packing(s, &Device::Cpu, false).unwrap();
    compact(s, packing, &Device::Cpu, false).unwrap().sim
}

fn column(o: &SwellOutcome, name: &str) -> Vec<f64> {
    o.series.column(name).unwrap()
}

#[test]
fn particles_swell_only_behind_the_front_which_follows_its_law() {
    let s = setup("PH101", r#"{ a_mm = 0.2, b = 0.6 }"#, 2.0);
    let tablet = ejected(&s);
    let out = disintegrate(&s, tablet, &Device::Cpu, false).unwrap();
    let t = column(&out, "t_s");
    let depth = column(&out, "front_depth_m");
    for (t, y) in t.iter().zip(&depth) {
        let want = 0.2e-3 * t.powf(0.6);
        assert!(
            (y - want).abs() <= 1e-12 * want,
            "depth {y} at {t} s, want {want}"
        );
    }
    let wetted = column(&out, "wetted");
    assert!(
        wetted.windows(2).all(|w| w[1] >= w[0]),
        "wetting is permanent"
    );
    let n = out.sim.particles.len() as f64;
    assert!(wetted[0] > 0.0 && *wetted.last().unwrap() < n, "{wetted:?}");
    // After 2 s the front is 0.30 mm down: every swollen particle is wetted, and every
    // wetted one lies above the lowest front plane (allowing for its motion since).
    let p = &out.sim.particles;
    let top0 = out.summary.initial_height_m;
    let front_z = top0 - depth.last().unwrap();
    for i in 0..p.len() {
        if p.radius[i] > p.radius_dry[i] {
            assert!(p.wetted[i], "particle {i} swelled dry");
        }
        if p.wetted[i] {
            assert!(
                p.pos[i].z >= front_z - 20e-6,
                "particle {i} wetted below the front"
            );
        } else {
            assert_eq!(p.radius[i], p.radius_dry[i]);
        }
    }
    assert!(column(&out, "swelling").last().unwrap() > &0.0);
}

#[test]
fn ccs_swells_faster_than_ph101_and_a_faster_front_swells_faster() {
    let front = r#"{ preset = "ph101_eps22" }"#;
    let run = |material: &str, front: &str| {
        let s = setup(material, front, 40.0);
        let tablet = ejected(&s);
        disintegrate(&s, tablet, &Device::Cpu, false)
            .unwrap()
            .summary
    };
    let ph101 = run("PH101", front);
    let ccs = run("CCS", front);
    eprintln!(
        "time to 90% swelling: PH101 {} s (max ΔH/H0 {:.3}), CCS {} s (max {:.3})",
        ph101.time_to_90_percent_swelling_s,
        ph101.max_swelling,
        ccs.time_to_90_percent_swelling_s,
        ccs.max_swelling
    );
    assert!(ccs.time_to_90_percent_swelling_s < ph101.time_to_90_percent_swelling_s);
    // A front slow enough to govern the swelling (Table 6's ε0 = 10% law crosses this
    // tablet in about 24 s, the swelling itself takes a few seconds), and one three times
    // as fast.
    let slow = run("PH101", r#"{ preset = "ph101_eps10" }"#);
    let fast = run("PH101", r#"{ a_mm = 0.1605, b = 0.7313 }"#);
    eprintln!(
        "PH101, time to 90% swelling: ε0 = 10% front {} s, 3× that front {} s",
        slow.time_to_90_percent_swelling_s, fast.time_to_90_percent_swelling_s
    );
    assert!(fast.time_to_90_percent_swelling_s < slow.time_to_90_percent_swelling_s);
}

#[test]
fn cpu_and_gpu_disintegration_agree() {
    let Some(device) = common::gpu_device() else {
        return;
    };
    let s = setup("PH101", r#"{ preset = "ph101_eps22" }"#, 5.0);
    let tablet = ejected(&s);
    let cpu = disintegrate(&s, tablet.clone(), &Device::Cpu, false).unwrap();
    let gpu = disintegrate(&s, tablet, &device, false).unwrap();
    let (hc, hg) = (column(&cpu, "height_m"), column(&gpu, "height_m"));
    let (wc, wg) = (column(&cpu, "wetted"), column(&gpu, "wetted"));
    assert_eq!(hc.len(), hg.len());
    assert_eq!(wc, wg, "wetted counts at every output");
    for (k, (a, b)) in hc.iter().zip(&hg).enumerate() {
        assert!(
            (a - b).abs() <= 0.01 * a,
            "output {k}: H {a} (CPU) vs {b} (GPU)"
        );
    }
    assert_eq!(gpu.summary.backend, "gpu");
}
