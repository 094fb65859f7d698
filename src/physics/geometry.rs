//! Contact geometry: overlap, normal, equivalent radius and contact point (SPEC §4).

use glam::DVec3;

/// Where the contact point of two spheres lies (SPEC §4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum ContactPoint {
    /// On the radical plane: dc = (d² + ri² − rj²)/(2d) from centre i.
    #[default]
    Radical,
    /// At xi + (ri − δ/2)·n, as the reference code does.
    Midpoint,
}

/// Equivalent radius R* = 2·ra·rb/(ra + rb) (SPEC §4; equals r for equal spheres).
#[inline]
pub fn equivalent_radius(ra_m: f64, rb_m: f64) -> f64 {
    2.0 * ra_m * rb_m / (ra_m + rb_m)
}

/// Distance from the centre of sphere a (radius `ra_m`) to the contact point with sphere b
/// (radius `rb_m`) at centre distance `dist_m`.
#[inline]
pub fn contact_distance(ra_m: f64, rb_m: f64, dist_m: f64, mode: ContactPoint) -> f64 {
    match mode {
        ContactPoint::Radical => (dist_m * dist_m + ra_m * ra_m - rb_m * rb_m) / (2.0 * dist_m),
        ContactPoint::Midpoint => ra_m - 0.5 * (ra_m + rb_m - dist_m),
    }
}

/// Geometry of a sphere pair: overlap (m, ≥ 0 in contact), unit normal from a to b, centre
/// distance, and the contact-point distances from each centre.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairGeometry {
    pub overlap_m: f64,
    pub normal: DVec3,
    pub dist_m: f64,
    pub r_star_m: f64,
    /// Distance from centre a to the contact point along +normal.
    pub arm_a_m: f64,
    /// Distance from centre b to the contact point along −normal.
    pub arm_b_m: f64,
}

/// Geometry of spheres a and b, with `rel_m` = xb − xa. `None` for coincident centres.
#[inline]
pub fn pair_geometry(
    rel_m: DVec3,
    ra_m: f64,
    rb_m: f64,
    mode: ContactPoint,
) -> Option<PairGeometry> {
    let dist = rel_m.length();
    if dist <= 0.0 {
        return None;
    }
    let arm_a = contact_distance(ra_m, rb_m, dist, mode);
    Some(PairGeometry {
        overlap_m: ra_m + rb_m - dist,
        normal: rel_m / dist,
        dist_m: dist,
        r_star_m: equivalent_radius(ra_m, rb_m),
        arm_a_m: arm_a,
        arm_b_m: dist - arm_a,
    })
}

/// Contact-point distance from the centre for a sphere of radius `r_m` pressed into a wall by
/// `overlap_m`: the wall is a sphere of infinite radius, whose radical plane is the wall plane.
#[inline]
pub fn wall_contact_distance(r_m: f64, overlap_m: f64, mode: ContactPoint) -> f64 {
    match mode {
        ContactPoint::Radical => r_m - overlap_m,
        ContactPoint::Midpoint => r_m - 0.5 * overlap_m,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn radical_plane_of_equal_and_unequal_spheres() {
        let g = pair_geometry(DVec3::new(0.0, 0.0, 1.8), 1.0, 1.0, ContactPoint::Radical).unwrap();
        assert!((g.overlap_m - 0.2).abs() < 1e-15);
        assert!((g.arm_a_m - 0.9).abs() < 1e-15 && (g.arm_b_m - 0.9).abs() < 1e-15);
        // Unequal: the circle of intersection has the same radius seen from both centres.
        let (ra, rb, d) = (2.0, 1.0, 2.5);
        let g = pair_geometry(DVec3::new(d, 0.0, 0.0), ra, rb, ContactPoint::Radical).unwrap();
        let ha = (ra * ra - g.arm_a_m * g.arm_a_m).sqrt();
        let hb = (rb * rb - g.arm_b_m * g.arm_b_m).sqrt();
        assert!((ha - hb).abs() < 1e-14);
        assert!((g.r_star_m - 4.0 / 3.0).abs() < 1e-15);
        let m = pair_geometry(DVec3::new(d, 0.0, 0.0), ra, rb, ContactPoint::Midpoint).unwrap();
        assert!((m.arm_a_m - (ra - 0.25)).abs() < 1e-15);
    }

    #[test]
    fn wall_is_the_limit_of_a_large_sphere() {
        let (r, delta, big) = (1.0, 0.1, 1e7);
        let dc = contact_distance(r, big, r + big - delta, ContactPoint::Radical);
        assert!((dc - wall_contact_distance(r, delta, ContactPoint::Radical)).abs() < 1e-6);
        assert!(pair_geometry(DVec3::ZERO, 1.0, 1.0, ContactPoint::Radical).is_none());
    }
}
