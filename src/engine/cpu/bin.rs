//! Stage 1, `bin`: cell index per particle and a counting sort by cell (counts, exclusive
//! prefix scan, scatter), as SPEC §11 describes.

use glam::DVec3;

use crate::engine::sizing::{grid_shape, CPU_CELLS_PER_PARTICLE, MIN_CELLS};

/// Uniform cell grid over the particles' bounding box, with particles sorted by cell.
#[derive(Debug, Clone, Default)]
pub struct CellGrid {
    pub origin: DVec3,
    pub cell_m: f64,
    pub dims: [u32; 3],
    /// Exclusive prefix sum of the per-cell counts (length cells + 1).
    pub cell_start: Vec<u32>,
    /// Particle indices sorted by cell (stable: by index within a cell).
    pub sorted: Vec<u32>,
    /// Cell of each particle.
    pub cell_of: Vec<u32>,
}

impl CellGrid {
    /// Integer cell coordinates of a position (clamped into the grid).
    pub fn coords(&self, p: DVec3) -> [i64; 3] {
        let c = (p - self.origin) / self.cell_m;
        [
            (c.x.floor() as i64).clamp(0, self.dims[0] as i64 - 1),
            (c.y.floor() as i64).clamp(0, self.dims[1] as i64 - 1),
            (c.z.floor() as i64).clamp(0, self.dims[2] as i64 - 1),
        ]
    }

    /// Linear index of cell coordinates.
    pub fn index(&self, c: [i64; 3]) -> usize {
        (c[0] as usize)
            + self.dims[0] as usize * (c[1] as usize + self.dims[1] as usize * c[2] as usize)
    }

    /// Particles in cell `index`.
    pub fn cell(&self, index: usize) -> &[u32] {
        &self.sorted[self.cell_start[index] as usize..self.cell_start[index + 1] as usize]
    }
}

/// Bins `pos` into cells of at least `min_cell_m` (the largest interaction distance).
pub fn bin(pos: &[DVec3], min_cell_m: f64) -> CellGrid {
    if pos.is_empty() {
        return CellGrid {
            cell_m: min_cell_m,
            dims: [1, 1, 1],
            cell_start: vec![0, 0],
            ..Default::default()
        };
    }
    let (lo, hi) = pos.iter().fold(
        (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)),
        |(lo, hi), p| (lo.min(*p), hi.max(*p)),
    );
    let extent = (hi - lo).max(DVec3::splat(0.0));
    let limit = (CPU_CELLS_PER_PARTICLE as f64 * pos.len() as f64).max(MIN_CELLS as f64);
    let (cell, d) = grid_shape(extent, min_cell_m, limit);
    let mut grid = CellGrid {
        origin: lo,
        cell_m: cell,
        dims: [d[0] as u32, d[1] as u32, d[2] as u32],
        ..Default::default()
    };
    let ncells = (d[0] * d[1] * d[2]) as usize;
    grid.cell_of = pos
        .iter()
        .map(|p| grid.index(grid.coords(*p)) as u32)
        .collect();
    // Counting sort: counts, exclusive scan, scatter.
    let mut start = vec![0u32; ncells + 1];
    for &c in &grid.cell_of {
        start[c as usize + 1] += 1;
    }
    for i in 0..ncells {
        start[i + 1] += start[i];
    }
    let mut cursor = start.clone();
    let mut sorted = vec![0u32; pos.len()];
    for (i, &c) in grid.cell_of.iter().enumerate() {
        sorted[cursor[c as usize] as usize] = i as u32;
        cursor[c as usize] += 1;
    }
    grid.cell_start = start;
    grid.sorted = sorted;
    grid
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counting_sort_groups_by_cell_stably() {
        let pos = vec![
            DVec3::new(0.0, 0.0, 0.0),
            DVec3::new(2.5, 0.0, 0.0),
            DVec3::new(0.5, 0.5, 0.0),
            DVec3::new(2.1, 0.2, 0.0),
        ];
        let g = bin(&pos, 1.0);
        assert_eq!(g.dims, [3, 1, 1]);
        assert_eq!(g.cell(0), &[0, 2]);
        assert_eq!(g.cell(2), &[1, 3]);
        assert_eq!(*g.cell_start.last().unwrap(), 4);
    }

    #[test]
    fn far_outlier_enlarges_cells_instead_of_exhausting_memory() {
        let mut pos = vec![DVec3::ZERO; 10];
        pos.push(DVec3::splat(1e3));
        let g = bin(&pos, 1e-3);
        let cells = g.dims.iter().map(|&d| d as f64).product::<f64>();
        assert!(cells <= 88.0);
    }
}
