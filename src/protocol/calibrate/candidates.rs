//! The candidates of a calibration: every one a whole compaction of the same packing, the
//! candidates of one search round run together ([`Calibrator::round`]).

use super::bracket::*;
use super::curve::*;
use super::joint::*;
use super::types::*;
use crate::config::{Config, Setup};
use crate::engine::state::Particles;
use crate::engine::Device;
use crate::error::{Error, Result};
use crate::io::profile::ProfileAxis;
use crate::protocol::compaction::{compact_batch, CompactionOutcome};

/// A candidate with its scaled loading curve.
type Simulated = (Candidate, Vec<(f64, f64)>);

/// A calibration run: the packing and the device it runs on.
pub struct Calibrator<'a> {
    pub config: &'a Config,
    pub packing: &'a Particles,
    pub device: &'a Device,
    pub candidates: Vec<Candidate>,
    /// Rounds run so far.
    pub rounds: usize,
}

impl<'a> Calibrator<'a> {
    /// Compacts the packing with each (k1, kp, peak pressure) — in parallel on the CPU —
    /// and records the candidates of `stage`, in order.
    pub fn round(
        &mut self,
        stage: &'static str,
        params: &[(f64, f64, f64)],
        measured: Option<&[(f64, f64)]>,
        axis: ProfileAxis,
    ) -> Result<Vec<Simulated>> {
        let round = self.rounds;
        // A candidate the config checks refuse (a stiffness so soft that the punch is no
        // longer quasi-static, or the target past what its stroke reaches) is a failed
        // candidate, a limit of the search, not the end of the calibration.
        let setups: Vec<Result<Setup>> = params
            .iter()
            .map(|&(k1, kp, pressure)| {
                let mut cfg = self.config.clone();
                cfg.compaction.target_pressure_mpa = pressure;
                with_stiffness(&cfg, k1, kp)
            })
            .collect();
        // The round runs as batches (SPEC §11): in parallel on the CPU engine, as one
        // batch of tablets in one engine on a GPU. A batch shares dt, so candidates stiff
        // enough to need their own step form their own batch.
        let mut outcomes: Vec<Option<Result<CompactionOutcome>>> =
            (0..setups.len()).map(|_| None).collect();
        let mut dts: Vec<u64> = setups
            .iter()
            .flatten()
            .map(|s| s.config.numerics.dt_s.to_bits())
            .collect();
        dts.sort_unstable();
        dts.dedup();
        for dt in dts {
            let members: Vec<usize> = (0..setups.len())
                .filter(|&i| {
                    setups[i]
                        .as_ref()
                        .is_ok_and(|s| s.config.numerics.dt_s.to_bits() == dt)
                })
                .collect();
            let batch: Vec<&Setup> = members
                .iter()
                .filter_map(|&i| setups[i].as_ref().ok())
                .collect();
            let packings = vec![self.packing.clone(); batch.len()];
            for (&i, out) in members
                .iter()
                .zip(compact_batch(&batch, packings, self.device)?)
            {
                outcomes[i] = Some(out);
            }
        }
        let results: Vec<Simulated> = params
            .iter()
            .zip(&setups)
            .zip(outcomes)
            .map(|((&(k1, kp, pressure), setup), out)| {
                let (dt_s, out) = match setup {
                    Ok(s) => (s.config.numerics.dt_s, out.expect("every candidate ran")),
                    Err(e) => (f64::NAN, Err(Error::Run(e.to_string()))),
                };
                let candidate = Candidate {
                    stage,
                    round,
                    k1_n_per_m: k1,
                    kp_n_per_m: kp,
                    target_pressure_mpa: pressure,
                    target_porosity: None,
                    rmse: f64::INFINITY,
                    final_porosity: f64::NAN,
                    peak_pressure_mpa: f64::NAN,
                    dt_s,
                    failed: None,
                };
                match out {
                    Ok(out) => {
                        let curve = scaled(&loading_curve(&out.series, axis));
                        let rmse = measured.map_or(f64::NAN, |m| scaled_rmse(m, &curve));
                        Ok((
                            Candidate {
                                rmse,
                                final_porosity: out.summary.after_ejection.porosity,
                                peak_pressure_mpa: out.summary.peak_pressure_mpa,
                                ..candidate
                            },
                            curve,
                        ))
                    }
                    Err(Error::Run(why)) => Ok((
                        Candidate {
                            failed: Some(why),
                            ..candidate
                        },
                        Vec::new(),
                    )),
                    Err(e) => Err(e),
                }
            })
            .collect::<Result<_>>()?;
        self.rounds += 1;
        self.candidates.extend(results.iter().map(|r| r.0.clone()));
        Ok(results)
    }

