//! One contact evaluated from geometry, parameters and history: the pair law and the wall
//! law (SPEC §4). Pure functions: the CPU `forces` stage and the WGSL kernel both call this
//! logic.

use glam::DVec3;

use super::friction::tangential_force;
use super::geometry::{pair_geometry, wall_contact_distance, ContactPoint};
use super::luding::{luding_normal_force, LudingParams, NormalHistory};
use super::params::PairParams;

/// History of one contact; all zero at creation and deleted when the overlap turns negative.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ContactHistory {
    pub normal: NormalHistory,
    /// Stored tangential spring force on the canonical body a (N).
    pub shear: DVec3,
    /// Whether the contact existed (δ ≥ 0) at the last evaluation.
    pub active: bool,
}

/// How particle–wall contacts load (SPEC §4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum WallLaw {
    /// kp·δ, no plasticity or adhesion (what the reference code gives: δlim = δ0 = 0).
    #[default]
    Elastic,
    /// The full Luding law with the wall as a sphere of infinite radius (R* = 2r).
    Luding,
}

/// Kinematics of a body in a contact.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Body {
    pub radius_m: f64,
    pub velocity: DVec3,
    pub angular_velocity: DVec3,
}

/// Forces of one pair contact on body a; body b gets `-force_a` and `torque_b`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PairForces {
    pub force_a: DVec3,
    pub torque_a: DVec3,
    pub torque_b: DVec3,
    /// Law normal force F (N), without viscous damping.
    pub normal_force_n: f64,
    pub overlap_m: f64,
    pub r_star_m: f64,
}

/// Evaluates the contact of bodies a and b, `rel_m` = xb − xa. Returns `None` (and resets the
/// history) when they do not overlap.
#[inline]
pub fn pair_contact(
    rel_m: DVec3,
    a: &Body,
    b: &Body,
    p: &PairParams,
    history: &mut ContactHistory,
    dt_s: f64,
    mode: ContactPoint,
) -> Option<PairForces> {
    let g = match pair_geometry(rel_m, a.radius_m, b.radius_m, mode) {
        Some(g) if g.overlap_m >= 0.0 => g,
        _ => {
            *history = ContactHistory::default();
            return None;
        }
    };
    let n = g.normal;
    let fnormal = luding_normal_force(g.overlap_m, g.r_star_m, &p.luding, &mut history.normal);
    let lever_a = n * g.arm_a_m;
    let lever_b = -n * g.arm_b_m;
    let vrel = (a.velocity + a.angular_velocity.cross(lever_a))
        - (b.velocity + b.angular_velocity.cross(lever_b));
    let approach = vrel.dot(n);
    let slip = vrel - n * approach;
    let t = tangential_force(history.shear, n, slip, p, fnormal, dt_s);
    history.shear = t.spring;
    history.active = true;
    let force_a = -n * (fnormal + p.g0 * approach) + t.total;
    Some(PairForces {
        force_a,
        torque_a: lever_a.cross(t.total),
        torque_b: lever_b.cross(-t.total),
        normal_force_n: fnormal,
        overlap_m: g.overlap_m,
        r_star_m: g.r_star_m,
    })
}

/// Forces of one wall contact on the particle.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WallForces {
    pub force: DVec3,
    pub torque: DVec3,
    pub normal_force_n: f64,
}

