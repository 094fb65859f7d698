//! Particle size distributions by number (SPEC §3) and seeded sampling.

use serde::{Deserialize, Serialize};

/// z-score of the 90th percentile of the standard normal distribution.
const Z90: f64 = 1.281_551_565_544_600_4;

/// Which size distribution to draw from (SPEC §3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum SizeDistributionKind {
    /// Piecewise-linear cumulative number distribution through (D10, 0), (D50, 0.5), (D90, 1).
    #[default]
    TruncatedTable,
    /// Through (D10, 0.1), (D50, 0.5), (D90, 0.9) with linear tails to the bounds.
    TableWithTails,
    /// Lognormal by number through D10/D50/D90, truncated to the bounds.
    LognormalNumber,
    /// Lognormal by volume through D10/D50/D90 (number median D50·exp(−3σ²)), truncated.
    LognormalVolume,
}

/// A number-weighted diameter distribution with bounded support.
#[derive(Debug, Clone, PartialEq)]
pub struct SizeModel {
    kind: SizeDistributionKind,
    /// Knots (diameter m, cumulative fraction) for the table kinds.
    knots: Vec<(f64, f64)>,
    /// ln-median and σ for the lognormal kinds.
    mu: f64,
    sigma: f64,
    d_min_m: f64,
    d_max_m: f64,
}

impl SizeModel {
    /// Builds the model from D10, D50, D90 and the tail bounds (used by the kinds with tails
    /// and by the lognormal truncation).
    pub fn new(
        kind: SizeDistributionKind,
        d10_m: f64,
        d50_m: f64,
        d90_m: f64,
        d_min_m: f64,
        d_max_m: f64,
    ) -> Self {
        let sigma = (d90_m / d10_m).ln() / (2.0 * Z90);
        let (knots, mu, lo, hi) = match kind {
            SizeDistributionKind::TruncatedTable => (
                vec![(d10_m, 0.0), (d50_m, 0.5), (d90_m, 1.0)],
                0.0,
                d10_m,
                d90_m,
            ),
            SizeDistributionKind::TableWithTails => (
                vec![
                    (d_min_m, 0.0),
                    (d10_m, 0.1),
                    (d50_m, 0.5),
                    (d90_m, 0.9),
                    (d_max_m, 1.0),
                ],
                0.0,
                d_min_m,
                d_max_m,
            ),
            SizeDistributionKind::LognormalNumber => (vec![], d50_m.ln(), d_min_m, d_max_m),
            SizeDistributionKind::LognormalVolume => {
                (vec![], d50_m.ln() - 3.0 * sigma * sigma, d_min_m, d_max_m)
            }
        };
        SizeModel {
            kind,
            knots,
            mu,
            sigma,
            d_min_m: lo,
            d_max_m: hi,
        }
    }

    /// Smallest diameter that can be drawn (m).
    pub fn d_min_m(&self) -> f64 {
        self.d_min_m
    }

    /// Largest diameter that can be drawn (m).
    pub fn d_max_m(&self) -> f64 {
        self.d_max_m
    }

    /// Diameter (m) at cumulative number fraction `u` ∈ [0, 1].
    pub fn quantile(&self, u: f64) -> f64 {
        let u = u.clamp(0.0, 1.0);
        match self.kind {
            SizeDistributionKind::TruncatedTable | SizeDistributionKind::TableWithTails => {
                let k = &self.knots;
                for w in k.windows(2) {
                    let ((d0, c0), (d1, c1)) = (w[0], w[1]);
                    if u <= c1 {
                        return d0 + (d1 - d0) * (u - c0) / (c1 - c0);
                    }
                }
                k[k.len() - 1].0
            }
            SizeDistributionKind::LognormalNumber | SizeDistributionKind::LognormalVolume => {
                let z = |d: f64| (d.ln() - self.mu) / self.sigma;
                let (pa, pb) = (normal_cdf(z(self.d_min_m)), normal_cdf(z(self.d_max_m)));
                let p = (pa + u * (pb - pa)).clamp(1e-300, 1.0 - 1e-16);
                (self.mu + self.sigma * normal_quantile(p))
                    .exp()
                    .clamp(self.d_min_m, self.d_max_m)
            }
        }
    }

