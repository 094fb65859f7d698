//! Contact parameters of one material and their combination for a pair (SPEC §4).

use super::luding::LudingParams;

/// Contact parameters of one material, SI units.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct MaterialContact {
    /// Loading stiffness k1 (N/m).
    pub k1: f64,
    /// Limit plastic unloading stiffness kp (N/m).
    pub kp: f64,
    /// Adhesion stiffness kc (N/m).
    pub kc: f64,
    /// Plasticity depth φf (–).
    pub phi_f: f64,
    /// Tangential stiffness ks (N/m).
    pub ks: f64,
    /// Viscous damping coefficient G0 (N·s/m), normal and tangential.
    pub g0: f64,
    /// Contact friction angle (rad); μ = tan of it.
    pub friction_angle_rad: f64,
}

/// The ratios a configuration gives a material's contact in (SPEC §4): everything but k1
/// and kp relative to k1, and the damping as a ratio or as G0 itself.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactRatios {
    pub kc_over_k1: f64,
    pub phi_f: f64,
    pub ks_over_k1: f64,
    /// G0 (N·s/m) when given, else the damping ratio ζ sets it ([`damping_g0`]).
    pub g0_ns_per_m: Option<f64>,
    pub damping_ratio: f64,
    pub friction_angle_rad: f64,
}

/// G0 (N·s/m) that gives the damping ratio `zeta` on the median pair of a material, whose
/// spheres weigh `median_mass_kg`: 2ζ·√(k1·m*) with the pair's reduced mass m* = m50/2.
pub fn damping_g0(zeta: f64, k1: f64, median_mass_kg: f64) -> f64 {
    2.0 * zeta * (k1 * 0.5 * median_mass_kg).sqrt()
}

impl MaterialContact {
    /// A material's contact from k1, kp and the ratios of its configuration: kc = (kc/k1)·k1,
    /// ks = (ks/k1)·k1, G0 as given or from the damping ratio on the median pair.
    pub fn derive(k1: f64, kp: f64, r: &ContactRatios, median_mass_kg: f64) -> MaterialContact {
        MaterialContact {
            k1,
            kp,
            kc: r.kc_over_k1 * k1,
            phi_f: r.phi_f,
            ks: r.ks_over_k1 * k1,
            g0: r
                .g0_ns_per_m
                .unwrap_or_else(|| damping_g0(r.damping_ratio, k1, median_mass_kg)),
            friction_angle_rad: r.friction_angle_rad,
        }
    }
}

/// Combined parameters of one contact (pair or particle–wall).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairParams {
    /// Normal-law parameters.
    pub luding: LudingParams,
    /// Tangential stiffness (N/m).
    pub ks: f64,
    /// Viscous damping coefficient (N·s/m).
    pub g0: f64,
    /// Friction coefficient μ = tan(min(φa, φb)).
    pub mu: f64,
}

/// Harmonic combination x = 2·xa·xb/(xa + xb) (SPEC §4); equal values are kept, 0 if both
/// are 0.
pub fn harmonic(xa: f64, xb: f64) -> f64 {
    if xa == xb {
        xa
    } else if xa + xb == 0.0 {
        0.0
    } else {
        2.0 * xa * xb / (xa + xb)
    }
}

/// Parameters of a contact between materials `a` and `b` (SPEC §4).
pub fn combine(a: &MaterialContact, b: &MaterialContact) -> PairParams {
    PairParams {
        luding: LudingParams {
            k1: harmonic(a.k1, b.k1),
            kp: harmonic(a.kp, b.kp),
            kc: harmonic(a.kc, b.kc),
            phi_f: harmonic(a.phi_f, b.phi_f),
        },
        ks: harmonic(a.ks, b.ks),
        g0: harmonic(a.g0, b.g0),
        mu: a.friction_angle_rad.min(b.friction_angle_rad).tan(),
    }
}

/// Table of combined parameters for every ordered pair of materials.
#[derive(Debug, Clone)]
pub struct PairTable {
    n: usize,
    pairs: Vec<PairParams>,
    walls: Vec<PairParams>,
}

