//! WGSL checks: every module validates with naga, the Rust mirrors match the WGSL layouts,
//! and on an adapter (lavapipe in CI) the WGSL law and double-single arithmetic match the
//! CPU reference. Without an adapter the adapter tests skip with a message, unless
//! TABLETDEM_REQUIRE_GPU=1, where they fail.

mod common;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tabletdem::engine::gpu::kernels::{run_ds_advance, run_law_table};
use tabletdem::engine::gpu::layout::{
    rust_layouts, GpuDsCase, GpuLawCase, GpuNormalHistory, GpuPairParams,
};
use tabletdem::engine::gpu::shaders::{validate, MODULES};
use tabletdem::physics::luding::{luding_normal_force, LudingParams, NormalHistory};

#[test]
fn every_composed_module_validates() {
    for m in MODULES {
        if let Err(e) = validate(m.name, &m.source()) {
            panic!("{}:\n{e}", m.name);
        }
    }
}

#[test]
fn rust_mirrors_match_wgsl_layouts() {
    for (module_name, rust) in rust_layouts() {
        let m = MODULES.iter().find(|m| m.name == module_name).unwrap();
        let module = validate(m.name, &m.source()).unwrap();
        let mut layouter = naga::proc::Layouter::default();
        layouter.update(module.to_ctx()).unwrap();
        let (handle, ty) = module
            .types
            .iter()
            .find(|(_, t)| t.name.as_deref() == Some(rust.wgsl_name))
            .unwrap_or_else(|| panic!("struct {} not in {module_name}", rust.wgsl_name));
        let naga::TypeInner::Struct { members, span } = &ty.inner else {
            panic!("{} is not a struct", rust.wgsl_name);
        };
        assert_eq!(*span as usize, rust.size, "size of {}", rust.wgsl_name);
        assert_eq!(layouter[handle].size as usize, rust.size);
        for (name, offset) in &rust.fields {
            let member = members
                .iter()
                .find(|m| m.name.as_deref() == Some(*name))
                .unwrap_or_else(|| panic!("{}.{name} missing in WGSL", rust.wgsl_name));
            assert_eq!(
                member.offset as usize, *offset,
                "offset of {}.{name}",
                rust.wgsl_name
            );
        }
    }
}

/// Random law inputs covering every branch: fresh contacts, loading below and beyond the
/// plastic limit, unloading on k2, the adhesive region approaching and separating.
fn law_cases(n: usize) -> (Vec<GpuLawCase>, Vec<GpuPairParams>, Vec<LudingParams>) {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let params = [
        LudingParams {
            k1: 1e4,
            kp: 1.4e5,
            kc: 1e3,
            phi_f: 0.999,
        },
        LudingParams {
            k1: 5e3,
            kp: 2e4,
            kc: 0.0,
            phi_f: 0.5,
        },
        LudingParams {
            k1: 2e4,
            kp: 3e5,
            kc: 4e3,
            phi_f: 0.9,
        },
    ];
    let gpu_params = params
        .iter()
        .map(|p| GpuPairParams {
            k1: p.k1 as f32,
            kp: p.kp as f32,
            kc: p.kc as f32,
            phi_f: p.phi_f as f32,
            ..Default::default()
        })
        .collect();
    let cases = (0..n)
        .map(|i| {
            let pair = (i % params.len()) as u32;
            let p = &params[pair as usize];
            let r_star = rng.random_range(15e-6f32..90e-6);
            let lim = p.delta_lim(r_star as f64) as f32;
            let kind = i / params.len() % 6;
            let dmax = rng.random_range(0.01f32..1.6) * lim;
            let k2 = p.k2(dmax as f64, r_star as f64) as f32;
            let d0 = ((1.0 - p.k1 as f32 / k2) * dmax).min(p.phi_f as f32 * r_star);
            let (delta, h) = match kind {
                0 => (rng.random_range(0.0f32..0.9) * lim, [0.0, 0.0, 0.0]),
                1 => (dmax * rng.random_range(1.0f32..1.3), [dmax, d0, dmax]),
                2 => {
                    let d = d0 + (dmax - d0) * rng.random_range(0.05f32..0.95);
                    (d, [dmax, d0, d * 1.01])
                }
                3 => {
                    let d = d0 * rng.random_range(0.01f32..0.5);
                    (d, [dmax, d0, d * rng.random_range(1.05f32..2.0)])
                }
                4 => {
                    let d = d0 * rng.random_range(0.01f32..0.5);
                    (d, [dmax, d0, d * rng.random_range(0.5f32..0.95)])
                }
                _ => (
                    rng.random_range(1.0f32..1.5) * lim,
                    [lim * 0.99, d0, lim * 0.99],
                ),
            };
            GpuLawCase {
                delta,
                r_star,
                pair,
                _pad: 0,
                history: GpuNormalHistory {
                    delta_max: h[0],
                    delta0: h[1],
                    delta_prev: h[2],
                    _pad: 0.0,
                },
            }
        })
        .collect();
    (cases, gpu_params, params.to_vec())
}

