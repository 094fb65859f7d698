//! Calibration of the two unknown Luding stiffnesses (SPEC §8): k1 from the shape of the
//! scaled loading curve of a measured compaction profile, then kp from the final porosity;
//! or, without a measured profile, the final porosity at given peak pressures
//! (`--target PRESSURE:POROSITY`).
//!
//! Every candidate is a whole compaction (packing, loading to the target, unloading,
//! ejection) of the *same* packing — generated once from the seed — so candidates differ by
//! their parameters only. The candidates of one search round run together: in parallel on
//! the CPU engine, one after the other on a GPU (batched GPU execution, several tablets in
//! one engine, is not there yet).
//!
//! What is fitted is the `[contact]` k1 and kp, which every material without its own
//! override uses.

use rayon::prelude::*;
use serde::Serialize;

use crate::config::{Config, Setup};
use crate::engine::state::Particles;
use crate::engine::Device;
use crate::error::{Error, Result};
use crate::io::profile::{MeasuredProfile, ProfileAxis};
use crate::io::series::Series;
use crate::physics::timestep::{check_time_step, StepCheck};
use crate::protocol::compaction::{compact, CompactionOutcome};

/// The k1 search range of SPEC §8 (N/m).
pub const K1_RANGE_N_PER_M: (f64, f64) = (500.0, 20_000.0);
/// k1 values of the first, logarithmic grid.
pub const K1_GRID: usize = 8;
/// k1 values of the refinement between the best grid point's neighbours.
pub const K1_REFINE: usize = 5;
/// The kp search stops when the final porosity is within this of the target.
pub const POROSITY_TOLERANCE: f64 = 0.002;
/// Time step of a candidate too stiff for the config's dt, as a fraction of its critical
/// step (the recommended bound of SPEC §5).
pub const STIFF_DT_OVER_TC: f64 = 0.2;
/// kp/k1 at least (the Luding law needs kp > k1).
pub const KP_OVER_K1_MIN: f64 = 1.05;
/// Bisection steps of a bracketing search at most.
pub const MAX_BISECTIONS: usize = 12;

/// One simulated candidate.
#[derive(Debug, Clone, Serialize)]
pub struct Candidate {
    /// Which search made it: `k1_grid`, `k1_refine`, `k1_vertex`, `kp`, `scale`.
    pub stage: &'static str,
    pub k1_n_per_m: f64,
    pub kp_n_per_m: f64,
    /// RMSE of the scaled loading curves (NaN without a measured profile).
    pub rmse: f64,
    /// Porosity after ejection (the tablet's final porosity) and the peak pressure.
    pub final_porosity: f64,
    pub peak_pressure_mpa: f64,
    /// Its time step (the config's unless too stiff for it).
    pub dt_s: f64,
    /// Why a candidate has no result (a compaction that could not reach its target): it
    /// counts as infinitely bad.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub failed: Option<String>,
}

/// What a calibration fits without a measured profile, with one target.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum OneTargetFit {
    /// A common factor of k1 and kp (their ratio kept).
    Scale,
    /// kp at the config's k1.
    Kp,
}

/// A final porosity to reach at a peak pressure.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Target {
    pub pressure_mpa: f64,
    pub porosity: f64,
}

impl std::str::FromStr for Target {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Target, String> {
        let bad = || format!("{s:?}: expected PRESSURE_MPA:POROSITY, e.g. 170:0.146");
        let (p, e) = s.split_once(':').ok_or_else(bad)?;
        let (p, e): (f64, f64) = (
            p.trim().parse().map_err(|_| bad())?,
            e.trim().parse().map_err(|_| bad())?,
        );
        if !(p.is_finite() && p > 0.0) {
            return Err(format!("{s:?}: the pressure must be positive (MPa)"));
        }
        if !(0.0..1.0).contains(&e) {
            return Err(format!("{s:?}: the porosity must be a fraction in [0, 1)"));
        }
        Ok(Target {
            pressure_mpa: p,
            porosity: e,
        })
    }
}

