//! The single-particle swelling model (SPEC §9, Eq. 4–12): water uptake Q of a sphere from
//! its radius, the swelling rate limited by the free surface fraction fw, and the growth
//! factor of one update interval with the Qmax cap.

/// Swelling properties of a material.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SwellingMaterial {
    /// True (solid) density ρs (kg/m³).
    pub solid_density_kg_per_m3: f64,
    /// Maximum uptake Qmax: (wet + dry mass) / dry mass (g/g).
    pub q_max: f64,
    /// Swelling diffusion coefficient D (m²/s).
    pub diffusion_m2_per_s: f64,
}

/// Eq. 5: Q(r) = 1 + (ρw/ρs)·((r/r0)³ − 1).
pub fn uptake(r_m: f64, r0_m: f64, m: &SwellingMaterial, water_density: f64) -> f64 {
    1.0 + water_density / m.solid_density_kg_per_m3 * ((r_m / r0_m).powi(3) - 1.0)
}

/// The radius at which Q = Qmax: r0·(1 + (Qmax − 1)·ρs/ρw)^(1/3).
pub fn max_radius(r0_m: f64, m: &SwellingMaterial, water_density: f64) -> f64 {
    r0_m * (1.0 + (m.q_max - 1.0) * m.solid_density_kg_per_m3 / water_density).cbrt()
}

/// Eq. 4: dr/dt = fw·D·(ρs/ρw)/r·(Qmax − Q)/Q (m/s), zero at or above Qmax.
pub fn swelling_rate(
    r_m: f64,
    r0_m: f64,
    fw: f64,
    m: &SwellingMaterial,
    water_density: f64,
) -> f64 {
    let q = uptake(r_m, r0_m, m, water_density);
    if q >= m.q_max {
        return 0.0;
    }
    fw * m.diffusion_m2_per_s * (m.solid_density_kg_per_m3 / water_density) / r_m * (m.q_max - q)
        / q
}

/// Eq. 6–9: the free surface fraction fw = 1 − Σ 2π·r·hc / (4π·r²) over the contacts, with
/// the cap heights hc = r − dc (dc: distance from the centre to the contact plane) clamped
/// to [0, 2r], and fw clamped to [0, 1].
pub fn free_fraction(r_m: f64, cap_heights_m: impl IntoIterator<Item = f64>) -> f64 {
    let covered: f64 = cap_heights_m
        .into_iter()
        .map(|h| h.clamp(0.0, 2.0 * r_m) / (2.0 * r_m))
        .sum();
    (1.0 - covered).clamp(0.0, 1.0)
}