#[test]
fn wgsl_contact_law_matches_the_rust_law_on_ten_thousand_cases() {
    let Some(gpu) = common::gpu() else { return };
    let (cases, gpu_params, params) = law_cases(12_000);
    let results = run_law_table(&gpu, &cases, &gpu_params).unwrap();
    assert_eq!(results.len(), cases.len());
    let mut branches = [0usize; 4];
    let mut worst: f64 = 0.0; // error relative to |F| + kp·δ
    for (c, r) in cases.iter().zip(&results) {
        let p = &params[c.pair as usize];
        // The Rust law in f64 from the same f32 inputs.
        let mut h: NormalHistory = (&c.history).into();
        let delta = c.delta as f64;
        let f = luding_normal_force(delta, c.r_star as f64, p, &mut h);
        let k2 = p.k2(c.history.delta_max as f64, c.r_star as f64);
        let f_star = k2 * (delta - h.delta0.min(delta));
        branches[if f < 0.0 && (f + p.kc * delta).abs() < 1e-9 * p.kc * delta {
            2
        } else if f == p.k1 * delta {
            0
        } else if f_star > 0.0 {
            1
        } else {
            3
        }] += 1;
        // Tolerance: 1e-5 relative, with an absolute floor of 1e-5·kp·δ — the force scale of
        // the contact — for results that cancel (k2(δ − δ0) with δ ≈ δ0 loses the leading
        // digits of f32 inputs).
        let floor = 1e-5 * p.kp * delta;
        let diff = (r.force as f64 - f).abs();
        worst = worst.max(diff / (f.abs() + floor / 1e-5).max(1e-300));
        assert!(
            diff <= 1e-5 * f.abs() + floor,
            "case {c:?}: GPU {} vs CPU {f}",
            r.force
        );
        for (g, want) in [
            (r.history.delta_max, h.delta_max),
            (r.history.delta0, h.delta0),
            (r.history.delta_prev, h.delta_prev),
        ] {
            assert!(
                (g as f64 - want).abs() <= 1e-5 * want.abs() + 1e-5 * delta,
                "history of {c:?}: {g} vs {want}"
            );
        }
    }
    // Every branch of Eq. 1 was exercised.
    assert!(
        branches.iter().all(|&b| b > 100),
        "branch counts {branches:?}"
    );
    eprintln!("law table: branch counts {branches:?}, worst scaled error {worst:e}");
}

#[test]
fn double_single_positions_advance_by_sub_ulp_steps() {
    let Some(gpu) = common::gpu() else { return };
    // SPEC §5: z = 1.5 mm, v = 1 mm/s, dt = 1e-8 s: 1e-11 m per step, below one f32 ulp
    // (1.2e-10 m). 100,000 steps must move it by 1e-6 m.
    let step = 1e-3f32 * 1e-8;
    let cases = [GpuDsCase::new(1.5e-3, 0.0, step, 100_000)];
    let out = run_ds_advance(&gpu, &cases).unwrap();
    let moved = (out[0].hi as f64 - 1.5e-3f32 as f64) + out[0].lo as f64;
    let want = 100_000.0 * step as f64;
    assert!(
        (moved - want).abs() <= 1e-4 * want,
        "moved {moved:e} m, want {want:e} m"
    );
    // Plain f32 would not move at all.
    let mut plain = 1.5e-3f32;
    for _ in 0..1000 {
        plain += step;
    }
    assert_eq!(plain, 1.5e-3f32);
}