impl PairTable {
    /// Builds the table. A wall has the material of the particle touching it, with
    /// `wall_friction_angle_rad` as its friction angle when given.
    pub fn new(materials: &[MaterialContact], wall_friction_angle_rad: Option<f64>) -> Self {
        let n = materials.len();
        let mut pairs = Vec::with_capacity(n * n);
        for a in materials {
            for b in materials {
                pairs.push(combine(a, b));
            }
        }
        let walls = materials
            .iter()
            .map(|m| {
                let wall = MaterialContact {
                    friction_angle_rad: wall_friction_angle_rad.unwrap_or(m.friction_angle_rad),
                    ..*m
                };
                combine(m, &wall)
            })
            .collect();
        PairTable { n, pairs, walls }
    }

    /// Parameters of a contact between material indices `a` and `b`.
    pub fn pair(&self, a: u32, b: u32) -> &PairParams {
        &self.pairs[a as usize * self.n + b as usize]
    }

    /// Parameters of a contact between material `a` and a wall.
    pub fn wall(&self, a: u32) -> &PairParams {
        &self.walls[a as usize]
    }

    /// Number of materials.
    pub fn materials(&self) -> usize {
        self.n
    }

    /// Pair parameters, row-major by (material a, material b).
    pub fn pair_list(&self) -> &[PairParams] {
        &self.pairs
    }

    /// Wall parameters per material.
    pub fn wall_list(&self) -> &[PairParams] {
        &self.walls
    }

    /// Largest stiffness of any contact (N/m): kp of pairs and walls (the wall law uses kp).
    pub fn max_stiffness(&self) -> f64 {
        self.pairs
            .iter()
            .chain(&self.walls)
            .map(|p| p.luding.kp.max(p.luding.k1).max(p.ks))
            .fold(0.0, f64::max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_material_contact_follows_from_k1_and_its_ratios() {
        // ζ = 0.05 on spheres of 2e-9 kg (m* = 1e-9 kg) at k1 = 1e4 N/m:
        // G0 = 2·0.05·√(1e4·1e-9) = 0.1·√1e-5 = 3.16228e-4 N·s/m.
        assert!((damping_g0(0.05, 1e4, 2e-9) - 3.162_277_660_168_379_5e-4).abs() < 1e-18);
        let mut r = ContactRatios {
            kc_over_k1: 0.1,
            phi_f: 0.999,
            ks_over_k1: 0.2,
            g0_ns_per_m: None,
            damping_ratio: 0.05,
            friction_angle_rad: 0.41,
        };
        let c = MaterialContact::derive(1e4, 1.4e5, &r, 2e-9);
        assert_eq!((c.k1, c.kp, c.kc, c.ks), (1e4, 1.4e5, 1e3, 2e3));
        assert_eq!((c.phi_f, c.friction_angle_rad), (0.999, 0.41));
        assert_eq!(c.g0, damping_g0(0.05, 1e4, 2e-9));
        // A given G0 wins over the damping ratio.
        r.g0_ns_per_m = Some(7e-4);
        assert_eq!(MaterialContact::derive(1e4, 1.4e5, &r, 2e-9).g0, 7e-4);
    }

    fn mat(k1: f64, phi: f64) -> MaterialContact {
        MaterialContact {
            k1,
            kp: 14.0 * k1,
            kc: 0.1 * k1,
            phi_f: 0.999,
            ks: 0.2 * k1,
            g0: 1e-3,
            friction_angle_rad: phi,
        }
    }

    #[test]
    fn harmonic_mean_of_stiffnesses() {
        assert_eq!(harmonic(5.0, 5.0), 5.0);
        assert!((harmonic(1.0, 3.0) - 1.5).abs() < 1e-15);
        assert_eq!(harmonic(0.0, 0.0), 0.0);
        let p = combine(&mat(10_000.0, 0.41), &mat(20_000.0, 0.69));
        assert!((p.luding.k1 - 2.0 * 1e4 * 2e4 / 3e4).abs() < 1e-9);
        assert!(
            (p.mu - 0.41f64.tan()).abs() < 1e-15,
            "friction uses the smaller angle"
        );
        let t = PairTable::new(&[mat(1e4, 0.41), mat(2e4, 0.69)], None);
        assert_eq!(t.pair(0, 1), t.pair(1, 0));
        assert_eq!(t.wall(1).luding.k1, 2e4);
        assert_eq!(t.max_stiffness(), 14.0 * 2e4);
    }
}