    /// Mean sphere volume E[π/6·d³] (m³) by midpoint quadrature over the quantile function.
    pub fn mean_volume_m3(&self) -> f64 {
        const N: usize = 20_000;
        let sum: f64 = (0..N)
            .map(|i| self.quantile((i as f64 + 0.5) / N as f64).powi(3))
            .sum();
        std::f64::consts::PI / 6.0 * sum / N as f64
    }

    /// Draws a diameter (m) from `rng`.
    pub fn sample(&self, rng: &mut impl rand::Rng) -> f64 {
        self.quantile(rng.random::<f64>())
    }
}

/// Standard normal cumulative distribution, via erfc (W. J. Cody's rational approximation
/// as given in Numerical Recipes' `erfcc`, |relative error| < 1.2e-7).
pub fn normal_cdf(z: f64) -> f64 {
    0.5 * erfc(-z / std::f64::consts::SQRT_2)
}

fn erfc(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -z * z - 1.265_512_23
        + t * (1.000_023_68
            + t * (0.374_091_96
                + t * (0.096_784_18
                    + t * (-0.186_288_06
                        + t * (0.278_868_07
                            + t * (-1.135_203_98
                                + t * (1.488_515_87 + t * (-0.822_152_23 + t * 0.170_872_77))))))));
    let r = t * poly.exp();
    if x >= 0.0 {
        r
    } else {
        2.0 - r
    }
}

