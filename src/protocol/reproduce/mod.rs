//! `tabletdem reproduce`: the article's whole study (SPEC §1, §2, §13) — the six
//! formulations run end to end with two parameter sets side by side, (a) the k1/kp as
//! published and (b) k1/kp calibrated by tabletdem itself the way the article did it (on the
//! PH101 ε0 = 15% tablet, 170 MPa → 14.6%, kp/k1 held at the published 14), then the
//! comparison with Table 8 and Fig. 6 in `reproduction.md` and `reproduction.json`.
//!
//! Nothing is tuned to make a row match: the published set is run as published, the
//! calibrated set comes out of the calibration, and the report says how far each stage's
//! porosity (with its volume definition) is from the article's DEM and experimental columns.

use std::path::{Path, PathBuf};

use crate::config::Config;
use crate::engine::Backend;
use crate::error::{Error, Result};
use crate::io::{prepare_output_dir, write_atomic, write_json};
use crate::protocol::calibrate::{run_calibration, CalibrateOptions, Goal, OneTargetFit};
use crate::protocol::run::{run_compaction, RunOptions, Stages};

pub mod types;

use crate::protocol::report::reproduction::markdown;
pub use types::*;

/// The configs of the six formulations, embedded so that `reproduce` runs anywhere.
fn article_config(name: &str) -> Option<&'static str> {
    Some(match name {
        "ph101_eps10" => include_str!("../../../configs/ph101_eps10.toml"),
        "ph101_eps15" => include_str!("../../../configs/ph101_eps15.toml"),
        "ph101_eps22" => include_str!("../../../configs/ph101_eps22.toml"),
        "ph101_ccs2" => include_str!("../../../configs/ph101_ccs2.toml"),
        "ph101_ccs5" => include_str!("../../../configs/ph101_ccs5.toml"),
        "ph101_ccs8" => include_str!("../../../configs/ph101_ccs8.toml"),
        _ => return None,
    })
}

