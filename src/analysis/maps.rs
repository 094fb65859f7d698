//! Cumulative porosity maps (SPEC §10.3): the voxel image of an axis-aligned cuboid and, for
//! each axis, the void fraction along that axis at every position of the other two — three
//! 2-D maps. A voxel is solid when its centre lies strictly inside a sphere, as in
//! [`crate::analysis::porosity`].
//!
//! # Integer voxelisation
//!
//! The image is built twice over, on the CPU here and on the GPU (`shaders/maps.wgsl`,
//! driver [`crate::analysis::maps_gpu`]), and the two must agree voxel for voxel. f32 on the
//! GPU cannot reproduce f64, so neither side tests spheres in floating point: [`quantise`]
//! turns every sphere that crosses the cuboid into integers once, on the host, in units of
//! h/Q (h the voxel edge, Q = [`QUANTA_PER_VOXEL`] = 4096) from the cuboid's `min` corner:
//! c = round((p − min)/h · Q) per axis, r = round(r/h · Q). Voxel centre i then sits at the
//! integer X_i = iQ + Q/2 exactly, and voxel (i, j, k) is solid when
//! (X_i − cx)² + (Y_j − cy)² + (Z_k − cz)² < r² — an integer comparison.
//!
//! Rows are filled by chords: on layer k, E = r² − (Z_k − cz)²; on row j, D = E − (Y_j − cy)²;
//! with w the largest integer such that w² < D ([`isqrt_below`]), the solid voxels of the row
//! are exactly those with X_i ∈ [cx − w, cx + w] (|X_i − cx| ≤ w ⇔ (X_i − cx)² < D for
//! integers), i.e. i from ⌈(cx − w − Q/2)/Q⌉ to ⌊(cx + w − Q/2)/Q⌋ ([`centre_span`]). Every
//! step is an exact integer function: the square root's floating-point guess is followed by
//! exact corrections, so it only decides how fast the answer is found. Both sides therefore
//! compute the same bits and the same counts, and the maps are formed from the counts by one
//! host function ([`SolidCounts::into_maps`]).
//!
//! Ranges: at most [`MAX_VOXELS_PER_AXIS`] voxels per axis (centres below 2^27) and radii up
//! to [`MAX_RADIUS_VOXELS`] (r ≤ 2^29) keep every centre of a sphere that crosses the cuboid
//! inside ±2^30 and every square at most 2^58: within i32 and i64 here, and within the WGSL
//! kernel's i32 coordinates and u32-pair squares.
//!
//! Quantising moves a centre by at most √3/2 · h/Q and a radius by h/(2Q), so the image
//! differs from the f64 one of [`crate::analysis::porosity::VoxelGrid`] only at voxels whose
//! centre lies within (1 + √3)/2 · h/Q (3.3e-10 m at h = 1 µm) of a sphere surface.
//!
//! The stages, each mirrored by a WGSL entry point of the same name: [`voxel_fill`] sets the
//! solid bits of a slab of layers, [`voxel_count`] adds a slab's solid voxels to the three
//! maps' counts (`voxel_count_z`, `voxel_count_y`, `voxel_count_x` on the GPU).

use std::ops::Range;

use glam::DVec3;
use rayon::prelude::*;

use crate::analysis::porosity::set_bits;
use crate::error::{Error, Result};

/// Q: integer steps per voxel edge of the quantised coordinates. A power of two, so that
/// dividing by it is an arithmetic shift in WGSL; 4096 moves a sphere surface by at most
/// (1 + √3)/2 · h/Q (0.33 nm at the 1 µm default voxel) while r² stays within 2^58 for radii
/// up to [`MAX_RADIUS_VOXELS`].
pub const QUANTA_PER_VOXEL: i64 = 4096;

/// Largest sphere radius in voxels (2^17): keeps r·Q ≤ 2^29 and r² ≤ 2^58.
pub const MAX_RADIUS_VOXELS: f64 = 131_072.0;

