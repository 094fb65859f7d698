//! Tangential contact force: incremental spring, Coulomb cap and viscous damping (SPEC §4).

use glam::DVec3;

use super::params::PairParams;

/// Result of one tangential update.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tangential {
    /// Spring force to store in the history (N), already capped.
    pub spring: DVec3,
    /// Total tangential force on the body (N): spring plus viscous unless sliding.
    pub total: DVec3,
    /// Whether the Coulomb cap was active.
    pub sliding: bool,
}

/// Rotates a stored tangential force into the tangent plane of `normal`, keeping its
/// magnitude (the contact plane turns with the pair).
#[inline]
pub fn rotate_into_plane(shear: DVec3, normal: DVec3) -> DVec3 {
    let projected = shear - normal * normal.dot(shear);
    let len = projected.length();
    if len > 0.0 {
        projected * (shear.length() / len)
    } else {
        DVec3::ZERO
    }
}

/// Tangential force on body a (SPEC §4): `shear_prev` is the stored spring force on a,
/// `slip_velocity` the tangential velocity of a's contact point relative to b's (m/s);
/// `p` gives ks (N/m), G0 (N·s/m) and μ; `normal_force_n` is the law's normal force (its
/// magnitude caps the spring) and `dt_s` the step.
#[inline]
pub fn tangential_force(
    shear_prev: DVec3,
    normal: DVec3,
    slip_velocity: DVec3,
    p: &PairParams,
    normal_force_n: f64,
    dt_s: f64,
) -> Tangential {
    let mut spring = rotate_into_plane(shear_prev, normal) - slip_velocity * (p.ks * dt_s);
    let cap = p.mu * normal_force_n.abs();
    let len = spring.length();
    if len > cap {
        spring = if len > 0.0 {
            spring * (cap / len)
        } else {
            DVec3::ZERO
        };
        Tangential {
            spring,
            total: spring,
            sliding: true,
        }
    } else {
        Tangential {
            spring,
            total: spring - slip_velocity * p.g0,
            sliding: false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::luding::LudingParams;

    fn tp(ks: f64, g0: f64, mu: f64) -> PairParams {
        PairParams {
            luding: LudingParams {
                k1: 1.0,
                kp: 2.0,
                kc: 0.0,
                phi_f: 0.0,
            },
            ks,
            g0,
            mu,
        }
    }

    #[test]
    fn spring_grows_linearly_then_slides_at_the_coulomb_cap() {
        let n = DVec3::Z;
        let v = DVec3::new(1e-3, 0.0, 0.0);
        let (ks, dt, mu, fnorm) = (2000.0, 1e-8, 0.5, 1e-3);
        let mut s = DVec3::ZERO;
        for k in 1..=10 {
            let t = tangential_force(s, n, v, &tp(ks, 0.0, mu), fnorm, dt);
            assert!(!t.sliding);
            assert!((t.spring.x + ks * dt * 1e-3 * k as f64).abs() < 1e-20);
            s = t.spring;
        }
        let t = tangential_force(
            DVec3::new(-4.9e-4, 0.0, 0.0),
            n,
            v * 1e3,
            &tp(ks, 0.0, mu),
            fnorm,
            dt,
        );
        assert!(t.sliding);
        assert!((t.spring.length() - mu * fnorm).abs() < 1e-18);
        assert!(t.spring.x < 0.0, "friction opposes the slip");
    }

    #[test]
    fn viscous_part_only_while_sticking() {
        let v = DVec3::new(0.0, 2e-3, 0.0);
        let t = tangential_force(DVec3::ZERO, DVec3::Z, v, &tp(1000.0, 0.01, 0.5), 1.0, 1e-8);
        assert!((t.total - (t.spring - v * 0.01)).length() < 1e-20);
        let t = tangential_force(DVec3::ZERO, DVec3::Z, v, &tp(1000.0, 0.01, 0.0), 1.0, 1e-8);
        assert_eq!(t.total, t.spring);
    }

    #[test]
    fn rotation_keeps_magnitude_in_the_new_plane() {
        let s = DVec3::new(3.0, 0.0, 0.0);
        let n = DVec3::new(0.6, 0.0, 0.8);
        let r = rotate_into_plane(s, n);
        assert!(r.dot(n).abs() < 1e-15);
        assert!((r.length() - 3.0).abs() < 1e-14);
    }
}