/// What to calibrate against.
#[derive(Debug, Clone)]
pub enum Goal {
    /// k1 from the profile's scaled loading curve, then kp to `final_porosity` (default:
    /// the profile's last porosity).
    Profile {
        profile: MeasuredProfile,
        final_porosity: f64,
    },
    /// Final porosities at peak pressures.
    Targets {
        targets: Vec<Target>,
        one: OneTargetFit,
    },
}

/// The result of a calibration.
#[derive(Debug, Clone, Serialize)]
pub struct Calibration {
    pub candidates: Vec<Candidate>,
    pub k1_n_per_m: f64,
    pub kp_n_per_m: f64,
    /// The chosen candidate's RMSE (profile) and final porosity.
    pub rmse: f64,
    pub final_porosity: f64,
    pub target_porosity: f64,
    /// Scaled loading curves of the measurement and of the chosen candidate.
    #[serde(skip)]
    pub measured_scaled: Vec<(f64, f64)>,
    #[serde(skip)]
    pub simulated_scaled: Vec<(f64, f64)>,
    pub backend: &'static str,
}

/// The config with `[contact]` k1 and kp set, validated. Refuses materials that override
/// either (the calibration fits the shared values).
pub fn with_stiffness(config: &Config, k1: f64, kp: f64) -> Result<Setup> {
    if let Some(m) = config.materials.iter().find(|m| {
        m.contact
            .as_ref()
            .is_some_and(|c| c.k1_n_per_m.is_some() || c.kp_n_per_m.is_some())
    }) {
        return Err(Error::invalid(
            format!("materials.{}.contact", m.name),
            "k1_n_per_m/kp_n_per_m set",
            "calibration fits [contact] k1_n_per_m and kp_n_per_m: remove the per-material values",
        ));
    }
    let mut c = config.clone();
    // Candidates are compactions only.
    c.swelling.enabled = false;
    c.contact.k1_n_per_m = k1;
    c.contact.kp_n_per_m = kp;
    // A stiffer candidate needs a shorter step: the config's dt where stable, else
    // STIFF_DT_OVER_TC of the candidate's critical step (recorded with the candidate).
    let dt = c.numerics.dt_s;
    c.numerics.dt_s = f64::MIN_POSITIVE;
    let tc = c.validate()?.tc_s;
    c.numerics.dt_s = match check_time_step(dt, tc) {
        StepCheck::Refuse { .. } => STIFF_DT_OVER_TC * tc,
        _ => dt,
    };
    c.validate()
}

/// The loading part of a compaction series as (abscissa, porosity): from the first contact
/// of the upper punch to the turn, the abscissa time or the punch's travel since contact.
pub fn loading_curve(series: &Series, axis: ProfileAxis) -> Vec<(f64, f64)> {
    let col = |name: &str| {
        crate::protocol::compaction::COLUMNS
            .iter()
            .position(|&c| c == name)
            .expect("a compaction column")
    };
    let (t, phase, z, eps, contacts) = (
        col("t_s"),
        col("phase"),
        col("upper_punch_z_m"),
        col("porosity"),
        col("upper_punch_contacts"),
    );
    let rows: Vec<&Vec<f64>> = series
        .rows
        .iter()
        .take_while(|r| r[phase] == 0.0)
        .skip_while(|r| r[contacts] == 0.0)
        .collect();
    let Some(first) = rows.first() else {
        return Vec::new();
    };
    let (t0, z0) = (first[t], first[z]);
    rows.iter()
        .map(|r| {
            let x = match axis {
                ProfileAxis::Time => r[t] - t0,
                ProfileAxis::Displacement => z0 - r[z],
            };
            (x, r[eps])
        })
        .collect()
}

/// A curve with abscissa and ordinate each scaled to [0, 1] by its own minimum and maximum
/// (SPEC §8: removes the initial-packing offset; the abscissa too, since a reduced run's
/// punch is faster than the press's).
pub fn scaled(curve: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let range = |v: &mut dyn Iterator<Item = f64>| {
        v.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| {
            (lo.min(x), hi.max(x))
        })
    };
    let (x0, x1) = range(&mut curve.iter().map(|p| p.0));
    let (y0, y1) = range(&mut curve.iter().map(|p| p.1));
    let s = |v: f64, lo: f64, hi: f64| if hi > lo { (v - lo) / (hi - lo) } else { 0.0 };
    curve
        .iter()
        .map(|&(x, y)| (s(x, x0, x1), s(y, y0, y1)))
        .collect()
}