/// Most voxels along one axis (2^15): keeps voxel centres below 2^27 in quantised units and
/// every per-invocation loop of the WGSL kernels (a column of rows, a row of words) far under
/// llvmpipe's 65,535 iterations.
pub const MAX_VOXELS_PER_AXIS: usize = 32_768;

/// Bitmap bytes the CPU holds at once (one slab of layers).
const CPU_SLAB_BYTES: usize = 64 << 20;

/// A 2-D map, row-major: `values[row * cols + col]`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Map {
    pub rows: usize,
    pub cols: usize,
    pub values: Vec<f64>,
}

impl Map {
    /// The value at (row, col).
    pub fn at(&self, row: usize, col: usize) -> f64 {
        self.values[row * self.cols + col]
    }
}

/// The three cumulative maps of a cuboid.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PorosityMaps {
    /// Void fraction along z, rows y, columns x.
    pub along_z: Map,
    /// Void fraction along y, rows z, columns x.
    pub along_y: Map,
    /// Void fraction along x, rows z, columns y.
    pub along_x: Map,
    /// Voxel counts per axis (x, y, z) and the voxel edge (m).
    pub dims: [usize; 3],
    pub voxel_m: f64,
    pub min: DVec3,
}

/// A sphere in quantised coordinates: centre and radius in units of h/Q from the cuboid's
/// `min` corner (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct VoxelSphere {
    pub x: i32,
    pub y: i32,
    pub z: i32,
    pub r: i32,
}

impl VoxelSphere {
    /// The voxel index ranges (x, y, z) of the sphere's bounding box inside the grid, or
    /// `None` when it covers no voxel centre.
    pub fn bounds(&self, dims: [usize; 3]) -> Option<[(usize, usize); 3]> {
        let r = self.r as i64;
        Some([
            centre_span(self.x as i64, r, dims[0])?,
            centre_span(self.y as i64, r, dims[1])?,
            centre_span(self.z as i64, r, dims[2])?,
        ])
    }
}

/// The voxel grid of a cuboid and the spheres that cross it, quantised ([`quantise`]).
#[derive(Debug, Clone, PartialEq)]
pub struct VoxelSpheres {
    /// Voxels per axis (x, y, z).
    pub dims: [usize; 3],
    pub voxel_m: f64,
    pub min: DVec3,
    pub spheres: Vec<VoxelSphere>,
}

/// Quantises the spheres at `pos` with radii `radius` that cross the cuboid [`min`, `max`]
/// for voxel edge `voxel_m` (module docs). Voxels per axis: the extent over the edge, rounded
/// up (an extent that is a whole number of voxels up to rounding gets exactly that number,
/// as in [`crate::analysis::porosity::VoxelGrid`]).
///
/// Refuses a voxel edge that is not positive, a cuboid with non-finite corners or max < min,
/// more than [`MAX_VOXELS_PER_AXIS`] voxels along an axis, and a sphere crossing the cuboid
/// with a radius over [`MAX_RADIUS_VOXELS`] voxels.
pub fn quantise(
    pos: &[DVec3],
    radius: &[f64],
    min: DVec3,
    max: DVec3,
    voxel_m: f64,
) -> Result<VoxelSpheres> {
    let h = voxel_m;
    if !(h.is_finite() && h > 0.0) {
        return Err(Error::invalid("voxel_m", h, "a positive voxel edge in m"));
    }
    if !(min.is_finite() && max.is_finite()) || max.cmplt(min).any() {
        return Err(Error::invalid(
            "cuboid",
            format!("{min} to {max}"),
            "finite corners with max ≥ min on every axis",
        ));
    }
    let count = |axis: &str, extent: f64| -> Result<usize> {
        let n = ((extent / h) * (1.0 - 1e-12)).ceil().max(1.0);
        if n > MAX_VOXELS_PER_AXIS as f64 {
            return Err(Error::invalid(
                format!("voxels along {axis}"),
                n,
                format!("at most {MAX_VOXELS_PER_AXIS}: a larger voxel_m or a smaller cuboid"),
            ));
        }
        Ok(n as usize)
    };
    let e = max - min;
    let dims = [count("x", e.x)?, count("y", e.y)?, count("z", e.z)?];
    // Every voxel centre lies in [min, min + dims·h]; a sphere reaching no closer than one
    // voxel to that box covers none, quantised or not.
    let hi = min + DVec3::new(dims[0] as f64, dims[1] as f64, dims[2] as f64) * h;
    let q = QUANTA_PER_VOXEL as f64;
    let mut spheres = Vec::new();
    for (i, (&p, &r)) in pos.iter().zip(radius).enumerate() {
        let reach = DVec3::splat(r + h);
        if !(r > 0.0 && (p + reach).cmpge(min).all() && (p - reach).cmple(hi).all()) {
            continue;
        }
        if r / h > MAX_RADIUS_VOXELS {
            return Err(Error::invalid(
                format!("radius of sphere {i}"),
                r,
                format!("at most {MAX_RADIUS_VOXELS} voxels of {h} m: a larger voxel_m"),
            ));
        }
        // Within ±2^30 by the two limits above (module docs).
        let c = ((p - min) / h * q).round();
        spheres.push(VoxelSphere {
            x: c.x as i32,
            y: c.y as i32,
            z: c.z as i32,
            r: (r / h * q).round() as i32,
        });
    }
    Ok(VoxelSpheres {
        dims,
        voxel_m: h,
        min,
        spheres,
    })
}

