//! The several-target search on k1 and kp (damped Gauss–Newton in ln k1, ln kp): the
//! numerics alone, the simulations given as a closure of [`Trial`]s.

use super::types::*;
use crate::error::{Error, Result};

/// Finite-difference step of the several-target search, in ln k1 and ln kp (a factor
/// e^0.2 ≈ 1.22): a tablet's final porosity moves by only about 0.04 per unit of ln kp
/// (docs/calibration.md), so a smaller step would drown in the compaction's chaotic noise
/// (about 0.005 for 300 spheres).
pub const JOINT_STEP_LN: f64 = 0.2;
/// Rounds of the several-target search at most (each runs 3 candidates per target).
pub const MAX_JOINT_ROUNDS: usize = 8;
/// Largest change of ln k1 or ln kp in one step of the several-target search (a factor 2).
pub const MAX_JOINT_STEP_LN: f64 = std::f64::consts::LN_2;
/// Above this cosine between the sensitivities to k1 and to kp over the targets, the
/// several-target result says that the targets hardly tell the two apart: an error in
/// porosity then becomes 1/sin(angle) > 7 times as large an error in the parameters as
/// with perpendicular sensitivities (two 300-sphere targets, 60 and 100 MPa, gave 0.991).
pub const PARALLEL_COSINE: f64 = 0.99;
/// The several-target search stops when its next step would change ln k1 and ln kp by
/// less than this (0.1%): the least-squares point is reached, or a bound holds it.
pub const MIN_JOINT_STEP_LN: f64 = 1e-3;

/// A compaction a search asks for: the stiffnesses, the peak pressure, and what it is for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Trial {
    /// Which search step asks for it (the candidate's stage).
    pub stage: &'static str,
    pub k1_n_per_m: f64,
    pub kp_n_per_m: f64,
    pub pressure_mpa: f64,
    /// The final porosity the search aims at with it.
    pub target_porosity: Option<f64>,
}

/// What a search calls to run a list of trials together: the final porosity of each, in
/// order, or `None` for a trial whose compaction failed (it could not reach its pressure).
pub type Evaluate<'e> = dyn FnMut(&[Trial]) -> Result<Vec<Option<f64>>> + 'e;
/// The result of the several-target search.
#[derive(Debug, Clone, PartialEq)]
pub struct JointFit {
    pub k1_n_per_m: f64,
    pub kp_n_per_m: f64,
    /// The final porosity at each target's pressure with (k1, kp), in the targets' order.
    pub porosities: Vec<f64>,
    /// ∂(final porosity)/∂ln k1 and ∂/∂ln kp at each target (empty when a
    /// finite-difference candidate failed).
    pub sensitivities: Vec<[f64; 2]>,
    /// Whether every target is within [`POROSITY_TOLERANCE`].
    pub converged: bool,
    pub rounds: usize,
    /// How the search ended, in words.
    pub note: String,
}

/// A point of the several-target search: (k1, kp), the residuals (final porosity −
/// target) at every target, and the finite-difference sensitivities (columns ∂/∂ln k1,
/// ∂/∂ln kp), each `None` where a compaction failed.
#[derive(Debug, Clone)]
struct JointPoint {
    k: [f64; 2],
    residuals: Option<Vec<f64>>,
    jacobian: Option<[Vec<f64>; 2]>,
}

impl JointPoint {
    fn cost(&self) -> f64 {
        self.residuals
            .as_ref()
            .map_or(f64::INFINITY, |r| r.iter().map(|e| e * e).sum())
    }
    fn largest_miss(&self) -> f64 {
        self.residuals
            .as_ref()
            .map_or(f64::INFINITY, |r| r.iter().fold(0.0, |m, e| m.max(e.abs())))
    }
}