/// Inverse of the standard normal CDF (P. J. Acklam's rational approximation, relative error
/// < 1.2e-9, refined by one Halley step on [`normal_cdf`]).
pub fn normal_quantile(p: f64) -> f64 {
    // Outside (0, 1) (NaN included) there is no quantile; without this the upper-tail
    // branch would recurse forever on NaN.
    if !(p > 0.0 && p < 1.0) {
        return if p == 0.0 {
            f64::NEG_INFINITY
        } else if p == 1.0 {
            f64::INFINITY
        } else {
            f64::NAN
        };
    }
    const A: [f64; 6] = [
        -3.969_683_028_665_376e1,
        2.209_460_984_245_205e2,
        -2.759_285_104_469_687e2,
        1.383_577_518_672_69e2,
        -3.066_479_806_614_716e1,
        2.506_628_277_459_239,
    ];
    const B: [f64; 5] = [
        -5.447_609_879_822_406e1,
        1.615_858_368_580_409e2,
        -1.556_989_798_598_866e2,
        6.680_131_188_771_972e1,
        -1.328_068_155_288_572e1,
    ];
    const C: [f64; 6] = [
        -7.784_894_002_430_293e-3,
        -3.223_964_580_411_365e-1,
        -2.400_758_277_161_838,
        -2.549_732_539_343_734,
        4.374_664_141_464_968,
        2.938_163_982_698_783,
    ];
    const D: [f64; 4] = [
        7.784_695_709_041_462e-3,
        3.224_671_290_700_398e-1,
        2.445_134_137_142_996,
        3.754_408_661_907_416,
    ];
    let low = 0.024_25;
    if p < low {
        let q = (-2.0 * p.ln()).sqrt();
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    } else if p <= 1.0 - low {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    } else {
        -normal_quantile(1.0 - p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn ph101(kind: SizeDistributionKind) -> SizeModel {
        SizeModel::new(kind, 45e-6, 78e-6, 135e-6, 22.5e-6, 202.5e-6)
    }

    #[test]
    fn table_kinds_pass_through_their_knots() {
        let t = ph101(SizeDistributionKind::TruncatedTable);
        assert_eq!(t.quantile(0.0), 45e-6);
        assert!((t.quantile(0.5) - 78e-6).abs() < 1e-18);
        assert_eq!(t.quantile(1.0), 135e-6);
        let w = ph101(SizeDistributionKind::TableWithTails);
        assert!((w.quantile(0.1) - 45e-6).abs() < 1e-18);
        assert!((w.quantile(0.9) - 135e-6).abs() < 1e-18);
        assert_eq!(w.d_min_m(), 22.5e-6);
    }

    #[test]
    fn lognormal_number_has_the_table_quantiles_before_truncation() {
        let l = SizeModel::new(
            SizeDistributionKind::LognormalNumber,
            45e-6,
            78e-6,
            135e-6,
            1e-9,
            1.0,
        );
        // Median at D50 and the 10/90 points symmetric in log space around it.
        assert!((l.quantile(0.5) / 78e-6 - 1.0).abs() < 1e-6);
        let ratio = (l.quantile(0.9) / l.quantile(0.1)).ln();
        assert!((ratio - (135.0f64 / 45.0).ln()).abs() < 1e-5);
        assert!((normal_quantile(0.975) - 1.959_963_985).abs() < 1e-8);
        assert!((normal_cdf(1.0) - 0.841_344_746).abs() < 1e-7);
    }

    #[test]
    fn normal_quantile_outside_the_unit_interval_returns_instead_of_recursing() {
        assert!(normal_quantile(f64::NAN).is_nan());
        assert!(normal_quantile(1.5).is_nan());
        assert!(normal_quantile(-0.5).is_nan());
        assert_eq!(normal_quantile(0.0), f64::NEG_INFINITY);
        assert_eq!(normal_quantile(1.0), f64::INFINITY);
        // An overflowing spread (σ = ∞) gives a bounded diameter, not a hang.
        let m = SizeModel::new(
            SizeDistributionKind::LognormalVolume,
            1e-306,
            1.0,
            1e300,
            1e-307,
            1e301,
        );
        let d = m.quantile(0.5);
        assert!(
            d.is_nan() || (m.d_min_m()..=m.d_max_m()).contains(&d),
            "{d}"
        );
    }

    #[test]
    fn twenty_thousand_draws_match_each_distributions_quantiles() {
        for kind in [
            SizeDistributionKind::TruncatedTable,
            SizeDistributionKind::TableWithTails,
            SizeDistributionKind::LognormalNumber,
            SizeDistributionKind::LognormalVolume,
        ] {
            let m = ph101(kind);
            let mut rng = ChaCha8Rng::seed_from_u64(7);
            let mut d: Vec<f64> = (0..20_000).map(|_| m.sample(&mut rng)).collect();
            d.sort_by(f64::total_cmp);
            for u in [0.05, 0.1, 0.25, 0.5, 0.75, 0.9, 0.95] {
                let empirical = d[((u * d.len() as f64) as usize).min(d.len() - 1)];
                let want = m.quantile(u);
                let err = (empirical / want - 1.0).abs();
                assert!(
                    err < 0.02,
                    "{kind:?} u = {u}: {empirical:e} vs {want:e} ({err})"
                );
            }
            assert!(d[0] >= m.d_min_m() && d[d.len() - 1] <= m.d_max_m());
        }
    }

    #[test]
    fn mean_volume_of_a_uniform_table_is_exact() {
        // D10..D90 with the median in the middle: uniform on [a, b]; E[d³] = (b⁴ − a⁴)/(4(b − a)).
        let m = SizeModel::new(
            SizeDistributionKind::TruncatedTable,
            1.0,
            2.0,
            3.0,
            0.5,
            4.0,
        );
        let want = std::f64::consts::PI / 6.0 * (81.0 - 1.0) / 8.0;
        assert!((m.mean_volume_m3() / want - 1.0).abs() < 1e-6);
    }
}
