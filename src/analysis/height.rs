//! Tablet dimensions from particle positions: the height of the top surface (SPEC §9's
//! definition) and the radial extent.

use glam::{DVec2, DVec3};

/// Mean, over the cells of a coarse xy grid whose centres lie within `within_m` of the
/// axis through `axis_xy`, of the highest z + r of the particles in each cell (empty cells
/// are skipped), measured from `base_z_m`. `None` if no cell holds a particle.
pub fn top_surface_height(
    pos: &[DVec3],
    radius: &[f64],
    axis_xy: DVec2,
    within_m: f64,
    cell_m: f64,
    base_z_m: f64,
) -> Option<f64> {
    let n = (2.0 * within_m / cell_m).ceil().max(1.0) as usize;
    let origin = axis_xy - DVec2::splat(0.5 * n as f64 * cell_m);
    let mut top = vec![f64::NEG_INFINITY; n * n];
    for (p, r) in pos.iter().zip(radius) {
        let c = (DVec2::new(p.x, p.y) - origin) / cell_m;
        if c.x < 0.0 || c.y < 0.0 {
            continue;
        }
        let (i, j) = (c.x as usize, c.y as usize);
        if i >= n || j >= n {
            continue;
        }
        let t = &mut top[i + n * j];
        *t = t.max(p.z + r);
    }
    let (mut sum, mut count) = (0.0, 0usize);
    for j in 0..n {
        for i in 0..n {
            let centre = origin + DVec2::new(i as f64 + 0.5, j as f64 + 0.5) * cell_m;
            let t = top[i + n * j];
            if (centre - axis_xy).length() <= within_m && t.is_finite() {
                sum += t;
                count += 1;
            }
        }
    }
    (count > 0).then(|| sum / count as f64 - base_z_m)
}

/// The `q`-quantile (0..=1) of the spheres' outer distance from the axis, ρ + r (m).
pub fn radial_extent_quantile(pos: &[DVec3], radius: &[f64], axis_xy: DVec2, q: f64) -> f64 {
    let mut d: Vec<f64> = pos
        .iter()
        .zip(radius)
        .map(|(p, r)| (DVec2::new(p.x, p.y) - axis_xy).length() + r)
        .collect();
    if d.is_empty() {
        return 0.0;
    }
    d.sort_by(f64::total_cmp);
    d[((q.clamp(0.0, 1.0) * (d.len() - 1) as f64).round()) as usize]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layer_of_spheres_has_its_top_at_two_radii() {
        let mut pos = vec![];
        let r = 1.0;
        for i in -5..=5 {
            for j in -5..=5 {
                pos.push(DVec3::new(2.0 * i as f64, 2.0 * j as f64, r));
            }
        }
        let rad = vec![r; pos.len()];
        let h = top_surface_height(&pos, &rad, DVec2::ZERO, 6.0, 2.0, 0.0).unwrap();
        assert!((h - 2.0).abs() < 1e-12);
        let e = radial_extent_quantile(&pos, &rad, DVec2::ZERO, 1.0);
        assert!((e - (2.0 * 50f64.sqrt() + 1.0)).abs() < 1e-12);
        assert!(top_surface_height(&[], &[], DVec2::ZERO, 1.0, 0.1, 0.0).is_none());
    }
}
