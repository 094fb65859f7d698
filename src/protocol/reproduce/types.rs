//! The study's data and results: the article's published numbers (`data/article.toml`),
//! the study's scale, and what each tablet and the whole study gave.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::protocol::calibrate::Target;
use crate::protocol::summary::RunSummary;

/// The article's numbers for one formulation (SPEC §2, Tables 3 and 8), as
/// `data/article.toml` gives them.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Article {
    pub name: String,
    pub label: String,
    pub peak_pressure_mpa: f64,
    /// Target (experimental) porosity of Table 3 (%).
    pub target_porosity_pct: f64,
    /// Table 8: DEM porosity after compaction (%).
    pub dem_porosity_pct: f64,
    /// Table 8: experimental porosity (%).
    pub experiment_porosity_pct: f64,
}

/// The tablet the article calibrated k1 and kp on, with its pressure and porosity.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArticleCalibration {
    pub formulation: String,
    pub pressure_mpa: f64,
    pub porosity: f64,
}

/// `data/article.toml`: the article's published numbers the study compares with.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArticleData {
    pub calibration: ArticleCalibration,
    /// The six formulations, in the article's order.
    pub formulation: Vec<Article>,
}

/// The text of `data/article.toml`, embedded so that `reproduce` runs anywhere.
pub const ARTICLE_TOML: &str = include_str!("../../../data/article.toml");

/// The article's data (parsed once; the embedded file is checked by a test).
pub fn article_data() -> &'static ArticleData {
    static DATA: std::sync::OnceLock<ArticleData> = std::sync::OnceLock::new();
    DATA.get_or_init(|| toml::from_str(ARTICLE_TOML).expect("data/article.toml parses (tested)"))
}

/// The six formulations, in the article's order.
pub fn article() -> &'static [Article] {
    &article_data().formulation
}

/// The calibration target of (b): the PH101 ε0 = 15% tablet's pressure and experimental
/// porosity (Table 8), as the article calibrated.
pub fn calibration_target() -> Target {
    let c = &article_data().calibration;
    Target {
        pressure_mpa: c.pressure_mpa,
        porosity: c.porosity,
    }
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
    pub fn spheres(self) -> Option<u64> {
        match self {
            Scale::Tiny => Some(400),
            Scale::Reduced => Some(2000),
            Scale::Full => None,
        }
    }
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
    pub fn of(run_dir: PathBuf, s: &RunSummary) -> Result<TabletResult> {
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
    pub article: &'static Article,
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

/// The calibration's "why not" of `--published-only`.
pub const NOT_RUN: &str = "not run (--published-only)";