/// ⌊a / b⌋ for b > 0 and any sign of a (`/` truncates towards zero).
pub fn floor_div(a: i64, b: i64) -> i64 {
    a.div_euclid(b)
}

/// ⌈a / b⌉ for b > 0 and any sign of a.
pub fn ceil_div(a: i64, b: i64) -> i64 {
    -(-a).div_euclid(b)
}

/// The largest w ≥ 0 with w² < d, for 0 < d ≤ 2^60: an f64 guess, then exact corrections
/// (at most one step each way below 2^60, where the guess is within one).
pub fn isqrt_below(d: i64) -> i64 {
    debug_assert!(d > 0 && d <= 1 << 60, "isqrt_below({d})");
    let mut w = ((d - 1) as f64).sqrt() as i64;
    while w * w >= d {
        w -= 1;
    }
    while (w + 1) * (w + 1) < d {
        w += 1;
    }
    w
}

/// Quantised coordinate of voxel centre `i`: iQ + Q/2.
pub fn voxel_centre(i: usize) -> i64 {
    i as i64 * QUANTA_PER_VOXEL + QUANTA_PER_VOXEL / 2
}

/// The voxels among 0..n whose centres lie in [c − w, c + w] (quantised units), or `None`.
pub fn centre_span(c: i64, w: i64, n: usize) -> Option<(usize, usize)> {
    let half = QUANTA_PER_VOXEL / 2;
    let a = ceil_div(c - w - half, QUANTA_PER_VOXEL).max(0);
    let b = floor_div(c + w - half, QUANTA_PER_VOXEL).min(n as i64 - 1);
    (a <= b).then_some((a as usize, b as usize))
}

/// Sets the solid bits of sphere `s` in layer `k`; `layer` holds `dims[1]` rows of `words`
/// u64. One WGSL `voxel_fill` invocation does the same for a block of the rows.
fn fill_sphere_layer(layer: &mut [u64], words: usize, s: &VoxelSphere, k: usize, dims: [usize; 3]) {
    let (r, dz) = (s.r as i64, voxel_centre(k) - s.z as i64);
    let disc = r * r - dz * dz;
    if disc <= 0 {
        return;
    }
    let Some((j0, j1)) = centre_span(s.y as i64, isqrt_below(disc), dims[1]) else {
        return;
    };
    for j in j0..=j1 {
        let dy = voxel_centre(j) - s.y as i64;
        // dy² ≤ w² < disc: the row has a chord.
        let w = isqrt_below(disc - dy * dy);
        if let Some((a, b)) = centre_span(s.x as i64, w, dims[0]) {
            set_bits(&mut layer[j * words..(j + 1) * words], a, b);
        }
    }
}

