//! `tabletdem reproduce`: the article's whole study (SPEC §1, §2, §13) — the six
//! formulations run end to end with two parameter sets side by side, (a) the k1/kp as
//! published and (b) k1/kp calibrated by tabletdem itself the way the article did it (on the
//! PH101 ε0 = 15% tablet, 170 MPa → 14.6%, kp/k1 held at the published 14), then the
//! comparison with Table 8 and Fig. 6 in `reproduction.md` and `reproduction.json`.
//!
//! Nothing is tuned to make a row match: the published set is run as published, the
//! calibrated set comes out of the calibration, and the report says how far each stage's
//! porosity (with its volume definition) is from the article's DEM and experimental columns.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::config::Config;
use crate::engine::Backend;
use crate::error::{Error, Result};
use crate::io::{prepare_output_dir, write_atomic, write_json};
use crate::protocol::calibrate::{run_calibration, CalibrateOptions, Goal, OneTargetFit, Target};
use crate::protocol::run::{run_compaction, RunOptions, RunSummary, Stages};

/// The article's numbers for one formulation (SPEC §2, Tables 3, 4 and 8).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Article {
    pub name: &'static str,
    pub label: &'static str,
    pub peak_pressure_mpa: f64,
    /// Target (experimental) porosity of Table 3 (%).
    pub target_porosity_pct: f64,
    /// Table 8: DEM porosity after compaction (%).
    pub dem_porosity_pct: f64,
    /// Table 8: experimental porosity (%).
    pub experiment_porosity_pct: f64,
}

/// The six formulations, in the article's order.
pub const ARTICLE: [Article; 6] = [
    Article {
        name: "ph101_eps10",
        label: "PH101 ε0=10%",
        peak_pressure_mpa: 387.0,
        target_porosity_pct: 10.0,
        dem_porosity_pct: 8.2,
        experiment_porosity_pct: 9.5,
    },
    Article {
        name: "ph101_eps15",
        label: "PH101 ε0=15%",
        peak_pressure_mpa: 170.0,
        target_porosity_pct: 15.0,
        dem_porosity_pct: 15.3,
        experiment_porosity_pct: 14.6,
    },
    Article {
        name: "ph101_eps22",
        label: "PH101 ε0=22%",
        peak_pressure_mpa: 105.0,
        target_porosity_pct: 22.0,
        dem_porosity_pct: 22.2,
        experiment_porosity_pct: 22.0,
    },
    Article {
        name: "ph101_ccs2",
        label: "PH101/CCS 2%",
        peak_pressure_mpa: 162.0,
        target_porosity_pct: 15.0,
        dem_porosity_pct: 16.7,
        experiment_porosity_pct: 15.1,
    },
    Article {
        name: "ph101_ccs5",
        label: "PH101/CCS 5%",
        peak_pressure_mpa: 162.0,
        target_porosity_pct: 15.0,
        dem_porosity_pct: 16.9,
        experiment_porosity_pct: 15.5,
    },
    Article {
        name: "ph101_ccs8",
        label: "PH101/CCS 8%",
        peak_pressure_mpa: 158.0,
        target_porosity_pct: 16.0,
        dem_porosity_pct: 17.4,
        experiment_porosity_pct: 15.5,
    },
];

/// The calibration target of (b): the PH101 ε0 = 15% tablet's pressure and experimental
/// porosity (Table 8), as the article calibrated.
pub const CALIBRATION_TARGET: Target = Target {
    pressure_mpa: 170.0,
    porosity: 0.146,
};

/// The configs of the six formulations, embedded so that `reproduce` runs anywhere.
fn article_config(name: &str) -> Option<&'static str> {
    Some(match name {
        "ph101_eps10" => include_str!("../../configs/ph101_eps10.toml"),
        "ph101_eps15" => include_str!("../../configs/ph101_eps15.toml"),
        "ph101_eps22" => include_str!("../../configs/ph101_eps22.toml"),
        "ph101_ccs2" => include_str!("../../configs/ph101_ccs2.toml"),
        "ph101_ccs5" => include_str!("../../configs/ph101_ccs5.toml"),
        "ph101_ccs8" => include_str!("../../configs/ph101_ccs8.toml"),
        _ => return None,
    })
}

