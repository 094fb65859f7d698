//! A bracketing search on one factor of the stiffnesses: the numerics alone, the
//! simulation given as a closure.

use super::types::*;
use crate::error::{Error, Result};

/// Bisection steps of a bracketing search at most.
pub const MAX_BISECTIONS: usize = 12;
/// A bracketing search also stops when its bracket is narrower than this factor (1%): the
/// final porosity changes by less than 0.002 over it (its slope is 0.04–0.15 per unit of
/// ln kp, docs/calibration.md), so a miss left then is the compaction's chaotic noise,
/// which more bisections only chase (a 300-sphere tablet's final porosity scatters by
/// ±0.017 over a 3% bracket).
pub const MIN_BRACKET_RATIO: f64 = 1.01;
/// Runs candidates of the given factors together: the final porosity of each, `None` where
/// one failed.
pub type EvaluateFactors<'e> = dyn FnMut(&[f64]) -> Result<Vec<Option<f64>>> + 'e;

/// What [`bracket_factor`] found: the factor of the candidate nearest the target, its final
/// porosity, and, when it misses the tolerance, why the search stopped ("" when within it).
#[derive(Debug, Clone, PartialEq)]
pub struct Bracketed {
    pub factor: f64,
    pub porosity: f64,
    pub stop: String,
}

/// Steps of a bracketing search spent on finding a bracket at most: widening it ×4, or
/// moving a failed end towards the other.
pub const MAX_BRACKET_STEPS: usize = 8;