/// Stage `voxel_fill`: the solid bitmap of the layers `layers`, each `dims[1]` rows of
/// ⌈`dims[0]`/64⌉ u64 (bit i of row j of layer k set when voxel (i, j, k) is solid), filled
/// in parallel over layers. The WGSL entry point of the same name fills u32 words with the
/// same bits.
pub fn voxel_fill(v: &VoxelSpheres, layers: Range<usize>) -> Vec<u64> {
    let [nx, ny, _] = v.dims;
    let words = nx.div_ceil(64);
    let crossing: Vec<&VoxelSphere> = v
        .spheres
        .iter()
        .filter(|s| {
            s.bounds(v.dims)
                .is_some_and(|[_, _, (k0, k1)]| k0 < layers.end && k1 >= layers.start)
        })
        .collect();
    let mut bits = vec![0u64; layers.len() * ny * words];
    bits.par_chunks_mut(ny * words)
        .zip(layers)
        .for_each(|(layer, k)| {
            for s in &crossing {
                fill_sphere_layer(layer, words, s, k, v.dims);
            }
        });
    bits
}

/// Solid voxel counts behind the three maps.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SolidCounts {
    /// Voxels per axis (x, y, z).
    pub dims: [usize; 3],
    /// Solid voxels along z, rows y, columns x.
    pub along_z: Vec<u32>,
    /// Solid voxels along y, rows z, columns x.
    pub along_y: Vec<u32>,
    /// Solid voxels along x, rows z, columns y.
    pub along_x: Vec<u32>,
}

impl SolidCounts {
    /// All zero.
    pub fn new(dims: [usize; 3]) -> Self {
        let [nx, ny, nz] = dims;
        SolidCounts {
            dims,
            along_z: vec![0; ny * nx],
            along_y: vec![0; nz * nx],
            along_x: vec![0; nz * ny],
        }
    }

    /// The void fractions 1 − solid/length of the three maps.
    pub fn into_maps(self, voxel_m: f64, min: DVec3) -> PorosityMaps {
        let [nx, ny, nz] = self.dims;
        let map = |rows: usize, cols: usize, counts: Vec<u32>, length: usize| Map {
            rows,
            cols,
            values: counts
                .iter()
                .map(|&c| 1.0 - c as f64 / length as f64)
                .collect(),
        };
        PorosityMaps {
            along_z: map(ny, nx, self.along_z, nz),
            along_y: map(nz, nx, self.along_y, ny),
            along_x: map(nz, ny, self.along_x, nx),
            dims: self.dims,
            voxel_m,
            min,
        }
    }
}

/// Adds 1 to `row[i]` for every set bit i of `words`.
fn add_bits(row: &mut [u32], words: &[u64]) {
    for (w, &word) in words.iter().enumerate() {
        let mut b = word;
        while b != 0 {
            row[w * 64 + b.trailing_zeros() as usize] += 1;
            b &= b - 1;
        }
    }
}

/// Stage `voxel_count`: adds the solid voxels of the slab `bits` (layers `layers`, as from
/// [`voxel_fill`]) to `counts`: along z per column (in parallel over rows), along y and x per
/// layer (in parallel over layers). Mirrored by the WGSL entry points `voxel_count_z`,
/// `voxel_count_y` and `voxel_count_x`.
pub fn voxel_count(bits: &[u64], layers: Range<usize>, counts: &mut SolidCounts) {
    let [nx, ny, _] = counts.dims;
    let words = nx.div_ceil(64);
    let row = |l: usize, j: usize| &bits[(l * ny + j) * words..(l * ny + j + 1) * words];
    let n = layers.len();
    counts
        .along_z
        .par_chunks_mut(nx)
        .enumerate()
        .for_each(|(j, column_counts)| {
            for l in 0..n {
                add_bits(column_counts, row(l, j));
            }
        });
    counts.along_y[layers.start * nx..layers.end * nx]
        .par_chunks_mut(nx)
        .enumerate()
        .for_each(|(l, along_y)| {
            for j in 0..ny {
                add_bits(along_y, row(l, j));
            }
        });
    counts.along_x[layers.start * ny..layers.end * ny]
        .par_chunks_mut(ny)
        .enumerate()
        .for_each(|(l, along_x)| {
            for (j, c) in along_x.iter_mut().enumerate() {
                *c += row(l, j).iter().map(|w| w.count_ones()).sum::<u32>();
            }
        });
}

