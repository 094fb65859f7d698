//! Voxel porosity (article Eq. 13, SPEC §10.1): the fraction of voxel centres of a region
//! that lie inside no sphere.
//!
//! Rows of voxels along x are filled analytically: on the row at (y, z) a sphere covers the
//! chord x ∈ [xc − w, xc + w], w = sqrt(r² − dy² − dz²), so the cost is one bit-range fill
//! per chord rather than one test per voxel and sphere.

use glam::{DVec2, DVec3};
use rayon::prelude::*;
use serde::Serialize;

/// Default voxel edge (m): SPEC §10.1.
pub const DEFAULT_VOXEL_M: f64 = 2e-6;

/// A region in which porosity is measured.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub enum Region {
    /// Upright cylinder: axis through `center_xy`, from `z0_m` to `z1_m`.
    Cylinder {
        center_xy: DVec2,
        radius_m: f64,
        z0_m: f64,
        z1_m: f64,
    },
    /// Axis-aligned box.
    Box { min: DVec3, max: DVec3 },
}

impl Region {
    /// The region's axis-aligned bounding box.
    pub fn bounds(&self) -> (DVec3, DVec3) {
        match *self {
            Region::Cylinder {
                center_xy,
                radius_m,
                z0_m,
                z1_m,
            } => (
                DVec3::new(center_xy.x - radius_m, center_xy.y - radius_m, z0_m),
                DVec3::new(center_xy.x + radius_m, center_xy.y + radius_m, z1_m),
            ),
            Region::Box { min, max } => (min, max),
        }
    }

    /// x-interval of the region on the row at (y, z), if any.
    fn row_span(&self, y: f64, z: f64) -> Option<(f64, f64)> {
        match *self {
            Region::Cylinder {
                center_xy,
                radius_m,
                z0_m,
                z1_m,
            } => {
                let dy = y - center_xy.y;
                let h2 = radius_m * radius_m - dy * dy;
                (z >= z0_m && z <= z1_m && h2 >= 0.0).then(|| {
                    let h = h2.sqrt();
                    (center_xy.x - h, center_xy.x + h)
                })
            }
            Region::Box { min, max } => {
                (y >= min.y && y <= max.y && z >= min.z && z <= max.z).then_some((min.x, max.x))
            }
        }
    }

    /// Exact volume of the region (m³).
    pub fn volume_m3(&self) -> f64 {
        match *self {
            Region::Cylinder {
                radius_m,
                z0_m,
                z1_m,
                ..
            } => std::f64::consts::PI * radius_m * radius_m * (z1_m - z0_m),
            Region::Box { min, max } => {
                let e = max - min;
                e.x * e.y * e.z
            }
        }
    }
}

/// Result of a voxel count.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Porosity {
    pub porosity: f64,
    pub voxels: u64,
    pub void_voxels: u64,
    pub voxel_m: f64,
}

/// The voxel grid of a region over a sphere set: dimensions, and the spheres binned along z
/// so that each voxel layer is filled from the few spheres that cross it.
pub struct VoxelGrid<'a> {
    pos: &'a [DVec3],
    radius: &'a [f64],
    pub lo: DVec3,
    pub voxel_m: f64,
    pub dims: [usize; 3],
    /// u64 words per voxel row along x.
    pub words: usize,
    bins: Vec<Vec<u32>>,
    bin_m: f64,
}

impl<'a> VoxelGrid<'a> {
    /// The grid over the bounding box of `region` with voxel edge `voxel_m`.
    pub fn new(pos: &'a [DVec3], radius: &'a [f64], region: &Region, voxel_m: f64) -> Self {
        let h = voxel_m;
        let (lo, hi) = region.bounds();
        // Voxels per axis; an extent that is a whole number of voxels up to rounding gets
        // exactly that number.
        let n = |a: f64, b: f64| ((((b - a) / h) * (1.0 - 1e-12)).ceil() as usize).max(1);
        let dims = [n(lo.x, hi.x), n(lo.y, hi.y), n(lo.z, hi.z)];
        // Spheres touching the region's box, binned along z by the bins their extent covers.
        let candidates: Vec<usize> = (0..pos.len())
            .filter(|&i| {
                let (p, r) = (pos[i], radius[i]);
                p.x + r >= lo.x
                    && p.x - r <= hi.x
                    && p.y + r >= lo.y
                    && p.y - r <= hi.y
                    && p.z + r >= lo.z
                    && p.z - r <= hi.z
            })
            .collect();
        let mean_r = if candidates.is_empty() {
            h
        } else {
            candidates.iter().map(|&i| radius[i]).sum::<f64>() / candidates.len() as f64
        };
        let bin_m = mean_r.max(h);
        let nbz = ((hi.z - lo.z) / bin_m).floor() as usize + 1;
        let mut grid = VoxelGrid {
            pos,
            radius,
            lo,
            voxel_m: h,
            dims,
            words: dims[0].div_ceil(64),
            bins: vec![Vec::new(); nbz],
            bin_m,
        };
        for &i in &candidates {
            let (p, r) = (pos[i], radius[i]);
            let (b0, b1) = (grid.zbin(p.z - r), grid.zbin(p.z + r));
            for bin in &mut grid.bins[b0..=b1] {
                bin.push(i as u32);
            }
        }
        grid
    }

