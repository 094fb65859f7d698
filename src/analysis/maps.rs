//! Cumulative porosity maps (SPEC §10.3): the voxel image of an axis-aligned cuboid and, for
//! each axis, the void fraction along that axis at every position of the other two — three
//! 2-D maps. The voxel image is the one of [`crate::analysis::porosity`] (a voxel is void
//! when its centre lies inside no sphere).

use glam::DVec3;
use rayon::prelude::*;

use crate::analysis::porosity::{Region, VoxelGrid};

/// A 2-D map, row-major: `values[row * cols + col]`.
#[derive(Debug, Clone, PartialEq)]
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
#[derive(Debug, Clone, PartialEq)]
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

/// Cumulative porosity maps of the cuboid [`min`, `max`] for spheres at `pos` with radii
/// `radius`, voxel edge `voxel_m`.
pub fn porosity_maps(
    pos: &[DVec3],
    radius: &[f64],
    min: DVec3,
    max: DVec3,
    voxel_m: f64,
) -> PorosityMaps {
    let grid = VoxelGrid::new(pos, radius, &Region::Box { min, max }, voxel_m);
    let [nx, ny, nz] = grid.dims;
    let words = grid.words;
    // Per layer: its solid counts along z (added up over layers) and its rows of the x and
    // y maps (solid counts along y for each x, along x for each y).
    let layers: Vec<(Vec<u32>, Vec<u32>, Vec<u32>)> = (0..nz)
        .into_par_iter()
        .map(|k| {
            let bits = grid.layer(k);
            let mut xy = vec![0u32; nx * ny];
            let mut along_y = vec![0u32; nx];
            let mut along_x = vec![0u32; ny];
            for j in 0..ny {
                let row = &bits[j * words..(j + 1) * words];
                for i in 0..nx {
                    if row[i / 64] >> (i % 64) & 1 == 1 {
                        xy[j * nx + i] = 1;
                        along_y[i] += 1;
                        along_x[j] += 1;
                    }
                }
            }
            (xy, along_y, along_x)
        })
        .collect();
    let mut solid_z = vec![0u32; nx * ny];
    let mut map_y = Vec::with_capacity(nz * nx);
    let mut map_x = Vec::with_capacity(nz * ny);
    for (xy, ay, ax) in &layers {
        for (s, v) in solid_z.iter_mut().zip(xy) {
            *s += v;
        }
        map_y.extend(ay.iter().map(|&c| 1.0 - c as f64 / ny as f64));
        map_x.extend(ax.iter().map(|&c| 1.0 - c as f64 / nx as f64));
    }
    PorosityMaps {
        along_z: Map {
            rows: ny,
            cols: nx,
            values: solid_z
                .iter()
                .map(|&c| 1.0 - c as f64 / nz as f64)
                .collect(),
        },
        along_y: Map {
            rows: nz,
            cols: nx,
            values: map_y,
        },
        along_x: Map {
            rows: nz,
            cols: ny,
            values: map_x,
        },
        dims: [nx, ny, nz],
        voxel_m,
        min,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
}