/// Eq. 10–11: growth factor f = 1 + Δtu·(dr/dt)/r of one update interval, capped so that
/// the new radius keeps Q ≤ Qmax (and never below 1).
pub fn growth_factor(
    r_m: f64,
    r0_m: f64,
    fw: f64,
    interval_s: f64,
    m: &SwellingMaterial,
    water_density: f64,
) -> f64 {
    let f = 1.0 + interval_s * swelling_rate(r_m, r0_m, fw, m, water_density) / r_m;
    f.min(max_radius(r0_m, m, water_density) / r_m).max(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::geometry::{contact_distance, ContactPoint};

    const PH101: SwellingMaterial = SwellingMaterial {
        solid_density_kg_per_m3: 1561.0,
        q_max: 1.45,
        diffusion_m2_per_s: 396.39e-12,
    };

    /// RK4 of Eq. 4 with fw = 1 in steps of `h`.
    fn rk4(r0: f64, t: f64, h: f64) -> f64 {
        let f = |r: f64| swelling_rate(r, r0, 1.0, &PH101, 1000.0);
        let mut r = r0;
        let steps = (t / h).round() as usize;
        for _ in 0..steps {
            let k1 = f(r);
            let k2 = f(r + 0.5 * h * k1);
            let k3 = f(r + 0.5 * h * k2);
            let k4 = f(r + h * k3);
            r += h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
        }
        r
    }

    #[test]
    fn uptake_is_one_when_dry_and_qmax_at_the_max_radius() {
        let r0 = 39e-6;
        assert_eq!(uptake(r0, r0, &PH101, 1000.0), 1.0);
        let rm = max_radius(r0, &PH101, 1000.0);
        assert!((uptake(rm, r0, &PH101, 1000.0) - 1.45).abs() < 1e-12);
        // r0·(1 + 0.45·1.561)^(1/3).
        assert!((rm / r0 - (1.0f64 + 0.45 * 1.561).cbrt()).abs() < 1e-14);
        assert_eq!(swelling_rate(rm, r0, 1.0, &PH101, 1000.0), 0.0);
    }

    #[test]
    fn free_particle_follows_the_ode_and_stops_at_qmax() {
        // Updates of Δtu = 1 ms (SPEC: the growth factor is an explicit step of Eq. 4)
        // against RK4 with 0.1 ms steps; 0.1% over 5 s, several swelling time scales
        // (r0²·ρw/(D·ρs) ≈ 2.5 s).
        let r0 = 39e-6;
        let dt_u = 1e-3;
        let mut r = r0;
        let mut t = 0.0;
        let mut worst = 0.0f64;
        while t < 5.0 - 1e-12 {
            r *= growth_factor(r, r0, 1.0, dt_u, &PH101, 1000.0);
            t += dt_u;
            assert!(uptake(r, r0, &PH101, 1000.0) <= 1.45 + 1e-12);
            if ((t * 1e3).round() as u64).is_multiple_of(500) {
                let exact = rk4(r0, t, 1e-4);
                worst = worst.max((r - exact).abs() / exact);
            }
        }
        assert!(worst < 1e-3, "largest relative error {worst:e}");
        // Long enough: the radius ends at the Qmax radius exactly (the cap).
        let mut r = r0;
        for _ in 0..2000 {
            r *= growth_factor(r, r0, 1.0, 0.1, &PH101, 1000.0);
        }
        assert!((r - max_radius(r0, &PH101, 1000.0)).abs() <= 1e-15);
    }

    #[test]
    fn free_fraction_of_a_two_sphere_contact_is_the_analytic_cap_area() {
        // Spheres of 40 and 30 µm at 60 µm: the radical plane is dc from centre a; the cap
        // beyond it has area 2π·r·(r − dc) on the 4π·r² sphere.
        let (ra, rb, d) = (40e-6, 30e-6, 60e-6);
        let dc = contact_distance(ra, rb, d, ContactPoint::Radical);
        assert!((dc - (d * d + ra * ra - rb * rb) / (2.0 * d)).abs() < 1e-18);
        let cap = 2.0 * std::f64::consts::PI * ra * (ra - dc);
        let want = 1.0 - cap / (4.0 * std::f64::consts::PI * ra * ra);
        assert!((free_fraction(ra, [ra - dc]) - want).abs() < 1e-14);
        // A wall contact with overlap δ covers a cap of height δ.
        assert!((free_fraction(ra, [4e-6]) - (1.0 - 4e-6 / (2.0 * ra))).abs() < 1e-14);
        // Clamps: a cap beyond the diameter and a sphere buried in many contacts.
        assert_eq!(free_fraction(ra, [3.0 * ra]), 0.0);
        assert_eq!(free_fraction(ra, [-1e-6]), 1.0);
        assert_eq!(free_fraction(ra, vec![0.5 * ra; 5]), 0.0);
    }

    #[test]
    fn covered_particle_swells_slower_and_growth_never_shrinks() {
        let r0 = 39e-6;
        let free = growth_factor(r0, r0, 1.0, 0.01, &PH101, 1000.0);
        let half = growth_factor(r0, r0, 0.5, 0.01, &PH101, 1000.0);
        assert!(free > half && half > 1.0);
        assert!(((half - 1.0) / (free - 1.0) - 0.5).abs() < 1e-12);
        assert_eq!(growth_factor(r0, r0, 0.0, 0.01, &PH101, 1000.0), 1.0);
    }
}
