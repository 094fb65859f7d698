//! GPU voxelisation of the cumulative porosity maps (SPEC §10.3) against the CPU reference:
//! the integer voxelisation makes them identical, not merely close, so every test compares
//! with `assert_eq`. Without an adapter the tests skip with a message, unless
//! TABLETDEM_REQUIRE_GPU=1, where they fail.

mod common;

use glam::DVec3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tabletdem::analysis::maps::{isqrt_below, porosity_maps, quantise, solid_counts};
use tabletdem::analysis::maps_gpu::{porosity_maps_gpu, run_isqrt_check, solid_counts_gpu};

#[test]
fn random_packing_maps_match_the_cpu_exactly() {
    let Some(gpu) = common::gpu() else { return };
    // 300 overlapping spheres of radii 3–15 voxels over a 97 × 83 × 61-voxel cuboid and up to
    // 30 µm beyond it on every side, so many are cut by its faces.
    let h = 2e-6;
    let (min, max) = (
        DVec3::new(-50e-6, 10e-6, 0.0),
        DVec3::new(144e-6, 176e-6, 122e-6),
    );
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    let (pos, rad): (Vec<DVec3>, Vec<f64>) = (0..300)
        .map(|_| {
            let t = DVec3::new(
                rng.random_range(0.0..1.0),
                rng.random_range(0.0..1.0),
                rng.random_range(0.0..1.0),
            );
            let p = min - 30e-6 + t * (max - min + 60e-6);
            (p, rng.random_range(6e-6..30e-6))
        })
        .unzip();
    let cpu = porosity_maps(&pos, &rad, min, max, h);
    assert_eq!(cpu.dims, [97, 83, 61]);
    let gpu_maps = porosity_maps_gpu(&gpu, &pos, &rad, min, max, h).unwrap();
    assert_eq!(gpu_maps.along_z.values, cpu.along_z.values);
    assert_eq!(gpu_maps.along_y.values, cpu.along_y.values);
    assert_eq!(gpu_maps.along_x.values, cpu.along_x.values);
    assert_eq!(gpu_maps, cpu);
    // Neither empty nor full.
    let mean = cpu.along_z.values.iter().sum::<f64>() / cpu.along_z.values.len() as f64;
    assert!((0.05..0.95).contains(&mean), "mean void fraction {mean}");

    // Slabs of 7 layers (9 slabs, the last one short) and fill items of 4 rows: the same
    // counts.
    let v = quantise(&pos, &rad, min, max, h).unwrap();
    let words = 97u64.div_ceil(32);
    let counts = solid_counts_gpu(&gpu, &v, 7 * 83 * words * 4, 4).unwrap();
    assert_eq!(counts, solid_counts(&v));
}

#[test]
fn voxels_on_a_gpu_sphere_surface_stay_void() {
    let Some(gpu) = common::gpu() else { return };
    // Centred on voxel (5, 5, 5) with radius 3 voxels: the 93 lattice points strictly
    // inside; the centres at (±3, 0, 0), (±1, ±2, ±2), … lie on the surface and stay void.
    let h = 1e-6;
    let (c, r) = (DVec3::splat(5.5e-6), 3.0 * h);
    let (min, max) = (DVec3::ZERO, DVec3::splat(11e-6));
    let m = porosity_maps_gpu(&gpu, &[c], &[r], min, max, h).unwrap();
    assert_eq!(m, porosity_maps(&[c], &[r], min, max, h));
    let v = quantise(&[c], &[r], min, max, h).unwrap();
    let counts = solid_counts_gpu(&gpu, &v, u64::MAX, u32::MAX).unwrap();
    assert_eq!(counts.along_z.iter().sum::<u32>(), 93);
    assert_eq!(counts.along_z[5 * 11 + 5], 5);
    assert_eq!(counts.along_z[5 * 11 + 8], 0);
}

#[test]
fn a_huge_sphere_through_the_cuboid_matches_the_cpu() {
    let Some(gpu) = common::gpu() else { return };
    // Radius 10⁵ voxels (r² ≈ 2^57 in quantised units), its surface crossing a 64 × 40 × 6
    // voxel cuboid obliquely: the square roots and chords at the top of the integer range.
    let h = 1e-6;
    let (min, max) = (DVec3::ZERO, DVec3::new(64e-6, 40e-6, 6e-6));
    let r = 1e5 * h;
    let normal = DVec3::new(0.3, 0.2, 0.93).normalize();
    let c = DVec3::new(32e-6, 20e-6, 3e-6) - r * normal;
    let v = quantise(&[c], &[r], min, max, h).unwrap();
    let cpu = solid_counts(&v);
    let solid: u32 = cpu.along_z.iter().sum();
    assert!(solid > 0 && solid < 64 * 40 * 6, "{solid} solid voxels");
    assert_eq!(solid_counts_gpu(&gpu, &v, u64::MAX, 3).unwrap(), cpu);
}

#[test]
fn wgsl_square_root_matches_the_cpu_over_the_whole_range() {
    let Some(gpu) = common::gpu() else { return };
    // Every value up to 70,000, then each side of random squares up to 2^60 (roots to 2^30;
    // the maps need r² ≤ 2^58) and of the extremes.
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    let mut values: Vec<u64> = (1..=70_000).collect();
    let mut roots: Vec<u64> = vec![2, 3, 1 << 15, 1 << 16, (1 << 29) - 1, 1 << 29, 1 << 30];
    roots.extend((0..4000).map(|_| rng.random_range(2..=1u64 << 30)));
    for s in roots {
        values.extend([s * s - 2 * s + 1, s * s - 1, s * s, s * s + 1, s * s + s]);
    }
    values.retain(|&d| d <= 1 << 60);
    let want: Vec<u32> = values
        .iter()
        .map(|&d| isqrt_below(d as i64) as u32)
        .collect();
    assert_eq!(run_isqrt_check(&gpu, &values).unwrap(), want);
}