/// (k1, kp) kept in the search's bounds: k1 within SPEC §8's range, kp at least
/// [`KP_OVER_K1_MIN`] × k1 (unchanged, to the bit, inside them).
fn joint_bounds([k1, kp]: [f64; 2]) -> [f64; 2] {
    let (lo, hi) = K1_RANGE_N_PER_M;
    let k1 = k1.clamp(lo, hi);
    [k1, kp.max(KP_OVER_K1_MIN * k1)]
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// The cosine between the two sensitivity columns (∂/∂ln k1 and ∂/∂ln kp over the
/// targets): ±1 when the targets cannot tell k1 from kp.
fn column_cosine(jac: &[Vec<f64>; 2]) -> f64 {
    dot(&jac[0], &jac[1]) / (dot(&jac[0], &jac[0]) * dot(&jac[1], &jac[1])).sqrt()
}

/// The damped Gauss–Newton (Levenberg–Marquardt) step for residuals `r` with sensitivity
/// columns `jac`: (JᵀJ + λ·diag(JᵀJ)) δ = −Jᵀr, shortened to [`MAX_JOINT_STEP_LN`].
/// `None` when the system is singular (the targets do not tell k1 from kp).
fn damped_step(jac: &[Vec<f64>; 2], r: &[f64], lambda: f64) -> Option<[f64; 2]> {
    let (a11, a12, a22) = (
        dot(&jac[0], &jac[0]),
        dot(&jac[0], &jac[1]),
        dot(&jac[1], &jac[1]),
    );
    let (g1, g2) = (dot(&jac[0], r), dot(&jac[1], r));
    let (d11, d22) = (a11 * (1.0 + lambda), a22 * (1.0 + lambda));
    let det = d11 * d22 - a12 * a12;
    if det.is_nan() || det <= 1e-12 * d11 * d22 {
        return None;
    }
    let step = [-(d22 * g1 - a12 * g2) / det, -(d11 * g2 - a12 * g1) / det];
    let longest = step[0].abs().max(step[1].abs());
    let shorten = (MAX_JOINT_STEP_LN / longest).min(1.0);
    Some([step[0] * shorten, step[1] * shorten])
}

/// Fits k1 and kp together to several targets (final porosity at a peak pressure) from
/// `start` (k1, kp), by a damped Gauss–Newton search in (ln k1, ln kp) on the residuals
/// final porosity − target of every target.
///
/// Each round is one call of `eval` with 3 trials per target: the point (stage `joint`),
/// then the point with k1 changed by [`JOINT_STEP_LN`] (`joint_dk1`; upwards unless a
/// bound is in the way), then with kp changed so (`joint_dkp`), each for every target in
/// order. A step that lowers the sum of squared residuals is taken and the damping λ
/// lowered; otherwise the best point stays and λ rises (a shorter step, closer to steepest
/// descent). It stops when every residual is within [`POROSITY_TOLERANCE`], after
/// [`MAX_JOINT_ROUNDS`] rounds, when the step falls below [`MIN_JOINT_STEP_LN`] (the
/// targets cannot all be met by one k1 and kp, or a bound holds), when a
/// finite-difference candidate failed, or when the final porosity depends on neither k1
/// nor kp; the best point comes back with `converged` and a note saying which.
pub fn fit_targets(targets: &[Target], start: (f64, f64), eval: &mut Evaluate) -> Result<JointFit> {
    let m = targets.len();
    let mut probe = |k: [f64; 2]| -> Result<JointPoint> {
        let up = [k[0] * JOINT_STEP_LN.exp(), k[1]];
        let h_k1 = if joint_bounds(up) == up {
            JOINT_STEP_LN
        } else {
            -JOINT_STEP_LN
        };
        let h_kp = JOINT_STEP_LN;
        let mut trials = Vec::with_capacity(3 * m);
        for (stage, dx) in [
            ("joint", [0.0, 0.0]),
            ("joint_dk1", [h_k1, 0.0]),
            ("joint_dkp", [0.0, h_kp]),
        ] {
            trials.extend(targets.iter().map(|t| Trial {
                stage,
                k1_n_per_m: k[0] * dx[0].exp(),
                kp_n_per_m: k[1] * dx[1].exp(),
                pressure_mpa: t.pressure_mpa,
                target_porosity: Some(t.porosity),
            }));
        }
        // A non-finite porosity (no measurable tablet) is a failed candidate, not a value:
        // NaN residuals would read as a miss of 0 (f64::max skips NaN).
        let out: Vec<Option<f64>> = eval(&trials)?
            .into_iter()
            .map(|e| e.filter(|e| e.is_finite()))
            .collect();
        assert_eq!(out.len(), trials.len(), "one result per trial");
        let residuals: Option<Vec<f64>> = (0..m)
            .map(|j| out[j].map(|e| e - targets[j].porosity))
            .collect();
        let column = |block: usize, h: f64| -> Option<Vec<f64>> {
            (0..m)
                .map(|j| Some((out[block * m + j]? - out[j]?) / h))
                .collect()
        };
        let jacobian = match (column(1, h_k1), column(2, h_kp)) {
            (Some(a), Some(b)) => Some([a, b]),
            _ => None,
        };
        Ok(JointPoint {
            k,
            residuals,
            jacobian,
        })
    };
    let k0 = joint_bounds([start.0, start.1]);
    let mut best = probe(k0)?;
    if best.residuals.is_none() {
        return Err(Error::Run(format!(
            "the compaction with the start point k1 = {:.0} N/m, kp = {:.0} N/m fails at a \
             target (a pressure it cannot reach within the stroke, or an unstable run): \
             start from other [contact] values",
            k0[0], k0[1]
        )));
    }
    let mut rounds = 1;
    let mut lambda = 0.0;
    let stop = loop {
        if best.largest_miss() <= POROSITY_TOLERANCE {
            break String::new();
        }
        if rounds >= MAX_JOINT_ROUNDS {
            break format!("the round limit ({MAX_JOINT_ROUNDS}) is reached");
        }
        let (Some(jac), Some(r)) = (&best.jacobian, &best.residuals) else {
            break "a finite-difference candidate failed".to_string();
        };
        // Marquardt's damping makes a rank-deficient system (targets that do not tell k1
        // from kp) solvable: it then moves along what the targets do tell.
        if damped_step(jac, r, lambda).is_none() {
            lambda = lambda.max(0.01);
        }
        let Some(step) = damped_step(jac, r, lambda) else {
            break "the final porosity depends on neither k1 nor kp here".to_string();
        };
        let next = joint_bounds([best.k[0] * step[0].exp(), best.k[1] * step[1].exp()]);
        let moved = |i: usize| (next[i] / best.k[i]).ln().abs();
        if moved(0).max(moved(1)) < MIN_JOINT_STEP_LN {
            break "the step vanished: this is the least-squares point (the targets cannot \
                   all be met by one k1 and kp), or a bound holds it"
                .to_string();
        }
        let point = probe(next)?;
        rounds += 1;
        if point.cost() < best.cost() {
            let jacobian = point.jacobian.clone().or(best.jacobian.take());
            best = JointPoint { jacobian, ..point };
            lambda = if lambda > 1e-3 { lambda / 4.0 } else { 0.0 };
        } else {
            lambda = (lambda * 4.0).max(0.25);
        }
    };
    let residuals = best
        .residuals
        .clone()
        .expect("the best point has residuals");
    let converged = stop.is_empty();
    let (worst, miss) = residuals
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
        .map(|(j, e)| (targets[j].pressure_mpa, *e))
        .expect("targets");
    let note = if converged {
        format!(
            "every target within {POROSITY_TOLERANCE} after {rounds} round(s) of {} candidates",
            3 * m
        )
    } else {
        format!(
            "NOT converged after {rounds} round(s): {stop}; largest miss {miss:+.4} at \
             {worst} MPa (tolerance {POROSITY_TOLERANCE})"
        )
    };
    let sensitivities = best.jacobian.as_ref().map_or(Vec::new(), |[a, b]| {
        a.iter().zip(b).map(|(&d1, &dp)| [d1, dp]).collect()
    });
    let mut note = note;
    if let Some(cosine) = best.jacobian.as_ref().map(column_cosine) {
        if cosine.abs() > PARALLEL_COSINE {
            note.push_str(&format!(
                "; the targets hardly tell k1 from kp (their sensitivities are parallel to \
                 {:.4}): many (k1, kp) meet them about as well",
                cosine.abs()
            ));
        }
    }
    Ok(JointFit {
        k1_n_per_m: best.k[0],
        kp_n_per_m: best.k[1],
        porosities: residuals
            .iter()
            .zip(targets)
            .map(|(e, t)| e + t.porosity)
            .collect(),
        sensitivities,
        converged,
        rounds,
        note,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A stand-in for the simulation with a known root: the final porosity rises with k1
    /// (more so at a higher pressure) and falls with kp, through a smooth monotone
    /// function, so every pair of pressures has the one root k1 = 8,000, kp = 110,000 N/m.
    fn model(k1: f64, kp: f64, pressure_mpa: f64) -> f64 {
        let z = -(pressure_mpa / 100.0).ln()
            + 0.6 * (1.0 + pressure_mpa / 100.0) * (k1 / 8_000.0).ln()
            - 0.5 * (kp / 110_000.0).ln();
        0.05 + 0.4 / (1.0 + (-z).exp())
    }

    fn targets_of(pressures: &[f64]) -> Vec<Target> {
        pressures
            .iter()
            .map(|&p| Target {
                pressure_mpa: p,
                porosity: model(8_000.0, 110_000.0, p),
            })
            .collect()
    }

    fn exact(trials: &[Trial]) -> Vec<Option<f64>> {
        trials
            .iter()
            .map(|t| Some(model(t.k1_n_per_m, t.kp_n_per_m, t.pressure_mpa)))
            .collect()
    }

    #[test]
    fn several_targets_give_back_the_stiffnesses_they_were_made_with() {
        let targets = targets_of(&[50.0, 150.0]);
        let mut calls = Vec::new();
        let mut eval = |trials: &[Trial]| -> Result<Vec<Option<f64>>> {
            calls.push(trials.to_vec());
            Ok(exact(trials))
        };
        let fit = fit_targets(&targets, (10_000.0, 140_000.0), &mut eval).unwrap();
        assert!(fit.converged, "{}", fit.note);
        for (e, t) in fit.porosities.iter().zip(&targets) {
            assert!((e - t.porosity).abs() <= POROSITY_TOLERANCE);
        }
        // Porosities within 0.002 allow k1 and kp a few per cent off in this model.
        assert!((fit.k1_n_per_m / 8_000.0 - 1.0).abs() < 0.05, "{fit:?}");
        assert!((fit.kp_n_per_m / 110_000.0 - 1.0).abs() < 0.10, "{fit:?}");
        // One call per round, each with the point and its two neighbours for every target,
        // in that order.
        assert_eq!(calls.len(), fit.rounds);
        for call in &calls {
            let stages: Vec<_> = call.iter().map(|t| t.stage).collect();
            assert_eq!(
                stages,
                [
                    "joint",
                    "joint",
                    "joint_dk1",
                    "joint_dk1",
                    "joint_dkp",
                    "joint_dkp"
                ]
            );
            let pressures: Vec<_> = call.iter().map(|t| t.pressure_mpa).collect();
            assert_eq!(pressures, [50.0, 150.0, 50.0, 150.0, 50.0, 150.0]);
            assert_eq!(call[3].target_porosity, Some(targets[1].porosity));
            let step = |a: f64, b: f64| (a / b).ln() - JOINT_STEP_LN;
            assert!(step(call[2].k1_n_per_m, call[0].k1_n_per_m).abs() < 1e-12);
            assert_eq!(call[2].kp_n_per_m, call[0].kp_n_per_m);
            assert!(step(call[4].kp_n_per_m, call[0].kp_n_per_m).abs() < 1e-12);
            assert_eq!(call[4].k1_n_per_m, call[0].k1_n_per_m);
        }
        // The sensitivities are the model's: porosity rises with k1, falls with kp.
        assert!(fit
            .sensitivities
            .iter()
            .all(|[d1, dp]| *d1 > 0.0 && *dp < 0.0));
    }

    #[test]
    fn three_targets_with_noise_are_met_from_far_away() {
        // A chaotic-looking error of up to ±0.0005 on top of the model, a function of the
        // exact parameters like the DEM's; the start is a factor 2–3 off in both.
        let targets = targets_of(&[40.0, 100.0, 200.0]);
        let mut eval = |trials: &[Trial]| -> Result<Vec<Option<f64>>> {
            Ok(exact(trials)
                .into_iter()
                .zip(trials)
                .map(|(e, t)| {
                    let noise = 0.0005 * (t.k1_n_per_m * 7.3 + t.kp_n_per_m * 0.11).sin();
                    e.map(|e| e + noise)
                })
                .collect())
        };
        let fit = fit_targets(&targets, (3_000.0, 300_000.0), &mut eval).unwrap();
        assert!(fit.converged, "{}", fit.note);
        assert!((fit.k1_n_per_m / 8_000.0 - 1.0).abs() < 0.05, "{fit:?}");
        assert!((fit.kp_n_per_m / 110_000.0 - 1.0).abs() < 0.15, "{fit:?}");
    }

    #[test]
    fn targets_no_stiffness_can_meet_are_reported_not_converged() {
        // Two targets at the same pressure with different porosities: the search ends at
        // the least-squares point between them and says it did not converge, how far off
        // it is, and that the targets cannot tell k1 from kp.
        let targets = [0.20, 0.26].map(|porosity| Target {
            pressure_mpa: 100.0,
            porosity,
        });
        let mut rounds = 0;
        let mut eval = |trials: &[Trial]| -> Result<Vec<Option<f64>>> {
            rounds += 1;
            Ok(exact(trials))
        };
        let fit = fit_targets(&targets, (8_000.0, 110_000.0), &mut eval).unwrap();
        assert!(!fit.converged);
        assert!(fit.note.starts_with("NOT converged"), "{}", fit.note);
        assert!(fit.note.contains("largest miss"), "{}", fit.note);
        assert!(fit.note.contains("hardly tell k1 from kp"), "{}", fit.note);
        assert!(fit.rounds <= MAX_JOINT_ROUNDS && rounds == fit.rounds);
        assert!((fit.porosities[0] - 0.23).abs() < 0.001, "{fit:?}");
    }

    #[test]
    fn a_failed_compaction_is_not_taken_and_a_failed_start_is_refused() {
        let targets = targets_of(&[50.0, 150.0]);
        // The second round's point "cannot reach its pressure".
        let mut calls = 0;
        let mut eval = |trials: &[Trial]| -> Result<Vec<Option<f64>>> {
            calls += 1;
            let mut out = exact(trials);
            if calls == 2 {
                out[0] = None;
            }
            Ok(out)
        };
        let fit = fit_targets(&targets, (10_000.0, 140_000.0), &mut eval).unwrap();
        assert!(fit.converged, "{}", fit.note);
        assert!(fit.rounds > 2);
        let mut soft = |trials: &[Trial]| -> Result<Vec<Option<f64>>> {
            Ok(exact(trials)
                .into_iter()
                .zip(trials)
                .map(|(e, t)| e.filter(|_| t.k1_n_per_m >= 3_000.0))
                .collect())
        };
        let e = fit_targets(&targets, (2_000.0, 30_000.0), &mut soft).unwrap_err();
        assert!(
            e.to_string().contains("start from other [contact] values"),
            "{e}"
        );
    }

    #[test]
    fn a_tablet_with_no_measurable_porosity_is_a_failed_candidate_not_a_fit() {
        let targets = targets_of(&[50.0, 150.0]);
        // Every start tablet falls apart (porosity NaN): refused, not "converged".
        let mut apart = |trials: &[Trial]| -> Result<Vec<Option<f64>>> {
            Ok(trials.iter().map(|_| Some(f64::NAN)).collect())
        };
        let e = fit_targets(&targets, (10_000.0, 140_000.0), &mut apart).unwrap_err();
        assert!(e.to_string().contains("fails at a target"), "{e}");
        // A NaN in a later round is passed over like a failed compaction.
        let mut calls = 0;
        let mut eval = |trials: &[Trial]| -> Result<Vec<Option<f64>>> {
            calls += 1;
            let mut out = exact(trials);
            if calls == 2 {
                out[0] = Some(f64::NAN);
            }
            Ok(out)
        };
        let fit = fit_targets(&targets, (10_000.0, 140_000.0), &mut eval).unwrap();
        assert!(fit.converged, "{}", fit.note);
        assert!(fit.porosities.iter().all(|e| e.is_finite()));
    }
}
