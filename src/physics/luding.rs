//! The Luding elasto-plastic-adhesive normal law (article Eq. 1–3), exactly as SPEC §4
//! specifies it (the update order of Yade's Luding law).

/// Normal-law parameters of one pair (already combined, see [`crate::physics::params`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LudingParams {
    /// Loading stiffness k1 (N/m).
    pub k1: f64,
    /// Limit plastic unloading stiffness kp (N/m), kp > k1.
    pub kp: f64,
    /// Adhesion stiffness kc (N/m).
    pub kc: f64,
    /// Dimensionless plasticity depth φf.
    pub phi_f: f64,
}

/// The normal part of a contact's history (SPEC §4: zero at creation).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct NormalHistory {
    /// Largest overlap reached so far, δmax (m).
    pub delta_max: f64,
    /// Plastic overlap δ0 (m).
    pub delta0: f64,
    /// Overlap at the previous evaluation, δprev (m).
    pub delta_prev: f64,
}

impl LudingParams {
    /// Plastic limit δlim = kp/(kp − k1)·φf·R* (Eq. 3), in metres.
    #[inline]
    pub fn delta_lim(&self, r_star_m: f64) -> f64 {
        self.kp / (self.kp - self.k1) * self.phi_f * r_star_m
    }

    /// Limit of the plastic overlap δ0,lim = φf·R*, in metres.
    #[inline]
    pub fn delta0_lim(&self, r_star_m: f64) -> f64 {
        self.phi_f * r_star_m
    }