/// The size of the study.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Scale {
    /// 400 spheres per tablet, 2 s of swelling: a smoke test of the whole study (minutes).
    Tiny,
    /// 2,000 spheres per tablet in a die of the article's aspect, the quick-start's
    /// scalings, 20 s of swelling: within an hour on 2 CPU cores.
    Reduced,
    /// The article's DEM tablet as published (about 10⁴ spheres, dt = 1e-8 s, 0.026 m/s):
    /// a GPU job.
    Full,
}

impl Scale {
    /// Spheres per tablet (`None`: the article's counts).
    fn spheres(self) -> Option<u64> {
        match self {
            Scale::Tiny => Some(400),
            Scale::Reduced => Some(2000),
            Scale::Full => None,
        }
    }
}

/// The config of formulation `name` at `scale`. Reduced sizes keep the article's blend and
/// die aspect (counts scaled by f, die radius by f^(1/3)) and use the quick-start's
/// scalings (punch 0.25 m/s with mass scaling 100, dt = 1e-7 s: quasi-static, SPEC §13;
/// swelling with time scaling 1000, mass scaling 10⁴, dt = 1e-6 s); the scalings are
/// written in every output.
pub fn scaled_config(name: &str, scale: Scale) -> Result<Config> {
    let text = article_config(name).ok_or_else(|| {
        Error::option(
            "formulations",
            name,
            format!(
                "one of {}",
                ARTICLE
                    .iter()
                    .map(|a| a.name)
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
    c.swelling.update_interval_s = 0.1;
    c.swelling.output_interval_s = 0.5;
    c.swelling.end_time_s = 20.0;
    if scale == Scale::Tiny {
        c.swelling.end_time_s = 2.0;
        c.analysis.map_voxel_um = 4.0;
        c.output.vtu_times_s = vec![0.0];
    }
    Ok(c)
}

/// What one tablet gave.
#[derive(Debug, Clone, Serialize)]
pub struct TabletResult {
    pub run_dir: PathBuf,
    pub peak_pressure_mpa: f64,
    /// Porosity (%) at the peak, after unloading and after ejection, and their volumes.
    pub porosity_at_peak_pct: f64,
    pub porosity_unloaded_pct: f64,
    pub porosity_ejected_pct: f64,
    pub volumes: [String; 3],
    pub thickness_mm: f64,
    pub time_to_max_swelling_s: Option<f64>,
    /// Time to 90% of the largest swelling (process s): a speed that a plateau's noise, or
    /// a curve still rising at the end of the run, does not decide.
    pub time_to_90_percent_swelling_s: Option<f64>,
    pub max_swelling: Option<f64>,
    /// PS/PS0 behind the front: its smallest value over the run.
    pub ps_ratio_behind_front_min: Option<f64>,
}

impl TabletResult {
    fn of(run_dir: PathBuf, s: &RunSummary) -> Result<TabletResult> {
        let c = s
            .compaction
            .as_ref()
            .ok_or_else(|| Error::Run("a reproduction run has no compaction".into()))?;
        Ok(TabletResult {
            run_dir,
            peak_pressure_mpa: c.peak_pressure_mpa,
            porosity_at_peak_pct: 100.0 * c.at_peak.porosity,
            porosity_unloaded_pct: 100.0 * c.after_unloading.porosity,
            porosity_ejected_pct: 100.0 * c.after_ejection.porosity,
            volumes: [
                c.at_peak.volume.clone(),
                c.after_unloading.volume.clone(),
                c.after_ejection.volume.clone(),
            ],
            thickness_mm: 1e3 * c.tablet_height_m,
            time_to_max_swelling_s: s.swelling.as_ref().map(|w| w.time_to_max_swelling_s),
            time_to_90_percent_swelling_s: s
                .swelling
                .as_ref()
                .map(|w| w.time_to_90_percent_swelling_s),
            max_swelling: s.swelling.as_ref().map(|w| w.max_swelling),
            ps_ratio_behind_front_min: s
                .pores
                .as_ref()
                .map(|p| p.ps_ratio_behind_front_min)
                .filter(|v| v.is_finite()),
        })
    }
}

/// One row of the comparison: the article's numbers and each parameter set's tablet.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    pub article: Article,
    pub published: Option<TabletResult>,
    pub calibrated: Option<TabletResult>,
    /// Runs of this formulation that failed ("published: why"): a result to report (e.g.
    /// a target pressure the small tablet cannot reach), not a failed study.
    pub failed: Vec<String>,
}

/// The calibrated parameter set.
#[derive(Debug, Clone, Serialize)]
pub struct CalibratedSet {
    pub k1_n_per_m: f64,
    pub kp_n_per_m: f64,
    pub target_pressure_mpa: f64,
    pub target_porosity: f64,
    /// The final porosity the chosen stiffnesses give at the target pressure.
    pub final_porosity: f64,
    pub converged: bool,
    /// The calibration's note: how the search ended (why, when it did not converge).
    pub note: String,
    pub candidates: usize,
    /// Given with `--calibrated` rather than calibrated by this run.
    pub given: bool,
}

/// Everything `reproduction.json` holds.
#[derive(Debug, Clone, Serialize)]
pub struct Reproduction {
    pub tabletdem_version: &'static str,
    pub scale: Scale,
    pub published_k1_n_per_m: f64,
    pub published_kp_n_per_m: f64,
    /// The calibrated set, or why the calibration found none (then no calibrated runs).
    pub calibrated: std::result::Result<CalibratedSet, String>,
    pub rows: Vec<Row>,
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

/// The swelling-order verdict when two tablets have the same time (the same output).
const TIED: &str = "not determined: two or more tablets have the same time (the same output; \
                    e.g. all still swelling at the end of the run)";

/// A group of tablets whose swelling order the article gives: its name, the
/// formulations, whether an order (fastest first) matches the article's, and the words
/// for a match.
type OrderGroup = (
    &'static str,
    [&'static str; 3],
    fn(&[&str]) -> bool,
    &'static str,
);

/// How fast a tablet swells: the measure's name and its value (process s).
type Measure = (&'static str, fn(&TabletResult) -> Option<f64>);

/// The two swelling-speed measures the order is judged by: the article's (time to the
/// maximum normalised swelling) and the time to 90% of the maximum.
const MEASURES: [Measure; 2] = [
    ("time to the maximum", |t| t.time_to_max_swelling_s),
    ("time to 90% of the maximum", |t| {
        t.time_to_90_percent_swelling_s
    }),
];

/// The calibration's "why not" of `--published-only`.
const NOT_RUN: &str = "not run (--published-only)";

/// Runs the study and writes `reproduction.md` and `reproduction.json` (and every run's
/// own directory under `published/` and `calibrated/`, the calibration under
/// `calibration/`).
pub fn reproduce(opts: &ReproduceOptions) -> Result<Reproduction> {
    let names: Vec<String> = if opts.formulations.is_empty() {
        ARTICLE.iter().map(|a| a.name.to_string()).collect()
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
            target_pressure_mpa: CALIBRATION_TARGET.pressure_mpa,
            target_porosity: CALIBRATION_TARGET.porosity,
            final_porosity: f64::NAN,
            converged: true,
            note: "given with --calibrated".to_string(),
            candidates: 0,
            given: true,
        }),
        None => {
            say(format!(
                "calibrating k1, kp on ph101_eps15 ({} MPa → {})",
                CALIBRATION_TARGET.pressure_mpa, CALIBRATION_TARGET.porosity
            ));
            let goal = Goal::Targets {
                targets: vec![CALIBRATION_TARGET],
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
                    target_pressure_mpa: CALIBRATION_TARGET.pressure_mpa,
                    target_porosity: CALIBRATION_TARGET.porosity,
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
    let mut rows: Vec<Row> = ARTICLE
        .iter()
        .map(|&article| Row {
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

/// A row's tablet of one parameter set.
type SetOf = fn(&Row) -> Option<&TabletResult>;

/// The two parameter sets of a row, by name.
const SETS: [(&str, SetOf); 2] = [
    ("published", |r| r.published.as_ref()),
    ("calibrated", |r| r.calibrated.as_ref()),
];

/// A number with `digits` decimals, or "—".
fn num(v: Option<f64>, digits: usize) -> String {
    match v {
        Some(x) if x.is_finite() => format!("{x:.digits$}"),
        _ => "—".into(),
    }
}

/// Signed difference in percentage points.
fn pp(v: Option<f64>, reference: f64) -> String {
    match v {
        Some(x) if x.is_finite() => format!("{:+.1}", x - reference),
        _ => "—".into(),
    }
}

/// The names of `rows` in increasing `measure` (those with one), and whether two of the
/// times are equal (then there is no order to compare: typically every tablet is still
/// swelling at the end of the run).
fn swelling_order(rows: &[&Row], set: SetOf, measure: Measure) -> (Vec<&'static str>, bool) {
    let mut timed: Vec<(f64, &'static str)> = rows
        .iter()
        .filter_map(|r| set(r).and_then(measure.1).map(|t| (t, r.article.label)))
        .collect();
    timed.sort_by(|a, b| a.0.total_cmp(&b.0));
    let tied = timed.windows(2).any(|w| w[0].0 == w[1].0);
    (timed.into_iter().map(|x| x.1).collect(), tied)
}

/// The text of `reproduction.md`.
pub fn markdown(r: &Reproduction) -> String {
    let mut md = String::new();
    let _ = writeln!(
        md,
        "# Reproduction of the article's study\n\ntabletdem {}, scale `{:?}`. Two parameter \
         sets side by side: **published** (k1 = {} N/m, kp = {} N/m, Table 5) and \
         **calibrated** by tabletdem on the PH101 ε0 = 15% tablet ({} MPa → {:.1}%, kp/k1 \
         held at the published ratio). Nothing was tuned to make a row match. Porosities \
         are given at every stage with the volume they refer to (SPEC §13: in the article's \
         own code the published set gives the 105 MPa tablet 6% at the peak, 13% after \
         unloading and 15–20% after die release against Table 8's 22.2%).\n",
        r.tabletdem_version,
        r.scale,
        r.published_k1_n_per_m,
        r.published_kp_n_per_m,
        CALIBRATION_TARGET.pressure_mpa,
        100.0 * CALIBRATION_TARGET.porosity
    );
    match &r.calibrated {
        Ok(c) if c.given => {
            let _ = writeln!(
                md,
                "## Calibration\n\nGiven (`--calibrated`, from an earlier calibration): \
                 k1 = {:.0} N/m, kp = {:.0} N/m.\n",
                c.k1_n_per_m, c.kp_n_per_m
            );
        }
        Ok(c) => {
            let _ = writeln!(
                md,
                "## Calibration\n\nk1 = {:.0} N/m, kp = {:.0} N/m ({} candidates, {}): the \
                 PH101 ε0 = 15% tablet then gives {:.2}% after ejection at {} MPa against \
                 the target {:.1}%. The search: {}. Files: `calibration/`.\n",
                c.k1_n_per_m,
                c.kp_n_per_m,
                c.candidates,
                if c.converged {
                    "converged"
                } else {
                    "NOT converged"
                },
                100.0 * c.final_porosity,
                c.target_pressure_mpa,
                100.0 * c.target_porosity,
                c.note
            );
        }
        Err(why) if why == NOT_RUN => {
            let _ = writeln!(
                md,
                "## Calibration\n\nNot run (`--published-only`): the calibrated columns are \
                 empty.\n"
            );
        }
        Err(why) => {
            let _ = writeln!(
                md,
                "## Calibration\n\n**Failed**: {why}. No calibrated set, so the calibrated \
                 columns are empty.\n"
            );
        }
    }
    md.push_str(
        "## Porosity against Table 8\n\nPorosity (%) at the peak (between the punches), \
         after unloading (in the die, up to the measured top surface) and after ejection \
         (out of the die: the 99th-percentile radius cylinder up to the measured top); \
         Δ columns: ejected minus Table 8's DEM and experimental values (percentage \
         points). The article's columns are SPEC §2's numbers as given.\n\n\
         | formulation | set | peak MPa (article) | peak MPa | at peak | unloaded | ejected | \
         Table 8 DEM | Table 8 exp. | Δ DEM | Δ exp. |\n|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for row in &r.rows {
        let a = &row.article;
        for (set, t) in [
            ("published", &row.published),
            ("calibrated", &row.calibrated),
        ] {
            let t = t.as_ref();
            let _ = writeln!(
                md,
                "| {} | {set} | {} | {} | {} | {} | {} | {:.1} | {:.1} | {} | {} |",
                a.label,
                a.peak_pressure_mpa,
                num(t.map(|t| t.peak_pressure_mpa), 1),
                num(t.map(|t| t.porosity_at_peak_pct), 1),
                num(t.map(|t| t.porosity_unloaded_pct), 1),
                num(t.map(|t| t.porosity_ejected_pct), 1),
                a.dem_porosity_pct,
                a.experiment_porosity_pct,
                pp(t.map(|t| t.porosity_ejected_pct), a.dem_porosity_pct),
                pp(t.map(|t| t.porosity_ejected_pct), a.experiment_porosity_pct),
            );
        }
    }
    md.push_str("\n## Tablet thickness\n\n| formulation | published (mm) | calibrated (mm) |\n|---|---|---|\n");
    for row in &r.rows {
        let _ = writeln!(
            md,
            "| {} | {} | {} |",
            row.article.label,
            num(row.published.as_ref().map(|t| t.thickness_mm), 3),
            num(row.calibrated.as_ref().map(|t| t.thickness_mm), 3)
        );
    }
    md.push_str(
        "\nThe article's DEM tablets are 0.8–1.0 mm thick (die radius 1 mm); reduced scales \
         are smaller tablets of the same aspect.\n",
    );

    md.push_str("\n## Swelling order (Fig. 6)\n\n");
    md.push_str(
        "The article: the 22% tablet swells fastest, then 15%, then 10%; CCS 8% is the \
         slowest of the CCS tablets. Its measure is the time to the maximum normalised \
         swelling; a tablet still swelling at the end of the run reaches its maximum at the \
         last output, so the time to 90% of the maximum is given too (process s):\n\n\
         | formulation | published: to max | to 90% | calibrated: to max | to 90% |\n\
         |---|---|---|---|---|\n",
    );
    for row in &r.rows {
        let cell = |t: Option<&TabletResult>, m: Measure| num(t.and_then(m.1), 1);
        let (p, c) = (row.published.as_ref(), row.calibrated.as_ref());
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} |",
            row.article.label,
            cell(p, MEASURES[0]),
            cell(p, MEASURES[1]),
            cell(c, MEASURES[0]),
            cell(c, MEASURES[1])
        );
    }
    // The article's orders: the PH101 tablets fastest to slowest, and CCS 8% the slowest.
    let groups: [OrderGroup; 2] = [
        (
            "PH101",
            ["ph101_eps22", "ph101_eps15", "ph101_eps10"],
            |o| o == ["PH101 ε0=22%", "PH101 ε0=15%", "PH101 ε0=10%"],
            "matches (22% < 15% < 10%)",
        ),
        (
            "CCS",
            ["ph101_ccs2", "ph101_ccs5", "ph101_ccs8"],
            |o| o.last() == Some(&"PH101/CCS 8%"),
            "matches (CCS 8% slowest)",
        ),
    ];
    let mut verdicts: Vec<String> = Vec::new();
    for (set, get) in SETS {
        md.push('\n');
        for (group, names, matches, yes) in groups {
            let rows: Vec<&Row> = names
                .iter()
                .filter_map(|n| r.rows.iter().find(|row| row.article.name == *n))
                .collect();
            for measure in MEASURES {
                let (order, tied) = swelling_order(&rows, get, measure);
                let verdict = if order.len() < 3 {
                    format!("not all three {group} tablets were run")
                } else if tied {
                    TIED.to_string()
                } else if matches(&order) {
                    format!("{yes}: {}", order.join(" < "))
                } else {
                    format!("does not match: {}", order.join(" < "))
                };
                let _ = writeln!(md, "- {set}, {group} order by {}: {verdict}.", measure.0);
                verdicts.push(format!(
                    "{set} {group} swelling order by {} {verdict}",
                    measure.0
                ));
            }
        }
    }

    md.push_str(
        "\n## Pore closure behind the front (CCS tablets)\n\nThe article: the largest \
         closure, more than 30%, for CCS 8%. Smallest PS/PS0 of the pores behind the front \
         over the run (closure = 1 − PS/PS0):\n\n| formulation | published | calibrated |\n|---|---|---|\n",
    );
    for row in r.rows.iter().filter(|row| row.article.name.contains("ccs")) {
        let closure = |t: Option<&TabletResult>| {
            t.and_then(|t| t.ps_ratio_behind_front_min)
                .map_or("—".to_string(), |v| {
                    format!("{v:.2} (closure {:.0}%)", 100.0 * (1.0 - v))
                })
        };
        let _ = writeln!(
            md,
            "| {} | {} | {} |",
            row.article.label,
            closure(row.published.as_ref()),
            closure(row.calibrated.as_ref())
        );
    }

    md.push_str("\n## What matches and what does not\n\n");
    for (set, get) in SETS {
        let run: Vec<(&Row, &TabletResult)> = r
            .rows
            .iter()
            .filter_map(|row| get(row).map(|t| (row, t)))
            .collect();
        let within = |tol: f64, reference: fn(&Article) -> f64| {
            run.iter()
                .filter(|(row, t)| (t.porosity_ejected_pct - reference(&row.article)).abs() <= tol)
                .count()
        };
        let _ = writeln!(
            md,
            "- {set}: ejected porosity within 2 pp of Table 8's DEM value in {} of {} \
             tablets, of the experimental value in {} of {}; peak pressure within 1% of the \
             article's in {} of {}.",
            within(2.0, |a| a.dem_porosity_pct),
            run.len(),
            within(2.0, |a| a.experiment_porosity_pct),
            run.len(),
            run.iter()
                .filter(
                    |(row, t)| (t.peak_pressure_mpa / row.article.peak_pressure_mpa - 1.0).abs()
                        <= 0.01
                )
                .count(),
            run.len()
        );
    }
    for v in verdicts {
        let _ = writeln!(md, "- {v}.");
    }
    for row in &r.rows {
        for why in &row.failed {
            let _ = writeln!(
                md,
                "- {}, {why} (no numbers for this run).",
                row.article.label
            );
        }
    }
    md.push_str(
        "\nEach tablet's own run directory (with its `report.html`) is under `published/` \
         and `calibrated/`.\n",
    );
    md
}

/// Where `reproduce` writes by default.
pub fn default_output(scale: Scale) -> PathBuf {
    Path::new("runs").join(format!("reproduce-{scale:?}").to_lowercase())
}

#[cfg(test)]
mod tests {
    use super::*;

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
        let pressures: Vec<f64> = ARTICLE.iter().map(|a| a.peak_pressure_mpa).collect();
        assert_eq!(pressures, [387.0, 170.0, 105.0, 162.0, 162.0, 158.0]);
        let dem: Vec<f64> = ARTICLE.iter().map(|a| a.dem_porosity_pct).collect();
        assert_eq!(dem, [8.2, 15.3, 22.2, 16.7, 16.9, 17.4]);
        let exp: Vec<f64> = ARTICLE.iter().map(|a| a.experiment_porosity_pct).collect();
        assert_eq!(exp, [9.5, 14.6, 22.0, 15.1, 15.5, 15.5]);
        for a in ARTICLE {
            assert!(article_config(a.name).is_some(), "{}", a.name);
        }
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
        let rows = ARTICLE
            .iter()
            .map(|&article| Row {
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
        let label = ARTICLE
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