    fn zbin(&self, v: f64) -> usize {
        let nbz = self.bins.len();
        (((v - self.lo.z) / self.bin_m).floor().max(0.0) as usize).min(nbz - 1)
    }

    /// Centre coordinate of voxel `i` along an axis starting at `origin`.
    pub fn centre(&self, origin: f64, i: usize) -> f64 {
        origin + (i as f64 + 0.5) * self.voxel_m
    }

    /// Fractional voxel index whose centre is at coordinate `v` (centres at o + (i + ½)h).
    fn index_of(&self, v: f64, origin: f64) -> f64 {
        (v - origin) / self.voxel_m - 0.5
    }

    /// Voxel span [a, b] along x of the x-interval [x0, x1], if any.
    pub fn x_span(&self, x0: f64, x1: f64) -> Option<(usize, usize)> {
        let a = ceil_i64(self.index_of(x0, self.lo.x)).max(0);
        let b = floor_i64(self.index_of(x1, self.lo.x)).min(self.dims[0] as i64 - 1);
        (a <= b).then_some((a as usize, b as usize))
    }

    /// Solid bitmap of layer `k`: `dims[1]` rows of `words` u64, bit i of row j set when the
    /// voxel centre (i, j, k) lies inside a sphere. Each sphere crossing the layer covers a
    /// disc; each voxel row of the disc gets the sphere's chord set.
    pub fn layer(&self, k: usize) -> Vec<u64> {
        let [_, ny, _] = self.dims;
        let (lo, words) = (self.lo, self.words);
        let z = self.centre(lo.z, k);
        let mut bits = vec![0u64; ny * words];
        for &s in &self.bins[self.zbin(z)] {
            let s = s as usize;
            let (p, r) = (self.pos[s], self.radius[s]);
            let dz = z - p.z;
            let disc2 = r * r - dz * dz;
            if disc2 <= 0.0 {
                continue;
            }
            let disc = disc2.sqrt();
            let j0 = ceil_i64(self.index_of(p.y - disc, lo.y)).max(0);
            let j1 = floor_i64(self.index_of(p.y + disc, lo.y)).min(ny as i64 - 1);
            for j in j0..=j1 {
                let dy = self.centre(lo.y, j as usize) - p.y;
                let w2 = disc2 - dy * dy;
                if w2 <= 0.0 {
                    continue;
                }
                let w = w2.sqrt();
                if let Some((a, e)) = self.x_span(p.x - w, p.x + w) {
                    let row = j as usize * words;
                    set_bits(&mut bits[row..row + words], a, e);
                }
            }
        }
        bits
    }
}

