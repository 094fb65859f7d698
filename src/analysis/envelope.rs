//! The tablet's envelope from its solid-fraction profiles: a half-density dividing surface.
//!
//! The top surface of SPEC §9 (the mean of a few cell maxima of z + r) and the 99th
//! percentile radius follow single spheres: on a small tablet a handful of edge spheres
//! move the porosity by several points (issue 20: 26.0% vs 30.4% for two engines' 400-sphere
//! tablets that agree within 0.04 pp measured this way). Here the envelope is where the
//! solid fraction falls to half its core value, like a Gibbs dividing surface:
//! - first estimates that a few far spheres cannot move: R̂ = √2 × the median radial
//!   distance of the centres + the mean radius, Ĥ = 2 × their median height + the mean
//!   radius (exact for spheres spread evenly over a cylinder);
//! - the axial profile φ(z) is the solid fraction of each voxel layer within the core disc
//!   (radius R̂/2), smoothed over one mean sphere diameter; its core value is the mean over
//!   the middle half of Ĥ; the top is the first height above the middle where the smoothed
//!   profile falls below half of it;
//! - the radial profile φ(ρ) is the solid fraction of each voxel-wide ring over the middle
//!   half of Ĥ, smoothed likewise; its core value is the mean over ρ ≤ R̂/2; the radius is
//!   the first ring outward where it falls below half.
//!
//! The profiles run to 1.5 R̂ and 1.5 Ĥ at most (no farther than the spheres), plus one
//! diameter of empty space.
//!
//! For a lattice block of spheres the half crossing of the profile smoothed over one layer
//! period is the block's own face (half a layer's solid lies above its mid-plane), so a
//! lattice's envelope is its box (tested). Spheres separated from the tablet by a gap do
//! not move the first crossing, and the profile averages the whole face rather than its
//! highest points.

use glam::{DVec2, DVec3};
use rayon::prelude::*;
use serde::Serialize;

use crate::analysis::porosity::{count_bits, Region, VoxelGrid};

/// The core disc of the axial profile and the core of the radial one, as fractions of the
/// outer radius; the middle of the height likewise (the inner half of each).
pub const CORE_FRACTION: f64 = 0.5;

/// The profiles run this fraction beyond the first estimates of radius and height.
pub const OUTER_MARGIN: f64 = 0.5;

/// Solid and total voxels.
type Counts = (u64, u64);

/// A tablet's envelope: an upright cylinder on the punch face.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Envelope {
    /// From the punch face to the top dividing surface (m).
    pub height_m: f64,
    /// Radius of the side dividing surface (m).
    pub radius_m: f64,
    /// Core solid fractions of the axial and radial profiles.
    pub axial_core_solid_fraction: f64,
    pub radial_core_solid_fraction: f64,
}