    /// Runs `trials` as one round and records each candidate with its trial's stage and
    /// target porosity.
    pub fn trials(
        &mut self,
        trials: &[Trial],
        measured: Option<&[(f64, f64)]>,
        axis: ProfileAxis,
    ) -> Result<Vec<Simulated>> {
        let params: Vec<_> = trials
            .iter()
            .map(|t| (t.k1_n_per_m, t.kp_n_per_m, t.pressure_mpa))
            .collect();
        let first = self.candidates.len();
        let stage = trials.first().map_or("", |t| t.stage);
        let mut out = self.round(stage, &params, measured, axis)?;
        for ((recorded, sim), t) in self.candidates[first..]
            .iter_mut()
            .zip(out.iter_mut())
            .zip(trials)
        {
            (recorded.stage, recorded.target_porosity) = (t.stage, t.target_porosity);
            (sim.0.stage, sim.0.target_porosity) = (t.stage, t.target_porosity);
        }
        Ok(out)
    }

    /// Bracketing search ([`bracket_factor`]) for the factor s with final porosity
    /// `target`, where a candidate is `make(s)`, starting from [lo, hi]. Candidates are
    /// scored against `measured` when given; the one nearest the target comes back with
    /// its scaled loading curve and, when it misses the tolerance, why the search stopped.
    #[allow(clippy::too_many_arguments)]
    pub fn bracket(
        &mut self,
        stage: &'static str,
        target: f64,
        pressure: f64,
        bracket: (f64, f64),
        make: &dyn Fn(f64) -> (f64, f64),
        measured: Option<&[(f64, f64)]>,
        axis: ProfileAxis,
    ) -> Result<(Simulated, String)> {
        let mut runs: Vec<(f64, Simulated)> = Vec::new();
        let found = bracket_factor(target, bracket, &mut |factors: &[f64]| {
            let trials: Vec<Trial> = factors
                .iter()
                .map(|&s| {
                    let (k1, kp) = make(s);
                    Trial {
                        stage,
                        k1_n_per_m: k1,
                        kp_n_per_m: kp,
                        pressure_mpa: pressure,
                        target_porosity: Some(target),
                    }
                })
                .collect();
            let out = self.trials(&trials, measured, axis)?;
            let porosities = out.iter().map(|(c, _)| usable_porosity(c)).collect();
            runs.extend(factors.iter().copied().zip(out));
            Ok(porosities)
        })?;
        let (_, sim) = runs
            .into_iter()
            .find(|(s, _)| s.to_bits() == found.factor.to_bits())
            .expect("the search returns a factor it ran");
        Ok((sim, found.stop))
    }
}

/// A candidate's final porosity, or `None` where it failed (it could not reach its
/// pressure) or left no measurable tablet.
pub(super) fn usable_porosity(c: &Candidate) -> Option<f64> {
    c.failed
        .is_none()
        .then_some(c.final_porosity)
        .filter(|e| e.is_finite())
}

/// The vertex of the least-squares parabola through `points` (x, y), when the parabola
/// opens upwards and its vertex lies within the points' x range.
pub fn least_squares_vertex(points: &[(f64, f64)]) -> Option<f64> {
    let n = points.len() as f64;
    if points.len() < 3 {
        return None;
    }
    // Centred and scaled abscissa u = (x − mean)/spread keeps the normal equations well
    // conditioned; y = c0 + c1·u + c2·u².
    let mean = points.iter().map(|p| p.0).sum::<f64>() / n;
    let spread = points
        .iter()
        .map(|p| (p.0 - mean).abs())
        .fold(0.0, f64::max);
    if spread.is_nan() || spread <= 0.0 {
        return None;
    }
    let mut a = [[0.0; 3]; 3];
    let mut b = [0.0; 3];
    for &(x, y) in points {
        let u = (x - mean) / spread;
        let basis = [1.0, u, u * u];
        for i in 0..3 {
            b[i] += basis[i] * y;
            for j in 0..3 {
                a[i][j] += basis[i] * basis[j];
            }
        }
    }
    let c = solve3(a, b)?;
    if c[2].is_nan() || c[2] <= 0.0 {
        return None;
    }
    let vertex = mean - spread * c[1] / (2.0 * c[2]);
    let (lo, hi) = points
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
            (lo.min(p.0), hi.max(p.0))
        });
    (lo..=hi).contains(&vertex).then_some(vertex)
}