/// Linear interpolation of a curve with increasing abscissa at `x` (clamped to its ends).
fn interpolate(curve: &[(f64, f64)], x: f64) -> f64 {
    match curve.iter().position(|p| p.0 >= x) {
        None => curve.last().map_or(f64::NAN, |p| p.1),
        Some(0) => curve[0].1,
        Some(k) => {
            let ((xa, ya), (xb, yb)) = (curve[k - 1], curve[k]);
            if xb > xa {
                ya + (yb - ya) * (x - xa) / (xb - xa)
            } else {
                yb
            }
        }
    }
}

/// RMSE between two scaled curves, at the measured abscissae.
pub fn scaled_rmse(measured: &[(f64, f64)], simulated: &[(f64, f64)]) -> f64 {
    if measured.is_empty() || simulated.len() < 2 {
        return f64::NAN;
    }
    let sum: f64 = measured
        .iter()
        .map(|&(x, y)| (interpolate(simulated, x) - y).powi(2))
        .sum();
    (sum / measured.len() as f64).sqrt()
}

/// A candidate with its scaled loading curve.
type Simulated = (Candidate, Vec<(f64, f64)>);

/// A calibration run: the packing and the device it runs on.
pub struct Calibrator<'a> {
    pub config: &'a Config,
    pub packing: &'a Particles,
    pub device: &'a Device,
    pub candidates: Vec<Candidate>,
}

impl<'a> Calibrator<'a> {
    /// Compacts the packing with each (k1, kp, peak pressure) — in parallel on the CPU —
    /// and records the candidates of `stage`.
    fn round(
        &mut self,
        stage: &'static str,
        params: &[(f64, f64, f64)],
        measured: Option<&[(f64, f64)]>,
        axis: ProfileAxis,
    ) -> Result<Vec<Simulated>> {
        let one = |&(k1, kp, pressure): &(f64, f64, f64)| -> Result<Simulated> {
            let mut cfg = self.config.clone();
            cfg.compaction.target_pressure_mpa = pressure;
            let setup = with_stiffness(&cfg, k1, kp)?;
            let out: CompactionOutcome =
                match compact(&setup, self.packing.clone(), self.device, false) {
                    Ok(out) => out,
                    Err(Error::Run(why)) => {
                        return Ok((
                            Candidate {
                                stage,
                                k1_n_per_m: k1,
                                kp_n_per_m: kp,
                                rmse: f64::INFINITY,
                                final_porosity: f64::NAN,
                                peak_pressure_mpa: f64::NAN,
                                dt_s: setup.config.numerics.dt_s,
                                failed: Some(why),
                            },
                            Vec::new(),
                        ))
                    }
                    Err(e) => return Err(e),
                };
            let curve = scaled(&loading_curve(&out.series, axis));
            let rmse = measured.map_or(f64::NAN, |m| scaled_rmse(m, &curve));
            Ok((
                Candidate {
                    stage,
                    k1_n_per_m: k1,
                    kp_n_per_m: kp,
                    rmse,
                    final_porosity: out.summary.after_ejection.porosity,
                    peak_pressure_mpa: out.summary.peak_pressure_mpa,
                    dt_s: setup.config.numerics.dt_s,
                    failed: None,
                },
                curve,
            ))
        };
        let results: Vec<Result<_>> = match self.device {
            Device::Cpu => params.par_iter().map(one).collect(),
            Device::Gpu(_) => params.iter().map(one).collect(),
        };
        let results: Vec<_> = results.into_iter().collect::<Result<_>>()?;
        self.candidates.extend(results.iter().map(|r| r.0.clone()));
        Ok(results)
    }