/// The half-density envelope of the spheres on a punch face at `base_z_m` around the axis
/// through the origin (see the module's doc), with voxel edge `voxel_m`. `None` when the
/// profiles never reach a core (no spheres, or a region thinner than a few voxels).
pub fn half_density_envelope(
    pos: &[DVec3],
    radius: &[f64],
    base_z_m: f64,
    voxel_m: f64,
) -> Option<Envelope> {
    if pos.is_empty() {
        return None;
    }
    // Robust first estimates that a few far spheres cannot move: spheres spread evenly over
    // a cylinder have their median radial distance at R/√2 and their median height at H/2.
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let mean_r = radius.iter().sum::<f64>() / radius.len() as f64;
    let est_r = std::f64::consts::SQRT_2
        * median(pos.iter().map(|p| p.truncate().length()).collect())
        + mean_r;
    let est_h = 2.0 * median(pos.iter().map(|p| p.z - base_z_m).collect()) + mean_r;
    // The profiles reach half as far again (and no farther than the spheres), plus one
    // diameter of empty space so that the smoothing sees the fall to zero.
    let reach = 1.0 + OUTER_MARGIN;
    let outer_r = 2.0 * mean_r
        + (reach * est_r).min(
            pos.iter()
                .zip(radius)
                .map(|(p, r)| p.truncate().length() + r)
                .fold(0.0, f64::max),
        );
    let outer_top = 2.0 * mean_r
        + (base_z_m + reach * est_h).min(
            pos.iter()
                .zip(radius)
                .map(|(p, r)| p.z + r)
                .fold(base_z_m, f64::max),
        );
    let window = ((2.0 * mean_r / voxel_m).round() as usize).max(1);
    // The radial profile from every `stride`-th middle layer (layers a diameter apart are
    // what is independent; a quarter of the window keeps four samples per diameter).
    let stride = (window / 4).max(1);
    if est_h < 4.0 * voxel_m || est_r < 4.0 * voxel_m {
        return None;
    }
    let region = Region::Cylinder {
        center_xy: DVec2::ZERO,
        radius_m: outer_r,
        z0_m: base_z_m,
        z1_m: outer_top,
    };
    let grid = VoxelGrid::new(pos, radius, &region, voxel_m);
    let [nx, ny, nz] = grid.dims;
    let (lo, h, words) = (grid.lo, voxel_m, grid.words);
    let rings = (outer_r / h).ceil() as usize + 1;
    let disc_r = CORE_FRACTION * est_r;
    let mid = (
        base_z_m + 0.5 * (1.0 - CORE_FRACTION) * est_h,
        base_z_m + 0.5 * (1.0 + CORE_FRACTION) * est_h,
    );
    // Per layer: solid and total voxels in the core disc; for the middle layers, per ring.
    let layers: Vec<(Counts, Option<Vec<Counts>>)> = (0..nz)
        .into_par_iter()
        .map(|k| {
            let z = grid.centre(lo.z, k);
            let bits = grid.layer(k);
            let in_middle = z >= mid.0 && z <= mid.1 && k % stride == 0;
            let mut disc = (0u64, 0u64);
            let mut ring = in_middle.then(|| vec![(0u64, 0u64); rings]);
            for j in 0..ny {
                let y = grid.centre(lo.y, j);
                let row = &bits[j * words..(j + 1) * words];
                if let Some((a, b)) = span(&grid, disc_r, y) {
                    disc.0 += count_bits(row, a, b);
                    disc.1 += (b - a + 1) as u64;
                }
                if let Some(ring) = &mut ring {
                    for i in 0..nx {
                        let x = grid.centre(lo.x, i);
                        let rho = x.hypot(y);
                        if rho > outer_r {
                            continue;
                        }
                        let cell = &mut ring[((rho / h) as usize).min(rings - 1)];
                        cell.0 += (row[i / 64] >> (i % 64)) & 1;
                        cell.1 += 1;
                    }
                }
            }
            (disc, ring)
        })
        .collect();
    let axial: Vec<f64> = layers.iter().map(|((s, t), _)| fraction(*s, *t)).collect();
    let mut radial_counts = vec![(0u64, 0u64); rings];
    for (_, ring) in &layers {
        if let Some(ring) = ring {
            for (acc, c) in radial_counts.iter_mut().zip(ring) {
                acc.0 += c.0;
                acc.1 += c.1;
            }
        }
    }
    let radial: Vec<f64> = radial_counts
        .iter()
        .map(|(s, t)| fraction(*s, *t))
        .collect();
    let axial = smoothed(&axial, window);
    let radial = smoothed(&radial, window);
    // Core values: the middle half of the height, the inner half of the radius.
    let z_of = |k: usize| grid.centre(lo.z, k);
    let axial_core = mean_where(&axial, |k| z_of(k) >= mid.0 && z_of(k) <= mid.1)?;
    let rho_of = |b: usize| (b as f64 + 0.5) * h;
    let radial_core = mean_where(&radial, |b| rho_of(b) <= disc_r)?;
    let start_z = axial
        .iter()
        .enumerate()
        .position(|(k, _)| z_of(k) >= 0.5 * (mid.0 + mid.1))?;
    let top = first_fall(&axial, start_z, 0.5 * axial_core, z_of)?;
    let side = first_fall(&radial, 0, 0.5 * radial_core, rho_of)?;
    Some(Envelope {
        height_m: top - base_z_m,
        radius_m: side,
        axial_core_solid_fraction: axial_core,
        radial_core_solid_fraction: radial_core,
    })
}

/// Voxel span along x of the disc of radius `r` at row y, if any.
fn span(grid: &VoxelGrid<'_>, r: f64, y: f64) -> Option<(usize, usize)> {
    let w2 = r * r - y * y;
    (w2 >= 0.0).then(|| grid.x_span(-w2.sqrt(), w2.sqrt()))?
}

/// Solid fraction, NaN without voxels.
fn fraction(solid: u64, total: u64) -> f64 {
    if total > 0 {
        solid as f64 / total as f64
    } else {
        f64::NAN
    }
}

/// Centred box average over `window` entries (fewer at the ends; NaN entries skipped).
fn smoothed(v: &[f64], window: usize) -> Vec<f64> {
    let half = window / 2;
    (0..v.len())
        .map(|k| {
            let lo = k.saturating_sub(half);
            let hi = (k + window - half).min(v.len());
            let (sum, n) = v[lo..hi]
                .iter()
                .filter(|x| x.is_finite())
                .fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
            if n > 0 {
                sum / n as f64
            } else {
                f64::NAN
            }
        })
        .collect()
}

/// Mean of the finite entries whose index passes `keep`; `None` if none does.
fn mean_where(v: &[f64], keep: impl Fn(usize) -> bool) -> Option<f64> {
    let (sum, n) = v
        .iter()
        .enumerate()
        .filter(|(k, x)| keep(*k) && x.is_finite())
        .fold((0.0, 0usize), |(s, n), (_, x)| (s + x, n + 1));
    (n > 0 && sum > 0.0).then(|| sum / n as f64)
}