/// The solid counts of a quantised cuboid, slab by slab ([`voxel_fill`], [`voxel_count`]).
pub fn solid_counts(v: &VoxelSpheres) -> SolidCounts {
    let [nx, ny, nz] = v.dims;
    let layer_bytes = ny * nx.div_ceil(64) * 8;
    let slab = (CPU_SLAB_BYTES / layer_bytes).clamp(1, nz);
    let mut counts = SolidCounts::new(v.dims);
    for k0 in (0..nz).step_by(slab) {
        let layers = k0..(k0 + slab).min(nz);
        let bits = voxel_fill(v, layers.clone());
        voxel_count(&bits, layers, &mut counts);
    }
    counts
}

/// Cumulative porosity maps of the cuboid [`min`, `max`] for spheres at `pos` with radii
/// `radius`, voxel edge `voxel_m`, or the error of [`quantise`].
pub fn try_porosity_maps(
    pos: &[DVec3],
    radius: &[f64],
    min: DVec3,
    max: DVec3,
    voxel_m: f64,
) -> Result<PorosityMaps> {
    let v = quantise(pos, radius, min, max, voxel_m)?;
    Ok(solid_counts(&v).into_maps(voxel_m, min))
}

/// Cumulative porosity maps of the cuboid [`min`, `max`] for spheres at `pos` with radii
/// `radius`, voxel edge `voxel_m` (the CPU reference of the GPU maps).
///
/// # Panics
///
/// On the inputs [`quantise`] refuses; [`try_porosity_maps`] returns that error instead.
pub fn porosity_maps(
    pos: &[DVec3],
    radius: &[f64],
    min: DVec3,
    max: DVec3,
    voxel_m: f64,
) -> PorosityMaps {
    try_porosity_maps(pos, radius, min, max, voxel_m).unwrap_or_else(|e| panic!("{e}"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::analysis::porosity::{Region, VoxelGrid};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn one_sphere_gives_the_chord_length_map() {
        // A sphere of radius 20 µm centred in a 60 × 60 × 50 µm cuboid, 0.5 µm voxels: the void
        // fraction along z at (x, y) is 1 − 2·sqrt(r² − ρ²)/H.
        let r = 20e-6;
        let c = DVec3::new(30e-6, 30e-6, 25e-6);
        let (min, max) = (DVec3::ZERO, DVec3::new(60e-6, 60e-6, 50e-6));
        let h = 0.5e-6;
        let m = porosity_maps(&[c], &[r], min, max, h);
        assert_eq!(m.dims, [120, 120, 100]);
        let mut worst = 0.0f64;
        for j in 0..120 {
            for i in 0..120 {
                let x = (i as f64 + 0.5) * h - c.x;
                let y = (j as f64 + 0.5) * h - c.y;
                let rho2 = x * x + y * y;
                let chord = if rho2 < r * r {
                    2.0 * (r * r - rho2).sqrt()
                } else {
                    0.0
                };
                let want = 1.0 - chord / 50e-6;
                worst = worst.max((m.along_z.at(j, i) - want).abs());
            }
        }
        // Counting voxel centres along a chord errs by at most one voxel: h/H = 0.01.
        assert!(worst <= h / 50e-6 + 1e-12, "largest error {worst}");
        // The maps along x and y of a sphere are the same disc, by symmetry.
        assert_eq!(m.along_x.values, m.along_y.values);
        // Far from the sphere everything is void.
        assert_eq!(m.along_z.at(0, 0), 1.0);
    }

    #[test]
    fn integer_square_root_below() {
        // Exhaustively against the definition: w² < d ≤ (w + 1)².
        let mut w = 0i64;
        for d in 1..=200_000i64 {
            if (w + 1) * (w + 1) < d {
                w += 1;
            }
            assert_eq!(isqrt_below(d), w, "d = {d}");
        }
        // Around squares up to the largest r² the maps use (2^58) and beyond to 2^60.
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut roots: Vec<i64> = vec![1 << 29, (1 << 29) - 1, 1 << 30, 3_037_000_000 / 3];
        roots.extend((0..2000).map(|_| rng.random_range(1..=1i64 << 30)));
        for s in roots {
            let sq = s * s;
            assert_eq!(isqrt_below(sq), s - 1, "{s}²");
            assert_eq!(isqrt_below(sq + 1), s, "{s}² + 1");
            assert_eq!(isqrt_below(sq - 1), s - 1, "{s}² − 1");
            if s > 1 {
                assert_eq!(isqrt_below(sq - 2 * s + 1), s - 2, "({s} − 1)²");
            }
        }
    }

    #[test]
    fn floor_and_ceil_division_with_negatives() {
        for a in -20_000i64..=20_000 {
            for b in [1i64, 2, 3, 7, QUANTA_PER_VOXEL] {
                let x = a as f64 / b as f64;
                assert_eq!(floor_div(a, b), x.floor() as i64, "{a}/{b}");
                assert_eq!(ceil_div(a, b), x.ceil() as i64, "{a}/{b}");
            }
        }
        let q = QUANTA_PER_VOXEL;
        assert_eq!(floor_div(-(1 << 30) - 1, q), -(1 << 18) - 1);
        assert_eq!(ceil_div(-(1 << 30) - 1, q), -(1 << 18));
    }

    #[test]
    fn centre_spans_include_centres_on_the_interval_ends() {
        let (q, half) = (QUANTA_PER_VOXEL, QUANTA_PER_VOXEL / 2);
        // [X_2, X_5] exactly, then one quantum short on each side.
        let (c, w) = ((voxel_centre(2) + voxel_centre(5)) / 2, 3 * q / 2);
        assert_eq!(centre_span(c, w, 10), Some((2, 5)));
        assert_eq!(centre_span(c, w - 1, 10), Some((3, 4)));
        // Clipped to the grid, and empty outside it or between two centres.
        assert_eq!(centre_span(-3 * q, 4 * q, 10), Some((0, 0)));
        assert_eq!(centre_span(-3 * q, 2 * q, 10), None);
        assert_eq!(centre_span(q, half - 1, 10), None);
        assert_eq!(centre_span(20 * q, 50 * q, 10), Some((0, 9)));
    }

    /// Lattice points (a, b, c) with a² + b² + c² < r².
    fn lattice_count(r: i64) -> u32 {
        let mut n = 0;
        for a in -r..=r {
            for b in -r..=r {
                for c in -r..=r {
                    n += (a * a + b * b + c * c < r * r) as u32;
                }
            }
        }
        n
    }

    #[test]
    fn voxels_on_the_sphere_surface_are_void() {
        // Centred on voxel (5, 5, 5), radius 3 voxels: the centres at (±3, 0, 0), (±1, ±2, ±2)
        // and their permutations lie exactly on the surface and stay void.
        let h = 1e-6;
        let c = DVec3::splat(5.5e-6);
        let m = porosity_maps(&[c], &[3.0 * h], DVec3::ZERO, DVec3::splat(11e-6), h);
        let solid: f64 = m.along_z.values.iter().map(|v| (1.0 - v) * 11.0).sum();
        assert_eq!(solid.round() as u32, lattice_count(3));
        assert_eq!(lattice_count(3), 93);
    }

    #[test]
    fn refuses_what_the_integers_cannot_hold() {
        let (min, max) = (DVec3::ZERO, DVec3::splat(10e-6));
        let p = [DVec3::splat(5e-6)];
        assert!(quantise(&p, &[1e-6], min, max, 0.0).is_err());
        assert!(quantise(&p, &[1e-6], max, min, 1e-6).is_err());
        assert!(quantise(&p, &[1e-6], min, DVec3::new(1.0, 1e-5, 1e-5), 1e-6).is_err());
        let big = MAX_RADIUS_VOXELS * 1e-6 * 1.01;
        let err = quantise(&p, &[big], min, max, 1e-6)
            .unwrap_err()
            .to_string();
        assert!(err.contains("radius of sphere 0"), "{err}");
        // A huge sphere far away is not in the cuboid and does not matter.
        assert!(quantise(&[DVec3::splat(10.0)], &[1.0], min, max, 1e-6).is_ok());
    }

    #[test]
    fn slabs_and_layers_give_the_same_counts() {
        let (pos, rad) = random_spheres(60, 9);
        let v = quantise(
            &pos,
            &rad,
            DVec3::ZERO,
            DVec3::new(70e-6, 50e-6, 40e-6),
            1e-6,
        )
        .unwrap();
        let whole = solid_counts(&v);
        let mut sliced = SolidCounts::new(v.dims);
        for k in 0..v.dims[2] {
            voxel_count(&voxel_fill(&v, k..k + 1), k..k + 1, &mut sliced);
        }
        assert_eq!(whole, sliced);
    }

    /// Overlapping spheres of mixed radii scattered over and around a 70 × 50 × 40 µm box.
    fn random_spheres(n: usize, seed: u64) -> (Vec<DVec3>, Vec<f64>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| {
                let p = DVec3::new(
                    rng.random_range(-10e-6..80e-6),
                    rng.random_range(-10e-6..60e-6),
                    rng.random_range(-10e-6..50e-6),
                );
                (p, rng.random_range(3e-6..12e-6))
            })
            .unzip()
    }

    #[test]
    fn quantised_image_differs_from_the_f64_one_only_at_sphere_surfaces() {
        // Quantising moves a centre by ≤ √3/2·h/Q and a radius by ≤ h/(2Q), so a voxel whose
        // class changes has its centre within (1 + √3)/2·h/Q of some sphere's surface; f64
        // rounding in the old path adds ~1e-20 m here, covered by the 1e-3 margin.
        let h = 0.5e-6;
        let (min, max) = (DVec3::ZERO, DVec3::new(70e-6, 50e-6, 40e-6));
        let (pos, rad) = random_spheres(120, 4);
        let v = quantise(&pos, &rad, min, max, h).unwrap();
        let grid = VoxelGrid::new(&pos, &rad, &Region::Box { min, max }, h);
        assert_eq!(grid.dims, v.dims);
        let [nx, ny, nz] = v.dims;
        let bound = (1.0 + 3f64.sqrt()) / 2.0 * h / QUANTA_PER_VOXEL as f64 * (1.0 + 1e-3);
        let words = nx.div_ceil(64);
        let (mut differing, mut solid) = (0usize, 0usize);
        for k in 0..nz {
            let (new, old) = (voxel_fill(&v, k..k + 1), grid.layer(k));
            for j in 0..ny {
                for i in 0..nx {
                    let bit = |b: &[u64]| b[j * words + i / 64] >> (i % 64) & 1;
                    solid += bit(&new) as usize;
                    if bit(&new) == bit(&old) {
                        continue;
                    }
                    differing += 1;
                    let x = min + (DVec3::new(i as f64, j as f64, k as f64) + 0.5) * h;
                    let gap = pos
                        .iter()
                        .zip(&rad)
                        .map(|(p, r)| ((x - *p).length() - r).abs())
                        .fold(f64::INFINITY, f64::min);
                    assert!(
                        gap <= bound,
                        "voxel ({i}, {j}, {k}) {gap:e} m from a surface"
                    );
                }
            }
        }
        // The differing voxels lie in the shells |x − p| − r ∈ [−bound, bound], which hold
        // about Σ 4πr²·2·bound/h³ voxel centres (≈ 240 here, of 6·10⁵ solid voxels; 3
        // differ, most shell voxels keep their class).
        let shells: f64 = rad
            .iter()
            .map(|r| 4.0 * std::f64::consts::PI * r * r)
            .sum::<f64>()
            * 2.0
            * bound
            / h.powi(3);
        eprintln!("{differing} of {solid} solid voxels differ; shells hold ~{shells:.0}");
        assert!(
            (differing as f64) <= shells,
            "{differing} voxels differ, shells {shells}"
        );
    }
}
