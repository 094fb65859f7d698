//! Critical time step (SPEC §5).

/// Fraction of tc above which a time step draws a warning.
pub const DT_WARN_FRACTION: f64 = 0.2;
/// Fraction of tc above which a time step is refused.
pub const DT_REFUSE_FRACTION: f64 = 0.35;
/// Smallest dt/tc a configuration may ask for: below it a contact takes more than 10⁴ steps
/// to resolve, and a run (e.g. `dt_s = 1e-300`) would never end.
pub const DT_MIN_FRACTION: f64 = 1e-4;

/// Critical time step tc = π·sqrt(m_min/k_max) (s), with `m_min_kg` the smallest (scaled)
/// mass and `k_max_n_per_m` the largest stiffness.
pub fn critical_time_step(m_min_kg: f64, k_max_n_per_m: f64) -> f64 {
    std::f64::consts::PI * (m_min_kg / k_max_n_per_m).sqrt()
}

/// Verdict on a requested time step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StepCheck {
    Ok { fraction: f64 },
    Warn { fraction: f64 },
    Refuse { fraction: f64 },
}

/// Checks `dt_s` against tc.
pub fn check_time_step(dt_s: f64, tc_s: f64) -> StepCheck {
    let fraction = dt_s / tc_s;
    if fraction > DT_REFUSE_FRACTION {
        StepCheck::Refuse { fraction }
    } else if fraction > DT_WARN_FRACTION {
        StepCheck::Warn { fraction }
    } else {
        StepCheck::Ok { fraction }
    }
}

/// Mass scaling that would make `dt_s` equal to `fraction`·tc (dt grows as √s).
pub fn mass_scaling_for(dt_s: f64, tc_s: f64, fraction: f64) -> f64 {
    (dt_s / (fraction * tc_s)).powi(2)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn article_time_step_against_the_smallest_spheres() {
        // SPEC §5: dt = 1e-8 s is 0.14·tc for the smallest PH101 sphere (D10 = 45 µm) and
        // 0.23·tc for the smallest CCS sphere (D10 = 33 µm), with kp = 140,000 N/m.
        let mass = |d: f64, rho: f64| rho * std::f64::consts::PI / 6.0 * d * d * d;
        let tc_ph = critical_time_step(mass(45e-6, 1561.0), 140_000.0);
        let tc_ccs = critical_time_step(mass(33e-6, 1403.0), 140_000.0);
        assert!(((1e-8 / tc_ph) - 0.14).abs() < 0.005, "{}", 1e-8 / tc_ph);
        assert!(((1e-8 / tc_ccs) - 0.23).abs() < 0.005, "{}", 1e-8 / tc_ccs);
        assert!(matches!(check_time_step(1e-8, tc_ph), StepCheck::Ok { .. }));
        assert!(matches!(
            check_time_step(1e-8, tc_ccs),
            StepCheck::Warn { .. }
        ));
        assert!(matches!(
            check_time_step(1e-6, tc_ph),
            StepCheck::Refuse { .. }
        ));
        let s = mass_scaling_for(1e-6, tc_ph, DT_WARN_FRACTION);
        let tc_scaled = critical_time_step(mass(45e-6, 1561.0) * s, 140_000.0);
        assert!((1e-6 / tc_scaled - DT_WARN_FRACTION).abs() < 1e-12);
    }
}