    /// Bracketing search on log(s) for the factor s with final porosity `target`, where a
    /// candidate is `make(s)`; `s` starts from the bracket [lo, hi], widened ×4 while the
    /// target lies outside it. Candidates are scored against `measured` when given; the
    /// best comes back with its scaled loading curve.
    #[allow(clippy::too_many_arguments)]
    fn bracket(
        &mut self,
        stage: &'static str,
        target: f64,
        pressure: f64,
        (mut lo, mut hi): (f64, f64),
        make: &dyn Fn(f64) -> (f64, f64),
        measured: Option<&[(f64, f64)]>,
        axis: ProfileAxis,
    ) -> Result<Simulated> {
        let param = |s: f64| {
            let (k1, kp) = make(s);
            (k1, kp, pressure)
        };
        let eval = |me: &mut Self, s: f64| -> Result<Simulated> {
            Ok(me.round(stage, &[param(s)], measured, axis)?.remove(0))
        };
        let mut both = self.round(stage, &[param(lo), param(hi)], measured, axis)?;
        let (mut c_hi, mut c_lo) = (both.pop().expect("two"), both.pop().expect("two"));
        // Stiffer contacts leave a more porous tablet; the search needs the sign only.
        let sign = (c_hi.0.final_porosity - c_lo.0.final_porosity).signum();
        let side = |c: &Simulated| (c.0.final_porosity - target) * sign;
        let miss = |c: &Simulated| (c.0.final_porosity - target).abs();
        for _ in 0..4 {
            if side(&c_lo) <= 0.0 && side(&c_hi) >= 0.0 {
                break;
            }
            if side(&c_lo) > 0.0 {
                lo /= 4.0;
                c_lo = eval(self, lo)?;
            } else {
                hi *= 4.0;
                c_hi = eval(self, hi)?;
            }
        }
        if !(side(&c_lo) <= 0.0 && side(&c_hi) >= 0.0) {
            let (l, h) = (&c_lo.0, &c_hi.0);
            return Err(Error::Run(format!(
                "no stiffness between the candidates reaches porosity {target}: final porosity \
                 {:.4} at k1 = {:.0}, kp = {:.0} and {:.4} at k1 = {:.0}, kp = {:.0}",
                l.final_porosity,
                l.k1_n_per_m,
                l.kp_n_per_m,
                h.final_porosity,
                h.k1_n_per_m,
                h.kp_n_per_m
            )));
        }
        let mut best = if miss(&c_lo) < miss(&c_hi) {
            c_lo.clone()
        } else {
            c_hi.clone()
        };
        for _ in 0..MAX_BISECTIONS {
            if miss(&best) <= POROSITY_TOLERANCE {
                break;
            }
            // Interpolate in log s on the porosity (regula falsi), kept inside the bracket.
            let (a, b) = (lo.ln(), hi.ln());
            let (fa, fb) = (
                c_lo.0.final_porosity - target,
                c_hi.0.final_porosity - target,
            );
            let t = if fb != fa { -fa / (fb - fa) } else { 0.5 };
            let mid = (a + t.clamp(0.1, 0.9) * (b - a)).exp();
            let c = eval(self, mid)?;
            if side(&c) < 0.0 {
                lo = mid;
                c_lo = c.clone();
            } else {
                hi = mid;
                c_hi = c.clone();
            }
            if miss(&c) < miss(&best) {
                best = c;
            }
        }
        Ok(best)
    }
}

/// The minimum in log k1 of the parabola through the mean square errors of the best of the
/// `refine` candidates and its two neighbours, when it has neighbours on both sides and the
/// parabola opens upwards.
fn parabola_vertex(candidates: &[Candidate], refine: &[f64]) -> Option<f64> {
    let mse = |k1: f64| {
        candidates
            .iter()
            .find(|c| c.k1_n_per_m == k1)
            .map(|c| c.rmse * c.rmse)
            .filter(|m| m.is_finite())
    };
    let best = (0..refine.len()).min_by(|&a, &b| {
        let (x, y) = (mse(refine[a]), mse(refine[b]));
        x.unwrap_or(f64::INFINITY)
            .total_cmp(&y.unwrap_or(f64::INFINITY))
    })?;
    if best == 0 || best + 1 >= refine.len() {
        return None;
    }
    let (f0, f1, f2) = (
        mse(refine[best - 1])?,
        mse(refine[best])?,
        mse(refine[best + 1])?,
    );
    let curvature = f0 - 2.0 * f1 + f2;
    if curvature <= 0.0 {
        return None;
    }
    // Equal spacing h in log k1: the vertex is h·(f0 − f2)/(2·curvature) from the middle.
    let h = (refine[best + 1] / refine[best]).ln();
    let offset = (h * (f0 - f2) / (2.0 * curvature)).clamp(-h, h);
    Some(refine[best] * offset.exp())
}