/// Bracketing search on log(s) for a factor s whose candidate's final porosity is
/// `target`, from [lo, hi] (run together as the first round).
///
/// - **A failed end** (a soft tablet the punch cannot drive to its pressure; a stiff one
///   that blows up) is a limit, not a result: the end moves to the geometric midpoint
///   towards the other, working end, and the search never steps past a failed factor
///   again.
/// - **A target outside the bracket**: the bracket moves (×4, or halfway to a known
///   failed factor) to the side whose end is nearer the target — for a monotonic porosity
///   the side the target lies on — keeping the nearer end as its other end.
/// - **Bracketed**: regula falsi in log s, kept inside the bracket, until a candidate is
///   within [`POROSITY_TOLERANCE`], for [`MAX_BISECTIONS`] steps at most, or until the
///   bracket is narrower than [`MIN_BRACKET_RATIO`].
///
/// A target the tablet does not reach — beyond every working factor, or in a porosity
/// range the failed factors cut off — is not an error: the candidate nearest it comes back
/// with a `stop` that says what range the candidates covered. Only a search whose every
/// candidate failed is.
pub fn bracket_factor(
    target: f64,
    (lo, hi): (f64, f64),
    eval: &mut EvaluateFactors,
) -> Result<Bracketed> {
    let mut tried: Vec<(f64, Option<f64>)> = Vec::new();
    let mut run = |factors: &[f64], tried: &mut Vec<(f64, Option<f64>)>| -> Result<()> {
        let out = eval(factors)?;
        tried.extend(factors.iter().copied().zip(out));
        Ok(())
    };
    let miss = |e: f64| (e - target).abs();
    let within = |tried: &[(f64, Option<f64>)]| {
        tried
            .iter()
            .any(|(_, e)| e.is_some_and(|e| miss(e) <= POROSITY_TOLERANCE))
    };
    run(&[lo, hi], &mut tried)?;
    let mut bracket: Option<[(f64, f64); 2]> = None;
    let mut stop = String::new();
    for _ in 0..MAX_BRACKET_STEPS {
        if within(&tried) {
            break;
        }
        // The working candidates in order of s, and the failed factors nearest them.
        let mut pts: Vec<(f64, f64)> = tried
            .iter()
            .filter_map(|&(s, e)| e.map(|e| (s, e)))
            .collect();
        pts.sort_by(|a, b| a.0.total_cmp(&b.0));
        let Some(&(first, _)) = pts.first() else {
            // Nothing ran: their midpoint once, then the search gives up.
            if tried.len() > 2 {
                break;
            }
            run(&[(lo * hi).sqrt()], &mut tried)?;
            continue;
        };
        let last = pts[pts.len() - 1].0;
        let failed = tried.iter().filter(|(_, e)| e.is_none()).map(|&(s, _)| s);
        let fail_below = failed.clone().filter(|&s| s < first).reduce(f64::max);
        let fail_above = failed.filter(|&s| s > last).reduce(f64::min);
        if let Some(pair) = pts
            .windows(2)
            .find(|w| (w[0].1 - target) * (w[1].1 - target) <= 0.0)
        {
            bracket = Some([pair[0], pair[1]]);
            break;
        }
        let b = (0..pts.len())
            .min_by(|&i, &j| miss(pts[i].1).total_cmp(&miss(pts[j].1)))
            .expect("a working candidate");
        let s_b = pts[b].0;
        let next = if b == 0 || b == pts.len() - 1 {
            // The target lies beyond an end (for a monotonic porosity): go on past it, ×4,
            // or halfway to the failed factor there.
            let down = b == 0 && (pts.len() == 1 || pts[0].0 < pts[1].0);
            let limit = if down { fail_below } else { fail_above };
            match limit {
                Some(f) if (s_b / f).max(f / s_b) < MIN_BRACKET_RATIO => {
                    stop = format!(
                        "with the target beyond the working factors: factors {}{:.4} fail \
                         (see the candidates)",
                        if down { "≤ " } else { "≥ " },
                        f
                    );
                    break;
                }
                Some(f) => (s_b * f).sqrt(),
                None if down => s_b / 4.0,
                None => s_b * 4.0,
            }
        } else {
            // The nearest candidate lies between farther ones on the same side of the
            // target: the porosity has an extremum there. Golden-section step into the
            // wider side, until its neighbours are within the bracket ratio.
            let (l, r) = (pts[b - 1].0, pts[b + 1].0);
            if r / l < MIN_BRACKET_RATIO {
                stop = format!(
                    "with the target beyond the porosity's extremum (s = {s_b:.4}, final \
                     porosity {:.4})",
                    pts[b].1
                );
                break;
            }
            let side = if (s_b / l).ln() > (r / s_b).ln() {
                l
            } else {
                r
            };
            s_b * (side / s_b).powf(0.382)
        };
        run(&[next], &mut tried)?;
    }
    let fails = |below: bool| {
        let working: Vec<f64> = tried
            .iter()
            .filter(|(_, e)| e.is_some())
            .map(|&(s, _)| s)
            .collect();
        let (min, max) = working
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &s| {
                (a.min(s), b.max(s))
            });
        tried
            .iter()
            .filter(|(_, e)| e.is_none())
            .map(|&(s, _)| s)
            .filter(|&s| if below { s < min } else { s > max })
            .reduce(if below { f64::max } else { f64::min })
    };
    if let Some([(mut lo, mut e_a), (mut hi, mut e_b)]) = bracket {
        stop = format!("after {MAX_BISECTIONS} bisections");
        for _ in 0..MAX_BISECTIONS {
            if within(&tried) {
                break;
            }
            if hi / lo < MIN_BRACKET_RATIO {
                stop = format!(
                    "with the bracket closed to {:.0}% of the stiffness: the compaction's \
                     noise is larger than the tolerance",
                    100.0 * (MIN_BRACKET_RATIO - 1.0)
                );
                break;
            }
            // Interpolate in log s on the porosity (regula falsi), kept inside the bracket.
            let (a, b) = (lo.ln(), hi.ln());
            let (fa, fb) = (e_a - target, e_b - target);
            let t = if fb != fa { -fa / (fb - fa) } else { 0.5 };
            let mid = (a + t.clamp(0.1, 0.9) * (b - a)).exp();
            run(&[mid], &mut tried)?;
            let Some(e) = tried[tried.len() - 1].1 else {
                stop = format!("with a failed candidate inside the bracket (factor {mid:.4})");
                break;
            };
            if (e - target) * fa > 0.0 {
                (lo, e_a) = (mid, e);
            } else {
                (hi, e_b) = (mid, e);
            }
        }
    } else if stop.is_empty() && !within(&tried) {
        let range = tried.iter().filter_map(|(_, e)| *e);
        let (min, max) = range.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), e| {
            (a.min(e), b.max(e))
        });
        stop = if min <= max {
            let mut note = format!(
                "with the target outside the final porosities the candidates reached \
                 ({min:.4}–{max:.4}) after {MAX_BRACKET_STEPS} steps"
            );
            if let Some(f) = fails(true) {
                note += &format!("; factors ≤ {f:.4} fail");
            }
            if let Some(f) = fails(false) {
                note += &format!("; factors ≥ {f:.4} fail");
            }
            note
        } else {
            String::new()
        };
    }
    let Some((factor, porosity)) = tried
        .iter()
        .filter_map(|&(s, e)| e.map(|e| (s, e)))
        .min_by(|x, y| miss(x.1).total_cmp(&miss(y.1)))
    else {
        return Err(Error::Run(format!(
            "every candidate of the search failed (factors {})",
            tried
                .iter()
                .map(|(s, _)| format!("{s:.4}"))
                .collect::<Vec<_>>()
                .join(", ")
        )));
    };
    if miss(porosity) <= POROSITY_TOLERANCE {
        stop.clear();
    }
    Ok(Bracketed {
        factor,
        porosity,
        stop,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Runs `bracket_factor` on a model of the final porosity against the factor s
    /// (`None`: a failed candidate) and returns what it found and the factors it ran.
    fn search(target: f64, model: &dyn Fn(f64) -> Option<f64>) -> (Result<Bracketed>, Vec<f64>) {
        let mut ran = Vec::new();
        let found = bracket_factor(target, (0.5, 2.0), &mut |factors: &[f64]| {
            ran.extend_from_slice(factors);
            Ok(factors.iter().map(|&s| model(s)).collect())
        });
        (found, ran)
    }

    #[test]
    fn the_bracketing_search_meets_a_target_inside_and_outside_its_first_bracket() {
        // Stiffer is more porous, 0.05 per unit of ln s (the scale fit's slope, roughly).
        let rising = |s: f64| Some(0.2 + 0.05 * s.ln());
        for target in [0.19, 0.17, 0.25, 0.12] {
            let (found, ran) = search(target, &rising);
            let found = found.unwrap();
            assert!(
                (found.porosity - target).abs() <= POROSITY_TOLERANCE,
                "{found:?}"
            );
            assert_eq!(found.stop, "");
            assert_eq!(rising(found.factor), Some(found.porosity));
            assert!(
                ran.len() <= 2 + MAX_BRACKET_STEPS + MAX_BISECTIONS,
                "{ran:?}"
            );
        }
        // kp at fixed k1: stiffer is less porous; the search needs no sign.
        let falling = |s: f64| Some(0.2 - 0.04 * s.ln());
        let (found, _) = search(0.25, &falling);
        assert_eq!(found.unwrap().stop, "");
    }

    #[test]
    fn a_failed_soft_end_is_a_limit_the_search_moves_away_from() {
        // Below s = 0.62 the punch cannot reach the pressure (the reduced PH101 tablet at
        // 170 MPa); the target needs s = exp(-0.6) ≈ 0.55 there: out of reach.
        let cut = |s: f64| (s >= 0.62).then(|| 0.2 + 0.05 * s.ln());
        let (found, ran) = search(0.17, &cut);
        let found = found.unwrap();
        assert!(found.porosity - 0.17 > POROSITY_TOLERANCE, "{found:?}");
        assert!(found.stop.contains("≤ 0.6"), "{found:?}");
        // It comes back with the working factor nearest the failures, within 2%.
        assert!(
            (found.factor / 0.62 - 1.0).abs() < 0.02,
            "{found:?} after {ran:?}"
        );
        assert!(ran.len() <= 2 + MAX_BRACKET_STEPS, "{ran:?}");
        // A target the working factors do reach is met.
        let (found, _) = search(0.185, &cut);
        let found = found.unwrap();
        assert!(
            (found.porosity - 0.185).abs() <= POROSITY_TOLERANCE,
            "{found:?}"
        );
        // So is one behind a failed stiff end.
        let stiff = |s: f64| (s <= 1.5).then(|| 0.2 + 0.05 * s.ln());
        let (found, _) = search(0.215, &stiff);
        assert!((found.unwrap().porosity - 0.215).abs() <= POROSITY_TOLERANCE);
    }

    #[test]
    fn a_target_below_the_porosity_s_minimum_gives_the_nearest_candidate_and_says_so() {
        // The reduced tablets' ejected porosity is lowest at an intermediate pressure (the
        // spring-back grows with it): a minimum of 0.150 at s = 0.65.
        let valley = |s: f64| Some(0.15 + 0.1 * (s / 0.65).ln().powi(2));
        let (found, ran) = search(0.146, &valley);
        let found = found.unwrap();
        assert!(found.stop.contains("outside"), "{found:?}");
        assert!(found.porosity < 0.155, "{found:?} after {ran:?}");
        // Every candidate failed: an error that lists them.
        let (found, ran) = search(0.15, &|_| None);
        let e = found.unwrap_err().to_string();
        assert!(e.contains("every candidate"), "{e}");
        assert_eq!(ran.len(), 3, "{ran:?}");
    }
}