/// The config of formulation `name` at `scale`. Reduced sizes keep the article's blend and
/// die aspect (counts scaled by f, die radius by f^(1/3)) and use the quick-start's
/// scalings (punch 0.25 m/s with mass scaling 100, dt = 1e-7 s: quasi-static, SPEC §13;
/// swelling in the default equilibrium coupling at its default update interval and rest
/// bound, mass scaling 10⁴, dt = 1e-6 s); the scalings are written in every output. The
/// tiny scale, a smoke test of the whole study, updates every 0.1 s (the article's
/// interval, not converged: docs/validation.md) without the rest bound, to stay short.
pub fn scaled_config(name: &str, scale: Scale) -> Result<Config> {
    let text = article_config(name).ok_or_else(|| {
        Error::option(
            "formulations",
            name,
            format!(
                "one of {}",
                article()
                    .iter()
                    .map(|a| a.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        )
    })?;
    let mut c = Config::from_toml(text, name)?;
    let Some(spheres) = scale.spheres() else {
        return Ok(c);
    };
    let total: u64 = c
        .formulation
        .components
        .iter()
        .map(|k| k.count.unwrap_or(0))
        .sum();
    let f = spheres as f64 / total.max(1) as f64;
    for k in &mut c.formulation.components {
        k.count = k.count.map(|n| ((n as f64 * f).round() as u64).max(1));
    }
    c.die.radius_m *= f.cbrt();
    c.compaction.mean_speed_m_per_s = 0.25;
    c.numerics.dt_s = 1e-7;
    c.numerics.mass_scaling = 100.0;
    c.numerics.output_interval_s = 2e-5;
    c.swelling.dt_s = Some(1e-6);
    c.swelling.mass_scaling = Some(1e4);
    c.swelling.output_interval_s = 0.5;
    c.swelling.end_time_s = 20.0;
    if scale == Scale::Tiny {
        c.swelling.update_interval_s = 0.1;
        c.swelling.relax_max_speed_m_per_s = Some(f64::INFINITY);
        c.swelling.end_time_s = 2.0;
        c.analysis.map_voxel_um = 4.0;
        c.output.vtu_times_s = vec![0.0];
    }
    Ok(c)
}

/// Options of `tabletdem reproduce`.
#[derive(Debug, Clone)]
pub struct ReproduceOptions {
    pub output: PathBuf,
    pub force: bool,
    pub progress: bool,
    pub backend: Backend,
    pub scale: Scale,
    /// Formulations to run (the six when empty); the calibration always runs on
    /// ph101_eps15.
    pub formulations: Vec<String>,
    /// A calibrated (k1, kp) from an earlier calibration: used instead of calibrating.
    pub calibrated: Option<(f64, f64)>,
    /// Run the published set only: no calibration, no calibrated runs.
    pub published_only: bool,
}

/// Runs the study and writes `reproduction.md` and `reproduction.json` (and every run's
/// own directory under `published/` and `calibrated/`, the calibration under
/// `calibration/`).
pub fn reproduce(opts: &ReproduceOptions) -> Result<Reproduction> {
    let names: Vec<String> = if opts.formulations.is_empty() {
        article().iter().map(|a| a.name.clone()).collect()
    } else {
        opts.formulations.clone()
    };
    // Every config is checked before anything runs or is written.
    let configs: Vec<Config> = names
        .iter()
        .map(|n| scaled_config(n, opts.scale))
        .collect::<Result<_>>()?;
    for c in &configs {
        c.validate()?;
    }
    let calibration_config = scaled_config("ph101_eps15", opts.scale)?;
    let base = calibration_config.validate()?;
    if let Some((k1, kp)) = opts.calibrated {
        if !(k1.is_finite() && k1 > 0.0 && kp.is_finite() && kp > 0.0) {
            return Err(Error::option(
                "calibrated",
                format!("{k1}:{kp}"),
                "K1:KP, both positive stiffnesses in N/m",
            ));
        }
    }
    prepare_output_dir(&opts.output, opts.force)?;

    let say = |what: String| {
        if opts.progress {
            eprintln!("reproduce: {what}");
        }
    };
    let calibrated = match opts.calibrated {
        _ if opts.published_only => Err(NOT_RUN.to_string()),
        Some((k1, kp)) => Ok(CalibratedSet {
            k1_n_per_m: k1,
            kp_n_per_m: kp,
            target_pressure_mpa: calibration_target().pressure_mpa,
            target_porosity: calibration_target().porosity,
            final_porosity: f64::NAN,
            converged: true,
            note: "given with --calibrated".to_string(),
            candidates: 0,
            given: true,
        }),
        None => {
            say(format!(
                "calibrating k1, kp on ph101_eps15 ({} MPa → {})",
                calibration_target().pressure_mpa,
                calibration_target().porosity
            ));
            let goal = Goal::Targets {
                targets: vec![calibration_target()],
                one: OneTargetFit::Scale,
            };
            let calibration = CalibrateOptions {
                output: opts.output.join("calibration"),
                force: false,
                progress: opts.progress,
                backend: opts.backend,
            };
            match run_calibration(&base, &goal, &calibration) {
                Ok(fit) => Ok(CalibratedSet {
                    k1_n_per_m: fit.k1_n_per_m,
                    kp_n_per_m: fit.kp_n_per_m,
                    target_pressure_mpa: calibration_target().pressure_mpa,
                    target_porosity: calibration_target().porosity,
                    final_porosity: fit.targets.first().map_or(f64::NAN, |t| t.final_porosity),
                    converged: fit.converged,
                    note: fit.note.clone(),
                    candidates: fit.candidates.len(),
                    given: false,
                }),
                // A target the tablet cannot reach is a result to report, not a failed
                // study.
                Err(Error::Run(why)) => Err(why),
                Err(e) => return Err(e),
            }
        }
    };
    match &calibrated {
        Err(why) if why == NOT_RUN => {}
        Err(why) => say(format!("calibration failed: {why}")),
        Ok(_) => {}
    }
    let run = |config: &Config, set: &str| -> Result<TabletResult> {
        let dir = opts.output.join(set).join(&config.name);
        say(format!("{set} {}", config.name));
        let setup = config.validate()?;
        let summary = run_compaction(
            &setup,
            &RunOptions {
                output: dir.clone(),
                force: false,
                progress: opts.progress,
                packing_file: None,
                backend: opts.backend,
                stages: Stages::Whole,
            },
        )?;
        TabletResult::of(dir, &summary)
    };
    let mut rows: Vec<Row> = article()
        .iter()
        .map(|article| Row {
            article,
            published: None,
            calibrated: None,
            failed: Vec::new(),
        })
        .collect();
    // A run that fails physically is recorded and the study goes on.
    let attempt = |set: &str, result: Result<TabletResult>, failed: &mut Vec<String>| match result {
        Ok(t) => Ok(Some(t)),
        Err(Error::Run(why)) => {
            say(format!("{set} run failed: {why}"));
            failed.push(format!("{set}: {why}"));
            Ok(None)
        }
        Err(e) => Err(e),
    };
    for config in &configs {
        let row = rows
            .iter_mut()
            .find(|r| r.article.name == config.name)
            .expect("a checked formulation");
        row.published = attempt("published", run(config, "published"), &mut row.failed)?;
        if let Ok(fit) = &calibrated {
            let c = config.with_contact(fit.k1_n_per_m, fit.kp_n_per_m)?;
            row.calibrated = attempt("calibrated", run(&c, "calibrated"), &mut row.failed)?;
        }
    }
    let reproduction = Reproduction {
        tabletdem_version: env!("CARGO_PKG_VERSION"),
        scale: opts.scale,
        published_k1_n_per_m: calibration_config.contact.k1_n_per_m,
        published_kp_n_per_m: calibration_config.contact.kp_n_per_m,
        calibrated,
        rows,
    };
    write_json(&opts.output.join("reproduction.json"), &reproduction)?;
    write_atomic(
        &opts.output.join("reproduction.md"),
        markdown(&reproduction).as_bytes(),
    )?;
    Ok(reproduction)
}

/// Where `reproduce` writes by default.
pub fn default_output(scale: Scale) -> PathBuf {
    Path::new("runs").join(format!("reproduce-{scale:?}").to_lowercase())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::report::reproduction::TIED;

    #[test]
    fn reduced_tablets_keep_the_blend_and_the_die_aspect() {
        let full = scaled_config("ph101_ccs8", Scale::Full).unwrap();
        let reduced = scaled_config("ph101_ccs8", Scale::Reduced).unwrap();
        let counts = |c: &Config| -> Vec<u64> {
            c.formulation
                .components
                .iter()
                .map(|k| k.count.unwrap())
                .collect()
        };
        assert_eq!(counts(&full), vec![9335, 2828], "SPEC §2 as published");
        let f: f64 = 2000.0 / (9335.0 + 2828.0);
        // Rounded counts: 1535 + 465 = 2000, the CCS share kept to 0.1%.
        assert_eq!(counts(&reduced), vec![1535, 465]);
        // The same number of spheres per die cross-section and height: radius × f^(1/3).
        assert!((reduced.die.radius_m / full.die.radius_m - f.cbrt()).abs() < 1e-12);
        assert_eq!(reduced.compaction.target_pressure_mpa, 158.0);
        assert!(reduced.validate().is_ok());
        assert!(scaled_config("ph101_eps99", Scale::Reduced)
            .unwrap_err()
            .to_string()
            .contains("ph101_eps10, ph101_eps15"));
    }

    #[test]
    fn the_article_table_is_spec_section_2() {
        let pressures: Vec<f64> = article().iter().map(|a| a.peak_pressure_mpa).collect();
        assert_eq!(pressures, [387.0, 170.0, 105.0, 162.0, 162.0, 158.0]);
        let dem: Vec<f64> = article().iter().map(|a| a.dem_porosity_pct).collect();
        assert_eq!(dem, [8.2, 15.3, 22.2, 16.7, 16.9, 17.4]);
        let exp: Vec<f64> = article()
            .iter()
            .map(|a| a.experiment_porosity_pct)
            .collect();
        assert_eq!(exp, [9.5, 14.6, 22.0, 15.1, 15.5, 15.5]);
        for a in article() {
            assert!(article_config(&a.name).is_some(), "{}", a.name);
        }
        // The calibration tablet is one of them, at its Table 8 pressure and porosity.
        let c = &article_data().calibration;
        let row = article().iter().find(|a| a.name == c.formulation).unwrap();
        assert_eq!(row.peak_pressure_mpa, c.pressure_mpa);
        assert_eq!(row.experiment_porosity_pct, 100.0 * c.porosity);
    }

    #[test]
    fn failed_runs_and_a_skipped_calibration_are_reported_not_hidden() {
        // Every CCS tablet at its largest swelling at the same (last) output.
        let tablet = |t: f64| TabletResult {
            run_dir: PathBuf::new(),
            peak_pressure_mpa: 160.0,
            porosity_at_peak_pct: 5.0,
            porosity_unloaded_pct: 13.0,
            porosity_ejected_pct: 16.0,
            volumes: Default::default(),
            thickness_mm: 0.6,
            time_to_max_swelling_s: Some(t),
            time_to_90_percent_swelling_s: Some(t - 3.0),
            max_swelling: Some(0.2),
            ps_ratio_behind_front_min: Some(1.0),
        };
        let rows = article()
            .iter()
            .map(|article| Row {
                article,
                published: article.name.starts_with("ph101_ccs").then(|| tablet(20.0)),
                calibrated: None,
                failed: if article.name == "ph101_eps10" {
                    vec!["published: target pressure 387 MPa not reached".into()]
                } else {
                    Vec::new()
                },
            })
            .collect();
        let r = Reproduction {
            tabletdem_version: "test",
            scale: Scale::Reduced,
            published_k1_n_per_m: 1e4,
            published_kp_n_per_m: 1.4e5,
            calibrated: Err(NOT_RUN.to_string()),
            rows,
        };
        let md = markdown(&r);
        assert!(md.contains("Not run (`--published-only`)"), "{md}");
        assert!(
            md.contains(&format!(
                "- published, CCS order by time to the maximum: {TIED}."
            )),
            "a tie is no order: {md}"
        );
        assert!(
            md.contains(&format!(
                "- published, CCS order by time to 90% of the maximum: {TIED}."
            )),
            "{md}"
        );
        assert!(
            md.contains("- published, PH101 order by time to the maximum: not all three"),
            "{md}"
        );
        let label = &article()
            .iter()
            .find(|a| a.name == "ph101_eps10")
            .unwrap()
            .label;
        assert!(
            md.contains(&format!(
                "- {label}, published: target pressure 387 MPa not reached (no numbers for this run)."
            )),
            "{md}"
        );
    }
}