/// Refuses goals the calibration cannot pursue (before any packing is made).
pub fn check_goal(goal: &Goal) -> Result<()> {
    match goal {
        Goal::Targets { targets, .. } if targets.is_empty() => {
            Err(Error::invalid("--target", "none", "give at least one"))
        }
        Goal::Targets { targets, .. } if targets.len() > 1 => Err(Error::invalid(
            "--target",
            targets.len(),
            "one target for now: fitting both k1 and kp to several targets is not \
             implemented yet",
        )),
        _ => Ok(()),
    }
}

/// Runs a calibration of `config` on `packing` (generated once by the caller).
pub fn calibrate(
    config: &Config,
    packing: &Particles,
    device: &Device,
    goal: &Goal,
) -> Result<Calibration> {
    let mut cal = Calibrator {
        config,
        packing,
        device,
        candidates: Vec::new(),
    };
    let pressure = config.compaction.target_pressure_mpa;
    let (k1_0, kp_0) = (config.contact.k1_n_per_m, config.contact.kp_n_per_m);
    match goal {
        Goal::Profile {
            profile,
            final_porosity,
        } => {
            let measured = scaled(
                &profile
                    .x
                    .iter()
                    .zip(&profile.porosity)
                    .map(|(&x, &e)| (x, e))
                    .collect::<Vec<_>>(),
            );
            let ratio = kp_0 / k1_0;
            let (lo, hi) = K1_RANGE_N_PER_M;
            let grid: Vec<f64> = (0..K1_GRID)
                .map(|i| lo * (hi / lo).powf(i as f64 / (K1_GRID - 1) as f64))
                .collect();
            let params: Vec<_> = grid.iter().map(|&k1| (k1, ratio * k1, pressure)).collect();
            let first = cal.round("k1_grid", &params, Some(&measured), profile.axis)?;
            let best = (0..first.len())
                .min_by(|&a, &b| first[a].0.rmse.total_cmp(&first[b].0.rmse))
                .expect("a grid");
            let (a, b) = (
                grid[best.saturating_sub(1)],
                grid[(best + 1).min(grid.len() - 1)],
            );
            let refine: Vec<f64> = (1..=K1_REFINE)
                .map(|i| a * (b / a).powf(i as f64 / (K1_REFINE + 1) as f64))
                .collect();
            let params: Vec<_> = refine
                .iter()
                .map(|&k1| (k1, ratio * k1, pressure))
                .collect();
            cal.round("k1_refine", &params, Some(&measured), profile.axis)?;
            // The vertex of the parabola through the mean square errors of the best refined
            // k1 and its neighbours (in log k1): the MSE is smooth near its minimum where the
            // RMSE has a kink, and the grid's spacing (~19%) would otherwise bound the
            // accuracy of k1.
            if let Some(k1) = parabola_vertex(&cal.candidates, &refine) {
                cal.round(
                    "k1_vertex",
                    &[(k1, ratio * k1, pressure)],
                    Some(&measured),
                    profile.axis,
                )?;
            }
            let chosen = cal
                .candidates
                .iter()
                .min_by(|x, y| x.rmse.total_cmp(&y.rmse))
                .expect("candidates")
                .clone();
            let k1 = chosen.k1_n_per_m;
            // kp at that k1, bracketing the target final porosity (kp > k1 always).
            let (fit, curve) = cal.bracket(
                "kp",
                *final_porosity,
                pressure,
                ((ratio * 0.5).max(1.5), ratio * 2.0),
                &|s| (k1, s.max(KP_OVER_K1_MIN) * k1),
                Some(&measured),
                profile.axis,
            )?;
            Ok(Calibration {
                k1_n_per_m: k1,
                kp_n_per_m: fit.kp_n_per_m,
                rmse: fit.rmse,
                final_porosity: fit.final_porosity,
                target_porosity: *final_porosity,
                measured_scaled: measured,
                simulated_scaled: curve,
                candidates: cal.candidates,
                backend: device.kind(),
            })
        }
        Goal::Targets { targets, one } => {
            check_goal(goal)?;
            let first = targets[0];
            let (fit, _) = match one {
                OneTargetFit::Scale => cal.bracket(
                    "scale",
                    first.porosity,
                    first.pressure_mpa,
                    (0.5, 2.0),
                    &|s| (s * k1_0, s * kp_0),
                    None,
                    ProfileAxis::Time,
                )?,
                OneTargetFit::Kp => cal.bracket(
                    "kp",
                    first.porosity,
                    first.pressure_mpa,
                    (((kp_0 / k1_0) * 0.5).max(1.5), (kp_0 / k1_0) * 2.0),
                    &|s| (k1_0, s.max(KP_OVER_K1_MIN) * k1_0),
                    None,
                    ProfileAxis::Time,
                )?,
            };
            Ok(Calibration {
                k1_n_per_m: fit.k1_n_per_m,
                kp_n_per_m: fit.kp_n_per_m,
                rmse: f64::NAN,
                final_porosity: fit.final_porosity,
                target_porosity: first.porosity,
                measured_scaled: Vec::new(),
                simulated_scaled: Vec::new(),
                candidates: cal.candidates,
                backend: device.kind(),
            })
        }
    }
}