/// Solves a 3×3 linear system by Gaussian elimination with partial pivoting; `None` when
/// it is singular.
fn solve3(mut a: [[f64; 3]; 3], mut b: [f64; 3]) -> Option<[f64; 3]> {
    let scale = a.iter().flatten().fold(0.0_f64, |m, v| m.max(v.abs()));
    for col in 0..3 {
        let pivot = (col..3).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        let size = a[pivot][col].abs();
        if size.is_nan() || size <= 1e-12 * scale {
            return None;
        }
        a.swap(col, pivot);
        b.swap(col, pivot);
        for row in col + 1..3 {
            let f = a[row][col] / a[col][col];
            let pivot_row = a[col];
            for (v, p) in a[row][col..].iter_mut().zip(&pivot_row[col..]) {
                *v -= f * p;
            }
            b[row] -= f * b[col];
        }
    }
    let mut x = [0.0; 3];
    for row in (0..3).rev() {
        let rest: f64 = (row + 1..3).map(|k| a[row][k] * x[k]).sum();
        x[row] = (b[row] - rest) / a[row][row];
    }
    Some(x)
}

/// The k1 at the vertex of the least-squares parabola (in ln k1) through the mean square
/// errors of every k1 candidate in `[lo, hi]`: the profile's RMSE is chaotic at the level
/// of the differences near its minimum (docs/calibration.md), so every candidate near the
/// minimum is used instead of the best three.
pub(super) fn k1_vertex(candidates: &[Candidate], (lo, hi): (f64, f64)) -> Option<f64> {
    let points: Vec<(f64, f64)> = candidates
        .iter()
        .filter(|c| c.stage.starts_with("k1") && c.rmse.is_finite())
        .filter(|c| (lo..=hi).contains(&c.k1_n_per_m))
        .map(|c| (c.k1_n_per_m.ln(), c.rmse * c.rmse))
        .collect();
    least_squares_vertex(&points).map(f64::exp)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_least_squares_parabola_finds_the_minimum_and_averages_noise() {
        // RMSE = |ln(k1/8000)| (MSE a parabola in ln k1 with its vertex at 8000) on 8
        // points 8% apart: the vertex is exact.
        let k1s: Vec<f64> = (0..8).map(|i| 6000.0 * 1.08f64.powi(i)).collect();
        let candidates = |noise: &dyn Fn(usize) -> f64| -> Vec<Candidate> {
            k1s.iter()
                .enumerate()
                .map(|(i, &k1)| Candidate {
                    stage: "k1_refine",
                    round: 1,
                    k1_n_per_m: k1,
                    kp_n_per_m: 14.0 * k1,
                    target_pressure_mpa: 100.0,
                    target_porosity: None,
                    rmse: (k1 / 8000.0).ln().abs() + noise(i),
                    final_porosity: 0.2,
                    peak_pressure_mpa: 100.0,
                    dt_s: 1e-7,
                    failed: None,
                })
                .collect()
        };
        let window = (k1s[0], k1s[7]);
        let exact = k1_vertex(&candidates(&|_| 0.0), window).unwrap();
        assert!((exact / 8000.0 - 1.0).abs() < 1e-9, "{exact}");
        // With an error of up to ±0.01 in each RMSE (200 draws of a fixed generator), the
        // parabola through all 8 is closer on average than the one through the best and
        // its two neighbours.
        let mut state = 12345u64;
        let mut uniform = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        let (mut all, mut three) = (0.0, 0.0);
        for _ in 0..200 {
            let noise: Vec<f64> = (0..8).map(|_| 0.01 * uniform()).collect();
            let c = candidates(&|i| noise[i]);
            all += (k1_vertex(&c, window).unwrap() / 8000.0 - 1.0).abs();
            let best = (0..8)
                .min_by(|&a, &b| c[a].rmse.total_cmp(&c[b].rmse))
                .unwrap();
            three += match best {
                1..=6 => {
                    (k1_vertex(&c, (k1s[best - 1], k1s[best + 1])).unwrap() / 8000.0 - 1.0).abs()
                }
                _ => 1.0,
            };
        }
        assert!(
            all < 0.8 * three,
            "mean error {} against {}",
            all / 200.0,
            three / 200.0
        );
        // Candidates outside the window do not count; a minimum at the window's edge and a
        // parabola opening downwards give no vertex, nor do fewer than 3 points.
        assert!(k1_vertex(&candidates(&|_| 0.0), (k1s[5], k1s[7])).is_none());
        let down: Vec<(f64, f64)> = (0..5)
            .map(|i| (i as f64, -(i as f64 - 2.0).powi(2)))
            .collect();
        assert!(least_squares_vertex(&down).is_none());
        let up: Vec<(f64, f64)> = down.iter().map(|&(x, y)| (x, -y)).collect();
        assert_eq!(least_squares_vertex(&up), Some(2.0));
        assert!(least_squares_vertex(&up[..2]).is_none());
    }
}