/// The coordinate where `profile` first falls below `level` from index `start` on, linearly
/// interpolated between the entries' coordinates `at(k)`; the last coordinate if it never
/// does (the profile is cut by the region's edge).
fn first_fall(profile: &[f64], start: usize, level: f64, at: impl Fn(usize) -> f64) -> Option<f64> {
    let last = profile.len().checked_sub(1)?;
    for k in start.max(1)..profile.len() {
        let (a, b) = (profile[k - 1], profile[k]);
        if b < level && a >= level {
            let f = (a - level) / (a - b);
            return Some(at(k - 1) + f * (at(k) - at(k - 1)));
        }
    }
    Some(at(last))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A simple cubic block of `n` layers of spheres of radius `r` (spacing 2r) on z = 0,
    /// clipped to the centres within `rc` of the axis.
    fn block(n: usize, r: f64, rc: f64) -> (Vec<DVec3>, Vec<f64>) {
        let m = (rc / (2.0 * r)).ceil() as i64;
        let mut pos = vec![];
        for k in 0..n {
            for i in -m..=m {
                for j in -m..=m {
                    let (x, y) = (2.0 * r * i as f64, 2.0 * r * j as f64);
                    if x.hypot(y) <= rc {
                        pos.push(DVec3::new(x, y, r + 2.0 * r * k as f64));
                    }
                }
            }
        }
        let rad = vec![r; pos.len()];
        (pos, rad)
    }

    #[test]
    fn a_lattice_blocks_envelope_is_its_box() {
        let r = 40e-6;
        let (pos, rad) = block(10, r, 0.5e-3);
        let voxel = 2e-6;
        let e = half_density_envelope(&pos, &rad, 0.0, voxel).unwrap();
        // Smoothed over one layer period, the half crossing is the block's face (module
        // doc): within one voxel of 10 layers × 2r, plus the profile's linear
        // interpolation error over one voxel.
        assert!(
            (e.height_m - 20.0 * r).abs() <= voxel,
            "height {} against {}",
            e.height_m,
            20.0 * r
        );
        // Simple cubic: π/6 solid.
        let sc = std::f64::consts::PI / 6.0;
        assert!((e.axial_core_solid_fraction - sc).abs() < 0.02, "{e:?}");
        // The side: the clipped lattice's edge is ragged, so compare with the cylinder of the
        // same cross-section as the spheres' lattice cells ((2r)² each). Its edge ramp spans
        // about one spacing 2r, and the half crossing of a ramp that is not symmetric lies
        // off its mid-point by a fraction of it: within r/4.
        let per_layer = pos.len() as f64 / 10.0;
        let equal_area = (per_layer * 4.0 * r * r / std::f64::consts::PI).sqrt();
        assert!(
            (e.radius_m - equal_area).abs() <= 0.25 * r,
            "radius {} against {equal_area}",
            e.radius_m
        );
    }

    #[test]
    fn spheres_far_away_on_the_punch_do_not_move_the_envelope() {
        let r = 40e-6;
        let (pos, rad) = block(8, r, 0.4e-3);
        let e = half_density_envelope(&pos, &rad, 0.0, 2e-6).unwrap();
        // 3% of the spheres moved 2 mm away, resting on the punch.
        let moved = pos.len() * 3 / 100;
        let mut far = pos.clone();
        for (k, p) in far.iter_mut().take(moved).enumerate() {
            *p = DVec3::new(2e-3 + 2.0 * r * k as f64, 0.0, r);
        }
        let kept: Vec<DVec3> = pos[moved..].to_vec();
        let without = half_density_envelope(&kept, &rad[moved..], 0.0, 2e-6).unwrap();
        let with = half_density_envelope(&far, &rad, 0.0, 2e-6).unwrap();
        eprintln!("whole {e:?}\nwithout {without:?}\nwith the far ones {with:?}");
        // Within one voxel.
        assert!((with.height_m - without.height_m).abs() <= 2e-6);
        assert!((with.radius_m - without.radius_m).abs() <= 2e-6);
        // And the porosity in each envelope within 0.1 pp.
        let porosity = |pos: &[DVec3], rad: &[f64], e: &Envelope| {
            let region = Region::Cylinder {
                center_xy: DVec2::ZERO,
                radius_m: e.radius_m,
                z0_m: 0.0,
                z1_m: e.height_m,
            };
            crate::analysis::porosity::voxel_porosity(pos, rad, &region, 2e-6).porosity
        };
        let (a, b) = (
            porosity(&far, &rad, &with),
            porosity(&kept, &rad[moved..], &without),
        );
        assert!(
            (a - b).abs() <= 1e-3,
            "porosity {a} with the far spheres, {b} without"
        );
        assert!(half_density_envelope(&[], &[], 0.0, 2e-6).is_none());
    }
}