/// Options of `tabletdem calibrate`.
#[derive(Debug, Clone)]
pub struct CalibrateOptions {
    pub output: std::path::PathBuf,
    pub force: bool,
    pub progress: bool,
    pub backend: crate::engine::Backend,
}

/// Calibrates `setup`'s config against `goal` and writes `candidates.csv`,
/// `calibration.json`, `calibrated.toml` (the config with the fitted values) and the plots
/// into `opts.output`. The packing is generated once, from the config's seed.
pub fn run_calibration(setup: &Setup, goal: &Goal, opts: &CalibrateOptions) -> Result<Calibration> {
    use crate::io::svg::Plot;
    use crate::io::{check_output_dir, prepare_output_dir, write_atomic, write_json};
    check_goal(goal)?;
    check_output_dir(&opts.output, opts.force)?;
    let device = Device::open(opts.backend)?;
    if opts.progress {
        eprintln!("engine: {}", device.describe());
    }
    let (packing, _) = crate::protocol::packing::generate_packing(setup, &device, opts.progress)?;
    let cal = calibrate(&setup.config, &packing, &device, goal)?;
    prepare_output_dir(&opts.output, opts.force)?;
    let mut series = Series::new(&[
        "k1_n_per_m",
        "kp_n_per_m",
        "rmse",
        "final_porosity",
        "peak_pressure_mpa",
        "dt_s",
    ]);
    for c in &cal.candidates {
        series.push(vec![
            c.k1_n_per_m,
            c.kp_n_per_m,
            c.rmse,
            c.final_porosity,
            c.peak_pressure_mpa,
            c.dt_s,
        ]);
    }
    let stages: Vec<String> = cal
        .candidates
        .iter()
        .enumerate()
        .map(|(i, c)| match &c.failed {
            Some(why) => format!("candidate {i}: {} — failed: {why}", c.stage),
            None => format!("candidate {i}: {}", c.stage),
        })
        .collect();
    let mut header = vec![format!(
        "tabletdem {} calibration of {:?}: chosen k1 = {} N/m, kp = {} N/m",
        env!("CARGO_PKG_VERSION"),
        setup.config.name,
        cal.k1_n_per_m,
        cal.kp_n_per_m
    )];
    header.extend(stages);
    series.write(&opts.output.join("candidates.csv"), &header)?;
    write_json(&opts.output.join("calibration.json"), &cal)?;
    let mut fitted = setup.config.clone();
    fitted.contact.k1_n_per_m = cal.k1_n_per_m;
    fitted.contact.kp_n_per_m = cal.kp_n_per_m;
    let toml = toml::to_string(&fitted).map_err(|e| Error::Run(e.to_string()))?;
    write_atomic(&opts.output.join("calibrated.toml"), toml.as_bytes())?;
    if !cal.measured_scaled.is_empty() {
        Plot::new(
            "Scaled loading curves: measured and calibrated",
            "scaled abscissa (–)",
            "scaled porosity (–)",
        )
        .line_with_markers("measured", cal.measured_scaled.clone())
        .line(
            format!(
                "simulated, k1 = {:.0} N/m, kp = {:.0} N/m",
                cal.k1_n_per_m, cal.kp_n_per_m
            ),
            cal.simulated_scaled.clone(),
        )
        .write(&opts.output.join("profile_fit.svg"))?;
        let mut k1_points: Vec<(f64, f64)> = cal
            .candidates
            .iter()
            .filter(|c| c.rmse.is_finite() && c.stage.starts_with("k1"))
            .map(|c| (c.k1_n_per_m, c.rmse))
            .collect();
        k1_points.sort_by(|a, b| a.0.total_cmp(&b.0));
        Plot::new(
            "RMSE of the scaled loading curve against k1",
            "k1 (N/m)",
            "RMSE (–)",
        )
        .line_with_markers("candidates", k1_points)
        .write(&opts.output.join("rmse_vs_k1.svg"))?;
    }
    let porosity_points: Vec<(f64, f64)> = cal
        .candidates
        .iter()
        .filter(|c| !c.stage.starts_with("k1"))
        .map(|c| (c.kp_n_per_m, c.final_porosity))
        .collect();
    if !porosity_points.is_empty() {
        Plot::new(
            "Final porosity of the candidates",
            "kp (N/m)",
            "porosity after ejection (–)",
        )
        .scatter("candidates", porosity_points)
        .line(
            "target",
            [
                (cal.kp_n_per_m * 0.5, cal.target_porosity),
                (cal.kp_n_per_m * 2.0, cal.target_porosity),
            ],
        )
        .write(&opts.output.join("final_porosity.svg"))?;
    }
    Ok(cal)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::compaction::COLUMNS;

    #[test]
    fn scaling_removes_offsets_and_the_rmse_compares_shapes() {
        // The same curve with another offset, amplitude and duration scales to itself.
        let a: Vec<(f64, f64)> = (0..=20)
            .map(|i| (i as f64, 0.5 - 0.02 * i as f64))
            .collect();
        let b: Vec<(f64, f64)> = (0..=40)
            .map(|i| (0.1 * i as f64, 0.9 - 0.03 * i as f64))
            .collect();
        let (sa, sb) = (scaled(&a), scaled(&b));
        assert_eq!(sa.first(), Some(&(0.0, 1.0)));
        assert_eq!(sa.last(), Some(&(1.0, 0.0)));
        assert!(scaled_rmse(&sa, &sb) < 1e-12);
        // A curve bent the other way differs by a known amount: y = x² against y = x on
        // [0, 1] at 11 points: RMSE of x − x².
        let line: Vec<(f64, f64)> = (0..=10)
            .map(|i| (i as f64 / 10.0, i as f64 / 10.0))
            .collect();
        let bent: Vec<(f64, f64)> = (0..=100)
            .map(|i| (i as f64 / 100.0, (i as f64 / 100.0).powi(2)))
            .collect();
        let want = ((0..=10)
            .map(|i| {
                let x = i as f64 / 10.0;
                (x - x * x).powi(2)
            })
            .sum::<f64>()
            / 11.0)
            .sqrt();
        assert!((scaled_rmse(&line, &bent) - want).abs() < 1e-12);
        assert!(scaled_rmse(&[], &bent).is_nan());
    }

    #[test]
    fn the_loading_curve_starts_at_the_first_punch_contact_and_ends_at_the_turn() {
        let mut s = Series::new(&COLUMNS);
        let col = |n: &str| COLUMNS.iter().position(|&c| c == n).unwrap();
        for k in 0..10 {
            let mut row = vec![0.0; COLUMNS.len()];
            row[col("t_s")] = k as f64 * 1e-4;
            row[col("phase")] = if k < 7 { 0.0 } else { 1.0 };
            row[col("upper_punch_z_m")] = 1e-3 - k as f64 * 1e-5;
            row[col("porosity")] = 0.5 - 0.01 * k as f64;
            row[col("upper_punch_contacts")] = if k >= 2 { 5.0 } else { 0.0 };
            s.push(row);
        }
        let t = loading_curve(&s, ProfileAxis::Time);
        assert_eq!(t.len(), 5);
        assert_eq!(t[0], (0.0, 0.48));
        assert!((t[4].0 - 4e-4).abs() < 1e-15 && (t[4].1 - 0.44).abs() < 1e-15);
        let d = loading_curve(&s, ProfileAxis::Displacement);
        assert!((d[4].0 - 4e-5).abs() < 1e-15);
    }

    #[test]
    fn the_parabola_through_three_errors_finds_the_minimum_between_grid_points() {
        // MSE = (ln k1 − ln 8000)² sampled on a 19% grid: the vertex is 8000 exactly.
        let refine: Vec<f64> = (0..5).map(|i| 4906.0 * 1.19f64.powi(i)).collect();
        let candidates: Vec<Candidate> = refine
            .iter()
            .map(|&k1| Candidate {
                stage: "k1_refine",
                k1_n_per_m: k1,
                kp_n_per_m: 14.0 * k1,
                rmse: (k1 / 8000.0).ln().abs(),
                final_porosity: 0.2,
                peak_pressure_mpa: 100.0,
                dt_s: 1e-7,
                failed: None,
            })
            .collect();
        let k1 = parabola_vertex(&candidates, &refine).unwrap();
        assert!((k1 - 8000.0).abs() < 1e-6, "{k1}");
        // The best at the end of the refinement has no neighbour on one side.
        let mut edge = candidates.clone();
        edge[4].rmse = 0.0;
        assert!(parabola_vertex(&edge, &refine).is_none());
    }

    #[test]
    fn targets_parse_and_bad_ones_say_why() {
        let t: Target = "170:0.146".parse().unwrap();
        assert_eq!((t.pressure_mpa, t.porosity), (170.0, 0.146));
        for (bad, why) in [
            ("170", "expected PRESSURE_MPA:POROSITY"),
            ("x:0.1", "expected"),
            ("-5:0.1", "pressure must be positive"),
            ("170:1.5", "porosity must be a fraction"),
        ] {
            let e = bad.parse::<Target>().unwrap_err();
            assert!(e.contains(why), "{bad}: {e}");
        }
    }

    #[test]
    fn stiff_candidates_get_a_stable_step_and_overrides_are_refused() {
        let mut cfg = Config::quickstart();
        cfg.numerics.dt_s = 1e-6;
        cfg.numerics.mass_scaling = 1e4;
        let soft = with_stiffness(&cfg, 500.0, 7_000.0).unwrap();
        assert_eq!(soft.config.numerics.dt_s, 1e-6);
        let stiff = with_stiffness(&cfg, 1e6, 1.4e7).unwrap();
        let dt = stiff.config.numerics.dt_s;
        assert!(dt < 1e-6 && (dt - STIFF_DT_OVER_TC * stiff.tc_s).abs() < 1e-18);
        assert!(!stiff.config.swelling.enabled, "candidates do not swell");
        let mut over = cfg.clone();
        over.materials.push(crate::config::MaterialSpec {
            name: "PH101".into(),
            preset: None,
            d10_um: None,
            d50_um: None,
            d90_um: None,
            density_kg_per_m3: None,
            q_max: None,
            diffusion_um2_per_s: None,
            friction_angle_rad: None,
            contact: Some(crate::config::ContactOverride {
                k1_n_per_m: Some(9000.0),
                kp_n_per_m: None,
                kc_over_k1: None,
                phi_f: None,
                ks_over_k1: None,
                damping_ratio: None,
                g0_ns_per_m: None,
            }),
        });
        let e = with_stiffness(&over, 8000.0, 110_000.0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("materials.PH101.contact"), "{e}");
    }
}