/// Evaluates a particle pressed into a wall by `overlap_m` along `normal` (unit, from the
/// centre towards the wall), the wall moving with `wall_velocity`. `None` (history reset)
/// when not in contact.
#[inline]
#[allow(clippy::too_many_arguments)]
pub fn wall_contact(
    overlap_m: f64,
    normal: DVec3,
    body: &Body,
    wall_velocity: DVec3,
    p: &PairParams,
    law: WallLaw,
    history: &mut ContactHistory,
    dt_s: f64,
    mode: ContactPoint,
) -> Option<WallForces> {
    if overlap_m < 0.0 {
        *history = ContactHistory::default();
        return None;
    }
    let fnormal = match law {
        WallLaw::Elastic => p.luding.kp * overlap_m,
        WallLaw::Luding => luding_normal_force(
            overlap_m,
            2.0 * body.radius_m,
            &LudingParams { ..p.luding },
            &mut history.normal,
        ),
    };
    let lever = normal * wall_contact_distance(body.radius_m, overlap_m, mode);
    let vrel = body.velocity + body.angular_velocity.cross(lever) - wall_velocity;
    let approach = vrel.dot(normal);
    let slip = vrel - normal * approach;
    let t = tangential_force(history.shear, normal, slip, p, fnormal, dt_s);
    history.shear = t.spring;
    history.active = true;
    Some(WallForces {
        force: -normal * (fnormal + p.g0 * approach) + t.total,
        torque: lever.cross(t.total),
        normal_force_n: fnormal,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> PairParams {
        PairParams {
            luding: LudingParams {
                k1: 1e4,
                kp: 1.4e5,
                kc: 1e3,
                phi_f: 0.999,
            },
            ks: 2e3,
            g0: 1e-4,
            mu: 0.5,
        }
    }

    fn body(r: f64, v: DVec3, w: DVec3) -> Body {
        Body {
            radius_m: r,
            velocity: v,
            angular_velocity: w,
        }
    }

    #[test]
    fn pair_forces_are_equal_and_opposite_and_conserve_angular_momentum() {
        let p = params();
        let rel = DVec3::new(70e-6, 10e-6, -5e-6);
        let a = body(
            40e-6,
            DVec3::new(1e-3, 0.0, 0.0),
            DVec3::new(0.0, 0.0, 10.0),
        );
        let b = body(
            35e-6,
            DVec3::new(-1e-3, 2e-3, 0.0),
            DVec3::new(5.0, 0.0, 0.0),
        );
        let mut h = ContactHistory::default();
        let f = pair_contact(rel, &a, &b, &p, &mut h, 1e-8, ContactPoint::Radical).unwrap();
        assert!(h.active && f.overlap_m > 0.0);
        // Angular momentum about the origin (a at 0, b at rel): r_a×F_a + r_b×F_b + τa + τb = 0.
        let total = rel.cross(-f.force_a) + f.torque_a + f.torque_b;
        assert!(total.length() < 1e-12 * f.force_a.length() * rel.length());
        // Separated pair deletes the history.
        let far = rel * 2.0;
        assert!(pair_contact(far, &a, &b, &p, &mut h, 1e-8, ContactPoint::Radical).is_none());
        assert_eq!(h, ContactHistory::default());
    }

    #[test]
    fn approaching_pair_is_damped_and_pushed_apart() {
        let mut p = params();
        p.ks = 0.0;
        let rel = DVec3::new(79e-6, 0.0, 0.0);
        let a = body(40e-6, DVec3::new(1e-2, 0.0, 0.0), DVec3::ZERO);
        let b = body(40e-6, DVec3::ZERO, DVec3::ZERO);
        let mut h = ContactHistory::default();
        let f = pair_contact(rel, &a, &b, &p, &mut h, 1e-8, ContactPoint::Radical).unwrap();
        let want = -(p.luding.k1 * 1e-6 + p.g0 * 1e-2);
        assert!((f.force_a.x - want).abs() < 1e-12 * want.abs());
        assert_eq!(f.torque_a, DVec3::ZERO);
    }

    #[test]
    fn elastic_wall_law_is_kp_delta() {
        let p = params();
        let b = body(40e-6, DVec3::ZERO, DVec3::ZERO);
        let mut h = ContactHistory::default();
        let w = wall_contact(
            2e-7,
            -DVec3::Z,
            &b,
            DVec3::ZERO,
            &p,
            WallLaw::Elastic,
            &mut h,
            1e-8,
            ContactPoint::Radical,
        )
        .unwrap();
        assert!((w.force.z - p.luding.kp * 2e-7).abs() < 1e-15);
        let mut h2 = ContactHistory::default();
        let l = wall_contact(
            2e-7,
            -DVec3::Z,
            &b,
            DVec3::ZERO,
            &p,
            WallLaw::Luding,
            &mut h2,
            1e-8,
            ContactPoint::Radical,
        )
        .unwrap();
        assert!(
            (l.force.z - p.luding.k1 * 2e-7).abs() < 1e-15,
            "first Luding step loads on k1"
        );
        assert!(wall_contact(
            -1e-9,
            -DVec3::Z,
            &b,
            DVec3::ZERO,
            &p,
            WallLaw::Elastic,
            &mut h,
            1e-8,
            ContactPoint::Radical
        )
        .is_none());
    }
}