/// Porosity of `region` for spheres at `pos` with radii `radius`, voxel edge `voxel_m`.
///
/// Layer by layer (one z per voxel layer, in parallel, [`VoxelGrid::layer`]); then the bits
/// inside the region's span of each row are counted. The work is one bit-range fill per
/// (sphere, row) chord.
pub fn voxel_porosity(pos: &[DVec3], radius: &[f64], region: &Region, voxel_m: f64) -> Porosity {
    let grid = VoxelGrid::new(pos, radius, region, voxel_m);
    let [_, ny, nz] = grid.dims;
    let words = grid.words;
    let lo = grid.lo;
    let (total, void): (u64, u64) = (0..nz)
        .into_par_iter()
        .map(|k| {
            let z = grid.centre(lo.z, k);
            // The region's voxel span of every row of this layer.
            let spans: Vec<Option<(usize, usize)>> = (0..ny)
                .map(|j| {
                    let (x0, x1) = region.row_span(grid.centre(lo.y, j), z)?;
                    grid.x_span(x0, x1)
                })
                .collect();
            if spans.iter().all(Option::is_none) {
                return (0, 0);
            }
            let bits = grid.layer(k);
            let (mut total, mut void) = (0u64, 0u64);
            for (j, span) in spans.iter().enumerate() {
                if let Some((a, b)) = *span {
                    let n = (b - a + 1) as u64;
                    total += n;
                    void += n - count_bits(&bits[j * words..(j + 1) * words], a, b);
                }
            }
            (total, void)
        })
        .reduce(|| (0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
    Porosity {
        // A region with no voxel (zero or undefined extent) has no porosity: NaN, never a
        // false 0.
        porosity: if total > 0 {
            void as f64 / total as f64
        } else {
            f64::NAN
        },
        voxels: total,
        void_voxels: void,
        voxel_m,
    }
}

/// ⌊x⌋ without a libm call (x well inside the i64 range).
fn floor_i64(x: f64) -> i64 {
    let i = x as i64;
    i - ((i as f64) > x) as i64
}

/// ⌈x⌉ without a libm call.
fn ceil_i64(x: f64) -> i64 {
    let i = x as i64;
    i + ((i as f64) < x) as i64
}

/// Sets bits a..=b.
pub(crate) fn set_bits(bits: &mut [u64], a: usize, b: usize) {
    let (wa, wb) = (a / 64, b / 64);
    let mask_from = |i: usize| !0u64 << (i % 64);
    let mask_to = |i: usize| !0u64 >> (63 - i % 64);
    if wa == wb {
        bits[wa] |= mask_from(a) & mask_to(b);
    } else {
        bits[wa] |= mask_from(a);
        for w in &mut bits[wa + 1..wb] {
            *w = !0;
        }
        bits[wb] |= mask_to(b);
    }
}

/// Counts set bits in a..=b.
pub(crate) fn count_bits(bits: &[u64], a: usize, b: usize) -> u64 {
    let (wa, wb) = (a / 64, b / 64);
    let mask_from = |i: usize| !0u64 << (i % 64);
    let mask_to = |i: usize| !0u64 >> (63 - i % 64);
    if wa == wb {
        return (bits[wa] & mask_from(a) & mask_to(b)).count_ones() as u64;
    }
    let mut c = (bits[wa] & mask_from(a)).count_ones() as u64;
    for w in &bits[wa + 1..wb] {
        c += w.count_ones() as u64;
    }
    c + (bits[wb] & mask_to(b)).count_ones() as u64
}

/// Volume of the lens shared by two spheres of radii `r1`, `r2` at centre distance `d` (m³).
pub fn lens_volume(r1: f64, r2: f64, d: f64) -> f64 {
    if d >= r1 + r2 {
        return 0.0;
    }
    if d <= (r1 - r2).abs() {
        let r = r1.min(r2);
        return 4.0 / 3.0 * std::f64::consts::PI * r.powi(3);
    }
    std::f64::consts::PI
        * (r1 + r2 - d).powi(2)
        * (d * d + 2.0 * d * r2 - 3.0 * r2 * r2 + 2.0 * d * r1 + 6.0 * r1 * r2 - 3.0 * r1 * r1)
        / (12.0 * d)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::f64::consts::PI;

    fn sphere_volume(r: f64) -> f64 {
        4.0 / 3.0 * PI * r.powi(3)
    }

    #[test]
    fn integer_floor_and_ceil() {
        for x in [-2.5, -2.0, -0.1, 0.0, 0.1, 1.0, 1.9, 7.0] {
            assert_eq!(floor_i64(x), x.floor() as i64, "{x}");
            assert_eq!(ceil_i64(x), x.ceil() as i64, "{x}");
        }
    }

    #[test]
    fn bit_ranges() {
        let mut b = vec![0u64; 3];
        set_bits(&mut b, 3, 130);
        assert_eq!(count_bits(&b, 0, 191), 128);
        assert_eq!(count_bits(&b, 60, 70), 11);
        set_bits(&mut b, 150, 150);
        assert_eq!(count_bits(&b, 131, 191), 1);
    }

    #[test]
    fn lens_volume_limits() {
        assert_eq!(lens_volume(1.0, 1.0, 2.0), 0.0);
        assert!((lens_volume(1.0, 0.5, 0.2) - sphere_volume(0.5)).abs() < 1e-15);
        // Equal spheres: V = π(4r + d)(2r − d)²/12.
        let (r, d) = (1.0, 1.2);
        assert!(
            (lens_volume(r, r, d) - PI * (4.0 * r + d) * (2.0 * r - d).powi(2) / 12.0).abs()
                < 1e-14
        );
    }

    /// Random non-overlapping spheres of tablet-like radii well inside the region.
    fn separated_spheres(n: usize, lo: DVec3, hi: DVec3, seed: u64) -> (Vec<DVec3>, Vec<f64>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (mut pos, mut rad) = (Vec::<DVec3>::new(), Vec::<f64>::new());
        while pos.len() < n {
            let r = rng.random_range(20e-6..60e-6);
            let p = DVec3::new(
                rng.random_range(lo.x + r..hi.x - r),
                rng.random_range(lo.y + r..hi.y - r),
                rng.random_range(lo.z + r..hi.z - r),
            );
            if pos.iter().zip(&rad).all(|(q, s)| (*q - p).length() > r + s) {
                pos.push(p);
                rad.push(r);
            }
        }
        (pos, rad)
    }

    #[test]
    fn box_porosity_converges_for_separated_spheres() {
        let (lo, hi) = (DVec3::ZERO, DVec3::new(400e-6, 300e-6, 350e-6));
        let (pos, rad) = separated_spheres(60, lo, hi, 3);
        let region = Region::Box { min: lo, max: hi };
        let exact = 1.0 - rad.iter().map(|&r| sphere_volume(r)).sum::<f64>() / region.volume_m3();
        let mut errors = vec![];
        for h in [8e-6, 4e-6, DEFAULT_VOXEL_M, 1e-6] {
            let p = voxel_porosity(&pos, &rad, &region, h);
            errors.push((p.porosity - exact).abs());
        }
        // < 0.5 percentage points at the default voxel, and shrinking with the voxel.
        assert!(errors[2] < 0.005, "{errors:?}");
        assert!(errors[3] < errors[0], "{errors:?}");
    }

    #[test]
    fn cylinder_porosity_of_an_overlapping_pair_uses_the_lens() {
        let (r1, r2, d) = (80e-6, 60e-6, 100e-6);
        let pos = vec![
            DVec3::new(-40e-6, 0.0, 150e-6),
            DVec3::new(60e-6, 0.0, 150e-6),
        ];
        let rad = vec![r1, r2];
        assert!(((pos[1] - pos[0]).length() - d).abs() < 1e-18);
        let region = Region::Cylinder {
            center_xy: DVec2::ZERO,
            radius_m: 200e-6,
            z0_m: 0.0,
            z1_m: 300e-6,
        };
        let solid = sphere_volume(r1) + sphere_volume(r2) - lens_volume(r1, r2, d);
        let exact = 1.0 - solid / region.volume_m3();
        let p = voxel_porosity(&pos, &rad, &region, DEFAULT_VOXEL_M);
        assert!(
            (p.porosity - exact).abs() < 0.005,
            "{} vs {exact}",
            p.porosity
        );
        let fine = voxel_porosity(&pos, &rad, &region, 1e-6);
        assert!(
            (fine.porosity - exact).abs() < 0.001,
            "{} vs {exact}",
            fine.porosity
        );
        // Counting the lens twice would be visibly wrong at this resolution.
        let doubled = 1.0 - (sphere_volume(r1) + sphere_volume(r2)) / region.volume_m3();
        assert!((fine.porosity - doubled).abs() > 5.0 * (fine.porosity - exact).abs());
    }

    #[test]
    fn empty_region_is_all_void_and_full_sphere_is_solid() {
        let region = Region::Box {
            min: DVec3::ZERO,
            max: DVec3::splat(10e-6),
        };
        assert_eq!(voxel_porosity(&[], &[], &region, 1e-6).porosity, 1.0);
        let p = voxel_porosity(&[DVec3::splat(5e-6)], &[1e-3], &region, 1e-6);
        assert_eq!(p.porosity, 0.0);
        assert_eq!(p.voxels, 1000);
    }

    #[test]
    fn a_region_without_voxels_has_no_porosity() {
        // A tablet that fell apart has no measurable top surface: an undefined height.
        for z1 in [0.0, f64::NAN] {
            let region = Region::Cylinder {
                center_xy: glam::DVec2::ZERO,
                radius_m: 1e-4,
                z0_m: 0.0,
                z1_m: z1,
            };
            let p = voxel_porosity(&[DVec3::splat(5e-6)], &[1e-5], &region, 1e-6);
            assert!(p.porosity.is_nan() && p.voxels == 0, "{z1}: {p:?}");
        }
    }
}