    /// The history of a contact at rest at overlap `overlap_m`: the plastic overlap δ0 equals
    /// the overlap (zero force), with the δmax that makes it, δ0 = (1 − k1/k2(δmax))·δmax.
    /// For a tablet imported without its histories: its contacts start unloaded instead of
    /// being re-loaded on the plastic branch. Overlaps beyond δ0,lim keep δ0 = δ0,lim.
    pub fn rest_history(&self, overlap_m: f64, r_star_m: f64) -> NormalHistory {
        let d0_of = |dmax: f64| {
            ((1.0 - self.k1 / self.k2(dmax, r_star_m)) * dmax).min(self.delta0_lim(r_star_m))
        };
        let lim = self.delta_lim(r_star_m);
        if overlap_m <= 0.0 {
            return NormalHistory::default();
        }
        if overlap_m >= d0_of(lim) {
            return NormalHistory {
                delta_max: lim.max(overlap_m),
                delta0: d0_of(lim.max(overlap_m)),
                delta_prev: overlap_m,
            };
        }
        // δ0(δmax) rises monotonically from 0 to δ0(δlim): bisection.
        let (mut lo, mut hi) = (overlap_m, lim);
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if d0_of(mid) < overlap_m {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        NormalHistory {
            delta_max: hi,
            delta0: overlap_m,
            delta_prev: overlap_m,
        }
    }

    /// Unloading stiffness k2 for a given δmax (Eq. 2), in N/m.
    #[inline]
    pub fn k2(&self, delta_max_m: f64, r_star_m: f64) -> f64 {
        let delta_lim = self.delta_lim(r_star_m);
        if delta_max_m >= delta_lim {
            self.kp
        } else {
            self.k1 + (self.kp - self.k1) * delta_max_m / delta_lim
        }
    }
}

/// Normal force (N, positive = repulsive) of the Luding law for overlap `overlap_m` ≥ 0 and
/// equivalent radius `r_star_m` (SPEC §4: R* = 2·ra·rb/(ra+rb)); updates `history` in the
/// order SPEC §4 gives (steps 1–4). Viscous damping is not included.
#[inline]
pub fn luding_normal_force(
    overlap_m: f64,
    r_star_m: f64,
    p: &LudingParams,
    history: &mut NormalHistory,
) -> f64 {
    let delta = overlap_m;
    let delta_lim = p.delta_lim(r_star_m);
    let delta0_lim = p.delta0_lim(r_star_m);
    // 1. k2 from the δmax reached before this step.
    let k2 = p.k2(history.delta_max, r_star_m);
    // 2. A new maximum moves the plastic overlap.
    if delta > history.delta_max {
        history.delta_max = delta;
        history.delta0 = ((1.0 - p.k1 / k2) * history.delta_max).min(delta0_lim);
    }
    // 3. The three branches of Eq. 1.
    let f_star = k2 * (delta - history.delta0);
    let force = if f_star >= p.k1 * delta {
        if delta < delta_lim {
            p.k1 * delta
        } else {
            f_star
        }
    } else if f_star > -p.kc * delta {
        f_star
    } else if delta < history.delta_prev && k2 > p.k1 {
        // Still separating on the adhesive branch: move the history onto it.
        history.delta_max = delta * (k2 + p.kc) / (k2 - p.k1);
        history.delta0 = ((1.0 - p.k1 / k2) * history.delta_max).min(delta0_lim);
        -p.kc * delta
    } else {
        f_star
    };
    // 4. Remember this overlap.
    history.delta_prev = delta;
    force
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rest_history_gives_zero_force_at_its_overlap() {
        let p = LudingParams {
            k1: 1e4,
            kp: 1.4e5,
            kc: 1e3,
            phi_f: 0.999,
        };
        let r_star = 40e-6;
        for overlap in [1e-8, 1e-7, 1e-6, 5e-6, 2e-5] {
            let mut h = p.rest_history(overlap, r_star);
            assert!((h.delta0 - overlap).abs() <= 1e-12 * overlap);
            let want = (1.0 - p.k1 / p.k2(h.delta_max, r_star)) * h.delta_max;
            assert!(
                (want - overlap).abs() <= 1e-9 * overlap,
                "{want} vs {overlap}"
            );
            let f = luding_normal_force(overlap, r_star, &p, &mut h);
            assert!(f.abs() <= 1e-9 * p.k1 * overlap, "force {f} at {overlap}");
        }
    }
    use proptest::prelude::*;

    const P: LudingParams = LudingParams {
        k1: 10_000.0,
        kp: 140_000.0,
        kc: 1_000.0,
        phi_f: 0.999,
    };
    const R: f64 = 40e-6;

    fn rel(a: f64, b: f64) -> f64 {
        (a - b).abs() / b.abs().max(1e-300)
    }

    #[test]
    fn plastic_limit_and_k2_interpolation() {
        let lim = P.delta_lim(R);
        assert!(rel(lim, 14.0 / 13.0 * 0.999 * R) < 1e-15);
        assert_eq!(P.k2(0.0, R), P.k1);
        assert!(rel(P.k2(0.5 * lim, R), P.k1 + 0.5 * (P.kp - P.k1)) < 1e-14);
        assert_eq!(P.k2(lim, R), P.kp);
        assert_eq!(P.k2(2.0 * lim, R), P.kp);
    }

    #[test]
    fn first_contact_is_elastic_loading() {
        let mut h = NormalHistory::default();
        let d = 1e-7;
        let f = luding_normal_force(d, R, &P, &mut h);
        assert!(rel(f, P.k1 * d) < 1e-15);
        assert_eq!(h.delta_max, d);
        assert_eq!(
            h.delta0, 0.0,
            "k2 = k1 on the first step, so no plastic overlap yet"
        );
        assert_eq!(h.delta_prev, d);
    }

    #[test]
    fn unloading_branch_follows_k2() {
        let lim = P.delta_lim(R);
        let peak = 0.3 * lim;
        let mut h = NormalHistory {
            delta_max: peak,
            delta0: 0.0,
            delta_prev: peak,
        };
        // A step at the same δmax sets δ0 with k2(δmax) (equality does not count as a maximum).
        let tiny = peak * (1.0 + 1e-15);
        luding_normal_force(tiny, R, &P, &mut h);
        let k2 = P.k2(peak, R);
        let d0 = (1.0 - P.k1 / k2) * tiny;
        assert!(rel(h.delta0, d0) < 1e-12);
        let d = 0.8 * peak;
        let f = luding_normal_force(d, R, &P, &mut h);
        assert!(rel(f, P.k2(tiny, R) * (d - h.delta0)) < 1e-14);
    }

    #[test]
    fn beyond_the_plastic_limit_loading_follows_kp() {
        let lim = P.delta_lim(R);
        let mut h = NormalHistory {
            delta_max: 1.5 * lim,
            delta0: P.delta0_lim(R),
            delta_prev: 1.5 * lim,
        };
        let d = 1.6 * lim;
        let f = luding_normal_force(d, R, &P, &mut h);
        // δ0 is capped at φf·R*, and f* = kp(δ − φf R*) ≥ k1 δ with δ ≥ δlim.
        assert!(rel(h.delta0, 0.999 * R) < 1e-15);
        assert!(rel(f, P.kp * (d - 0.999 * R)) < 1e-14);
        // Continuity at δlim itself: kp(δlim − φf R*) = k1 δlim.
        assert!(rel(P.kp * (lim - 0.999 * R), P.k1 * lim) < 1e-12);
    }

    #[test]
    fn adhesive_branch_moves_history() {
        let lim = P.delta_lim(R);
        let k2 = P.k2(0.5 * lim, R);
        let d0 = (1.0 - P.k1 / k2) * 0.5 * lim;
        let mut h = NormalHistory {
            delta_max: 0.5 * lim,
            delta0: d0,
            delta_prev: 0.2 * d0,
        };
        let d = 0.1 * d0; // f* = k2(δ − δ0) < −kc δ, separating
        let f = luding_normal_force(d, R, &P, &mut h);
        assert!(rel(f, -P.kc * d) < 1e-15);
        let new_max = d * (k2 + P.kc) / (k2 - P.k1);
        assert!(rel(h.delta_max, new_max) < 1e-14);
        assert!(rel(h.delta0, (1.0 - P.k1 / k2) * new_max) < 1e-14);
        // The moved history puts f* exactly on the adhesive line for the same k2.
        assert!(rel(k2 * (d - h.delta0), -P.kc * d) < 1e-9);
    }

    #[test]
    fn adhesive_region_while_approaching_uses_f_star() {
        let mut h = NormalHistory {
            delta_max: 2e-6,
            delta0: 1.5e-6,
            delta_prev: 1e-8,
        };
        let k2 = P.k2(2e-6, R);
        let d = 2e-8; // δ > δprev: approaching, so F = f* even below −kc δ
        let f = luding_normal_force(d, R, &P, &mut h);
        assert!(rel(f, k2 * (d - 1.5e-6)) < 1e-14);
    }

    /// Continuum closed form of a load → unload → adhesive → reload cycle.
    struct Cycle {
        peak: f64,
        k2a: f64,
        d0a: f64,
        /// Reversal overlap on the adhesive branch and its (δmax, δ0, k2) fixed point.
        rev: f64,
        max_r: f64,
        d0r: f64,
        k2r: f64,
    }

    impl Cycle {
        fn new(peak: f64, rev: f64) -> Self {
            let k2a = P.k2(peak, R);
            let d0a = ((1.0 - P.k1 / k2a) * peak).min(P.delta0_lim(R));
            // On the adhesive branch δmax = δ(k2+kc)/(k2−k1) with k2 = k1 + g·δmax:
            // g m² − δ g m − δ(k1 + kc) = 0.
            let g = (P.kp - P.k1) / P.delta_lim(R);
            let max_r =
                (rev * g + (rev * rev * g * g + 4.0 * g * rev * (P.k1 + P.kc)).sqrt()) / (2.0 * g);
            let k2r = P.k2(max_r, R);
            let d0r = (1.0 - P.k1 / k2r) * max_r;
            Cycle {
                peak,
                k2a,
                d0a,
                rev,
                max_r,
                d0r,
                k2r,
            }
        }
        fn loading(&self, d: f64) -> f64 {
            P.k1 * d
        }
        fn unloading(&self, d: f64) -> f64 {
            (self.k2a * (d - self.d0a)).max(-P.kc * d)
        }
        fn reloading(&self, d: f64) -> f64 {
            if d <= self.max_r {
                self.k2r * (d - self.d0r)
            } else {
                P.k1 * d
            }
        }
    }

    /// Overlaps from `a` towards `b` in `n` equal steps, then ever-halving steps into `b`
    /// (both ends included): the geometric approach settles the one-step lag of k2 (SPEC §4,
    /// step 1 uses the δmax of the step before) at every turning point.
    fn path(a: f64, b: f64, n: usize) -> Vec<f64> {
        let step = (b - a) / n as f64;
        let mut v: Vec<f64> = (0..n).map(|i| a + step * i as f64).collect();
        v.extend((1..=48).map(|k| b - step * 0.5f64.powi(k)));
        v.push(b);
        v
    }

    #[test]
    fn full_cycle_matches_piecewise_analytic_curve() {
        let lim = P.delta_lim(R);
        let peak = 0.4 * lim;
        let probe = Cycle::new(peak, 1.0);
        let cross = probe.k2a * probe.d0a / (probe.k2a + P.kc); // unloading meets −kc δ
        let rev = 0.3 * cross;
        let c = Cycle::new(peak, rev);
        let mut h = NormalHistory::default();
        let mut worst: f64 = 0.0;
        let mut check = |f: f64, want: f64| {
            let e = (f - want).abs() / want.abs().max(P.kc * rev);
            worst = worst.max(e);
        };
        // Load from 0 to the peak.
        for d in path(0.0, c.peak, 2_000) {
            let f = luding_normal_force(d, R, &P, &mut h);
            check(f, c.loading(d));
        }
        // Unload from the peak through the crossing to the reversal point.
        for d in path(c.peak, c.rev, 4_000) {
            let f = luding_normal_force(d, R, &P, &mut h);
            check(f, c.unloading(d));
        }
        assert!(
            (h.delta_max - c.max_r).abs() / c.max_r < 1e-9,
            "adhesive history"
        );
        // Reload past the old maximum back onto k1 δ.
        for d in path(c.rev, 0.9 * lim, 4_000) {
            let f = luding_normal_force(d, R, &P, &mut h);
            check(f, c.reloading(d));
        }
        assert!(worst < 1e-9, "worst relative error {worst:e}");
        let _ = c.k2r;
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        /// Along a loading path of random small steps, from a fresh contact through the
        /// plastic limit, the force moves by at most 2·kp per metre of the larger of this and
        /// the previous overlap step: kp is the steepest branch, and because k2 lags one step
        /// behind δmax (SPEC §4, step 1) the crossing of δlim adds up to 2·k1 times the
        /// previous step. So the force is continuous in δ, with no jump where the branches of
        /// Eq. 1 meet.
        #[test]
        fn force_is_continuous_along_a_loading_path(
            steps in proptest::collection::vec(0.0f64..1.0, 50..400),
        ) {
            let lim = P.delta_lim(R);
            let total: f64 = steps.iter().sum::<f64>().max(1e-12);
            let mut h = NormalHistory::default();
            let mut d = 0.0;
            let mut f_prev = luding_normal_force(d, R, &P, &mut h);
            let mut step_prev: f64 = 0.0;
            for s in steps {
                let next = d + 2.0 * lim * s / total;
                let f = luding_normal_force(next, R, &P, &mut h);
                let bound = 2.0 * P.kp * (next - d).max(step_prev) + 1e-15;
                step_prev = next - d;
                prop_assert!((f - f_prev).abs() <= bound,
                    "jump {} over dδ {} (bound {})", f - f_prev, next - d, bound);
                d = next;
                f_prev = f;
            }
        }

        /// The same after a partial unloading (load to a random peak, unload part way along
        /// k2, reload past the peak).
        #[test]
        fn force_is_continuous_when_reloading(
            peak_frac in 0.05f64..0.95,
            back_frac in 0.0f64..0.9,
            n in 20usize..300,
        ) {
            let lim = P.delta_lim(R);
            let peak = peak_frac * lim;
            let k2 = P.k2(peak, R);
            let d0 = (1.0 - P.k1 / k2) * peak;
            let low = d0 + (peak - d0) * (1.0 - back_frac); // stays on the k2 branch
            let mut pts: Vec<f64> = (0..=n).map(|i| peak * i as f64 / n as f64).collect();
            pts.extend((1..=n).map(|i| peak + (low - peak) * i as f64 / n as f64));
            pts.extend((1..=2 * n).map(|i| low + (lim - low) * i as f64 / (2 * n) as f64));
            let mut h = NormalHistory::default();
            let mut f_prev = luding_normal_force(pts[0], R, &P, &mut h);
            let mut step_prev: f64 = 0.0;
            for w in pts.windows(2) {
                let f = luding_normal_force(w[1], R, &P, &mut h);
                let bound = 2.0 * P.kp * (w[1] - w[0]).abs().max(step_prev) + 1e-15;
                step_prev = (w[1] - w[0]).abs();
                prop_assert!((f - f_prev).abs() <= bound, "jump {} at {}", f - f_prev, w[1]);
                f_prev = f;
            }
        }
    }
}
