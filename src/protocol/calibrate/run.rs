//! A whole calibration: the searches in order on one packing, then its outputs.

use super::candidates::*;
use super::curve::*;
use super::joint::*;
use super::types::*;
use crate::config::{Config, Setup};
use crate::engine::state::Particles;
use crate::engine::Device;
use crate::error::{Error, Result};
use crate::io::profile::ProfileAxis;
use crate::io::series::Series;

/// Runs a calibration of `config` on `packing` (generated once by the caller).
pub fn calibrate(
    config: &Config,
    packing: &Particles,
    device: &Device,
    goal: &Goal,
) -> Result<Calibration> {
    check_goal(goal)?;
    let mut cal = Calibrator {
        config,
        packing,
        device,
        candidates: Vec::new(),
        rounds: 0,
    };
    let pressure = config.compaction.target_pressure_mpa;
    let (k1_0, kp_0) = (config.contact.k1_n_per_m, config.contact.kp_n_per_m);
    let bracket_note = |miss: f64, stop: &str| {
        if miss.abs() <= POROSITY_TOLERANCE {
            format!("final porosity within {POROSITY_TOLERANCE} of the target")
        } else {
            format!(
                "NOT converged: final porosity {miss:+.4} off the target (tolerance \
                 {POROSITY_TOLERANCE}) {stop}"
            )
        }
    };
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
            // k1 is the vertex of the least-squares parabola through every candidate
            // between the best grid point's neighbours (the grid's spacing, ~19%, would
            // otherwise bound its accuracy), run once more for its RMSE; the least RMSE
            // where the errors have no such minimum.
            let vertex = k1_vertex(&cal.candidates, (a, b));
            let fitted = match vertex {
                Some(k1) => cal
                    .round(
                        "k1_fit",
                        &[(k1, ratio * k1, pressure)],
                        Some(&measured),
                        profile.axis,
                    )?
                    .remove(0)
                    .0
                    .failed
                    .is_none()
                    .then_some(k1),
                None => None,
            };
            let k1 = fitted.unwrap_or_else(|| {
                cal.candidates
                    .iter()
                    .min_by(|x, y| x.rmse.total_cmp(&y.rmse))
                    .expect("candidates")
                    .k1_n_per_m
            });
            // kp at that k1, bracketing the target final porosity (kp > k1 always).
            let ((fit, curve), stop) = cal.bracket(
                "kp",
                *final_porosity,
                pressure,
                ((ratio * 0.5).max(1.5), ratio * 2.0),
                &|s| (k1, s.max(KP_OVER_K1_MIN) * k1),
                Some(&measured),
                profile.axis,
            )?;
            let miss = fit.final_porosity - final_porosity;
            let how = if fitted.is_some() {
                "k1 from the least-squares parabola of the profile's errors"
            } else {
                "k1 the least-RMSE candidate (the errors have no parabolic minimum)"
            };
            Ok(Calibration {
                k1_n_per_m: k1,
                kp_n_per_m: fit.kp_n_per_m,
                rmse: fit.rmse,
                targets: vec![TargetFit {
                    pressure_mpa: pressure,
                    target_porosity: *final_porosity,
                    final_porosity: fit.final_porosity,
                }],
                converged: miss.abs() <= POROSITY_TOLERANCE,
                note: format!("{how}; {}", bracket_note(miss, &stop)),
                sensitivities: Vec::new(),
                measured_scaled: measured,
                simulated_scaled: curve,
                candidates: cal.candidates,
                backend: device.kind(),
            })
        }
        Goal::Targets { targets, one } if targets.len() == 1 => {
            let first = targets[0];
            let ((fit, _), stop) = match one {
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
            let miss = fit.final_porosity - first.porosity;
            Ok(Calibration {
                k1_n_per_m: fit.k1_n_per_m,
                kp_n_per_m: fit.kp_n_per_m,
                rmse: f64::NAN,
                targets: vec![TargetFit {
                    pressure_mpa: first.pressure_mpa,
                    target_porosity: first.porosity,
                    final_porosity: fit.final_porosity,
                }],
                converged: miss.abs() <= POROSITY_TOLERANCE,
                note: bracket_note(miss, &stop),
                sensitivities: Vec::new(),
                measured_scaled: Vec::new(),
                simulated_scaled: Vec::new(),
                candidates: cal.candidates,
                backend: device.kind(),
            })
        }
        Goal::Targets { targets, .. } => {
            let mut eval = |trials: &[Trial]| -> Result<Vec<Option<f64>>> {
                Ok(cal
                    .trials(trials, None, ProfileAxis::Time)?
                    .iter()
                    .map(|(c, _)| usable_porosity(c))
                    .collect())
            };
            let fit = fit_targets(targets, (k1_0, kp_0), &mut eval)?;
            Ok(Calibration {
                k1_n_per_m: fit.k1_n_per_m,
                kp_n_per_m: fit.kp_n_per_m,
                rmse: f64::NAN,
                targets: targets
                    .iter()
                    .zip(&fit.porosities)
                    .map(|(t, &e)| TargetFit {
                        pressure_mpa: t.pressure_mpa,
                        target_porosity: t.porosity,
                        final_porosity: e,
                    })
                    .collect(),
                converged: fit.converged,
                note: fit.note,
                sensitivities: fit.sensitivities,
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
        "round",
        "k1_n_per_m",
        "kp_n_per_m",
        "target_pressure_mpa",
        "target_porosity",
        "rmse",
        "final_porosity",
        "peak_pressure_mpa",
        "dt_s",
    ]);
    for c in &cal.candidates {
        series.push(vec![
            c.round as f64,
            c.k1_n_per_m,
            c.kp_n_per_m,
            c.target_pressure_mpa,
            c.target_porosity.unwrap_or(f64::NAN),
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
    let mut header = vec![
        format!(
            "tabletdem {} calibration of {:?}: chosen k1 = {} N/m, kp = {} N/m",
            env!("CARGO_PKG_VERSION"),
            setup.config.name,
            cal.k1_n_per_m,
            cal.kp_n_per_m
        ),
        cal.note.clone(),
        "candidates of one round ran together; target_porosity NaN: a k1 candidate".into(),
    ];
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
    if let [only] = cal.targets[..] {
        let porosity_points: Vec<(f64, f64)> = cal
            .candidates
            .iter()
            .filter(|c| c.target_porosity.is_some() && c.final_porosity.is_finite())
            .map(|c| (c.kp_n_per_m, c.final_porosity))
            .collect();
        Plot::new(
            "Final porosity of the candidates",
            "kp (N/m)",
            "porosity after ejection (–)",
        )
        .scatter("candidates", porosity_points)
        .line(
            "target",
            [
                (cal.kp_n_per_m * 0.5, only.target_porosity),
                (cal.kp_n_per_m * 2.0, only.target_porosity),
            ],
        )
        .write(&opts.output.join("final_porosity.svg"))?;
    } else {
        let mut fitted: Vec<(f64, f64)> = cal
            .targets
            .iter()
            .map(|t| (t.pressure_mpa, t.final_porosity))
            .collect();
        fitted.sort_by(|a, b| a.0.total_cmp(&b.0));
        let searched: Vec<(f64, f64)> = cal
            .candidates
            .iter()
            .filter(|c| c.stage == "joint" && c.final_porosity.is_finite())
            .map(|c| (c.target_pressure_mpa, c.final_porosity))
            .collect();
        Plot::new(
            "Final porosity against peak pressure: targets and calibrated",
            "peak pressure (MPa)",
            "porosity after ejection (–)",
        )
        .scatter("search points", searched)
        .scatter(
            "targets",
            cal.targets
                .iter()
                .map(|t| (t.pressure_mpa, t.target_porosity)),
        )
        .line_with_markers(
            format!(
                "calibrated, k1 = {:.0} N/m, kp = {:.0} N/m",
                cal.k1_n_per_m, cal.kp_n_per_m
            ),
            fitted,
        )
        .write(&opts.output.join("porosity_vs_pressure.svg"))?;
    }
    Ok(cal)
}
